"""The dual solver's block kernels on two threads give the one-thread answer to the solver's
tolerance (2D, 3D, one- and three-row contacts mixed); the thread setting's bad values are
refused with the key named."""
import numba
import numpy as np
import pytest

from granular.config import ConfigError, load_config
from granular.driver import make_simulation
from granular.qp import DualSolver, contact_residuals, dual_solver
from granular.qp import _dual_block_kernels as block_kernels
from granular.scene.from_config import build_scene
from solver_helpers import captured_qp
from test_dual_solver import _frictionless_subset

two_threads = pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2,
                                 reason="numba may start one thread here")


@two_threads
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("mixed", [False, True])
def test_two_threads_give_the_one_thread_answer(dim, mixed, monkeypatch):
    """The same QP from the same (zero) start on 1 and on 2 threads: both meet the tolerance
    by the CSC-side measure (contact_residuals, not the kernels' own), their velocities
    agree to well within what that tolerance allows, and the threaded solve really ran the
    parallel kernels and left numba's thread count as it found it."""
    monkeypatch.setattr(dual_solver, "PARALLEL_MIN_CONTACTS", 0)   # a small QP threaded too
    qp, warm_x, _, _ = captured_qp(dim, cone="exact", n=120)
    if mixed:
        qp = _frictionless_subset(qp)
    tolerance = 1e-6
    before = numba.get_num_threads()
    one = DualSolver(tolerance=tolerance, threads=1).solve(qp, warm_x, np.zeros(qp.n_rows))
    two = DualSolver(tolerance=tolerance, threads=2).solve(qp, warm_x, np.zeros(qp.n_rows))
    assert numba.get_num_threads() == before
    form = block_kernels.COLUMNS if mixed else {2: block_kernels.BODY2, 3: block_kernels.BODY3}[dim]
    assert block_kernels._variant(form, True, False).apgd.signatures   # the parallel variant ran
    assert one.solved and two.solved and one.iterations > 10
    for result in (one, two):
        assert contact_residuals(qp, result.x, result.impulse)["relative"] <= tolerance
    scale = np.abs(one.x).max()
    assert np.abs(two.x - one.x).max() < 1e-6 * scale
    assert abs(two.iterations - one.iterations) <= 0.1 * one.iterations


@two_threads
def test_two_threads_give_the_one_thread_answer_on_rolling_facets(monkeypatch):
    """The same on 3D rolling facets (the rolling form, effects/rolling.py), at a tighter
    tolerance: their slow rolling directions leave answers that meet one tolerance 10-100x
    its size apart (test_dual_solver's rolling-form test: 1.2e-7 of |x| between the column
    and the block passes at 1e-8, 1.3e-6 here between one and two threads)."""
    monkeypatch.setattr(dual_solver, "PARALLEL_MIN_CONTACTS", 0)
    qp, warm_x, _, _ = captured_qp(3, cone="polyhedral", n=120, rolling=2e-4)
    one = DualSolver(tolerance=1e-8, threads=1).solve(qp, warm_x, np.zeros(qp.n_rows))
    two = DualSolver(tolerance=1e-8, threads=2).solve(qp, warm_x, np.zeros(qp.n_rows))
    assert block_kernels._variant(block_kernels.BODY_ROLLING, True, False).apgd.signatures
    assert one.solved and two.solved and one.iterations > 1000
    for result in (one, two):
        assert contact_residuals(qp, result.x, result.impulse)["relative"] <= 1e-8
    assert np.abs(two.x - one.x).max() < 1e-5 * np.abs(one.x).max()
    assert abs(two.iterations - one.iterations) <= 0.1 * one.iterations


def test_small_problems_stay_serial(monkeypatch):
    """Below PARALLEL_MIN_CONTACTS a solve with threads > 1 takes the serial kernels."""
    chosen = []
    kernels = block_kernels.kernels
    monkeypatch.setattr(block_kernels, "kernels",
                        lambda ops, threads: chosen.append(threads) or kernels(ops, threads))
    qp, warm_x, _, _ = captured_qp(3, cone="exact", n=60)
    assert qp.row_start.shape[0] - 1 < dual_solver.PARALLEL_MIN_CONTACTS
    chosen.clear()
    DualSolver(tolerance=1e-6, threads=2).solve(qp, warm_x, np.zeros(qp.n_rows))
    assert chosen == [1]


@pytest.mark.parametrize("threads", [0, 2.5, True, numba.config.NUMBA_NUM_THREADS + 1])
def test_bad_thread_counts_are_refused(threads):
    with pytest.raises(ValueError, match="threads must be a whole number from 1 to"):
        DualSolver(threads=threads)


def _config(threads):
    return load_config({
        "dim": 3,
        "bodies": [{"kind": "lattice", "count": 8, "radius": 0.05}],
        "container": {"kind": "box", "lower": [0, 0, 0], "upper": [1, 1, 1]},
        "run": {"step_size": 0.01, "duration": 0.02, "cone": "exact",
                "solver": {"name": "auto", "threads": threads}},
    })


def test_config_threads_reach_the_solver_and_bad_ones_name_the_key():
    config = _config(1)
    model, state = build_scene(config).build()
    assert make_simulation(config, model, state).solver.settings.threads == 1
    with pytest.raises(ConfigError,
                       match=r"^run\.solver\.threads: got 0; expected a whole number >= 1"):
        _config(0)
    too_many = _config(1)
    too_many["run"]["solver"]["threads"] = numba.config.NUMBA_NUM_THREADS + 1
    with pytest.raises(ConfigError, match=r"^run\.solver\.threads: threads must be a whole"):
        make_simulation(too_many, model, state)
