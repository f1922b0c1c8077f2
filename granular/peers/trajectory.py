"""Peer frames into granular's trajectory.h5 (granular.io.hdf5 writes it), so the observables
apply to every code alike."""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ..io.hdf5 import TrajectoryWriter
from .scene import PeerScene


def write_peer_trajectory(path: Path, scene: PeerScene, time: np.ndarray,
                          position: np.ndarray, velocity: np.ndarray,
                          angular_velocity: np.ndarray | None = None,
                          attributes: dict | None = None) -> Path:
    """time (F,), position/velocity/angular_velocity (F, N, 3) ordered as granular's bodies.
    The walls are granular's planes, moved by the same drive the peer was given."""
    path = Path(path)
    frames, n = position.shape[0], scene.body_count
    walls = scene.model.walls
    if angular_velocity is None:
        angular_velocity = np.zeros((frames, n, 3))
    orientation = np.zeros((n, 4))
    orientation[:, 0] = 1.0
    writer = TrajectoryWriter(path, scene.model, scene.time_step, 0.0, attributes=attributes)
    try:
        for k, t in enumerate(np.asarray(time, float)):
            state = SimpleNamespace(position=position[k], velocity=velocity[k],
                                    angular_velocity=angular_velocity[k],
                                    orientation=orientation)
            writer.write_frame(float(t), state, walls.points_at(float(t)).reshape(-1, 3))
        writer.mark_complete()
    finally:
        writer.close()
    return path
