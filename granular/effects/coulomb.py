"""Coulomb's friction law by a fixed point over the convex problem (run.friction_model:
coulomb).

The QP of eq. (16) / eq. (18) is the cone complementarity problem of the *relaxed* law (CCP,
sec. 5.1): a contact sliding at slip s must satisfy n.v >= -Phi/h + mu |s|, so it separates
at mu |s| where Coulomb's law keeps it on the surface; in an oblique impact the relaxation
also changes the rebound. De Saxce & Feng's bipotential writes Coulomb's law as the same cone
problem with the normal bound lowered by mu |s| of the solution itself (Acary, Cadoux,
Lemarechal & Malick 2011 solve it as a fixed point over convex problems). `CoulombFixedPoint`
does this around any Solver (the Solver protocol, qp/solver.py):

    s^0 = 0;  solve the QP with bounds l - shift(s^k);  s^(k+1) = the slip of that solution;

until the shifts change by less than `tolerance` (relative to the problem's velocity scale)
or `max_iterations` solves. At the fixed point the rows say n.v >= -Phi/h and the friction
impulse opposes the slip at its limit: Coulomb's law, exactly (polyhedral cone: for its
friction polygon). Every solve is warm-started from the one before.

A Coulomb problem need not have a solution (Painleve's paradoxes) nor the iteration converge;
then the step keeps the CCP solution (the first solve) and its SolveResult.detail says so
("coulomb: not converged ..."), as StepStats.status does.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..qp import _dual_kernels
from . import _kernels




class CoulombFixedPoint:
    """A Solver that solves the Coulomb problem with the solver it wraps."""

    def __init__(self, solver, tolerance: float = 1e-4, max_iterations: int = 30):
        self.inner = solver
        self.name = solver.name
        self.cones = solver.cones
        self.tolerance = float(tolerance)
        self.max_iterations = int(max_iterations)
        self.unconverged = 0        # solves that kept the CCP solution
        self.last_iterations = 0    # fixed-point iterations (solves) of the last solve
        self.solves = 0             # solves of the wrapped solver, all together

    def reset(self) -> None:
        self.inner.reset()

    def solve(self, qp, warm_x: np.ndarray, warm_impulse: np.ndarray):
        ccp = self.inner.solve(qp, warm_x, warm_impulse)
        ccp.x = np.array(ccp.x)    # a solver may hand out its own buffer, reused next solve
        self.last_iterations = 1
        self.solves += 1
        contacts = qp.row_start.shape[0] - 1
        if not ccp.solved or qp.n_rows == contacts:    # unsolved, or no frictional row
            return ccp
        exact = qp.cone == "exact"
        mu = np.ascontiguousarray(qp.mu[:contacts], float) if qp.mu is not None \
            else np.zeros(contacts)
        base = qp.lower.copy()
        g = np.empty(qp.n_rows)
        shift = np.zeros(contacts)
        new_shift = np.empty(contacts)
        lower = np.empty(qp.n_rows)
        scale = self._velocity_scale(qp, base, g)
        shifted = dataclasses.replace(qp, lower=lower, same_pattern=True)
        result, iterations, change = ccp, ccp.iterations, np.inf
        for _ in range(self.max_iterations):
            _dual_kernels.times_minus(qp.col_ptr, qp.row_index, qp.values, result.x, base, g)
            _kernels.coulomb_shift(g, qp.row_start, mu, exact, new_shift)
            change = float(np.max(np.abs(new_shift - shift), initial=0.0))
            if change <= self.tolerance * scale:
                result.iterations = iterations
                result.detail = _join(result.detail, f"coulomb: {self.last_iterations} solves")
                return result
            shift[:] = new_shift
            _kernels.shift_bounds(base, qp.row_start, shift, exact, lower)
            result = self.inner.solve(shifted, result.x, result.impulse)
            self.last_iterations += 1
            self.solves += 1
            iterations += result.iterations
            if not result.solved:
                break
        self.unconverged += 1
        ccp.iterations = iterations
        ccp.detail = _join(ccp.detail, f"coulomb: not converged in {self.last_iterations} "
                                       f"solves (shift change {change:.2e} m/s), CCP solution "
                                       f"kept")
        return ccp

    @staticmethod
    def _velocity_scale(qp, base, work) -> float:
        """max(|l|, |A (-q)|, 1e-3 m/s): the speeds of the problem, for the tolerance."""
        _dual_kernels.times_minus(qp.col_ptr, qp.row_index, qp.values, -qp.q,
                                  np.zeros(qp.n_rows), work)
        return max(float(np.max(np.abs(base), initial=0.0)),
                   float(np.max(np.abs(work), initial=0.0)), 1e-3)


def _join(detail: str, more: str) -> str:
    return f"{detail}; {more}" if detail else more
