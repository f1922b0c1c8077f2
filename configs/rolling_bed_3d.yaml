# 3D bed with rolling resistance: 500 glass spheres (radii 2.5-3 mm) in an open box 5 x 5 cm,
# every pair with mu = 0.5 and rolling friction mu_r = 0.2 mm (YADE's eta_r = mu_r / R ~ 0.07),
# shaken vertically at 10 Hz with Gamma = 2 after 0.2 s of settling, 150 steps of h = 2 ms.
# Rolling resistance needs the polyhedral cone (8 sliding x 4 rolling rows a contact,
# effects/rolling.py); docs/solvers.md "What accuracy costs with rolling resistance" times it.
dim: 3
materials:
  - {name: default, friction: 0.5, density: 2500.0, rolling_friction: 0.0002}
bodies:
  - kind: lattice
    count: 500
    size: {distribution: uniform, min: 0.0025, max: 0.003}
container: {kind: box, lower: [0.0, 0.0, 0.0], upper: [0.05, 0.05, 0.3], open_top: true}
drive: {kind: sinusoidal, direction: vertical, gamma: 2.0, frequency: 10.0}
settle: {duration: 0.2}
run:
  step_size: 0.002
  duration: 0.3
  cone: polyhedral
  # auto: the dual solver at 1e-5 (the rolling study's knee); 3e-3 reads all but the packing
  # fraction's third decimal for ~17x less
  solver: {name: auto}
output: {frame_interval: 0.05}
