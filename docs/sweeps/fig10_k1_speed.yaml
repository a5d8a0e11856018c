# The issue's example: Fig. 10's Method 2 gait, K1 against the speed setpoint it
# accelerates to at t = 1 s (the grid speed replaces the scenario's 0.75 m/s).
#   hopper sweep docs/sweeps/fig10_k1_speed.yaml --out runs/fig10_k1_speed --workers 2
sweep:
  description: "Fig. 10 (Method 2): K1 against the speed setpoint, 20 s a point"
  scenario: fig10
  duration: 20.0
  grid:
    control.K1: [0.1, 0.15, 0.2, 0.25, 0.3]
    control.speed: {start: 0.25, stop: 2.0, num: 8}
  metrics: [speed_error, max_abs_theta2, apex_height_error, t_fall]
