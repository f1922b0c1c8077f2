"""LIGGGHTS: a granular scene as an input script (+ data file, + STL of a moving container),
the runner, and the reader of its `dump custom` frames.

Contact model: `pair_style gran model hertz tangential history` (Hertz normal, Mindlin no-slip
tangential with Coulomb limit, Tsuji viscous damping from the restitution), walls with the same
model: static walls as `primitive` planes, a shaken container as one STL mesh moved by
`fix move/mesh ... wiggle`, defined when the drive starts (so it follows granular's
A sin(2 pi f (t - start))). Integration `fix nve/sphere`, the time step of `PeerScene`.
"""
from __future__ import annotations

import re
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config.loader import slug
from .scene import PeerScene

INSTALL = "apt-get install liggghts (Debian/Ubuntu; the program is `liggghts`)"
EXECUTABLES = ("liggghts", "lmp_auto", "lmp_serial")
INPUT_NAME = "in.granular"
DATA_NAME = "bodies.data"
MESH_NAME = "container.stl"
FRAME_DIR = "frames"
_AXES = "xyz"


class PeerError(RuntimeError):
    """A peer program is missing, failed or ran past its timeout."""


def executable() -> str | None:
    for name in EXECUTABLES:
        path = shutil.which(name)
        if path:
            return path
    return None


def _g(x: float) -> str:
    return f"{float(x):.12g}"


def _exact(x: float) -> str:
    """A number the reader parses back to the same double."""
    return f"{float(x):.17g}"


def _domain(scene: PeerScene) -> tuple[np.ndarray, np.ndarray]:
    """A box holding the container (and the drive's travel) with room above an open top."""
    span = scene.box_upper - scene.box_lower
    pad = 4 * scene.radius.max() + np.abs(scene.drive_amplitude)
    lower = np.minimum(scene.box_lower, scene.position.min(axis=0) - scene.radius.max()) - pad
    upper = np.maximum(scene.box_upper, scene.position.max(axis=0) + scene.radius.max()) + pad
    upper[-1] += span[-1]
    return lower, upper


def write_data(scene: PeerScene, path: Path) -> Path:
    lower, upper = _domain(scene)
    lines = ["LIGGGHTS data file written by granular", "",
             f"{scene.body_count} atoms", f"{len(scene.materials)} atom types", ""]
    for axis in range(3):
        lines.append(f"{_g(lower[axis])} {_g(upper[axis])} {_AXES[axis]}lo {_AXES[axis]}hi")
    lines += ["", "Atoms", ""]
    for i in range(scene.body_count):
        density = scene.mass[i] / (4 / 3 * np.pi * scene.radius[i]**3)
        x, y, z = scene.position[i]
        lines.append(f"{i + 1} {scene.body_material[i] + 1} {_exact(2 * scene.radius[i])} "
                     f"{_exact(density)} {_exact(x)} {_exact(y)} {_exact(z)}")
    lines += ["", "Velocities", ""]
    for i in range(scene.body_count):
        vx, vy, vz = scene.velocity[i]
        lines.append(f"{i + 1} {_exact(vx)} {_exact(vy)} {_exact(vz)} 0 0 0")
    path.write_text("\n".join(lines) + "\n")
    return path


def _rectangle(axis: int, coordinate: float, lower, upper) -> list[np.ndarray]:
    """Two triangles covering the plane x[axis] = coordinate over [lower, upper]."""
    a, b = [k for k in range(3) if k != axis]
    corners = []
    for ua, ub in ((lower[a], lower[b]), (upper[a], lower[b]), (upper[a], upper[b]),
                   (lower[a], upper[b])):
        p = np.zeros(3)
        p[axis], p[a], p[b] = coordinate, ua, ub
        corners.append(p)
    return [np.array([corners[0], corners[1], corners[2]]),
            np.array([corners[0], corners[2], corners[3]])]


def write_mesh(scene: PeerScene, path: Path) -> Path:
    """ASCII STL of the container's planes, each a rectangle a little larger than the box."""
    margin = 2 * scene.radius.max()
    lower, upper = scene.box_lower - margin, scene.box_upper + margin
    lines = ["solid container"]
    for wall in scene.walls:
        for triangle in _rectangle(wall.axis, wall.coordinate, lower, upper):
            normal = np.zeros(3)
            normal[wall.axis] = wall.sign
            lines.append(f"  facet normal {_g(normal[0])} {_g(normal[1])} {_g(normal[2])}")
            lines.append("    outer loop")
            for vertex in triangle:
                lines.append(f"      vertex {_g(vertex[0])} {_g(vertex[1])} {_g(vertex[2])}")
            lines.append("    endloop")
            lines.append("  endfacet")
    lines.append("endsolid container")
    path.write_text("\n".join(lines) + "\n")
    return path


def _per_type(values) -> str:
    return " ".join(_g(v) for v in values)


def _per_pair(matrix: np.ndarray) -> str:
    return f"{matrix.shape[0]} " + " ".join(_g(v) for v in np.asarray(matrix).ravel())


def input_script(scene: PeerScene) -> str:
    """The LIGGGHTS input (reads DATA_NAME, and MESH_NAME for a shaken container)."""
    m = scene.materials
    g = np.linalg.norm(scene.gravity)
    skin = 0.5 * scene.radius.max()
    lines = [
        f"# {slug(scene.name)}: exported by granular (granular.peers.liggghts); SI units",
        "atom_style granular", "atom_modify map array", "boundary m m m", "newton off",
        "communicate single vel yes", "units si", "hard_particles yes", "processors 1 1 1",
        f"read_data {DATA_NAME}",
        f"neighbor {_g(skin)} bin", "neigh_modify delay 0",
        "",
        "# Hertz-Mindlin with Tsuji damping from the restitution; pair friction from granular",
        f"fix materials_E all property/global youngsModulus peratomtype "
        f"{_per_type(x.youngs_modulus for x in m)}",
        f"fix materials_nu all property/global poissonsRatio peratomtype "
        f"{_per_type(x.poisson_ratio for x in m)}",
        f"fix materials_e all property/global coefficientRestitution peratomtypepair "
        f"{_per_pair(scene.restitution)}",
        f"fix materials_mu all property/global coefficientFriction peratomtypepair "
        f"{_per_pair(scene.friction)}",
        "pair_style gran model hertz tangential history",
        "pair_coeff * *",
        f"timestep {_g(scene.time_step)}",
        "fix integrate all nve/sphere",
    ]
    if g > 0:
        d = scene.gravity / g
        lines.append(f"fix gravity all gravity {_g(g)} vector {_g(d[0])} {_g(d[1])} {_g(d[2])}")
    if scene.walls:
        if scene.moving:
            wall_type = scene.walls[0].material + 1
            lines += [f"fix container all mesh/surface file {MESH_NAME} type {wall_type}",
                      "fix container_contact all wall/gran model hertz tangential history "
                      "mesh n_meshes 1 meshes container"]
        else:
            for k, wall in enumerate(scene.walls):
                lines.append(f"fix wall{k} all wall/gran model hertz tangential history "
                             f"primitive type {wall.material + 1} {_AXES[wall.axis]}plane "
                             f"{_g(wall.coordinate)}")
    lines += [
        "",
        "thermo_style custom step atoms ke",
        f"thermo {max(1, scene.total_steps // 20)}",
        "thermo_modify lost ignore norm no",
        f"dump frames all custom {scene.frame_steps} {FRAME_DIR}/frame_*.txt "
        f"id x y z vx vy vz omegax omegay omegaz radius",
        "dump_modify frames sort id",
    ]
    before = scene.settle_steps if scene.moving else scene.total_steps
    after = scene.total_steps - before
    if before > 0:
        lines.append(f"run {before}")
    if after > 0:
        period = 1.0 / scene.drive_frequency
        a = scene.drive_amplitude
        lines += [f"fix shake all move/mesh mesh container wiggle amplitude {_g(a[0])} "
                  f"{_g(a[1])} {_g(a[2])} period {_g(period)}",
                  f"run {after}"]
    return "\n".join(lines) + "\n"


def export(scene: PeerScene, work: Path) -> Path:
    """Writes the input script and its files into `work`; returns the script's path."""
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    (work / FRAME_DIR).mkdir(exist_ok=True)
    write_data(scene, work / DATA_NAME)
    if scene.moving:
        write_mesh(scene, work / MESH_NAME)
    script = work / INPUT_NAME
    script.write_text(input_script(scene))
    return script


@dataclass
class PeerRun:
    code: str
    work: Path
    wall_time: float        # seconds, the whole process
    steps: int
    time_step: float
    log: str


def run(scene: PeerScene, work: Path, timeout: float = 600.0) -> PeerRun:
    exe = executable()
    if exe is None:
        raise PeerError(f"liggghts not installed: {INSTALL}")
    script = export(scene, work)
    start = time.perf_counter()
    try:
        done = subprocess.run([exe, "-in", script.name, "-echo", "none", "-log",
                               "log.liggghts"], cwd=work, capture_output=True, text=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired:
        raise PeerError(f"liggghts ran past its timeout of {timeout:g} s in {work}") from None
    wall = time.perf_counter() - start
    output = done.stdout + done.stderr
    (Path(work) / "stdout.txt").write_text(output)
    if done.returncode != 0 or "ERROR" in output:
        tail = "\n".join(output.strip().splitlines()[-15:])
        raise PeerError(f"liggghts failed (exit {done.returncode}) in {work}:\n{tail}")
    steps = sum(int(s) for s in re.findall(r"Loop time of \S+ on \d+ procs for (\d+) steps",
                                           output))
    return PeerRun("liggghts", Path(work), wall, steps, scene.time_step, output)


def read_frames(work: Path, body_count: int):
    """(step (F,), columns dict of (F, N) arrays) from the dump files, sorted by step, one
    frame per step, rows by atom id."""
    files = sorted((Path(work) / FRAME_DIR).glob("frame_*.txt"))
    if not files:
        raise PeerError(f"liggghts wrote no frames in {Path(work) / FRAME_DIR}")
    frames = {}
    for path in files:
        with path.open() as handle:
            text = handle.read().split("\n")
        step = int(text[1])
        header = next(i for i, line in enumerate(text) if line.startswith("ITEM: ATOMS"))
        names = text[header].split()[2:]
        table = np.loadtxt(text[header + 1:], ndmin=2)
        if table.shape[0] != body_count:
            raise PeerError(f"{path}: {table.shape[0]} atoms, expected {body_count} (lost "
                            f"atoms?)")
        order = np.argsort(table[:, names.index("id")])
        frames[step] = {name: table[order, k] for k, name in enumerate(names)}
    steps = np.array(sorted(frames))
    columns = {name: np.array([frames[s][name] for s in steps]) for name in frames[steps[0]]}
    return steps, columns


def read_trajectory(scene: PeerScene, work: Path, out: Path, peer_run: PeerRun | None = None):
    """The dumps in `work` as granular's trajectory.h5 at `out`."""
    from .trajectory import write_peer_trajectory

    steps, c = read_frames(work, scene.body_count)
    position = np.stack([c["x"], c["y"], c["z"]], axis=-1)
    velocity = np.stack([c["vx"], c["vy"], c["vz"]], axis=-1)
    omega = np.stack([c["omegax"], c["omegay"], c["omegaz"]], axis=-1)
    attributes = dict(code="liggghts")
    if peer_run is not None:
        attributes.update(wall_time=peer_run.wall_time, steps_taken=peer_run.steps)
    return write_peer_trajectory(out, scene, steps * scene.time_step, position, velocity,
                                 omega, attributes)
