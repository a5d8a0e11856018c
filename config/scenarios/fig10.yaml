# Fig. 10: running at 0.75 m/s with leg sweeping (Method 2), the paper's gains.
# Readings (config/hopper.yaml, README "Control: readings and deviations"): T_st is
# measured on the previous hop; the sweep (26)-(27) moves the foot through the CG
# print relative to the CG of (17) (sweep_frame: cg); the sweeping servo (1) damps
# the tracking-error rate of (26)-(27) (sweep_rate_ff); K3 damps the whole-system
# rotation rate.
# Speed: the ballistic (flight) speed of the hopper is 0.750 m/s, the stride mean
# 0.737 (each touchdown stops the foot: -0.045 m/s, regained in stance).  (27) as
# printed (sweep_frame: hip) runs at 0.69: it sweeps the hip, and the CG falls
# 0.04 m behind the hip in every stance (test_fig10_printed_hip_sweep_runs_slow).
# Smallest documented change: theta2_d_adapt = 0.3 (the printed gains are kept).  With
# theta2_d fixed at 0 (as printed) the body leans back 0.08 rad on average and |theta2|
# peaks at 0.14 rad, against the paper's "within 0.1 rad of vertical": with K2 = 0.1
# m/rad the lean itself supplies the few-mm placement offset from the CG-print centre
# that zero net tipping needs (test_figures.py::test_fig10_printed_gains_lean_back).
# Here theta2_d moves each hop by -0.3 x the last hop's mean body angle, the rule
# the paper gives for Method 3 (eq. 29: "selected on each hop to make the average
# body angle zero"; of Method 1: "theta2_d is also manipulated during translations"),
# applied through the K2 term of (18): the offset then comes from theta2_d, and the
# body stays within 0.063 rad over t = 8-20 s.  0.15-0.5 all keep it within 0.08;
# Method 3's gain of 1 over-corrects here (the body answers a theta2_d change over
# several hops, the 0.3 Hz oscillation) and oscillates to 0.3 rad.
scenario:
  description: "Fig. 10 -- 0.75 m/s, Method 2, K1 = 0.2, K2 = 0.1, K3 = 0.1, theta2_d adapted per hop"
  duration: 20.0
  params: hopper.yaml
  set:
    control.method: 2
    control.K1: 0.2
    control.K2: 0.1
    control.K3: 0.1
    control.theta2_d_adapt: 0.3
  initial:
    rest: 1
  schedule:
    - {t: 1.0, speed: 0.75}
