"""Interior point vs APGD vs Clarabel on captured steps of a dense 3D bed and on tall stacks.

The bed of issue 11: 1000 spheres of r = 2 mm and one intruder (3x) in a box ten small
diameters wide, h = 1/300 s, exact cone (eq. 18). Two states: resting (no drive) and shaken
(15 Hz, 2 mm: 0.19 m/s drive speed amplitude, Gamma 1.8), each after 0.3 s of simulation with
APGD at 1e-3. Each captured step (its QP and the warm start the stepper supplied) is solved by
every solver at every tolerance, in one run; the residual is the common relative natural map
(qp/solver.py). Stacks: 5..80 spheres on a floor, cold and warm.

    PYTHONPATH=. python3 scripts/bench_interior_point.py [--steps 3] [--cache /tmp/bed.pkl]

Prints a table; times are wall times of the solve call (median over the captured steps).
"""
from __future__ import annotations

import argparse
import pickle
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from solver_helpers import Capture  # noqa: E402

from granular import Scene, Simulation  # noqa: E402
from granular.bench.solvers import brazil_nut_3d  # noqa: E402
from granular.qp import (ClarabelSolver, DualSolver, GaussSeidelSolver,  # noqa: E402
                         InteriorPointSolver)

H = 1.0 / 300.0


def capture_bed(shaken: bool, settle_steps: int, steps: int):
    scene = brazil_nut_3d(small_count=1000, small_radius=0.002, size_ratio=3.0, width=0.04,
                          amplitude=0.002 if shaken else 0.0, frequency=15.0)
    model, state = scene.build()
    capture = Capture(DualSolver(tolerance=1e-3))
    sim = Simulation(model, state, H, solver=capture, cone="exact")
    sim.run(settle_steps)
    captured = []
    for _ in range(steps):
        sim.step()
        captured.append((capture.qp, capture.warm_x, capture.warm_impulse))
    return captured


def stack(count, r=0.05):
    scene = Scene(dim=3)
    scene.add_material("default", friction=0.5, density=1000.0)
    for i in range(count):
        scene.add_body([0.0, 0.0, r + 2 * r * i], r)
    scene.add_plane([0.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    model, state = scene.build()
    capture = Capture(ClarabelSolver(tolerance=1e-10))
    Simulation(model, state, 1e-3, solver=capture, cone="exact").run(2)
    return capture.qp, capture.warm_x, capture.warm_impulse


def solvers(tolerance):
    yield "interior_point", InteriorPointSolver(tolerance=tolerance)
    yield "dual (APGD)", DualSolver(tolerance=tolerance, max_iterations=20000)
    yield "gauss_seidel", GaussSeidelSolver(tolerance=tolerance)
    yield "clarabel", ClarabelSolver(tolerance=max(tolerance, 1e-8))


def solve_timed(solver, qp, warm_x, warm_impulse):
    start = time.perf_counter()
    result = solver.solve(qp, warm_x, warm_impulse)
    return result, time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--settle-steps", type=int, default=90)
    parser.add_argument("--cache", default="/tmp/granular_bed_steps.pkl")
    parser.add_argument("--tolerances", default="1e-2,1e-4")
    parser.add_argument("--use-steps", type=int, default=None, help="solve only the first N")
    parser.add_argument("--beds", default="resting,shaken")
    args = parser.parse_args()
    cache = Path(args.cache)
    if cache.exists():
        beds = pickle.loads(cache.read_bytes())
    else:
        beds = {name: capture_bed(name == "shaken", args.settle_steps, args.steps)
                for name in ("resting", "shaken")}
        cache.write_bytes(pickle.dumps(beds))
    tolerances = [float(t) for t in args.tolerances.split(",")]
    # compile outside the timings
    qp, wx, wi = beds["resting"][0]
    for _, solver in solvers(1e-2):
        solver.solve(qp, wx, wi)
    print(f"{'problem':<16}{'tol':>7} {'solver':<16}{'iter':>6}{'cg':>7}{'ms':>9}"
          f"{'residual':>10}  status")
    for name in args.beds.split(","):
        steps = beds[name][: args.use_steps]
        contacts = np.mean([qp.row_start.shape[0] - 1 for qp, _, _ in steps])
        label = f"{name} ({contacts:.0f}c)"
        for tolerance in tolerances:
            for solver_name, solver in solvers(tolerance):
                rows = [solve_timed(solver, *step) + (getattr(solver, "last_cg_iterations",
                                                              0),) for step in steps]
                ms = np.median([t for _, t, _ in rows]) * 1e3
                iterations = np.median([r.iterations for r, _, _ in rows])
                cg = np.median([c for _, _, c in rows])
                residual = max(r.residual for r, _, _ in rows)
                status = ",".join(sorted({str(r.status) for r, _, _ in rows}))
                print(f"{label:<16}{tolerance:>7.0e} {solver_name:<16}{iterations:>6.0f}"
                      f"{cg:>7.0f}{ms:>9.1f}{residual:>10.1e}  {status}", flush=True)
    for count in (5, 10, 20, 40, 80):
        qp, wx, wi = stack(count)
        for start, impulse in (("cold", np.zeros(qp.n_rows)), ("warm", wi)):
            for solver_name, solver in solvers(1e-6):
                result, seconds = solve_timed(solver, qp, wx, impulse)
                cg = getattr(solver, "last_cg_iterations", 0)
                print(f"{f'stack {count} {start}':<16}{1e-6:>7.0e} {solver_name:<16}"
                      f"{result.iterations:>6}{cg:>7}{seconds * 1e3:>9.1f}"
                      f"{result.residual:>10.1e}  {result.status}", flush=True)


if __name__ == "__main__":
    main()
