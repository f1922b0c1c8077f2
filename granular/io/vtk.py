"""ParaView output: one XML UnstructuredGrid (.vtu) per frame for the bodies, one for the walls,
and a .pvd collection that lists them with their times.

Layout under the writer's directory (the run directory's `vtk/`):

    frames.pvd            <DataSet timestep=t part=0 file=frame_NNNNN.vtu/> (+ part=1 walls)
    frame_NNNNN.vtu       one VTK_VERTEX per body; points are 3D (z = 0 in 2D)
    walls_NNNNN.vtu       the walls as finite surfaces (quads in 3D, line segments in 2D)

Point data of a frame: `radius`, `velocity` (3), `angular_velocity` (3; a 2D spin w is
(0, 0, w)), `orientation` (quaternion [w, x, y, z]; a 2D angle a is the rotation about z,
[cos a/2, 0, 0, sin a/2]), `body_id`, `species` (material index), `mass`.
In ParaView: open frames.pvd, add a Glyph filter with Glyph Type = Sphere, Scale Array =
radius, Scale Factor = 2 (the sphere source has radius 0.5) and Glyph Mode = All Points.

Cell data of the walls: `wall_id` (index into Model.walls), `group_id` (index of the wall's
group name in first-seen order), `normal` (3, the inward normal). Planes that share a group
name and are all axis aligned (at most one per side) form a box: each is drawn as its face,
clipped to the box; a side with no plane (an open top) extends to the bodies' extent seen so
far. Any other plane is a square patch centred under the bodies and as wide as they spread.

The .vtu files are written by meshio (binary, uncompressed: zlib took 13x longer at 10^5
bodies for 25 % less disk); this module writes only the small .pvd collection itself. Each
.vtu is written to a temporary name, flushed to disk and renamed into place before the .pvd
lists it; the .pvd gets each frame's entry in place (one write of the entry and the closing
tags, flushed to disk), so a killed run leaves a collection of every frame it finished. (A
kill inside that one write can tear the closing tags; the next writer on the directory, a
resume, keeps the whole entries and writes the collection anew.)
"""
from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import meshio
import numpy as np

_FRAME_FILE = re.compile(r"^(frame|walls)_(\d+)\.vtu$")
_PVD_HEAD = ['<?xml version="1.0"?>\n',
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n',
             '<Collection>\n']
_PVD_TAIL = b"</Collection>\n</VTKFile>\n"
# a whole entry line of the collection (what _read_pvd keeps of a torn file)
_DATASET = re.compile(r'<DataSet timestep="([^"]+)" group="" part="(\d)" file="([^"]+)"/>\n')


def _temporary(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp")


def _push_into_place(temporary: Path, path: Path) -> None:
    """Flush a finished temporary file to disk, then rename it over `path`."""
    with open(temporary, "rb+") as handle:
        os.fsync(handle.fileno())
    os.replace(temporary, path)


def _write_atomically(path: Path, content: bytes) -> None:
    temporary = _temporary(path)
    temporary.write_bytes(content)
    _push_into_place(temporary, path)


def _write_vtu(path: Path, points: np.ndarray, cell_type: str, cells: np.ndarray,
               point_data: dict | None = None, cell_data: dict | None = None) -> None:
    """One UnstructuredGrid of a single cell type (meshio's names: vertex, line, quad)."""
    mesh = meshio.Mesh(points, [(cell_type, cells)], point_data=point_data or {},
                       cell_data={name: [values] for name, values in (cell_data or {}).items()})
    temporary = _temporary(path)
    meshio.write(temporary, mesh, file_format="vtu", binary=True, compression=None)
    _push_into_place(temporary, path)


# ---- conversions --------------------------------------------------------------------------
def pad3(vectors: np.ndarray) -> np.ndarray:
    """(N, 2) or (N, 3) -> (N, 3), z = 0 for 2D."""
    vectors = np.asarray(vectors, dtype=float)
    if vectors.shape[1] == 3:
        return vectors
    return np.hstack([vectors, np.zeros((vectors.shape[0], 3 - vectors.shape[1]))])


def spin3(angular_velocity: np.ndarray) -> np.ndarray:
    """(N, 1) spin about z in 2D -> (N, 3) (0, 0, w); (N, 3) unchanged."""
    angular_velocity = np.asarray(angular_velocity, dtype=float)
    if angular_velocity.shape[1] == 3:
        return angular_velocity
    out = np.zeros((angular_velocity.shape[0], 3))
    out[:, 2] = angular_velocity[:, 0]
    return out


def quaternion(orientation: np.ndarray) -> np.ndarray:
    """(N, 1) angle about z -> (N, 4) [cos a/2, 0, 0, sin a/2]; (N, 4) unchanged."""
    orientation = np.asarray(orientation, dtype=float)
    if orientation.shape[1] == 4:
        return orientation
    half = 0.5 * orientation[:, 0]
    out = np.zeros((orientation.shape[0], 4))
    out[:, 0] = np.cos(half)
    out[:, 3] = np.sin(half)
    return out


# ---- wall geometry ------------------------------------------------------------------------
def _axis_of(normal: np.ndarray) -> tuple[int, int] | None:
    """(axis, sign) of an axis-aligned unit normal, None otherwise."""
    axis = int(np.argmax(np.abs(normal)))
    if abs(abs(normal[axis]) - 1.0) > 1e-9:
        return None
    return axis, (1 if normal[axis] > 0 else -1)


def _tangents(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit u, v with u x v = normal (3D)."""
    helper = np.zeros(3)
    helper[int(np.argmin(np.abs(normal)))] = 1.0
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(normal, u)


class WallSurfaces:
    """Finite pieces of the infinite wall planes of a model, for drawing.

    `boxes`: group name -> the wall indices that form an axis-aligned box; `lone`: the other
    wall indices. `patches(wall_points, position, radius)` gives (points (P, 3), cells (C, k))
    with k = 2 (segments) in 2D or 4 (quads, ordered so their right-hand normal is the inward
    normal) in 3D, one cell per wall, in wall order.
    """

    def __init__(self, walls, dim: int):
        self.dim = dim
        self.normal = np.asarray(walls.normal, dtype=float).reshape(-1, dim)
        self.group_names: list[str] = list(dict.fromkeys(walls.group))
        self.group_id = np.array([self.group_names.index(g) for g in walls.group], np.int32)
        self.boxes: dict[str, list[int]] = {}
        members: dict[str, list[int]] = {}
        for index, name in enumerate(walls.group):
            members.setdefault(name, []).append(index)
        for name, indices in members.items():
            sides = [_axis_of(self.normal[i]) for i in indices]
            if len(indices) >= 2 and None not in sides and len(set(sides)) == len(sides):
                self.boxes[name] = indices
        boxed = {i for indices in self.boxes.values() for i in indices}
        self.lone = [i for i in range(self.normal.shape[0]) if i not in boxed]
        # per box wall: (axis, sign), and in 3D its face's two other axes in the corner order
        # whose right-hand normal is the inward one (fixed by the axis and sign alone)
        self._side = {i: _axis_of(self.normal[i]) for i in boxed}
        self._face_axes = {i: self._face_order(i) for i in boxed} if dim == 3 else {}
        # extent of an open side of a box, relative to the opposite plane: grows to the
        # farthest the bodies have reached, so the drawn box stays put between frames
        self._open_span: dict[tuple[str, int, int], float] = {}

    def _face_order(self, i: int) -> tuple[int, int]:
        """The box wall i's other two axes (a, b), ordered so that the corners (0, 0), (1, 0),
        (1, 1), (0, 1) in (a, b) turn about the wall's inward normal."""
        axis, sign = self._side[i]
        a, b = [k for k in range(3) if k != axis]
        # e_a x e_b is +e_axis for the cyclic order (axis, a, b)
        return (a, b) if ((a - axis) % 3 == 1) == (sign > 0) else (b, a)

    @property
    def count(self) -> int:
        return self.normal.shape[0]

    def _box_bounds(self, name, indices, wall_points, low_bodies, high_bodies):
        lower, upper = low_bodies.copy(), high_bodies.copy()
        present = {}
        for i in indices:
            axis, sign = self._side[i]
            present[(axis, sign)] = wall_points[i, axis]
        for axis in range(self.dim):
            has_low, has_high = (axis, 1) in present, (axis, -1) in present
            if has_low:
                lower[axis] = present[(axis, 1)]
            if has_high:
                upper[axis] = present[(axis, -1)]
            if has_low != has_high:
                key = (name, axis, 1 if has_low else -1)
                reach = (high_bodies[axis] - lower[axis]) if has_low \
                    else (upper[axis] - low_bodies[axis])
                span = max(self._open_span.get(key, 0.0), reach, 1e-12)
                self._open_span[key] = span
                if has_low:
                    upper[axis] = lower[axis] + span
                else:
                    lower[axis] = upper[axis] - span
        return lower, upper

    def patches(self, wall_points: np.ndarray, position: np.ndarray,
                radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dim = self.dim
        wall_points = np.asarray(wall_points, dtype=float).reshape(-1, dim)
        if position.shape[0]:
            low_bodies = np.min(position - radius[:, None], axis=0)
            high_bodies = np.max(position + radius[:, None], axis=0)
        else:
            low_bodies, high_bodies = -np.ones(dim), np.ones(dim)
        corners = [None] * self.count
        for name, indices in self.boxes.items():
            lower, upper = self._box_bounds(name, indices, wall_points, low_bodies, high_bodies)
            for i in indices:
                axis, _ = self._side[i]
                c = wall_points[i, axis]
                if dim == 2:        # a segment
                    other = 1 - axis
                    face = np.zeros((2, 3))
                    face[:, axis] = c
                    face[:, other] = lower[other], upper[other]
                else:               # a quad
                    a, b = self._face_axes[i]
                    face = np.empty((4, 3))
                    face[:, axis] = c
                    face[:, a] = lower[a], upper[a], upper[a], lower[a]
                    face[:, b] = lower[b], lower[b], upper[b], upper[b]
                corners[i] = face
        centre = 0.5 * (low_bodies + high_bodies)
        half = 0.5 * float(np.max(high_bodies - low_bodies))
        for i in self.lone:
            n, p = self.normal[i], wall_points[i]
            foot = centre - np.dot(centre - p, n) * n
            if dim == 2:
                t = np.array([-n[1], n[0]])
                corners[i] = pad3(np.array([foot - half * t, foot + half * t]))
            else:
                u, v = _tangents(n)
                corners[i] = np.array([foot - half * u - half * v, foot + half * u - half * v,
                                       foot + half * u + half * v, foot - half * u + half * v])
        if not corners:
            return np.zeros((0, 3)), np.zeros((0, 2 if dim == 2 else 4), np.int64)
        points = np.vstack(corners)
        k = 2 if dim == 2 else 4
        return points, np.arange(points.shape[0], dtype=np.int64).reshape(-1, k)


# ---- the writer ---------------------------------------------------------------------------
def body_point_data(state, radius, body_id, species, mass) -> dict:
    """The point data of a frame's bodies (the module docstring lists them)."""
    return {
        "radius": radius,
        "velocity": pad3(state.velocity),
        "angular_velocity": spin3(state.angular_velocity),
        "orientation": quaternion(state.orientation),
        "body_id": body_id,
        "species": species,
        "mass": mass,
    }


def write_bodies(path: Path, state, radius, body_id, species, mass,
                 extra: dict | None = None) -> None:
    """One .vtu of the bodies (one VTK_VERTEX each) with their point data (and `extra`)."""
    point_data = body_point_data(state, radius, body_id, species, mass)
    point_data.update(extra or {})
    _write_vtu(path, pad3(state.position), "vertex",
               np.arange(radius.shape[0], dtype=np.int64).reshape(-1, 1),
               point_data=point_data)


class VTKWriter:
    """Writes frames of a run for ParaView (see the module docstring for the files).

    `directory` is the run directory (files go to `directory/vtk/`) or that `vtk/` folder
    itself. An existing frames.pvd there is continued: the next frame gets the next number;
    on resume call `truncate(frame_count)` first to drop frames written after the checkpoint.
    """

    PVD_NAME = "frames.pvd"

    def __init__(self, directory: Path, model):
        directory = Path(directory)
        self.directory = directory if directory.name == "vtk" else directory / "vtk"
        self.directory.mkdir(parents=True, exist_ok=True)
        self.model = model
        self.dim = int(model.dim)
        self.radius = np.asarray(model.radius, dtype=float)
        self.species = np.asarray(model.material, dtype=np.int32)
        self.mass = np.asarray(model.mass, dtype=float)
        self.body_id = np.arange(self.radius.shape[0], dtype=np.int64)
        self.surfaces = WallSurfaces(model.walls, self.dim) if model.walls.count else None
        self._entries: list[tuple[float, str, str | None]] = self._read_pvd()
        # where the .pvd's closing tags start, once this writer wrote the whole file: a
        # frame's entry then goes in there with the tags after it (_append_pvd)
        self._tail_at: int | None = None
        self.closed = False

    @property
    def pvd_path(self) -> Path:
        return self.directory / self.PVD_NAME

    @property
    def frame_count(self) -> int:
        return len(self._entries)

    @property
    def times(self) -> list[float]:
        return [entry[0] for entry in self._entries]

    def _read_pvd(self) -> list[tuple[float, str, str | None]]:
        if not self.pvd_path.exists():
            return []
        text = self.pvd_path.read_text()
        try:
            found = [(e.get("timestep"), e.get("part", "0"), e.get("file"))
                     for e in ElementTree.fromstring(text).iter("DataSet")]
        except ElementTree.ParseError:      # a run killed inside _append_pvd's one write
            found = _DATASET.findall(text)
        frames: dict[str, float] = {}
        walls: dict[str, str] = {}
        for time, part, file in found:
            if part == "0":
                frames[file] = float(time)
            else:
                walls[file.replace("walls_", "frame_")] = file
        return [(time, file, walls.get(file)) for file, time in frames.items()]

    @staticmethod
    def _entry(time: float, frame_file: str, walls_file: str | None) -> str:
        line = f'<DataSet timestep="{time!r}" group="" part="0" file="{frame_file}"/>\n'
        if walls_file is not None:
            line += f'<DataSet timestep="{time!r}" group="" part="1" file="{walls_file}"/>\n'
        return line

    def _write_pvd(self) -> None:
        """The whole collection, written to a temporary file and renamed into place."""
        listed = "".join(_PVD_HEAD + [self._entry(*entry) for entry in self._entries]).encode()
        _write_atomically(self.pvd_path, listed + _PVD_TAIL)
        self._tail_at = len(listed)

    def _append_pvd(self) -> None:
        """The last frame's entry added in place: one write of the entry and the closing tags
        over the old closing tags, then fsync. (Rewriting the whole file each frame cost
        1.7 ms a frame at 400 frames and 12.9 ms at 4000: quadratic in a run's length.) A
        kill inside that write can leave the tags torn; the next writer on the directory (a
        resume) reads the entries that are whole and writes the file anew."""
        if self._tail_at is None:
            self._write_pvd()
            return
        entry = self._entry(*self._entries[-1]).encode()
        handle = os.open(self.pvd_path, os.O_WRONLY)
        try:
            os.pwrite(handle, entry + _PVD_TAIL, self._tail_at)
            os.fsync(handle)
        finally:
            os.close(handle)
        self._tail_at += len(entry)

    def write_frame(self, time: float, state, wall_points: np.ndarray) -> None:
        if self.closed:
            raise RuntimeError("VTKWriter.write_frame after close()")
        index = len(self._entries)
        n = self.radius.shape[0]
        if state.position.shape != (n, self.dim):
            raise ValueError(f"state has positions of shape {state.position.shape}, the model "
                             f"({n} bodies in {self.dim}D) needs {(n, self.dim)}")
        frame_file = f"frame_{index:05d}.vtu"
        write_bodies(self.directory / frame_file, state, self.radius, self.body_id,
                     self.species, self.mass)
        walls_file = self._write_walls(index, wall_points, np.asarray(state.position, float),
                                       self.radius)
        self._entries.append((float(time), frame_file, walls_file))
        self._append_pvd()

    def _write_walls(self, index: int, wall_points, position, radius) -> str | None:
        """walls_NNNNN.vtu, the walls drawn around the bodies at `position`; its name."""
        if self.surfaces is None:
            return None
        points, cells = self.surfaces.patches(wall_points, position, radius)
        cell_data = {"wall_id": np.arange(cells.shape[0], dtype=np.int32),
                     "group_id": self.surfaces.group_id,
                     "normal": pad3(self.surfaces.normal)}
        walls_file = f"walls_{index:05d}.vtu"
        _write_vtu(self.directory / walls_file, points,
                   "line" if cells.shape[1] == 2 else "quad", cells, cell_data=cell_data)
        return walls_file

    def truncate(self, frame_count: int) -> None:
        """Keep frames 0 .. frame_count - 1: drop the rest from the .pvd and delete their files
        (also stray ones a killed run wrote but never listed)."""
        if frame_count < 0:
            raise ValueError(f"frame_count must be >= 0, got {frame_count}")
        self._entries = self._entries[:frame_count]
        self._write_pvd()
        for path in self.directory.iterdir():
            match = _FRAME_FILE.match(path.name)
            if match and int(match.group(2)) >= frame_count:
                path.unlink()
            elif path.name.startswith(".") and path.name.endswith(".tmp"):
                path.unlink()

    def close(self) -> None:
        """Every frame is already on disk; this only refuses further writes."""
        self.closed = True

    def __enter__(self) -> "VTKWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
