# Fig. 6: foot placement (Method 1) corrects a 0.5 rad body attitude error.  Gravity
# is off until t = 1 s, then hopping begins.
# Deviation: K1 = 0.25 instead of the printed 0.05.  Method 1 has no CG-print term,
# so the K1 term alone must put the foot ahead of the CG by ~x2' T_st / 2 for the
# speed to settle: K1 must exceed T_st/2 ~ 0.2 s (measured stance ~0.40 s).  The
# return map's multipliers settle it (hopper stability fig6 --sweep
# control.K1=0:0.6:31, docs/figures/fig06_spectral_radius.png): with K2 = 0.3, K3 =
# 0.1 the gait in place is stable only for 0.188 < K1 < 0.306 s; at the printed 0.05
# a complex pair has |.| = 1.60 (an oscillation growing 60 % per hop: the hopper
# falls within ~3 hops, test_figures.py::test_printed_gains_fail_fig6); at K1 = 0.05
# no K3 in 0-1 (least 1.45) nor K2 in 0-1.5 (least 1.39) makes it stable.  0.2 and 0.3
# settle slowly (0.93, 0.94 per hop); 0.25 (0.65 per hop) corrects the error in ~5 s.
scenario:
  description: "Fig. 6 -- 0.5 rad initial body angle, gravity on at t = 1 s, Method 1"
  duration: 12.0
  params: hopper.yaml
  set:
    control.method: 1
    control.K1: 0.25
    control.K2: 0.3
    control.K3: 0.1
    model.g: 0.0
  initial:
    drop: 0.3
    theta2: 0.5
  schedule:
    - {t: 1.0, set: {model.g: 9.81}}
