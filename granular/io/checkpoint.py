"""checkpoint.npz: everything a run needs to continue as if it had never stopped: the state,
the model's body arrays, the warm-start data of the stepper, the output counters and the run
id (driver.run_id) that ties it to its config and trajectory.h5.
Written to a temporary file and renamed, so a checkpoint is either the old one or the new."""
from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np

CHECKPOINT_NAME = "checkpoint.npz"
_KEYS = ("time", "position", "orientation", "velocity", "angular_velocity", "radius", "mass",
         "inertia", "material", "step_count", "frames", "run_id", "warm_keys",
         "warm_row_start", "warm_impulse")


class CheckpointError(ValueError):
    """checkpoint.npz is missing, damaged or from another run: nothing to resume from."""


def write_checkpoint(directory: Path, sim, frames: int, run_id: str = "") -> Path:
    state, model = sim.state, sim.model
    path = Path(directory) / CHECKPOINT_NAME
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as handle:
        np.savez(handle, time=state.time, position=state.position,
                 orientation=state.orientation, velocity=state.velocity,
                 angular_velocity=state.angular_velocity, radius=model.radius,
                 mass=model.mass, inertia=model.inertia, material=model.material,
                 step_count=sim.step_count, frames=frames, run_id=run_id,
                 **{f"warm_{k}": v for k, v in sim.warm_start_data().items()})
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    return path


def read_checkpoint(directory: Path, run_id: str | None = None) -> dict:
    """The checkpoint's arrays; with `run_id`, refused unless it belongs to that run."""
    path = Path(directory) / CHECKPOINT_NAME
    if not path.exists():
        raise CheckpointError(f"{directory}: no {CHECKPOINT_NAME} to resume from")
    try:
        with np.load(path, allow_pickle=False) as data:
            checkpoint = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        raise CheckpointError(f"{path}: damaged (truncated, empty or not written by "
                              f"granular: {error}); nothing to resume from") from None
    missing = [k for k in _KEYS if k not in checkpoint]
    if missing:
        raise CheckpointError(f"{path}: not a granular checkpoint (no {', '.join(missing)})")
    found = str(checkpoint["run_id"])
    if run_id is not None and found != run_id:
        raise CheckpointError(f"{path}: belongs to another run (run id {found or '?'}, "
                              f"config.yaml's is {run_id}); a checkpoint resumes only its "
                              f"own run")
    return checkpoint
