# Fig. 2 (and Figs. 3, 4 from its steady part): vertical hopping from rest.
scenario:
  description: "Fig. 2 -- start from rest, pump to H = 0.4 m at the foot, hop in place"
  duration: 10.0
  params: hopper.yaml
  set:
    control.height: 0.4
    control.speed: 0.0
  initial:
    rest: 1          # standing still in static equilibrium on the ground
