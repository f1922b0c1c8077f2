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
from pathlib import Path

import numpy as np
import yaml

from ..config import ConfigError, load_config
from ..config.loader import read_yaml

SWEEP_KEYS = {"base", "parameters", "set", "observables", "out"}


def _observables():
    from .. import observables as pp

    def final_intruder_height(t):
        return float(pp.intruder_height(t)[-1])

    def final_bed_height(t):
        return float(pp.bed_height(t, exclude=pp.intruder_index(t))[-1])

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


def _communicator():
    try:
        from mpi4py import MPI
    except ImportError:
        return None
    comm = MPI.COMM_WORLD
    return comm if comm.Get_size() > 1 else None


def run_sweep(path: Path, out: Path | None = None, quiet: bool = True) -> Path | None:
    """Runs this rank's share of the grid; rank 0 (or the only process) writes
    summary.csv and returns its path, other ranks return None."""
    from .. import driver
    from ..io.hdf5 import read_trajectory as load_trajectory

    sweep = load_sweep(path)
    out = Path(out or sweep["out"] or Path("runs") / f"sweep-{Path(path).stem}")
    comm = _communicator()
    rank, size = (comm.Get_rank(), comm.Get_size()) if comm else (0, 1)
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
    if comm:
        comm.Barrier()
    measures = _observables()
    rows = []
    for index in range(rank, len(sweep["points"]), size):
        point = sweep["points"][index]
        run_dir = out / f"point_{index:04d}"
        row = dict(point=index, rank=rank, run_dir=str(run_dir), **point)
        try:
            driver.run(sweep["base"], run_dir, _overrides(sweep["fixed"], point), quiet=quiet)
            trajectory = load_trajectory(run_dir)
            for name in sweep["observables"]:
                row[name] = measures[name](trajectory)
            row["status"] = "ok"
        except Exception as error:  # one failed point must not lose the others
            row["status"] = f"failed: {error}".replace("\n", " ")
            for name in sweep["observables"]:
                row[name] = math.nan
        rows.append(row)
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
    p = sub.add_parser("sweep", help="run a parameter grid over a base config (MPI-aware)")
    p.add_argument("sweep", help="sweep file (YAML: base, parameters, set, observables)")
    p.add_argument("--out", help="sweep directory (default runs/sweep-<name>)")
    p.set_defaults(func=_main)


def _main(args) -> None:
    summary = run_sweep(Path(args.sweep), Path(args.out) if args.out else None)
    if summary is not None:
        print(summary)
