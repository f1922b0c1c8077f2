"""Rolling resistance: a rolling-friction cone on the relative angular velocity.

Coefficient mu_r in metres, as in Chrono (NSC `RollingFriction`): the rolling torque of a
contact is bounded by |tau| <= mu_r gamma_n and opposes the relative rolling angular velocity
(the tangential part of w_a - w_b). YADE's dimensionless coefficient eta_r relates to it by
mu_r = eta_r R_eff. A ball rolling on a floor decelerates at 5 mu_r g / (7 R) (a disk at
2 mu_r g / (3 R)); on an incline it stays at rest while tan(theta) <= mu_r / R.

Rows (effects/_kernels.fill_csc_rolling): a contact of a pair with mu_r > 0 gets the
generators of the product cone of sliding and rolling friction, (facets or 1) x R rows with
R = 2 in 2D (exact) and `rolling_facets` (default 4) in 3D. Pairs with mu_r = 0 keep the rows
of eq. (16) exactly; with every mu_r = 0 this effect is not in the list and the stepper uses
the plain QPAssembler. The exact cone of eq. (18) has no rolling form here: rolling
resistance needs cone = "polyhedral".
"""
import numpy as np

from ..qp import _kernels as qp_kernels
from ..qp.assembly import ContactQP, QPAssembler, sliding_facets
from . import _kernels
from .base import Effect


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
        return RollingAssembler(self.model, sliding_facets(self.model, self.settings.cone_facets),
                                self.rolling_facets, self.settings.max_recovery_speed)


class RollingAssembler(QPAssembler):
    """QPAssembler with the rows of fill_csc_rolling (the same buffers and CSC layout)."""

    def __init__(self, model, cone_facets, rolling_facets, max_recovery_speed=None):
        super().__init__(model, cone_facets, "polyhedral", max_recovery_speed)
        self.model = model
        self.rolling_facets = int(rolling_facets)
        self._mu_r = np.zeros(64)
        self._flag = np.zeros(64)
        self._no_spin = np.zeros((max(model.walls.count, 1), 3))

    def assemble(self, contacts, h, free_momentum, wall_velocity, same_pattern) -> ContactQP:
        c = contacts.count
        self._grow(c, 0, 0)
        if self._mu_r.shape[0] < c:
            self._mu_r = np.zeros(2 * c)
            self._flag = np.zeros(2 * c)
        mu_r, flag = self._mu_r[:c], self._flag[:c]
        model = self.model
        wall_material = contacts.wall_material if contacts.wall_material is not None \
            else model.walls.material
        _kernels.pair_values(contacts.body_a, contacts.body_b, contacts.wall, model.material,
                             wall_material, model.rolling_friction, mu_r)
        wall_angular = contacts.wall_angular_velocity
        if wall_angular is None:
            if self._no_spin.shape[0] < wall_velocity.shape[0]:
                self._no_spin = np.zeros((wall_velocity.shape[0], 3))
            wall_angular = self._no_spin
        row_start = self.row_start[: c + 1]
        same_pattern = same_pattern and self.pattern_writes > 0
        if not same_pattern:
            _kernels.count_rows_rolling(contacts.mu, mu_r, self.facets, self.rolling_facets,
                                        row_start)
            self._grow(c, int(row_start[c]), 0)
            np.maximum(contacts.mu, mu_r, out=flag)   # angular entries: mu > 0 or mu_r > 0
            qp_kernels.column_layout(contacts.body_a, contacts.body_b, flag, row_start,
                                     self.n_bodies, self.dim, self.offset_a, self.offset_b,
                                     self.col_ptr, self.linear_count, self.angular_count)
            self._grow(c, 0, int(self.col_ptr[-1]))
            self.pattern_writes += 1
        n_rows, nnz = int(row_start[c]), int(self.col_ptr[-1])
        _kernels.fill_csc_rolling(contacts.body_a, contacts.body_b, contacts.wall, contacts.gap,
                                  contacts.normal, contacts.mu, mu_r, self.radius, h,
                                  self.facets, self.rolling_facets, wall_velocity, wall_angular,
                                  self.inv_sqrt_mass, row_start, self.offset_a, self.offset_b,
                                  self.col_ptr, not same_pattern, self.row_index, self.values,
                                  self.lower, self.max_recovery_speed)
        np.multiply(free_momentum, -self.inv_sqrt_mass, out=self.q)
        return ContactQP(self.n_vars, n_rows, self.col_ptr, self.row_index[:nnz],
                         self.values[:nnz], self.q, self.lower[:n_rows], row_start,
                         same_pattern, "polyhedral", contacts.mu)
