"""Post-processing of a run directory, from its `trajectory.h5` alone (layout: docs/design.md,
"Contracts"): matplotlib plots and pyvista renders, over the observables of granular.observables
(intruder height and rise time, segregation index, packing fraction, kinetic energy), which it
re-exports.

    from postprocess import load_trajectory, rise_time, plot_summary
    trajectory = load_trajectory("runs/brazil_nut_2d-...")
    print(rise_time(trajectory))
"""
from granular.observables import (bed_height, floor_height, heights, intruder_height,
                                  intruder_index, kinetic_energy, packing_fraction, rise_time,
                                  segregation_index, size_classes, surface_height)
from .trajectory import Trajectory, load_trajectory
from .plots import plot_summary

__all__ = ["Trajectory", "load_trajectory", "bed_height", "floor_height", "heights",
           "intruder_height", "intruder_index", "kinetic_energy", "packing_fraction",
           "rise_time", "segregation_index", "size_classes", "surface_height", "plot_summary"]
