# Fig. 12: standing start to about 2.2 m/s in 10 s, Method 2 (the cartoon), the
# Fig. 11 gains and readings.  Reaches ~2.05 m/s (speeds run ~8 % below x'_d with
# Method 2 in this model, see fig10.yaml).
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
