# Fig. 10: running at 0.75 m/s with leg sweeping (Method 2), the paper's gains.
# Readings (config/hopper.yaml, README "Control: readings and deviations"): T_st is
# measured on the previous hop; the sweeping servo (1) damps the tracking-error rate
# of (26)-(27) (sweep_rate_ff); K3 damps the whole-system rotation rate.
# Known deviation (test_figures.py::test_fig10_paper_claim, xfail): the stride-mean
# speed settles at ~0.69 m/s (0.92 x'_d: the sweep regulates the *hip* speed in
# stance; leg mass, the foot's touchdown impact and the body's counter-rotation
# leave the CG 8 % slower) and |theta2| peaks at ~0.12 rad (0.06 rad mean lean +
# the 0.3 Hz oscillation the paper reports).  No documented reading fixes both.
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
