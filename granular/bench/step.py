"""Benchmarks (printed, never asserted): per-phase step times on a settled pile."""
from __future__ import annotations

import argparse
import json
import resource
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..integrate import Simulation, StepSettings
from ..qp.solver import SolveResult, SolveStatus
from ..scene import settled_pile
from ..state import State
from .common import STEP_SOLVERS, make_solver


def _buffer_bytes(sim: Simulation) -> int:
    """Bytes held by the step's preallocated buffers (neighbor, contact, QP)."""
    total = 0
    for owner in (sim.cell_list, sim.contact_finder, sim.assembler):
        for value in vars(owner).values():
            if isinstance(value, np.ndarray):
                total += value.nbytes
    return total


def _warm_up(dim, solver_name, cone="polyhedral"):
    """Compile every kernel on a tiny scene so no timing includes numba compilation."""
    model, state = settled_pile(dim, 8 if dim == 2 else 27).build()
    sim = Simulation(model, state, step_size=1e-3,
                     solver=make_solver(solver_name, dim=dim, cone=cone),
                     cone=cone)
    sim.run(2)


def step_benchmark(dim: int = 3, n: int = 1000, steps: int = 5, settle_steps: int = 3,
                   solver: str = "osqp", cone_facets: int = 8, friction: float = 0.5,
                   step_size: float = 1e-3, cone: str = "polyhedral",
                   tolerance: float | None = None) -> dict:
    """Median per-phase milliseconds over `steps` steps of a pile of n bodies, after
    `settle_steps` steps that let it settle into its contact network."""
    _warm_up(dim, solver, cone if solver != "none" else "polyhedral")
    model, state = settled_pile(dim, n, friction=friction).build()
    sim = Simulation(model, state, step_size=step_size, cone_facets=cone_facets,
                     solver=make_solver(solver, tolerance, dim=dim, cone=cone), cone=cone)
    start = time.perf_counter()
    sim.run(settle_steps)
    settle_seconds = time.perf_counter() - start
    sim.history.clear()
    sim.run(steps)
    hist = sim.history

    def median_ms(field):
        return 1e3 * float(np.median([getattr(s, field) for s in hist]))

    return dict(
        dim=dim, n=n, solver=solver, cone=cone, tolerance=tolerance,
        cone_facets=sim.cone_facets, friction=friction,
        step_size=step_size, steps=steps, settle_steps=settle_steps,
        contacts=int(hist[-1].contacts), rows=int(hist[-1].rows), nnz=int(hist[-1].nnz),
        ms_neighbor=median_ms("seconds_neighbor"), ms_assembly=median_ms("seconds_assembly"),
        ms_solve=median_ms("seconds_solve"), ms_integrate=median_ms("seconds_integrate"),
        ms_neighbor_plus_assembly=median_ms("seconds_neighbor") + median_ms("seconds_assembly"),
        iterations=int(np.median([s.iterations for s in hist])),
        solver_residual=float(np.median([s.residual for s in hist])),
        solver_setups=int(sum(s.solver_setup for s in hist)),
        all_solved=bool(all(s.solved for s in hist)),
        settle_seconds=settle_seconds,
        buffer_mb=_buffer_bytes(sim) / 2**20,
        peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    )


def friction_cost_benchmark(dim: int = 3, n: int = 1000, steps: int = 5,
                            solver: str = "osqp") -> dict:
    """The same pile with and without friction, side by side in one run."""
    with_friction = step_benchmark(dim, n, steps, solver=solver, friction=0.5)
    frictionless = step_benchmark(dim, n, steps, solver=solver, friction=0.0)
    ratio = {f"{key}_ratio": with_friction[key] / max(frictionless[key], 1e-12)
             for key in ("rows", "nnz", "ms_assembly", "ms_solve")}
    return dict(frictional=with_friction, frictionless=frictionless, **ratio)


EFFECTS = ("restitution", "rolling", "cohesion", "drag", "drum", "piston")


def effect_pile(dim: int, n: int, effect: str | None = None, friction: float = 0.5):
    """The settled pile of `step_benchmark` with one optional effect of issue 7 turned on:
    restitution e = 0.5, rolling mu_r = R/20, cohesion of half a body's weight, Stokes drag
    in water-like viscosity, a drum wall around the box (rotating), or a lid moving down as
    a piston. None: the plain pile."""
    scene = settled_pile(dim, n, friction=friction)
    material = scene.materials[0]
    radius = 0.01
    weight = material.density * (np.pi * radius**2 if dim == 2 else 4 / 3 * np.pi * radius**3) \
        * 9.81
    if effect == "restitution":
        material.restitution = 0.5
    elif effect == "rolling":
        material.rolling_friction = radius / 20
    elif effect == "cohesion":
        material.cohesion = 0.5 * weight
    elif effect == "drag":
        scene.set_drag(viscosity=1e-3, fluid_density=1000.0)
    elif effect in ("drum", "piston"):
        upper = np.max(scene.plane_points(), axis=0)
        top = np.max(scene.body_positions()[:, -1]) + 2 * radius
        centre = upper / 2
        if effect == "drum":
            axis = None if dim == 2 else np.eye(3)[1]
            scene.add_cylinder(centre, 2 * float(np.linalg.norm(upper)), axis=axis,
                               angular_speed=1.0)
        else:
            lid = np.array(centre)
            lid[-1] = top
            down = np.zeros(dim)
            down[-1] = -1.0
            scene.add_plane(lid, down, velocity=0.001 * down)
    elif effect is not None:
        raise ValueError(f"effect must be one of {EFFECTS}, got {effect!r}")
    return scene


def effects_benchmark(dim: int = 3, n: int = 1000, steps: int = 5, solver: str = "osqp",
                      effects=EFFECTS, step_size: float = 1e-3) -> dict:
    """Per-step milliseconds of the same pile without and with each effect, side by side in
    one run (the cost of an effect that is off is that of the plain pile)."""
    _warm_up(dim, solver)
    rows = {}
    for effect in (None, *effects):
        # compile the effect's kernels on a tiny pile first
        small, small_state = effect_pile(dim, 8 if dim == 2 else 27, effect).build()
        Simulation(small, small_state, step_size=step_size,
                   solver=make_solver(solver, dim=dim, cone="polyhedral")).run(2)
        model, state = effect_pile(dim, n, effect).build()
        sim = Simulation(model, state, step_size=step_size,
                         solver=make_solver(solver, dim=dim, cone="polyhedral"))
        sim.run(3)
        sim.history.clear()
        start = time.perf_counter()
        sim.run(steps)
        wall = (time.perf_counter() - start) / steps
        hist = sim.history
        rows[effect or "none"] = dict(
            effects=",".join(sim.effects), contacts=int(hist[-1].contacts),
            rows=int(hist[-1].rows), nnz=int(hist[-1].nnz),
            ms_step=1e3 * wall,
            ms_neighbor=1e3 * float(np.median([s.seconds_neighbor for s in hist])),
            ms_assembly=1e3 * float(np.median([s.seconds_assembly for s in hist])),
            ms_solve=1e3 * float(np.median([s.seconds_solve for s in hist])))
    base = rows["none"]
    for key, row in rows.items():
        row["step_ratio"] = row["ms_step"] / max(base["ms_step"], 1e-12)
    return dict(dim=dim, n=n, solver=solver, steps=steps, **rows)


def print_effects_table(result: dict) -> None:
    print(f"dim {result['dim']}, n {result['n']}, solver {result['solver']}, "
          f"{result['steps']} timed steps")
    header = ("effect", "contacts", "rows", "nnz", "ms_neighbor", "ms_assembly", "ms_solve",
              "ms_step", "step_ratio")
    print(" ".join(f"{h:>12}" for h in header))
    for key, row in result.items():
        if isinstance(row, dict):
            cells = [key] + [row[h] for h in header[1:]]
            print(" ".join(f"{c:>12.4g}" if isinstance(c, float) else f"{c:>12}"
                           for c in cells))


def print_result(result: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(result))
        return
    width = max(len(k) for k in result)
    for key, value in result.items():
        if isinstance(value, dict):
            print(f"{key}:")
            for k, v in value.items():
                print(f"  {k:<{width}} {v:.4g}" if isinstance(v, float) else f"  {k:<{width}} {v}")
        else:
            print(f"{key:<{width}} {value:.4g}" if isinstance(value, float) else f"{key:<{width}} {value}")


def _run_step(args):
    if args.scene == "pile":
        print_result(step_benchmark(args.dim, args.n, args.steps, args.settle_steps,
                                    args.solver, args.cone_facets, cone=args.cone,
                                    tolerance=args.tolerance), args.json)
        return
    bandwidth = None  # measured once, after the first result's peak RSS
    shares = args.overlap_recovery
    for solver in args.solver.split(","):
        for share in shares:
            for phase in (BED_PHASES if args.scene == "both" else (args.scene,)):
                result = bed_step_benchmark(args.n, phase, solver, args.tolerance,
                                            args.max_iterations, args.steps,
                                            args.capture_solver, args.capture_tolerance,
                                            args.cache_dir, bandwidth,
                                            log=None if args.json else print,
                                            tile_from=args.tile_from, seed=args.seed,
                                            overlap_recovery=share)
                bandwidth = result["bandwidth_gb_s"] * 1e9
                print_result(result, args.json)
                if not args.json:
                    print()


def run_log_summary(run_directory) -> dict:
    """Totals of a run's log.jsonl: seconds per phase (all steps, and without the first,
    which carries numba's compilation or cache load), iterations, capped, unsolved and
    rechecked steps."""
    path = Path(run_directory) / "log.jsonl"
    records = [json.loads(line) for line in path.read_text().splitlines()]
    if not records:
        raise ValueError(f"{path}: no steps logged")
    phases = ("neighbor", "assembly", "solve", "integrate")
    total = {p: sum(r[f"seconds_{p}"] for r in records) for p in phases}
    later = {p: sum(r[f"seconds_{p}"] for r in records[1:]) for p in phases}
    iterations = [r["iterations"] for r in records]
    return dict(
        run=str(run_directory), solver=records[-1]["solver"], steps=len(records),
        t_end=records[-1]["t"], contacts_max=max(r["contacts"] for r in records),
        **{f"s_{p}": total[p] for p in phases},
        s_solve_plus_assembly=total["solve"] + total["assembly"],
        s_solve_plus_assembly_after_first=later["solve"] + later["assembly"],
        s_all_phases=sum(total.values()), s_all_phases_after_first=sum(later.values()),
        ms_per_step_after_first=1e3 * sum(later.values()) / max(len(records) - 1, 1),
        iterations_median=float(np.median(iterations)), iterations_max=int(max(iterations)),
        # capped: by the solver, or by the first solver of a step a fallback then solved
        capped_steps=sum("max iterations" in r["status"] for r in records),
        unsolved_steps=sum(not r["solved"] for r in records),
        fallback_steps=sum("fallback" in r["status"] for r in records),
        # steps solved again by the contact recheck (logs written before it have no column)
        rechecked_steps=sum(r.get("rechecks", 0) > 0 for r in records))


def _run_runlog(args):
    for directory in args.runs:
        print_result(run_log_summary(directory), args.json)
        if not args.json:
            print()


def _run_friction(args):
    print_result(friction_cost_benchmark(args.dim, args.n, args.steps, args.solver), args.json)


def _run_effects(args):
    effects = tuple(args.effects.split(","))
    result = effects_benchmark(args.dim, args.n, args.steps, args.solver, effects)
    if args.json:
        print(json.dumps(result))
    else:
        print_effects_table(result)


def _shares(text: str) -> list:
    """--overlap-recovery's list: 'auto' or shares in (0, 1]."""
    shares = []
    for item in text.split(","):
        try:
            share = item if item == "auto" else float(item)
            StepSettings(step_size=1.0, overlap_recovery=share)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{item!r} is not a share in (0, 1] or auto")
        shares.append(share)
    return shares


def register_bench(sub) -> None:
    for name, func, text in (("step", _run_step, "per-phase ms per step: a shaken 3D bed "
                              "(resting and mid-shake) or a settled pile"),
                             ("friction", _run_friction, "the same pile with and without friction"),
                             ("effects", _run_effects, "the same pile without and with each "
                              "effect (restitution, rolling, ...), side by side")):
        p = sub.add_parser(name, help=text)
        p.add_argument("--n", type=int, default=1000, help="number of (small) bodies")
        p.add_argument("--steps", type=int, default=5, help="number of timed steps")
        p.add_argument("--json", action="store_true", help="one JSON object per result")
        if name == "step":
            p.add_argument("--scene", choices=["shaken", "resting", "both", "pile"],
                           default="both",
                           help="the shaken bed (scene.presets.shaken_bed: 3D, exact cone, "
                           "h = 1/300 s) from its mid-shake or its settled moment, or both; "
                           "pile: a settled pile (scene.settled_pile; --dim, --cone, "
                           "--cone-facets, --settle-steps apply to it only)")
            p.add_argument("--solver", default="dual",
                           help=f"solver, one of {', '.join(STEP_SOLVERS)} (none: neighbor "
                           "search and assembly only); the bed takes a comma-separated list, "
                           "measured one after the other on the same captured moments")
            p.add_argument("--tolerance", type=float, default=None,
                           help="solver tolerance (default: the solver's own)")
            p.add_argument("--max-iterations", type=int, default=None,
                           help="bed: the solver's iteration cap (default: the solver's own)")
            p.add_argument("--capture-solver", default="dual",
                           help="bed: the solver that simulates the bed up to its captured "
                           "moments (once; cached in --cache-dir)")
            p.add_argument("--capture-tolerance", type=float, default=1e-3,
                           help="bed: the capture solver's tolerance")
            p.add_argument("--tile-from", type=int, default=None,
                           help="bed: build the n-sphere bed from k x k copies of the captured "
                           "bed of this many spheres (n = k^2 x it; one intruder per tile) "
                           "instead of simulating its settling, e.g. --n 100000 --tile-from 1000")
            p.add_argument("--cache-dir", default="runs/bench_cache",
                           help="bed: where captured moments are kept (npz per n and seed)")
            p.add_argument("--overlap-recovery", default=["auto"], type=_shares,
                           help="bed: comma-separated shares of an overlap a step undoes "
                           "(run.overlap_recovery; auto: the solver's, 0.5 for the dual "
                           "solver), measured one after the other, e.g. 1,auto")
            p.add_argument("--seed", type=int, default=0,
                           help="bed: the packing's seed (its radii and lattice jitter): "
                           "iteration counts at rest differ from one realisation to another")
        else:
            p.add_argument("--solver", default="osqp", choices=list(STEP_SOLVERS),
                           help="none: time neighbor search and assembly only")
        p.add_argument("--dim", type=int, choices=[2, 3], default=3,
                       help="pile: 2D disks or 3D spheres")
        if name == "effects":
            p.add_argument("--effects", default=",".join(EFFECTS),
                           help="comma-separated subset of the effects")
        if name == "step":
            p.add_argument("--settle-steps", type=int, default=3, help="pile: untimed steps first")
            p.add_argument("--cone-facets", type=int, default=8, help="pile: facets m of eq. (16)")
            p.add_argument("--cone", choices=["polyhedral", "exact"], default="polyhedral",
                           help="pile: exact is the circular cone of eq. (18) (dual, clarabel)")
        p.set_defaults(func=func)
    p = sub.add_parser("runlog", help="totals of finished runs' log.jsonl (seconds per phase, "
                       "iterations, capped and unsolved steps)")
    p.add_argument("runs", nargs="+", help="run directories")
    p.add_argument("--json", action="store_true", help="one JSON object per run")
    p.set_defaults(func=_run_runlog)


# ---- the shaken 3D bed (issue 11): scene, captured states, one step's problem --------------
SHAKEN_BED_STEP = 1.0 / 300.0      # h [s]: 20 steps per 15 Hz shake
SHAKEN_BED_SETTLE = 0.3            # [s] at rest before the drive starts
SHAKEN_BED_SHAKE = 0.25            # [s] of driving before the "shaken" capture (3.75 shakes:
                                   # the box at its lowest, pushing the bed up hardest)
BED_PHASES = ("resting", "shaken")
SHAKEN_BED_VERSION = 3              # in the cache file name: bump when the scene or the
                                   # warm start changes (2: the 3D tangent basis of 8e824e0;
                                   # 3: the warm start's normals, qp/_kernels.turn_tangential)


def shaken_bed_simulation(n: int = 1000, solver="dual", tolerance: float | None = None,
                          max_iterations: int | None = None, seed: int = 0,
                          tiles: int = 1, shaken: bool = True,
                          overlap_recovery: float | str = "auto") -> Simulation:
    """A Simulation of `scene.presets.shaken_bed(n, tiles=tiles)` at t = 0 with the exact
    cone (eq. 18), h = 1/300 s, the default eps (a quarter of the median radius), restitution
    off; `solver` is a registered name or a solver object. shaken = False: the box is held
    still (no drive). overlap_recovery: StepSettings'."""
    from ..scene.presets import shaken_bed
    amplitude = dict() if shaken else dict(amplitude=0.0)
    model, state = shaken_bed(n, settle=SHAKEN_BED_SETTLE, seed=seed, tiles=tiles,
                              **amplitude).build()
    if isinstance(solver, str):
        solver = make_solver(solver, tolerance, max_iterations)
    return Simulation(model, state, step_size=SHAKEN_BED_STEP, solver=solver, cone="exact",
                      overlap_recovery=overlap_recovery)


@dataclass
class BedCapture:
    """One moment of the shaken bed: the state and what the next step's warm start needs."""
    n: int
    seed: int
    phase: str
    step_count: int
    state: State
    warm_keys: np.ndarray
    warm_row_start: np.ndarray
    warm_impulse: np.ndarray
    warm_normal: np.ndarray  # the warm-start contacts' normals (Simulation.warm_start_data)
    tiles: int = 1           # k x k copies of the n-sphere bed (tile_capture)

    @property
    def spheres(self) -> int:
        return self.n * self.tiles**2

    def simulation(self, solver="dual", tolerance: float | None = None,
                   max_iterations: int | None = None,
                   overlap_recovery: float | str = "auto") -> Simulation:
        """A Simulation continuing from this moment (warm start included) with `solver` (and
        overlap_recovery, StepSettings').
        From the resting moment the box stays still: the capture is taken where the drive
        would start (t = SHAKEN_BED_SETTLE), and its first step would be the floor's jump to
        the drive speed, an impact, not a resting bed."""
        sim = shaken_bed_simulation(self.n, solver, tolerance, max_iterations, self.seed,
                                    self.tiles, shaken=self.phase != "resting",
                                    overlap_recovery=overlap_recovery)
        sim.state = self.state.copy()
        sim.restore_warm_start(self.warm_keys, self.warm_row_start, self.warm_impulse,
                               self.step_count, self.warm_normal)
        return sim

    def problem(self):
        """(qp, warm_x, warm_impulse) of the step that starts at this moment: the ContactQP
        the stepper hands its solver, for timing a solver on it alone, its bounds those of
        eq. (16) as it is (overlap recovery 1, the capture's). The QP's arrays are the
        assembler's buffers, valid until another step is taken on the same assembler."""
        recorder = _RecordingSolver()
        sim = self.simulation(recorder)
        sim.step()
        recorder.keep_alive = sim
        return recorder.qp, recorder.warm_x, recorder.warm_impulse


class _RecordingSolver:
    """Keeps the QP a step hands it (and what it was warm-started with), answering with
    zero impulses: the step it takes is thrown away."""
    name = "record"
    cones = ("polyhedral", "exact")

    def solve(self, qp, warm_x, warm_impulse):
        self.qp, self.warm_x, self.warm_impulse = qp, warm_x.copy(), warm_impulse.copy()
        return SolveResult(x=-qp.q, impulse=np.zeros(qp.n_rows), iterations=0,
                           status=SolveStatus.SOLVED, detail="recorded, not solved")

    def reset(self):
        pass


def _capture(sim, n, seed, phase) -> BedCapture:
    data = sim.warm_start_data()
    return BedCapture(n, seed, phase, sim.step_count, sim.state.copy(), data["keys"].copy(),
                      data["row_start"].copy(), data["impulse"].copy(),
                      data["normal"].copy())


BED_WALLS = 5   # the open box: x low, x high, y low, y high, floor (Scene.add_box's order)


def tile_capture(capture: BedCapture, tiles: int) -> BedCapture:
    """The moment of `tiles` x `tiles` copies of a captured bed side by side in one box
    (scene.presets.shaken_bed(..., tiles)): positions shifted tile by tile, velocities
    copied, and the warm start carried over by contact id, body ids shifted per tile; the
    contacts with the walls between tiles are dropped (the neighbour tile's spheres take
    their place, cold-started)."""
    from ..scene.presets import bed_width
    if capture.tiles != 1:
        raise ValueError("tile a capture of one bed, not an already tiled one")
    base = capture.state.position.shape[0]
    width = bed_width(capture.n)
    count = tiles * tiles * base
    stride_old, stride_new = base + BED_WALLS, count + BED_WALLS
    a, rest = np.divmod(capture.warm_keys, stride_old)
    blocks = np.split(capture.warm_impulse, capture.warm_row_start[1:-1])
    keys, impulses, normals = [], [], []
    states = []
    for i in range(tiles):
        for j in range(tiles):
            shift = (i * tiles + j) * base
            wall = rest - base
            keep = (rest < base) | (wall == 4) | ((wall == 0) & (i == 0)) \
                | ((wall == 1) & (i == tiles - 1)) | ((wall == 2) & (j == 0)) \
                | ((wall == 3) & (j == tiles - 1))
            other = np.where(rest < base, rest + shift, count + wall)
            keys.append(((a + shift) * stride_new + other)[keep])
            impulses.extend(b for b, k in zip(blocks, keep) if k)
            normals.append(capture.warm_normal[keep])
            moved = capture.state.copy()
            moved.position[:, 0] += i * width
            moved.position[:, 1] += j * width
            states.append(moved)
    keys = np.concatenate(keys)
    order = np.argsort(keys, kind="stable")
    impulses = [impulses[o] for o in order]
    sizes = np.array([b.size for b in impulses], np.int64)
    state = State(capture.state.time, *(np.vstack([getattr(s, f) for s in states]) for f in
                                        ("position", "orientation", "velocity",
                                         "angular_velocity")))
    return BedCapture(capture.n, capture.seed, capture.phase, capture.step_count, state,
                      keys[order], np.concatenate([[0], np.cumsum(sizes)]),
                      np.concatenate(impulses) if impulses else np.zeros(0),
                      np.concatenate(normals)[order], tiles)


def capture_shaken_bed(n: int = 1000, solver: str = "dual", tolerance: float = 1e-3,
                       seed: int = 0, cache_dir: str | Path | None = "runs/bench_cache",
                       log=None, tile_from: int | None = None) -> dict[str, BedCapture]:
    """{'resting': ..., 'shaken': ...}: the bed after settling (t = 0.3 s) and mid-shake
    (t = 0.55 s), simulated with `solver` at `tolerance` (the moments' physics, not the
    solver under test). Cached as npz in cache_dir (None: no cache); a cached capture is
    reused whatever solver made it (its file says which). tile_from = m: n = k^2 m spheres
    as k x k tiles of the captured m-sphere bed (tile_capture), not simulated."""
    if tile_from is not None:
        tiles = int(round(np.sqrt(n / tile_from)))
        if tiles * tiles * tile_from != n:
            raise ValueError(f"--tile-from {tile_from}: n = {n} is not a square number of "
                             f"{tile_from}-sphere beds (e.g. {tiles * tiles * tile_from})")
        base = capture_shaken_bed(tile_from, solver, tolerance, seed, cache_dir, log)
        return {phase: tile_capture(c, tiles) for phase, c in base.items()}
    settle_steps = int(round(SHAKEN_BED_SETTLE / SHAKEN_BED_STEP))
    shake_steps = int(round(SHAKEN_BED_SHAKE / SHAKEN_BED_STEP))
    path = None
    if cache_dir is not None:
        path = Path(cache_dir) / f"shaken_bed_v{SHAKEN_BED_VERSION}_n{n}_seed{seed}.npz"
        if path.exists():
            return _read_capture(path)
    # the paper's eq. (16) as it is, whatever the capture solver's auto share: the moments
    # captured before the overlap recovery's default (runs/bench_cache) stay the ones a
    # fresh capture makes
    sim = shaken_bed_simulation(n, solver, tolerance, seed=seed, overlap_recovery=1.0)
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an unsolved settling step is fine
        sim.run(settle_steps)
        resting = _capture(sim, n, seed, "resting")
        sim.run(shake_steps)
        shaken = _capture(sim, n, seed, "shaken")
    if log is not None:
        log(f"captured the shaken bed of {n} spheres in {time.perf_counter() - start:.0f} s "
            f"({settle_steps + shake_steps} steps, {solver} at {tolerance:g})")
    captures = dict(resting=resting, shaken=shaken)
    if path is not None:
        _write_capture(path, captures, f"{solver} {tolerance:g}")
    return captures


def _write_capture(path: Path, captures: dict, made_by: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = dict(made_by=made_by)
    for phase, c in captures.items():
        s = c.state
        arrays.update({f"{phase}_{k}": v for k, v in dict(
            n=c.n, seed=c.seed, step_count=c.step_count, time=s.time, position=s.position,
            orientation=s.orientation, velocity=s.velocity,
            angular_velocity=s.angular_velocity, warm_keys=c.warm_keys,
            warm_row_start=c.warm_row_start, warm_impulse=c.warm_impulse,
            warm_normal=c.warm_normal).items()})
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(path)


def _read_capture(path: Path) -> dict[str, BedCapture]:
    with np.load(path) as data:
        def get(phase, key):
            return data[f"{phase}_{key}"]
        return {phase: BedCapture(
            int(get(phase, "n")), int(get(phase, "seed")), phase, int(get(phase, "step_count")),
            State(float(get(phase, "time")), get(phase, "position"), get(phase, "orientation"),
                  get(phase, "velocity"), get(phase, "angular_velocity")),
            get(phase, "warm_keys"), get(phase, "warm_row_start"), get(phase, "warm_impulse"),
            get(phase, "warm_normal"))
            for phase in BED_PHASES}


# ---- `granular bench step` on the shaken bed --------------------------------------------
# Bytes one contact update of a sweep must move at least (read once, written once where
# marked), 3D exact cone: normal and two tangents (9 doubles, 72 B), the two body indices
# (2 x int64, 16 B), the two radii that make the lever arms r n (16 B), mu and the three
# bounds (32 B), the contact's three impulses (read and written, 48 B), and the two bodies'
# six velocities (read and written, 2 x 2 x 48 = 192 B).
CONTACT_UPDATE_BYTES = 72 + 16 + 16 + 32 + 48 + 192


def memory_bandwidth(megabytes: int = 64, repeats: int = 5) -> float:
    """Bytes per second one core moves copying a large array (numpy copy: each byte read
    once and written once, counted twice), best of `repeats`."""
    source = np.ones(megabytes * 2**20 // 8)
    target = np.empty_like(source)
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        np.copyto(target, source)
        best = min(best, time.perf_counter() - start)
    return 2.0 * source.nbytes / best


def bed_step_benchmark(n: int = 1000, phase: str = "shaken", solver: str = "dual",
                       tolerance: float | None = None, max_iterations: int | None = None,
                       steps: int = 5, capture_solver: str = "dual",
                       capture_tolerance: float = 1e-3, cache_dir="runs/bench_cache",
                       bandwidth: float | None = None, log=None,
                       tile_from: int | None = None, seed: int = 0,
                       overlap_recovery: float | str = "auto") -> dict:
    """Median per-phase milliseconds of `steps` steps of the shaken bed (scene.presets.
    shaken_bed) taken from its captured `phase` ('resting': after settling, 'shaken':
    mid-shake) with `solver` and `overlap_recovery` (StepSettings'), numba compilation
    excluded; ns per contact per iteration next to the floor that `CONTACT_UPDATE_BYTES` at
    the measured memory bandwidth sets."""
    if phase not in BED_PHASES:
        raise ValueError(f"--phase must be one of {', '.join(BED_PHASES)} (got {phase!r})")
    captures = capture_shaken_bed(n, capture_solver, capture_tolerance, seed, cache_dir=cache_dir,
                                  log=log, tile_from=tile_from)
    sim = captures[phase].simulation(solver, tolerance, max_iterations, overlap_recovery)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # unsolved steps are counted below
        # compile every kernel on a small bed first
        shaken_bed_simulation(250, make_solver(solver, tolerance, max_iterations)).run(2)
        sim.run(steps)
    hist = sim.history
    peak_rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    bandwidth = memory_bandwidth() if bandwidth is None else bandwidth  # after the peak RSS

    def median_ms(field):
        return 1e3 * float(np.median([getattr(s, field) for s in hist]))

    contacts = float(np.median([s.contacts for s in hist]))
    iterations = [s.iterations for s in hist]
    per_update = [s.seconds_solve / max(s.contacts * s.iterations, 1) for s in hist]
    buffers = _buffer_bytes(sim)
    phases = ("neighbor", "assembly", "solve", "integrate")
    step_seconds = [sum(getattr(s, f"seconds_{p}") for p in phases) for s in hist]
    result = dict(
        n=n, seed=seed, tiles=captures[phase].tiles, phase=phase, solver=solver,
        tolerance=tolerance, max_iterations=max_iterations,
        overlap_recovery=sim.settings.overlap_recovery, steps=steps,
        t=round(captures[phase].state.time, 6), contacts=int(contacts),
        rows=int(np.median([s.rows for s in hist])),
        **{f"ms_{p}": median_ms(f"seconds_{p}") for p in phases},
        ms_step=1e3 * float(np.median(step_seconds)),
        # the mean too: over a shake the median step lies between the pushes, whose
        # iterations are most of the shake's cost
        ms_step_mean=1e3 * float(np.mean(step_seconds)),
        iterations=float(np.median(iterations)), iterations_max=int(max(iterations)),
        iterations_mean=float(np.mean(iterations)),
        residual=float(np.median([s.residual for s in hist])),
        unsolved_steps=int(sum(not s.solved for s in hist)),
        max_iteration_steps=int(sum(s.status.startswith("max iterations") for s in hist)),
        ns_per_contact_iteration=1e9 * float(np.median(per_update)) if max(iterations) else None,
        bandwidth_gb_s=bandwidth / 1e9,
        floor_ns_per_contact_update=1e9 * CONTACT_UPDATE_BYTES / bandwidth,
        buffer_bytes_per_body=buffers / sim.model.body_count,
        buffer_bytes_per_contact=buffers / max(contacts, 1),
        peak_rss_mb=peak_rss_mb,
    )
    result["floor_ratio"] = None if result["ns_per_contact_iteration"] is None else \
        result["ns_per_contact_iteration"] / result["floor_ns_per_contact_update"]
    return result
