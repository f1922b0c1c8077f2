"""The dual solver (APGD, qp/dual_solver.py) over MPI ranks.

Each rank holds the rows of the contacts it owns, A_r, over the velocities of its bodies and
their ghosts. The two products of an APGD iteration distribute as

    x = A^T gamma - q:  every rank forms A_r^T gamma_r over its own and its ghost bodies; the
                        ghosts' partial sums are added into their owners (Halo.sum_into_owners),
                        the owners subtract q and send the result back to every copy
                        (Halo.copy_to_ghosts): 2 neighbour exchanges;
    g = A x - l:        local, once the ghosts hold their owners' x.

Everything the method decides from a sum or a maximum over rows (the Lipschitz backtracking
test, the gradient restart, the natural-map residual and so the stopping rule, omega, v_ref,
the warm start's scale, the power iteration's norms) is an MPI allreduce, so every rank takes
the same decisions and stops at the same iteration, and the iterates are those of the one-rank
method. Per iteration: 2 exchanges and 2 allreduces (a 3-vector sum and a max) per trial step.

The loop is `_dual_kernels.apgd`'s, written out here because the communication sits inside
the iteration, where a numba kernel cannot call MPI: its step-size rules (LIPSCHITZ_GROWTH,
LIPSCHITZ_DECAY, LIPSCHITZ_CAP, `upper_model_holds`, `momentum_of`, the gradient restart) and
all its per-row and per-variable work are the kernel's own numba functions
(`gradient_step`, `step_products`, `extrapolate`, `transpose_times_minus`, `times_minus`,
`project`, `natural_map_residual`, `cone_violation`, `row_norms_squared`), so only the order
of the reductions differs from one rank's.
"""
from __future__ import annotations

import numpy as np

from ..qp import _dual_kernels as kernels
from ..qp.dual_solver import (DualSettings, _cone_data, _largest, diverged,
                              friction_weight, rounded_away, stopping_threshold)
from ..qp.solver import SolveResult, SolveStatus


class DistributedDual:
    """APGD over ranks: `solve(qp, warm_impulse, halo, owned_dofs, row_seed)` on every rank
    at once (collective). owned_dofs: bool mask of the variables of owned bodies; row_seed:
    a global id per row (the power iteration's start vector must not depend on the rank
    count)."""

    name = "dual"
    cones = ("polyhedral", "exact")

    def __init__(self, comm, settings: DualSettings | None = None, **overrides):
        self.comm = comm
        self.settings = settings or DualSettings(**overrides)
        self._lipschitz = None
        self.allreduces = 0
        self.exchanges = 0

    def reset(self) -> None:
        self._lipschitz = None

    # ---- global reductions -----------------------------------------------------------------
    def _sum(self, *values) -> np.ndarray:
        from mpi4py import MPI
        buffer = np.array(values, float)
        self.comm.Allreduce(MPI.IN_PLACE, buffer, op=MPI.SUM)
        self.allreduces += 1
        return buffer

    def _max(self, value: float) -> float:
        from mpi4py import MPI
        buffer = np.array([value], float)
        self.comm.Allreduce(MPI.IN_PLACE, buffer, op=MPI.MAX)
        self.allreduces += 1
        return float(buffer[0])

    # ---- the distributed products ----------------------------------------------------------
    def _x_of(self, gamma, x, q):
        """x = A^T gamma - q on the owned bodies, copied to the ghosts."""
        kernels.transpose_times_minus(self._qp.col_ptr, self._qp.row_index, self._qp.values,
                                      gamma, self._zero_vars, x)
        self._halo.sum_into_owners(x)
        x -= q
        self._halo.copy_to_ghosts(x)
        self.exchanges += 2

    def _evaluate(self, gamma, x, g, q, lower):
        self._x_of(gamma, x, q)
        kernels.times_minus(self._qp.col_ptr, self._qp.row_index, self._qp.values, x, lower, g)

    def _lipschitz_estimate(self, iterations: int, row_seed) -> float:
        """lambda_max(A A^T) by power iteration from a start vector fixed by the rows' global
        ids (as _dual_kernels.power_lipschitz, whose start depends on the row index)."""
        qp = self._qp
        w = 1.0 + 0.1 * ((row_seed * 7919) % 13).astype(float)
        x = np.empty(qp.n_vars)
        g = np.empty(qp.n_rows)
        zero_rows = np.zeros(qp.n_rows)
        estimate = 0.0
        for _ in range(iterations):
            norm = np.sqrt(self._sum(float(w @ w))[0])
            if norm == 0.0:
                return 1.0
            w /= norm
            self._x_of(w, x, self._zero_vars)
            kernels.times_minus(qp.col_ptr, qp.row_index, qp.values, x, zero_rows, g)
            estimate = np.sqrt(self._sum(float(g @ g))[0])
            w = g.copy()
        return estimate if estimate > 0.0 else 1.0

    # ---- the solve -------------------------------------------------------------------------
    def solve(self, qp, warm_impulse, halo, owned_dofs, row_seed) -> SolveResult:
        s = self.settings
        self._qp, self._halo = qp, halo
        self._zero_vars = np.zeros(qp.n_vars)
        exact, mu = _cone_data(qp)
        n = qp.n_rows
        total_rows = int(self._sum(n)[0])
        x = np.empty(qp.n_vars)
        if total_rows == 0:
            x[:] = -qp.q
            return SolveResult(x=x, impulse=np.zeros(0), iterations=0,
                               status=SolveStatus.NO_CONTACTS)
        work = np.empty(max(n, 1))
        kernels.row_norms_squared(qp.col_ptr, qp.row_index, qp.values, n, work)
        top = self._max(float(work[:n].max(initial=0.0)))
        omega = 1.0 / top if top > 0.0 else 1.0
        kernels.times_minus(qp.col_ptr, qp.row_index, qp.values, -qp.q, np.zeros(n), work[:n])
        v_ref = self._max(max(_largest(qp.lower), _largest(work[:n])))
        v_ref = v_ref if v_ref > 0.0 else 1.0
        threshold = stopping_threshold(s.tolerance, v_ref, omega, self._max(_largest(qp.q)))
        gamma = np.array(warm_impulse, dtype=float, copy=True)
        if gamma.shape[0] != n or not np.all(np.isfinite(gamma)):
            gamma = np.zeros(n)
        kernels.project(gamma, gamma, qp.row_start, mu, exact)
        self._x_of(gamma, x, qp.q)
        self._scale_warm_start(qp, gamma, x, owned_dofs)
        iterations, converged, residual = 0, False, np.inf
        g = np.empty(n)
        attempts = ((s.max_iterations, self._lipschitz),
                    (s.max_iterations * s.retry_factor, None))
        for budget, lipschitz in attempts:
            if lipschitz is None:
                lipschitz = self._lipschitz_estimate(s.power_iterations, row_seed)
            done, residual, lipschitz, converged = self._apgd(
                qp, mu, exact, gamma, x, g, lipschitz, omega, threshold, budget)
            iterations += done
            self._lipschitz = lipschitz
            if converged:
                break
        violation = self._max(float(kernels.cone_violation(g, qp.row_start, mu, exact)))
        relative = residual / v_ref
        finite = self._sum(float(np.all(np.isfinite(x)) and np.all(np.isfinite(gamma))))[0]
        if finite < self.comm.Get_size():
            status, detail = SolveStatus.FAILED, "non-finite iterate"
        elif rounded_away(s, converged, violation, threshold):   # as on one rank
            status, detail = SolveStatus.MAX_ITERATIONS, diverged(relative, violation)
        elif converged:
            status, detail = SolveStatus.SOLVED, ""
        else:
            status = SolveStatus.MAX_ITERATIONS
            detail = f"relative residual {relative:.2e} > {s.tolerance:.2g}"
        return SolveResult(x=x, impulse=gamma, iterations=int(iterations), status=status,
                           residual=float(relative), violation=float(violation),
                           detail=detail)

    def _scale_warm_start(self, qp, gamma, x, owned_dofs) -> None:
        """qp/dual_solver.scale_warm_start with its three sums over ranks (the sums over
        variables count each owned body once)."""
        a = x + qp.q
        qa, aa, lg = self._sum(float(qp.q[owned_dofs] @ a[owned_dofs]),
                               float(a[owned_dofs] @ a[owned_dofs]),
                               float(qp.lower @ gamma))
        scale = max((qa + lg) / aa, 0.0) if aa > 0.0 else 0.0
        gamma *= scale
        np.multiply(a, scale, out=x)
        x -= qp.q

    def _residual(self, gamma, g, omega, qp, mu, exact, work) -> float:
        local = kernels.natural_map_residual(gamma, g, omega, qp.row_start, mu, exact, False,
                                             work, friction_weight(self.settings))
        return self._max(float(local))

    def _apgd(self, qp, mu, exact, gamma, x, g, lipschitz, omega, tolerance, max_iterations):
        """_dual_kernels.apgd, with its sums and maxima over rows taken over all ranks.
        Returns (iterations, residual, Lipschitz estimate, converged); gamma, x and g hold the
        best iterate."""
        n, q, lower, row_start = qp.n_rows, qp.q, qp.lower, qp.row_start
        work = np.empty(max(n, 1))
        x_old, x_y, x_c = (np.empty_like(x) for _ in range(3))
        g_old, g_y, g_c, gamma_old, y, candidate, best = (np.empty(n) for _ in range(7))
        kernels.project(gamma, gamma, row_start, mu, exact)
        self._evaluate(gamma, x, g, q, lower)
        residual = self._residual(gamma, g, omega, qp, mu, exact, work)
        best_residual = residual
        best[:] = gamma
        best_is_current = True
        if residual <= tolerance:
            return 0, residual, lipschitz, True
        L = lipschitz
        theta = 1.0
        y[:] = gamma
        x_y[:] = x
        g_y[:] = g
        iterations, converged = 0, False
        for it in range(max_iterations):
            iterations = it + 1
            while True:
                kernels.gradient_step(y, g_y, L, candidate)
                kernels.project(candidate, candidate, row_start, mu, exact)
                self._evaluate(candidate, x_c, g_c, q, lower)
                curvature, quadratic, uphill = self._sum(
                    *kernels.step_products(candidate, y, g_c, g_y, gamma))
                if kernels.upper_model_holds(curvature, quadratic, L):
                    break
                L *= kernels.LIPSCHITZ_GROWTH
            theta_new, momentum = kernels.momentum_of(theta)
            restart = uphill > 0.0
            gamma_old[:] = gamma
            gamma[:] = candidate
            x_old[:] = x
            x[:] = x_c
            g_old[:] = g
            g[:] = g_c
            residual = self._residual(gamma, g, omega, qp, mu, exact, work)
            if residual < best_residual:
                best_residual = residual
                best[:] = gamma
                best_is_current = True
            else:
                best_is_current = False
            if residual <= tolerance:
                converged = True
                break
            if restart:
                theta_new = 1.0
                y[:] = gamma
                x_y[:] = x
                g_y[:] = g
            else:
                kernels.extrapolate(gamma, gamma_old, momentum, y)
                kernels.extrapolate(g, g_old, momentum, g_y)
                kernels.extrapolate(x, x_old, momentum, x_y)
            theta = theta_new
            L *= kernels.LIPSCHITZ_DECAY
        if not best_is_current:
            gamma[:] = best
            self._evaluate(gamma, x, g, q, lower)
        return iterations, best_residual, L, converged
