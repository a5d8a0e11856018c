# Fig. 7: Method 1 with the position controller of eq. (23), two steps in x2_d, the
# printed gains K1 = 0.18, K2 = 0.3, K3 = 0.4.
# Eq. (23) is used with its printed sign, x2'_d = K (x2 - x2_d): with Method 1 the
# steady speed answers a speed setpoint with the opposite sign (the body leans and
# the K2 term balances it -- "the body remains inclined at a rather steep angle"),
# so the printed sign is the stabilising one.
# The paper prints neither K nor x2'_d,max; they are chosen here with the return
# map's multipliers (hopper stability fig7 --sweep control.K_pos=0.45:0.75:13):
# the gait in place at x2_d is slowest to settle at the defaults K = 0.3 1/s
# (spectral radius 0.87 per hop: a real position mode, 1 % in 33 hops, so the 1 m
# step is not reached in 10 s) and fastest near K = 0.55-0.6 (0.72-0.74); K = 0.55
# 1/s gives 0.725.  x2'_d,max does not enter the linearisation; 0.5 m/s is the
# smallest of 0.3, 0.4, 0.5 m/s with which the 1 m step is reached within 10 s
# (test_figures.py::test_fig7_position_steps, test_stability.py).
scenario:
  description: "Fig. 7 -- position steps to 1 m and back to 0 m, Method 1, K1 = 0.18"
  duration: 32.0
  params: hopper.yaml
  set:
    control.method: 1
    control.K1: 0.18
    control.K2: 0.3
    control.K3: 0.4
    control.position_control: true
    control.K_pos: 0.55
    control.dx_pos_max: 0.5
  initial:
    rest: 1
  schedule:
    - {t: 2.0, position: 1.0}
    - {t: 17.0, position: 0.0}
