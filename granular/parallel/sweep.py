"""`granular sweep SWEEP.yaml`: a parameter grid over a base config, one run directory per
point, a summary.csv of chosen observables. Under `mpiexec -n K` the points are dealt out
round-robin over the K ranks (mpi4py) and rank 0 writes the summary; without MPI they run in
turn.

    base: brazil_nut_2d.yaml          # relative to this file
    parameters:                       # the grid: every combination
      drive.amplitude: [2.0, 3.0]
      materials.0.friction: [0.3, 0.5]
    set: [run.duration=20]            # fixed overrides for every point
    observables: [rise_time, final_intruder_height, packing_fraction, kinetic_energy]
"""
from __future__ import annotations

import csv
import itertools
import math
import sys
from pathlib import Path

import numpy as np
import yaml

from ..config import ConfigError, load_config
from .run import world
from ..config.loader import read_yaml

SWEEP_KEYS = {"base", "parameters", "set", "observables", "out"}


def _observables():
    from .. import observables as pp

    def final_intruder_height(t):
        return float(pp.intruder_height(t)[-1])

    def final_bed_height(t):
        return float(pp.bed_height(t, exclude=pp.intruder_or_none(t))[-1])

    def final_kinetic_energy(t):
        translational, rotational = pp.kinetic_energy(t)
        return float(translational[-1] + rotational[-1])

    return {
        "rise_time": pp.rise_time,
        "final_intruder_height": final_intruder_height,
        "final_bed_height": final_bed_height,
        "packing_fraction": lambda t: float(pp.packing_fraction(t, frame=-1)),
        "segregation_index": lambda t: float(pp.segregation_index(t)[-1]),
        "kinetic_energy": final_kinetic_energy,
    }


OBSERVABLES = ("rise_time", "final_intruder_height", "final_bed_height", "packing_fraction",
               "segregation_index", "kinetic_energy")


def load_sweep(path: Path) -> dict:
    path = Path(path)
    spec = read_yaml(path)
    unknown = set(spec) - SWEEP_KEYS
    if unknown:
        raise ConfigError(f"{sorted(unknown)[0]}: unknown sweep key; valid: {sorted(SWEEP_KEYS)}")
    if "base" not in spec:
        raise ConfigError("base: missing; the config the sweep varies (path relative to "
                          "the sweep file)")
    base = (path.parent / spec["base"]).resolve()
    parameters = spec.get("parameters") or {}
    if not isinstance(parameters, dict) or not parameters or not all(
            isinstance(v, list) and v for v in parameters.values()):
        raise ConfigError("parameters: expected a mapping of config keys to non-empty lists "
                          "of values, e.g. {drive.amplitude: [2.0, 3.0]}")
    fixed = spec.get("set") or []
    if not isinstance(fixed, list) or not all(isinstance(s, str) for s in fixed):
        raise ConfigError("set: expected a list of KEY=VALUE strings")
    observables = spec.get("observables") or list(OBSERVABLES)
    for name in observables:
        if name not in OBSERVABLES:
            raise ConfigError(f"observables: unknown {name!r}; valid: {list(OBSERVABLES)}")
    points = [dict(zip(parameters, values))
              for values in itertools.product(*parameters.values())]
    # validate every point before any run starts
    for point in points:
        load_config(base, _overrides(fixed, point))
    return dict(base=base, points=points, fixed=fixed, observables=observables,
                out=spec.get("out"))


def _overrides(fixed, point) -> list[str]:
    return list(fixed) + [f"{key}={yaml.safe_dump(value, default_flow_style=True).strip()}"
                          .replace("\n...", "") for key, value in point.items()]


# keys a run resolves from its scene and records in config.yaml, with the value that asks
# for that (driver.run: epsilon from the radii; driver.resolved_cone,
# driver.resolved_overlap_recovery)
RESOLVED_BY_THE_RUN = {"run.epsilon": None, "run.cone": "auto", "run.overlap_recovery": None}


def _differences(requested, stored, prefix="") -> list[tuple[str, object, object]]:
    """(key, requested value, stored value) for every key where two resolved configs differ;
    a key of RESOLVED_BY_THE_RUN left to be resolved matches the value the run resolved."""
    if isinstance(requested, dict) and isinstance(stored, dict):
        found = []
        for key in dict.fromkeys([*requested, *stored]):
            path = f"{prefix}.{key}" if prefix else str(key)
            if path in RESOLVED_BY_THE_RUN and requested.get(key) == RESOLVED_BY_THE_RUN[path]:
                continue
            found += _differences(requested.get(key), stored.get(key), path)
        return found
    if isinstance(requested, list) and isinstance(stored, list) and \
            len(requested) == len(stored):
        return [d for k, (a, b) in enumerate(zip(requested, stored))
                for d in _differences(a, b, f"{prefix}.{k}")]
    return [] if requested == stored else [(prefix, requested, stored)]


def _complete(run_dir: Path) -> bool:
    import h5py
    with h5py.File(run_dir / "trajectory.h5", "r") as handle:
        return bool(handle.attrs.get("complete", False))


def _run_point(base: Path, overrides: list[str], run_dir: Path) -> str:
    """Runs one point into run_dir, or continues what an earlier sweep left there: a
    finished run of the same config is kept, an unfinished one resumed, a shorter one
    extended (the sweep asked for a longer run.duration). Returns what it did."""
    from .. import driver

    if not (run_dir / "trajectory.h5").exists():
        driver.run(base, run_dir, overrides, quiet=True)
        return "ran"
    requested = load_config(base, overrides)
    stored = read_yaml(run_dir / "config.yaml")
    differences = _differences(requested, stored)
    if not differences:
        if _complete(run_dir):
            return "already done"
        driver.resume(run_dir, quiet=True)
        return "resumed"
    if [key for key, _, _ in differences] == ["run.duration"] and \
            requested["run"]["duration"] > stored["run"]["duration"]:
        driver.resume(run_dir, quiet=True,
                      overrides=[f"run.duration={requested['run']['duration']!r}"])
        return f"extended from {stored['run']['duration']:g} s"
    key, here, there = differences[0]
    raise ConfigError(f"{run_dir} holds a run of another config ({key}: {there!r} there, "
                      f"{here!r} in this sweep); remove it or sweep into another --out")


def _describe(row: dict, observables) -> str:
    values = [f"{name} {row[name]:.4g}" for name in observables
              if isinstance(row.get(name), float)]
    return ", ".join(values)


def run_sweep(path: Path, out: Path | None = None, quiet: bool = True) -> Path | None:
    """Runs this rank's share of the grid; rank 0 (or the only process) writes
    summary.csv and returns its path, other ranks return None. A point an earlier sweep
    into the same directory finished is measured again, not rerun; quiet=False shows a
    progress bar over the points and one line per point on stderr."""
    import time

    from ..driver import progress_bar
    from ..io.hdf5 import read_trajectory as load_trajectory

    sweep = load_sweep(path)
    out = Path(out or sweep["out"] or Path("runs") / f"sweep-{Path(path).stem}")
    comm = world()
    rank, size = (comm.Get_rank(), comm.Get_size()) if comm else (0, 1)
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    if comm:
        comm.Barrier()
    measures = _observables()
    rows = []
    mine = range(rank, len(sweep["points"]), size)
    bar = progress_bar(len(mine), quiet=quiet, unit="point",
                       desc=f"rank {rank}" if comm else "sweep")
    for index in mine:
        point = sweep["points"][index]
        run_dir = out / f"point_{index:04d}"
        row = dict(point=index, rank=rank, run_dir=str(run_dir), **point)
        label = ", ".join(f"{key}={value}" for key, value in point.items())
        bar.set_postfix_str(label)
        started = time.perf_counter()
        try:
            how = _run_point(sweep["base"], _overrides(sweep["fixed"], point), run_dir)
            trajectory = load_trajectory(run_dir)
            for name in sweep["observables"]:
                row[name] = measures[name](trajectory)
            row["status"] = "ok"
            took = "" if how == "already done" else f" in {time.perf_counter() - started:.1f} s"
            report = f"{how}{took}: {_describe(row, sweep['observables'])}"
        except Exception as error:  # one failed point must not lose the others
            row["status"] = f"failed: {error}".replace("\n", " ")
            for name in sweep["observables"]:
                row[name] = math.nan
            report = row["status"]
        rows.append(row)
        bar.update()
        if not quiet:
            bar.write(f"point {index + 1}/{len(sweep['points'])} ({label}): {report}",
                      file=sys.stderr)
    bar.close()
    if comm:
        gathered = comm.gather(rows, root=0)
        if rank != 0:
            return None
        rows = [row for part in gathered for row in part]
    rows.sort(key=lambda r: r["point"])
    summary = out / "summary.csv"
    columns = ["point", *sweep["points"][0].keys(), *sweep["observables"], "status", "rank",
               "run_dir"]
    with open(summary, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) and np.isfinite(v) else v)
                             for k, v in row.items() if k in columns})
    return summary


def register(sub) -> None:
    p = sub.add_parser("sweep", help="run a parameter grid over a base config (MPI-aware); "
                                     "a rerun keeps the points already done")
    p.add_argument("sweep", help="sweep file (YAML: base, parameters, set, observables)")
    p.add_argument("--out", help="sweep directory (default: the sweep file's `out`, else "
                                 "runs/sweep-<name>)")
    p.add_argument("--quiet", action="store_true",
                   help="print only summary.csv's path: no progress, no line per point")
    p.set_defaults(func=_main)


def _main(args) -> int:
    summary = run_sweep(Path(args.sweep), Path(args.out) if args.out else None,
                        quiet=args.quiet)
    if summary is None:         # an MPI rank other than 0
        return 0
    print(summary)
    with open(summary, newline="") as handle:
        failed = [row for row in csv.DictReader(handle) if row["status"] != "ok"]
    if failed:
        print(f"granular: {len(failed)} point(s) failed, see {summary}; first: point "
              f"{failed[0]['point']}: {failed[0]['status']}", file=sys.stderr)
        return 1
    return 0
