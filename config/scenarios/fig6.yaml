# Fig. 6: foot placement (Method 1) corrects a 0.5 rad body attitude error.  Gravity
# is off until t = 1 s, then hopping begins.
# Deviation: K1 = 0.25 instead of the printed 0.05.  Method 1 has no CG-print term,
# so the K1 term alone must put the foot ahead of the CG by ~x2' T_st / 2 for the
# speed to settle: K1 must exceed T_st/2 ~ 0.2 s (measured stance ~0.40 s).  The
# printed 0.05 lets the speed run away and the hopper falls within ~3 hops
# (test_figures.py::test_printed_gains_fail[fig6]); 0.2 and 0.3 do not settle
# either, 0.25 corrects the error in ~5 s.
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
