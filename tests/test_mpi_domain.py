"""One simulation over MPI ranks (granular/parallel/stepper.py): on 1, 2 and 4 ranks
(oversubscribed) the drifting pile of tests/scenes.py gives the one-rank stepper's positions
and velocities to the solver's tolerance, with bodies migrating across the cuts, every
contact found on exactly one rank and exactly the ghosts within reach."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from granular import Simulation
from granular.config import ConfigError
from granular.parallel.domain import Decomposition, choose_grid, validate_grid
from granular.qp import DualSolver

from scenes import drifting_pile

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))
from mpi_pile import (FALLBACK_ITERATIONS, FALLBACK_STEPS, STEPS, STEP_SIZE,  # noqa: E402
                      TOLERANCE)


def mpiexec(ranks: int, *args, cwd=None):
    if shutil.which("mpiexec") is None:
        pytest.skip("mpiexec not found: install MPI (apt-get install openmpi-bin "
                    "libopenmpi-dev) and mpi4py (pip install mpi4py); .ci/run does")
    pytest.importorskip("mpi4py", reason="mpi4py not installed (pip install mpi4py)")
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1",
               PYTHONPATH=os.pathsep.join([str(HERE.parent), str(HERE),
                                           os.environ.get("PYTHONPATH", "")]))
    return subprocess.run(["mpiexec", "-n", str(ranks), sys.executable, *args], env=env,
                          cwd=cwd, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def one_rank():
    """The one-rank stepper (integrate/stepper.py) with the dual solver on the same piles."""
    reference = {}
    for dim in (2, 3):
        model, state = drifting_pile(dim)
        sim = Simulation(model, state, step_size=STEP_SIZE, recheck_contacts=False,
                         solver=DualSolver(tolerance=TOLERANCE, max_iterations=20000))
        sim.run(STEPS)
        reference[dim] = dict(position=state.position, velocity=state.velocity,
                              contacts=[s.contacts for s in sim.history],
                              keys=sim.contacts.key, radius=model.radius[0])
    return reference


@pytest.mark.parametrize("ranks, grid", [(1, "auto"), (2, "rebalance"), (4, "square")])
def test_ranks_give_the_one_rank_trajectory(ranks, grid, one_rank, tmp_path):
    out = tmp_path / "result.npz"
    result = mpiexec(ranks, str(HERE / "mpi_pile.py"), str(out), grid)
    assert result.returncode == 0, result.stderr[-3000:]
    got = np.load(out)
    for dim in (2, 3):
        ref = one_rank[dim]
        assert all(got[f"{dim}d_solved"])
        assert int(np.prod(got[f"{dim}d_grid"])) == ranks
        # each contact on exactly one rank: the union over ranks is the one-rank set
        keys = got[f"{dim}d_keys"]
        assert keys.size == np.unique(keys).size
        np.testing.assert_array_equal(np.sort(keys), ref["keys"])
        assert list(got[f"{dim}d_contacts"]) == ref["contacts"]
        assert all(got[f"{dim}d_ghosts_right"])
        if ranks > 1:
            assert got[f"{dim}d_migrated"] > 0, "no body crossed a cut: the test lost its point"
        if grid == "rebalance":
            assert got[f"{dim}d_rebalances"] >= 1
        # the solver stops at a relative residual of 1e-9 of speeds ~2 m/s: the runs agree
        # far below a micrometre and a micrometre per second after 12 steps
        np.testing.assert_allclose(got[f"{dim}d_position"], ref["position"], rtol=0,
                                   atol=1e-6 * ref["radius"])
        np.testing.assert_allclose(got[f"{dim}d_velocity"], ref["velocity"], rtol=0, atol=1e-6)


def test_unsolved_distributed_steps_fall_back(tmp_path):
    """A distributed dual solve that misses its tolerance is not left unsolved: its rows are
    solved again by the fallback solver (Clarabel, on rank 0), as the one-rank stepper does
    with the same short dual solve, and the two runs agree to the fallback's accuracy."""
    from granular.qp import ClarabelSolver

    model, state = drifting_pile(2)
    sim = Simulation(model, state, step_size=STEP_SIZE, fallback_solver=ClarabelSolver(),
                     recheck_contacts=False,
                     solver=DualSolver(tolerance=TOLERANCE, max_iterations=FALLBACK_ITERATIONS,
                                       retry_factor=1))
    with pytest.warns(RuntimeWarning, match="fallback clarabel"):
        sim.run(FALLBACK_STEPS)
    out = tmp_path / "result.npz"
    result = mpiexec(2, str(HERE / "mpi_pile.py"), str(out), "fallback")
    assert result.returncode == 0, result.stderr[-3000:]
    got = np.load(out)
    assert sim.fallbacks == FALLBACK_STEPS and got["2d_fallbacks"] == FALLBACK_STEPS
    assert all(s.startswith("solved") for s in got["2d_status"]), got["2d_status"]
    assert all(got["2d_solved"])
    assert "fallback clarabel on rank 0" in result.stderr
    np.testing.assert_allclose(got["2d_position"], state.position, rtol=0,
                               atol=1e-6 * model.radius[0])
    np.testing.assert_allclose(got["2d_velocity"], state.velocity, rtol=0, atol=1e-5)


def test_a_shallow_wedge_over_ranks_is_solved_without_its_recovery(tmp_path):
    """As on one rank (test_hard_cases): the step the gathered fallback proves infeasible is
    solved again without the overlaps' recovery, the overlap kept, and the status says so."""
    out = tmp_path / "result.npz"
    result = mpiexec(2, str(HERE / "mpi_pile.py"), str(out), "wedge")
    assert result.returncode == 0, result.stderr[-3000:]
    got = np.load(out)
    assert bool(got["solved"]) and int(got["dropped"]) == 1
    assert "overlaps' recovery dropped, infeasible with it" in str(got["status"])
    assert "solved without the recovery, the overlaps kept" in result.stderr
    np.testing.assert_allclose(got["after"], got["before"], rtol=0, atol=1e-7)


def test_distributed_dual_does_not_call_diverged_impulses_solved():
    """As on one rank (test_interior_point's squeezed rows): x >= 1 and -x >= 1 have no
    velocity; the impulses grow until the natural map rounds to 0 (1.8e16 after 320
    iterations), which read "solved" with the rows 1 m/s apart. One rank, its reductions
    the identity (no MPI needed), no halo."""
    from granular.parallel.distributed_dual import DistributedDual
    from granular.qp import SolveStatus
    from test_interior_point import one_variable_qp

    class OneRank(DistributedDual):
        def _sum(self, *values):
            return np.array(values, float)

        def _max(self, value):
            return float(value)

    class Alone:
        def Get_size(self):
            return 1

    class NoHalo:
        def sum_into_owners(self, x):
            pass

        def copy_to_ghosts(self, x):
            pass

    qp = one_variable_qp([1.0, -1.0], [1.0, 1.0])
    result = OneRank(Alone(), tolerance=1e-6).solve(qp, np.zeros(2), NoHalo(),
                                                    np.ones(1, bool), np.arange(2))
    assert result.status is SolveStatus.MAX_ITERATIONS and not result.solved
    assert "diverged" in result.detail and result.violation == pytest.approx(1.0)


def test_grid_cuts_the_least_area():
    assert choose_grid([4.0, 1.0], 4) == (4, 1)          # a wide 2D bed: cuts across x
    assert choose_grid([1.0, 1.0, 1.0], 8) == (2, 2, 2)
    assert choose_grid([1.0, 1.0, 0.1], 4) == (2, 2, 1)  # a flat 3D bed is not cut in z
    assert choose_grid([1.0, 1.0, 1.0], 7) in ((7, 1, 1),)


def test_decomposition_key_is_checked():
    assert validate_grid(None, 3, 4) is None
    assert validate_grid([2, 2, 1], 3, 4) == (2, 2, 1)
    with pytest.raises(ConfigError, match=r"run.decomposition: \[2, 2, 2\] makes 8 boxes, "
                                          r"but mpiexec started 4 ranks"):
        validate_grid([2, 2, 2], 3, 4)
    with pytest.raises(ConfigError, match=r"run.decomposition: got \[2.5, 2\]; expected 2 whole"):
        validate_grid([2.5, 2], 2, 5)


def test_every_point_has_one_owner():
    decomposition = Decomposition((2, 3), [np.array([0.5]), np.array([0.2, 0.7])])
    points = np.array([[0.1, 0.1], [0.9, 0.1], [0.1, 0.5], [0.9, 0.9], [-5.0, 9.0]])
    np.testing.assert_array_equal(decomposition.rank_of(points), [0, 3, 1, 5, 2])
    for rank, point in zip(decomposition.rank_of(points), points):
        lower, upper = decomposition.box(rank)
        assert np.all(lower <= point) and np.all(point <= upper)
    assert decomposition.partners(0, 0.05) == [1, 3, 4]
    assert decomposition.partners(0, 1.0) == [1, 2, 3, 4, 5]


BRAZIL_NUT = HERE.parent / "configs" / "brazil_nut_2d.yaml"
# the dual solver on every rank count, tight enough that runs of different rank counts agree
# far below a disk's size (docs/parallel.md: 8e-8 m after 10 steps at 1e-10)
TIGHT = ["--set", "run.solver.name=dual", "--set", "run.solver.tolerance=1e-10",
         "--set", "run.solver.max_iterations=20000", "--set", "output.frame_interval=0.1",
         "--set", "output.plots=false", "--set", "run.recheck_contacts=false"]


def one_rank_run(tmp_path, duration: float):
    """The same scene run on one rank (driver.run in this process), read back."""
    from granular.driver import run
    from granular.io.hdf5 import read_trajectory

    out = run(BRAZIL_NUT, tmp_path / f"one_rank_{duration:g}",
              [t for t in TIGHT if t != "--set"] + [f"run.duration={duration}"], quiet=True)
    return read_trajectory(out)


def assert_same_trajectory(got, ref):
    """Frames at the same times, every body where the one-rank run put it to the solver's
    tolerance (a disk is 0.4-0.5 m across; a misplaced slot or frame is off by metres)."""
    np.testing.assert_allclose(got.time, ref.time, rtol=0, atol=1e-9)
    assert got.position.shape == ref.position.shape
    np.testing.assert_allclose(got.position, ref.position, rtol=0, atol=2e-6)
    np.testing.assert_allclose(got.velocity, ref.velocity, rtol=0, atol=2e-5)
    np.testing.assert_allclose(got.angular_velocity, ref.angular_velocity, rtol=0, atol=2e-5)
    np.testing.assert_allclose(got.orientation, ref.orientation, rtol=0, atol=2e-6)


def test_mpiexec_trajectory_is_the_one_rank_trajectory(tmp_path):
    """`mpiexec -n 2 granular run`, then `resume` on 2 ranks: each rank writes its own part
    of every frame (trajectory_parts/), trajectory.h5 joins them by virtual datasets, and
    io/hdf5.py reads
    it as the one-rank run's trajectory in global body order; `granular plot` draws it;
    log.jsonl has the bodies and contacts of every rank per step; vtk/ a .vtu per rank
    joined by the .pvtu that frames.pvd lists."""
    import h5py
    import meshio
    from granular.cli import main
    from granular.io.hdf5 import read_trajectory

    out = tmp_path / "run"
    result = mpiexec(2, "-m", "granular.cli", "run", str(BRAZIL_NUT), "--out", str(out),
                     *TIGHT, "--set", "run.duration=0.2", "--quiet")
    assert result.returncode == 0, result.stderr[-3000:]
    # --quiet prints the run directory and nothing else (OpenMPI gives each rank a terminal,
    # where numba's colorama once added a reset sequence at exit: granular/__init__.py)
    assert result.stdout == f"{out}\n"
    # resumed on the same rank count: the second segment has the parts of 2 ranks again
    result = mpiexec(2, "-m", "granular.cli", "resume", str(out), "--set", "run.duration=0.3",
                     "--quiet")
    assert result.returncode == 0, result.stderr[-3000:]
    with h5py.File(out / "trajectory.h5", "r") as f:
        assert f.attrs["layout"] == "ranked" and "position" not in f
        assert f["ranked/position"].is_virtual
        counts = f["ranked/count"][()]
    assert sorted(p.name for p in (out / "trajectory_parts").iterdir()) == \
        ["s000_r00000.h5", "s000_r00001.h5", "s001_r00000.h5", "s001_r00001.h5"]
    assert np.all(counts > 0) and np.all(counts.sum(axis=1) == 201)   # every body once
    trajectory = read_trajectory(out)
    assert_same_trajectory(trajectory, one_rank_run(tmp_path, 0.3))
    assert main(["plot", str(out)]) == 0
    assert (out / "plots" / "overview.png").stat().st_size > 10_000
    lines = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert [line["step"] for line in lines] == [0, 1, 2]
    for line in lines:
        assert sum(line["ranks"]["bodies"]) == 201
        assert sum(line["ranks"]["contacts"]) == line["contacts"]
        assert len(line["ranks"]["ghosts"]) == 2 and min(line["ranks"]["ghosts"]) > 0
    pvd = (out / "vtk" / "frames.pvd").read_text()
    assert pvd.count(".pvtu") == 4 and "frame_00003.pvtu" in pvd
    pvtu = (out / "vtk" / "frame_00003.pvtu").read_text()
    pieces = [out / "vtk" / f"frame_00003_r{rank:04d}.vtu" for rank in (0, 1)]
    assert all(f'Source="{p.name}"' in pvtu for p in pieces)
    ids = np.concatenate([meshio.read(p).point_data["body_id"] for p in pieces])
    np.testing.assert_array_equal(np.sort(ids), np.arange(201))


def wait_for_steps(path: Path, steps: int, process, timeout: float = 240.0) -> None:
    import time
    waited = 0.0
    while waited < timeout and process.poll() is None:
        if path.exists() and len(path.read_text().splitlines()) >= steps:
            return
        time.sleep(0.2)
        waited += 0.2
    raise AssertionError(f"{path} never reached {steps} steps")


def test_interrupt_and_resume_over_rank_counts(tmp_path):
    """A run started on one rank is resumed over 2 ranks (1 -> 2: its one-rank frames become
    the first segment of the ranked trajectory), stopped there by SIGTERM to its ranks,
    resumed over 4 ranks (2 -> 4) and killed there, then resumed on one (4 -> 1): the
    checkpoint per rank holds the state where the signal stopped it, nothing the stopped run
    wrote is lost, the killed one's file reads, and the whole trajectory is the
    uninterrupted one-rank run's to the solver's tolerance."""
    import signal
    from granular.driver import resume, run
    from granular.io.checkpoint import read_checkpoint
    from granular.io.hdf5 import read_trajectory

    out = tmp_path / "run"
    run(BRAZIL_NUT, out, [t for t in TIGHT if t != "--set"] + ["run.duration=0.1"],
        quiet=True)
    if shutil.which("mpiexec") is None:
        pytest.skip("mpiexec not found: install MPI (apt-get install openmpi-bin)")
    pytest.importorskip("mpi4py", reason="mpi4py not installed (pip install mpi4py)")
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1",
               PYTHONPATH=os.pathsep.join([str(HERE.parent), os.environ.get("PYTHONPATH", "")]))
    def launch(ranks: int):
        return subprocess.Popen(["mpiexec", "-n", str(ranks), sys.executable, "-m",
                                 "granular.cli", "resume", str(out), "--set",
                                 "run.duration=3.0", "--quiet"], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def signal_ranks(process, number):
        # to every rank, as a batch scheduler stops a job (srun, scancel); mpiexec turns a
        # Ctrl-C into SIGTERM too, but kills the ranks odls_base_sigkill_timeout s later
        pids = Path(f"/proc/{process.pid}/task/{process.pid}/children").read_text().split()
        for pid in pids:
            os.kill(int(pid), number)
        return process.communicate(timeout=240)[1]

    process = launch(2)
    wait_for_steps(out / "log.jsonl", 2, process)
    stderr = signal_ranks(process, signal.SIGTERM)
    assert process.returncode != 0
    assert stderr.count("granular: interrupted at step") == 1, stderr[-3000:]
    checkpoint = read_checkpoint(out)
    stopped = int(checkpoint["step_count"])
    assert 2 <= stopped < 30
    assert len(list((out / "checkpoint_parts").iterdir())) == 2
    # every step taken is logged and every frame written is in trajectory.h5
    assert len((out / "log.jsonl").read_text().splitlines()) == stopped
    interrupted = read_trajectory(out)
    assert interrupted.frame_count == int(checkpoint["frames"]) == stopped + 1
    np.testing.assert_allclose(interrupted.position[-1], checkpoint["position"], rtol=0,
                               atol=0)
    # over 4 ranks, killed (SIGKILL: no checkpoint, the part files left marked as open for
    # writing) after a step: the trajectory still reads, and the run resumes
    process = launch(4)
    wait_for_steps(out / "log.jsonl", stopped + 1, process)
    signal_ranks(process, signal.SIGKILL)
    assert read_trajectory(out).frame_count >= stopped + 2
    # the resume starts from the last checkpoint: the stopped run's, or the one the killed run
    # wrote every checkpoint_frames frames where the kill came that late (a busy machine: the
    # run was 3 steps past the log line waited for)
    start = int(read_checkpoint(out)["step_count"])
    final = (start + 3) / 10
    resume(out, quiet=True, overrides=[f"run.duration={final}"])
    assert not (out / "checkpoint_parts").exists() or \
        not any((out / "checkpoint_parts").iterdir())
    trajectory = read_trajectory(out)
    assert trajectory.frame_count == start + 4
    assert_same_trajectory(trajectory, one_rank_run(tmp_path, final))


def test_decomposition_must_match_the_ranks(tmp_path):
    result = mpiexec(2, "-m", "granular.cli", "run", str(HERE.parent / "configs" /
                                                          "brazil_nut_2d.yaml"),
                     "--out", str(tmp_path / "run"), "--set", "run.decomposition=[2, 2]",
                     "--quiet")
    assert result.returncode != 0
    assert "run.decomposition: [2, 2] makes 4 boxes, but mpiexec started 2 ranks" in \
        result.stderr
    assert not (tmp_path / "run").exists()
