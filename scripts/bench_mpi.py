"""Strong and weak scaling of one run over MPI ranks (granular/parallel), printed, never
asserted; the one-rank stepper (integrate/stepper.py, dual solver) on the same scene is the
baseline of the same launch. Run it under mpiexec, e.g.

    PYTHONPATH=. mpiexec -n 1 python3 scripts/bench_mpi.py --n 2000 --dim 3
    PYTHONPATH=. mpiexec -n 2 python3 scripts/bench_mpi.py --n 2000 --dim 3   # strong
    PYTHONPATH=. mpiexec -n 2 python3 scripts/bench_mpi.py --n 4000 --dim 3   # weak

The scene is scene.settled_pile (a dense pile in a box, every lattice neighbour in contact),
settled for --settle steps on one rank, then --steps timed steps of h = 2 ms at tolerance 1e-4.
Per step: the slowest rank's seconds per phase, APGD iterations, seconds per iteration, the
values and messages of one halo exchange, the allreduces per iteration, bodies and ghosts
per rank.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from mpi4py import MPI

from granular.integrate import Simulation, StepSettings
from granular.parallel.stepper import DistributedSimulation
from granular.qp import DualSolver
from granular.qp.dual_solver import DualSettings
from granular.scene.generators import settled_pile


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--n", type=int, default=2000)
    parser.add_argument("--dim", type=int, default=3)
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--settle", type=int, default=20)
    parser.add_argument("--tolerance", type=float, default=1e-4)
    args = parser.parse_args()
    comm = MPI.COMM_WORLD
    h = 2e-3
    model, state = settled_pile(args.dim, args.n).build()
    dual = DualSettings(tolerance=args.tolerance)
    settle = Simulation(model, state, step_size=h, solver=DualSolver(dual))
    settle.run(args.settle)       # every rank alike: the same settled state
    baseline = None
    if comm.rank == 0 and comm.size == 1:
        reference = Simulation(model, state.copy(), step_size=h, solver=DualSolver(dual))
        reference.run(1)
        started = time.perf_counter()
        reference.run(args.steps)
        seconds = (time.perf_counter() - started) / args.steps
        iterations = np.mean([s.iterations for s in reference.history[1:]])
        baseline = (seconds, iterations)
    sim = DistributedSimulation(comm, model, state, StepSettings(step_size=h), dual)
    sim.step()                    # compiles and warms the buffers
    comm.Barrier()
    started = time.perf_counter()
    allreduces, exchanges = sim.solver.allreduces, sim.solver.exchanges
    sim.run(args.steps)
    comm.Barrier()
    seconds = (time.perf_counter() - started) / args.steps
    history = sim.history[1:]
    iterations = float(np.mean([s.iterations for s in history]))
    solve = comm.allreduce(np.mean([s.seconds_solve for s in history]), op=MPI.MAX)
    search = comm.allreduce(np.mean([s.seconds_neighbor + s.seconds_assembly
                                     for s in history]), op=MPI.MAX)
    per_iteration_allreduces = (sim.solver.allreduces - allreduces) / max(
        1.0, iterations * args.steps)
    per_iteration_exchanges = (sim.solver.exchanges - exchanges) / max(
        1.0, iterations * args.steps)
    latency = _latencies(comm, 200)
    if comm.rank == 0:
        counts = sim.rank_counts[-1]
        print(f"{args.dim}D pile, {args.n} bodies, {comm.size} ranks "
              f"(grid {'x'.join(map(str, sim.decomposition.grid))}): {seconds * 1e3:.1f} ms "
              f"per step (solve {solve * 1e3:.1f}, search + assembly {search * 1e3:.1f}), "
              f"{iterations:.0f} iterations, {solve / max(iterations, 1) * 1e6:.0f} us per "
              f"iteration, {per_iteration_exchanges:.2f} exchanges and "
              f"{per_iteration_allreduces:.2f} allreduces per iteration; bodies per rank "
              f"{counts['bodies']}, ghosts {counts['ghosts']}, contacts {counts['contacts']}")
        if latency is not None:
            print(f"  on this machine: an allreduce of 3 numbers takes {latency[0] * 1e6:.0f} us, "
                  f"a ping-pong of one body's 6 values {latency[1] * 1e6:.0f} us (round trip)")
        if baseline is not None:
            print(f"  one-rank stepper, same launch: {baseline[0] * 1e3:.1f} ms per step, "
                  f"{baseline[1]:.0f} iterations; distributed / one-rank = "
                  f"{seconds / baseline[0]:.2f}")


def _latencies(comm, repeats: int):
    """Seconds per allreduce of 3 doubles and per ping-pong (ranks 0 and 1), or None on one
    rank: the latency the model of docs/parallel.md is checked with."""
    if comm.size == 1:
        return None
    buffer = np.zeros(3)
    comm.Barrier()
    started = time.perf_counter()
    for _ in range(repeats):
        comm.Allreduce(MPI.IN_PLACE, buffer, op=MPI.SUM)
    allreduce = (time.perf_counter() - started) / repeats
    message = np.zeros(6)
    comm.Barrier()
    started = time.perf_counter()
    for _ in range(repeats):
        if comm.rank == 0:
            comm.Send(message, dest=1)
            comm.Recv(message, source=1)
        elif comm.rank == 1:
            comm.Recv(message, source=0)
            comm.Send(message, dest=0)
    ping = (time.perf_counter() - started) / repeats
    return comm.allreduce(allreduce, op=MPI.MAX), comm.allreduce(ping, op=MPI.MAX)


if __name__ == "__main__":
    main()
