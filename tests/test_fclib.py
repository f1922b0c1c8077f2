"""Local-form contact problems (W, q, mu): the FCLIB reader on the sample files, the error
measure of Acary, Bremond & Huber (2018), the solvers on them, and `granular bench fclib`."""
import json
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from granular.cli import main
from granular.qp.local import LocalProblem, local_error, read_fclib, solve_local

FCLIB = Path(__file__).resolve().parents[1] / "data" / "fclib"   # shipped in the repository


def single_contact(mu=0.3):
    """W = I, q = (-1, 0.5, 0): min 1/2|r|^2 + q.r over the cone is r = P_K(-q). -q = (1, -0.5,
    0) is outside K (0.5 > 0.3): r = ((1 + 0.3 * 0.5) / 1.09) (1, -0.3, 0)."""
    return LocalProblem(sp.identity(3, format="csr"), np.array([-1.0, 0.5, 0.0]),
                        np.array([mu]), "single")


def test_error_measure_is_zero_at_the_solution_only():
    problem = single_contact()
    rn = (1.0 + 0.3 * 0.5) / 1.09
    exact = np.array([rn, -0.3 * rn, 0.0])
    assert local_error(problem.W, problem.q, problem.mu, exact) < 1e-15
    assert local_error(problem.W, problem.q, problem.mu, exact * 1.01) > 1e-3
    # r = 0: P_K(0 - q) = exact, so the error is |exact| / |q|
    assert local_error(problem.W, problem.q, problem.mu, np.zeros(3)) == pytest.approx(
        np.linalg.norm(exact) / np.linalg.norm(problem.q), rel=1e-12)


@pytest.mark.parametrize("solver", ["apgd", "clarabel"])
def test_solvers_on_single_contact(solver):
    result = solve_local(single_contact(), solver, tolerance=1e-10)
    assert result.solved
    assert result.error < 1e-8
    rn = (1.0 + 0.3 * 0.5) / 1.09
    np.testing.assert_allclose(result.r, [rn, -0.3 * rn, 0.0], atol=1e-7)


def test_osqp_polyhedral_error_floor():
    """OSQP solves the inscribed 8-gon: exact here only if the answer lies on a generator;
    (1, -0.3, 0) is one (k = 4: cos = -1), so the error is at solver level."""
    result = solve_local(single_contact(), "osqp", tolerance=1e-10, error_tolerance=1e-6)
    assert result.solved and result.error < 1e-6


def test_read_local_and_global_samples():
    local = read_fclib(FCLIB / "fclib_local_problem_test.hdf5")
    assert local.form == "local" and local.contacts == 48
    assert local.W.shape == (144, 144) and local.q.shape == (144,)
    assert local.symmetric
    glob = read_fclib(FCLIB / "siconos_Box_Stacks-i0122-82-5.hdf5")
    assert glob.form == "global" and glob.contacts == 82 and glob.W.shape == (246, 246)
    assert glob.symmetric
    # W = H^T M^-1 H is positive semidefinite
    eigenvalues = np.linalg.eigvalsh(glob.W.toarray())
    assert eigenvalues.min() > -1e-9 * eigenvalues.max()
    capsules = read_fclib(FCLIB / "siconos_Capsules-i125-1213.hdf5")
    assert capsules.contacts == 286 and not capsules.symmetric
    with pytest.raises(ValueError, match="rolling friction"):
        read_fclib(FCLIB / "siconos_Chute-ndof-768-nc-4-3.hdf5")


@pytest.mark.parametrize("name", ["fclib_local_problem_test.hdf5",
                                  "siconos_Box_Stacks-i0122-82-5.hdf5",
                                  "siconos_Spheres-i099-356-679.hdf5",
                                  "siconos_LMGC_100_PR_PerioBox-i00361-60-03000.hdf5"])
def test_apgd_reaches_1e6_where_clarabel_does(name):
    problem = read_fclib(FCLIB / name)
    apgd = solve_local(problem, "apgd", tolerance=1e-6)
    clarabel = solve_local(problem, "clarabel", tolerance=1e-10)
    assert apgd.solved and apgd.error <= 1e-6
    assert clarabel.error < 1e-5
    # the two agree on the contact velocities, on the scale of the free ones (q)
    assert np.abs(apgd.u - clarabel.u).max() < 1e-4 * np.abs(problem.q).max()


def test_unsolvable_is_reported_not_accepted():
    """A solve that misses the error target says so (the failure policy)."""
    problem = read_fclib(FCLIB / "fclib_local_problem_test.hdf5")
    result = solve_local(problem, "apgd", tolerance=1e-10, max_iterations=5)
    assert not result.solved
    assert "error" in result.status or "max iterations" in result.status


def test_bench_fclib_prints_one_json_line_per_problem_and_solver(capsys):
    files = [str(FCLIB / "fclib_local_problem_test.hdf5"),
             str(FCLIB / "siconos_Chute-ndof-768-nc-4-3.hdf5")]
    assert main(["bench", "fclib", *files]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    solved = [line for line in lines if "solver" in line]
    assert {line["solver"] for line in solved} == {"apgd", "clarabel", "osqp"}
    for line in solved:
        assert {"name", "contacts", "error", "iterations", "seconds"} <= set(line)
        assert line["contacts"] == 48
    assert any("skipped" in line for line in lines)
