"""Time steppers."""
from .settings import StepSettings
from .stepper import Simulation, StepStats, SimulationError

__all__ = ["Simulation", "StepSettings", "StepStats", "SimulationError"]
