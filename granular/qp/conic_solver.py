"""Clarabel (interior point) on the step's contact problem: the accuracy reference.

Exact cone (eq. 18): contact c's block y_c = (A x - l)_c = [y_n; y_t] must lie in
K_mu* = {y_n >= mu |y_t|}; with D_c = diag(1, mu, mu) that is D_c y_c in the standard
second-order cone, so Clarabel gets  s = b - A' x  with A' = -D A, b = -D l, and its dual
z in SOC gives the Coulomb impulse gamma = D z (|gamma_t| <= mu gamma_n). A frictionless
contact is one nonnegative row. Polyhedral rows (eq. 16) are one nonnegative cone.

Failure policy: a solve that ends in any status but Solved is retried once with
retry_factor times the iterations; if it still is not Solved (AlmostSolved included: it met
only Clarabel's reduced tolerances) the result says solved = False and names the status.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

import clarabel

from .dual_solver import contact_residuals
from .solver import SolveResult, SolveStatus, free_flight

# Clarabel's statuses short of Solved, in the terms of SolveStatus (others: FAILED)
_STATUS = {clarabel.SolverStatus.PrimalInfeasible: SolveStatus.INFEASIBLE,
           clarabel.SolverStatus.AlmostPrimalInfeasible: SolveStatus.INFEASIBLE,
           clarabel.SolverStatus.MaxIterations: SolveStatus.MAX_ITERATIONS,
           clarabel.SolverStatus.MaxTime: SolveStatus.MAX_ITERATIONS}


@dataclass
class ClarabelSettings:
    tolerance: float = 1e-8      # tol_gap_abs = tol_gap_rel = tol_feas
    max_iterations: int = 200
    retry_factor: int = 5


def _settings(tolerance, max_iterations):
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = tolerance
    settings.tol_gap_rel = tolerance
    settings.tol_feas = tolerance
    settings.tol_ktratio = min(1e-6, tolerance)
    settings.max_iter = int(max_iterations)
    return settings


def cone_blocks(row_start: np.ndarray, mu: np.ndarray, exact: bool):
    """Clarabel cones in row order and the per-row scale D (1 on normal rows, mu on tangent
    rows); consecutive nonnegative rows merge into one cone."""
    n_rows = int(row_start[-1])
    scale = np.ones(n_rows)
    if not exact:
        return [clarabel.NonnegativeConeT(n_rows)], scale
    cones = []
    run = 0
    sizes = np.diff(row_start)
    for c, rows in enumerate(sizes):
        if rows == 1:
            run += 1
            continue
        if run:
            cones.append(clarabel.NonnegativeConeT(run))
            run = 0
        cones.append(clarabel.SecondOrderConeT(int(rows)))
        scale[row_start[c] + 1: row_start[c + 1]] = mu[c]
    if run:
        cones.append(clarabel.NonnegativeConeT(run))
    return cones, scale


def solve_conic(P, q, A, b, cones, tolerance, max_iterations, retry_factor):
    """min 1/2 x'Px + q'x s.t. b - A x in cones; retried once if not Solved.
    Returns (solution, iterations, solved)."""
    iterations = 0
    for budget in (max_iterations, max_iterations * retry_factor):
        solver = clarabel.DefaultSolver(P, q, A, b, cones, _settings(tolerance, budget))
        solution = solver.solve()
        iterations += int(solution.iterations)
        if solution.status == clarabel.SolverStatus.Solved:
            return solution, iterations, True
        if solution.status not in (clarabel.SolverStatus.MaxIterations,
                                   clarabel.SolverStatus.AlmostSolved,
                                   clarabel.SolverStatus.InsufficientProgress):
            break
    return solution, iterations, False


class ClarabelSolver:
    """Interior point on eq. (18) (or eq. 16): no warm start, rebuilt each step."""

    name = "clarabel"
    cones = ("polyhedral", "exact")

    def __init__(self, settings: ClarabelSettings | None = None, **overrides):
        self.settings = settings or ClarabelSettings(**overrides)

    def reset(self) -> None:
        """Nothing carries over between solves (Simulation.reset_solver)."""

    def solve(self, qp, warm_x: np.ndarray, warm_impulse: np.ndarray) -> SolveResult:
        if qp.n_rows == 0:
            return free_flight(qp)
        exact = qp.cone == "exact"
        contacts = qp.row_start.shape[0] - 1
        cones, scale = cone_blocks(qp.row_start, qp.mu[:contacts] if exact else None, exact)
        A = qp.matrix()
        A_scaled = sp.csc_matrix((-qp.values * scale[qp.row_index], qp.row_index, qp.col_ptr),
                                 shape=A.shape)
        P = sp.identity(qp.n_vars, format="csc")
        s = self.settings
        # Clarabel's gap tolerances are absolute: solve for x' = x / size with |q'| = 1
        # (objective / size^2, bounds / size), then x = size x', impulses = size z'
        size = float(np.max(np.abs(qp.q), initial=0.0))
        size = size if size > 0.0 else max(float(np.max(np.abs(qp.lower), initial=0.0)), 1.0)
        solution, iterations, solved = solve_conic(P, qp.q / size, A_scaled,
                                                   -scale * qp.lower / size, cones,
                                                   s.tolerance, s.max_iterations,
                                                   s.retry_factor)
        x = size * np.asarray(solution.x, float)
        impulse = size * scale * np.asarray(solution.z, float)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(impulse))):
            status = SolveStatus.FAILED
        elif solved:
            status = SolveStatus.SOLVED
        else:
            status = _STATUS.get(solution.status, SolveStatus.FAILED)
        measures = contact_residuals(qp, x, impulse) if status is not SolveStatus.FAILED \
            else dict(relative=np.inf, cone=np.inf)
        return SolveResult(x=x, impulse=impulse, iterations=iterations, status=status,
                           residual=measures["relative"], violation=measures["cone"],
                           detail="" if status is SolveStatus.SOLVED else f"Clarabel: {solution.status}",
                           setup=True)
