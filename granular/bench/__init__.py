"""Benchmarks, printed and never asserted: `granular bench <what>`.

step.py: per-phase step times on a settled pile, and the cost of friction and of each effect;
solvers.py: FCLIB problems and the work-precision study; common.py: what both use (a step
solver by name, a stand-in that does not solve).
"""
from .common import STEP_SOLVERS, NoSolve, make_solver
from .step import EFFECTS, effect_pile, effects_benchmark, friction_cost_benchmark, \
    step_benchmark
from . import solvers, step


def register_bench(sub) -> None:
    step.register_bench(sub)
    solvers.register_bench(sub)


__all__ = ["STEP_SOLVERS", "NoSolve", "make_solver", "EFFECTS", "effect_pile",
           "effects_benchmark", "friction_cost_benchmark", "step_benchmark", "register_bench"]
