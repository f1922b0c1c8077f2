"""`granular run` and `granular resume`: a config becomes a run directory (docs/design.md,
"Contracts"): config.yaml (resolved), trajectory.h5, vtk/frames.pvd + frames, log.jsonl,
checkpoint.npz; `granular run` adds plots/ (drawn by postprocess, wired in by the CLI).

Outputs are flushed at every frame; a checkpoint is written every `output.checkpoint_frames`
frames, at the end, on Ctrl-C or SIGTERM and when a step fails, so nothing a run wrote is
lost. Over MPI ranks (comm), the same loop and writers serve (parallel/run.py)."""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import math
import shutil
import signal
import sys
import threading
import time
from functools import partial
from pathlib import Path

import numpy as np
import yaml

from .config import ConfigError, load_config
from .effects.rolling import RollingResistance
from .integrate import Simulation, SimulationError, StepSettings
from .io.checkpoint import CHECKPOINT_NAME, read_checkpoint, write_checkpoint
from .io.checkpoint import PARTS_DIRECTORY as CHECKPOINT_PARTS
from .io.hdf5 import TrajectoryWriter, committed_frames, frame_arrays, open_trajectory
from .io.trajectory_parts import PARTS_DIRECTORY as TRAJECTORY_PARTS
from .io.trajectory_parts import RankedTrajectoryWriter, is_ranked_file
from .io.step_log import StepLog
from .observables import has_intruder
from .parallel.run import world
from .qp import check_threads, solver_by_name
from .qp.auto import auto_choice, auto_cone, auto_overlap_recovery
from .scene.from_config import build_scene


class RunInterrupted(Exception):
    """Ctrl-C or SIGTERM: the checkpoint is written; `granular resume DIR` continues."""


class OutputError(OSError):
    """Writing the run directory failed (disk full, removed, read-only): the run stops, and
    trajectory.h5 is not marked complete."""


def resolved_cone(run: dict, model) -> str:
    """run.cone, 'auto' resolved for the run's solver and effects (qp/auto.py's auto_cone)."""
    if run["cone"] != "auto":
        return run["cone"]
    return auto_cone(model.dim, run["solver"]["name"], RollingResistance.wanted(model))


def resolved_overlap_recovery(run: dict, model, distributed: bool) -> float:
    """run.overlap_recovery, null resolved for the run's solver (qp/auto.py's
    auto_overlap_recovery; `auto` stands for auto_choice's solver, a run over MPI ranks
    solves with the distributed dual solver)."""
    if run["overlap_recovery"] is not None:
        return run["overlap_recovery"]
    rolling = RollingResistance.wanted(model)
    name = "dual" if distributed else run["solver"]["name"]
    if name == "auto":
        name = auto_choice(model.dim, run["step_size"], rolling)[0]
    return auto_overlap_recovery(model.dim, name, rolling)


def make_simulation(config: dict, model, state, comm=None) -> Simulation:
    """The run's stepper; comm: the ranks of a run over MPI, which share one simulation
    (parallel/stepper.py's DistributedSimulation, the same interface). run.cone 'auto' and
    run.overlap_recovery null are resolved in config (resolved_cone,
    resolved_overlap_recovery), so that config.yaml says what the run solves."""
    config["run"]["cone"] = resolved_cone(config["run"], model)
    config["run"]["overlap_recovery"] = resolved_overlap_recovery(config["run"], model,
                                                                  comm is not None)
    if comm is not None:
        from .parallel.run import make_distributed
        return make_distributed(comm, config, model, state)
    run = config["run"]
    solver_config = run["solver"]
    try:
        check_threads(solver_config["threads"])
    except ValueError as error:
        raise ConfigError(f"run.solver.threads: {error}") from None
    solver = solver_by_name(solver_config["name"], solver_config["tolerance"],
                            solver_config["max_iterations"], dim=model.dim, cone=run["cone"],
                            threads=solver_config["threads"], step_size=run["step_size"],
                            friction_tolerance=solver_config["friction_tolerance"],
                            rolling=RollingResistance.wanted(model))
    return Simulation(model, state, solver=solver, settings=step_settings(run))


def scene_from_checkpoint(config: dict, checkpoint) -> tuple:
    """(model, state) of the config's scene as the checkpoint left it: the bodies' static
    data from the checkpoint too, since a generated scene is only reproducible up to its
    seed and a resumed run must continue exactly."""
    model, state = build_scene(config).build()
    for name in ("radius", "mass", "inertia", "material"):
        getattr(model, name)[:] = checkpoint[name]
    state.time = float(checkpoint["time"])
    for name in ("position", "orientation", "velocity", "angular_velocity"):
        getattr(state, name)[:] = checkpoint[name]
    return model, state


def step_settings(run: dict) -> StepSettings:
    """The stepper's settings from the config's run section."""
    domain = run["domain"]
    return StepSettings(
        step_size=run["step_size"], epsilon=run["epsilon"], cone=run["cone"],
        cone_facets=run["cone_facets"], max_recovery_speed=run["max_recovery_speed"],
        overlap_recovery="auto" if run["overlap_recovery"] is None else run["overlap_recovery"],
        adaptive_epsilon=run["adaptive_epsilon"], friction_model=run["friction_model"],
        recheck_contacts=run["recheck_contacts"],
        domain=None if domain["lower"] is None else (domain["lower"], domain["upper"]),
        on_unsolved=run["on_unsolved"],
        fallback_solver=None if run["solver"]["fallback"] == "none" else "auto")


def default_run_directory(config: dict) -> Path:
    return Path("runs") / f"{config['name']}-{time.strftime('%Y%m%d-%H%M%S')}"


LOCK_NAME = ".lock"


# run keys added after runs were written without them, with the value those runs had: a
# config.yaml without the key resumes with it, and the run id leaves the key out at that
# value, so a run of the code before the key keeps its identity
RUN_KEYS_ADDED = {"overlap_recovery": 1.0}


def run_id(config: dict) -> str:
    """The run's identity: a hash of its resolved config (config.yaml), carried by
    trajectory.h5 and checkpoint.npz so that a resume never mixes two runs' files. run.duration
    is left out: a run extended by `granular resume --set run.duration=` is the same run; so
    is a RUN_KEYS_ADDED key at the value runs had before it."""
    identified = dict(config, run={k: v for k, v in config["run"].items() if k != "duration"
                                   and not (k in RUN_KEYS_ADDED and v == RUN_KEYS_ADDED[k])})
    text = json.dumps(identified, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _write_config(out: Path, config: dict) -> str:
    identity = run_id(config)
    (out / "config.yaml").write_text(
        f"# run {identity}: the hash of this resolved config; trajectory.h5 and "
        f"checkpoint.npz carry it\n" + yaml.dump(config, Dumper=_PlainDumper, sort_keys=False))
    return identity


def _lock(out: Path):
    """An exclusive lock on the run directory, held (the open file) for the whole run: a
    second run or resume into it is refused instead of racing the first."""
    try:
        handle = open(out / LOCK_NAME, "a")
    except OSError as error:
        raise ConfigError(f"output directory {out}: cannot write there ({error.strerror})") \
            from None
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        raise ConfigError(f"output directory {out} is in use by another granular run or "
                          f"resume") from None
    return handle


def _take_directory(out: Path):
    """Creates (or takes, if empty) the run directory and locks it; refuses one holding a run
    or anything else (it would be overwritten)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ConfigError(f"output directory {out}: cannot write there ({error.strerror})") \
            from None
    lock = _lock(out)
    if (out / "trajectory.h5").exists():
        lock.close()
        raise ConfigError(f"output directory {out} already holds a run; choose another --out "
                          f"or continue it with `granular resume {out}`")
    others = sorted(p.name for p in out.iterdir() if p.name != LOCK_NAME)
    if others:
        lock.close()
        raise ConfigError(f"output directory {out} is not empty ({', '.join(others[:3])}"
                          f"{', ...' if len(others) > 3 else ''}) and holds no run; choose an "
                          f"empty or new --out")
    return lock


class _StopRequest:
    """Ctrl-C (SIGINT) or SIGTERM (a batch scheduler's, mpiexec's) during a run sets a flag
    that the loop reads between steps, so a frame or a checkpoint is never cut in half; a
    second signal interrupts at once. comm: the ranks of a run over MPI, which stop together
    at the first step any of them was asked to (one small allreduce per step)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, comm=None):
        self.comm = comm
        self._asked = False
        self._previous = {}

    def _handle(self, signum, frame):
        if self._asked:
            raise KeyboardInterrupt
        self._asked = True

    @property
    def requested(self) -> bool:
        """Collective over comm: read it on every rank at the same step."""
        if self.comm is None:
            return self._asked
        return self.comm.allreduce(int(self._asked)) > 0

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def __exit__(self, *exc):
        for number, handler in self._previous.items():
            signal.signal(number, handler)


class _PlainDumper(yaml.SafeDumper):
    """YAML without anchors and aliases (&id001 / *id001) where the config shares an object."""

    def ignore_aliases(self, data) -> bool:
        return True


def progress_bar(total: int, initial: int = 0, quiet: bool = False, unit: str = "step",
                 desc: str | None = None):
    """tqdm's bar on stderr (rate, ETA); off with quiet=True and when stderr is not a
    terminal, so a log file or a pipe gets no carriage-return lines. Without tqdm's monitor
    thread, which every bar, even a disabled one, would start: a process that forks after a
    run (a test, a peer runner) must not inherit a lock that thread holds."""
    from tqdm import tqdm

    class Bar(tqdm):
        monitor_interval = 0

    return Bar(total=total, initial=initial, unit=unit, desc=desc, file=sys.stderr,
               disable=True if quiet else None, dynamic_ncols=True, mininterval=0.25)


def intruder_headline(trajectory) -> str:
    """The Brazil-nut observable: when the intruder surfaced (observables.rise_time), or
    that it has not."""
    from .observables import rise_time, shake_period

    rise = rise_time(trajectory)
    if not np.isfinite(rise):
        return f"the intruder has not surfaced by t = {trajectory.time[-1]:.4g} s"
    period = shake_period(trajectory)
    shakes = f" (after {rise / period:.0f} shakes)" if period else ""
    return f"the intruder surfaced at t = {rise:.3g} s{shakes}"


def _summary(out: Path, sim: Simulation, first_step: int, started: float) -> str:
    """One line for the end of a run: the steps this command took and how many were solved,
    its wall time and, for a Brazil-nut scene, the intruder's rise."""
    from .io.hdf5 import read_trajectory

    unsolved = sum(not stats.solved for stats in sim.history)
    solved_text = "all solved" if unsolved == 0 else \
        f"{unsolved} not solved (their status is in log.jsonl)"
    dropped = getattr(sim, "recoveries_dropped", 0)
    if dropped:
        solved_text += (f", {dropped} without their overlaps' recovery (no velocity met it; "
                        f"log.jsonl says which)")
    resumed = f" (resumed at step {first_step})" if first_step else ""
    line = (f"{len(sim.history)} steps{resumed} to t = {sim.state.time:.4g} s, {solved_text}, "
            f"in {time.perf_counter() - started:.1f} s")
    ranks = getattr(sim, "ranks_summary", None)
    if ranks is not None:
        line += f", {ranks()}"
    if has_intruder(sim.model.radius):
        line += "; " + intruder_headline(read_trajectory(out))
    return line


def _on_root(comm, action):
    """action() on rank 0 only (all of it with comm None); its error raised on every rank,
    its value (a lock) kept on rank 0: None elsewhere."""
    from .parallel.collective import together

    root = comm is None or comm.Get_rank() == 0
    return together(comm, lambda: action() if root else None)


def _held(lock):
    return lock if lock is not None else contextlib.nullcontext()


def run(config_source, out: Path | None = None, overrides=(), quiet: bool = False,
        comm=None) -> Path | None:
    """comm: an MPI communicator of several ranks (`mpiexec -n P granular run`): the run is
    one simulation over them (parallel/stepper.py), and only rank 0 returns the directory."""
    started = time.perf_counter()
    config = load_config(config_source, overrides)
    out = Path(out) if out else default_run_directory(config)
    if comm is not None:           # a default directory names rank 0's time
        out = Path(comm.bcast(str(out), root=0))
    if config["paper"]["example"] != "none":
        if comm is not None:
            raise ConfigError("paper.example: the paper's examples run on one rank; "
                              "run them without mpiexec")
        from .paper.cli import run_config_example
        with _take_directory(out):
            _write_config(out, config)
            return run_config_example(config, out, quiet)
    # the scene is built before the directory is made: a config error leaves nothing behind
    model, state = build_scene(config).build()
    sim = make_simulation(config, model, state, comm)
    config["run"]["epsilon"] = sim.epsilon  # resolved: the default is derived from the radii
    root = comm is None or comm.Get_rank() == 0
    with _held(_on_root(comm, lambda: _take_directory(out))):
        try:
            identity = _on_root(comm, lambda: _write_config(out, config))
            identity = identity if comm is None else comm.bcast(identity, root=0)
            _advance(config, out, sim, identity, resume=None, quiet=quiet, comm=comm)
        except OSError as error:
            if (out / CHECKPOINT_NAME).exists():
                raise                       # resumable: OutputError says how
            # nothing to resume from: leave the directory as empty as it was found
            if root:
                for name in ("config.yaml", "trajectory.h5", "log.jsonl",
                             CHECKPOINT_NAME + ".tmp"):
                    (out / name).unlink(missing_ok=True)
                for folder in ("vtk", TRAJECTORY_PARTS, CHECKPOINT_PARTS):
                    shutil.rmtree(out / folder, ignore_errors=True)
            raise OutputError(f"{out}: writing the outputs failed before the first checkpoint "
                              f"({error.strerror or error}); nothing was kept: make room and "
                              f"run again") from None
        if not quiet and root:
            print(f"granular: {_summary(out, sim, 0, started)}", file=sys.stderr)
    return out if root else None


# what `granular resume DIR --set` may change: anything else would make the continued run
# a different scene from the one its first part ran
RESUME_OVERRIDES = ("run.duration",)


def resume(run_directory: Path, quiet: bool = False, overrides=(), comm=None) -> Path | None:
    """Continue a run from DIR/checkpoint.npz; overrides (only run.duration) extend it;
    comm: as for `run`, over the ranks (from the checkpoint of any rank count)."""
    from .parallel.collective import together

    started = time.perf_counter()
    out = Path(run_directory)
    config_path = out / "config.yaml"
    if not config_path.exists():
        raise ConfigError(f"{out}: not a run directory (no config.yaml)")
    for text in overrides:
        key = text.split("=", 1)[0].strip()
        if key not in RESUME_OVERRIDES:
            raise ConfigError(f"{key}: cannot change when a run is resumed; "
                              f"`granular resume --set` takes only {', '.join(RESUME_OVERRIDES)}")
    root = comm is None or comm.Get_rank() == 0
    with _held(_on_root(comm, lambda: _lock(out))):
        config = load_config(config_path, overrides, name=None)
        written = (yaml.safe_load(config_path.read_text()) or {}).get("run", {})
        for key, before in RUN_KEYS_ADDED.items():     # a run of the code before the key
            if key not in written:
                config["run"][key] = before
        identity = run_id(config)
        checkpoint = together(comm, lambda: read_checkpoint(out, identity))
        steps_done = int(checkpoint["step_count"])
        if steps_done >= _total_steps(config["run"]):
            reached = float(checkpoint["time"])
            if overrides:
                raise ConfigError(f"run.duration: got {config['run']['duration']:g}; the run "
                                  f"in {out} already reached t = {reached:.6g} s: give a "
                                  f"longer one")
            if not quiet and root:
                print(f"granular: {out} is complete ({steps_done} steps, t = {reached:.6g} s);"
                      f" extend it with `granular resume {out} --set run.duration=SECONDS`",
                      file=sys.stderr)
            return out if root else None
        if overrides:
            _on_root(comm, lambda: _write_config(out, config))
        model, state = scene_from_checkpoint(config, checkpoint)
        sim = make_simulation(config, model, state, comm)
        sim.restore_warm_start(checkpoint["warm_keys"], checkpoint["warm_row_start"],
                               checkpoint["warm_impulse"], steps_done,
                               checkpoint.get("warm_normal"))
        _advance(config, out, sim, identity, resume=checkpoint, quiet=quiet, comm=comm)
        if not quiet and root:
            print(f"granular: {_summary(out, sim, steps_done, started)}", file=sys.stderr)
    return out if root else None


def _total_steps(run_config: dict) -> int:
    return int(math.ceil(run_config["duration"] / run_config["step_size"] - 1e-9))


def _catch_up_vtk(vtk, write_frame, trajectory_path: Path, frames: int) -> None:
    """Writes (by write_frame: a whole frame) the frames a killed or failed run wrote to
    trajectory.h5 but not to vtk/, from trajectory.h5 itself, so both list the same frames
    after a resume."""
    if vtk.frame_count >= frames:
        vtk.truncate(frames)
        return
    with open_trajectory(trajectory_path) as f:
        for k in range(vtk.frame_count, min(frames, committed_frames(f))):
            write_frame(float(f["time"][k]), frame_arrays(f, k), f["walls/point"][k])


class _Outputs:
    """The run directory's writers while a run steps: trajectory.h5, log.jsonl and vtk/,
    opened together (a resume appends and catches vtk/ up), closed together; frames and
    checkpoints. comm: the ranks of a run over MPI (every method collective): each rank
    writes its own bodies (sim.state: theirs, with their global ids as state.body_id) to
    trajectory.h5's parts, vtk/ and the checkpoint; rank 0 the rest and log.jsonl. A run over
    ranks resumed on one keeps trajectory.h5's ranked layout."""

    def __init__(self, out: Path, sim: Simulation, identity: str, vtk: bool, resume,
                 comm=None):
        from .parallel.collective import together

        self.out, self.sim, self.identity, self.comm = out, sim, identity, comm
        self.root = comm is None or comm.Get_rank() == 0
        frames_done = None if resume is None else int(resume["frames"])
        steps_done = None if resume is None else int(resume["step_count"])
        path = out / "trajectory.h5"
        self.trajectory = self.log = self.vtk = None
        try:
            if comm is not None or (resume is not None and is_ranked_file(path)):
                self.trajectory = RankedTrajectoryWriter(
                    path, sim.model, sim.step_size, sim.epsilon, identity,
                    frame_count=frames_done, step_count=steps_done, comm=comm)
            else:
                self.trajectory = TrajectoryWriter(path, sim.model, sim.step_size, sim.epsilon,
                                                   identity, frame_count=frames_done,
                                                   step_count=steps_done)
            together(comm, lambda: self._open_others(vtk, resume, frames_done, steps_done))
        except OSError:
            self.close(raise_errors=False)
            raise
        # sim.step_count of the last frame, so that a failed step (or a resume that fails
        # again) does not write one state twice
        self._written_at = sim.step_count if self.trajectory.last_time == sim.state.time \
            else None

    def _open_others(self, vtk: bool, resume, frames_done, steps_done) -> None:
        sim, out = self.sim, self.out
        if self.root:
            self.log = StepLog(out / "log.jsonl", sim.solver.name, keep_steps=steps_done or 0)
        if not vtk:
            return
        from .io.vtk import VTKWriter
        if self.comm is None:
            self.vtk = VTKWriter(out / "vtk", sim.model)
        else:
            from .parallel.vtk_parts import PartitionedVTKWriter
            self.vtk = PartitionedVTKWriter(out / "vtk", sim.model, self.comm)
        if resume is not None and self.root:
            _catch_up_vtk(self.vtk, partial(VTKWriter.write_frame, self.vtk),
                          out / "trajectory.h5", frames_done)

    def add_step(self, stats) -> None:
        self.trajectory.add_step(stats)
        if self.log is not None:
            self.log.add_step(stats)

    def frame(self) -> None:
        """The current state as a frame (once per step), and the log flushed with it."""
        sim = self.sim
        if self._written_at == sim.step_count:
            return
        wall_points = sim.model.walls.points_at(sim.state.time)
        state = sim.state
        for writer in (self.trajectory, self.vtk):
            if writer is not None:
                writer.write_frame(state.time, state, wall_points)
        if self.log is not None:
            self.log.flush()
        self._written_at = sim.step_count

    def checkpoint(self) -> None:
        write_checkpoint(self.out, self.sim, self.trajectory.frames, self.identity, self.comm)
        self.sim.reset_solver()

    def close(self, raise_errors: bool) -> None:
        """Every writer closed; a failure to close raises only when raise_errors (after a
        failed write the first error is the one to report)."""
        for writer in (self.trajectory, self.log, self.vtk):
            if writer is None:
                continue
            try:
                writer.close()
            except OSError:
                if raise_errors:
                    raise


def _advance(config, out: Path, sim: Simulation, identity: str, resume, quiet: bool,
             comm=None) -> Path:
    """Steps the simulation to run.duration into the run directory; a failed write, a
    failed step and Ctrl-C or SIGTERM each leave a checkpoint to resume from, and say so.
    comm: the ranks of a run over MPI (sim a parallel.stepper.DistributedSimulation), which
    take every step, frame and checkpoint together; only rank 0 draws the progress bar."""
    total_steps = _total_steps(config["run"])
    outputs = _Outputs(out, sim, identity, config["output"]["vtk"], resume, comm)
    progress = progress_bar(total_steps, sim.step_count, quiet or not outputs.root)
    write_failed = False
    try:
        with _StopRequest(comm) as stop:
            if resume is None:
                outputs.frame()
                outputs.checkpoint()
            _step_to(total_steps, sim, outputs, config["output"], progress, stop)
            outputs.checkpoint()
            outputs.trajectory.mark_complete()
    except OSError as error:
        write_failed = True
        raise OutputError(f"{out}: writing the outputs failed at step {sim.step_count} "
                          f"({error.strerror or error}); the run is incomplete: "
                          f"trajectory.h5 holds {outputs.trajectory.frames} frames and is not "
                          f"marked complete; make room and continue with `granular resume "
                          f"{out}`") from None
    except KeyboardInterrupt:
        outputs.checkpoint()
        raise RunInterrupted(f"interrupted at step {sim.step_count} (t = {sim.state.time:.6g} "
                             f"s); checkpoint written; continue with: granular resume {out}"
                             + (" (on any number of MPI ranks)" if comm else "")) from None
    finally:
        progress.close()
        outputs.close(raise_errors=not write_failed)
    return out


def _step_to(total_steps: int, sim: Simulation, outputs: _Outputs, output: dict, progress,
             stop) -> None:
    """The step loop: every step logged, a frame every output.frame_interval (and at the
    end), a checkpoint every output.checkpoint_frames frames; a failed step writes its frame
    and checkpoint before it raises."""
    frame_steps = max(1, int(round(output["frame_interval"] / sim.step_size)))
    while sim.step_count < total_steps:
        if stop.requested:
            raise KeyboardInterrupt
        try:
            stats = sim.step()
        except SimulationError as error:
            outputs.frame()
            outputs.checkpoint()
            raise SimulationError(
                f"{error}; outputs flushed ({outputs.trajectory.frames} frames) and the "
                f"checkpoint of step {sim.step_count} written in {outputs.out}") from None
        outputs.add_step(stats)
        progress.set_postfix_str(f"{stats.contacts} contacts", refresh=False)
        progress.update()
        if sim.step_count % frame_steps == 0 or sim.step_count == total_steps:
            outputs.frame()
            if (outputs.trajectory.frames - 1) % output["checkpoint_frames"] == 0:
                outputs.checkpoint()


def register(sub) -> None:
    p = sub.add_parser("run", help="run a scene config (YAML) into a run directory")
    p.add_argument("config", help="scene config, e.g. configs/brazil_nut_2d.yaml")
    p.add_argument("--out", help="run directory (default runs/<name>-<timestamp>)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set run.step_size=0.05 (repeatable)")
    p.add_argument("--quiet", action="store_true",
                   help="print only the run directory: no progress bar, no summary")
    p.set_defaults(func=lambda args: _finish(args, run(args.config, args.out, args.set,
                                                        args.quiet, comm=world())))
    p = sub.add_parser("resume", help="continue a run from its checkpoint, or extend a "
                                      "finished one with --set run.duration=SECONDS")
    p.add_argument("directory", help="the run directory")
    p.add_argument("--set", action="append", default=[], metavar="run.duration=SECONDS",
                   help="a longer duration for the run (the only key a resume can change)")
    p.add_argument("--quiet", action="store_true",
                   help="print only the run directory: no progress bar, no summary")
    p.set_defaults(func=lambda args: _finish(args, resume(args.directory, args.quiet,
                                                           args.set, comm=world())))


def _finish(args, out: Path) -> None:
    """A finished run: its pictures (output.plots; drawn by what the CLI passes in), then its
    directory on stdout. Nothing on the ranks but the first of a run over MPI (out None)."""
    if out is None:
        return
    config = yaml.safe_load((out / "config.yaml").read_text())
    if config["output"]["plots"] and config["paper"]["example"] == "none" and \
            not _pictures_current(out):
        pictures = args.pictures.run(out)
        if not args.quiet:
            print(f"pictures: {', '.join(str(p) for p in pictures)}", file=sys.stderr)
    print(out)


def _pictures_current(out: Path) -> bool:
    """plots/ was drawn after trajectory.h5 last changed (a resume of a finished run)."""
    overview, trajectory = out / "plots" / "overview.png", out / "trajectory.h5"
    return overview.exists() and trajectory.exists() and \
        overview.stat().st_mtime_ns >= trajectory.stat().st_mtime_ns
