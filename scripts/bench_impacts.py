"""Issue 12's impact measurements, printed (never asserted): the oblique-impact table of both
friction models against rigid-body theory, the arrival-phase scan, and what the Coulomb
fixed point and the Poisson stages cost per step on a dense bed, side by side in one run.

    PYTHONPATH=. python3 scripts/bench_impacts.py [--side 6] [--layers 6] [--steps 60]

The scenes are those of tests/test_impacts.py: a disk/sphere (R = 5 cm, no gravity) hitting
a floor at 1 m/s with tangential speed tan(theta), e = 0.5, mu = 0.3, h = 1 ms, exact cone,
dual solver at tolerance 1e-10; the bed is side x side x layers touching spheres (r = 2 mm)
falling 2 cm into a closed box 0.2 r wider than the lattice, e = 0.5, mu = 0.5, h = 1/300 s,
exact cone, dual solver.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import test_impacts as scenes  # noqa: E402  (the tests' scene builders)

from granular.integrate import Simulation  # noqa: E402
from granular.qp import DualSolver  # noqa: E402


def oblique_table(e=0.5, mu=0.3):
    print(f"oblique impact, e = {e}, mu = {mu}: after / rigid-body Coulomb theory "
          f"(normal rebound, tangential velocity, R w)")
    print(f"{'dim':>3} {'tan/threshold':>13} {'model':>8} {'v_n':>8} {'v_t':>8} {'R w':>8}"
          f" {'theory v_n, v_t, R w':>24}")
    for dim in (2, 3):
        for fraction in (0.5, 0.9, 1.0, 2.0, 4.0):
            tangential = fraction * scenes.slide_threshold(dim, mu, e)
            theory = scenes.coulomb_theory(dim, e, mu, tangential)
            for model in ("ccp", "coulomb"):
                vn, vt, spin, _ = scenes.oblique_impact(dim, e, mu, tangential,
                                                        friction_model=model)
                print(f"{dim:>3} {fraction:>13.2f} {model:>8} {vn:>8.4f} {vt:>8.4f} {spin:>8.4f}"
                      f"   {theory[0]:.4f}, {theory[1]:.4f}, {theory[2]:.4f}")


def phase_scan(e=0.5, mu=0.3, h=1e-3):
    print("\narrival-phase scan (40 starting gaps over one step of travel): rebound / e a")
    for dim in (2, 3):
        for model, fraction in (("ccp", 0.5), ("ccp", 2.0), ("coulomb", 0.5),
                                ("coulomb", 0.9), ("coulomb", 2.0)):
            tangential = fraction * scenes.slide_threshold(dim, mu, e)
            window = mu * tangential if model == "ccp" else 0.0
            ratios = [scenes.oblique_impact(dim, e, mu, tangential, 1.0,
                                            (2.0 + p) * h * (1.0 + window), h=h,
                                            friction_model=model)[0] / e
                      for p in np.linspace(0.0, 1.0, 40, endpoint=False)]
            print(f"  {dim}D {model:>7} tan = {fraction:.1f} threshold: min {min(ratios):.4f} "
                  f"max {max(ratios):.4f}")


def bed_cost(side, layers, steps):
    print(f"\ndense bed, {side * side * layers} spheres, {steps} steps of 1/300 s "
          f"(shared machine: read the ratios)")
    rows = {}
    for label, e, model in (("e = 0, ccp", 0.0, "ccp"), ("e = 0.5, ccp", 0.5, "ccp"),
                            ("e = 0, coulomb", 0.0, "coulomb"),
                            ("e = 0.5, coulomb", 0.5, "coulomb")):
        model_, state, box = scenes.falling_lattice(side, layers, e=e)
        sim = Simulation(model_, state, 1 / 300, solver=DualSolver(), cone="exact",
                         domain=box, friction_model=model)
        start = time.perf_counter()
        unsolved = 0
        for _ in range(steps):
            unsolved += not sim.step().solved
        seconds = time.perf_counter() - start
        restitution = sim.effects.get("restitution")
        corrections = restitution.corrections if restitution else 0
        solves = getattr(sim.solver, "solves", steps + corrections)
        rows[label] = (1e3 * seconds / steps, np.mean([s.iterations for s in sim.history]),
                       solves / steps, corrections,
                       unsolved, getattr(sim.solver, "unconverged", 0))
    base = rows["e = 0, ccp"][0]
    print(f"  {'run':<18} {'ms/step':>8} {'ratio':>6} {'iterations':>10} {'solves':>9}"
          f" {'corrections':>11} {'unsolved':>8} {'fp kept ccp':>11}")
    for label, (ms, iterations, solves, corrections, unsolved, kept) in rows.items():
        print(f"  {label:<18} {ms:>8.1f} {ms / base:>6.2f} {iterations:>10.0f} {solves:>9.2f}"
              f" {corrections:>11} {unsolved:>8} {kept:>11}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--side", type=int, default=6)
    parser.add_argument("--layers", type=int, default=6)
    parser.add_argument("--steps", type=int, default=60)
    args = parser.parse_args(argv)
    oblique_table()
    phase_scan()
    bed_cost(args.side, args.layers, args.steps)


if __name__ == "__main__":
    main()
