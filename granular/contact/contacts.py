"""The eps-active contact set of one step (eq. 15)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _kernels


def cylinder_keys(body_count: int, wall_count: int, cylinder_count: int, body, cylinder):
    """Persistent ids of contacts with cylindrical walls (effects/drum.py). The contact
    package owns the encoding: the contact kernel gives a pair the key a (N + W) + b and body
    a on plane w the key a (N + W) + N + w; body a on cylinder z gets N (N + W) + a Z + z,
    after every pair and plane key, so a contact set with them appended stays sorted and
    identifies each contact from step to step (warm starts)."""
    return body_count * (body_count + wall_count) + body * cylinder_count + cylinder


@dataclass
class ContactSet:
    """Views of the active contacts, sorted by persistent key."""

    body_a: np.ndarray
    body_b: np.ndarray      # -1 for a wall contact
    wall: np.ndarray        # -1 for a body pair
    key: np.ndarray         # persistent id (cylinder_keys says how it is made)
    gap: np.ndarray         # Phi
    normal: np.ndarray      # (C, dim), from the second body/wall to the first
    mu: np.ndarray          # friction coefficient of the pair
    # per wall index (planes, then one row per drum contact, effects/drum.py): its material
    # and angular velocity (None: the model's planes, not rotating)
    wall_material: np.ndarray | None = None
    wall_angular_velocity: np.ndarray | None = None

    @property
    def count(self) -> int:
        return self.key.shape[0]


class ContactFinder:
    """Turns neighbor pairs and walls into a ContactSet, reusing its buffers between steps."""

    def __init__(self, dim: int, capacity: int = 64):
        self.dim = dim
        self._allocate(capacity)

    def _allocate(self, capacity):
        self.capacity = capacity
        self._body_a = np.empty(capacity, np.int64)
        self._body_b = np.empty(capacity, np.int64)
        self._wall = np.empty(capacity, np.int64)
        self._key = np.empty(capacity, np.int64)
        self._gap = np.empty(capacity)
        self._normal = np.empty((capacity, self.dim))
        self._mu = np.empty(capacity)

    def find(self, model, position, eps, pair_start, pair_j, wall_point, wall_margin,
             velocity=None, wall_velocity=None, approach_h: float = 0.0,
             gravity_reach: float = 0.0, velocity_after=None) -> ContactSet:
        """Candidates -> active contacts. approach_h = h activates by closing speed (adaptive
        eps, needs velocity and wall_velocity); 0 uses eps (+ wall_margin for walls).
        velocity_after: a second velocity (the step's solved one): a contact is active when it
        closes by either (None: velocity alone)."""
        walls = model.walls
        if velocity is None:
            velocity = np.zeros_like(position)
        if wall_velocity is None:
            wall_velocity = np.zeros((walls.count, self.dim))
        if velocity_after is None:
            velocity_after = velocity
        while True:
            count = _kernels.build_contacts(
                position, velocity, velocity_after, model.radius, model.material,
                model.friction, eps, pair_start, pair_j, wall_point, walls.normal,
                walls.material, wall_velocity, wall_margin, approach_h, gravity_reach,
                self._body_a, self._body_b, self._wall, self._key, self._gap, self._normal,
                self._mu)
            if count <= self.capacity:
                break
            self._allocate(2 * count)
        return ContactSet(self._body_a[:count], self._body_b[:count], self._wall[:count],
                          self._key[:count], self._gap[:count], self._normal[:count],
                          self._mu[:count])


def left_out_overlap(model, position, velocity, pair_start, pair_j, wall_point,
                     wall_velocity, keys, h: float, limit: float) -> bool:
    """Whether a candidate pair (pair_start, pair_j) or plane contact whose key is not in
    `keys` (a sorted set's) ends a step of h with Phi - h c < limit, c its closing speed at
    `velocity`; as build_contacts would make its gap and normal, without building it."""
    return bool(_kernels.left_out_overlap(position, velocity, model.radius, pair_start, pair_j,
                                          wall_point, model.walls.normal, wall_velocity, keys,
                                          h, limit))


def match_previous(previous_keys: np.ndarray, keys: np.ndarray) -> tuple[np.ndarray, bool]:
    """Index of each current contact in the previous step's set (-1 if new), and whether
    the two sets are identical (then the QP sparsity pattern is unchanged)."""
    index = np.empty(keys.shape[0], np.int64)
    same = _kernels.match_keys(previous_keys, keys, index)
    return index, bool(same)


def merge_kept(kept: ContactSet, found: ContactSet, planes: int) -> ContactSet:
    """`found` with the body-pair and plane contacts of `kept` that it lacks, in key order: a
    recheck's set (integrate/stepper.py) keeps every contact an earlier solve of the step
    had, so the set only grows. Contacts with the drums' cylinders (wall >= planes, appended
    by effects/drum.py with their own wall rows) come from `found` alone."""
    index, _ = match_previous(found.key, kept.key)
    extra = np.flatnonzero((index < 0) & ((kept.body_b >= 0) | (kept.wall < planes)))
    if extra.size == 0:
        return found
    order = np.argsort(np.concatenate([found.key, kept.key[extra]]), kind="stable")

    def joined(name):
        return np.concatenate([getattr(found, name), getattr(kept, name)[extra]])[order]

    return ContactSet(*(joined(name) for name in ("body_a", "body_b", "wall", "key", "gap",
                                                  "normal", "mu")),
                      found.wall_material, found.wall_angular_velocity)
