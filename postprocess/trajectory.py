"""Reading `trajectory.h5` into memory: granular.io.hdf5 owns the format, its writer and this
reader (docs/design.md, "Contracts")."""
from granular.io.hdf5 import TRAJECTORY_NAME, Trajectory, read_trajectory as load_trajectory

__all__ = ["TRAJECTORY_NAME", "Trajectory", "load_trajectory"]
