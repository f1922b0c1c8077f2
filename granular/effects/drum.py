"""Rotating drums: cylindrical walls (2D: circles) with their inside as the domain, rotating
about their axes (Scene.add_cylinder).

A point p of a drum moves at omega x (p - c), so the wall velocity that enters the bounds of
eq. (16) (-Phi/h + u . v_wall) differs from contact to contact. The plane path stays as it
is: each drum contact gets its own row of the wall-velocity table, after the planes' rows
(its `wall` index is W + its position among this step's drum contacts), and the contact set
grows by the drum contacts (keys from contact.cylinder_keys, after every pair and plane key,
so the set stays sorted and warm starts carry over). The gap R - |d| - r_a is that of the
cylinder's inside, so its linearization in eq. (16) is exact only to first order in the
motion (the wall curves towards the body: the next step's gap is never smaller than the
linearized one). Scenes without a cylinder do not have this effect.
"""
import numpy as np

from ..contact import ContactSet, cylinder_keys
from . import _kernels
from .base import Effect


class RotatingDrums(Effect):
    name = "drum"

    @staticmethod
    def wanted(model) -> bool:
        return model.cylinders.count > 0

    def __init__(self, model, settings):
        super().__init__(model, settings)
        self.cylinders = model.cylinders
        self._allocate(max(16, model.body_count))

    def _allocate(self, capacity):
        dim = self.model.dim
        self.capacity = capacity
        self._body = np.empty(capacity, np.int64)
        self._gap = np.empty(capacity)
        self._normal = np.empty((capacity, dim))
        self._cylinder = np.empty(capacity, np.int64)
        self._velocity = np.zeros((capacity, dim))
        self._angular = np.zeros((capacity, 3))

    def omega(self, t: float) -> np.ndarray:
        cyl = self.cylinders
        return np.where(t >= cyl.start, cyl.angular_speed, 0.0)

    def extra_contacts(self, ctx, contacts):
        """This step's contact set with the drum contacts appended; ctx.wall_velocity gets
        one row per drum contact."""
        model, cyl = self.model, self.cylinders
        position, epsilon = ctx.state.position, ctx.reach
        while True:
            count = _kernels.cylinder_contacts(position, model.radius, epsilon, cyl.center,
                                               cyl.axis, cyl.radius, self.omega(ctx.t), self._body,
                                               self._gap, self._normal, self._cylinder,
                                               self._velocity, self._angular)
            if count <= self.capacity:
                break
            self._allocate(2 * count)
        n, w = model.body_count, model.walls.count
        rot = 1 if model.dim == 2 else 3
        body = self._body[:count]
        cylinder = self._cylinder[:count]
        walls = w + np.arange(count)
        wall_material = np.concatenate([model.walls.material, cyl.material[cylinder]])
        wall_angular = np.zeros((w + count, rot))
        wall_angular[w:] = self._angular[:count, :rot]
        merged = ContactSet(
            np.concatenate([contacts.body_a, body]),
            np.concatenate([contacts.body_b, np.full(count, -1, np.int64)]),
            np.concatenate([contacts.wall, walls]),
            np.concatenate([contacts.key, cylinder_keys(n, w, cyl.count, body, cylinder)]),
            np.concatenate([contacts.gap, self._gap[:count]]),
            np.concatenate([contacts.normal, self._normal[:count]]),
            np.concatenate([contacts.mu, model.friction[model.material[body],
                                                        cyl.material[cylinder]]]),
            wall_material, wall_angular)
        ctx.wall_velocity = np.vstack([ctx.wall_velocity, self._velocity[:count]])
        return merged
