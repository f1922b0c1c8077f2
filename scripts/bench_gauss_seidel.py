"""Issue 11's shaken bed: per-step solve time, sweeps/iterations and velocity error of the
contact solvers side by side on QPs captured from one run (printed, never asserted).

    PYTHONPATH=. python3 scripts/bench_gauss_seidel.py [--n 1000] [--cache DIR]

The bed: n spheres of r = 2 mm (1.9-2 mm) and one intruder of r = 6 mm in a box ten small
diameters wide, h = 1/300 s, exact cone, settled for 0.5 s, then shaken vertically (Gamma 2,
5 Hz), run with Gauss-Seidel at tolerance 1e-2 (at most 300 sweeps). Two steps are
captured (resting t = 0.45 s, shaken t = 0.70 s) with the warm start the stepper gave; every
solver then solves the same two QPs from that warm start.
"""
from __future__ import annotations

import argparse
import copy
import pickle
import time
from pathlib import Path

import numpy as np

from granular.config.loader import load_config
from granular.driver import make_simulation
from granular.scene.from_config import build_scene


def bed_config(n: int = 1000) -> dict:
    side = 20 * 0.002
    return load_config({
        "dim": 3,
        "materials": [{"name": "default", "friction": 0.5, "density": 2500.0}],
        "bodies": [{"kind": "single", "position": [side / 2, side / 2, 0.006],
                    "radius": 0.006},
                   {"kind": "lattice", "count": n,
                    "size": {"distribution": "uniform", "min": 0.0019, "max": 0.002}}],
        "container": {"kind": "box", "lower": [0.0, 0.0, 0.0], "upper": [side, side, 0.3],
                      "open_top": True},
        "drive": {"kind": "sinusoidal", "direction": "vertical", "gamma": 2.0,
                  "frequency": 5.0},
        "settle": {"duration": 0.5},
        "run": {"step_size": 1.0 / 300.0, "duration": 1.0, "cone": "exact",
                "solver": {"name": "gauss_seidel", "tolerance": 1e-2,
                           "max_iterations": 300, "fallback": "none"}},
        "output": {"frame_interval": 0.1},
    }, name="shaken_bed")


class _Capture:
    def __init__(self, inner, steps):
        self.inner, self.steps, self.name, self.cones = inner, set(steps), inner.name, inner.cones
        self.count = 0
        self.captured = {}

    def reset(self):
        self.inner.reset()

    def solve(self, qp, warm_x, warm_impulse):
        if self.count in self.steps:
            self.captured[self.count] = (copy.deepcopy(qp), warm_x.copy(), warm_impulse.copy())
        self.count += 1
        return self.inner.solve(qp, warm_x, warm_impulse)


def capture(n: int, cache: Path | None, progress: bool = False):
    path = cache / f"shaken_bed_{n}.pkl" if cache else None
    if path is not None and path.exists():
        return pickle.loads(path.read_bytes())
    config = bed_config(n)
    model, state = build_scene(config).build()
    sim = make_simulation(config, model, state)
    h = config["run"]["step_size"]
    steps = {"resting": round(0.45 / h), "shaken": round(0.70 / h)}
    sim.solver = _Capture(sim.solver, steps.values())
    for k in range(max(steps.values()) + 1):
        stats = sim.step()
        if progress:
            print(f"step {k}: {stats.contacts} contacts, {stats.iterations} iterations, "
                  f"{stats.seconds_solve:.2f} s", flush=True)
    out = {name: sim.solver.captured[k] for name, k in steps.items()}
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(pickle.dumps(out))
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--cache", type=Path, default=None,
                        help="keep the captured QPs here (reused when present)")
    parser.add_argument("--progress", action="store_true", help="print each captured step")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    captured = capture(args.n, args.cache, args.progress)
    print(f"captured in {time.perf_counter() - start:.1f} s")
    from granular.qp import ClarabelSolver, contact_residuals, solver_by_name
    from granular.qp._dual_kernels import transpose_times_minus
    config = bed_config(args.n)
    model, state = build_scene(config).build()
    sqrt_mass = make_simulation(config, model, state).sqrt_mass
    contenders = [("dual", 1e-4, None), ("dual", 1e-2, None), ("gauss_seidel", 1e-2, None),
                  ("gauss_seidel", 1e-3, 300)]
    for name, (qp, wx, wi) in captured.items():
        contacts = qp.row_start.shape[0] - 1
        x = np.empty(qp.n_vars)
        transpose_times_minus(qp.col_ptr, qp.row_index, qp.values, wi, qp.q, x)
        cold = contact_residuals(qp, -qp.q, np.zeros(qp.n_rows))["relative"]
        warm = contact_residuals(qp, x, wi)["relative"]
        reference = ClarabelSolver(tolerance=1e-9).solve(qp, wx, wi)
        linear = (reference.x / sqrt_mass).reshape(-1, 6)[:, :3]   # body velocities, m/s
        print(f"{name}: {contacts} contacts, {qp.n_rows} rows; residual at the stepper's warm "
              f"start {warm:.3g}, at zero {cold:.3g}; Clarabel reference {reference.status}")
        for solver_name, tolerance, cap in contenders:
            solver = solver_by_name(solver_name, tolerance, cap)
            solver.solve(qp, wx, wi)                       # compile, fill buffers
            start = time.perf_counter()
            result = solver.solve(qp, wx, wi)
            seconds = time.perf_counter() - start
            error = np.abs((result.x / sqrt_mass).reshape(-1, 6)[:, :3] - linear).max()
            print(f"  {solver_name:13s} tol {tolerance:.0e}: {1e3 * seconds:8.1f} ms, "
                  f"{result.iterations:5d} iterations, {1e9 * seconds / (contacts * max(result.iterations, 1)):6.0f} "
                  f"ns/contact/iteration, residual {result.residual:.2e}, "
                  f"largest body velocity error {1e3 * error:.3f} mm/s, {result.status}",
                  flush=True)


if __name__ == "__main__":
    main()
