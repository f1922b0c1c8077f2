"""checkpoint.npz: everything a run needs to continue as if it had never stopped: the state,
the model's body arrays, the warm-start data of the stepper, the output counters and the run
id (driver.run_id) that ties it to its config and trajectory.h5.
Written to a temporary file and renamed, so a checkpoint is either the old one or the new.

A run over MPI ranks writes one part per rank, `checkpoint_parts/stepSSSSSSSSS_ofPPPPP_rRRRRR.npz`
(its own bodies with their global ids, static arrays and warm-start blocks: the contacts it
owns, their keys and impulses), then rank 0 the checkpoint.npz that names them (time, step,
frames, run id, `parts`): that rename commits the checkpoint, and parts no checkpoint names
are removed after it. read_checkpoint merges the parts into the one-rank arrays in global body
order, so a checkpoint resumes on any rank count, one included."""
from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np

CHECKPOINT_NAME = "checkpoint.npz"
PARTS_DIRECTORY = "checkpoint_parts"
_BODY_KEYS = ("position", "orientation", "velocity", "angular_velocity", "radius", "mass",
              "inertia", "material")
_WARM_KEYS = ("warm_keys", "warm_row_start", "warm_impulse")
_KEYS = ("time", "step_count", "frames", "run_id") + _BODY_KEYS + _WARM_KEYS
_MANIFEST_KEYS = ("time", "step_count", "frames", "run_id", "parts")


class CheckpointError(ValueError):
    """checkpoint.npz is missing, damaged or from another run: nothing to resume from."""


def _save(path: Path, **arrays) -> None:
    """np.savez to a temporary file, synced, renamed over `path`."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as handle:
        np.savez(handle, **arrays)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def write_checkpoint(directory: Path, sim, frames: int, run_id: str = "", comm=None) -> Path:
    """comm: the ranks of a run over MPI (collective), each writing its own bodies
    (sim.state.body_id: their global ids) and warm start; None: the whole state in one file."""
    state, model = sim.state, sim.model
    directory = Path(directory)
    path = directory / CHECKPOINT_NAME
    header = dict(time=state.time, step_count=sim.step_count, frames=frames, run_id=run_id)
    warm = {f"warm_{k}": v for k, v in sim.warm_start_data().items()}
    if comm is None:
        _save(path, **header, position=state.position, orientation=state.orientation,
              velocity=state.velocity, angular_velocity=state.angular_velocity,
              radius=model.radius, mass=model.mass, inertia=model.inertia,
              material=model.material, **warm)
        _remove_parts(directory, keep=())
        return path
    from ..parallel.collective import together

    rank, size = comm.Get_rank(), comm.Get_size()
    name = f"{PARTS_DIRECTORY}/step{sim.step_count:09d}_of{size:05d}_r{rank:05d}.npz"
    ids = state.body_id

    def write_part():
        (directory / PARTS_DIRECTORY).mkdir(exist_ok=True)
        _save(directory / name, body_id=ids, position=state.position,
              orientation=state.orientation, velocity=state.velocity,
              angular_velocity=state.angular_velocity, radius=model.radius[ids],
              mass=model.mass[ids], inertia=model.inertia[ids], material=model.material[ids],
              **warm)

    together(comm, write_part)
    names = comm.gather(name, root=0)

    def commit():
        _save(path, **header, parts=np.array(names))
        _remove_parts(directory, keep=names)

    together(comm, commit, root_only=True)
    return path


def _remove_parts(directory: Path, keep) -> None:
    folder = directory / PARTS_DIRECTORY
    if folder.is_dir():
        for part in folder.iterdir():
            if f"{PARTS_DIRECTORY}/{part.name}" not in keep:
                part.unlink()


def read_checkpoint(directory: Path, run_id: str | None = None) -> dict:
    """The checkpoint's arrays; with `run_id`, refused unless it belongs to that run."""
    path = Path(directory) / CHECKPOINT_NAME
    if not path.exists():
        raise CheckpointError(f"{directory}: no {CHECKPOINT_NAME} to resume from")
    checkpoint = _load(path)
    if "parts" in checkpoint:
        checkpoint = _merged(path, checkpoint)
    missing = [k for k in _KEYS if k not in checkpoint]
    if missing:
        raise CheckpointError(f"{path}: not a granular checkpoint (no {', '.join(missing)})")
    found = str(checkpoint["run_id"])
    if run_id is not None and found != run_id:
        raise CheckpointError(f"{path}: belongs to another run (run id {found or '?'}, "
                              f"config.yaml's is {run_id}); a checkpoint resumes only its "
                              f"own run")
    return checkpoint


def _load(path: Path) -> dict:
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        raise CheckpointError(f"{path}: damaged (truncated, empty or not written by "
                              f"granular: {error}); nothing to resume from") from None


def _merged(path: Path, manifest: dict) -> dict:
    """The parts a run over ranks wrote, as one checkpoint in global body order."""
    missing = [k for k in _MANIFEST_KEYS if k not in manifest]
    if missing:
        raise CheckpointError(f"{path}: not a granular checkpoint (no {', '.join(missing)})")
    loaded = []
    for name in manifest["parts"].tolist():
        part = path.parent / name
        if not part.exists():
            raise CheckpointError(f"{path}: its part {name} is missing; nothing to resume from")
        loaded.append(_load(part))
    ids = np.concatenate([p["body_id"] for p in loaded])
    if not np.array_equal(np.sort(ids), np.arange(ids.size)):
        raise CheckpointError(f"{path}: its parts do not hold every body once; nothing to "
                              f"resume from")
    order = np.argsort(ids)
    merged = {k: manifest[k] for k in ("time", "step_count", "frames", "run_id")}
    for key in _BODY_KEYS:
        merged[key] = np.concatenate([p[key] for p in loaded])[order]
    with_normals = all("warm_normal" in p for p in loaded)
    keys, row_start, impulse, normal = sorted_blocks(
        np.concatenate([p["warm_keys"] for p in loaded]),
        np.concatenate([np.diff(p["warm_row_start"]) for p in loaded]),
        np.concatenate([p["warm_impulse"] for p in loaded]),
        np.concatenate([p["warm_normal"] for p in loaded]) if with_normals else None)
    merged.update(warm_keys=keys, warm_row_start=row_start, warm_impulse=impulse)
    if with_normals:
        merged["warm_normal"] = normal
    return merged


def sorted_blocks(keys, lengths, impulse, normal=None):
    """Contact blocks (key, its row count, its rows' impulses, its normal or None, in any
    order) sorted by key: (keys, row_start, impulse, normal) as a stepper keeps its warm
    start."""
    keys = np.asarray(keys, np.int64)
    lengths = np.asarray(lengths, np.int64)
    start = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    order = np.argsort(keys, kind="stable")
    new_start = np.concatenate([[0], np.cumsum(lengths[order])]).astype(np.int64)
    rows = np.repeat(start[:-1][order] - new_start[:-1], lengths[order]) + \
        np.arange(new_start[-1])
    return (keys[order], new_start, np.asarray(impulse, float)[rows],
            None if normal is None else np.asarray(normal, float)[order])
