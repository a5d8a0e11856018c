# Fig. 5: the 80 s height sequence.  The paper's "H" here is the hip elevation at
# TOP (the top curve; Appendix II's H = 0.4 m at the foot is a hip at 1.42 m), so
# the schedule uses hip_height = H + k0 + chi_min.  The descent at t = 45 is actively
# damped (shorten at BOTTOM), the one at t = 65 passive (no thrust, losses only).
scenario:
  description: "Fig. 5 -- hip height steps 1.7, 2.0, 1.6, 1.9, 1.4 (active), 1.9, 1.4 (passive)"
  duration: 80.0
  params: hopper.yaml
  set:
    control.height: 0.4
  initial:
    rest: 1
  schedule:
    - {t: 9.0, hip_height: 1.7}
    - {t: 15.0, hip_height: 2.0}
    - {t: 25.0, hip_height: 1.6}
    - {t: 35.0, hip_height: 1.9}
    - {t: 45.0, hip_height: 1.4, set: {control.descent: active}}
    - {t: 55.0, hip_height: 1.9}
    - {t: 65.0, hip_height: 1.4, set: {control.descent: passive}}
