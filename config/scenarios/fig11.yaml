# Fig. 11: Method 2 through speed steps 0 -> 1 -> 2 -> 0 m/s, the paper's gains.
# Needs the readings of config/hopper.yaml: dx_max limits the speed error in the K1
# term as in eq. (28) (limit_k1_error), the sweeping servo damps the tracking-error
# rate (sweep_rate_ff), the sweep runs in the CG frame (sweep_frame: cg), T_st
# measured.  Steady speeds 0.984 and 1.974 m/s (printed (27): 0.923, 1.850; see
# fig10.yaml); the body excursion at 2 m/s is ~0.34 rad ("about 0.3 rad").
scenario:
  description: "Fig. 11 -- Method 2, 0 -> 1 -> 2 -> 0 m/s, dx_max = 0.45 m/s"
  duration: 40.0
  params: hopper.yaml
  set:
    control.method: 2
    control.K1: 0.2
    control.K2: 0.1
    control.K3: 0.1
    control.dx_max: 0.45
  initial:
    rest: 1
  schedule:
    - {t: 5.0, speed: 1.0}
    - {t: 15.0, speed: 2.0}
    - {t: 27.0, speed: 0.0}
