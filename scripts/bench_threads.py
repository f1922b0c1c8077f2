"""The dual solver's block APGD on 1 and 2 threads, per pass and per solve, on the captured
QPs of `granular bench step`'s shaken bed (printed, never asserted).

    PYTHONPATH=. python3 scripts/bench_threads.py [--n 1000] [--tile-from M] [--rounds 5]

For each captured moment (resting, shaken) the step's ContactQP with its warm start is
gathered into blocks and preconditioned as DualSolver does, then timed interleaved, round by
round: each pass (A^T gamma scatter, A x gather, the power-iteration estimate, the block
gather) in the serial kernels and in the parallel ones on 1 and 2 threads; and whole solves
(DualSolver at --tolerance from the warm start; one thread: the serial kernels, two: the
parallel ones), with their iterations and how far the 2-thread answer is from the 1-thread
one. The load average and the machine's idle CPU share over each round are printed, since
a 2-thread time means something only while the second core is idle; the best round is the
least disturbed. ns per contact per iteration are set against the bytes an iteration must
move (`ITERATION_BYTES`) at the bandwidth one core measures (bench.step.memory_bandwidth),
from memory (a 64 MB copy) and from cache (a copy the size of the solve's arrays: the
1000-sphere bed's ~3 MB stay in this machine's caches).
"""
from __future__ import annotations

import argparse
import os
import time

import numba
import numpy as np

from granular.bench.step import capture_shaken_bed, memory_bandwidth
from granular.qp import _dual_block_kernels as bk
from granular.qp.blocks import ContactBlocks
from granular.qp.dual_solver import DualSolver, with_body_form

# Bytes per contact and APGD iteration the block form must move at least (3D, 3 rows, 12
# columns, the body form): the block (36 doubles, 288 B) and its two bodies' first columns
# (2 int64, 16 B) read in both operator passes (608 B); the row vectors (3 doubles each) read
# or written by the iteration's vector passes: A x - l (lower read, g written: 48 B), the
# projected step (y, g_y, mu read, candidate written: 80 B), the curvature test (candidate,
# y, g_c, g_y, gamma: 120 B), the residual (candidate, g_c, scale, inverse: 96 B), the
# momentum update (candidate, gamma, g_c, g read; y, gamma, g_y, g written: 192 B); the body
# velocities (x, 12 per contact, on the bed ~1.4 body dofs per contact row triple) stay in
# cache and are not counted.
ITERATION_BYTES = 608 + 48 + 80 + 120 + 96 + 192


def cpu_idle():
    """(idle, total) jiffies of all CPUs so far (/proc/stat), for the idle share of a span."""
    with open("/proc/stat") as f:
        fields = [int(v) for v in f.readline().split()[1:]]
    return fields[3] + fields[4], sum(fields)


def idle_cores(since):
    idle, total = cpu_idle()
    return os.cpu_count() * (idle - since[0]) / max(total - since[1], 1)


def best_seconds(function, repeats):
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - start)
    return best


def prepared(qp, warm_impulse):
    """The blocks, scaled and in the body form as DualSolver's preconditioned form, and a
    gamma to apply them to."""
    blocks = ContactBlocks()
    mu = np.ascontiguousarray(qp.mu[: qp.row_start.shape[0] - 1], dtype=float)
    b = blocks.gather(qp, True, mu)
    scale = np.empty(qp.n_rows)
    inverse = np.empty(qp.n_rows)
    lower = np.empty(qp.n_rows)
    mu_scaled = np.empty(mu.shape[0])
    bk.cone_scaling(b["w"], b["w_start"], qp.row_start, mu, scale, mu_scaled)
    bk.scale_rows(b["block"], b["block_start"], qp.row_start, scale, qp.lower, lower, inverse)
    ops = with_body_form((3, b["block"], b["cols"], b["block_start"], b["col_start"],
                          qp.row_start, *bk.NO_BODIES), blocks)
    gamma = np.array(warm_impulse, dtype=float) / scale
    return blocks, mu, ops, gamma, lower


def pass_times(qp, warm_impulse, repeats):
    """Best seconds of each pass: {pass: {variant: s}} for serial, parallel x1, parallel x2."""
    blocks, mu, ops, gamma, lower = prepared(qp, warm_impulse)
    x = np.empty(qp.n_vars)
    g = np.empty(qp.n_rows)
    work = (np.empty(qp.n_rows), np.empty(qp.n_rows), np.empty(qp.n_vars))
    out = {}
    serial, parallel = bk.kernels(ops, 1), bk.kernels(ops, 2)
    for label, kernels, threads in (("serial", serial, 1), ("parallel x1", parallel, 1),
                                    ("parallel x2", parallel, 2)):
        numba.set_num_threads(threads)
        chunks = threads if kernels is parallel else 1
        partial = np.empty((chunks, qp.n_vars))
        times = {
            "A^T gamma - q": best_seconds(lambda: kernels.transpose_times_minus(
                *ops, gamma, qp.q, x, partial), repeats),
            "A x - l": best_seconds(lambda: kernels.times_minus(*ops, x, lower, g, partial),
                                    repeats),
            "power estimate (8)": best_seconds(lambda: kernels.power_lipschitz(
                *ops, 8, *work, partial), max(1, repeats // 10)),
        }
        for name, seconds in times.items():
            out.setdefault(name, {})[label] = seconds
    numba.set_num_threads(1)
    out["block gather (serial)"] = {"serial": best_seconds(
        lambda: blocks.gather(qp, True, mu), max(1, repeats // 10))}
    return out


def solve(qp, warm_x, warm_impulse, threads, tolerance):
    solver = DualSolver(tolerance=tolerance, threads=threads)
    solver.solve(qp, warm_x, warm_impulse)          # the Lipschitz estimate a stepper carries
    start = time.perf_counter()
    result = solver.solve(qp, warm_x, warm_impulse)
    return time.perf_counter() - start, result


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--tile-from", type=int, default=None)
    parser.add_argument("--tolerance", type=float, default=1e-3)
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds")
    parser.add_argument("--repeats", type=int, default=200, help="pass calls per round")
    parser.add_argument("--cache-dir", default="runs/bench_cache")
    args = parser.parse_args()
    numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
    captures = capture_shaken_bed(args.n, cache_dir=args.cache_dir, tile_from=args.tile_from)
    problems = {phase: c.problem() for phase, c in captures.items()}
    for qp, warm_x, warm_impulse in problems.values():      # compile every variant
        pass_times(qp, warm_impulse, 1)
        for threads in (1, 2):
            solve(qp, warm_x, warm_impulse, threads, args.tolerance)
    qp = problems["shaken"][0]
    working_mb = max(1, round((qp.row_start.shape[0] - 1) * ITERATION_BYTES / 2**20))
    bandwidth = memory_bandwidth()
    cached = memory_bandwidth(working_mb, repeats=50)
    floor_ns = 1e9 * ITERATION_BYTES / bandwidth
    cache_floor_ns = 1e9 * ITERATION_BYTES / cached
    print(f"{args.n} spheres, tolerance {args.tolerance:g}; one core's bandwidth "
          f"{bandwidth / 1e9:.1f} GB/s from memory, {cached / 1e9:.1f} GB/s from cache "
          f"({working_mb} MB): floor {ITERATION_BYTES} B = {floor_ns:.0f} / "
          f"{cache_floor_ns:.0f} ns per contact per iteration; numba threading layer "
          f"{numba.threading_layer()}")
    for phase, (qp, warm_x, warm_impulse) in problems.items():
        contacts = qp.row_start.shape[0] - 1
        passes, solves = {}, {}
        for r in range(args.rounds):
            since, load = cpu_idle(), os.getloadavg()[0]
            for name, row in pass_times(qp, warm_impulse, args.repeats).items():
                for label, seconds in row.items():
                    passes.setdefault(name, {}).setdefault(label, []).append(seconds)
            answers = {}
            for threads in (1, 2):
                seconds, result = solve(qp, warm_x, warm_impulse, threads, args.tolerance)
                solves.setdefault(threads, []).append(seconds)
                answers[threads] = result
            a, b = answers[1], answers[2]
            v_scale = max(np.abs(a.x).max(), 1e-300)
            print(f"{phase} round {r + 1}: load {load:.1f}, idle cores {idle_cores(since):.2f};"
                  f" iterations {a.iterations} / {b.iterations}, residual {a.residual:.2e} / "
                  f"{b.residual:.2e}, |x2 - x1| / |x1| {np.abs(b.x - a.x).max() / v_scale:.1e}")
        print(f"\n{phase}: {contacts} contacts (median over rounds of each round's best; "
              "speedup = serial / variant)")
        print(f"{'pass':<22} {'serial us':>10} {'par x1 us':>10} {'par x2 us':>10} "
              f"{'x1 speedup':>10} {'x2 speedup':>10} {'ns/contact x1, x2':>18}")
        for name, row in passes.items():
            med = {k: 1e6 * float(np.median(v)) for k, v in row.items()}
            s = med["serial"]
            if len(med) == 1:
                print(f"{name:<22} {s:>10.1f}")
                continue
            p1, p2 = med["parallel x1"], med["parallel x2"]
            print(f"{name:<22} {s:>10.1f} {p1:>10.1f} {p2:>10.1f} {s / p1:>10.2f} "
                  f"{s / p2:>10.2f} {1e3 * s / contacts:>8.1f} {1e3 * p2 / contacts:>8.1f}")
        it = answers[1].iterations, answers[2].iterations
        for how, pick in (("best round", np.min), ("median", np.median)):
            t1, t2 = (1e3 * float(pick(solves[k])) for k in (1, 2))
            print(f"solve to {args.tolerance:g} ({how}): 1 thread (serial) {t1:.1f} ms, "
                  f"{it[0]} iterations, {1e6 * t1 / max(contacts * it[0], 1):.0f} ns/contact/"
                  f"iteration; 2 threads {t2:.1f} ms, {it[1]} iterations, "
                  f"{1e6 * t2 / max(contacts * it[1], 1):.0f} ns; speedup {t1 / t2:.2f}; floor "
                  f"{floor_ns:.0f} (memory) / {cache_floor_ns:.0f} (cache) ns")
        print()


if __name__ == "__main__":
    main()
