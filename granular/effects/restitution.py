"""Newton-type restitution in the time stepping (the paper's "partially elastic collisions").

A contact whose pair has restitution e > 0 (Scene materials, pair rule min(e_a, e_b)) and
that approaches faster than the model's `bounce_speed` within the step must leave at least
at e times its approach speed: the bound of its rows becomes max(-Phi/h, e a) (+ u . v_wall)
instead of -Phi/h of eq. (16) (eq. 18: the normal row). e = 0 everywhere, or no contact
approaching fast: the paper's fully inelastic scheme, and this effect is not in the list.

This is Moreau's form of Newton's law (post-impact normal velocity >= -e times the pre-impact
one, complementary to the impulse) applied to the contacts that impact this step. Properties
(tests/test_effects.py):
- a ball dropped on a floor rebounds with ratio e (the ratio of the post- and pre-step
  normal velocities is e to the solver's tolerance; the drop-height ratio is e^2);
- kinetic energy never increases in an impact with e <= 1 (for one contact the loss is
  (1 - e^2) a^2 / (2 w), w the inverse effective mass);
- simultaneous impacts (a touching chain, Newton's cradle): all contacts of the chain are
  solved in one QP, so the chain reacts as one cluster -- three touching equal balls, the
  first hitting at speed a with e = 1, leave at (-a/3, 2a/3, 2a/3), not (0, 0, a): momentum
  and energy are conserved, but the wave does not travel ball to ball. With gaps of more than
  h a between the balls the impacts fall into different steps and the cradle behaves as in
  the experiment (0, 0, a);
- sliding during an impact adds mu |v_t| to the normal rebound speed (the relaxation of
  eq. 16, cf. sec. 5.1): restitution is exact for normal impacts and for sticking ones.
"""
import numpy as np

from . import _kernels
from .base import Effect


class Restitution(Effect):
    name = "restitution"

    @staticmethod
    def wanted(model) -> bool:
        return bool(np.any(model.restitution > 0.0)) and model.body_count > 0

    def __init__(self, model, settings):
        super().__init__(model, settings)
        self.exact = settings.cone == "exact"
        self.max_recovery = np.inf if settings.max_recovery_speed is None \
            else float(settings.max_recovery_speed)
        self.e = np.zeros(64)
        self.bounced = 0   # contacts that bounced in the last step

    def bounds(self, ctx, qp, contacts, v_free) -> None:
        """Raise the bounds of this step's impacting contacts (after QPAssembler.assemble)."""
        c = contacts.count
        if self.e.shape[0] < c:
            self.e = np.zeros(2 * c)
        e = self.e[:c]
        wall_material = contacts.wall_material if contacts.wall_material is not None \
            else self.model.walls.material
        _kernels.pair_values(contacts.body_a, contacts.body_b, contacts.wall,
                             self.model.material, wall_material, self.model.restitution, e)
        v = v_free.reshape(self.model.body_count, -1)
        self.bounced = _kernels.restitution_bounds(
            contacts.body_a, contacts.body_b, contacts.wall, contacts.gap, contacts.normal, e,
            v, ctx.wall_velocity, ctx.step_size, self.model.bounce_speed, self.max_recovery, qp.row_start,
            self.exact, qp.lower)
