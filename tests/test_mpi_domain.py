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
from mpi_pile import STEPS, STEP_SIZE, TOLERANCE  # noqa: E402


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
        sim = Simulation(model, state, step_size=STEP_SIZE,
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


def test_mpiexec_granular_run_and_resume(tmp_path):
    """`mpiexec -n 2 granular run` writes the one-rank run directory (trajectory.h5 that
    io/hdf5.py reads, log.jsonl with the bodies and contacts of every rank per step), and
    `mpiexec -n 2 granular resume --set run.duration=` extends it from its checkpoint."""
    from granular.io.hdf5 import read_trajectory

    out = tmp_path / "run"
    config = HERE.parent / "configs" / "brazil_nut_2d.yaml"
    common = ["--set", "output.plots=false", "--quiet"]
    result = mpiexec(2, "-m", "granular.cli", "run", str(config), "--out", str(out),
                     "--set", "run.duration=0.3", "--set", "output.frame_interval=0.1", *common)
    assert result.returncode == 0, result.stderr[-3000:]
    result = mpiexec(2, "-m", "granular.cli", "resume", str(out), "--set", "run.duration=0.5",
                     "--quiet")
    assert result.returncode == 0, result.stderr[-3000:]
    trajectory = read_trajectory(out)
    np.testing.assert_allclose(trajectory.time, [0.0, 0.1, 0.2, 0.3, 0.4, 0.5], atol=1e-9)
    lines = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert [line["step"] for line in lines] == [0, 1, 2, 3, 4]
    for line in lines:
        assert sum(line["ranks"]["bodies"]) == trajectory.position.shape[1]
        assert sum(line["ranks"]["contacts"]) == line["contacts"]
        assert len(line["ranks"]["ghosts"]) == 2 and min(line["ranks"]["ghosts"]) > 0
    # each rank wrote its own bodies of every frame; the .pvtu listed in frames.pvd joins them
    import meshio
    pvd = (out / "vtk" / "frames.pvd").read_text()
    assert pvd.count(".pvtu") == 6 and "frame_00005.pvtu" in pvd
    pvtu = (out / "vtk" / "frame_00005.pvtu").read_text()
    pieces = [out / "vtk" / f"frame_00005_r{rank:04d}.vtu" for rank in (0, 1)]
    assert all(f'Source="{p.name}"' in pvtu for p in pieces)
    ids = np.concatenate([meshio.read(p).point_data["body_id"] for p in pieces])
    np.testing.assert_array_equal(np.sort(ids), np.arange(trajectory.position.shape[1]))


def test_decomposition_must_match_the_ranks(tmp_path):
    result = mpiexec(2, "-m", "granular.cli", "run", str(HERE.parent / "configs" /
                                                          "brazil_nut_2d.yaml"),
                     "--out", str(tmp_path / "run"), "--set", "run.decomposition=[2, 2]",
                     "--quiet")
    assert result.returncode != 0
    assert "run.decomposition: [2, 2] makes 4 boxes, but mpiexec started 2 ranks" in \
        result.stderr
    assert not (tmp_path / "run").exists()
