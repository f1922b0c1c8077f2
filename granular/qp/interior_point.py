"""A matrix-free primal-dual interior-point solver for the contact problem of one step.

After Kleinert, Simeon & Obermayr (2014): Mehrotra predictor-corrector with Nesterov-Todd
scaling on the product of second-order cones of eq. (18) (or the orthant of eq. 16), the
Newton system over the contacts (B B^T + W^2, B = D A) solved inexactly by conjugate
gradients with its per-contact diagonal blocks as preconditioner, A in CSC applied by rows and
columns only (see _interior_point_kernels.py). Its outer iterations do not grow with the
stack height or the mass ratio (they are Newton steps); the inner CG iterations do, with the
square root of the preconditioned system's condition number.

Stopping rule: the same relative natural-map residual as DualSolver (contact_residuals),
at most `tolerance`. Every iterate's impulses lie inside the Coulomb cones.

Failure policy: a solve that misses the tolerance within max_iterations goes on from where it
stopped for retry_factor times as many; if it still misses, or its residual stops falling (no
10% gain in 10 iterations: more would not help), the result is MAX_ITERATIONS with the
residual reached. A Farkas certificate (impulses in the cones that do no work on the
bodies but would on the bounds) ends the solve as INFEASIBLE once it proves that every
velocity of physical size misses the rows by more than the tolerance (kernels'
_farkas_verified): rows short of feasible by less, as a column jammed in a channel its own
width leaves them after a step solved to tolerance, are solved to the tolerance or end at
MAX_ITERATIONS, never INFEASIBLE. A breakdown (an iterate leaving the cones' interior, a
non-finite number) ends it as FAILED. It never prints.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _interior_point_kernels as kernels
from ._dual_kernels import cone_violation, row_norms_squared
from .dual_solver import _cone_data, reference_velocity, residual_scale_omega, \
    velocity_bound
from .solver import SolveResult, SolveStatus, free_flight

_STATUS = {kernels.CONVERGED: SolveStatus.SOLVED,
           kernels.MAX_ITERATIONS: SolveStatus.MAX_ITERATIONS,
           kernels.INFEASIBLE: SolveStatus.INFEASIBLE, kernels.FAILED: SolveStatus.FAILED,
           kernels.STALLED: SolveStatus.MAX_ITERATIONS}


@dataclass
class InteriorPointSettings:
    tolerance: float = 1e-6      # relative natural-map residual, as DualSettings.tolerance
    max_iterations: int = 50     # interior-point (Newton) iterations
    retry_factor: int = 4
    cg_factor: float = 0.1       # CG stops at cg_factor x the current residual (inexact Newton)
    cg_max_iterations: int = 2000
    warm_start: bool = True      # start from the warm impulses shifted into the cones' interior
    # distance of the start from the cones' boundary, in units of v_ref (the slack's; the
    # impulses' over the mean diagonal of B B^T): a warm start stays close to its impulses, a
    # cold one starts well centred (a start with a small gap but large infeasibility creeps
    # along the boundary: on a 40-sphere stack 22 iterations at 1e-3, 10 at 1)
    warm_margin: float = 1e-3
    cold_margin: float = 1.0


class _Workspace:
    """The preallocated buffers, grown (doubled) when a problem outgrows them."""

    def __init__(self):
        self.rows_capacity = self.vars_capacity = self.nnz_capacity = -1
        self.block_capacity = -1

    def get(self, n_rows, n_vars, nnz, block_entries):
        if n_rows > self.rows_capacity:
            self.rows_capacity = max(2 * n_rows, 16)
            self._rows = np.zeros(kernels.ROW_VECTORS * self.rows_capacity)
            self._row_ptr = np.zeros(self.rows_capacity + 1, np.int64)
            self._eta = np.zeros(self.rows_capacity)
            self._d = np.ones(self.rows_capacity)
        if n_vars > self.vars_capacity:
            self.vars_capacity = max(2 * n_vars, 16)
            self._cols = np.zeros(kernels.VAR_VECTORS * self.vars_capacity)
        if nnz > self.nnz_capacity:
            self.nnz_capacity = max(2 * nnz, 16)
            self._col_index = np.zeros(self.nnz_capacity, np.int64)
            self._row_values = np.zeros(self.nnz_capacity)
        if block_entries > self.block_capacity:
            self.block_capacity = max(2 * block_entries, 16)
            self._bbt = np.zeros(self.block_capacity)
            self._chol = np.zeros(self.block_capacity)
        # C-contiguous 2D views of the flat buffers' prefixes: rows[k] is the k-th vector
        rows = self._rows[: kernels.ROW_VECTORS * n_rows].reshape(kernels.ROW_VECTORS, n_rows)
        cols = self._cols[: kernels.VAR_VECTORS * n_vars].reshape(kernels.VAR_VECTORS, n_vars)
        return rows, cols


def _cone_layout(qp, exact, mu):
    """Row scale D, cone and preconditioner blocks of the QP (see the kernels' docstring)."""
    n_rows = qp.n_rows
    row_start = qp.row_start
    sizes = np.diff(row_start)
    d = np.ones(n_rows)
    if exact:
        cone_start = row_start
        tangent = np.ones(n_rows, bool)
        tangent[row_start[:-1]] = False
        d[tangent] = np.repeat(mu, sizes)[tangent]
    else:
        cone_start = np.arange(n_rows + 1, dtype=np.int64)
    cone_of_row = np.repeat(np.arange(cone_start.shape[0] - 1, dtype=np.int64),
                            np.diff(cone_start))
    block_offset = np.zeros(row_start.shape[0], np.int64)
    np.cumsum(sizes * sizes, out=block_offset[1:])
    return d, np.ascontiguousarray(cone_start, np.int64), cone_of_row, block_offset


class InteriorPointSolver:
    """Primal-dual interior point with a matrix-free PCG inner solve, on eq. (16) or (18).
    `Simulation(model, state, h, solver=InteriorPointSolver(), cone="exact")`."""

    name = "interior_point"
    cones = ("polyhedral", "exact")

    def __init__(self, settings: InteriorPointSettings | None = None, **overrides):
        self.settings = settings or InteriorPointSettings(**overrides)
        self._workspace = _Workspace()
        self.last_cg_iterations = 0      # inner iterations of the last solve

    def reset(self) -> None:
        """Nothing but buffers carries over between solves (Simulation.reset_solver)."""

    def solve(self, qp, warm_x: np.ndarray, warm_impulse: np.ndarray) -> SolveResult:
        if qp.n_rows == 0:
            return free_flight(qp)
        s = self.settings
        exact, mu = _cone_data(qp)
        n_rows, n_vars = qp.n_rows, qp.n_vars
        row_start = np.ascontiguousarray(qp.row_start, np.int64)
        d, cone_start, cone_of_row, block_offset = _cone_layout(qp, exact, mu)
        w = self._workspace
        rows, cols = w.get(n_rows, n_vars, qp.nnz, int(block_offset[-1]))
        rows[kernels.ZERO] = 0.0
        cols[kernels.ZERO_VARS] = 0.0
        eta = w._eta[: cone_start.shape[0] - 1]
        bbt, chol = w._bbt, w._chol
        row_ptr, col_index, row_values = w._row_ptr, w._col_index, w._row_values
        kernels.csc_to_csr(qp.col_ptr, qp.row_index, qp.values, n_rows, row_ptr, col_index,
                           row_values)
        kernels.diagonal_blocks(row_ptr, col_index, row_values, d, row_start, block_offset,
                                bbt)
        work = rows[kernels.T1]
        row_norms_squared(qp.col_ptr, qp.row_index, qp.values, n_rows, work)
        diagonal = d * d * work
        theta = float(diagonal.mean()) if diagonal.max(initial=0.0) > 0.0 else 1.0
        bound = velocity_bound(qp, work)
        omega = residual_scale_omega(qp, work)
        v_ref = reference_velocity(qp, work)
        threshold = s.tolerance * v_ref
        warm = bool(s.warm_start and warm_impulse.shape[0] == n_rows
                    and np.all(np.isfinite(warm_impulse)) and np.any(warm_impulse != 0.0))
        margin = s.warm_margin if warm else s.cold_margin

        def iterate(budget):
            return kernels.interior_point(
                qp.col_ptr, qp.row_index, qp.values, qp.q, qp.lower, d, cone_start, bbt, chol,
                row_start, block_offset, cone_of_row, eta, row_start, mu, exact, omega,
                threshold, bound, budget, s.cg_factor, s.cg_max_iterations, rows,
                cols)

        iterations, cg_total, code = 0, 0, kernels.MAX_ITERATIONS
        if warm:
            np.divide(warm_impulse, d, out=rows[kernels.Z])
            # zero iterations: the warm impulses may already be the answer (a resting pile)
            _, code, residual, _ = iterate(0)
        if code != kernels.CONVERGED:
            cg_total = kernels.initial_point(qp.col_ptr, qp.row_index, qp.values, qp.q,
                                             qp.lower, d, cone_start, bbt, chol, row_start,
                                             block_offset, cone_of_row, eta, theta, warm,
                                             margin * v_ref, 0.1 * threshold,
                                             s.cg_max_iterations, rows, cols)
            for budget in (s.max_iterations, s.max_iterations * s.retry_factor):
                done, code, residual, cg = iterate(budget)
                iterations += done
                cg_total += cg
                if code != kernels.MAX_ITERATIONS:
                    break
        if code == kernels.CONVERGED:
            # the barrier's pushes on open contacts go; kept if the residual stays in tolerance
            kept = rows[kernels.DZA]
            kept[:] = rows[kernels.Z]
            if kernels.drop_open_impulses(qp.col_ptr, qp.row_index, qp.values, qp.q, qp.lower,
                                          d, row_start, exact, threshold, rows, cols):
                _, cleaned, clean_residual, _ = iterate(0)
                if cleaned == kernels.CONVERGED:
                    residual = clean_residual
                else:
                    rows[kernels.Z][:] = kept
                    iterate(0)
        self.last_cg_iterations = int(cg_total)
        status = _STATUS[code]
        x = cols[kernels.X].copy()
        impulse = rows[kernels.GAMMA].copy()
        if status is not SolveStatus.FAILED and not (np.all(np.isfinite(x))
                                                     and np.all(np.isfinite(impulse))):
            status = SolveStatus.FAILED
        relative = residual / v_ref
        how = "stalled" if code == kernels.STALLED else "stopped"
        detail = {SolveStatus.SOLVED: "",
                  SolveStatus.MAX_ITERATIONS: f"{how} at relative residual {relative:.2e} > "
                                              f"{s.tolerance:.2g} after {iterations} "
                                              f"iterations",
                  SolveStatus.INFEASIBLE: "Farkas certificate: impulses in the cones that "
                                          "do no work on the bodies but would on the bounds",
                  SolveStatus.FAILED: "an iterate left the cones' interior or was not "
                                      "finite"}[status]
        violation = cone_violation(rows[kernels.G], row_start, mu, exact)
        return SolveResult(x=x, impulse=impulse, iterations=int(iterations), status=status,
                           residual=float(relative), violation=float(violation),
                           detail=detail)
