# Fig. 12: standing start to about 2.2 m/s in 10 s, Method 2 (the cartoon), the
# Fig. 11 gains and readings.  At ~2.15-2.2 m/s from t ~ 5 s on (mean 2.18 over
# t = 8-12 s; printed (27): 2.04, see fig10.yaml).  The accelerating stances need
# up to 0.15 m of actuator (test_figures.py::test_short_stroke_cannot_run_at_2_2).
scenario:
  description: "Fig. 12 -- standing start, accelerate to 2.2 m/s, Method 2"
  duration: 12.0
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
    - {t: 1.0, speed: 2.2}
