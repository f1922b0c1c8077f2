"""QP assembly alone (layout + writer), this tree against an earlier revision's kernels, side by
side in one process, printed (never asserted): issue 14's "a benchmark before and after shows
no slowdown", and a bit-for-bit comparison of the assembled arrays.

    PYTHONPATH=. python3 scripts/bench_assembly.py [--against a40de0f] [--n 1000] [--repeats 30]

--against: a revision whose granular/qp/_kernels.py and assembly.py (and effects/_kernels.py,
effects/rolling.py) are loaded from git into a temporary package; a40de0f is the commit
before "Row families" (d3bb842), with fill_csc, fill_csc_exact and fill_csc_rolling. Its 3D
rows differ from today's in the last bits: the tangent basis changed later (8e824e0); compare
with `--against main` for identity in 3D.

Scenes: settled piles of n disks / spheres (scene.settled_pile, mu = 0.5), the contacts after
three steps without a solve; rolling adds mu_r = 1 mm (effects/rolling.py). Two timings per
case, each the minimum over `repeats` calls, old and new interleaved: "pattern" (a new contact
set: layout, row indices, values, bounds) and "values" (the contact ids of the step before:
values and bounds only, the common step).
"""
from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from granular.bench.common import NoSolve  # noqa: E402
from granular.effects.rolling import RollingRows  # noqa: E402
from granular.integrate import Simulation  # noqa: E402
from granular.qp.assembly import QPAssembler, sliding_facets  # noqa: E402
from granular.scene import settled_pile  # noqa: E402

FILES = ("qp/_kernels.py", "qp/assembly.py", "effects/_kernels.py", "effects/rolling.py")


def load_revision(revision: str):
    """The row kernels and assemblers of `revision` as a package in a temporary directory
    (model and Effect come from this tree: only rotational_dof and a constructor are used)."""
    folder = Path(tempfile.mkdtemp(prefix="rows_"))
    name = "rows_" + "".join(ch for ch in revision if ch.isalnum())
    package = folder / name
    for sub in ("qp", "effects"):
        (package / sub).mkdir(parents=True)
        (package / sub / "__init__.py").write_text("")
    (package / "__init__.py").write_text("")
    (package / "model.py").write_text("from granular.model import rotational_dof  # noqa\n")
    (package / "effects" / "base.py").write_text(
        "class Effect:\n    def __init__(self, model, settings):\n        self.model = model\n")
    for path in FILES:
        text = subprocess.run(["git", "show", f"{revision}:granular/{path}"], cwd=ROOT,
                              check=True, capture_output=True, text=True).stdout
        (package / path).write_text(text)
    sys.path.insert(0, str(folder))
    module = types.SimpleNamespace()
    module.assembly = __import__(f"{name}.qp.assembly", fromlist=["x"])
    module.rolling = __import__(f"{name}.effects.rolling", fromlist=["x"])
    return module


def assembler_of(namespace, model, facets, cone, rolling_facets):
    """An assembler of the revision (the row-family API or the one before it)."""
    assembly = namespace.assembly if namespace else None
    if namespace is None:           # this tree
        rows = RollingRows(model, facets, rolling_facets) if rolling_facets else None
        return QPAssembler(model, facets, cone, None, rows=rows)
    if hasattr(namespace.rolling, "RollingRows"):
        rows = namespace.rolling.RollingRows(model, facets, rolling_facets) \
            if rolling_facets else None
        return assembly.QPAssembler(model, facets, cone, None, rows=rows)
    if rolling_facets:
        return namespace.rolling.RollingAssembler(model, facets, rolling_facets, None)
    return assembly.QPAssembler(model, facets if cone == "polyhedral" else model.dim, cone)


def scene(dim, n, rolling):
    pile = settled_pile(dim, n, friction=0.5)
    if rolling:
        pile.materials[0] = dataclasses.replace(pile.materials[0], rolling_friction=1e-3)
    model, state = pile.build()
    sim = Simulation(model, state, step_size=1e-3, solver=NoSolve())
    sim.run(3)
    return model, sim.contacts


def timed(assembler, contacts, h, momentum, wall_velocity, same_pattern, repeats):
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        assembler.assemble(contacts, h, momentum, wall_velocity, same_pattern)
        best = min(best, time.perf_counter() - t)
    return best


def arrays(qp):
    return (qp.col_ptr, qp.row_index, qp.values, qp.lower, qp.row_start, qp.q)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--against", default="a40de0f", help="the revision to compare with")
    parser.add_argument("--n", type=int, default=1000, help="bodies per pile")
    parser.add_argument("--repeats", type=int, default=30, help="calls per timing (minimum)")
    parser.add_argument("--facets", type=int, default=8, help="3D polyhedral facets")
    args = parser.parse_args(argv)
    old = load_revision(args.against)
    cases = [(2, "polyhedral", 0), (2, "exact", 0), (3, "polyhedral", 0), (3, "exact", 0),
             (2, "polyhedral", 2), (3, "polyhedral", 4)]
    print(f"assembly alone, n = {args.n}, min of {args.repeats}; old = {args.against}, "
          f"new = this tree (ms; ratio new/old)")
    print(f"{'case':>22} {'contacts':>8} {'rows':>6} {'pattern old':>11} {'new':>7} "
          f"{'ratio':>6} {'values old':>10} {'new':>7} {'ratio':>6}  identical")
    for dim, cone, rolling_facets in cases:
        model, contacts = scene(dim, args.n, rolling_facets > 0)
        facets = sliding_facets(model, args.facets) if cone == "polyhedral" else dim
        h = 1e-3
        momentum = np.linspace(-1.0, 1.0, model.mass_diagonal().shape[0])
        wall_velocity = np.zeros((model.walls.count, dim))
        wall_velocity[:, -1] = 0.1      # a moving floor: the bounds' wall terms are exercised
        new = assembler_of(None, model, facets, cone, rolling_facets)
        before = assembler_of(old, model, facets, cone, rolling_facets)
        same = all(np.array_equal(a, b) for a, b in zip(
            arrays(new.assemble(contacts, h, momentum, wall_velocity, False)),
            arrays(before.assemble(contacts, h, momentum, wall_velocity, False))))
        times = {}
        for same_pattern in (False, True):
            for label, assembler in (("old", before), ("new", new)):
                times[label, same_pattern] = np.inf
            for _ in range(3):          # interleaved rounds: the machine is shared
                for label, assembler in (("old", before), ("new", new)):
                    times[label, same_pattern] = min(
                        times[label, same_pattern],
                        timed(assembler, contacts, h, momentum, wall_velocity, same_pattern,
                              max(1, args.repeats // 3)))
        qp = new.assemble(contacts, h, momentum, wall_velocity, True)
        name = f"{dim}D {cone}" + (f" rolling x{rolling_facets}" if rolling_facets else "")
        row = [f"{name:>22} {contacts.count:8d} {qp.n_rows:6d}"]
        for same_pattern in (False, True):
            o, n = 1e3 * times["old", same_pattern], 1e3 * times["new", same_pattern]
            row.append(f"{o:{11 if not same_pattern else 10}.3f} {n:7.3f} {n / o:6.2f}")
        row.append("  yes" if same else "  no")
        print(" ".join(row))


if __name__ == "__main__":
    main()
