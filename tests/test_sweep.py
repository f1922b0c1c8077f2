"""`granular sweep`: a grid of runs, a summary CSV; dealt over MPI ranks under mpiexec."""
import csv
import os
import shutil
import subprocess
import sys

import pytest
import yaml

from granular.config import ConfigError
from granular.parallel.sweep import load_sweep, run_sweep

BASE = {
    "dim": 2,
    "materials": [{"name": "default", "friction": 0.5, "density": 1.0}],
    "bodies": [{"kind": "single", "position": [0.5, 0.12], "radius": 0.12},
               {"kind": "lattice", "count": 20, "radius": 0.04}],
    "container": {"kind": "box", "lower": [0, 0], "upper": [1, 2]},
    "drive": {"kind": "sinusoidal", "gamma": 2.0, "frequency": 4.0},
    "run": {"step_size": 0.01, "duration": 0.2},
    "output": {"frame_interval": 0.05, "vtk": False, "plots": False},
}


def write_sweep(tmp_path, parameters, **extra):
    (tmp_path / "base.yaml").write_text(yaml.safe_dump(BASE))
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump({"base": "base.yaml", "parameters": parameters, **extra}))
    return path


def read_summary(path):
    with open(path) as handle:
        return list(csv.DictReader(handle))


def test_serial_sweep_runs_every_point(tmp_path):
    path = write_sweep(tmp_path, {"drive.gamma": [0.5, 2.5], "materials.0.friction": [0.2, 0.6]},
                       observables=["final_intruder_height", "packing_fraction"])
    summary = run_sweep(path, tmp_path / "out")
    rows = read_summary(summary)
    assert len(rows) == 4
    assert [(float(r["drive.gamma"]), float(r["materials.0.friction"])) for r in rows] == \
        [(0.5, 0.2), (0.5, 0.6), (2.5, 0.2), (2.5, 0.6)]
    assert all(r["status"] == "ok" for r in rows)
    for r in rows:
        assert (tmp_path / "out" / f"point_{int(r['point']):04d}" / "trajectory.h5").exists()
        assert 0.0 < float(r["packing_fraction"]) < 1.0
    # Gamma = 0.5 never lifts the bed off the floor; Gamma = 2.5 throws it: the intruder's
    # final height differs between the two
    low = [float(r["final_intruder_height"]) for r in rows if float(r["drive.gamma"]) == 0.5]
    high = [float(r["final_intruder_height"]) for r in rows if float(r["drive.gamma"]) == 2.5]
    assert min(abs(a - b) for a in low for b in high) > 1e-4


def test_every_point_is_validated_before_any_run(tmp_path):
    path = write_sweep(tmp_path, {"run.step_size": [0.01, -1.0]})
    with pytest.raises(ConfigError, match="run.step_size: got -1.0"):
        load_sweep(path)
    assert not (tmp_path / "out").exists()


def test_bad_sweep_keys_are_named(tmp_path):
    path = write_sweep(tmp_path, {"drive.gamma": [1.0]}, colour="red")
    with pytest.raises(ConfigError, match="colour: unknown sweep key"):
        load_sweep(path)
    path = write_sweep(tmp_path, {"drive.gamma": 1.0})
    with pytest.raises(ConfigError, match="parameters: expected a mapping"):
        load_sweep(path)


def test_two_mpi_ranks_share_the_grid(tmp_path):
    if shutil.which("mpiexec") is None:
        pytest.skip("mpiexec not found: install MPI (apt-get install openmpi-bin "
                    "libopenmpi-dev) and mpi4py (pip install mpi4py); .ci/run does")
    pytest.importorskip("mpi4py", reason="mpi4py not installed (pip install mpi4py)")
    path = write_sweep(tmp_path, {"drive.gamma": [0.5, 1.5, 2.5], "materials.0.friction": [0.3]})
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")
    result = subprocess.run(["mpiexec", "-n", "2", sys.executable, "-m", "granular.cli",
                             "sweep", str(path), "--out", str(tmp_path / "out")],
                            capture_output=True, text=True, timeout=600, env=env)
    assert result.returncode == 0, result.stderr[-2000:]
    rows = read_summary(tmp_path / "out" / "summary.csv")
    assert len(rows) == 3 and all(r["status"] == "ok" for r in rows)
    assert sorted({r["rank"] for r in rows}) == ["0", "1"]


def test_a_rerun_keeps_the_points_done_and_extends_shorter_ones(tmp_path, capsys):
    path = write_sweep(tmp_path, {"drive.gamma": [0.5, 2.5]},
                       observables=["final_intruder_height"])
    first = read_summary(run_sweep(path, tmp_path / "out"))
    trajectory = tmp_path / "out" / "point_0001" / "trajectory.h5"
    written = trajectory.stat().st_mtime_ns
    from granular.cli import main
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert "point 1/2 (drive.gamma=0.5): already done" in err
    assert "point 2/2 (drive.gamma=2.5): already done" in err
    again = read_summary(tmp_path / "out" / "summary.csv")
    assert again == first                                # the good summary is kept
    assert trajectory.stat().st_mtime_ns == written      # and the run was not redone
    # a longer run.duration in the sweep file extends each point's run
    path = write_sweep(tmp_path, {"drive.gamma": [0.5, 2.5]}, set=["run.duration=0.3"],
                       observables=["final_intruder_height"])
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 0
    assert "extended from 0.2 s" in capsys.readouterr().err
    import h5py
    with h5py.File(trajectory) as f:
        assert f["time"][-1] == pytest.approx(0.3) and f.attrs["complete"]


def test_a_point_holding_another_config_fails_and_the_sweep_exits_nonzero(tmp_path, capsys):
    from granular.cli import main
    path = write_sweep(tmp_path, {"drive.gamma": [0.5, 2.5]},
                       observables=["final_intruder_height"])
    run_sweep(path, tmp_path / "out")
    path = write_sweep(tmp_path, {"drive.gamma": [0.5, 1.5]},
                       observables=["final_intruder_height"])
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "1 point(s) failed" in err and "drive.gamma: 2.5 there, 1.5 in this sweep" in err
    rows = read_summary(tmp_path / "out" / "summary.csv")
    assert rows[0]["status"] == "ok" and float(rows[0]["final_intruder_height"]) > 0
    assert rows[1]["status"].startswith("failed: ") and rows[1]["final_intruder_height"] == "nan"


def test_an_interrupted_point_is_resumed(tmp_path, monkeypatch, capsys):
    from granular import driver
    from granular.integrate import Simulation
    path = write_sweep(tmp_path, {"drive.gamma": [2.5]}, observables=["final_intruder_height"])
    reference = read_summary(run_sweep(path, tmp_path / "whole"))
    original = Simulation.step

    def step(self):
        if self.step_count == 10:
            raise KeyboardInterrupt
        return original(self)

    monkeypatch.setattr(Simulation, "step", step)
    with pytest.raises(driver.RunInterrupted):
        driver.run(tmp_path / "base.yaml", tmp_path / "split" / "point_0000",
                   ["drive.gamma=2.5"], quiet=True)
    monkeypatch.undo()
    rows = read_summary(run_sweep(path, tmp_path / "split", quiet=False))
    assert "point 1/1 (drive.gamma=2.5): resumed" in capsys.readouterr().err
    assert rows[0]["final_intruder_height"] == reference[0]["final_intruder_height"]


def test_mpiexec_without_mpi4py_is_refused_before_any_run(tmp_path, monkeypatch):
    """Without mpi4py every copy mpiexec starts would run the whole grid into the same
    directories."""
    monkeypatch.setitem(sys.modules, "mpi4py", None)
    monkeypatch.setenv("OMPI_COMM_WORLD_SIZE", "4")
    path = write_sweep(tmp_path, {"drive.gamma": [0.5]})
    with pytest.raises(ConfigError, match=r"4 MPI processes, but mpi4py is not installed: "
                                          r"pip install \"granular\[mpi\]\""):
        run_sweep(path, tmp_path / "out")
    assert not (tmp_path / "out" / "point_0000").exists()


def test_a_key_the_run_resolves_matches_its_resolution_and_nothing_else():
    from granular.parallel.sweep import _differences
    stored = {"run": {"cone": "exact", "epsilon": 0.002, "step_size": 0.01}}
    asked = {"run": {"cone": "auto", "epsilon": None, "step_size": 0.01}}
    assert _differences(asked, stored) == []
    asked["run"]["cone"] = "polyhedral"     # a cone given must be the one the run took
    assert _differences(asked, stored) == [("run.cone", "polyhedral", "exact")]
