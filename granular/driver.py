"""`granular run` and `granular resume`: a config becomes a run directory (docs/design.md,
"Contracts"): config.yaml (resolved), trajectory.h5, vtk/frames.pvd + frames, log.jsonl,
checkpoint.npz; `granular run` adds plots/ (drawn by postprocess, wired in by the CLI).

Outputs are flushed at every frame; a checkpoint is written every `output.checkpoint_frames`
frames, at the end, on Ctrl-C and when a step fails, so nothing a run wrote is lost."""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from .config import ConfigError, load_config
from .integrate import Simulation, SimulationError, StepSettings
from .io.checkpoint import read_checkpoint, write_checkpoint
from .io.hdf5 import TrajectoryWriter
from .io.step_log import StepLog
from .qp import solver_by_name
from .scene.from_config import build_scene


class RunInterrupted(Exception):
    """Ctrl-C: the checkpoint is written; `granular resume DIR` continues."""


class OutputError(OSError):
    """Writing the run directory failed (disk full, removed, read-only): the run stops, and
    trajectory.h5 is not marked complete."""


def make_simulation(config: dict, model, state) -> Simulation:
    run = config["run"]
    solver_config = run["solver"]
    solver = solver_by_name(solver_config["name"], solver_config["tolerance"],
                            solver_config["max_iterations"], dim=model.dim, cone=run["cone"])
    return Simulation(model, state, solver=solver, settings=step_settings(run))


def step_settings(run: dict) -> StepSettings:
    """The stepper's settings from the config's run section."""
    domain = run["domain"]
    return StepSettings(
        step_size=run["step_size"], epsilon=run["epsilon"], cone=run["cone"],
        cone_facets=run["cone_facets"], max_recovery_speed=run["max_recovery_speed"],
        adaptive_epsilon=run["adaptive_epsilon"], friction_model=run["friction_model"],
        domain=None if domain["lower"] is None else (domain["lower"], domain["upper"]),
        on_unsolved=run["on_unsolved"],
        fallback_solver=None if run["solver"]["fallback"] == "none" else "auto")


def default_run_directory(config: dict) -> Path:
    return Path("runs") / f"{config['name']}-{time.strftime('%Y%m%d-%H%M%S')}"


def _prepare_directory(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("ok")
        probe.unlink()
    except OSError as error:
        raise ConfigError(f"output directory {out}: cannot write there ({error.strerror})") \
            from None
    if (out / "trajectory.h5").exists():
        raise ConfigError(f"output directory {out} already holds a run; choose another --out "
                          f"or continue it with `granular resume {out}`")


class Progress:
    """One self-rewriting stderr line: step, percent, steps/s, ETA, contacts. Silent when
    stderr is not a terminal or with quiet=True."""

    def __init__(self, total_steps: int, quiet: bool):
        self.total = total_steps
        self.enabled = not quiet and sys.stderr.isatty()
        self.start = time.perf_counter()
        self.first_step = None
        self.last_print = 0.0

    def update(self, step: int, stats) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.first_step is None:
            self.first_step, self.start = step, now
            return
        if now - self.last_print < 0.2 and step < self.total:
            return
        self.last_print = now
        done = step - self.first_step
        rate = done / max(now - self.start, 1e-9)
        eta = (self.total - step) / max(rate, 1e-9)
        width = 30
        filled = int(width * step / self.total)
        print(f"\r[{'#' * filled}{'.' * (width - filled)}] {step}/{self.total} "
              f"{100 * step / self.total:5.1f}%  {rate:6.1f} steps/s  ETA {eta:6.0f} s  "
              f"contacts {stats.contacts}", end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.enabled:
            print(file=sys.stderr)


def run(config_source, out: Path | None = None, overrides=(), quiet: bool = False) -> Path:
    config = load_config(config_source, overrides)
    out = Path(out) if out else default_run_directory(config)
    _prepare_directory(out)
    if config["paper"]["example"] != "none":
        from .paper.cli import run_config_example
        (out / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
        return run_config_example(config, out, quiet)
    model, state = build_scene(config).build()
    sim = make_simulation(config, model, state)
    config["run"]["epsilon"] = sim.epsilon  # resolved: the default is derived from the radii
    (out / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
    return _advance(config, out, sim, resume=None, quiet=quiet)


def resume(run_directory: Path, quiet: bool = False) -> Path:
    out = Path(run_directory)
    config_path = out / "config.yaml"
    if not config_path.exists():
        raise ConfigError(f"{out}: not a run directory (no config.yaml)")
    config = load_config(config_path, name=None)
    checkpoint = read_checkpoint(out)
    model, state = build_scene(config).build()
    for name in ("radius", "mass", "inertia", "material"):
        getattr(model, name)[:] = checkpoint[name]
    state.time = float(checkpoint["time"])
    for name in ("position", "orientation", "velocity", "angular_velocity"):
        getattr(state, name)[:] = checkpoint[name]
    sim = make_simulation(config, model, state)
    sim.restore_warm_start(checkpoint["warm_keys"], checkpoint["warm_row_start"],
                           checkpoint["warm_impulse"], int(checkpoint["step_count"]))
    return _advance(config, out, sim, resume=checkpoint, quiet=quiet)


def _advance(config, out: Path, sim: Simulation, resume, quiet: bool) -> Path:
    run_cfg, output = config["run"], config["output"]
    h = run_cfg["step_size"]
    total_steps = int(math.ceil(run_cfg["duration"] / h - 1e-9))
    frame_steps = max(1, int(round(output["frame_interval"] / h)))
    model, state = sim.model, sim.state
    if resume is None:
        frames_done, steps_done = 0, 0
        trajectory = TrajectoryWriter(out / "trajectory.h5", model, h, sim.epsilon)
        log = StepLog(out / "log.jsonl", sim.solver.name)
    else:
        frames_done, steps_done = int(resume["frames"]), int(resume["step_count"])
        trajectory = TrajectoryWriter(out / "trajectory.h5", model, h, sim.epsilon,
                                      frame_count=frames_done, step_count=steps_done)
        log = StepLog(out / "log.jsonl", sim.solver.name, keep_steps=steps_done)
    vtk = None
    if output["vtk"]:
        from .io.vtk import VTKWriter
        vtk = VTKWriter(out / "vtk", model)
        if resume is not None:
            vtk.truncate(frames_done)
    writers = [w for w in (trajectory, vtk) if w is not None]

    def write_frame():
        wall_points = model.walls.points_at(state.time)
        for writer in writers:
            writer.write_frame(state.time, state, wall_points)
        log.flush()

    def checkpoint():
        write_checkpoint(out, sim, trajectory.frames)
        sim.reset_solver()

    progress = Progress(total_steps, quiet)
    write_failed = False
    try:
        if resume is None:
            write_frame()
            checkpoint()
        while sim.step_count < total_steps:
            try:
                stats = sim.step()
            except SimulationError as error:
                write_frame()
                checkpoint()
                raise SimulationError(f"{error}; outputs flushed ({trajectory.frames} frames) "
                                      f"and the checkpoint of step {sim.step_count} written "
                                      f"in {out}") from None
            trajectory.add_step(stats)
            log.add_step(stats)
            if not np.all(np.isfinite(state.position)):
                bad = int(np.flatnonzero(~np.all(np.isfinite(state.position), axis=1))[0])
                write_frame()
                raise SimulationError(f"step {stats.step}: body {bad} has a non-finite "
                                      f"position")
            progress.update(sim.step_count, stats)
            if sim.step_count % frame_steps == 0 or sim.step_count == total_steps:
                write_frame()
                if (trajectory.frames - 1) % output["checkpoint_frames"] == 0:
                    checkpoint()
        checkpoint()
        trajectory.mark_complete()
    except OSError as error:
        write_failed = True
        raise OutputError(f"{out}: writing the outputs failed at step {sim.step_count} "
                          f"({error.strerror or error}); the run is incomplete: "
                          f"trajectory.h5 holds {trajectory.frames} frames and is not marked "
                          f"complete; make room and continue with `granular resume {out}`") \
            from None
    except KeyboardInterrupt:
        checkpoint()
        raise RunInterrupted(f"interrupted at step {sim.step_count} (t = {state.time:.6g} s); "
                             f"checkpoint written; continue with: granular resume {out}") \
            from None
    finally:
        progress.close()
        for writer in (trajectory, log, vtk):
            if writer is None:
                continue
            try:
                writer.close()
            except OSError:
                if not write_failed:
                    raise
    return out


def register(sub) -> None:
    p = sub.add_parser("run", help="run a scene config (YAML) into a run directory")
    p.add_argument("config", help="scene config, e.g. configs/brazil_nut_2d.yaml")
    p.add_argument("--out", help="run directory (default runs/<name>-<timestamp>)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set run.step_size=0.05 (repeatable)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=lambda args: _finish(args, run(args.config, args.out, args.set,
                                                        args.quiet)))
    p = sub.add_parser("resume", help="continue a run from its checkpoint")
    p.add_argument("directory", help="the run directory")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=lambda args: _finish(args, resume(args.directory, args.quiet)))


def _finish(args, out: Path) -> None:
    """A finished run: its pictures (output.plots; drawn by what the CLI passes in), then its
    directory on stdout."""
    config = yaml.safe_load((out / "config.yaml").read_text())
    if config["output"]["plots"] and config["paper"]["example"] == "none":
        pictures = args.pictures.run(out)
        if not args.quiet:
            print(f"pictures: {', '.join(str(p) for p in pictures)}", file=sys.stderr)
    print(out)
