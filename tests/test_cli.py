"""The command line as a user runs it."""
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "granular.cli", *args], capture_output=True,
                          text=True, timeout=300, **kwargs)


def test_bench_step_prints_one_json_object():
    out = run("bench", "step", "--scene", "pile", "--dim", "2", "--n", "100", "--steps", "2",
              "--json")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    for key in ("ms_neighbor", "ms_assembly", "ms_solve", "contacts", "rows", "peak_rss_mb"):
        assert key in result
    assert result["rows"] == 2 * result["contacts"] > 0


def test_run_writes_the_run_directory_and_its_pictures(tmp_path):
    """The README's main job, shortened: the Brazil-nut config ends with PNG pictures."""
    out = run("run", "configs/brazil_nut_2d.yaml", "--out", str(tmp_path / "run"), "--quiet",
              "--set", "run.duration=3", "--set", "output.vtk=false", cwd=ROOT)
    assert out.returncode == 0, out.stderr
    run_dir = tmp_path / "run"
    for name in ("config.yaml", "trajectory.h5", "log.jsonl", "checkpoint.npz"):
        assert (run_dir / name).exists(), name
    picture = run_dir / "plots" / "overview.png"
    assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len((run_dir / "log.jsonl").read_text().splitlines()) == 30


def test_bad_argument_is_one_line_without_traceback():
    out = run("bench", "step", "--dim", "4")
    assert out.returncode == 2
    assert "Traceback" not in out.stderr and "--dim" in out.stderr
