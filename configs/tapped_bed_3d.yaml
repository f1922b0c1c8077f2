# 3D tapped bed with restitution: 2000 glass spheres (radii 2-4 mm) at high friction (mu = 1,
# e = 0.5) in an open box 8 x 8 cm, settled 0.3 s, then tapped at Gamma = 3: one 10 Hz sine
# period of the box, then 0.1 s at rest, repeated; 1000 steps of h = 4 ms. Each tap's first
# step is an impact of the whole bed on a floor jumping to 0.47 m/s, solved in restitution's
# three stages (docs/effects.md): before the fifteenth session the correction stage was held
# to the expansion's kick (25-33 m/s) instead of the step's speeds and the run stopped at
# t = 1.70 s on an overlap of 19 % of a radius.
dim: 3
materials:
  - {name: default, friction: 1.0, density: 2500.0, restitution: 0.5}
bodies:
  - kind: lattice
    count: 2000
    size: {distribution: uniform, min: 0.002, max: 0.004}
container: {kind: box, lower: [0.0, 0.0, 0.0], upper: [0.08, 0.08, 0.4], open_top: true}
drive: {kind: tapping, direction: vertical, gamma: 3.0, frequency: 10.0, pause: 0.1}
settle: {duration: 0.3}
effects: {restitution: true}
run:
  step_size: 0.004
  duration: 4.0
  cone: exact
  # auto: the dual solver at 3e-3 x (1/300 s) / h = 2.5e-3
  solver: {name: auto}
output: {frame_interval: 0.1}
