"""The per-step contact QP (eq. 16): assembly and solvers."""
from .assembly import ContactQP, QPAssembler, dense_reference
from .solver import Solver, SolveResult, SolveStatus
from .osqp_solver import OSQPSolver, kkt_residual
from .dual_solver import DualSolver, DualSettings, check_threads, contact_residuals
from .conic_solver import ClarabelSolver, ClarabelSettings
from .osqp_solver import OSQPSettings
from .gauss_seidel import GaussSeidelSolver, GaussSeidelSettings
from .interior_point import InteriorPointSolver, InteriorPointSettings

SOLVERS = {"osqp": (OSQPSolver, OSQPSettings), "dual": (DualSolver, DualSettings),
           "clarabel": (ClarabelSolver, ClarabelSettings),
           "gauss_seidel": (GaussSeidelSolver, GaussSeidelSettings),
           "interior_point": (InteriorPointSolver, InteriorPointSettings)}


def solver_by_name(name: str, tolerance: float | None = None,
                   max_iterations: int | None = None, *, dim: int | None = None,
                   cone: str = "polyhedral", threads: int = 1, step_size: float | None = None,
                   friction_tolerance: float | None = None, rolling: bool = False):
    """A step solver by its config name; None keeps that solver's default setting. "auto"
    picks by the scene's dimension, cone and whether it has rolling resistance (qp/auto.py),
    so it needs dim, and its 3D
    exact-cone tolerances follow the step size h (None: the shaken-bed study's). threads: for
    a solver with threaded kernels (the dual solver's block form), how many;
    friction_tolerance: the dual solver's (DualSettings); others ignore both."""
    if name == "auto":
        if dim is None:
            raise ValueError("solver 'auto' chooses by the scene: give dim")
        from .auto import auto_solver
        solver = auto_solver(dim, cone, tolerance, max_iterations, step_size,
                             friction_tolerance, rolling)
    elif name not in SOLVERS:
        raise ValueError(f"unknown solver {name!r}; one of: auto, {', '.join(SOLVERS)}")
    else:
        kind, settings = SOLVERS[name]
        given = dict(tolerance=tolerance, max_iterations=max_iterations)
        if hasattr(settings, "friction_tolerance"):
            given["friction_tolerance"] = friction_tolerance
        solver = kind(settings(**{k: v for k, v in given.items() if v is not None}))
    if hasattr(solver.settings, "threads"):
        check_threads(threads)
        solver.settings.threads = threads
    return solver

__all__ = ["ContactQP", "QPAssembler", "dense_reference", "OSQPSolver", "Solver", "SolveResult",
           "SolveStatus",
           "kkt_residual", "DualSolver", "DualSettings", "contact_residuals",
           "ClarabelSolver", "ClarabelSettings", "OSQPSettings", "GaussSeidelSolver",
           "GaussSeidelSettings", "InteriorPointSolver", "InteriorPointSettings", "SOLVERS",
           "solver_by_name"]
