"""What the benchmarks share: a step solver by name, or a stand-in that does not solve."""
from __future__ import annotations

import numpy as np

from ..qp import SOLVERS, solver_by_name
from ..qp.solver import SolveResult, SolveStatus


class NoSolve:
    """Stands in for a solver when only neighbor search and assembly are timed: the state
    keeps its velocities (the pile stays as built), the QP is built but not solved."""

    name = "none"
    cones = ("polyhedral", "exact")

    def solve(self, qp, warm_x, warm_impulse):
        return SolveResult(x=warm_x, impulse=np.zeros(qp.n_rows), iterations=0,
                           status=SolveStatus.SOLVED, detail="not solved (timing only)")

    def reset(self):
        pass


# dual_csc: the dual solver on the CSC path everywhere (DualSolver(blocks=False): the exact
# cone's iteration before its block form and preconditioner), the baseline those are measured
# against side by side
STEP_SOLVERS = ("auto", *SOLVERS, "dual_csc", "none")


def make_solver(name, tolerance=None, max_iterations=None, dim=3, cone="exact",
                rolling=False):
    """A stepper solver by name (or the no-solve stand-in; auto: the one qp/auto.py picks
    for dim, cone and rolling resistance); tolerance or max_iterations None keeps each
    solver's default."""
    if name == "none":
        return NoSolve()
    if name not in STEP_SOLVERS:
        raise ValueError(f"--solver must be one of: {', '.join(STEP_SOLVERS)} (got {name!r})")
    if name == "dual_csc":
        solver = solver_by_name("dual", tolerance, max_iterations)
        solver.settings.blocks = False
        return solver
    return solver_by_name(name, tolerance, max_iterations, dim=dim, cone=cone,
                          rolling=rolling)
