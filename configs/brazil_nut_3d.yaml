# 3D Brazil nut: 1000 small glass spheres (1 cm diameter, radii 4.5-5 mm) and one intruder of
# 3x their diameter at the bottom of an open box 12 x 12 cm, shaken vertically at 5 Hz with
# Gamma = A (2 pi f)^2 / g = 2 (A = 2 cm), 20 steps of h = 10 ms per shake, 100 shakes.
dim: 3
materials:
  - {name: default, friction: 0.5, density: 2500.0}
bodies:
  - {kind: single, position: [0.06, 0.06, 0.015], radius: 0.015}
  - kind: lattice
    count: 1000
    size: {distribution: uniform, min: 0.0045, max: 0.005}
container: {kind: box, lower: [0.0, 0.0, 0.0], upper: [0.12, 0.12, 0.3], open_top: true}
drive: {kind: sinusoidal, direction: vertical, gamma: 2.0, frequency: 5.0}
settle: {duration: 0.2}
run:
  step_size: 0.01
  duration: 20.0
  epsilon: 0.003
  cone: exact
  # auto: the dual solver at 1e-3 for this h, the knee of the 1000-sphere accuracy study
  # (3e-3 at its h = 1/300 s, tighter in proportion for longer steps: docs/solvers.md)
  solver: {name: auto}
output: {frame_interval: 0.05}
