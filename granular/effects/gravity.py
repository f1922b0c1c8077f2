"""Uniform gravity: the body force m g on the translational DOFs (part of k in eq. 17)."""
import numpy as np

from .base import Effect


class Gravity(Effect):
    name = "gravity"

    @staticmethod
    def wanted(model) -> bool:
        return bool(np.any(model.gravity != 0.0)) and model.body_count > 0

    def __init__(self, model, settings):
        super().__init__(model, settings)
        n, dim = model.body_count, model.dim
        self._force = np.zeros((n, model.dof_per_body))
        self._force[:, :dim] = model.mass[:, None] * model.gravity[None, :]
        self._force = self._force.ravel()

    def body_forces(self, ctx, force: np.ndarray) -> None:
        force += self._force
