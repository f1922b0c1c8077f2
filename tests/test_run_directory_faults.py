"""Run directories under faults: a writer killed at any instant, damaged or foreign files,
two runs racing for one directory, Ctrl-C inside the solver, a full disk at the first frame,
blow-ups, and configs that fail while the scene is built. Nothing a run reported is lost,
nothing damaged or foreign is resumed from, and every refusal is one line."""
from __future__ import annotations

import os
import random
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest
import yaml

from granular import cli, driver
from granular.config import ConfigError, load_config
from granular.integrate import Simulation, SimulationError
from granular.io.hdf5 import (TrajectoryWriter, committed_frames,
                              open_trajectory)
from granular.io.vtk import VTKWriter
from granular.scene.from_config import build_scene
from postprocess.trajectory import load_trajectory
from scenes import interrupt_at, shaken_box_config


def small_config(**run):
    return shaken_box_config(vtk=True, **run)


def interrupted_run(tmp_path, monkeypatch, step=33, **run):
    out = tmp_path / "run"
    interrupt_at(monkeypatch, step)
    with pytest.raises(driver.RunInterrupted):
        driver.run(small_config(**run), out, quiet=True)
    monkeypatch.undo()
    return out


def vtk_times(out: Path) -> list[float]:
    """The times frames.pvd lists (its frames, not the walls' part)."""
    from xml.etree import ElementTree
    root = ElementTree.parse(out / "vtk" / VTKWriter.PVD_NAME).getroot()
    return [float(e.get("timestep")) for e in root.iter("DataSet") if e.get("part") == "0"]


def one_line(capsys, argv, code=2) -> str:
    assert cli.main(argv) == code
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


# ---- a writer killed at random instants -------------------------------------------------------
class _Model:
    """What TrajectoryWriter reads of a model: 400 disks, 3 walls."""
    dim, body_count = 2, 400
    radius = np.full(400, 0.01)
    mass = np.ones(400)
    material = np.zeros(400, dtype=np.int64)
    material_names = ["default"]
    walls = SimpleNamespace(count=3, normal=np.eye(2)[[1, 0, 0]], group=["floor"] * 3,
                            cycle_periods=lambda: np.zeros(3))


def _frame(k: int):
    rng = np.random.default_rng(k)
    state = SimpleNamespace(position=rng.random((400, 2)), velocity=rng.random((400, 2)),
                            angular_velocity=rng.random((400, 1)),
                            orientation=rng.random((400, 1)))
    return 0.01 * k, state, np.full((3, 2), float(k))


def _stats(step: int):
    from granular.integrate import StepStats
    return StepStats(step=step, time=step * 1e-3, contacts=1, rows=3, nnz=9, iterations=5,
                     residual=1e-7, violation=0.0, status="solved", solved=True,
                     solver_setup=False, seconds_neighbor=0.0, seconds_assembly=0.0,
                     seconds_solve=0.0, seconds_integrate=0.0, min_gap=0.0)


def _writer_child(path: Path, report: int, resume_from: int | None) -> None:
    """Writes frames (2 steps each) as fast as it can and reports each once write_frame has
    returned; killed by the parent."""
    if resume_from is None:
        writer, start = TrajectoryWriter(path, _Model, 1e-3, 1e-3, "run-A"), 0
    else:
        writer = TrajectoryWriter(path, _Model, 1e-3, 1e-3, "run-A", frame_count=resume_from,
                                  step_count=2 * resume_from)
        start = resume_from
    os.write(report, b"open\n")
    for k in range(start, 10_000):
        writer.add_step(_stats(2 * k))
        writer.add_step(_stats(2 * k + 1))
        writer.write_frame(*_frame(k))
        os.write(report, f"{k + 1}\n".encode())


def _kill_writer_once(path: Path, rng: random.Random, resume_from: int | None) -> int:
    """Forks a writer, kills it after a random delay; returns the frames it reported."""
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        os.close(read)
        try:
            _writer_child(path, write, resume_from)
        finally:
            os._exit(0)
    os.close(write)
    received = b""
    deadline = time.monotonic() + 20
    while b"open\n" not in received and time.monotonic() < deadline:
        if select.select([read], [], [], 0.1)[0]:
            received += os.read(read, 65536)
    time.sleep(rng.uniform(0.0, 0.25))
    os.kill(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
    while chunk := os.read(read, 65536):
        received += chunk
    os.close(read)
    lines = [line for line in received.decode().split("\n") if line.isdigit()]
    return int(lines[-1]) if lines else (resume_from or 0)


@pytest.mark.parametrize("kills", [pytest.param(20, id="ci"),
                                   pytest.param(300, id="full", marks=pytest.mark.slow)])
def test_a_writer_killed_at_random_keeps_every_reported_frame(tmp_path, kills, request):
    """SIGKILL at random instants (mid-frame, mid-flush, mid-resume rewrite): the file always
    opens, holds every frame the writer reported with the values written and intact
    checksums, and a resume continues it. Before SWMR and the checksums a kill during a flush
    could leave "bad heap index" (1 in 15 suite runs)."""
    if kills == 300 and not request.config.getoption("--full"):
        pytest.skip("the 300-kill version runs with --full")
    rng = random.Random(16)
    path = tmp_path / "trajectory.h5"
    reported_before = None
    for attempt in range(kills):
        resume = reported_before is not None and reported_before > 0 and attempt % 2 == 1
        reported = _kill_writer_once(path, rng, reported_before if resume else None)
        with open_trajectory(path) as f:
            held = committed_frames(f, verify=True)
            assert held >= reported, (attempt, held, reported)
            for k in {0, reported // 2, reported - 1} - {-1}:
                if k < reported:
                    t, state, walls = _frame(k)
                    assert f["time"][k] == t
                    np.testing.assert_array_equal(f["position"][k], state.position)
                    np.testing.assert_array_equal(f["walls/point"][k], walls)
            assert min(f["steps"][n].shape[0] for n in f["steps"]) >= 2 * reported
        reported_before = reported


def test_a_damaged_frame_is_named_and_not_resumed_from(tmp_path, monkeypatch, capsys):
    """4 KB of random bytes inside trajectory.h5 went unnoticed (a run marked complete with
    positions of 1e306): every frame carries a CRC-32 and a resume checks them all."""
    out = interrupted_run(tmp_path, monkeypatch)
    with h5py.File(out / "trajectory.h5", "r") as f:
        offset = f["position"].id.get_chunk_info(2).byte_offset   # frame 2's positions
    with open(out / "trajectory.h5", "r+b") as handle:
        handle.seek(offset + 8)
        handle.write(np.random.default_rng(0).bytes(64))
    err = one_line(capsys, ["resume", str(out), "--quiet"])
    assert "frame 2 (t = 0.05 s) does not match its checksum" in err


def test_a_truncated_or_empty_checkpoint_is_one_line(tmp_path, monkeypatch, capsys):
    out = interrupted_run(tmp_path, monkeypatch)
    checkpoint = out / "checkpoint.npz"
    whole = checkpoint.read_bytes()
    for damaged in (whole[: len(whole) // 2], b""):
        checkpoint.write_bytes(damaged)
        err = one_line(capsys, ["resume", str(out), "--quiet"])
        assert "checkpoint.npz: damaged" in err


def test_a_deleted_trajectory_is_refused_and_not_recreated(tmp_path, monkeypatch, capsys):
    out = interrupted_run(tmp_path, monkeypatch)
    (out / "trajectory.h5").unlink()
    assert "trajectory.h5: missing" in one_line(capsys, ["resume", str(out), "--quiet"])
    assert not (out / "trajectory.h5").exists()


def test_a_checkpoint_from_another_run_is_refused(tmp_path, monkeypatch, capsys):
    """A checkpoint copied from another run was accepted and its bodies jumped 15 m: config,
    trajectory and checkpoint carry the run id (the hash of the resolved config)."""
    out = interrupted_run(tmp_path, monkeypatch)
    other = tmp_path / "other"
    interrupt_at(monkeypatch, 20)
    with pytest.raises(driver.RunInterrupted):
        driver.run(small_config(seed=1), other, quiet=True)
    monkeypatch.undo()
    identity = driver.run_id(load_config(out / "config.yaml"))
    assert (out / "config.yaml").read_text().startswith(f"# run {identity}")
    (out / "checkpoint.npz").write_bytes((other / "checkpoint.npz").read_bytes())
    assert "belongs to another run" in one_line(capsys, ["resume", str(out), "--quiet"])
    (out / "trajectory.h5").write_bytes((other / "trajectory.h5").read_bytes())
    (out / "checkpoint.npz").write_bytes((other / "checkpoint.npz").read_bytes())
    assert "belongs to another run" in one_line(capsys, ["resume", str(out), "--quiet"])


# ---- the run directory: one run at a time, never over other files ----------------------------
def test_a_directory_in_use_is_refused(tmp_path):
    """The "holds a run" check and the create were separate: two runs into one --out could
    both go ahead. The directory is locked for the whole run."""
    out = tmp_path / "run"
    out.mkdir()
    with driver._lock(out):
        with pytest.raises(ConfigError, match="in use by another granular run"):
            driver.run(small_config(duration=0.02), out, quiet=True)
        assert sorted(p.name for p in out.iterdir()) == [driver.LOCK_NAME]
    driver.run(small_config(duration=0.02), out, quiet=True)


def test_two_runs_racing_for_one_directory_one_wins(tmp_path):
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(small_config(duration=0.05)))
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    runs = [subprocess.Popen([sys.executable, "-m", "granular.cli", "run", str(path), "--out",
                              str(out), "--quiet"], env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = sorted((p.wait(300), p.stderr.read()) for p in runs)
    assert [code for code, _ in results] == [0, 2], results
    assert "in use by another granular run" in results[1][1] or "already holds" in results[1][1]
    trajectory = load_trajectory(out)
    assert trajectory.frame_count == 3   # one run's frames, not two


def test_a_non_empty_directory_without_a_run_is_refused(tmp_path, capsys):
    out = tmp_path / "thesis"
    out.mkdir()
    (out / "chapter1.tex").write_text("precious")
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(small_config(duration=0.02)))
    err = one_line(capsys, ["run", str(path), "--out", str(out), "--quiet"])
    assert "is not empty (chapter1.tex) and holds no run" in err
    assert (out / "chapter1.tex").read_text() == "precious"
    assert sorted(p.name for p in out.iterdir()) == [".lock", "chapter1.tex"]


def test_a_config_error_found_building_the_scene_leaves_no_directory(tmp_path):
    config = small_config()
    config["bodies"][1]["count"] = 100_000     # a lattice of this many does not fit the box
    with pytest.raises(ConfigError, match="^bodies.1"):
        driver.run(config, tmp_path / "run", quiet=True)
    assert not (tmp_path / "run").exists()


def test_failed_runs_and_resumes_add_no_frames(tmp_path, monkeypatch):
    """Each failed run or resume added another t = 0 frame (4 after 3 attempts)."""
    def fail(self):
        raise SimulationError(f"step {self.step_count}: injected")

    monkeypatch.setattr(Simulation, "step", fail)
    out = tmp_path / "run"
    with pytest.raises(SimulationError, match="injected"):
        driver.run(small_config(), out, quiet=True)
    for _ in range(3):
        with pytest.raises(SimulationError, match="injected"):
            driver.resume(out, quiet=True)
    trajectory = load_trajectory(out)
    assert trajectory.frame_count == 1 and trajectory.time[0] == 0.0
    assert vtk_times(out) == [0.0]


# ---- Ctrl-C -----------------------------------------------------------------------------------
def test_ctrl_c_inside_osqp_is_not_swallowed(monkeypatch):
    """OSQP catches SIGINT while it solves and returns 'interrupted'; its retry then cleared
    it and the run went on (2 of 7 tries ran all their steps and exited 0). The signal is
    sent 0.1 s into a solve of 2 x 10^4 iterations (seconds)."""
    import osqp
    import scipy.sparse as sp
    from granular.qp.osqp_solver import OSQPSettings, OSQPSolver
    original = osqp.OSQP.solve

    def solve_with_ctrl_c(self, *args, **kwargs):
        threading.Timer(0.1, os.kill, (os.getpid(), signal.SIGINT)).start()
        return original(self, *args, **kwargs)

    monkeypatch.setattr(osqp.OSQP, "solve", solve_with_ctrl_c)
    rng = np.random.default_rng(3)
    n, m = 300, 600
    matrix = sp.random(m, n, density=0.05, random_state=4, format="csr")
    qp = SimpleNamespace(n_rows=m, n_vars=n, nnz=matrix.nnz, same_pattern=False,
                         q=rng.standard_normal(n), lower=-np.abs(rng.standard_normal(m)),
                         values=matrix.data, matrix=lambda: matrix.tocsc())
    solver = OSQPSolver(OSQPSettings(tolerance=1e-15, max_iterations=20_000))
    with pytest.raises(KeyboardInterrupt):
        solver.solve(qp, np.zeros(n), np.zeros(m))


def _run_until_interrupted(tmp_path, delay_steps: int, number=signal.SIGINT):
    config = small_config(duration=3.0, step_size=0.002)
    config["bodies"][1]["count"] = 120
    config["output"].update(frame_interval=0.01, checkpoint_frames=7)
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(config))
    out = tmp_path / f"run{delay_steps}"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    process = subprocess.Popen([sys.executable, "-m", "granular.cli", "run", str(path), "--out",
                                str(out), "--quiet"], env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)
    log = out / "log.jsonl"
    deadline = time.time() + 300
    while time.time() < deadline and process.poll() is None:
        if log.exists() and len(log.read_bytes().splitlines()) > delay_steps:
            break
        time.sleep(0.01)
    process.send_signal(number)
    code, err = process.wait(120), process.stderr.read()
    return out, code, err


@pytest.mark.parametrize("delay_steps, number", [(40, signal.SIGINT), (57, signal.SIGINT),
                                                 (83, signal.SIGTERM)])
def test_ctrl_c_always_stops_with_a_checkpoint_and_matching_vtk(tmp_path, delay_steps, number):
    """A real SIGINT (Ctrl-C) or SIGTERM (a batch scheduler's) to `granular run`: exit 130, a
    checkpoint, and vtk/frames.pvd lists the frames of trajectory.h5 (after a resume too:
    before, one could be missing and every later .vtu was shifted by one)."""
    out, code, err = _run_until_interrupted(tmp_path, delay_steps, number)
    assert code == 130 and "interrupted at step" in err, err
    assert (out / "checkpoint.npz").exists()
    assert cli.main(["resume", str(out), "--quiet"]) == 0
    trajectory = load_trajectory(out)
    assert trajectory.frame_count == 301
    np.testing.assert_allclose(vtk_times(out), trajectory.time, rtol=0, atol=1e-12)


def test_vtk_frames_lost_by_a_kill_are_rewritten_on_resume(tmp_path, monkeypatch):
    """A kill between the trajectory.h5 and the .vtu write of a frame left VTK one frame
    short; the resume writes it from trajectory.h5."""
    out = interrupted_run(tmp_path, monkeypatch)
    model, _ = build_scene(load_config(out / "config.yaml")).build()
    vtk = VTKWriter(out / "vtk", model)
    vtk.truncate(vtk.frame_count - 2)
    driver.resume(out, quiet=True)
    trajectory = load_trajectory(out)
    np.testing.assert_allclose(vtk_times(out), trajectory.time, rtol=0, atol=1e-12)
    with open_trajectory(out / "trajectory.h5") as f:
        assert f.attrs["complete"]


# ---- a full disk at the first frame -----------------------------------------------------------
@pytest.fixture
def tiny_disk(tmp_path):
    """A 64 KiB tmpfs (needs mount permission; skipped without)."""
    mount = tmp_path / "tiny"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mount)],
                          capture_output=True)
    if done.returncode != 0:
        pytest.skip("cannot mount a small tmpfs here")
    yield mount
    subprocess.run(["umount", str(mount)], check=False)


def test_a_full_disk_at_the_first_frame_is_one_line(tiny_disk, tmp_path):
    """A real ENOSPC while trajectory.h5 is created: 81 lines of h5py tracebacks and a
    segfault (exit 139) before; now one line, exit 2, and the directory left empty."""
    config = small_config(duration=0.05)
    config["bodies"][1].update(count=2000, size={"distribution": "mono", "value": 0.005})
    config["container"]["upper"] = [1.0, 1.0]
    config["drive"] = {"kind": "none"}
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(config))
    out = tiny_disk / "run"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    done = subprocess.run([sys.executable, "-m", "granular.cli", "run", str(path), "--out",
                           str(out), "--quiet"], env=env, capture_output=True, text=True)
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert "No space left on device" in done.stderr and "nothing was kept" in done.stderr
    assert sorted(p.name for p in out.iterdir()) == [".lock"]


# ---- blow-ups and scenes the config must refuse -----------------------------------------------
def test_a_blow_up_stops_naming_body_and_step_after_a_checkpoint(tmp_path, monkeypatch):
    original = Simulation.step

    def step(self):
        if self.step_count == 17:
            self.state.velocity[2, 1] = 1e12   # up, finite, but faster than light
        return original(self)

    monkeypatch.setattr(Simulation, "step", step)
    config = small_config()
    config["bodies"] = [{"kind": "single", "position": [0.2 * k + 0.2, 1.0], "radius": 0.05}
                        for k in range(4)]       # in free flight: nothing above body 2
    config["container"] = {"kind": "floor", "lower": [0, 0]}
    config["drive"] = {"kind": "none"}
    with pytest.raises(SimulationError) as error:
        driver.run(config, tmp_path / "run", quiet=True)
    message = str(error.value)
    assert "step 17: body 2 would move at 1e+12 m/s" in message
    assert "faster than light" in message
    assert "checkpoint of step 17 written" in message
    assert int(np.load(tmp_path / "run" / "checkpoint.npz")["step_count"]) == 17


@pytest.mark.parametrize("change, key", [
    (dict(gravity=[0.0, -1e305]), "gravity"),
    (dict(drive=dict(kind="sinusoidal", amplitude=1e300, frequency=5.0)), "drive.amplitude"),
])
def test_a_scene_that_can_only_blow_up_is_refused(change, key):
    with pytest.raises(ConfigError, match=f"^{key}: .*faster than light|^{key}: .*speed of light"):
        load_config({**small_config(), **change})


@pytest.mark.parametrize("change, key", [
    (lambda c: c["bodies"][1].update(count=10**8), "bodies.1.count"),
    (lambda c: (c.update(dim=3, container=dict(kind="floor", lower=[0, 0, 0]),
                         drive=dict(kind="none"),
                         bodies=[dict(kind="single", position=[0, 0, 1], radius=0.1)]),
                c["run"].update(cone_facets=10**9)), "run.cone_facets"),
    (lambda c: c["run"].update(solver=dict(max_iterations=2**31)), "run.solver.max_iterations"),
])
def test_sizes_are_checked_before_anything_is_allocated(change, key):
    config = small_config()
    change(config)
    with pytest.raises(ConfigError, match=f"^{key}: got"):
        load_config(config)


def test_no_container_runs(tmp_path):
    """container.kind: none failed at the first frame ("All chunk dimensions must be
    positive": no walls) and left a broken directory."""
    config = small_config(duration=0.05)
    config["container"] = {"kind": "none"}
    config["drive"] = {"kind": "none"}
    config["bodies"] = [{"kind": "lattice", "count": 4, "radius": 0.1,
                         "region": {"lower": [0, 0], "upper": [1, 1]}}]
    trajectory = load_trajectory(driver.run(config, tmp_path / "run", quiet=True))
    assert trajectory.frame_count == 3 and trajectory.wall_point.shape == (3, 0, 2)
    # free fall, no contacts: y(t) = y0 - g t^2 / 2
    np.testing.assert_allclose(trajectory.position[-1, :, 1] - trajectory.position[0, :, 1],
                               -0.5 * 9.81 * 0.05**2, rtol=0.1)


@pytest.mark.parametrize("group, key", [
    ({"kind": "single", "position": [1.5, 0.5], "radius": 0.1}, "bodies.0.position"),
    ({"kind": "single", "position": [0.05, 0.5], "radius": 0.1}, "bodies.0.position"),
    ({"kind": "lattice", "count": 4, "radius": 0.05,
      "region": {"lower": [-1, 0], "upper": [0.5, 1]}}, "bodies.0.region"),
])
def test_a_body_outside_the_box_is_refused_naming_its_group(group, key, tmp_path):
    """It was pushed back in at 17 m/s by the recovery term."""
    config = small_config()
    config["bodies"] = [group]
    with pytest.raises(ConfigError, match=f"^{key}: body 0 .*outside the container box"):
        driver.run(config, tmp_path / "run", quiet=True)
    assert not (tmp_path / "run").exists()


def test_above_an_open_top_is_fine(tmp_path):
    config = small_config(duration=0.02)
    config["bodies"] = [{"kind": "single", "position": [0.5, 2.5], "radius": 0.1}]
    driver.run(config, tmp_path / "run", quiet=True)


def test_unicode_material_names_run(tmp_path):
    """An ascii codec error after the files were created, before."""
    config = small_config(duration=0.02)
    config["materials"] = [{"name": "verre_\u00e9\u00df\u6c34", "density": 1.0}]
    for group in config["bodies"]:
        group["material"] = "verre_\u00e9\u00df\u6c34"
    config["container"]["material"] = "verre_\u00e9\u00df\u6c34"
    out = driver.run(config, tmp_path / "run", quiet=True)
    with open_trajectory(out / "trajectory.h5") as f:
        names = [n.decode() for n in f["material_names"][()]]
    assert "verre_\u00e9\u00df\u6c34" in names


@pytest.mark.parametrize("size", [{"radius": 0}, {"size": {"distribution": "mono", "value": 0}}])
def test_radius_zero_names_the_key(size):
    config = small_config()
    config["bodies"] = [{"kind": "single", "position": [0.5, 0.5], **size}]
    key = "bodies.0.radius" if "radius" in size else "bodies.0.size.value"
    with pytest.raises(ConfigError, match=f"^{key}: got 0"):
        load_config(config)
