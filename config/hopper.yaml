# hopper_sim parameters: a ROS 2 params file.
#   ros2 run hopper_sim sim --ros-args --params-file config/hopper.yaml
#   hopper run config/hopper.yaml            (headless, same file)
# Units: SI. Defaults: Raibert & Brown 1984, Appendix II, unless marked (choice).
/**:
  ros__parameters:
    model:            # shared by sim and controller: one source of truth
      M1: 1.0         # kg, leg mass
      M2: 10.0        # kg, body mass
      I1: 1.0         # kg m^2
      I2: 10.0        # kg m^2
      r1: 0.5         # m, foot to leg CG
      r2: 0.4         # m, hip to body CG
      k0: 1.0         # m, leg spring rest length
      K_L: 1000.0     # N/m, leg spring
      K_L2: 100000.0  # N/m, mechanical stop
      B_L2: 125.0     # N s/m, mechanical stop damping
      K_G: 10000.0    # N/m, ground (x and y)
      B_G: 75.0       # N s/m, ground damping
      g: 9.81         # m/s^2
    actuator:         # (choice: the paper gives none of these)
      chi_min: 0.02   # m, shortest (flight) length, > 0 as the paper requires
      chi_max: 0.20   # m; running needs it: Fig. 12's accelerating stances reach 0.15
                      # (0.08 gives Fig. 2's multi-hop start but Figs. 11, 12 fall)
      accel: 200.0    # m/s^2, |chi''| = 2k of eq. (2)
      tau_max: 2000.0 # N m, hip motor limit: the sim saturates here, the controller clamps
    safety:           # (choice) watchdogs and the safe output, sim and controller
      state_timeout: 0.005    # s, controller: no state this long -> safe output (0: off)
      command_timeout: 0.01   # s, sim (realtime): no command this long -> its safe command
      safe_repeat: 0.01       # s, controller: safe output repeated this often meanwhile
      Kp_safe: 1800.0         # N m/rad, safe servo in stance: body upright
      Kv_safe: 200.0          # N m s/rad
      Kp_safe_flight: 200.0   # N m/rad, safe hold in flight: leg in line (soft: the e-stop's
      Kv_safe_flight: 30.0    # N m s/rad  answers are a round trip late; stable to ~48 ms)
      upright_max: 1.2        # rad, past this |theta1| or |theta2| (a fall): passive hip
      diag_period: 1.0        # s, /diagnostics period (and at once on a change)
      log_quiet: 1.0          # s, faults closer than this: one burst, logged once

sim:
  ros__parameters:
    integrator:
      rate_hz: 1000.0   # Hz, output and control rate
      method: rk6       # Butcher's 7-stage order 6 (rk4: the classical)
      substeps: 1       # Runge-Kutta steps per tick (1 ms)
      stop_refine: 2    # on the mechanical stop 2x shorter (0.5 ms): its ringing after
                        # lift-off is the run's truncation error (hopper bench --batch)
      event_tol: 1.0e-12
      max_energy: 100000.0

controller:
  ros__parameters:
    control:
      method: 2             # 1 foot placement, 2 leg sweeping, 3 servo attitude
      K1: 0.2               # s
      K2: 0.1               # m/rad
      K3: 0.1               # m s/rad
      dx_max: 0.45          # m/s, eq. (28)
      method3_print: actual # method 3: CG print x2' T_st, eq. (24); 'compromise': eq. (28)
      limit_k1_error: true  # methods 2, 3: K1 speed error clipped to +-dx_max as in eq. (28)
      k3_rate: system       # K3 of eq. (18) damps the whole-system rotation rate
      sweep_rate_ff: true   # method 2: servo (1) damps the tracking-error rate of (26)-(27)
      sweep_frame: cg       # method 2: sweep the foot through the CG print re the CG of (17)
      theta2_d: 0.0
      theta2_d_adapt: 0.0   # methods 1, 2: per-hop theta2_d correction (0 = fixed, as printed)
      attitude_adapt: 1.0
      Kp_stance: 1800.0
      Kv_stance: 200.0
      Kp_flight: 1200.0
      Kv_flight: 60.0
      Kp_attitude: 1800.0
      Kv_attitude: 200.0
      position_control: false
      K_pos: 0.3            # 1/s, K of eq. (23) (printed sign)
      dx_pos_max: 0.3       # m/s, x'_2d,max of eq. (23)
      retract: liftoff
      descent: active
      fall_detect: true     # (choice) latch the safe output on a sensed fall, until reset
      fall_theta2: 1.2      # rad, |theta2| beyond this is a fall (figures stay below 0.6)
      fall_hip: 0.3         # m, hip height below this is a fall (Fig. 5 reaches 0.44)
      height: 0.4           # m, H of Appendix II, at the foot
      speed: 0.0
      position: 0.0
    limits:                 # (choice) setpoints beyond these are clamped; beyond
      speed_max: 2.5        # m/s     absurd_factor x the limit, rejected
      height_min: 0.0       # m
      height_max: 1.0       # m
      position_max: 1000.0  # m (rejected beyond)
      absurd_factor: 100.0
