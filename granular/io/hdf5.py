"""trajectory.h5, its one owner: the layout (docs/design.md, "Contracts"), the writer and the
reader. It is written so that a writer killed at any instant leaves a file that opens and
holds every frame it reported.

Crash consistency: the file is written in HDF5's single-writer/multiple-reader (SWMR) mode,
in which the library orders its metadata writes so that the file on disk is consistent at
every instant (a SIGKILL leaves what the page cache holds, which is what a concurrent reader
would see). Each frame is appended and flushed; a frame counts once every per-frame dataset
has it and its CRC-32 (`frame_checksum`, over the frame's values of FRAME_DATASETS) matches:
a frame cut by a kill is not counted, a frame damaged later is reported by number. A file
left by a killed SWMR writer keeps its "open for writing" mark, so it is read with SWMR read
access (open_trajectory) and a resume rewrites it (TrajectoryWriter.resume_file).

A run over MPI ranks writes the "ranked" layout (io/trajectory_parts.py): each rank's bodies
in its own part file, joined into this file by virtual datasets; read_trajectory and
frame_arrays give its frames in global body order, as for a one-rank file."""
from __future__ import annotations

import contextlib
import errno
import os
import re
import zlib
from dataclasses import dataclass, field, fields
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np

from ..integrate import StepStats
from . import trajectory_parts as parts

_STEP_COLUMNS = [f.name for f in fields(StepStats)]
TRAJECTORY_NAME = "trajectory.h5"
FRAME_DATASETS = ("time", "position", "velocity", "angular_velocity", "orientation",
                  "walls/point")
CHECKSUM = "frame_checksum"
STATUS_BYTES = 160   # steps/status is fixed-length: variable-length strings live in a heap


class TrajectoryDamaged(ValueError):
    """trajectory.h5 cannot be read back as written: the message names the file and frame."""


@contextlib.contextmanager
def _writing(writer):
    """HDF5 reports a failed write (ENOSPC, EIO, ...) as a RuntimeError or OSError with the
    errno in its text: it becomes one OSError, and the file is closed at once, so that h5py
    does not retry the flush when the handle is collected (tracebacks, then a crash)."""
    try:
        yield
    except (RuntimeError, OSError) as error:
        found = re.search(r"errno = (\d+)", str(error))
        code = getattr(error, "errno", None) or (int(found.group(1)) if found else errno.EIO)
        handle = getattr(writer, "file", None)
        with contextlib.suppress(Exception):
            handle.close()
        raise OSError(code, os.strerror(code), str(writer.path)) from None


def _append_rows(group_id, name: str, rows: np.ndarray, start: int) -> None:
    """Extend dataset `name` of the group (or file) `group_id` to start + len(rows) along its
    first axis and write `rows` there. h5py's low-level calls: the same HDF5 operations as
    `f[name].resize(...)`, `f[name][k] = ...` (the dataset opened, extended, written and
    closed again), at a third of the time a frame took through the high-level objects (3D
    Brazil nut, 1001 bodies and 5 steps a frame: 9.8 -> 3.6 ms a frame)."""
    dataset = h5py.h5d.open(group_id, name.encode())
    shape = (start + rows.shape[0], *dataset.shape[1:])
    dataset.set_extent(shape)
    space = dataset.get_space()
    space.select_hyperslab((start,) + (0,) * (len(shape) - 1), rows.shape)
    dataset.write(h5py.h5s.create_simple(rows.shape), space, np.ascontiguousarray(rows))


def open_trajectory(path: Path) -> h5py.File:
    """Read-only handle, also of a file a killed writer left marked as open for writing. A
    ranked file is opened for SWMR reading always: its virtual datasets open the part files
    with the same access, and a part a killed rank left marked opens only so."""
    try:
        f = h5py.File(path, "r", locking=False)
        if not parts.is_ranked(f):
            return f
        f.close()
    except OSError:
        pass
    try:
        return h5py.File(path, "r", libver="latest", swmr=True, locking=False)
    except OSError as error:
        raise TrajectoryDamaged(f"{path}: damaged, HDF5 cannot open it "
                                f"({str(error).splitlines()[0]})") from None


def frame_checksum(values) -> int:
    crc = 0
    for value in values:
        crc = zlib.crc32(np.ascontiguousarray(value, dtype="<f8").tobytes(), crc)
    return crc


def committed_frames(f: h5py.File, verify: bool = False) -> int:
    """Frames held in full: every per-frame dataset has them and (files with checksums) the
    last one's checksum matches; with verify=True every frame is checked and a damaged one
    raises TrajectoryDamaged naming it."""
    names = [n for n in FRAME_DATASETS if n in f]
    frames = min(f[n].shape[0] for n in names)
    if CHECKSUM not in f:
        return frames
    frames = min(frames, f[CHECKSUM].shape[0])
    stored = f[CHECKSUM][:frames]
    ranked = parts.is_ranked(f)

    def intact(k):
        return frame_checksum(f[n][k] for n in names) == int(stored[k]) and \
            (not ranked or not parts.damaged_frames(f, k, k + 1))

    if frames and not intact(frames - 1):
        frames -= 1           # the frame a killed writer was flushing
    if verify:
        damaged = set(parts.damaged_frames(f, 0, frames)) if ranked else set()
        for k in range(frames):
            if k in damaged or frame_checksum(f[n][k] for n in names) != int(stored[k]):
                raise TrajectoryDamaged(
                    f"{f.filename}: frame {k} (t = {f['time'][k]:.6g} s) does not match its "
                    f"checksum: the file was damaged after it was written")
    return frames


class TrajectoryWriter:
    def __init__(self, path: Path, model, step_size: float, epsilon: float,
                 run_id: str = "", frame_count: int | None = None,
                 step_count: int | None = None, attributes: dict | None = None,
                 segments: list | None = None):
        """A new file, or (frame_count/step_count given) an existing one cut back to that
        many frames and steps so a resumed run continues exactly after its checkpoint.
        attributes: more file attributes of a new file (a peer's code and settings).
        segments: the ranked layout's [(first frame, ranks)] (trajectory_parts.py): the
        file then holds no per-body datasets, and the parts are joined as `ranked/`."""
        self.path = Path(path)
        self.model = model
        self.segments = segments
        self._pending: list[StepStats] = []
        with _writing(self):
            if frame_count is None:
                self._create(model, step_size, epsilon, run_id, attributes)
                self.frames = self.steps = 0
            else:
                self.resume_file(self.path, run_id, frame_count, step_count, segments)
                self.file = h5py.File(self.path, "a", libver="latest", locking=False)
                self.frames, self.steps = frame_count, step_count
            self.file.swmr_mode = True

    def _create(self, model, step_size, epsilon, run_id, attributes) -> None:
        dim, n, w = model.dim, model.body_count, model.walls.count
        f = self.file = h5py.File(self.path, "w", libver="latest", locking=False)
        # `complete` turns true only when the run has taken all its steps
        f.attrs.update(dim=dim, h=step_size, epsilon=epsilon, body_count=n, complete=False,
                       run_id=run_id)
        f.attrs.update(attributes or {})
        f.create_dataset("radius", data=model.radius)
        f.create_dataset("mass", data=model.mass)
        f.create_dataset("material", data=model.material)
        f.create_dataset("material_names", data=np.array(
            [name.encode() for name in model.material_names], dtype="S"))

        def grow(name, shape, dtype="f8"):
            # a zero-length axis (no walls) is left unlimited: chunks cannot be empty
            f.create_dataset(name, shape=(0, *shape), dtype=dtype,
                             maxshape=(None, *(s or None for s in shape)),
                             chunks=(1, *(s or 1 for s in shape)) if shape else (1024,))

        grow("time", ())
        if self.segments is None:
            for name, width in parts.widths(dim).items():
                grow(name, (n, width))
        else:
            f.attrs["layout"] = parts.LAYOUT
            parts.write_virtual(f, self.segments, n, dim, 0)
        grow(CHECKSUM, (), "u4")
        walls = f.create_group("walls")
        walls.create_dataset("normal", data=model.walls.normal.reshape(w, dim))
        walls.create_dataset("group", data=np.array(model.walls.group, dtype="S"))
        # the drive's period, which frames a drive outpaces cannot tell (observables.
        # shake_period)
        walls.create_dataset("period", data=model.walls.cycle_periods())
        grow("walls/point", (w, dim))
        for name in _STEP_COLUMNS:
            grow(f"steps/{name}", (), f"S{STATUS_BYTES}" if name == "status" else "f8")
        f.flush()

    @staticmethod
    def resume_file(path: Path, run_id: str, frame_count: int, step_count: int,
                    segments: list | None = None) -> None:
        """Rewrites `path` holding frames 0 .. frame_count - 1 and steps 0 .. step_count - 1,
        after checking that it belongs to run `run_id` and that those frames are intact (a
        SWMR file is cut back this way: it cannot shrink in place). segments: the ranked
        layout's, whose virtual datasets are made anew (the parts themselves are kept)."""
        tmp = path.with_name(path.name + ".tmp")
        if not path.exists():
            raise TrajectoryDamaged(f"{path}: missing; the run cannot be resumed without the "
                                    f"frames it wrote (start it again into a new --out)")
        with open_trajectory(path) as src:
            found = str(src.attrs.get("run_id", ""))
            if found != run_id:
                raise TrajectoryDamaged(f"{path}: belongs to another run (run id {found or '?'}, "
                                        f"config.yaml's is {run_id})")
            held = committed_frames(src, verify=True)
            # a column a later version added to StepStats is not in an older run's file
            older = [f for f in fields(StepStats) if f.name not in src["steps"]]
            steps_held = min(src["steps"][name].shape[0] for name in _STEP_COLUMNS
                             if name in src["steps"])
            if held < frame_count or steps_held < step_count:
                raise TrajectoryDamaged(f"{path}: holds {held} frames and {steps_held} steps; "
                                        f"the checkpoint needs {frame_count} and {step_count}")
            with h5py.File(tmp, "w", libver="latest", locking=False) as dst:
                dst.attrs.update(src.attrs)
                dst.attrs["complete"] = False

                def copy(name, item):
                    if name == "ranked" or name.startswith("ranked/") or \
                            (segments is not None and name in parts.BODY_DATASETS):
                        return            # joined anew, or moved into a part
                    if not isinstance(item, h5py.Dataset):
                        dst.require_group(name)
                        return
                    keep = (frame_count if name in FRAME_DATASETS or name == CHECKSUM else
                            step_count if name.startswith("steps/") else None)
                    if keep is None:
                        dst.create_dataset(name, data=item[()])
                    else:
                        dst.create_dataset(name, data=item[:keep], maxshape=item.maxshape,
                                           chunks=item.chunks)

                src.visititems(copy)
                for column in older:      # its default for the steps before this version
                    dst.create_dataset(f"steps/{column.name}",
                                       data=np.full(step_count, column.default, "f8"),
                                       maxshape=(None,), chunks=(1024,))
                if segments is not None and not parts.is_ranked(src):
                    # a one-rank file's bodies went to a part: its frames' own checksums
                    # cover what is left here, the time and the walls
                    dst[CHECKSUM][:] = [frame_checksum((dst["time"][k], dst["walls/point"][k]))
                                        for k in range(frame_count)]
                if segments is not None:
                    dst.attrs["layout"] = parts.LAYOUT
                    parts.write_virtual(dst, segments, int(src.attrs["body_count"]),
                                        int(src.attrs["dim"]), frame_count)
            os.replace(tmp, path)

    @property
    def last_time(self) -> float | None:
        """Time of the last frame written (None before the first)."""
        return float(self.file["time"][self.frames - 1]) if self.frames else None

    def add_step(self, stats: StepStats) -> None:
        self._pending.append(stats)

    def write_frame(self, time: float, state, wall_points: np.ndarray) -> None:
        """state: every body's (None in the ranked layout, whose parts hold them)."""
        f, k = self.file, self.frames
        values = (time, wall_points) if state is None else \
            (time, state.position, state.velocity, state.angular_velocity, state.orientation,
             wall_points)
        names = ("time", "walls/point") if state is None else FRAME_DATASETS
        with _writing(self):
            for name, value in zip(names, values):
                _append_rows(f.id, name, np.asarray(value, float)[np.newaxis], k)
            _append_rows(f.id, CHECKSUM, np.array([frame_checksum(values)], np.uint32), k)
            self._flush_steps()
            f.flush()
        self.frames += 1   # reported only once flushed

    def _flush_steps(self):
        if not self._pending:
            return
        steps = h5py.h5g.open(self.file.id, b"steps")
        for name in _STEP_COLUMNS:
            values = [getattr(s, name) for s in self._pending]
            _append_rows(steps, name, np.array([v.encode()[:STATUS_BYTES] for v in values],
                                               f"S{STATUS_BYTES}") if name == "status" else
                         np.asarray(values, float), self.steps)
        self.steps += len(self._pending)
        self._pending.clear()

    def mark_complete(self) -> None:
        with _writing(self):
            self._flush_steps()
            self.file.attrs["complete"] = True
            self.file.flush()

    def close(self) -> None:
        if self.file.id.valid:
            with _writing(self):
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
    # (W,) [s] each wall's drive period (Walls.cycle_periods; 0: none), None where the file
    # does not say (written before it was recorded, or by another program)
    wall_period: np.ndarray | None = None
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


def frame_arrays(f: h5py.File, k: int) -> SimpleNamespace:
    """Frame k's position, velocity, angular_velocity and orientation in global body order,
    from either layout."""
    if parts.is_ranked(f):
        return parts.frame_arrays(f, k)
    return SimpleNamespace(**{name: f[name][k] for name in parts.BODY_DATASETS})


def read_trajectory(path) -> Trajectory:
    """Read a run directory's trajectory.h5 (or the file itself), up to its last whole frame."""
    path = Path(path)
    if path.is_dir():
        path = path / TRAJECTORY_NAME
    if not path.exists():
        raise FileNotFoundError(f"no trajectory at {path}")
    with open_trajectory(path) as f:   # also a file a running or killed job holds open
        dim = int(f.attrs["dim"])
        # a killed run may have grown some per-frame datasets one frame further than others
        frames = committed_frames(f)
        time = np.asarray(f["time"][:frames], dtype=float)
        body_count = int(f["radius"].shape[0])
        rot, ori = (1, 1) if dim == 2 else (3, 4)

        joined = parts.read_frames(f, 0, frames) if parts.is_ranked(f) else None

        def frames_of(name, width):
            if joined is not None:
                return joined[name]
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
            wall_period = np.asarray(walls["period"][()], dtype=float) \
                if "period" in walls else None
        else:
            wall_normal, wall_point, wall_group = np.zeros((0, dim)), np.zeros((frames, 0, dim)), []
            wall_period = None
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
            steps=steps, path=path, wall_period=wall_period)
