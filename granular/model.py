"""Static data of a scene: bodies, materials, walls. Built by `granular.scene.Scene`."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# no granular body moves faster than light: a scene or a step that would is refused as blown up
SPEED_LIMIT = 299_792_458.0  # m/s


def rotational_dof(dim: int) -> int:
    return 1 if dim == 2 else 3


def dof_per_body(dim: int) -> int:
    """3 in 2D (x, y, phi), 6 in 3D (x, y, z and three rotations)."""
    return dim + rotational_dof(dim)


@dataclass
class Walls:
    """Infinite planes {x : (x - point(t)) . normal >= 0}; the normal points into the domain.

    Each plane translates rigidly: point(t) = point + amplitude * s(t - start) with
    s(tau) = sin(2 pi frequency tau + phase) for tau >= 0 and 0 before `start`. A positive
    `pause` makes it tapping: one sine period, then `pause` seconds at rest, repeated.
    A static plane has zero amplitude. `group` names the box/plane a plane belongs to.
    """

    point: np.ndarray        # (W, dim) reference point at t = 0
    normal: np.ndarray       # (W, dim) unit inward normal
    material: np.ndarray     # (W,) material index
    amplitude: np.ndarray    # (W, dim) displacement amplitude vector [m]
    frequency: np.ndarray    # (W,) [Hz]
    phase: np.ndarray        # (W,) [rad]
    group: list[str]
    pause: np.ndarray = None  # (W,) [s] rest between taps; 0: a plain sinusoid
    start: np.ndarray = None  # (W,) [s] time the motion starts
    # piston motion (issue 7), added to the sinusoid: a constant velocity from `start` on, and
    # a piecewise-linear displacement table (times (K,), offsets (K, dim)) held at its ends
    velocity: np.ndarray = None   # (W, dim) [m/s]
    path: list = None             # W entries: None or (times, offsets)

    def __post_init__(self):
        w = self.point.shape[0]
        self.pause = np.zeros(w) if self.pause is None else np.asarray(self.pause, float)
        self.start = np.zeros(w) if self.start is None else np.asarray(self.start, float)
        self.velocity = np.zeros_like(self.point) if self.velocity is None \
            else np.asarray(self.velocity, float).reshape(self.point.shape)
        self.path = [None] * w if self.path is None else list(self.path)

    @property
    def count(self) -> int:
        return self.point.shape[0]

    @property
    def moving(self) -> np.ndarray:
        sine = np.any(self.amplitude != 0.0, axis=1) & (self.frequency != 0.0)
        return sine | np.any(self.velocity != 0.0, axis=1) | np.array(
            [p is not None for p in self.path], bool).reshape(sine.shape)

    def _sine_periods(self) -> np.ndarray:
        """(W,) 1 / frequency, 0 where the frequency is."""
        return np.divide(1.0, self.frequency, out=np.zeros_like(self.frequency),
                         where=self.frequency > 0)

    def cycle_periods(self) -> np.ndarray:
        """(W,) [s] each plane's period of its sinusoid or tap cycle (1 / frequency + pause),
        0 for a plane without one (static, or piston motion only)."""
        shakes = np.any(self.amplitude != 0.0, axis=1) & (self.frequency > 0.0)
        return np.where(shakes, self._sine_periods() + self.pause, 0.0)

    def points_at(self, t: float) -> np.ndarray:
        tau = t - self.start
        period = self._sine_periods()
        cycle = period + self.pause
        tapping = self.pause > 0
        tau_in_cycle = np.where(tapping, np.mod(tau, np.where(tapping, cycle, 1.0)), tau)
        s = np.sin(2.0 * np.pi * self.frequency * tau_in_cycle + self.phase)
        s = np.where((tau < 0) | (tapping & (tau_in_cycle >= period)), 0.0, s)
        points = self.point + self.amplitude * s[:, None]
        if np.any(self.velocity):
            points = points + self.velocity * np.maximum(tau, 0.0)[:, None]
        for w, path in enumerate(self.path):
            if path is not None:
                times, offsets = path
                points[w] += [np.interp(t, times, offsets[:, d])
                              for d in range(offsets.shape[1])]
        return points

    def step_velocity(self, t: float, h: float) -> np.ndarray:
        """Mean wall velocity over [t, t + h]: with it the linearized plane gap of eq. (16)
        predicts the gap at t + h exactly."""
        return (self.points_at(t + h) - self.points_at(t)) / h


@dataclass
class Cylinders:
    """Cylindrical walls with their inside as the domain (2D: circles), each rotating rigidly
    about its axis at `angular_speed` [rad/s] from `start` on (a rotating drum). A point x of
    the wall moves at omega x (x - centre), which differs from contact to contact
    (effects/drum.py). 3D axis: a unit vector; the rotation is right-handed about it (2D:
    counter-clockwise for a positive speed)."""

    center: np.ndarray          # (Z, dim)
    axis: np.ndarray            # (Z, 3) unit axis (2D: (0, 0, 1))
    radius: np.ndarray          # (Z,)
    angular_speed: np.ndarray   # (Z,) [rad/s]
    material: np.ndarray        # (Z,) material index
    start: np.ndarray           # (Z,) [s]

    @property
    def count(self) -> int:
        return self.radius.shape[0]


@dataclass
class Model:
    """Everything about a scene that does not change while it runs."""

    dim: int
    radius: np.ndarray            # (N,)
    mass: np.ndarray              # (N,)
    inertia: np.ndarray           # (N,) scalar moment of inertia about the centre
    material: np.ndarray          # (N,) material index
    material_names: list[str]
    friction: np.ndarray          # (n_materials, n_materials) symmetric mu table
    gravity: np.ndarray           # (dim,)
    walls: Walls
    # optional effects (issue 7); None: off. Pair tables are (n_materials, n_materials).
    restitution: np.ndarray = None      # Newton e of each pair (effects/restitution.py)
    rolling_friction: np.ndarray = None  # rolling coefficient [m] (effects/rolling.py)
    cohesion: np.ndarray = None          # adhesive force limit [N] (effects/cohesion.py)
    bounce_speed: float = 0.1            # restitution acts above this approach speed [m/s]
    cohesion_range: float = 0.05         # cohesion reaches gaps <= this x the smaller radius
    drag_linear: np.ndarray = None       # (N,) linear drag coefficient b [kg/s]: F = -b v
    drag_quadratic: np.ndarray = None    # (N,) quadratic coefficient c [kg/m]: F = -c |v| v
    cylinders: Cylinders = None          # rotating drums (effects/drum.py)

    def __post_init__(self):
        n_mat = len(self.material_names)
        for name in ("restitution", "rolling_friction", "cohesion"):
            table = getattr(self, name)
            setattr(self, name, np.zeros((n_mat, n_mat)) if table is None
                    else np.asarray(table, float).reshape(n_mat, n_mat))
        for name in ("drag_linear", "drag_quadratic"):
            value = getattr(self, name)
            setattr(self, name, np.zeros(self.body_count) if value is None
                    else np.broadcast_to(np.asarray(value, float), (self.body_count,)).copy())
        if self.cylinders is None:
            z = np.zeros(0)
            self.cylinders = Cylinders(np.zeros((0, self.dim)), np.zeros((0, 3)), z, z.copy(),
                                       np.zeros(0, np.int64), z.copy())

    @property
    def body_count(self) -> int:
        return self.radius.shape[0]

    @property
    def dof_per_body(self) -> int:
        return dof_per_body(self.dim)

    def mass_diagonal(self) -> np.ndarray:
        """Diagonal of M in the generalized ordering [v, w] per body."""
        rot = rotational_dof(self.dim)
        return np.hstack([np.repeat(self.mass[:, None], self.dim, axis=1),
                          np.repeat(self.inertia[:, None], rot, axis=1)]).ravel()

    @property
    def frictional(self) -> bool:
        return bool(np.any(self.friction > 0.0))
