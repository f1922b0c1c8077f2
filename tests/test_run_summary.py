"""What `granular run` and `granular resume` tell the user: the closing summary line, the
resolved config as plain YAML, a finished run that says so, and one extended by
`--set run.duration=`."""
import h5py
import numpy as np
import pytest
import yaml

from granular import driver
from granular.cli import main
from granular.config import ConfigError, load_config
from test_driver import small_config


def scene(intruder_height=0.15, **run):
    """test_driver's shaken bed of 30 small disks (r 4-5 cm) and an intruder of r = 15 cm at
    the given height."""
    config = small_config(**run)
    config["bodies"][0]["position"] = [0.5, intruder_height]
    return config


def summary_line(capsys) -> str:
    lines = [line for line in capsys.readouterr().err.splitlines()
             if line.startswith("granular: ") and " to t = " in line]
    assert len(lines) == 1, lines
    return lines[0]


def test_a_run_ends_with_steps_wall_time_and_the_intruder(tmp_path, capsys):
    driver.run(scene(), tmp_path / "buried")
    line = summary_line(capsys)
    assert line.startswith("granular: 60 steps to t = 0.3 s, all solved, in ")
    # buried under the bed it cannot surface in 1.5 shakes
    assert line.endswith("; the intruder has not surfaced by t = 0.3 s")
    # dropped from above the bed its top is above the bed's surface layer from the first frame
    driver.run(scene(intruder_height=1.5), tmp_path / "on_top")
    assert "the intruder surfaced at t = 0 s" in summary_line(capsys)


def test_unsolved_steps_are_counted_in_the_summary(tmp_path, capsys):
    config = scene(solver={"name": "osqp", "max_iterations": 1, "fallback": "none"},
                   on_unsolved="warn", duration=0.05)
    with pytest.warns(RuntimeWarning):
        out = driver.run(config, tmp_path / "run")
    with h5py.File(out / "trajectory.h5") as f:
        unsolved = int(np.count_nonzero(f["steps/solved"][:] == 0))
    assert unsolved > 0
    assert f", {unsolved} not solved (their status is in log.jsonl), in " in \
        summary_line(capsys)


def test_quiet_prints_no_summary(tmp_path, capsys):
    driver.run(scene(duration=0.02), tmp_path / "run", quiet=True)
    assert capsys.readouterr().err == ""


def test_the_resolved_config_is_plain_yaml_that_loads_back(tmp_path):
    config = scene()
    config["bodies"][1]["material"] = "default"
    out = driver.run(config, tmp_path / "run", quiet=True)
    text = (out / "config.yaml").read_text()
    assert "&id" not in text and "*id" not in text
    again = load_config(out / "config.yaml", name="x")
    assert again["bodies"] == load_config(config)["bodies"]


def test_resume_of_a_finished_run_says_so_and_changes_nothing(tmp_path, capsys):
    out = driver.run(scene(duration=0.05), tmp_path / "run", quiet=True)
    before = (out / "trajectory.h5").read_bytes()
    assert main(["resume", str(out)]) == 0
    error = capsys.readouterr().err
    assert f"{out} is complete (10 steps, t = 0.05 s)" in error
    assert "--set run.duration=" in error
    assert (out / "trajectory.h5").read_bytes() == before


def test_an_extended_run_equals_the_longer_run(tmp_path, capsys):
    longer = driver.run(scene(duration=0.4), tmp_path / "longer", quiet=True)
    out = driver.run(scene(duration=0.3), tmp_path / "extended", quiet=True)
    assert main(["resume", str(out), "--set", "run.duration=0.4"]) == 0
    assert summary_line(capsys).startswith(
        "granular: 20 steps (resumed at step 60) to t = 0.4 s, all solved, in ")
    with h5py.File(longer / "trajectory.h5") as a, h5py.File(out / "trajectory.h5") as b:
        assert b.attrs["complete"]
        for name in ("time", "position", "velocity", "angular_velocity", "steps/iterations"):
            np.testing.assert_array_equal(b[name][:], a[name][:], err_msg=name)
    assert yaml.safe_load((out / "config.yaml").read_text())["run"]["duration"] == 0.4


def test_resume_refuses_other_keys_and_a_shorter_duration(tmp_path):
    out = driver.run(scene(duration=0.05), tmp_path / "run", quiet=True)
    with pytest.raises(ConfigError, match="run.step_size: cannot change when a run is resumed"):
        driver.resume(out, overrides=["run.step_size=0.001"])
    with pytest.raises(ConfigError, match="run.duration: got 0.04; the run .* already reached"):
        driver.resume(out, overrides=["run.duration=0.04"])


def test_a_run_leaves_no_thread_behind(tmp_path):
    """A process that forks after a run (tests do, peer runners may) must not inherit a lock
    held by a helper thread, such as the monitor thread every tqdm bar starts by default."""
    import threading
    before = threading.active_count()
    driver.run(scene(duration=0.02), tmp_path / "quiet", quiet=True)
    driver.run(scene(duration=0.02), tmp_path / "loud")
    assert threading.active_count() == before
