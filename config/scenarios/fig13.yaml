# Fig. 13: Method 3 (servo attitude) through the speed steps of Fig. 11.
# Deviation: K1 = 0.35 instead of the printed 0.15.  With Method 3 foot placement
# alone controls speed; the CG-print term of (25) already moves the foot by
# x'_d T_st / 2 (T_st ~ 0.40 s measured), so the speed feedback is net positive only
# for K1 > ~T_st/2 = 0.2 s: the printed 0.15 runs away (goes backwards at first;
# test_figures.py::test_printed_gains_fail[fig13]).  0.35 is the smallest value that
# keeps both plateaus within 10 % with the paper's theta2_d rule (29) kept
# (0.25-0.3 run 12-25 % fast at 1 m/s with it; 0.4 falls).
scenario:
  description: "Fig. 13 -- Method 3, 0 -> 1 -> 2 -> 0 m/s, K1 = 0.35 (printed 0.15), K2 = K3 = 0"
  duration: 40.0
  params: hopper.yaml
  set:
    control.method: 3
    control.K1: 0.35
    control.K2: 0.0
    control.K3: 0.0
    control.dx_max: 0.5
  initial:
    rest: 1
  schedule:
    - {t: 5.0, speed: 1.0}
    - {t: 15.0, speed: 2.0}
    - {t: 27.0, speed: 0.0}
