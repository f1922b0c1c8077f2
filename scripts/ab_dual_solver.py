"""Two source trees' dual solvers, alternated on the same recorded QPs in one process
(printed, never asserted): a change to the solver measured against its baseline without
the machine's drift, which moves separate runs by 10-20 % within minutes on shared cores.

    python3 scripts/ab_dual_solver.py BASE_TREE NEW_TREE [--n 1000] [--tile-from M]
        [--phase shaken] [--steps 20] [--rounds 5] [--tolerance 3e-3] [--new KEY=VALUE ...]

e.g. `git worktree add /tmp/base HEAD` and `python3 scripts/ab_dual_solver.py /tmp/base .`
for the working tree against its last commit. The steps after `granular bench step`'s
captured moment (`--phase`) are taken with BASE_TREE's code and the QP of each is kept with
its warm start (`--steps 20`: one shake of the shaken bed); then, round by round, each
tree's DualSolver (both at --tolerance, each carrying its own Lipschitz estimate from QP to
QP, as the stepper's does) solves them all, the two alternating QP by QP and in which goes
first. Printed: each tree's solve time over the steps (the best round), the median over the
QPs of the per-QP ratio NEW / BASE (its range over the rounds' medians), both trees'
iterations, and whether their impulses agree to the bit. A tree against itself reads
0.99-1.00: a ratio within ~1 % of 1 is no change. `--new friction_tolerance=9e-3` (any
DualSettings field, repeatable) sets NEW_TREE's solver apart: a setting measured against
the code without it, in the same way.
"""
from __future__ import annotations

import argparse
import copy
import importlib
import sys
import time
from pathlib import Path

import numpy as np


def load_tree(tree: Path, module: str):
    """`module` imported from the granular package in `tree`, apart from any other tree's:
    the granular modules already imported are dropped from sys.modules first (the returned
    module keeps its own references to them)."""
    for name in [n for n in sys.modules if n == "granular" or n.startswith("granular.")]:
        del sys.modules[name]
    sys.path.insert(0, str(tree))
    try:
        loaded = importlib.import_module(module)
    finally:
        sys.path.remove(str(tree))
    if not Path(loaded.__file__).resolve().is_relative_to(tree.resolve()):
        raise SystemExit(f"{module} came from {loaded.__file__}, not from {tree}: an "
                         "installed granular shadows the tree (run from outside both trees)")
    return loaded


def record_steps(bench, args):
    """(qp, warm_x, warm_impulse) of the --steps steps after the captured moment, solved by
    BASE's `auto`; each QP deep-copied (the assembler rewrites its buffers every step)."""
    captures = bench.capture_shaken_bed(args.n, "dual", 1e-3, tile_from=args.tile_from)
    simulation = captures[args.phase].simulation("auto")
    solve = simulation.solver.solve
    recorded = []

    def recording(qp, warm_x, warm_impulse):
        recorded.append((copy.deepcopy(qp), warm_x.copy(), warm_impulse.copy()))
        return solve(qp, warm_x, warm_impulse)

    simulation.solver.solve = recording
    simulation.run(args.steps)
    return recorded


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("base", type=Path)
    parser.add_argument("new", type=Path)
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--tile-from", type=int, default=None)
    parser.add_argument("--phase", default="shaken")
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--tolerance", type=float, default=3e-3)
    parser.add_argument("--new", action="append", default=[], metavar="KEY=VALUE",
                        dest="new_settings",
                        help="a DualSettings field of NEW_TREE's solver (a number)")
    args = parser.parse_args(argv)
    settings_new = {}
    for item in args.new_settings:
        key, _, value = item.partition("=")
        settings_new[key] = int(value) if value.isdigit() else float(value)
    base = load_tree(args.base, "granular.qp.dual_solver")
    bench = load_tree(args.base, "granular.bench.step")
    # recorded before NEW_TREE is imported: the stepper imports some modules as it runs,
    # which would otherwise come from NEW_TREE and make the recorded steps its own
    problems = record_steps(bench, args)
    new = load_tree(args.new, "granular.qp.dual_solver")
    solvers = [base.DualSolver(base.DualSettings(tolerance=args.tolerance)),
               new.DualSolver(new.DualSettings(tolerance=args.tolerance, **settings_new))]
    for solver in solvers:                      # compile or load both trees' kernels
        solver.solve(*problems[0])
    seconds = np.zeros((args.rounds, len(problems), 2))
    iterations = np.zeros(2, int)
    same = True
    for r in range(args.rounds):
        for k, problem in enumerate(problems):
            answers = [None, None]
            # who goes first alternates: the second solve of a QP finds it in cache (~1 %)
            for t in ((0, 1) if (r + k) % 2 == 0 else (1, 0)):
                start = time.perf_counter()
                answers[t] = solvers[t].solve(*problem)
                seconds[r, k, t] = time.perf_counter() - start
                if r == 0:
                    iterations[t] += answers[t].iterations
            same = same and np.array_equal(answers[0].impulse, answers[1].impulse)
    ratio = np.median(seconds[:, :, 1] / seconds[:, :, 0], axis=1)     # per round
    best = seconds.sum(axis=1).min(axis=0)
    contacts = np.mean([p[0].row_start.shape[0] - 1 for p in problems])
    print(f"{len(problems)} QPs ({args.n} spheres, {args.phase}, ~{contacts:.0f} contacts), "
          f"tolerance {args.tolerance:g}, {args.rounds} rounds"
          + "".join(f"; new {k} = {v:g}" for k, v in settings_new.items()))
    for label, t in (("base", 0), ("new", 1)):
        print(f"  {label:4s} {1e3 * best[t] / len(problems):9.2f} ms a solve (best round), "
              f"{iterations[t]} iterations")
    total = seconds[:, :, 1].sum(axis=1) / seconds[:, :, 0].sum(axis=1)
    print(f"  new / base per QP: median {np.median(ratio):.3f} (rounds {ratio.min():.3f}-"
          f"{ratio.max():.3f}); over all the QPs {np.median(total):.3f}; impulses identical: "
          f"{same}")


if __name__ == "__main__":
    main()
