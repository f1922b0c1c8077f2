# How the 2D Brazil nut's rise time depends on shaking strength and friction: 2 x 2 runs of
# 150 s (75 shakes at 0.5 Hz), long enough for the intruder to surface at every point
# (rise times: A = 3 m: 97 s at mu 0.5, 41 s at mu 0.7; A = 4 m: 39 s and 20 s).
# granular sweep configs/sweeps/brazil_nut_2d.yaml                (serial)
# mpiexec -n 2 granular sweep configs/sweeps/brazil_nut_2d.yaml   (two ranks)
base: ../brazil_nut_2d.yaml
parameters:
  drive.amplitude: [3.0, 4.0]          # Gamma = A (2 pi f)^2 / g = 3.0, 4.0
  materials.0.friction: [0.5, 0.7]
set: [run.duration=150.0, output.vtk=false, output.plots=false]
observables: [rise_time, final_intruder_height, final_bed_height, packing_fraction]
