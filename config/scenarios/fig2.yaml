# Fig. 2 (and Figs. 3, 4 from its steady part): vertical hopping from rest.
# With the default stroke (chi 0.02-0.20 m) the first pump reaches H; the paper's
# "a number of cycles" needs a stroke of ~0.06 m (actuator.chi_max: 0.08), which
# running at 2 m/s cannot live with (test_figures.py::test_short_stroke_*).
scenario:
  description: "Fig. 2 -- start from rest, pump to H = 0.4 m at the foot, hop in place"
  duration: 10.0
  params: hopper.yaml
  set:
    control.height: 0.4
    control.speed: 0.0
  initial:
    rest: 1          # standing still in static equilibrium on the ground
