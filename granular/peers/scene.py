"""What the peers are told: one granular config, built, reduced to plain data that both
exporters write out (3D spheres, materials, axis-aligned walls, a sinusoidal drive)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import ConfigError
from ..scene.from_config import build_scene
from .contact import RAYLEIGH_FRACTION, PeerMaterial, pair_restitution, peer_materials, \
    peer_time_step


@dataclass
class PeerWall:
    axis: int            # the plane is x[axis] = coordinate (at rest)
    coordinate: float
    sign: int            # +1: bodies on the side of larger x[axis]
    material: int


@dataclass
class PeerScene:
    name: str
    position: np.ndarray          # (N, 3)
    velocity: np.ndarray          # (N, 3)
    radius: np.ndarray            # (N,)
    mass: np.ndarray              # (N,)
    body_material: np.ndarray     # (N,) index into materials
    materials: list[PeerMaterial]
    friction: np.ndarray          # (M, M) mu of each pair
    restitution: np.ndarray       # (M, M) e of each pair
    gravity: np.ndarray           # (3,)
    walls: list[PeerWall]
    box_lower: np.ndarray         # (3,) extent of the walls' meshes (and of the peer's domain)
    box_upper: np.ndarray
    drive_amplitude: np.ndarray   # (3,) displacement amplitude A of every wall [m]
    drive_frequency: float        # f [Hz]; 0: static walls
    drive_start: float            # [s]
    duration: float               # simulated time [s]
    settle: float                 # [s]
    time_step: float              # the peer's dt [s]
    frame_steps: int              # peer steps between frames
    model: object = None          # the granular Model (walls for the trajectory layout)

    @property
    def body_count(self) -> int:
        return self.radius.shape[0]

    @property
    def total_steps(self) -> int:
        return int(math.ceil(self.duration / self.time_step - 1e-9))

    @property
    def settle_steps(self) -> int:
        """Steps before the drive starts (0 without a drive)."""
        if self.drive_frequency <= 0:
            return 0
        return min(self.total_steps, int(round(self.drive_start / self.time_step)))

    @property
    def moving(self) -> bool:
        return self.drive_frequency > 0 and bool(np.any(self.drive_amplitude != 0))

    def wall_displacement(self, t) -> np.ndarray:
        """(..., 3) displacement of the walls at times t (granular's sinusoid: 0 before the
        start, A sin(2 pi f (t - start)) after)."""
        t = np.asarray(t, dtype=float)
        tau = t - self.drive_start
        s = np.where(tau >= 0, np.sin(2 * np.pi * self.drive_frequency * tau), 0.0)
        if not self.moving:
            s = np.zeros_like(t)
        return s[..., None] * self.drive_amplitude


def peer_scene(config: dict, rayleigh_fraction: float = RAYLEIGH_FRACTION,
               time_step: float | None = None) -> PeerScene:
    """The scene of a validated config (granular.config.load_config) as the peers see it.
    Raises ConfigError for what the exporters cannot express (2D, tapping, tilted walls)."""
    if config["dim"] != 3:
        raise ConfigError(f"dim: the peers (LIGGGHTS, YADE) are compared in 3D; got "
                          f"dim = {config['dim']}")
    if config["drive"]["kind"] == "tapping":
        raise ConfigError("drive.kind: 'tapping' is not exported to the peers; use "
                          "'sinusoidal' or 'none'")
    model, state = build_scene(config).build()
    materials = peer_materials(config, model.material_names)
    walls = model.walls
    peer_walls = []
    for k in range(walls.count):
        normal = walls.normal[k]
        axis = int(np.argmax(np.abs(normal)))
        if abs(abs(normal[axis]) - 1.0) > 1e-9:
            raise ConfigError(f"container: wall {k} has normal {normal.tolist()}; the peers "
                              f"take axis-aligned walls only")
        peer_walls.append(PeerWall(axis, float(walls.point[k, axis]),
                                   int(np.sign(normal[axis])), int(walls.material[k])))
    moving = np.flatnonzero(walls.moving)
    amplitude, frequency, start = np.zeros(3), 0.0, 0.0
    if moving.size:
        amplitude = walls.amplitude[moving[0]].copy()
        frequency = float(walls.frequency[moving[0]])
        start = float(walls.start[moving[0]])
    reach = model.radius.max() * 4
    container = config["container"]
    if container["kind"] == "box":
        lower, upper = np.array(container["lower"], float), np.array(container["upper"], float)
    else:
        lower = state.position.min(axis=0) - reach
        upper = state.position.max(axis=0) + reach
        if container["kind"] == "floor":
            lower[-1] = container["lower"][-1]
    dt = time_step or peer_time_step(model.radius, model.material, materials,
                                     rayleigh_fraction)
    frame_interval = config["output"]["frame_interval"]
    return PeerScene(
        name=config["name"], position=state.position.copy(), velocity=state.velocity.copy(),
        radius=model.radius.copy(), mass=model.mass.copy(),
        body_material=model.material.copy(), materials=materials,
        friction=model.friction.copy(), restitution=pair_restitution(materials),
        gravity=model.gravity.copy(), walls=peer_walls, box_lower=lower, box_upper=upper,
        drive_amplitude=amplitude, drive_frequency=frequency, drive_start=start,
        duration=float(config["run"]["duration"]), settle=float(config["settle"]["duration"]),
        time_step=dt, frame_steps=max(1, int(round(frame_interval / dt))),
        model=model)
