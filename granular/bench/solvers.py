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

from ..integrate import Simulation
from ..scene import Scene
from ..scene.presets import brazil_nut_2d
from .common import make_solver


# ---- FCLIB --------------------------------------------------------------------------------
def fclib_benchmark(paths, solvers=("apgd", "clarabel", "osqp"), tolerance=1e-6,
                    clarabel_tolerance=1e-10, osqp_facets=8):
    """Yields one dict per (problem, solver)."""
    from ..qp.local import read_fclib, solve_local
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
    model, state = scene.build()
    solver = make_solver(solver_name, tolerance, dim=model.dim, cone=cone)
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


# ---- the shaken 3D bed (issue 11): what accuracy costs in the observables a user reads -----
# (size: n small spheres, settle seconds, shakes at 15 Hz after it)
BED_STUDY_SIZES = {"default": (1000, 0.3, 5), "small": (250, 0.15, 2), "quick": (250, 0.05, 0.5)}
# what a user reads off each observable: errors below these are invisible in a plot or table
BED_READING = dict(packing_error=1e-3,        # packing fraction, third decimal
                   height_error=0.1e-3,       # intruder height [m]: 0.1 mm, 2.5% of a diameter
                   penetration_error=5e-6,    # largest penetration while shaken [m]: 5 um
                   energy_error=1e-2)         # energy, of its range over the run
BED_OBSERVABLES = (("packing_error", "packing fraction after settling"),
                   ("height_error", "intruder height after the shakes [m]"),
                   ("penetration_error", "largest penetration while shaken [m]"),
                   ("energy_error", "energy history (of its range)"))


def bed_solver_families(rolling: bool = False):
    """(solver, cone) of the study: every registered solver that solves the exact cone
    (eq. 18), and OSQP on the 8-facet polyhedral cone (eq. 16); with rolling resistance,
    whose rows are polyhedral only (effects/rolling.py), every solver on those."""
    from ..qp import SOLVERS, solver_by_name
    if rolling:
        return [(name, "polyhedral") for name in SOLVERS]
    families = [(name, "exact") for name in SOLVERS if "exact" in solver_by_name(name).cones]
    if "osqp" in SOLVERS:
        families.append(("osqp", "polyhedral"))
    return families


def _bed_packing(model, state, floor_z):
    """Bulk packing fraction of a bed resting on the floor: its volume over the box section
    times twice the volume-weighted mean height of the centres above the floor (a uniform
    bed of depth H has its centres' mean at H/2), so no single top sphere sets it."""
    volume = 4.0 / 3.0 * np.pi * model.radius**3
    mean_z = float(np.sum(volume * (state.position[:, 2] - floor_z)) / np.sum(volume))
    lower, upper = model.walls.point.min(axis=0), model.walls.point.max(axis=0)
    return float(np.sum(volume) / (np.prod(upper[:2] - lower[:2]) * 2.0 * mean_z))


def bed_run(n, settle, shakes, solver, cone="exact", tolerance=None, max_iterations=None,
            budget_seconds=np.inf, rolling=0.0, overlap_recovery="auto"):
    """One run of the shaken bed from its initial lattice: settle, then `shakes` shakes;
    rolling: every pair's rolling friction mu_r [m] (then cone must be polyhedral);
    overlap_recovery: StepSettings' (the run's resolved share is in the result).
    Returns costs and observables; a run past `budget_seconds` stops there and keeps only
    its cost per simulated second (observables None)."""
    from .step import SHAKEN_BED_STEP
    from ..scene.presets import shaken_bed
    model, state = shaken_bed(n, settle=settle, rolling_friction=rolling).build()
    sim = Simulation(model, state, step_size=SHAKEN_BED_STEP, cone=cone,
                     solver=make_solver(solver, tolerance, max_iterations, cone=cone,
                                        rolling=rolling > 0.0),
                     overlap_recovery=overlap_recovery)
    settle_steps = int(round(settle / SHAKEN_BED_STEP))
    total = settle_steps + int(round(shakes / (15.0 * SHAKEN_BED_STEP)))
    intruder = int(np.argmax(model.radius))
    floor = int(np.argmax(model.walls.normal[:, 2]))
    energy, packing, stopped = [], None, False
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # unsolved steps are counted below
        for k in range(total):
            sim.step()
            energy.append(sim.kinetic_energy() + sim.potential_energy())
            if k + 1 == settle_steps:
                packing = _bed_packing(model, state, 0.0)
            if time.perf_counter() - start > budget_seconds and k + 1 < total:
                stopped = True
                break
    seconds = time.perf_counter() - start
    history = sim.history
    floor_z = float(model.walls.points_at(state.time)[floor, 2])
    statuses = [s.status for s in history]
    return dict(
        overlap_recovery=sim.settings.overlap_recovery,
        seconds=seconds, steps=len(history), simulated=len(history) * SHAKEN_BED_STEP,
        seconds_per_simulated_second=seconds / (len(history) * SHAKEN_BED_STEP),
        solve_fraction=float(sum(s.seconds_solve for s in history)) / seconds,
        iterations=float(np.median([s.iterations for s in history])),
        iterations_max=int(max(s.iterations for s in history)),
        capped_steps=sum(s.startswith("max iterations") for s in statuses),
        unsolved_steps=sum(not s.solved for s in history),
        residual_median=float(np.median([s.residual for s in history])),
        stopped_at_budget=stopped,
        packing=None if stopped else packing,
        height=None if stopped else float(state.position[intruder, 2] - floor_z),
        # the scheme's own overlap while the bed crashes down from its lattice is the same
        # for every solver: read the overlap of the shaken bed
        penetration=None if stopped else max(0.0, -min(s.min_gap for s in
                                                       history[settle_steps:])),
        energy=None if stopped else np.array(energy))


def _bed_errors(run, reference):
    if run["stopped_at_budget"]:
        return {key: None for key in BED_READING}
    e_ref = reference["energy"]
    return dict(packing_error=abs(run["packing"] - reference["packing"]),
                height_error=abs(run["height"] - reference["height"]),
                penetration_error=abs(run["penetration"] - reference["penetration"]),
                energy_error=float(np.max(np.abs(run["energy"] - e_ref))
                                   / max(np.ptp(e_ref), 1e-300)))


def _bed_reference(n, settle, shakes, solver, tolerance, cache_dir, log, rolling=0.0):
    """The tight reference run, cached (it is the same every time); on the exact cone, or
    with rolling resistance on the polyhedral rows."""
    from .step import SHAKEN_BED_VERSION
    path = None
    cone = bed_cone(rolling)
    if cache_dir is not None:
        kind = f"_rolling{rolling:g}" if rolling > 0.0 else ""
        path = Path(cache_dir) / (f"bed_reference_v{SHAKEN_BED_VERSION}_n{n}_settle{settle:g}_"
                                  f"shakes{shakes:g}{kind}_{solver}_{tolerance:g}.npz")
        if path.exists():
            with np.load(path) as data:
                return {k: (data[k] if data[k].ndim else data[k].item()) for k in data.files}
    run = bed_run(n, settle, shakes, solver, cone, tolerance, rolling=rolling)
    log(f"reference {solver} at {tolerance:g}: {run['seconds']:.0f} s, "
        f"{run['unsolved_steps']} unsolved steps")
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, **run)
    return run


def _family(row) -> tuple:
    """The study's curve a row belongs to: its solver, cone and overlap recovery (None for
    a row made without one)."""
    return row["solver"], row["cone"], row.get("overlap_recovery")


def bed_knees(rows):
    """Per (solver, cone, overlap recovery): the cheapest run whose every observable error is
    within what a user reads (BED_READING), or, for an observable the family's tightest run
    (smallest tolerance, then largest cap) does not read that well, within 1.5x of that run's
    error: what a tighter solve no longer changes is the runs' chaotic divergence, not the
    solver's error. Per observable, not one score for all: one slack for every observable let the
    energy history excuse a packing fraction off in the third decimal. Bounded by the
    tightest run, not by the family's best: on the 1000-sphere bed the energy error went
    0.75 / 1.07 / 1.37 / 1.52 % at 1e-3 / 3e-3 / 1e-4 / 1e-5, so the best was one lucky run,
    and bounding by it made that run the knee. Where the family's tightest run stopped at the
    budget (no observables), nothing shows where its errors stop falling: no slack, each
    error within its reading, and no knee where no run reads that well (the default study
    starred Gauss-Seidel's 1e-2 and the interior point's 1e-1, their only finished runs, at
    5-16x the penetration's reading). Marks row['knee']; row['score'] is the largest error /
    reading."""
    for row in rows:
        row["knee"] = False
        errors = [row[k] for k in BED_READING]
        row["score"] = None if None in errors else max(e / BED_READING[k] for k, e in
                                                      zip(BED_READING, errors))
    for family in {_family(r) for r in rows}:
        runs = [r for r in rows if _family(r) == family]
        tightest = min(runs, key=lambda r: (r["tolerance"],
                                            -(r.get("max_iterations") or np.inf)))
        bound = dict(BED_READING) if tightest["score"] is None else \
            {k: max(reading, 1.5 * tightest[k]) for k, reading in BED_READING.items()}
        within = [r for r in runs if r["score"] is not None
                  and all(r[k] <= bound[k] for k in bound)]
        if within:
            min(within, key=lambda r: r["seconds_per_simulated_second"])["knee"] = True
    return rows


def bed_accuracy_study(out_dir, size="default", tolerances=(1e-1, 1e-2, 3e-3, 1e-3, 1e-4),
                       caps=(), families=None, reference=("clarabel", 1e-10),
                       budget_seconds=60.0, cache_dir="runs/bench_cache", log=print,
                       rolling=0.0):
    """Every (solver, cone) of `families` (default: bed_solver_families()), or (solver, cone,
    overlap recovery) (StepSettings'; 'auto' where not given), at each tolerance, and at each
    iteration cap in `caps` (tolerance 1e-12, so the cap binds), on the shaken bed, with
    every pair's rolling friction `rolling` [m]; errors against the reference run.
    Writes bed_work_precision.csv and .png (bed_rolling_work_precision.* with rolling)."""
    n, settle, shakes = BED_STUDY_SIZES[size]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    families = bed_solver_families(rolling > 0.0) if families is None else families
    families = [(*f, "auto") if len(f) == 2 else tuple(f) for f in families]
    for solver, cone, share in families:  # compile outside the timings
        bed_run(250, 0.01, 0.1, solver, cone, 1e-2, rolling=rolling, overlap_recovery=share)
    ref = _bed_reference(n, settle, shakes, *reference, cache_dir, log, rolling)
    rows = []
    settings = [(t, None) for t in tolerances] + [(1e-12, c) for c in caps]
    for solver, cone, share in families:
        for tolerance, cap in settings:
            run = bed_run(n, settle, shakes, solver, cone, tolerance, cap, budget_seconds,
                          rolling, share)
            row = dict(n=n, solver=solver, cone=cone, tolerance=tolerance, max_iterations=cap,
                       **{k: v for k, v in run.items() if k != "energy"},
                       **_bed_errors(run, ref))
            rows.append(row)
            log(json.dumps(row))
    bed_knees(rows)
    reference_row = dict(n=n, solver=reference[0], cone=f"{bed_cone(rolling)} (reference)",
                         tolerance=reference[1], max_iterations=None,
                         # (a reference cached before the column: the paper's eq. 16)
                         **{"overlap_recovery": 1.0,
                            **{k: v for k, v in ref.items() if k != "energy"}},
                         **{k: 0.0 for k in BED_READING}, knee=False, score=0.0)
    name = bed_study_name(rolling)
    with open(out_dir / f"{name}.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows + [reference_row])
    rolls = f", rolling friction {rolling * 1e3:g} mm" if rolling > 0.0 else ""
    plot_bed_work_precision(rows, out_dir / f"{name}.png",
                            f"shaken bed: {n} spheres{rolls}, {settle:g} s settling + "
                            f"{shakes:g} shakes; reference {reference[0]} at {reference[1]:g} "
                            f"({ref['seconds_per_simulated_second']:.0f} s per simulated s)")
    return rows


def bed_cone(rolling: float = 0.0) -> str:
    """The cone of the bed study's reference and of a solver named without one: the exact
    cone (eq. 18), or with rolling friction the polyhedral rolling rows, its only form."""
    return "polyhedral" if rolling > 0.0 else "exact"


def bed_study_name(rolling: float = 0.0) -> str:
    """The file name (without suffix) of the bed study's table and plot."""
    return "bed_rolling_work_precision" if rolling > 0.0 else "bed_work_precision"


def plot_bed_work_precision(rows, path, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(12, 9))
    families = sorted({_family(r) for r in rows})
    shares = {family[2] for family in families}
    palette = plt.cm.tab10.colors
    floor = 1e-12
    for ax, (key, label) in zip(axes.ravel(), BED_OBSERVABLES):
        for i, family in enumerate(families):
            sel = [r for r in rows if _family(r) == family and r[key] is not None]
            sel.sort(key=lambda r: r["seconds_per_simulated_second"])
            if not sel:
                continue
            x = [r["seconds_per_simulated_second"] for r in sel]
            y = [max(r[key], floor) for r in sel]
            color = palette[i % len(palette)]
            share = f", overlap recovery {family[2]:g}" if len(shares) > 1 else ""
            ax.plot(x, y, "o-", color=color, label=f"{family[0]} ({family[1]}{share})")
            for r, xi, yi in zip(sel, x, y):
                text = f"{r['tolerance']:g}" if r["max_iterations"] is None \
                    else f"{r['max_iterations']} it"
                ax.annotate(text, (xi, yi), fontsize=7, xytext=(3, 3),
                            textcoords="offset points", color=color)
                if r["knee"]:
                    ax.plot([xi], [yi], "*", ms=18, color=color, mec="k", zorder=5)
        ax.axhline(BED_READING[key], color="grey", ls=":", lw=1)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall seconds per simulated second (one core)")
        ax.set_ylabel(f"error: {label}")
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"{title}\nlabels: tolerance or iteration cap; star: the knee; dotted: what "
                 f"a user reads")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _bed_family(text: str, rolling: float) -> tuple:
    """(solver, cone, overlap recovery) from --solvers' name[:cone[:share]]."""
    name, cone, share = (text.split(":") + [bed_cone(rolling), "auto"][text.count(":"):])[:3]
    return name, cone, share if share == "auto" else float(share)


def _run_accuracy(args):
    if args.study == "bed":
        given = args.tolerances or "1e-1,1e-2,3e-3,1e-3,1e-4"
        tolerances = tuple(float(t) for t in given.split(","))
        caps = tuple(int(c) for c in args.caps.split(",")) if args.caps else ()
        if args.rolling < 0.0:
            raise ValueError(f"--rolling must be >= 0 (metres), got {args.rolling:g}")
        families = None if args.solvers is None else [
            _bed_family(f, args.rolling) for f in args.solvers.split(",")]
        bed_accuracy_study(args.out, args.size, tolerances, caps, families,
                           (args.reference, args.reference_tolerance), args.budget,
                           args.cache_dir, rolling=args.rolling)
        name = bed_study_name(args.rolling)
        print(f"wrote {Path(args.out) / name}.csv and {name}.png")
        return
    if args.size == "small":
        raise ValueError("--size small is for --study bed; brazil_nut has default and quick")
    tolerances = tuple(float(t) for t in (args.tolerances or "1e-2,1e-4,1e-6,1e-8").split(","))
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
    p.add_argument("--study", choices=["bed", "brazil_nut"], default="bed",
                   help="bed: the shaken 3D bed of 1000 spheres, every solver on "
                   "the exact cone and OSQP on 8 facets, per tolerance and iteration cap; "
                   "brazil_nut: small 2D and 3D Brazil nuts over h, cone and tolerance")
    p.add_argument("--out", default="runs/work_precision",
                   help="directory for work_precision.csv and .png")
    p.add_argument("--size", choices=["default", "small", "quick"], default="default",
                   help="bed: default 1000 spheres, 0.3 s settling + 5 shakes (~30 min); "
                   "small: 250 spheres, 2 shakes (a quick look); quick: for tests")
    p.add_argument("--tolerances", default=None,
                   help="comma-separated (default: bed 1e-1,1e-2,3e-3,1e-3,1e-4, 3e-3 being "
                   "auto's knee; brazil_nut 1e-2,1e-4,1e-6,1e-8)")
    p.add_argument("--caps", default="",
                   help="bed: comma-separated iteration caps, each run at tolerance 1e-12 so "
                   "the cap binds")
    p.add_argument("--solvers", default=None,
                   help="bed: comma-separated name[:cone[:overlap recovery]] (default: every "
                   "registered solver with the exact cone, and osqp:polyhedral; with --rolling "
                   "every solver on the polyhedral rows, a name without a cone too; the "
                   "overlap recovery: run.overlap_recovery's share, default auto), e.g. "
                   "dual:exact:1,dual:exact:auto")
    p.add_argument("--reference", default="clarabel", help="bed: the reference solver")
    p.add_argument("--reference-tolerance", type=float, default=1e-10,
                   help="bed: the reference solver's tolerance")
    p.add_argument("--budget", type=float, default=60.0,
                   help="bed: wall seconds a run may take; one past it stops and keeps only "
                   "its cost")
    p.add_argument("--cache-dir", default="runs/bench_cache",
                   help="bed: where the reference run is kept")
    p.add_argument("--rolling", type=float, default=0.0,
                   help="bed: every pair's rolling friction mu_r [m] (e.g. 2e-4); > 0 runs "
                   "every solver on the polyhedral rolling rows (default: 0, none)")
    p.add_argument("--h-divisors", default="1,2,4", help="brazil_nut: h = h0 / divisor")
    p.set_defaults(func=_run_accuracy)
