"""Reading `trajectory.h5` (the layout of DESIGN.md, "Contracts") into memory."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

TRAJECTORY_NAME = "trajectory.h5"


@dataclass
class Trajectory:
    """All frames of a run. F frames, N bodies, W walls; SI units; vertical = last axis."""

    dim: int
    step_size: float                 # h [s]
    epsilon: float                   # contact activation distance [m]
    time: np.ndarray                 # (F,)
    position: np.ndarray             # (F, N, dim)
    velocity: np.ndarray             # (F, N, dim)
    angular_velocity: np.ndarray     # (F, N, 1|3)
    orientation: np.ndarray          # (F, N, 1|4)
    radius: np.ndarray               # (N,)
    mass: np.ndarray                 # (N,)
    wall_point: np.ndarray           # (F, W, dim)
    wall_normal: np.ndarray          # (W, dim)
    wall_group: list[str]            # (W,)
    steps: dict[str, np.ndarray] = field(default_factory=dict)
    path: Path | None = None

    @property
    def frame_count(self) -> int:
        return self.time.shape[0]

    @property
    def body_count(self) -> int:
        return self.radius.shape[0]

    def frame_index(self, frame: int) -> int:
        """A frame number, negative counting from the end, checked against the frame count."""
        count = self.frame_count
        if not -count <= frame < count:
            raise ValueError(f"frame {frame} out of range: the run has {count} frames "
                             f"(0..{count - 1}, or -1..-{count})")
        return frame % count


def _strings(values) -> list[str]:
    values = np.atleast_1d(np.asarray(values))
    return [v.decode() if isinstance(v, bytes) else str(v) for v in values.tolist()]


def _wall_groups(walls, count: int) -> list[str]:
    for key in ("group", "groups", "group_names", "group_name"):
        if key in walls.attrs:
            return _strings(walls.attrs[key])
        if key in walls:
            return _strings(walls[key][()])
    return ["walls"] * count


def load_trajectory(path) -> Trajectory:
    """Read a run directory's trajectory.h5 (or the file itself)."""
    import h5py

    path = Path(path)
    if path.is_dir():
        path = path / TRAJECTORY_NAME
    if not path.exists():
        raise FileNotFoundError(f"no trajectory at {path}")
    from granular.io.hdf5 import committed_frames, open_trajectory

    with open_trajectory(path) as f:   # also a file a running or killed job holds open
        dim = int(f.attrs["dim"])
        # a killed run may have grown some per-frame datasets one frame further than others
        frames = committed_frames(f)
        time = np.asarray(f["time"][:frames], dtype=float)
        body_count = int(f["radius"].shape[0])
        rot, ori = (1, 1) if dim == 2 else (3, 4)

        def frames_of(name, width):
            if name not in f:
                return np.zeros((frames, body_count, width))
            return np.asarray(f[name][:frames], dtype=float)

        position = frames_of("position", dim)
        velocity = frames_of("velocity", dim)
        angular_velocity = frames_of("angular_velocity", rot)
        orientation = frames_of("orientation", ori)
        if "walls" in f and "normal" in f["walls"]:
            walls = f["walls"]
            wall_normal = np.asarray(walls["normal"][()], dtype=float).reshape(-1, dim)
            wall_point = np.asarray(walls["point"][()], dtype=float)
            if wall_point.ndim == 3:
                wall_point = wall_point[:frames]
            if wall_point.ndim == 2:        # static walls stored once
                wall_point = np.broadcast_to(wall_point, (frames,) + wall_point.shape).copy()
            wall_group = _wall_groups(walls, wall_normal.shape[0])
        else:
            wall_normal, wall_point, wall_group = np.zeros((0, dim)), np.zeros((frames, 0, dim)), []
        steps = {}
        if "steps" in f:
            for key, dataset in f["steps"].items():
                if isinstance(dataset, h5py.Dataset) and dataset.dtype.kind in "biuf":
                    steps[key] = np.asarray(dataset[()])
        return Trajectory(
            dim=dim, step_size=float(f.attrs.get("h", np.nan)),
            epsilon=float(f.attrs.get("epsilon", np.nan)), time=time, position=position,
            velocity=velocity, angular_velocity=angular_velocity, orientation=orientation,
            radius=np.asarray(f["radius"][()], dtype=float),
            mass=np.asarray(f["mass"][()], dtype=float) if "mass" in f else np.ones(body_count),
            wall_point=wall_point, wall_normal=wall_normal, wall_group=wall_group,
            steps=steps, path=path)
