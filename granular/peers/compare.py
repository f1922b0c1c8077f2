"""`granular compare CONFIG --peer liggghts|yade|all`: the same scene in granular and in the
penalty DEM peers; a report directory with report.md (the numbers) and PNG plots.

Every code's frames are written in granular's trajectory.h5 layout (peers: by
granular.peers.trajectory), so the observables (granular.observables) are the same functions
for all. The pictures are drawn by postprocess, which the CLI passes in.
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import observables as obs
from ..config import load_config
from ..io.hdf5 import read_trajectory
from . import liggghts, yade
from .liggghts import PeerError
from .scene import PeerScene, peer_scene

PEERS = {"liggghts": liggghts, "yade": yade}
SETTLED_FRACTION = 0.2   # no settle phase: "after settling" = the last 20 % of the run


@dataclass
class CodeRun:
    code: str
    trajectory: Path
    wall_time: float
    time_step: float
    steps: int
    observables: dict = field(default_factory=dict)


def run_granular(config: dict, out: Path) -> CodeRun:
    from .. import driver

    config = dict(config)
    config["output"] = dict(config["output"], vtk=False)
    start = time.perf_counter()
    driver.run(config, out, quiet=True)
    wall = time.perf_counter() - start
    h = config["run"]["step_size"]
    steps = int(math.ceil(config["run"]["duration"] / h - 1e-9))
    return CodeRun("granular", Path(out) / "trajectory.h5", wall, h, steps)


def run_peer(name: str, scene: PeerScene, out: Path, timeout: float = 600.0) -> CodeRun:
    module = PEERS[name]
    done = module.run(scene, out, timeout=timeout)
    path = module.read_trajectory(scene, out, Path(out) / "trajectory.h5", done)
    return CodeRun(name, path, done.wall_time, done.time_step, done.steps)


# ---- observables -----------------------------------------------------------------------------
def settled_time(config: dict) -> float:
    """When the bed counts as settled: the end of `settle`, or (none) 80 % into the run."""
    settle = config["settle"]["duration"]
    if settle > 0:
        return settle
    return (1.0 - SETTLED_FRACTION) * config["run"]["duration"]


def rebound_ratio(trajectory) -> float:
    """A single ball dropped on the floor: sqrt(apex gap after the first impact / drop gap),
    gaps between the ball's bottom and the floor (= v_out / v_in of the first impact).
    0 when it does not leave the floor; NaN when it never reaches it."""
    gap = obs.heights(trajectory)[:, 0] - trajectory.radius[0]
    lowest = int(np.argmin(gap))
    if gap[lowest] > 0.05 * trajectory.radius[0] or lowest == gap.size - 1:
        return float("nan")
    drop = gap[0]
    after = gap[lowest:]
    vz = trajectory.velocity[lowest:, 0, -1]
    leaving = np.flatnonzero(vz > 0)
    if leaving.size == 0:
        return 0.0
    # the apex: the first frame after leaving where the ball moves down again
    falling = np.flatnonzero(vz[leaving[0]:] < 0)
    end = leaving[0] + (falling[0] if falling.size else vz.size - leaving[0])
    apex = float(np.max(after[:end + 1]))
    return float(np.sqrt(max(apex, 0.0) / drop))


def summarize(path: Path, config: dict) -> dict:
    t = read_trajectory(path)
    out = {}
    settled = settled_time(config)
    after = t.time >= settled - 1e-9
    if not np.any(after):
        after[-1] = True
    k_settled = int(np.flatnonzero(after)[0])
    translational, rotational = obs.kinetic_energy(t)
    kinetic = translational + rotational
    if t.body_count == 1:
        out["rebound ratio (first impact)"] = rebound_ratio(t)
        out["lowest centre height [m]"] = float(obs.heights(t)[:, 0].min())
    else:
        nut = obs.intruder_or_none(t)
        bed = obs.bed_height(t, exclude=nut)
        if nut is not None:
            height = obs.intruder_height(t, nut)
            out["intruder height, start [m]"] = float(height[0])
            out["intruder height, at settling [m]"] = float(height[k_settled])
            out["intruder height, end [m]"] = float(height[-1])
            out["intruder height, mean after settling [m]"] = float(height[after].mean())
            out["intruder rise time [s]"] = obs.rise_time(t, intruder=nut)
        out["bed height (90% of centres), mean after settling [m]"] = float(bed[after].mean())
        surface = obs.surface_height(t, exclude=nut)
        out[f"bed surface (highest {obs.SURFACE_FRACTION:.0%} of centres + r), mean after "
            "settling [m]"] = float(surface[after].mean())
        out["packing fraction after settling"] = obs.packing_fraction(t, k_settled)
        out["packing fraction, end"] = obs.packing_fraction(t, -1)
    out["kinetic energy after settling [J]"] = float(kinetic[k_settled])
    out["kinetic energy, mean after settling [J]"] = float(kinetic[after].mean())
    out["kinetic energy, end [J]"] = float(kinetic[-1])
    return out


# ---- report ----------------------------------------------------------------------------------
def _number(value) -> str:
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if value is None or not np.isfinite(value):
        return "n/a"
    return f"{value:.4g}"


def report_table(runs: list[CodeRun]) -> str:
    header = "| quantity | " + " | ".join(r.code for r in runs) + " |"
    lines = [header, "|" + "---|" * (len(runs) + 1)]
    keys = []
    for r in runs:
        keys += [k for k in r.observables if k not in keys]
    for key in keys:
        lines.append(f"| {key} | " + " | ".join(_number(r.observables.get(key)) for r in runs)
                     + " |")
    for label, get in (("wall time [s]", lambda r: r.wall_time),
                       ("time step [s]", lambda r: r.time_step),
                       ("steps taken", lambda r: int(r.steps)),
                       ("wall time per simulated second [s/s]",
                        lambda r: r.wall_time / max(r.steps * r.time_step, 1e-300))):
        lines.append(f"| {label} | " + " | ".join(_number(get(r)) for r in runs) + " |")
    return "\n".join(lines) + "\n"


def compare(config_source, peers: list[str], out: Path | None = None, overrides=(),
            timeout: float = 600.0, log=print, plot=None, progress: bool = False) -> Path:
    """Runs granular and each peer on the config; writes out/report.md and each code's run
    under out/<code>/. plot(runs, out, config) -> PNG paths draws the comparison's pictures
    (the CLI passes postprocess.plots.plot_comparison); None: a report without pictures.
    progress=True: a bar over the codes on stderr. Returns out."""
    from ..driver import progress_bar

    config = load_config(config_source, overrides)
    out = Path(out) if out else Path("runs") / f"compare-{config['name']}-" \
        f"{time.strftime('%Y%m%d-%H%M%S')}"
    out.mkdir(parents=True, exist_ok=True)
    scene = peer_scene(config)      # fails early for what the peers cannot take
    missing = [name for name in peers if PEERS[name].executable() is None]
    if missing:
        raise PeerError("; ".join(f"{name} not installed: {PEERS[name].INSTALL}"
                                  for name in missing))
    runs = []
    bar = progress_bar(1 + len(peers), quiet=not progress, unit="code")
    bar.set_description("granular")
    log(f"granular: h = {config['run']['step_size']:g} s ...")
    runs.append(run_granular(config, out / "granular"))
    bar.update()
    for name in peers:
        bar.set_description(name)
        log(f"{name}: dt = {scene.time_step:.4g} s, {scene.total_steps} steps ...")
        runs.append(run_peer(name, scene, out / name, timeout))
        bar.update()
    bar.close()
    for r in runs:
        r.observables = summarize(r.trajectory, config)
    plots = plot(runs, out, config) if plot is not None else []
    write_report(out, config, scene, runs, plots)
    (out / "summary.json").write_text(json.dumps(
        {r.code: dict(r.observables, wall_time=r.wall_time, time_step=r.time_step,
                      steps=r.steps) for r in runs}, indent=1, default=float))
    return out


def write_report(out: Path, config: dict, scene: PeerScene, runs: list[CodeRun],
                 plots: list[Path]) -> Path:
    from .contact import RAYLEIGH_FRACTION

    m = scene.materials
    lines = [f"# {config['name']}: granular vs. penalty DEM", "",
             f"{scene.body_count} spheres, {config['run']['duration']:g} s simulated; "
             f"settled from t = {settled_time(config):g} s.", "",
             "Materials (Hertz-Mindlin in the peers): " + "; ".join(
                 f"{x.name}: E = {x.youngs_modulus:.3g} Pa, nu = {x.poisson_ratio:g}, "
                 f"e = {x.restitution:g}, mu = {x.friction:g}, rho = {x.density:g} kg/m^3"
                 for x in m) + ".",
             f"Peer time step: {RAYLEIGH_FRACTION:g} x the smallest Rayleigh time = "
             f"{scene.time_step:.4g} s. granular: h = {config['run']['step_size']:g} s "
             f"(rigid contacts of the QP scheme; it does not use E or nu).", "",
             report_table(runs)]
    lines += [f"![{p.stem}]({p.name})" for p in plots]
    path = Path(out) / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _compare_command(args) -> None:
    from tqdm import tqdm

    peers = list(PEERS) if args.peer == "all" else [args.peer]
    if args.seeds is not None or args.stiffness:
        from .seeds import Stiffness, compare_seeds
        out = compare_seeds(args.config, peers, args.seeds or 1, args.out, args.set,
                            [Stiffness.parse(text) for text in args.stiffness], args.jitter,
                            args.timeout, log=print, plot=args.pictures.realisations,
                            jobs=args.jobs)
        print((out / "report.md").read_text())
        print(f"wrote {out}")
        return
    out = compare(args.config, peers, args.out, args.set, args.timeout,
                  log=lambda text: tqdm.write(text, file=sys.stdout), progress=True,
                  plot=args.pictures.comparison)
    print((out / "report.md").read_text())
    print(f"wrote {out}")


def register(sub) -> None:
    p = sub.add_parser("compare", help="run a scene in granular and in LIGGGHTS/YADE; "
                                       "report.md + plots")
    p.add_argument("config", help="scene config (3D), e.g. configs/brazil_nut_3d.yaml")
    p.add_argument("--peer", choices=["liggghts", "yade", "all"], default="all",
                   help="which penalty-DEM code to run beside granular")
    p.add_argument("--out", help="report directory (default runs/compare-<name>-<time>)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key (repeatable), e.g. "
                        "--set materials.0.youngs_modulus=5.0e+6 (floats with a dot)")
    p.add_argument("--timeout", type=float, default=3600.0,
                   help="seconds each peer may run")
    p.add_argument("--seeds", type=int, default=None, metavar="N",
                   help="run every code on N jittered packings (seeds 0..N-1, the same "
                        "bodies for every code of a seed); report mean and spread per code")
    p.add_argument("--jitter", type=float, default=0.02, metavar="FRACTION",
                   help="with --seeds: each body moves by up to FRACTION x its radius")
    p.add_argument("--stiffness", action="append", default=[], metavar="E[:SPAN]",
                   help="with --seeds: run the peers with every material's Young's modulus "
                        "E [Pa] (repeatable, e.g. 5e6 and 63e9:0.3); :SPAN makes it a "
                        "timing run over SPAN simulated seconds (seed 0 only)")
    p.add_argument("--jobs", type=int, default=1,
                   help="with --seeds: runs at a time, each in a process of its own")
    p.set_defaults(func=_compare_command)
