"""`run.solver.name: auto`: the solver for a scene's dimension and cone, by rules measured side
by side (docs/solvers.md, "Choosing a solver" and "What accuracy costs on the shaken 3D bed";
`granular bench step` and `granular bench accuracy` reproduce the numbers).

* polyhedral cone (eq. 16), 2D or 3D: the dual solver (APGD) at relative tolerance 1e-5
  unless the config sets one, a decade inside the flat part of the work-precision study
  (docs/solvers.md, "Work-precision": at fixed h, 1e-4, 1e-6 and 1e-8 give the same
  observables to 2-3 digits, 1e-2 is visibly worse); since 2026-12-18 also the dual solver's
  own default. Its former 1e-6 asked a 2D bed under a 1000x heavier disk for contact
  velocities to 1e-8 m/s, which APGD did not reach in 30000 iterations (Clarabel's own
  answer reads 1.3e-5 on that measure, OSQP's 2.0e-6); at 1e-4 the disks at rest keep
  6.4e-6 m/s ("Choosing a solver"). On settled
  piles of 200 and 1000 bodies it took 0.3 / 1.2 ms a step in 2D (OSQP 6.1 / 31.8 ms,
  Gauss-Seidel 0.8 / 13.9 ms) and 15.5 / 175 ms in 3D (OSQP 56 / 763 ms, Gauss-Seidel
  21 / 180 ms: the eight nearly parallel facet rows of a contact make its local solve
  iterative); since 2026-12-21 the 3D facets run on the block passes (the facet form,
  docs/solvers.md), 2.2-2.5x faster per solve than those CSC figures' path.
* exact cone (eq. 18), 2D: the same (the 2D exact cone is the two-facet polyhedral one).
* exact cone, 3D: the dual solver at relative tolerance 1e-3 unless the config sets one: the
  knee of the shaken-bed study, where packing fraction, intruder height and penetration are
  within what a user reads. Since its block form and block-Jacobi preconditioner (issue 11)
  it stops on the same relative residual, so the knee keeps its meaning, and it costs 2.5x
  less per iteration and 1.6x fewer iterations on the shaken bed than the CSC iteration the
  study measured. Gauss-Seidel plateaus near 3e-3 once the bed is shaken: it ended a fifth
  of the study's steps at its sweep cap, and 8 of the first 55 steps of the 3D Brazil nut
  went to the Clarabel fallback, so auto does not choose it; it stays available by name.

The factory returns the chosen solver itself (its name is the real solver's, so log.jsonl
says which one ran).
"""
from __future__ import annotations

# the knee tolerances of the dual solver (docs/solvers.md): 3D exact-cone beds (the
# shaken-bed study), everything else (the Brazil-nut work-precision study, 2D and 3D facets)
EXACT_3D_TOLERANCE = 1e-3
TOLERANCE = 1e-5


def auto_choice(dim: int, cone: str) -> tuple[str, float | None]:
    """The solver name `auto` stands for, and the tolerance it uses when the config gives
    none (None: the solver's own default)."""
    if cone == "exact" and dim == 3:
        return "dual", EXACT_3D_TOLERANCE
    return "dual", TOLERANCE


def auto_solver(dim: int, cone: str, tolerance: float | None = None,
                max_iterations: int | None = None):
    from . import solver_by_name
    name, knee = auto_choice(dim, cone)
    return solver_by_name(name, knee if tolerance is None else tolerance, max_iterations)
