# The paper's Brazil-nut case (Anitescu 2005, sec. 10.2): 200 small disks and one large
# (3x their diameter), mu = 0.5 at every contact, a vertically shaken box, steps of
# h = 0.1 s, eps = 0.4. The paper leaves the box and the drive open: a box 16 small
# diameters wide, shaken at 0.5 Hz (20 steps a shake) with amplitude 3 m, Gamma = 3.
# The paper ran 750 steps (75 s); here the intruder surfaces after ~48 shakes (97 s: no
# disk is pushed into another since the stepper rechecks its contacts, docs/benchmarks.md),
# so the run is 1200 steps.
dim: 2
materials:
  - {name: default, friction: 0.5, density: 1.0}
bodies:
  - kind: single            # the intruder, at the bottom centre
    position: [8.0, 1.5]
    radius: 1.5
  - kind: lattice           # the bed, rows from the floor up, around the intruder
    count: 200
    size: {distribution: uniform, min: 0.4, max: 0.5}
container:
  kind: box
  lower: [0.0, 0.0]
  upper: [16.0, 30.0]
  open_top: true
drive:
  kind: sinusoidal
  direction: vertical
  amplitude: 3.0
  frequency: 0.5
run:
  step_size: 0.1
  duration: 120.0
  epsilon: 0.4
output:
  frame_interval: 0.5
