"""Run under mpiexec by tests/test_mpi_domain.py: the drifting pile of tests/scenes.py in 2D
and 3D over the ranks; rank 0 saves what the test compares with the one-rank run."""
import sys

import numpy as np

from granular.integrate.settings import StepSettings
from granular.parallel.stepper import DistributedSimulation
from granular.qp.dual_solver import DualSettings
from scenes import drifting_pile, jammed_column

STEPS, STEP_SIZE, TOLERANCE = 12, 2e-3, 1e-9
# 'fallback': a dual solve this short misses the tolerance, so every step with contacts is
# solved again by the fallback solver (Clarabel), on rank 0 over the gathered rows
FALLBACK_ITERATIONS, FALLBACK_STEPS = 2, 4


def main(out: str, mode: str) -> None:
    """mode 'square': a 2 x 2 grid (bodies cross a corner's diagonal neighbour's halo);
    'auto': the grid choose_grid picks (a row of boxes along the pile); 'rebalance': that
    grid with a load check every 3 steps that moves the cuts past 5 % imbalance (the drift
    crowds the last box); 'fallback': 2D only, the chosen grid, a dual solve of
    FALLBACK_ITERATIONS iterations and the Clarabel fallback, FALLBACK_STEPS steps."""
    from mpi4py import MPI     # here, so that the test module can import the constants without it
    square = mode == "square"
    comm = MPI.COMM_WORLD
    saved = {}
    fallback = mode == "fallback"
    for dim in (2,) if fallback else (2, 3):
        model, state = drifting_pile(dim)
        grid = ((2, 2) if dim == 2 else (2, 2, 1)) if square else None
        settings = StepSettings(step_size=STEP_SIZE, fallback_solver="auto" if fallback
                                else None)
        dual = DualSettings(tolerance=TOLERANCE, max_iterations=FALLBACK_ITERATIONS,
                            retry_factor=1) if fallback else \
            DualSettings(tolerance=TOLERANCE, max_iterations=20000)
        sim = DistributedSimulation(comm, model, state, settings, dual, grid=grid,
                                    rebalance_every=3 if mode == "rebalance" else 0,
                                    rebalance_threshold=1.05)
        sim.run((FALLBACK_STEPS if fallback else STEPS) - 1)
        before = comm.bcast(sim.gather_state(), root=0)
        decomposition = sim.decomposition        # the step may rebalance after its solve
        sim.step()
        after = sim.gather_state()
        # the ghosts each rank held in the last step, and those it should have held: every
        # other rank's body within the halo's reach of its box at the start of that step
        owner = decomposition.rank_of(before.position)
        near = decomposition.distance_to_box(comm.rank, before.position) <= sim.last_reach
        expected = np.flatnonzero(near & (owner != comm.rank))
        ghosts_right = bool(np.array_equal(np.sort(sim.ghost_ids), expected))
        keys = comm.gather(sim.contact_keys, root=0)
        ghost_checks = comm.gather(ghosts_right, root=0)
        migrated = comm.reduce(sim.migrated, root=0)
        saved[f"{dim}d_rebalances"] = sim.rebalances
        saved[f"{dim}d_fallbacks"] = sim.fallbacks
        saved[f"{dim}d_status"] = [s.status for s in sim.history]
        if comm.rank == 0:
            saved.update({f"{dim}d_position": after.position, f"{dim}d_velocity": after.velocity,
                          f"{dim}d_contacts": [s.contacts for s in sim.history],
                          f"{dim}d_keys": np.concatenate(keys),
                          f"{dim}d_ghosts_right": ghost_checks, f"{dim}d_migrated": migrated,
                          f"{dim}d_grid": decomposition.grid,
                          f"{dim}d_solved": [s.solved for s in sim.history]})
    if comm.rank == 0:
        np.savez(out, **saved)


def wedge(out: str) -> None:
    """The 2D jammed column (tests/scenes.py) overlapping by 2e-3 of a radius, over the ranks
    with the Clarabel fallback: its first step's rows are infeasible, so it is solved again
    without the overlap's recovery; rank 0 saves the step's status and the positions."""
    from mpi4py import MPI
    comm = MPI.COMM_WORLD
    model, state = jammed_column(2, 2e-3)
    sim = DistributedSimulation(comm, model, state,
                                StepSettings(step_size=0.01, fallback_solver="auto"),
                                DualSettings(tolerance=1e-5, max_iterations=500, retry_factor=1))
    before = sim.gather_state()        # rank 0's; None on the others
    stats = sim.step()
    after = sim.gather_state()
    if comm.rank == 0:
        np.savez(out, before=before.position, after=after.position, status=stats.status,
                 solved=stats.solved, dropped=sim.recoveries_dropped)


if __name__ == "__main__":
    if sys.argv[2] == "wedge":
        wedge(sys.argv[1])
    else:
        main(sys.argv[1], sys.argv[2])
