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
# Known deviation (test_figures.py::test_fig10_attitude_paper_claim, xfail): the
# body leans back 0.08 rad on average and |theta2| peaks at 0.14 rad ("within
# 0.1 rad" in the paper): with the printed K2 = 0.1 m/rad the lean is what supplies
# the few-mm placement offset that zero net tipping needs.  No documented reading
# fixes it.
scenario:
  description: "Fig. 10 -- 0.75 m/s, Method 2, K1 = 0.2, K2 = 0.1, K3 = 0.1"
  duration: 20.0
  params: hopper.yaml
  set:
    control.method: 2
    control.K1: 0.2
    control.K2: 0.1
    control.K3: 0.1
  initial:
    rest: 1
  schedule:
    - {t: 1.0, speed: 0.75}
