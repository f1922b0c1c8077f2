"""Rolling resistance: a rolling-friction cone on the relative angular velocity.

Coefficient mu_r in metres, as in Chrono (NSC `RollingFriction`): the rolling torque of a
contact is bounded by |tau| <= mu_r gamma_n and opposes the relative rolling angular velocity
(the tangential part of w_a - w_b). YADE's dimensionless coefficient eta_r relates to it by
mu_r = eta_r R_eff. A ball rolling on a floor decelerates at 5 mu_r g / (7 R) (a disk at
2 mu_r g / (3 R)); on an incline it stays at rest while tan(theta) <= mu_r / R.

Rows (the ROLLING family, qp/_kernels.rolling_row): a contact of a pair with mu_r > 0 gets
the generators of the product cone of sliding and rolling friction, (facets or 1) x R rows
with R = 2 in 2D (exact) and `rolling_facets` (default 4) in 3D. Pairs with mu_r = 0 keep the
rows of eq. (16) exactly; with every mu_r = 0 this effect is not in the list and the stepper
uses the cone's family. The exact cone of eq. (18) has no rolling form here: rolling
resistance needs cone = "polyhedral".
"""
import numpy as np

from ..qp import _kernels as qp_kernels
from ..qp.assembly import PolyhedralRows, sliding_facets
from .base import Effect
from .pairs import PairValues


class RollingResistance(Effect):
    name = "rolling"

    @staticmethod
    def wanted(model) -> bool:
        return bool(np.any(model.rolling_friction > 0.0)) and model.body_count > 0

    def __init__(self, model, settings):
        super().__init__(model, settings)
        if settings.cone != "polyhedral":
            raise ValueError("rolling resistance needs cone='polyhedral' (eq. 16); the exact "
                             "cone of eq. (18) has no rolling rows")
        if model.dim == 3 and settings.rolling_facets < 3:
            raise ValueError(f"rolling_facets must be >= 3 in 3D, got {settings.rolling_facets}")
        self.settings = settings
        self.rolling_facets = 2 if model.dim == 2 else int(settings.rolling_facets)

    def rows(self):
        return RollingRows(self.model, sliding_facets(self.model, self.settings.cone_facets),
                           self.rolling_facets)


class RollingRows(PolyhedralRows):
    """The ROLLING row family of qp/_kernels.py: eq. (16) times the rolling cone, with each
    contact's mu_r (pair rule) and each wall row's angular velocity (drums; planes: 0)."""

    family = qp_kernels.ROLLING

    def __init__(self, model, facets: int, rolling_facets: int):
        super().__init__(facets)
        self.model = model
        self.rolling_facets = int(rolling_facets)
        self.mu_r = PairValues(model, "rolling_friction")
        self._no_spin = np.zeros((max(model.walls.count, 1), 3))

    def contact_data(self, contacts, wall_count: int):
        mu_r = self.mu_r.of(contacts)
        wall_spin = contacts.wall_angular_velocity
        if wall_spin is None:
            if self._no_spin.shape[0] < wall_count:
                self._no_spin = np.zeros((wall_count, 3))
            wall_spin = self._no_spin
        return mu_r, wall_spin
