"""Solver benchmarks (printed and written, never asserted):

`granular bench fclib FILE.hdf5 ...`: every applicable solver on FCLIB problems, one JSON line
per problem and solver (error as Acary, Bremond & Huber 2018 define it).

`granular bench accuracy`: the work-precision study. Small 2D and 3D Brazil-nut scenes run
over step size h, cone (facets m or exact), solver tolerance and solver; each run's
observables (intruder height trajectory, final packing fraction, energy history) are compared
with a reference run (h / 8, exact cone, Clarabel at 1e-12) on the coarse time grid, and the
per-step natural-map residual is measured the same way for every solver. CSV + PNG.
"""
from __future__ import annotations

import csv
import json
import time
import warnings
from pathlib import Path

import numpy as np

from .integrate import Simulation
from .scene import Scene
from .scene.presets import brazil_nut_2d


# ---- FCLIB --------------------------------------------------------------------------------
def fclib_benchmark(paths, solvers=("apgd", "clarabel", "osqp"), tolerance=1e-6,
                    clarabel_tolerance=1e-10, osqp_facets=8):
    """Yields one dict per (problem, solver)."""
    from .qp.local import read_fclib, solve_local
    for path in paths:
        try:
            problem = read_fclib(path)
        except (ValueError, OSError, KeyError) as error:
            yield dict(name=Path(path).name, skipped=str(error))
            continue
        for solver in solvers:
            tol = clarabel_tolerance if solver == "clarabel" else tolerance
            if solver == "apgd":
                solve_local(problem, solver, tolerance=1e-1)  # compile outside the timing
            result = solve_local(problem, solver, tolerance=tol, error_tolerance=tolerance)
            yield dict(name=problem.name, form=problem.form, contacts=problem.contacts,
                       solver=solver, error=result.error, iterations=result.iterations,
                       seconds=result.seconds, solved=result.solved, status=result.status,
                       tolerance=tol, symmetric_W=problem.symmetric,
                       notes="; ".join(result.notes))


def _run_fclib(args):
    for line in fclib_benchmark(args.files, args.solvers.split(","), args.tolerance,
                                args.clarabel_tolerance):
        print(json.dumps(line), flush=True)


# ---- scenes -------------------------------------------------------------------------------
def brazil_nut_3d(small_count: int = 60, small_radius: float = 0.5, size_ratio: float = 2.5,
                  friction: float = 0.5, width: float = 5.0, amplitude: float = 1.0,
                  frequency: float = 0.8, seed: int = 0) -> Scene:
    """A small 3D Brazil nut: intruder at the floor centre of a square box under a jittered
    lattice of small spheres; the box shakes vertically (Gamma = A (2 pi f)^2 / g ~ 2.6)."""
    rng = np.random.default_rng(seed)
    big_radius = size_ratio * small_radius
    spacing = 2.05 * small_radius
    per_side = int((width - 2 * small_radius) // spacing) + 1
    big_centre = np.array([width / 2, width / 2, big_radius])
    sites, z = [], small_radius
    while len(sites) < small_count:
        for i in range(per_side):
            for j in range(per_side):
                p = np.array([small_radius + i * spacing, small_radius + j * spacing, z])
                if np.linalg.norm(p - big_centre) >= big_radius + 1.05 * small_radius:
                    sites.append(p)
        z += spacing
    positions = np.array(sites[:small_count])
    positions[:, :2] += rng.uniform(-0.02, 0.02, (small_count, 2)) * small_radius
    radii = small_radius * (1.0 - 0.2 * rng.random(small_count))
    height = positions[:, 2].max() + 6 * small_radius + amplitude
    scene = Scene(dim=3)
    scene.add_material("default", friction=friction, density=1.0)
    scene.add_bodies(positions, radii)
    scene.add_body(big_centre, big_radius)
    scene.add_box([0.0, 0.0, 0.0], [width, width, height], open_top=True,
                  amplitude=[0.0, 0.0, amplitude], frequency=frequency)
    return scene


def accuracy_scenes(size: str = "default"):
    """(name, scene, coarse h, duration) of the study; size 'quick' for tests."""
    if size == "quick":
        return [("2d", brazil_nut_2d(small_count=24, width=6.0, amplitude=1.0), 0.1, 0.6),
                ("3d", brazil_nut_3d(small_count=16, width=3.5), 0.05, 0.3)]
    # horizons of about one shake: longer, the runs' chaotic divergence from the reference
    # (not the discretization) dominates the error
    return [("2d", brazil_nut_2d(small_count=60, width=10.0, amplitude=1.5), 0.1, 3.0),
            ("3d", brazil_nut_3d(), 0.05, 1.25)]


# ---- one run ------------------------------------------------------------------------------
def _observables(sim, intruder, small):
    model, state = sim.model, sim.state
    dim = model.dim
    height = float(state.position[intruder, dim - 1])
    energy = sim.kinetic_energy() + sim.potential_energy()
    # bulk packing fraction of the small bodies: their volume over the box section times the
    # height of the highest small body's top
    r = model.radius[small]
    volume = np.sum(np.pi * r**2) if dim == 2 else np.sum(4.0 / 3.0 * np.pi * r**3)
    top = float(np.max(state.position[small, dim - 1] + r))
    bottom = float(np.min(state.position[small, dim - 1] - r))
    lower = model.walls.point.min(axis=0)
    upper = model.walls.point.max(axis=0)
    section = np.prod(upper[: dim - 1] - lower[: dim - 1])
    return height, energy, volume / (section * max(top - bottom, 1e-12))


def simulate(scene, h, duration, solver_name, cone, facets, tolerance, sample_every):
    """Runs one configuration; returns a dict of per-sample arrays and costs."""
    from .bench import _make_solver
    model, state = scene.build()
    solver = _make_solver(solver_name, tolerance)
    sim = Simulation(model, state, step_size=h, cone_facets=facets, solver=solver, cone=cone)
    intruder = int(np.argmax(model.radius))
    small = np.flatnonzero(np.arange(model.body_count) != intruder)
    steps = int(round(duration / h))
    heights, energies = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        start = time.perf_counter()
        for k in range(steps):
            sim.step()
            if (k + 1) % sample_every == 0:
                z, e, _ = _observables(sim, intruder, small)
                heights.append(z)
                energies.append(e)
        seconds = time.perf_counter() - start
    _, _, packing = _observables(sim, intruder, small)
    history = sim.history
    # every solver's answer measured the same way (qp/solver.py: the relative natural map)
    residuals = [s.residual for s in history if s.rows]
    return dict(height=np.array(heights), energy=np.array(energies), packing=packing,
                seconds=seconds, solve_seconds=float(sum(s.seconds_solve for s in history)),
                iterations=float(np.mean([s.iterations for s in history])),
                residual=float(np.median(residuals)) if residuals else 0.0,
                residual_max=float(np.max(residuals)) if residuals else 0.0,
                unsolved=int(sum(not s.solved for s in history)), steps=steps,
                intruder_radius=float(model.radius[intruder]))


def _configurations(dim, h0, tolerances, h_divisors):
    """(solver, cone, facets, tolerance, h). 2D: the m = 2 polyhedral cone is exact, so only
    the solvers and the tolerances vary there."""
    cones = [("polyhedral", 2)] if dim == 2 else [("polyhedral", 4), ("polyhedral", 8),
                                                   ("polyhedral", 16), ("exact", 8)]
    out = []
    for divisor in h_divisors:
        h = h0 / divisor
        for cone, m in cones:
            for solver in ("osqp", "dual", "clarabel"):
                if solver == "osqp" and cone == "exact":
                    continue
                if solver == "clarabel" and dim == 3 and cone == "polyhedral" and m != 8:
                    continue  # the interior point only as the reference family
                for tol in tolerances:
                    out.append((solver, cone, m, tol, h))
        if dim == 2:
            for solver in ("dual", "clarabel"):
                for tol in tolerances:
                    out.append((solver, "exact", 2, tol, h))
    return out


def accuracy_study(out_dir, size="default", tolerances=(1e-2, 1e-4, 1e-6, 1e-8),
                   h_divisors=(1, 2, 4), reference_divisor=8, log=print):
    """Runs the study; writes work_precision.csv and work_precision.png into out_dir."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, scene, h0, duration in accuracy_scenes(size):
        dim = scene.dim
        # compile outside the timings
        simulate(scene, h0, 2 * h0, "dual", "exact", 8, 1e-2, 1)
        simulate(scene, h0, 2 * h0, "osqp", "polyhedral", 8, 1e-2, 1)
        reference = simulate(scene, h0 / reference_divisor, duration, "clarabel", "exact", 8,
                             1e-12, reference_divisor)
        log(f"{name}: reference h = {h0 / reference_divisor:g}, {reference['seconds']:.1f} s")
        scale_e = max(float(np.max(np.abs(reference["energy"]))), 1e-300)
        for solver, cone, m, tol, h in _configurations(dim, h0, tolerances, h_divisors):
            divisor = int(round(h0 / h))
            run = simulate(scene, h, duration, solver, cone, m, tol, divisor)
            n = min(len(run["height"]), len(reference["height"]))
            row = dict(
                scene=name, dim=dim, solver=solver, cone="exact" if cone == "exact" else f"m={m}",
                tolerance=tol, h=h, steps=run["steps"], seconds=run["seconds"],
                solve_seconds=run["solve_seconds"], iterations=run["iterations"],
                unsolved_steps=run["unsolved"],
                height_error=float(np.max(np.abs(run["height"][:n] - reference["height"][:n]))
                                   / run["intruder_radius"]),
                energy_error=float(np.max(np.abs(run["energy"][:n] - reference["energy"][:n]))
                                   / scale_e),
                packing_error=abs(run["packing"] - reference["packing"]),
                residual_median=run["residual"], residual_max=run["residual_max"])
            rows.append(row)
            log(json.dumps(row))
    csv_path = out_dir / "work_precision.csv"
    with open(csv_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    plot_work_precision(rows, out_dir / "work_precision.png")
    return rows


def plot_work_precision(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    scenes = sorted({r["scene"] for r in rows})
    observables = [("height_error", "intruder height error / R"),
                   ("energy_error", "energy history error (rel.)"),
                   ("residual_median", "median per-step residual (rel.)")]
    fig, axes = plt.subplots(len(scenes), len(observables), figsize=(15, 4.6 * len(scenes)),
                             squeeze=False)
    families = sorted({(r["solver"], r["cone"]) for r in rows})
    palette = plt.cm.tab10.colors + plt.cm.Dark2.colors
    colors = {family: palette[i % len(palette)] for i, family in enumerate(families)}
    hs = sorted({r["h"] for r in rows}, reverse=True)
    markers = dict(zip(hs, "osD^v"))
    for i, scene in enumerate(scenes):
        for j, (key, label) in enumerate(observables):
            ax = axes[i, j]
            for family in families:
                for h in hs:
                    sel = [r for r in rows if r["scene"] == scene and (r["solver"], r["cone"])
                           == family and r["h"] == h]
                    if not sel:
                        continue
                    sel.sort(key=lambda r: -r["tolerance"])
                    x = [r["seconds"] for r in sel]
                    y = [max(r[key], 1e-16) for r in sel]
                    ax.plot(x, y, "-", marker=markers[h], color=colors[family], alpha=0.8,
                            label=f"{family[0]} {family[1]} h={h:g}")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("wall seconds (whole run)")
            ax.set_ylabel(label)
            ax.set_title(f"{scene}: {label}")
            ax.grid(True, which="both", alpha=0.3)
    axes[0, -1].legend(fontsize=6, ncol=2, loc="best")
    fig.suptitle("work-precision: each line is one (solver, cone, h), tolerance 1e-2 .. 1e-8 "
                 "along it; markers: h (o coarse, s h/2, D h/4)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _run_accuracy(args):
    tolerances = tuple(float(t) for t in args.tolerances.split(","))
    divisors = tuple(int(d) for d in args.h_divisors.split(","))
    accuracy_study(args.out, args.size, tolerances, divisors)
    print(f"wrote {Path(args.out) / 'work_precision.csv'} and work_precision.png")


def register_bench(sub) -> None:
    p = sub.add_parser("fclib", help="solve FCLIB problems with every solver (JSON lines)")
    p.add_argument("files", nargs="+", help="FCLIB .hdf5 files")
    p.add_argument("--solvers", default="apgd,clarabel,osqp",
                   help="comma-separated solvers to run on each problem")
    p.add_argument("--tolerance", type=float, default=1e-6,
                   help="target error (APGD stops on it; every solver is judged by it)")
    p.add_argument("--clarabel-tolerance", type=float, default=1e-10,
                   help="Clarabel's own tolerance (its error is then judged by --tolerance)")
    p.set_defaults(func=_run_fclib)
    p = sub.add_parser("accuracy", help="work-precision study: CSV + PNG")
    p.add_argument("--out", default="runs/work_precision",
                   help="directory for work_precision.csv and .png")
    p.add_argument("--size", choices=["default", "quick"], default="default",
                   help="quick: small scenes and short runs (a smoke test)")
    p.add_argument("--tolerances", default="1e-2,1e-4,1e-6,1e-8",
                   help="comma-separated solver tolerances, one point of each curve per value")
    p.add_argument("--h-divisors", default="1,2,4",
                   help="comma-separated divisors of the scene's step size: h = h0 / divisor")
    p.set_defaults(func=_run_accuracy)
