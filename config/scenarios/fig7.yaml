# Fig. 7: Method 1 with the position controller of eq. (23), two steps in x2_d.
# Eq. (23) is used with its printed sign, x2'_d = K (x2 - x2_d): with Method 1 the
# steady speed answers a speed setpoint with the opposite sign (the body leans and
# the K2 term balances it -- "the body remains inclined at a rather steep angle"),
# so the printed sign is the stabilising one.  K = 0.3 1/s, x2'_d,max = 0.3 m/s
# (the paper gives neither; config/hopper.yaml).
# Deviation: K1 = 0.25 instead of the printed 0.18, for the reason in fig6.yaml
# (K1 must exceed T_st/2 ~ 0.2 s); the printed 0.18 falls
# (test_figures.py::test_printed_gains_fail[fig7]).
scenario:
  description: "Fig. 7 -- position steps to 1 m and back to 0 m, Method 1"
  duration: 32.0
  params: hopper.yaml
  set:
    control.method: 1
    control.K1: 0.25
    control.K2: 0.3
    control.K3: 0.4
    control.position_control: true
  initial:
    rest: 1
  schedule:
    - {t: 2.0, position: 1.0}
    - {t: 17.0, position: 0.0}
