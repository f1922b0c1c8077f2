"""granular: nonsmooth granular dynamics by Anitescu's optimization-based time stepping."""
from .scene import Scene, Material, lattice_pack, random_pack, settled_pile
from .model import Model, Walls
from .state import State
from .integrate import Simulation, StepSettings, StepStats, SimulationError
from .qp import OSQPSolver
from .qp.osqp_solver import OSQPSettings

__all__ = ["Scene", "Material", "lattice_pack", "random_pack", "settled_pile", "Model",
           "Walls", "State", "Simulation", "StepSettings", "StepStats", "SimulationError", "OSQPSolver",
           "OSQPSettings"]
__version__ = "0.1.0"
