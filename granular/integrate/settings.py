"""The stepper's settings: one dataclass for the Python API (Simulation) and the config
(driver.make_simulation builds it from the config's run section)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ON_UNSOLVED = ("warn", "raise")
FRICTION_MODELS = ("ccp", "coulomb")


@dataclass(frozen=True)
class StepSettings:
    """step_size: h of eq. (14) [s].

    epsilon: the eps-active margin of eq. (15) [m]; None: a quarter of the median radius.

    cone: 'polyhedral' (eq. 16, cone_facets rows per frictional contact in 3D, the exact 2 in
    2D) or 'exact' (eq. 18, rows [n; t1; t2]; a solver with "exact" in its `cones`); 'auto'
    is resolved by the Simulation for its scene and solver (qp/auto.py's auto_cone).
    rolling_facets: rolling-cone generators per contact in 3D (effects/rolling.py).

    max_recovery_speed: caps the -Phi/h term of penetrating contacts (eq. 16 bounds), so an
    overlap separates at most at this speed [m/s]; None is the paper's scheme.

    overlap_recovery: the share of an overlap the step's bound asks to undo, -share Phi/h for
    Phi < 0 (1: the paper's eq. 16, the whole overlap in one step); 'auto' is resolved by the
    Simulation for its scene and solver (qp/auto.py's auto_overlap_recovery: 0.5 for the
    dual solver in 3D without rolling resistance, whose stopped solves leave overlaps a share
    of 1 asks back whole in the next step, 1 otherwise).

    adaptive_epsilon: a contact is active when Phi - h (closing speed) <= epsilon, with the
    relative normal velocity of the pair (or of body and wall, plus h |g|), so a body faster
    than epsilon / h cannot pass through a wall or another body unseen, while bodies moving
    together keep the plain epsilon (False: Phi <= epsilon as given).

    recheck_contacts: after the solve, the contacts that the solved velocity would close
    within the step are looked for too (adaptive_epsilon only); if one the step left out
    would end the step overlapping, the step is solved again with them (a bounce, or a push
    through a chain, changes a contact's closing speed within the step;
    Simulation._missed_contacts).

    domain: (lower, upper) corners of a box every body centre must stay in; a step that would
    take a body out stops with SimulationError, before the state changes. None: no check.

    on_unsolved: a step that stays unsolved after the fallback: 'warn' keeps going with the
    solver's best iterate and says so in the stats and a RuntimeWarning; 'raise' stops with
    SimulationError.

    friction_model: 'ccp' solves the step's cone complementarity problem as it is, the
    relaxed law of sec. 5.1 (a sliding contact separates at mu |v_t|); 'coulomb' solves
    Coulomb's law by a fixed point over it (effects/coulomb.py), keeping the CCP solution
    where the fixed point does not converge (its status says so).

    fallback_solver: a step the solver leaves unsolved (after its own retry; not one it proved
    infeasible) is solved again by this one: a Solver, 'auto' (Clarabel, interior point,
    unless the solver is Clarabel already) or None (off). A step solved by the fallback says
    so in its status ("fallback clarabel: ...") and in a RuntimeWarning.
    """

    step_size: float
    epsilon: float | None = None
    cone: str = "polyhedral"
    cone_facets: int = 8
    rolling_facets: int = 4
    max_recovery_speed: float | None = None
    overlap_recovery: float | str = "auto"
    adaptive_epsilon: bool = True
    recheck_contacts: bool = True
    domain: tuple | None = None
    on_unsolved: str = "warn"
    fallback_solver: object = None
    friction_model: str = "ccp"

    def __post_init__(self):
        if self.step_size is None or not self.step_size > 0:
            raise ValueError(f"step_size must be > 0, got {self.step_size}")
        if self.epsilon is not None and not self.epsilon >= 0:
            raise ValueError(f"epsilon must be >= 0, got {self.epsilon}")
        if self.on_unsolved not in ON_UNSOLVED:
            raise ValueError(f"on_unsolved must be 'warn' or 'raise', got {self.on_unsolved!r}")
        if self.friction_model not in FRICTION_MODELS:
            raise ValueError(f"friction_model must be one of {FRICTION_MODELS}, got "
                             f"{self.friction_model!r}")
        if self.max_recovery_speed is not None and not self.max_recovery_speed > 0:
            raise ValueError(f"max_recovery_speed must be > 0 or None, got "
                             f"{self.max_recovery_speed}")
        share = self.overlap_recovery
        number = isinstance(share, (int, float)) and not isinstance(share, bool)
        if share != "auto" and not (number and 0 < share <= 1):
            raise ValueError(f"overlap_recovery must be in (0, 1] or 'auto', got {share!r}")

    @property
    def recovery(self) -> tuple[float, float]:
        """(overlap share, recovery cap) as the bound kernels take them (qp/_kernels.py's
        gap_bound); overlap_recovery must be resolved (not 'auto')."""
        if self.overlap_recovery == "auto":
            raise ValueError("overlap_recovery 'auto' is resolved by the Simulation")
        cap = np.inf if self.max_recovery_speed is None else float(self.max_recovery_speed)
        return float(self.overlap_recovery), cap
