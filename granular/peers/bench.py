"""Time to solution: the 3D Brazil-nut preset in granular, LIGGGHTS and YADE at realistic
(glass, E = 63 GPa) and soft (E = 5 MPa) stiffness; ratios printed from one run.

granular's rigid contacts do not depend on E: its step h and its cost are the same at both
stiffnesses; the peers' time step follows the Rayleigh time, dt ~ sqrt(rho / E). By default a
reduced scene (200 small spheres + the intruder, 0.3 s simulated, the drive on after half of
it); --full runs the preset as it is (1000 + 1 spheres, 8 s: hours in the peers at 63 GPa).

    python scripts/bench_peers.py [--full] [--count N] [--duration S] [--peer liggghts|yade|all]
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from ..config import load_config
from . import compare as cmp
from .scene import peer_scene

PRESET = Path(__file__).resolve().parents[2] / "configs" / "brazil_nut_3d.yaml"
STIFFNESS = (("glass, E = 63 GPa", 63.0e9), ("soft, E = 5 MPa", 5.0e6))


def bench_config(count: int | None, duration: float | None) -> list[str]:
    overrides = []
    if count is not None:
        overrides.append(f"bodies.1.count={int(count)}")
    if duration is not None:
        overrides += [f"run.duration={float(duration)!r}",
                      f"settle.duration={float(duration) / 2!r}",
                      f"output.frame_interval={max(float(duration) / 5, 0.01)!r}"]
    return overrides


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="the preset as it is")
    parser.add_argument("--count", type=int, default=None, help="small spheres (default 200)")
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated seconds (default 0.3)")
    parser.add_argument("--peer", choices=["liggghts", "yade", "all"], default="all")
    parser.add_argument("--config", default=str(PRESET))
    parser.add_argument("--out", default=None, help="keep the runs here (default: a temp dir)")
    parser.add_argument("--timeout", type=float, default=3600.0)
    parser.add_argument("--solvers", default=None,
                        help="comma-separated name[:tolerance] (run.solver.name and "
                        ".tolerance; tolerance null: the solver's own): granular runs once "
                        "with each, side by side (default: the config's solver)")
    args = parser.parse_args(argv)
    count = args.count if args.count is not None else (None if args.full else 200)
    duration = args.duration if args.duration is not None else (None if args.full else 0.3)
    peers = list(cmp.PEERS) if args.peer == "all" else [args.peer]
    peers = [p for p in peers if cmp.PEERS[p].executable() is not None] or []
    out = Path(args.out or tempfile.mkdtemp(prefix="bench-peers-"))
    base = bench_config(count, duration)
    config = load_config(args.config, base)
    n = sum(g["count"] for g in config["bodies"])
    print(f"3D Brazil nut ({args.config}): {n} spheres, {config['run']['duration']:g} s "
          f"simulated, granular h = {config['run']['step_size']:g} s; runs in {out}",
          flush=True)
    rows = []
    for solver in (args.solvers.split(",") if args.solvers else [None]):
        tag = "" if solver is None else f"-{solver.replace(':', '-')}"
        chosen = [] if solver is None else [f"run.solver.name={solver.split(':')[0]}"] + [
            f"run.solver.tolerance={t}" for t in solver.split(":")[1:2]]
        granular = cmp.run_granular(load_config(args.config, base + chosen) if chosen
                                    else config, out / f"granular{tag}")
        label = "granular (any E)" if solver is None else f"granular {solver} (any E)"
        rows.append((label, granular.time_step, granular.steps, granular.wall_time))
        print(f"  {label}: {granular.wall_time:.2f} s", flush=True)
    granular_wall = rows[0][3]
    for label, modulus in STIFFNESS:
        overrides = base + [f"materials.{k}.youngs_modulus={modulus!r}"
                            for k in range(len(config["materials"]))]
        scene = peer_scene(load_config(args.config, overrides))
        for name in peers:
            tag = "glass" if modulus > 1e9 else "soft"
            run = cmp.run_peer(name, scene, out / f"{name}-{tag}", args.timeout)
            rows.append((f"{name} ({label})", run.time_step, run.steps, run.wall_time))
            print(f"  {name} {label}: {run.wall_time:.2f} s ({run.steps} steps)", flush=True)
    print()
    print("| code | time step [s] | steps | wall time [s] | wall / simulated s | "
          f"ratio to {rows[0][0].removesuffix(' (any E)')} |")
    print("|---|---|---|---|---|---|")
    simulated = config["run"]["duration"]
    for label, dt, steps, wall in rows:
        print(f"| {label} | {dt:.3g} | {steps} | {wall:.3g} | {wall / simulated:.4g} | "
              f"{wall / granular_wall:.3g} |")
    missing = [p for p in cmp.PEERS if cmp.PEERS[p].executable() is None]
    for name in missing:
        print(f"({name} not installed: {cmp.PEERS[name].INSTALL})")
    return 0
