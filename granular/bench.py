"""Benchmarks (printed, never asserted): per-phase step times on a settled pile."""
from __future__ import annotations

import json
import resource
import time

import numpy as np

from .integrate import Simulation
from .qp import SOLVERS, solver_by_name
from .qp.solver import SolveResult, SolveStatus
from .scene import settled_pile


def _buffer_bytes(sim: Simulation) -> int:
    """Bytes held by the step's preallocated buffers (neighbor, contact, QP)."""
    total = 0
    for owner in (sim.cell_list, sim.contact_finder, sim.assembler):
        for value in vars(owner).values():
            if isinstance(value, np.ndarray):
                total += value.nbytes
    return total


class _NoSolve:
    """Stands in for a solver when only neighbor search and assembly are timed: the state
    keeps its velocities (the pile stays as built), the QP is built but not solved."""

    name = "none"
    cones = ("polyhedral", "exact")

    def solve(self, qp, warm_x, warm_impulse):
        return SolveResult(x=warm_x, impulse=np.zeros(qp.n_rows), iterations=0,
                           status=SolveStatus.SOLVED, detail="not solved (timing only)")

    def reset(self):
        pass


def _warm_up(dim, solver_name, cone="polyhedral"):
    """Compile every kernel on a tiny scene so no timing includes numba compilation."""
    model, state = settled_pile(dim, 8 if dim == 2 else 27).build()
    sim = Simulation(model, state, step_size=1e-3, solver=_make_solver(solver_name),
                     cone=cone)
    sim.run(2)


STEP_SOLVERS = (*SOLVERS, "none")


def _make_solver(name, tolerance=None):
    """A stepper solver by name (or the no-solve stand-in); tolerance None keeps each
    solver's default."""
    if name == "none":
        return _NoSolve()
    if name not in SOLVERS:
        raise ValueError(f"--solver must be one of: {', '.join(STEP_SOLVERS)} (got {name!r})")
    return solver_by_name(name, tolerance)


def step_benchmark(dim: int = 3, n: int = 1000, steps: int = 5, settle_steps: int = 3,
                   solver: str = "osqp", cone_facets: int = 8, friction: float = 0.5,
                   step_size: float = 1e-3, cone: str = "polyhedral",
                   tolerance: float | None = None) -> dict:
    """Median per-phase milliseconds over `steps` steps of a pile of n bodies, after
    `settle_steps` steps that let it settle into its contact network."""
    _warm_up(dim, solver, cone if solver != "none" else "polyhedral")
    model, state = settled_pile(dim, n, friction=friction).build()
    sim = Simulation(model, state, step_size=step_size, cone_facets=cone_facets,
                     solver=_make_solver(solver, tolerance), cone=cone)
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
        upper = np.max([p[0] for p in scene._planes], axis=0)
        top = np.max(np.array([b[0] for b in scene._bodies])[:, -1]) + 2 * radius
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
        Simulation(small, small_state, step_size=step_size, solver=_make_solver(solver)).run(2)
        model, state = effect_pile(dim, n, effect).build()
        sim = Simulation(model, state, step_size=step_size, solver=_make_solver(solver))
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
    print_result(step_benchmark(args.dim, args.n, args.steps, args.settle_steps, args.solver,
                                args.cone_facets, cone=args.cone, tolerance=args.tolerance),
                 args.json)


def _run_friction(args):
    print_result(friction_cost_benchmark(args.dim, args.n, args.steps, args.solver), args.json)


def _run_effects(args):
    effects = EFFECTS if args.effects is None else tuple(args.effects.split(","))
    result = effects_benchmark(args.dim, args.n, args.steps, args.solver, effects)
    if args.json:
        print(json.dumps(result))
    else:
        print_effects_table(result)


def register_bench(sub) -> None:
    for name, func, text in (("step", _run_step, "per-phase ms per step on a settled pile"),
                             ("friction", _run_friction, "the same pile with and without friction"),
                             ("effects", _run_effects, "the same pile without and with each "
                              "effect (restitution, rolling, ...), side by side")):
        p = sub.add_parser(name, help=text)
        p.add_argument("--dim", type=int, choices=[2, 3], default=3,
                       help="2: disks, 3: spheres")
        p.add_argument("--n", type=int, default=1000, help="number of bodies")
        p.add_argument("--steps", type=int, default=5, help="number of timed steps")
        p.add_argument("--solver", default="osqp", choices=list(STEP_SOLVERS),
                       help="the QP solver; none: time neighbor search and assembly only")
        p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
        if name == "effects":
            p.add_argument("--effects", default=None,
                           help=f"comma-separated subset of {','.join(EFFECTS)} (default: all)")
        if name == "step":
            p.add_argument("--settle-steps", type=int, default=3, help="untimed steps before the timed ones")
            p.add_argument("--cone-facets", type=int, default=8,
                           help="facets of the polyhedral friction cone (3D)")
            p.add_argument("--cone", choices=["polyhedral", "exact"], default="polyhedral",
                           help="exact: the circular cone of eq. (18) (dual, clarabel)")
            p.add_argument("--tolerance", type=float, default=None,
                           help="solver tolerance (default: the solver's own)")
        p.set_defaults(func=func)
    from . import bench_solvers
    bench_solvers.register_bench(sub)
