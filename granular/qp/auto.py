"""`run.solver.name: auto`: the solver for a scene's dimension and cone, by rules measured side
by side (docs/solvers.md, "Choosing a solver" and "What accuracy costs on the shaken 3D bed";
`granular bench step` and `granular bench accuracy` reproduce the numbers).

* 3D without rolling resistance, either cone: the dual solver at relative tolerance
  3e-3 x min(1, h_study / h) unless the config sets one (h_study = 1/300 s, the shaken-bed
  study's step): the knee of that study, where packing fraction, intruder height and
  penetration are within what a user reads. On the exact cone (eq. 18) 3e-3 at h_study since
  2026-12-22 (1e-3 before, when the knee rule let one run's lucky energy error set it); on
  the 8 facets (eq. 16) the same 3e-3 since 2026-12-24 (fourteenth session; 1e-5 before,
  the Brazil-nut study's figure): 12.3 s per simulated second against 166 s at 1e-5, the
  packing fraction 6.6-8.4e-4 off the exact cone's reference from 3e-3 down to 1e-5 (the
  facets' own error), the penetration 2.6 um. A velocity error closes contacts by h times
  it a step, so a longer step needs a tighter solve for the same penetration: the exact
  cone's bed at h = 1/150 s has its knee at 1.5e-3 (3e-3 overlaps by 5.8 um, past the 5 um
  reading), and the 3D Brazil-nut preset (h = 10 ms) keeps 1e-3, at which its largest
  overlap is 0.2 % of a radius (3e-3: 0.6 %). Shorter steps keep the study's 3e-3: no study
  measured looser tolerances there.
  Since its block form and block-Jacobi preconditioner (issue 11) the exact cone's
  iteration stops on the same relative residual, so the knee keeps its meaning, and it
  costs 2.5x less per iteration and 1.6x fewer iterations on the shaken bed than the CSC
  iteration the study measured.
  On the exact cone the friction rows at EXACT_3D_FRICTION_FACTOR = 3x that tolerance unless
  the config sets friction_tolerance (since 2026-12-22, seventh session): the friction rows
  converge last, and at 3x the shaken bed's observables stay within their readings at the
  same knee, for a median of 43 instead of 67.5 iterations a step (docs/solvers.md, "The
  friction rows' tolerance").
  On settled 3D piles of 200 and 1000 bodies on the facets (at 1e-5) the dual solver took
  15.5 / 175 ms a step (OSQP 56 / 763 ms, Gauss-Seidel 21 / 180 ms: the eight nearly
  parallel facet rows of a contact make its local solve iterative), on the CSC path the
  facets have since left for the block passes (2.2-2.5x faster a solve).
  Gauss-Seidel plateaus near 3e-3 once the bed is shaken: it ended a fifth of the study's
  steps at its sweep cap, and 8 of the first 55 steps of the 3D Brazil nut went to the
  Clarabel fallback, so auto does not choose it; it stays available by name.
* 2D, either cone (the 2D exact cone is the two-facet polyhedral one): the dual solver
  (APGD) at relative tolerance 1e-5 unless the config sets one, a decade inside the flat
  part of the work-precision study (docs/solvers.md, "Work-precision": at fixed h, 1e-4,
  1e-6 and 1e-8 give the same observables to 2-3 digits, 1e-2 is visibly worse); since
  2026-12-18 also the dual solver's own default. Its former 1e-6 asked a 2D bed under a
  1000x heavier disk for contact velocities to 1e-8 m/s, which APGD did not reach in 30000
  iterations (Clarabel's own answer reads 1.3e-5 on that measure, OSQP's 2.0e-6); at 1e-4
  the disks at rest keep 6.4e-6 m/s ("Choosing a solver"). On settled piles of 200 and
  1000 bodies it took 0.3 / 1.2 ms a step in 2D (OSQP 6.1 / 31.8 ms, Gauss-Seidel 0.8 /
  13.9 ms).
* rolling resistance in 2D (its product-cone rows, four a contact: effects/rolling.py):
  Clarabel at its own tolerance (1e-8). On a horizontally shaken 2D bed of 600 disks
  (mu_r = 0.2 mm, with and without cohesion) APGD took a median of 2400-2600 iterations a
  step, 134-158 ms, Clarabel 28-30 iterations, 61 ms (2.2-3.8x less solve over the run);
  at 2400 disks 424 against 879 ms (docs/solvers.md, "Choosing a solver"). In 3D (8 facets
  x 4 rolling rows, 32 a contact) APGD stays, at 1e-5, which the shaken bed's study with
  rolling friction confirms as its knee (`granular bench accuracy --rolling 2e-4`,
  docs/solvers.md "What accuracy costs with rolling resistance"): only there does its
  packing fraction come within 1e-3 of the reference's (2.5-4.6e-3 off from 1e-2 to
  1e-4). Clarabel was 1.4x faster on that study's 250 spheres (6.5x before the dual
  solver's rolling form), but on a 500-sphere bed's 60 000 rows some of its steps take
  20-30 s (others 1-2 s) against APGD's 0.5 s median (2.1 s before the rolling form).

The factory returns the chosen solver itself (its name is the real solver's, so log.jsonl
says which one ran).
"""
from __future__ import annotations

# the knee tolerances of the dual solver (docs/solvers.md): 3D beds without rolling
# resistance, either cone (the shaken-bed study, at its step STEP_3D), everything else (the
# Brazil-nut work-precision study in 2D, the rolling bed's study in 3D)
TOLERANCE_3D = 3e-3
STEP_3D = 1.0 / 300.0
TOLERANCE = 1e-5
# the 3D exact cone's friction rows at this multiple of the normal rows' tolerance (the
# shaken-bed study of the friction tolerance, docs/solvers.md)
EXACT_3D_FRICTION_FACTOR = 3.0


def auto_cone(dim: int, solver_name: str | None, rolling: bool = False) -> str:
    """The cone `cone: auto` stands for: the exact one (eq. 18) in 3D unless rolling
    resistance is on (its rows are polyhedral, effects/rolling.py) or the solver is OSQP
    (polyhedral only); else the polyhedral one (eq. 16; in 2D the two are the same). On a 3D
    shaken bed of 1000 spheres on `auto` the 8 facets take 28 ms a step (a median of 98
    iterations), the exact cone 5.5 ms (52), both at the bed's knee 3e-3: docs/solvers.md,
    "Choosing a solver"."""
    exact = dim == 3 and solver_name != "osqp" and not rolling
    return "exact" if exact else "polyhedral"


# the share of an overlap a step's bound asks to undo (eq. 16's -Phi/h times it) where a
# first-order solve at a loose tolerance sets the overlaps: the 3D dual solver's
DUAL_3D_OVERLAP_RECOVERY = 0.5


def auto_overlap_recovery(dim: int, solver_name: str, rolling: bool = False) -> float:
    """The overlap recovery `overlap_recovery: auto` stands for: DUAL_3D_OVERLAP_RECOVERY for
    the dual solver in 3D without rolling resistance (at the shaken bed's knee, auto_choice),
    the paper's 1 otherwise. A stopped solve leaves each resting contact a velocity error e,
    so an overlap of h e; a share of 1 asks all of it back in the next step, whose problem
    then differs from the last by e and whose warm start is off by several e
    (docs/solvers.md, "What a resting step's warm start carries"). At 0.5 the 1000-sphere bed
    resting from its four packings takes medians of 10, 10, 10, 10 iterations a step against
    10, 10, 11, 13 (1500 steps each), its overlaps 2.7 instead of 1.4 um (r = 2 mm); shaken, at
    the study's knee (3e-3), 59.5 against 62.5 iterations a step, the largest penetration
    4.2 against 2.9 um, the packing fraction's, intruder height's and energy's errors no
    larger (docs/solvers.md, "Overlap recovery"). Tight solvers leave no such overlaps, and 2D
    and rolling resistance (the dual solver at 1e-5) were not measured: they keep eq. (16) as
    it is."""
    loose = dim == 3 and solver_name == "dual" and not rolling
    return DUAL_3D_OVERLAP_RECOVERY if loose else 1.0


def auto_choice(dim: int, step_size: float | None = None,
                rolling: bool = False) -> tuple[str, float | None]:
    """The solver name `auto` stands for, and the tolerance it uses when the config gives
    none (None: that solver's own); step_size None: the shaken-bed study's own; rolling: the
    scene has rolling resistance (effects/rolling.py's rows). The cone does not decide it:
    the shaken bed's knee is the same on both."""
    if rolling and dim == 2:
        return "clarabel", None
    if dim == 3 and not rolling:
        h = STEP_3D if step_size is None else float(step_size)
        return "dual", TOLERANCE_3D * min(1.0, STEP_3D / h)
    return "dual", TOLERANCE


def auto_solver(dim: int, cone: str, tolerance: float | None = None,
                max_iterations: int | None = None, step_size: float | None = None,
                friction_tolerance: float | None = None, rolling: bool = False):
    """The solver auto_choice names, at the given tolerance or its knee; on the 3D exact
    cone its friction rows at EXACT_3D_FRICTION_FACTOR x that unless friction_tolerance is
    given."""
    from . import solver_by_name
    name, knee = auto_choice(dim, step_size, rolling)
    tolerance = knee if tolerance is None else tolerance
    if friction_tolerance is None and cone == "exact" and dim == 3:
        friction_tolerance = EXACT_3D_FRICTION_FACTOR * tolerance
    return solver_by_name(name, tolerance, max_iterations,
                          friction_tolerance=friction_tolerance)
