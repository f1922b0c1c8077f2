"""What a step solver is and what it returns: the seam every solver plugs into.

A solver takes the step's ContactQP (min 1/2 |x|^2 + q.x s.t. A x - l in K*, x = M^(1/2) v;
see qp/assembly.py) with a warm start and returns a SolveResult. The stepper knows solvers
only through the `Solver` protocol below; it never asks a solver for anything else.

Residuals have one meaning for every solver (computed by `contact_residuals`, dual_solver.py):
  residual   the relative natural-map residual of (x, gamma): the largest contact-block norm
             of gamma - P_K(gamma - omega (A x - l)), divided by omega and by the reference
             speed v_ref (dimensionless; what a tolerance of the dual and Gauss-Seidel solvers
             is compared with);
  violation  how far A x - l lies outside K* (m/s): penetration speed or cone violation.
A solver's `detail` keeps its own words (OSQP's or Clarabel's status, the residual reached).
"""
from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


class SolveStatus(enum.StrEnum):
    SOLVED = "solved"
    NO_CONTACTS = "no contacts"            # nothing to solve: x = -q, the free velocity
    MAX_ITERATIONS = "max iterations"      # stopped at the iteration cap, short of tolerance
    INFEASIBLE = "infeasible"              # no velocity satisfies the rows (the solver proved it)
    FAILED = "failed"                      # numerical trouble: a non-finite iterate, a breakdown


@dataclass(kw_only=True)
class SolveResult:
    x: np.ndarray            # mass-scaled velocity M^(1/2) v
    impulse: np.ndarray      # multipliers per row (beta of eq. 14 / gamma of eq. 18)
    iterations: int
    status: SolveStatus
    residual: float = 0.0    # relative natural-map residual (module docstring)
    violation: float = 0.0   # m/s outside K* (module docstring)
    detail: str = ""         # the solver's own words
    setup: bool = False      # True when the solver rebuilt its internal state this step

    @property
    def solved(self) -> bool:
        return self.status in (SolveStatus.SOLVED, SolveStatus.NO_CONTACTS)

    @property
    def message(self) -> str:
        """status, then the solver's detail: what log.jsonl records per step."""
        return f"{self.status}: {self.detail}" if self.detail else str(self.status)


def free_flight(qp) -> SolveResult:
    """The result of a QP without rows: the unconstrained minimizer x = -q."""
    return SolveResult(x=-qp.q, impulse=np.zeros(0), iterations=0,
                       status=SolveStatus.NO_CONTACTS)


@runtime_checkable
class Solver(Protocol):
    name: str                       # its config name (run.solver.name)
    cones: tuple[str, ...]          # the cones it solves: "polyhedral" (eq. 16), "exact" (18)

    def solve(self, qp, warm_x: np.ndarray, warm_impulse: np.ndarray) -> SolveResult:
        """warm_x: last step's x; warm_impulse: last step's multipliers mapped onto this
        step's rows by contact id (zeros for new contacts)."""

    def reset(self) -> None:
        """Forget what carries over between solves (factorizations, step estimates), so a
        resumed run and an uninterrupted one solve the same sequence of problems."""
