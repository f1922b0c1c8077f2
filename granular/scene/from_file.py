"""Bodies read from a file (a config's `kind: file` body group): a CSV table, a LIGGGHTS data
file (atom_style granular / sphere) or a frame of a granular trajectory.h5, so that one
settled packing starts runs of every code. Positions are read as written (no rounding: a
CSV of 17 significant digits gives back the same doubles); bodies keep the file's order
(LIGGGHTS: ordered by atom id)."""
from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config.schema import ConfigError

FORMATS = ("csv", "liggghts", "trajectory")
SUFFIXES = {".csv": "csv", ".data": "liggghts", ".dat": "liggghts", ".h5": "trajectory",
            ".hdf5": "trajectory"}
AXES = "xyz"


@dataclass
class FileBodies:
    position: np.ndarray                  # (N, dim)
    radius: np.ndarray | None             # (N,); None: the file has none (the group's radius)
    velocity: np.ndarray | None           # (N, dim)
    angular_velocity: np.ndarray | None   # (N, 1|3)

    @property
    def count(self) -> int:
        return self.position.shape[0]


def file_format(path: str, format_: str, key: str) -> str:
    """The format named, or (auto) the one the file's suffix says."""
    if format_ != "auto":
        return format_
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise ConfigError(f"{key}.format: 'auto' cannot tell the format of {path!r} from its "
                          f"suffix; name it: one of {', '.join(repr(f) for f in FORMATS)} "
                          f"(auto knows {', '.join(sorted(SUFFIXES))})")
    return SUFFIXES[suffix]


def read_bodies(path, format_: str, dim: int, frame: int = -1, key: str = "file") -> FileBodies:
    """The bodies of `path` (`key`: the config key of the group's file section, for errors)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{key}.path: no file {str(path)!r}")
    kind = file_format(str(path), format_, key)
    reader = {"csv": _read_csv, "liggghts": _read_liggghts, "trajectory": _read_trajectory}
    try:
        bodies = reader[kind](path, dim, frame, key)
    except UnicodeDecodeError:
        raise ConfigError(f"{key}.path: {str(path)!r} is not a text file; a {kind} file is "
                          f"text (or set {key}.format)") from None
    if bodies.count == 0:
        raise ConfigError(f"{key}.path: {str(path)!r} holds no bodies")
    for name in ("position", "radius", "velocity", "angular_velocity"):
        values = getattr(bodies, name)
        if values is not None and not np.all(np.isfinite(values)):
            raise ConfigError(f"{key}.path: {str(path)!r} has a non-finite {name}")
    if bodies.radius is not None and np.any(bodies.radius <= 0):
        k = int(np.flatnonzero(bodies.radius <= 0)[0])
        raise ConfigError(f"{key}.path: body {k} of {str(path)!r} has radius "
                          f"{bodies.radius[k]:g}; radii must be > 0")
    return bodies


# ---- CSV ------------------------------------------------------------------------------------
def csv_columns(dim: int) -> dict[str, list[str]]:
    axes = AXES[:dim] if dim == 3 else "xy"
    spin = ["wx", "wy", "wz"] if dim == 3 else ["w"]
    return dict(position=list(axes), radius=["radius"], velocity=[f"v{a}" for a in axes],
                angular_velocity=spin)


def _read_csv(path: Path, dim: int, frame: int, key: str) -> FileBodies:
    with open(path, newline="", encoding="utf-8") as handle:
        rows = [row for row in csv.reader(handle)
                if row and not row[0].lstrip().startswith("#")]
    columns = csv_columns(dim)
    expected = (f"a header row naming {','.join(columns['position'])} (required), radius, "
                f"{','.join(columns['velocity'])} and {','.join(columns['angular_velocity'])}")
    if not rows:
        raise ConfigError(f"{key}.path: {str(path)!r} is empty; expected {expected}")
    header = [name.strip().lower() for name in rows[0]]
    unknown = [name for name in header if name not in sum(columns.values(), [])]
    if unknown:
        raise ConfigError(f"{key}.path: {str(path)!r} has column {unknown[0]!r}; expected "
                          f"{expected} (dim = {dim})")
    if len(set(header)) != len(header):
        raise ConfigError(f"{key}.path: {str(path)!r} names a column twice: {header}")
    try:
        table = np.array([[float(v) for v in row] for row in rows[1:]], dtype=float)
    except ValueError as error:
        raise ConfigError(f"{key}.path: {str(path)!r}: {error} (every row after the header "
                          f"is {len(header)} numbers)") from None
    if table.size and table.shape[1] != len(header) or any(len(r) != len(header)
                                                          for r in rows[1:]):
        raise ConfigError(f"{key}.path: {str(path)!r}: every row after the header must hold "
                          f"{len(header)} numbers, one per column of {header}")
    table = table.reshape(-1, len(header))

    def take(name, required=False):
        names = columns[name]
        present = [n in header for n in names]
        if not any(present):
            if required:
                raise ConfigError(f"{key}.path: {str(path)!r} lacks the columns "
                                  f"{','.join(names)}; expected {expected}")
            return None
        if not all(present):
            missing = [n for n, p in zip(names, present) if not p]
            raise ConfigError(f"{key}.path: {str(path)!r} has {name} columns but not "
                              f"{','.join(missing)}")
        return table[:, [header.index(n) for n in names]]

    radius = take("radius")
    return FileBodies(take("position", required=True), None if radius is None else radius[:, 0],
                      take("velocity"), take("angular_velocity"))


def write_csv(path, position, radius, velocity=None) -> Path:
    """A CSV `read_bodies` reads back to the same doubles (17 significant digits)."""
    position = np.asarray(position, float)
    dim = position.shape[1]
    columns = csv_columns(dim)
    header = columns["position"] + columns["radius"]
    table = [position, np.asarray(radius, float)[:, None]]
    if velocity is not None:
        header += columns["velocity"]
        table.append(np.asarray(velocity, float))
    path = Path(path)
    np.savetxt(path, np.hstack(table), delimiter=",", fmt="%.17g", header=",".join(header),
               comments="")
    return path


# ---- LIGGGHTS data file ---------------------------------------------------------------------
def _read_liggghts(path: Path, dim: int, frame: int, key: str) -> FileBodies:
    """`atom_style granular` / `sphere` data: Atoms lines `id type diameter density x y z`
    (optionally 3 image flags), Velocities lines `id vx vy vz wx wy wz`."""
    if dim != 3:
        raise ConfigError(f"{key}.format: a LIGGGHTS data file holds 3D spheres; dim is {dim}")
    lines = path.read_text(encoding="utf-8").splitlines()
    sections, name = {}, None
    for number, raw in enumerate(lines[1:], start=2):   # line 1 is the title
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if line[0].isalpha():           # a section keyword; header lines start with numbers
            name = line
            sections[name] = []
        elif name is not None:
            sections[name].append((number, line.split()))
    if "Atoms" not in sections:
        raise ConfigError(f"{key}.path: {str(path)!r} has no Atoms section; expected a "
                          f"LIGGGHTS data file (atom_style granular or sphere)")

    def table(name, widths):
        rows = sections.get(name)
        if rows is None:
            return None
        out = []
        for number, words in rows:
            if len(words) not in widths:
                raise ConfigError(
                    f"{key}.path: {str(path)!r} line {number}: {name} lines of atom_style "
                    f"granular/sphere hold {' or '.join(map(str, widths))} values, got "
                    f"{len(words)}")
            try:
                out.append([float(w) for w in words[:min(widths)]])
            except ValueError:
                raise ConfigError(f"{key}.path: {str(path)!r} line {number}: not a number in "
                                  f"{' '.join(words)}") from None
        return np.array(out).reshape(-1, min(widths))

    atoms = table("Atoms", (7, 10))
    order = np.argsort(atoms[:, 0], kind="stable")
    atoms = atoms[order]
    velocities = table("Velocities", (7,))
    velocity = spin = None
    if velocities is not None:
        by_id = {int(row[0]): row[1:] for row in velocities}
        missing = [int(i) for i in atoms[:, 0] if int(i) not in by_id]
        if missing:
            raise ConfigError(f"{key}.path: {str(path)!r}: atom {missing[0]} has no "
                              f"Velocities line")
        rows = np.array([by_id[int(i)] for i in atoms[:, 0]])
        velocity, spin = rows[:, :3], rows[:, 3:]
    return FileBodies(atoms[:, 4:7], 0.5 * atoms[:, 2], velocity, spin)


# ---- granular trajectory.h5 -----------------------------------------------------------------
def _read_trajectory(path: Path, dim: int, frame: int, key: str) -> FileBodies:
    from ..io.hdf5 import read_trajectory

    try:
        trajectory = read_trajectory(path)
    except (OSError, KeyError, ValueError) as error:
        raise ConfigError(f"{key}.path: {str(path)!r} is not a readable granular "
                          f"trajectory.h5 ({error})") from None
    if trajectory.dim != dim:
        raise ConfigError(f"{key}.path: {str(path)!r} is a {trajectory.dim}D run; dim is {dim}")
    try:
        k = trajectory.frame_index(frame)
    except ValueError as error:
        raise ConfigError(f"{key}.frame: {error}") from None
    return FileBodies(trajectory.position[k].copy(), trajectory.radius.copy(),
                      trajectory.velocity[k].copy(), trajectory.angular_velocity[k].copy())
