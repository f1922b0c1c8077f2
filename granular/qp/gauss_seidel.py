"""Non-smooth (projected) Gauss-Seidel on the cone complementarity problem of one step.

The problem is the one APGD solves (qp/dual_solver.py): K ∋ gamma ⟂ A x - l ∈ K*, with
x = M^(1/2) v = A^T gamma - q, for the polyhedral rows of eq. (16) (any number per contact:
friction facets, rolling facets) and the Coulomb cones of eq. (18), 2D and 3D. Each step:

1. one O(nnz) pass copies every contact's rows of A into a dense block with its columns
   (qp/blocks.py) and forms W_c = B_c B_c^T;
2. x = A^T gamma_warm - q from the stepper's warm start (impulses mapped by contact id),
   scaled by the best multiple (dual_solver.scale_warm_start);
3. sweeps: each contact in turn solves its own small problem exactly against the current x
   (the closed form for spheres and disks, see the kernels) and adds B_c^T (change) to x.
   Sweeps alternate forward and backward (symmetric Gauss-Seidel), so a load met at one end
   of the order crosses the pile in both directions.

Stopping measure: the largest velocity change |W_c (gamma_new - gamma_old)| that one contact's
exact solve makes during a sweep (m/s; taken for free as the sweep goes; zero exactly at a
solution, where every contact already meets its conditions). The solve stops when it is at
most tolerance * v_load, v_load = max(|A (-q)|_inf, max_r l_r^+): the largest speed the step
asks of a contact, the free relative velocity (gravity's h g, a wall's drive speed) or a
penetration's recovery -Phi/h. v_load leaves out the approach allowance Phi/h of contacts
not yet touching, which sets the common v_ref (max |l|, qp/solver.py) at eps/h, 10-100x the
speeds of a resting bed: a tolerance here speaks of the velocities of touching contacts.
SolveResult.residual is the common relative residual (contact_residuals), computed once at
the end.

Failure policy (as the other solvers): a solve short of the tolerance after max_iterations
sweeps goes on for retry_factor x max_iterations more; still short, the result says
MAX_ITERATIONS with the residual reached (the stepper then falls back, warns or raises).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _gauss_seidel_kernels as kernels
from ._dual_kernels import project
from .blocks import ContactBlocks
from .dual_solver import contact_residuals, scale_warm_start, _cone_data
from .solver import SolveResult, SolveStatus, free_flight


@dataclass
class GaussSeidelSettings:
    tolerance: float = 1e-2      # relative to v_load (module docstring)
    max_iterations: int = 300    # sweeps
    retry_factor: int = 2
    local_passes: int = 20       # row passes of a polyhedral contact's local solve
    parallel: bool = False       # colour the contacts and sweep each colour with prange


class GaussSeidelSolver:
    """Projected Gauss-Seidel with exact local solves (Siconos' NSGS, Chrono's PSOR family),
    warm-started by contact id. `Simulation(model, state, h, solver=GaussSeidelSolver())`."""

    name = "gauss_seidel"
    cones = ("polyhedral", "exact")

    def __init__(self, settings: GaussSeidelSettings | None = None, **overrides):
        self.settings = settings or GaussSeidelSettings(**overrides)
        self._blocks = ContactBlocks()
        self.last_colours = 0

    def reset(self) -> None:
        """Nothing carries over between solves but the buffers."""

    def _order(self, qp, blocks, n_contacts):
        order = np.arange(n_contacts, dtype=np.int64)
        if not self.settings.parallel:
            self.last_colours = 0
            return order, None
        b = self._blocks
        colour = b.array("colour", n_contacts, np.int64)
        colour_start = b.array("colour_start", 66, np.int64)
        sorted_order = b.array("sorted_order", n_contacts, np.int64)
        n_colours = kernels.colour_contacts(order, blocks["cols"], blocks["col_start"],
                                            qp.n_vars, colour, colour_start, sorted_order)
        if n_colours < 0:      # a body in more than 64 contacts: sweep in serial
            self.last_colours = 0
            return order, None
        self.last_colours = n_colours
        return sorted_order, colour_start[: n_colours + 1].copy()

    def solve(self, qp, warm_x: np.ndarray, warm_impulse: np.ndarray) -> SolveResult:
        if qp.n_rows == 0:
            return free_flight(qp)
        s = self.settings
        exact, mu = _cone_data(qp)
        n_contacts = qp.row_start.shape[0] - 1
        blocks = self._blocks.gather(qp, exact, mu)
        order, colour_start = self._order(qp, blocks, n_contacts)
        gamma = np.array(warm_impulse, dtype=float, copy=True)
        if gamma.shape[0] != qp.n_rows or not np.all(np.isfinite(gamma)):
            gamma = np.zeros(qp.n_rows)
        project(gamma, gamma, qp.row_start, mu, exact)
        x = np.empty(qp.n_vars)
        args = (blocks["block"], blocks["cols"], blocks["w"], blocks["local"],
                blocks["block_start"], blocks["col_start"], blocks["w_start"], qp.row_start,
                blocks["width"], blocks["diagonal"], qp.lower, mu, exact)
        kernels.initial_velocity(blocks["block"], blocks["cols"], blocks["block_start"],
                                 blocks["col_start"], qp.row_start, blocks["width"], gamma,
                                 qp.q, x)
        scale_warm_start(qp, gamma, x)
        v_load = kernels.load_speed(blocks["block"], blocks["cols"], qp.row_start,
                                    blocks["block_start"], blocks["col_start"],
                                    blocks["width"], qp.lower, qp.q)
        threshold = s.tolerance * v_load
        max_rows = int(np.max(np.diff(qp.row_start)))
        spheres = exact and max_rows == 3 and bool(np.all(np.diff(qp.row_start) == 3)) \
            and bool(np.all(blocks["diagonal"]))
        sweeps = 0
        worst = np.inf
        for budget in (s.max_iterations, s.max_iterations * s.retry_factor):
            for _ in range(budget):
                forward = sweeps % 2 == 0
                if colour_start is None and spheres:
                    worst = kernels.sweep_spheres(order, forward, blocks["block"],
                                                  blocks["cols"], blocks["local"],
                                                  blocks["block_start"], blocks["col_start"],
                                                  qp.row_start, qp.lower, gamma, x)
                elif colour_start is None:
                    worst = kernels.sweep(order, forward, *args, gamma, x, s.local_passes,
                                          max_rows)
                else:
                    worst = kernels.sweep_coloured(colour_start, order, forward, *args, gamma,
                                                   x, s.local_passes, max_rows)
                sweeps += 1
                if worst <= threshold:
                    break
            if worst <= threshold:
                break
        measures = contact_residuals(qp, x, gamma)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(gamma))):
            status, detail = SolveStatus.FAILED, "non-finite iterate"
        elif worst <= threshold:
            status, detail = SolveStatus.SOLVED, ""
        else:
            status = SolveStatus.MAX_ITERATIONS
            detail = (f"last sweep changed a contact velocity by {worst / v_load:.2e} of the "
                      f"load speed {v_load:.3g} m/s > {s.tolerance:.2g} after {sweeps} sweeps")
        return SolveResult(x=x, impulse=gamma, iterations=sweeps, status=status,
                           residual=measures["relative"], violation=measures["cone"],
                           detail=detail)
