"""`granular run` / `granular resume`: the run directory of docs/design.md, resume equals an
uninterrupted run, Ctrl-C keeps everything."""
import json

import h5py
import numpy as np
import pytest
import yaml

from granular import driver
from granular.qp import auto
from scenes import interrupt_at, shaken_box_config


def small_config(**run):
    return shaken_box_config(**run)


def test_run_directory_holds_the_contract(tmp_path):
    out = driver.run(small_config(), tmp_path / "run", quiet=True)
    assert {p.name for p in out.iterdir()} >= {"config.yaml", "trajectory.h5", "log.jsonl",
                                                 "checkpoint.npz"}
    resolved = yaml.safe_load((out / "config.yaml").read_text())
    assert resolved["run"]["cone_facets"] == 8 and resolved["run"]["epsilon"] > 0
    with h5py.File(out / "trajectory.h5") as f:
        assert f.attrs["dim"] == 2 and f.attrs["h"] == 0.005 and f.attrs["epsilon"] > 0
        frames = f["time"].shape[0]
        assert frames == 13  # t = 0 and every 5 steps of 60
        np.testing.assert_allclose(f["time"][:], np.arange(frames) * 0.025, atol=1e-12)
        assert f["position"].shape == (frames, 31, 2)
        assert f["velocity"].shape == (frames, 31, 2)
        assert f["angular_velocity"].shape == (frames, 31, 1)
        assert f["orientation"].shape == (frames, 31, 1)
        assert f["radius"].shape == (31,) and f["mass"].shape == (31,)
        assert f["walls/point"].shape == (frames, 3, 2)
        # the box moves with the drive: the floor's height follows A sin(2 pi f t)
        assert np.ptp(f["walls/point"][:, 0, 1]) > 0
        assert f["steps/contacts"].shape == (60,)
        assert all(s == b"solved" for s in f["steps/status"][:])
    lines = (out / "log.jsonl").read_text().splitlines()
    assert len(lines) == 60
    record = json.loads(lines[-1])
    for key in ("t", "contacts", "rows", "solver", "iterations", "residual", "violation",
                "wall_seconds"):
        assert key in record
    assert record["solver"] == "dual" and record["t"] == pytest.approx(0.3)   # auto, 2D


def trajectories(out):
    with h5py.File(out / "trajectory.h5") as f:
        return {k: f[k][:] for k in ("time", "position", "velocity", "angular_velocity",
                                     "orientation")}, f["steps/iterations"][:]


def _ball_config(dim, rolling=0.0, **run):
    """Two balls on a floor, 3D or 2D; rolling: their mu_r, run: the run section's keys."""
    at = [0.05] * (dim - 1)
    return {"dim": dim, "materials": [{"name": "default", "friction": 0.5,
                                       "rolling_friction": rolling}],
            "bodies": [{"kind": "single", "position": at + [0.01], "radius": 0.01},
                       {"kind": "single", "position": at + [0.031], "radius": 0.01}],
            "container": {"kind": "box", "lower": [0.0] * dim, "upper": [0.1] * dim},
            "run": {"step_size": 1e-3, "duration": 0.01, **run},
            "output": {"vtk": False, "plots": False}}


@pytest.mark.parametrize("dim, run, share", [
    (3, {}, 0.5),                                          # auto: the dual solver in 3D
    (3, {"solver": {"name": "dual"}}, 0.5),
    (3, {"overlap_recovery": 1.0}, 1.0),                   # a share given is kept
    (3, {"solver": {"name": "clarabel"}}, 1.0),            # tight solvers: eq. 16 as it is
    (3, {"rolling": 1e-4}, 1.0),                           # rolling rows: not measured
    (2, {}, 1.0),                                          # 2D: not measured
])
def test_the_overlap_recovery_a_run_takes_is_recorded(tmp_path, dim, run, share):
    out = driver.run(_ball_config(dim, **run), tmp_path / "run", quiet=True)
    recorded = yaml.safe_load((out / "config.yaml").read_text())["run"]["overlap_recovery"]
    assert recorded == share


@pytest.mark.parametrize("dim, run, cone", [
    (3, {}, "exact"),                                      # 3D: the exact cone's cheap steps
    (3, {"rolling": 1e-4}, "polyhedral"),                  # rolling rows are facets
    (3, {"solver": {"name": "osqp"}}, "polyhedral"),       # OSQP solves facets only
    (3, {"cone": "polyhedral"}, "polyhedral"),             # a cone given is kept
    (2, {}, "polyhedral"),                                 # 2D: the same cone either way
])
def test_the_cone_auto_takes_is_the_one_the_run_solves_and_records(tmp_path, dim, run, cone):
    out = driver.run(_ball_config(dim, **run), tmp_path / "run", quiet=True)
    recorded = yaml.safe_load((out / "config.yaml").read_text())["run"]["cone"]
    assert recorded == cone
    with h5py.File(out / "trajectory.h5") as f:
        rows, contacts = f["steps/rows"][:], f["steps/contacts"][:]
    # rows a contact: the exact cone 3, the 8 facets 8 (x 4 rolling rows), 2D's two facets 2
    per_contact = 2 if dim == 2 else 3 if cone == "exact" else 32 if "rolling" in run else 8
    assert np.all(contacts == 2) and np.all(rows == per_contact * contacts)
    # the recorded config resumes as the same run
    driver.resume(out, quiet=True, overrides=["run.duration=0.012"])


@pytest.mark.parametrize("dim, rolling, solver, cone, chosen, tolerance, per_contact", [
    (3, 0.0, "auto", "exact", "dual", auto.TOLERANCE_3D, 3),
    (3, 0.0, None, "polyhedral", "osqp", None, 8),         # Simulation's default: OSQP
    (3, 0.0, "osqp", "polyhedral", "osqp", None, 8),
    (3, 0.0, "clarabel", "exact", "clarabel", None, 3),
    (3, 1e-4, "auto", "polyhedral", "dual", auto.TOLERANCE, 32),
    (2, 0.0, "auto", "polyhedral", "dual", auto.TOLERANCE, 2),
])
def test_the_python_api_takes_solver_names_and_the_cone_auto_as_a_config_does(
        dim, rolling, solver, cone, chosen, tolerance, per_contact):
    """Simulation(solver=NAME, cone="auto"): the solver by name (auto at its knee for the
    scene and step), the cone by the config's rule; the settings hold the resolved cone."""
    from granular import Simulation
    from granular.scene.from_config import build_scene
    from granular.config import load_config
    model, state = build_scene(load_config(_ball_config(dim, rolling))).build()
    sim = Simulation(model, state, 1e-3, solver=solver, cone="auto")
    assert sim.settings.cone == cone and sim.solver.name == chosen
    if tolerance is not None:
        assert sim.solver.settings.tolerance == pytest.approx(tolerance)
    sim.run(3)
    last = sim.history[-1]
    assert last.solved and last.contacts == 2 and last.rows == per_contact * last.contacts
    with pytest.raises(ValueError, match="unknown solver 'nope'; one of: auto, osqp"):
        Simulation(model, state, 1e-3, solver="nope")


def test_resume_from_a_checkpoint_equals_the_uninterrupted_run(tmp_path, monkeypatch):
    reference = driver.run(small_config(), tmp_path / "whole", quiet=True)
    # frames every 5 steps, a checkpoint every 2 frames: step 30 is frame 6, checkpointed
    interrupt_at(monkeypatch, 30)
    with pytest.raises(driver.RunInterrupted, match="granular resume"):
        driver.run(small_config(), tmp_path / "split", quiet=True)
    monkeypatch.undo()
    with h5py.File(tmp_path / "split" / "trajectory.h5") as f:
        assert f["time"].shape[0] == 7  # flushed up to the interruption
    driver.resume(tmp_path / "split", quiet=True)
    whole, whole_iterations = trajectories(reference)
    split, split_iterations = trajectories(tmp_path / "split")
    for name in whole:
        np.testing.assert_array_equal(split[name], whole[name], err_msg=name)
    np.testing.assert_array_equal(split_iterations, whole_iterations)
    assert len((tmp_path / "split" / "log.jsonl").read_text().splitlines()) == 60


def test_ctrl_c_between_checkpoints_resumes_to_solver_accuracy(tmp_path, monkeypatch):
    """Interrupted off the checkpoint schedule, the resumed solver starts afresh where the
    uninterrupted one had adapted: the trajectories agree to the solver's tolerance."""
    reference = driver.run(small_config(), tmp_path / "whole", quiet=True)
    interrupt_at(monkeypatch, 33)
    with pytest.raises(driver.RunInterrupted):
        driver.run(small_config(), tmp_path / "split", quiet=True)
    monkeypatch.undo()
    driver.resume(tmp_path / "split", quiet=True)
    whole, _ = trajectories(reference)
    split, _ = trajectories(tmp_path / "split")
    np.testing.assert_array_equal(split["time"], whole["time"])
    # auto: the dual solver (2D) at relative tolerance auto.TOLERANCE, whose Lipschitz
    # estimate the resumed run starts afresh: the runs drift apart in proportion to it
    # (2e-6 m after 27 steps at 1e-6, 1.3e-5 m at 1e-5)
    np.testing.assert_allclose(split["position"], whole["position"], atol=10 * auto.TOLERANCE)


def test_a_run_written_before_a_step_column_existed_resumes(tmp_path):
    """A run directory from a version whose StepStats lacked a later column (here `rechecks`,
    added with the contact recheck) resumes: the column is made with its default for the
    steps already taken, and the trajectory reads back whole."""
    from granular.io.hdf5 import read_trajectory
    out = driver.run(small_config(duration=0.1), tmp_path / "run", quiet=True)
    with h5py.File(out / "trajectory.h5", "a") as f:
        del f["steps/rechecks"]
    driver.resume(out, quiet=True, overrides=["run.duration=0.2"])
    with h5py.File(out / "trajectory.h5") as f:
        rechecks = f["steps/rechecks"][:]
        assert rechecks.shape == f["steps/step"].shape == (40,)
        assert np.all(rechecks[:20] == 0)
    assert read_trajectory(out).time[-1] == pytest.approx(0.2)


def test_a_run_written_before_overlap_recovery_existed_resumes_with_the_paper_s_share(tmp_path):
    """A run directory whose config.yaml has no run.overlap_recovery (the code before it,
    whose bounds were eq. 16's whole overlap) keeps its run id and resumes at share 1,
    though a 3D run on auto would take 0.5 now."""
    out = driver.run(_ball_config(3, overlap_recovery=1.0), tmp_path / "run", quiet=True)
    text = (out / "config.yaml").read_text()
    assert "  overlap_recovery: 1.0\n" in text
    (out / "config.yaml").write_text(text.replace("  overlap_recovery: 1.0\n", ""))
    driver.resume(out, quiet=True, overrides=["run.duration=0.012"])
    resumed = yaml.safe_load((out / "config.yaml").read_text())["run"]
    assert resumed["overlap_recovery"] == 1.0 and resumed["duration"] == 0.012
    with h5py.File(out / "trajectory.h5") as f:
        assert f["steps/step"].shape == (12,)


def test_refuses_to_overwrite_a_run(tmp_path):
    out = driver.run(small_config(duration=0.02), tmp_path / "run", quiet=True)
    with pytest.raises(ValueError, match="already holds a run"):
        driver.run(small_config(duration=0.02), out, quiet=True)


def test_unwritable_output_directory_is_refused_before_the_run(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(ValueError, match="cannot write there"):
        driver.run(small_config(), blocker / "run", quiet=True)


def test_paper_example_config_runs_both_schemes(tmp_path):
    from pathlib import Path
    config = Path(__file__).resolve().parents[1] / "configs" / "paper_particle_contact.yaml"
    out = driver.run(config, tmp_path / "paper", ["run.step_size=0.01"], quiet=True)
    summary = json.loads((out / "summary.json").read_text())
    # the QP scheme launches a particle that starts in sliding contact (sec. 10.1, ex. 2):
    # its height departs from the LCP scheme's by about (mu v_x)^2 / 2g = 4 cm
    assert 0.02 < summary["max_height_difference"] < 0.06
    assert summary["qp_unsolved_steps"] == 0
    for picture in summary["pictures"]:
        assert Path(picture).read_bytes()[:4] == b"\x89PNG"


def test_a_granular_scene_needs_bodies():
    with pytest.raises(ValueError, match="bodies: needs at least 1 entry"):
        driver.load_config({**small_config(), "bodies": []})
