"""`run.solver.name: auto`: the solver for a scene's dimension, size and cone, by rules
measured side by side (docs/solvers.md, "Choosing a solver"; `granular bench step` and
scripts/bench_gauss_seidel.py reproduce the numbers).

* polyhedral cone (eq. 16), 2D or 3D: the dual solver (APGD). On settled piles of 200 and
  1000 bodies it took 0.3 / 1.2 ms a step in 2D (OSQP 6.1 / 31.8 ms, Gauss-Seidel 0.8 /
  13.9 ms) and 15.5 / 175 ms in 3D (OSQP 56 / 763 ms, Gauss-Seidel 21 / 180 ms: the eight
  nearly parallel facet rows of a contact make its local solve iterative).
* exact cone (eq. 18), 3D: Gauss-Seidel, whose local solve on the circular cone is closed
  form; on issue 11's 1000-sphere bed it needs a few sweeps at rest (docs/solvers.md).
* exact cone, 2D: the dual solver (the 2D exact cone is the two-facet polyhedral one).

The factory returns the chosen solver itself (its name is the real solver's, so log.jsonl
says which one ran).
"""
from __future__ import annotations


def auto_choice(dim: int, cone: str) -> str:
    """The solver name `auto` stands for."""
    if cone == "exact" and dim == 3:
        return "gauss_seidel"
    return "dual"


def auto_solver(dim: int, cone: str, tolerance: float | None = None,
                max_iterations: int | None = None):
    from . import solver_by_name
    return solver_by_name(auto_choice(dim, cone), tolerance, max_iterations)
