"""OSQP on the mass-scaled QP of eq. (16), reused across steps and warm-started."""
from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from .dual_solver import contact_residuals
from .solver import SolveResult, SolveStatus, free_flight

_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)
# OSQP catches SIGINT during a solve (Python's handler never sees it) and returns this status;
# the retry would clear it, so a Ctrl-C is passed on here as Python's KeyboardInterrupt
_INTERRUPTED = int(osqp.SolverStatus.OSQP_SIGINT)
# a proof of infeasibility (SolveStatus.INFEASIBLE, which the stepper takes as final); its
# "inaccurate" variant is none, and fails the solve (the stepper's fallback then looks again)
_INFEASIBLE = int(osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE)
_MAX_ITERATIONS = int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED)


@dataclass
class OSQPSettings:
    tolerance: float = 1e-6      # eps_abs = eps_rel
    max_iterations: int = 20000
    polish: bool = True
    retry_factor: int = 10       # an unsolved step is retried with this many more iterations
    check_every: int = 5         # iterations between termination checks (warm starts stop early)


_LIBC = ctypes.CDLL(None)


@contextlib.contextmanager
def _c_stdout_silenced():
    """OSQP's C code prints "Polishing not needed - no active set detected at optimal point"
    whatever `verbose` says (when no row is active at the solution): point the process's
    stdout at /dev/null around the solve, flushing C's buffer before it is put back."""
    sys.stdout.flush()
    saved = os.dup(1)
    sink = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(sink, 1)
        yield
    finally:
        _LIBC.fflush(None)
        os.dup2(saved, 1)
        os.close(saved)
        os.close(sink)


class OSQPSolver:
    """Keeps one OSQP object while the QP's sparsity pattern stays the same (values and bounds
    are updated in place); rebuilds it when the contact set changes."""

    name = "osqp"
    cones = ("polyhedral",)

    def __init__(self, settings: OSQPSettings | None = None):
        self.settings = settings or OSQPSettings()
        self._solver = None
        self._shape = None
        self.setups = 0

    def reset(self) -> None:
        """Forget the OSQP object: the next solve sets up anew (see Simulation.reset_solver)."""
        self._solver = None

    def _options(self, max_iter):
        s = self.settings
        return dict(verbose=False, eps_abs=s.tolerance, eps_rel=s.tolerance,
                    max_iter=max_iter, polishing=s.polish, warm_starting=True,
                    check_termination=s.check_every)

    def _solve(self):
        with _c_stdout_silenced():
            result = self._solver.solve(raise_error=False)
        if result.info.status_val == _INTERRUPTED:
            raise KeyboardInterrupt
        return result

    def solve(self, qp, warm_x: np.ndarray, warm_impulse: np.ndarray) -> SolveResult:
        if qp.n_rows == 0:
            return free_flight(qp)
        upper = np.full(qp.n_rows, np.inf)
        built = False
        if self._solver is None or not qp.same_pattern or self._shape != (qp.n_rows, qp.nnz):
            self._solver = osqp.OSQP()
            self._solver.setup(sp.eye(qp.n_vars, format="csc"), qp.q.copy(), qp.matrix(),
                               qp.lower.copy(), upper, **self._options(self.settings.max_iterations))
            self._shape = (qp.n_rows, qp.nnz)
            self.setups += 1
            built = True
        else:
            self._solver.update(q=qp.q, l=qp.lower, u=upper, Ax=qp.values)
        self._solver.warm_start(x=warm_x, y=-warm_impulse)
        result = self._solve()
        iterations = result.info.iter
        if result.info.status_val != _SOLVED:
            # failure policy: retry once, longer, from the partial solution; report if still short
            self._solver.update_settings(
                max_iter=self.settings.max_iterations * self.settings.retry_factor)
            self._solver.warm_start(x=result.x, y=result.y)
            result = self._solve()
            iterations += result.info.iter
            self._solver.update_settings(max_iter=self.settings.max_iterations)
        code = int(result.info.status_val)
        x = np.asarray(result.x)
        impulse = np.maximum(-np.asarray(result.y), 0.0)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(impulse))):
            status = SolveStatus.FAILED
        elif code == _SOLVED:
            status = SolveStatus.SOLVED
        elif code == _INFEASIBLE:
            status = SolveStatus.INFEASIBLE
        elif code == _MAX_ITERATIONS:
            status = SolveStatus.MAX_ITERATIONS
        else:
            status = SolveStatus.FAILED
        measures = contact_residuals(qp, x, impulse) if status is not SolveStatus.FAILED \
            else dict(relative=np.inf, cone=np.inf)
        return SolveResult(x=x, impulse=impulse, iterations=int(iterations), status=status,
                           residual=measures["relative"], violation=measures["cone"],
                           detail="" if status is SolveStatus.SOLVED else f"OSQP: {result.info.status}",
                           setup=built)


def kkt_residual(qp, x: np.ndarray, impulse: np.ndarray) -> dict:
    """Optimality of (x, beta) for min 1/2|x|^2 + q.x s.t. A x >= l (infinity norms):
    stationarity x + q - A^T beta, primal A x >= l, dual beta >= 0, complementarity."""
    A = qp.matrix()
    slack = A @ x - qp.lower
    return dict(stationarity=float(np.max(np.abs(x + qp.q - A.T @ impulse), initial=0.0)),
                primal=float(np.max(-slack, initial=0.0)),
                dual=float(np.max(-impulse, initial=0.0)),
                complementarity=float(np.max(np.abs(impulse * slack), initial=0.0)))
