"""`mpiexec -n P granular run CONFIG` and `mpiexec -n P granular resume DIR`: one simulation
over P ranks (parallel/stepper.py) into the one-rank run directory (docs/design.md,
"Contracts").

Each rank writes its own bodies of a frame to vtk/ (parallel/vtk_parts.py: a .vtu per rank
joined by a .pvtu listed in frames.pvd). Rank 0 holds the rest of the directory: it gathers
the state at each frame and writes trajectory.h5 and checkpoint.npz in the one-rank formats
(so `granular plot` and `granular resume` read them as they read any run, and a checkpoint
resumes on any rank count), and log.jsonl, whose lines add `ranks`: the bodies, ghosts and
contacts of every rank that step and their imbalance (max / mean bodies).
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from ..config import ConfigError
from .domain import validate_grid

# the world size an MPI launcher gives each process it starts (as parallel/sweep.py reads it)
_LAUNCHER_SIZE = ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_SIZE", "SLURM_NTASKS")


def world():
    """MPI.COMM_WORLD when this process is one of several MPI ranks, else None."""
    launched = next((int(os.environ[k]) for k in _LAUNCHER_SIZE
                     if os.environ.get(k, "").isdigit()), 1)
    if launched <= 1:
        return None
    try:
        from mpi4py import MPI
    except ImportError:
        raise ConfigError(f"started as {launched} MPI processes, but mpi4py is not "
                          f"installed: pip install \"granular[mpi]\" (or run without "
                          f"mpiexec)") from None
    comm = MPI.COMM_WORLD
    return comm if comm.Get_size() > 1 else None


def dual_settings(config: dict, dim: int):
    """The DualSettings of run.solver; the run over ranks solves with the dual solver only."""
    from ..qp import solver_by_name

    run = config["run"]
    solver = solver_by_name(run["solver"]["name"], run["solver"]["tolerance"],
                            run["solver"]["max_iterations"], dim=dim, cone=run["cone"])
    if solver.name != "dual":
        raise ConfigError(f"run.solver.name: got {run['solver']['name']!r}; a run over MPI "
                          f"ranks solves with 'dual' (or 'auto'), whose products distribute "
                          f"by halo exchange")
    return solver.settings


class _RankedStats:
    """A step's StepStats with the per-rank counts, as log.jsonl records it."""

    def __init__(self, stats, ranks: dict):
        self._stats, self._ranks = stats, ranks

    def __getattr__(self, name):
        return getattr(self._stats, name)

    def as_dict(self) -> dict:
        return dict(self._stats.as_dict(), ranks=self._ranks)


class _Snapshot:
    """What io/checkpoint.py reads from a simulation, on rank 0."""

    def __init__(self, model, state, step_count, warm):
        self.model, self.state, self.step_count, self._warm = model, state, step_count, warm

    def warm_start_data(self) -> dict:
        return self._warm


def _collective(comm, action):
    """Run `action` on rank 0 and raise its error on every rank."""
    error = None
    value = None
    if comm.Get_rank() == 0:
        try:
            value = action()
        except (ConfigError, OSError) as caught:
            error = caught
    error = comm.bcast(error, root=0)
    if error is not None:
        raise error
    return value


def make_distributed(comm, config, model, state):
    from ..driver import step_settings
    from .stepper import DistributedSimulation

    grid = validate_grid(config["run"]["decomposition"], model.dim, comm.Get_size())
    try:
        return DistributedSimulation(comm, model, state, step_settings(config["run"]),
                                     dual_settings(config, model.dim), grid=grid,
                                     rebalance_every=config["run"]["rebalance_every"])
    except ValueError as error:
        raise ConfigError(str(error)) from None


def run_distributed(comm, config: dict, out: Path, quiet: bool) -> Path | None:
    """The run over the ranks; returns the directory on rank 0, None elsewhere."""
    from ..driver import _take_directory, _write_config
    from ..scene.from_config import build_scene

    started = time.perf_counter()
    out = Path(comm.bcast(str(out), root=0))     # a default directory names rank 0's time
    model, state = build_scene(config).build()
    sim = make_distributed(comm, config, model, state)
    config["run"]["epsilon"] = sim.epsilon
    lock = _collective(comm, lambda: _take_directory(out))
    try:
        identity = _collective(comm, lambda: _write_config(out, config))
        _advance(comm, config, out, sim, model, identity, resume=None, quiet=quiet)
    finally:
        if lock is not None:
            lock.close()
    return _finish(comm, sim, out, started, 0, quiet)


def resume_distributed(comm, out: Path, quiet: bool, overrides) -> Path | None:
    """`granular resume DIR` over the ranks, from the one-rank checkpoint of any rank count."""
    from ..driver import _lock, _total_steps, _write_config, run_id, scene_from_checkpoint
    from ..config import load_config
    from ..io.checkpoint import read_checkpoint

    started = time.perf_counter()
    lock = _collective(comm, lambda: _lock(out))
    try:
        config = load_config(out / "config.yaml", overrides, name=None)
        identity = run_id(config)
        checkpoint = read_checkpoint(out, identity)
        steps_done = int(checkpoint["step_count"])
        if steps_done >= _total_steps(config["run"]):
            raise ConfigError(f"{out} is complete ({steps_done} steps); extend it with "
                              f"`granular resume {out} --set run.duration=SECONDS`")
        if overrides:
            _collective(comm, lambda: _write_config(out, config))
        model, state = scene_from_checkpoint(config, checkpoint)
        sim = make_distributed(comm, config, model, state)
        sim.restore_warm_start(checkpoint["warm_keys"], checkpoint["warm_row_start"],
                               checkpoint["warm_impulse"], steps_done)
        _advance(comm, config, out, sim, model, identity, resume=checkpoint, quiet=quiet)
    finally:
        if lock is not None:
            lock.close()
    return _finish(comm, sim, out, started, steps_done, quiet)


def _finish(comm, sim, out, started, first_step, quiet):
    if comm.Get_rank() != 0:
        return None
    if not quiet:
        unsolved = sum(not s.solved for s in sim.history)
        resumed = f" (resumed at step {first_step})" if first_step else ""
        solved = "all solved" if unsolved == 0 else f"{unsolved} not solved (log.jsonl)"
        print(f"granular: {len(sim.history)} steps{resumed} to t = {sim.time:.4g} s over "
              f"{sim.size} ranks (grid {'x'.join(map(str, sim.decomposition.grid))}, "
              f"{sim.rebalances} rebalances), {solved}, in "
              f"{time.perf_counter() - started:.1f} s", file=sys.stderr)
    return out


def _advance(comm, config, out: Path, sim, model, identity: str, resume, quiet: bool):
    from ..driver import _total_steps, progress_bar
    from ..integrate import SimulationError
    from ..io.checkpoint import write_checkpoint
    from ..io.hdf5 import TrajectoryWriter
    from ..io.step_log import StepLog

    run_cfg, output = config["run"], config["output"]
    h = run_cfg["step_size"]
    total_steps = _total_steps(run_cfg)
    frame_steps = max(1, int(round(output["frame_interval"] / h)))
    root = comm.Get_rank() == 0
    frames_done = 0 if resume is None else int(resume["frames"])
    steps_done = 0 if resume is None else int(resume["step_count"])
    trajectory = log = vtk = None

    def open_writers():
        nonlocal trajectory, log
        trajectory = TrajectoryWriter(out / "trajectory.h5", model, h, sim.epsilon, identity,
                                      frame_count=None if resume is None else frames_done,
                                      step_count=None if resume is None else steps_done)
        log = StepLog(out / "log.jsonl", "dual", keep_steps=steps_done)

    _collective(comm, open_writers)
    if output["vtk"]:
        from .vtk_parts import PartitionedVTKWriter
        vtk = PartitionedVTKWriter(out / "vtk", model, comm)
        if resume is not None:
            vtk.truncate(frames_done)

    def write_frame():
        state = sim.gather_state()
        walls = model.walls.points_at(sim.time)
        if vtk is not None:
            vtk.write_frame(sim.time, sim.gid, sim.own_state(), walls)
        if root:
            trajectory.write_frame(state.time, state, walls)
            log.flush()

    def checkpoint():
        state, warm = sim.gather_state(), sim.warm_start_data()
        if root:
            write_checkpoint(out, _Snapshot(model, state, sim.step_count, warm),
                             trajectory.frames, identity)
        sim.reset_solver()

    progress = progress_bar(total_steps, sim.step_count, quiet or not root)
    try:
        if resume is None:
            write_frame()
            checkpoint()
        while sim.step_count < total_steps:
            try:
                stats = sim.step()
            except SimulationError as error:       # raised on every rank alike
                write_frame()
                checkpoint()
                raise SimulationError(f"{error}; outputs flushed and the checkpoint of step "
                                      f"{sim.step_count} written in {out}") from None
            if root:
                ranked = _RankedStats(stats, sim.rank_counts[-1])
                trajectory.add_step(stats)
                log.add_step(ranked)
                progress.update()
            if sim.step_count % frame_steps == 0 or sim.step_count == total_steps:
                write_frame()
                due = comm.bcast(root and (trajectory.frames - 1)
                                 % output["checkpoint_frames"] == 0, root=0)
                if due:
                    checkpoint()
        checkpoint()
        if root:
            trajectory.mark_complete()
    finally:
        progress.close()
        for writer in (trajectory, log, vtk):
            if writer is not None:
                writer.close()

