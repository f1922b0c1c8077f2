"""trajectory.h5, its one owner: the layout (docs/design.md, "Contracts"), the writer and the
reader. Frames are appended and flushed one by one, so a killed run leaves a file readable up
to its last flushed frame."""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path

import h5py
import numpy as np

from ..integrate import StepStats

_STEP_COLUMNS = [f.name for f in fields(StepStats)]
TRAJECTORY_NAME = "trajectory.h5"


class TrajectoryWriter:
    def __init__(self, path: Path, model, step_size: float, epsilon: float,
                 frame_count: int | None = None, step_count: int | None = None,
                 attributes: dict | None = None):
        """A new file, or (frame_count/step_count given) an existing one cut back to that
        many frames and steps so a resumed run continues exactly after its checkpoint.
        attributes: more file attributes of a new file (a peer's code and settings)."""
        self.path = Path(path)
        self.model = model
        dim, n, w = model.dim, model.body_count, model.walls.count
        rot = 1 if dim == 2 else 3
        if frame_count is None:
            self.file = h5py.File(self.path, "w")
            f = self.file
            # `complete` turns true only when the run has taken all its steps
            f.attrs.update(dim=dim, h=step_size, epsilon=epsilon, body_count=n, complete=False)
            f.attrs.update(attributes or {})
            f.create_dataset("radius", data=model.radius)
            f.create_dataset("mass", data=model.mass)
            f.create_dataset("material", data=model.material)
            f.create_dataset("material_names", data=np.array(model.material_names, dtype="S"))
            self._grow("time", ())
            self._grow("position", (n, dim))
            self._grow("velocity", (n, dim))
            self._grow("angular_velocity", (n, rot))
            self._grow("orientation", (n, 1 if dim == 2 else 4))
            walls = f.create_group("walls")
            walls.create_dataset("normal", data=model.walls.normal.reshape(w, dim))
            walls.create_dataset("group", data=np.array(model.walls.group, dtype="S"))
            self._grow("walls/point", (w, dim))
            steps = f.create_group("steps")
            for name in _STEP_COLUMNS:
                dtype = h5py.string_dtype() if name == "status" else "f8"
                steps.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype,
                                     chunks=(1024,))
            self.frames = 0
            self.steps = 0
        else:
            self.file = h5py.File(self.path, "a")
            for name in ("time", "position", "velocity", "angular_velocity", "orientation",
                         "walls/point"):
                self.file[name].resize(frame_count, axis=0)
            for name in _STEP_COLUMNS:
                self.file["steps"][name].resize(step_count, axis=0)
            self.frames, self.steps = frame_count, step_count
            self.file.attrs["complete"] = False
        self._pending: list[StepStats] = []
        self.file.flush()

    def _grow(self, name, shape):
        self.file.create_dataset(name, shape=(0, *shape), maxshape=(None, *shape), dtype="f8",
                                 chunks=(1, *shape) if shape else (1024,))

    def add_step(self, stats: StepStats) -> None:
        self._pending.append(stats)

    def write_frame(self, time: float, state, wall_points: np.ndarray) -> None:
        f, k = self.file, self.frames
        for name, value in (("time", time), ("position", state.position),
                            ("velocity", state.velocity),
                            ("angular_velocity", state.angular_velocity),
                            ("orientation", state.orientation), ("walls/point", wall_points)):
            f[name].resize(k + 1, axis=0)
            f[name][k] = value
        self.frames += 1
        self._flush_steps()
        f.flush()

    def _flush_steps(self):
        if not self._pending:
            return
        steps, start = self.file["steps"], self.steps
        count = len(self._pending)
        for name in _STEP_COLUMNS:
            column = steps[name]
            column.resize(start + count, axis=0)
            column[start:] = [getattr(s, name) for s in self._pending]
        self.steps += count
        self._pending.clear()

    def mark_complete(self) -> None:
        self._flush_steps()
        self.file.attrs["complete"] = True
        self.file.flush()

    def close(self) -> None:
        if self.file.id.valid:
            self._flush_steps()
            self.file.flush()
            self.file.close()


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


def read_trajectory(path) -> Trajectory:
    """Read a run directory's trajectory.h5 (or the file itself), up to its last whole frame."""
    path = Path(path)
    if path.is_dir():
        path = path / TRAJECTORY_NAME
    if not path.exists():
        raise FileNotFoundError(f"no trajectory at {path}")
    try:                                  # a running job may hold the file open
        handle = h5py.File(path, "r", locking=False)
    except TypeError:
        handle = h5py.File(path, "r")
    with handle as f:
        dim = int(f.attrs["dim"])
        # a killed run may have grown some per-frame datasets one frame further than others
        per_frame = [f[name] for name in ("time", "position", "velocity", "angular_velocity",
                                          "orientation", "walls/point") if name in f]
        frames = min(d.shape[0] for d in per_frame)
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
