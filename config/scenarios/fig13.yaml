# Fig. 13: Method 3 (servo attitude) through the speed steps of Fig. 11, the printed
# gains K1 = 0.15, K2 = K3 = 0, dx_max = 0.5.
# Reading: Method 3 places the foot "as before using (18), (24), and (25)", so the
# CG print is eq. (24)'s x2' T_st from the actual speed (control.method3_print:
# actual); eq. (28) "replaces (24)" for Method 2 only.  With (28) the CG print
# already moves the foot by x'_d T_st / 2 and the printed 0.15 runs away
# (test_figures.py::test_fig13_compromise_print_runs_away).
scenario:
  description: "Fig. 13 -- Method 3, 0 -> 1 -> 2 -> 0 m/s, K1 = 0.15, K2 = K3 = 0"
  duration: 40.0
  params: hopper.yaml
  set:
    control.method: 3
    control.K1: 0.15
    control.K2: 0.0
    control.K3: 0.0
    control.dx_max: 0.5
  initial:
    rest: 1
  schedule:
    - {t: 5.0, speed: 1.0}
    - {t: 15.0, speed: 2.0}
    - {t: 27.0, speed: 0.0}
