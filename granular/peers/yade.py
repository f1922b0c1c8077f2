"""YADE: a granular scene as a YADE Python script (+ bodies.npz), the runner, and the reader
of the frames the script saves.

Contact model: Ip2_FrictMat_FrictMat_MindlinPhys + Law2_ScGeom_MindlinPhys_Mindlin (Hertz
normal, Mindlin tangential with Coulomb limit), `en` set per material pair, which makes YADE
use Tsuji's non-linear viscous damping (the same as LIGGGHTS); pair friction angles
atan(mu). Walls are YADE's infinite `wall` planes. NewtonIntegrator with damping = 0 (YADE's
default numerical damping of 0.2 is switched off: it would take energy granular's physics
does not). A shaken container is moved by a PyRunner that sets every wall's position and its
velocity over the coming step from granular's A sin(2 pi f (t - start)).
"""
from __future__ import annotations

import json
import shlex
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np

from ..config.loader import slug
from .liggghts import PeerError, PeerRun
from .scene import PeerScene

INSTALL = "apt-get install yade (Debian/Ubuntu; the program is `yade`)"
EXECUTABLES = ("yade", "yadedaily", "yade-batch")
SCRIPT_NAME = "granular_scene.py"
BODIES_NAME = "bodies.npz"
FRAMES_NAME = "frames.npz"
SUMMARY_NAME = "summary.json"


def executable() -> str | None:
    for name in EXECUTABLES[:2]:
        path = shutil.which(name)
        if path:
            return path
    return None


def _g(x: float) -> str:
    return repr(float(x))


def _pairs(matrix: np.ndarray, transform=lambda v: v) -> str:
    m = matrix.shape[0]
    return "[" + ", ".join(f"({a}, {b}, {_g(transform(matrix[a, b]))})"
                           for a in range(m) for b in range(m)) + "]"


def script(scene: PeerScene) -> str:
    """The YADE script; it reads BODIES_NAME beside it and writes FRAMES_NAME, SUMMARY_NAME."""
    materials = "\n".join(
        f"material_ids.append(O.materials.append(FrictMat(young={_g(m.youngs_modulus)}, "
        f"poisson={_g(m.poisson_ratio)}, density={_g(m.density)}, "
        f"frictionAngle=math.atan({_g(m.friction)}), label={ascii(m.name)})))"
        for m in scene.materials)
    walls = "\n".join(
        f"wall_ids.append(O.bodies.append(wall({_g(w.coordinate)}, axis={w.axis}, sense=0, "
        f"material=material_ids[{w.material}])))" for w in scene.walls)
    drive = ""
    if scene.moving:
        a = scene.drive_amplitude
        drive = f"""
AMPLITUDE = Vector3({_g(a[0])}, {_g(a[1])}, {_g(a[2])})
FREQUENCY, START = {_g(scene.drive_frequency)}, {_g(scene.drive_start)}
wall_rest = [Vector3(O.bodies[i].state.pos) for i in wall_ids]


def displacement(t):
    tau = t - START
    return AMPLITUDE * (math.sin(2 * math.pi * FREQUENCY * tau) if tau >= 0 else 0.0)


def drive():
    t, dt = O.time, O.dt
    now, then = displacement(t), displacement(t + dt)
    for i, rest in zip(wall_ids, wall_rest):
        state = O.bodies[i].state
        state.pos = rest + now
        state.vel = (then - now) / dt
"""
    runner = "    PyRunner(command='drive()', iterPeriod=1),\n" if scene.moving else ""
    g = scene.gravity
    return f'''# {slug(scene.name)}: exported by granular (granular.peers.yade); SI units.
# Run with YADE's own Python (the yade launcher's #! line):
#     python3 {SCRIPT_NAME} /usr/bin/yade [THREADS]
import sys

# The launcher, loaded under a name other than __main__, sets YADE up as a library: run as the
# main program it would also start a Python console and an info server on TCP ports and print
# the console's auth cookie.
LAUNCHER = sys.argv[1]
sys.argv = [LAUNCHER, "-n", "-j", sys.argv[2] if len(sys.argv) > 2 else "1"]
with open(LAUNCHER) as handle:
    exec(compile(handle.read(), LAUNCHER, "exec"),
         {{"__name__": "yade_library", "__file__": LAUNCHER}})
from yade import *
from yade.utils import *

import json
import math
import time

import numpy as np

material_ids = []
{materials}

bodies = np.load({BODIES_NAME!r})
sphere_ids = []
for k in range(bodies["radius"].shape[0]):
    b = sphere(tuple(bodies["position"][k]), float(bodies["radius"][k]),
               material=material_ids[int(bodies["material"][k])])
    b.state.vel = Vector3(*bodies["velocity"][k])
    sphere_ids.append(O.bodies.append(b))
wall_ids = []
{walls}
{drive}
O.engines = [
    ForceResetter(),
    InsertionSortCollider([Bo1_Sphere_Aabb(), Bo1_Wall_Aabb()]),
    InteractionLoop(
        [Ig2_Sphere_Sphere_ScGeom(), Ig2_Wall_Sphere_ScGeom()],
        [Ip2_FrictMat_FrictMat_MindlinPhys(en=MatchMaker(matches={_pairs(scene.restitution)}),
                                           frictAngle=MatchMaker(matches={_pairs(scene.friction, np.arctan)}))],
        [Law2_ScGeom_MindlinPhys_Mindlin()]),
{runner}    NewtonIntegrator(gravity=Vector3({_g(g[0])}, {_g(g[1])}, {_g(g[2])}), damping=0.0),
]
O.dt = {_g(scene.time_step)}

times, positions, velocities, spins = [], [], [], []


def record(after_step=True):
    # inside a PyRunner after NewtonIntegrator the state is already at O.time + O.dt
    times.append(O.time + (O.dt if after_step else 0.0))
    positions.append([tuple(O.bodies[i].state.pos) for i in sphere_ids])
    velocities.append([tuple(O.bodies[i].state.vel) for i in sphere_ids])
    spins.append([tuple(O.bodies[i].state.angVel) for i in sphere_ids])


TOTAL, FRAME = {scene.total_steps}, {scene.frame_steps}
O.engines = O.engines + [PyRunner(command="record()", iterPeriod=FRAME)]
record(after_step=False)
start = time.perf_counter()
O.run(TOTAL, True)
if times[-1] < O.time - 0.5 * O.dt:
    record(after_step=False)
wall = time.perf_counter() - start
np.savez({FRAMES_NAME!r}, time=np.array(times), position=np.array(positions),
         velocity=np.array(velocities), angular_velocity=np.array(spins))
with open({SUMMARY_NAME!r}, "w") as handle:
    json.dump(dict(steps=O.iter, time_step=O.dt, loop_seconds=wall), handle)
'''


def export(scene: PeerScene, work: Path) -> Path:
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    np.savez(work / BODIES_NAME, position=scene.position, velocity=scene.velocity,
             radius=scene.radius, material=scene.body_material)
    path = work / SCRIPT_NAME
    path.write_text(script(scene))
    return path


def _interpreter(launcher: str) -> list[str]:
    """The command of the Python that `launcher` (the yade script) names in its #! line."""
    with open(launcher, "rb") as handle:
        first = handle.readline()
    if not first.startswith(b"#!"):
        raise PeerError(f"{launcher} has no #! line naming its Python; granular runs YADE "
                        f"with the launcher's own interpreter")
    return shlex.split(first[2:].decode(errors="replace"))


def run(scene: PeerScene, work: Path, timeout: float = 600.0, threads: int = 1) -> PeerRun:
    exe = executable()
    if exe is None:
        raise PeerError(f"yade not installed: {INSTALL}")
    path = export(scene, work)
    for stale in (FRAMES_NAME, SUMMARY_NAME):
        (Path(work) / stale).unlink(missing_ok=True)
    start = time.perf_counter()
    try:
        done = subprocess.run([*_interpreter(exe), path.name, exe, str(threads)], cwd=work,
                              capture_output=True, text=True, timeout=timeout,
                              stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        raise PeerError(f"yade ran past its timeout of {timeout:g} s in {work}") from None
    wall = time.perf_counter() - start
    output = done.stdout + done.stderr
    (Path(work) / "stdout.txt").write_text(output)
    summary = Path(work) / SUMMARY_NAME
    if done.returncode != 0 or not summary.exists():
        tail = "\n".join(output.strip().splitlines()[-15:])
        raise PeerError(f"yade failed (exit {done.returncode}) in {work}:\n{tail}")
    info = json.loads(summary.read_text())
    return PeerRun("yade", Path(work), wall, int(info["steps"]), float(info["time_step"]),
                   output)


def read_trajectory(scene: PeerScene, work: Path, out: Path, peer_run: PeerRun | None = None):
    from .trajectory import write_peer_trajectory

    path = Path(work) / FRAMES_NAME
    if not path.exists():
        raise PeerError(f"yade wrote no frames ({path} is missing)")
    frames = np.load(path)
    attributes = dict(code="yade")
    if peer_run is not None:
        attributes.update(wall_time=peer_run.wall_time, steps_taken=peer_run.steps)
    return write_peer_trajectory(out, scene, frames["time"], frames["position"],
                                 frames["velocity"], frames["angular_velocity"], attributes)
