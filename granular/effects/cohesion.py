"""Cohesion: a constant adhesive force limit F_c per material pair (pair rule min(c_a, c_b)).

A contact with F_c > 0 whose gap is at most `cohesion_range` x the smaller radius (a wall
counts as the body's radius) pulls its bodies together with F_c along the normal, as a body
force over the step. In the QP of eq. (16) that shifts the normal impulse: the impulse the
contact rows carry is gamma_n + h F_c >= 0, so the pair can pull with up to F_c -- it holds
against any pull below F_c and separates under a larger one (the pull-off force is F_c) --
and the friction limit becomes mu (gamma_n + h F_c): cohesion adds shear strength as in
Chrono's NSC cohesion. Off (every F_c = 0): not in the list, no kernel runs.
"""
import numpy as np

from . import _kernels
from .base import Effect
from .pairs import PairValues


class Cohesion(Effect):
    name = "cohesion"

    @staticmethod
    def wanted(model) -> bool:
        return bool(np.any(model.cohesion > 0.0)) and model.body_count > 0

    def __init__(self, model, settings):
        super().__init__(model, settings)
        self.strength = PairValues(model, "cohesion")
        self.active = 0   # cohesive contacts in the last step

    def contact_forces(self, ctx, contacts, force: np.ndarray) -> None:
        model = self.model
        self.active = _kernels.cohesion_forces(contacts.body_a, contacts.body_b, contacts.gap,
                                               contacts.normal, model.radius,
                                               self.strength.of(contacts),
                                               model.cohesion_range, force,
                                               model.dof_per_body)
