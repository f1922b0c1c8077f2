"""The interior-point solver (qp/interior_point.py) against Clarabel on captured steps, its
iteration count on tall stacks (against APGD's), degenerate problems, the failure policy, and
runs inside Simulation."""
import warnings

import numpy as np
import pytest

from granular import Scene, Simulation
from granular.qp import (ClarabelSolver, ContactQP, DualSolver, InteriorPointSolver,
                         SolveStatus, contact_residuals, solver_by_name)
import scenes
from solver_helpers import Capture, captured_qp, objective


def in_coulomb_cones(qp, impulse):
    """Every contact block's impulse in {|gamma_t| <= mu gamma_n} (gamma_n >= 0 alone)."""
    ok = True
    for c in range(qp.row_start.shape[0] - 1):
        block = impulse[qp.row_start[c]: qp.row_start[c + 1]]
        mu = qp.mu[c] if qp.cone == "exact" else 0.0
        if block.shape[0] == 1 or qp.cone != "exact":
            ok &= bool(np.all(block >= 0.0))
        else:
            ok &= bool(np.linalg.norm(block[1:]) <= mu * block[0])
    return ok


@pytest.mark.parametrize("cone", ["exact", "polyhedral"])
@pytest.mark.parametrize("dim", [2, 3])
def test_matches_clarabel_on_captured_steps(dim, cone):
    """Same QP, cold and warm: Clarabel's objective to 1e-8 and the common residual below the
    tolerance; every impulse strictly inside its cone (an interior-point iterate)."""
    qp, warm_x, warm_impulse, _ = captured_qp(dim, cone=cone)
    reference = ClarabelSolver(tolerance=1e-10).solve(qp, warm_x, warm_impulse)
    assert reference.solved
    f_ref = objective(qp, reference.x)
    for impulse in (np.zeros(qp.n_rows), warm_impulse):
        result = InteriorPointSolver(tolerance=1e-8).solve(qp, warm_x, impulse)
        assert result.status is SolveStatus.SOLVED
        assert objective(qp, result.x) == pytest.approx(f_ref, rel=1e-8)
        measures = contact_residuals(qp, result.x, result.impulse)
        assert measures["relative"] == pytest.approx(result.residual, rel=1e-9)
        assert result.residual < 1e-8
        assert measures["stationarity"] < 1e-12     # x = A^T gamma - q is kept exactly
        assert result.violation < 1e-7 * np.abs(qp.lower).max()
        assert in_coulomb_cones(qp, result.impulse)
        assert np.abs(result.x - reference.x).max() < 1e-5 * np.abs(reference.x).max()


def stack(count, r=0.05, mu=0.5):
    """`count` spheres stacked on a floor, each touching the next (gap 0)."""
    return scenes.resting_columns(3, count, 1, r, mu, density=1000.0)


def stack_qp(count):
    model, state = stack(count)
    capture = Capture(ClarabelSolver(tolerance=1e-10))
    Simulation(model, state, 1e-3, solver=capture, cone="exact").run(2)
    return capture.qp, capture.warm_x, capture.warm_impulse, model


def test_iterations_barely_grow_with_stack_height_while_apgd_grows_with_it():
    """Newton steps do not see the condition number (height^2) that first-order methods pay
    for with iterations ~ height: from 10 to 40 spheres the interior point's iterations grow
    by less than 2x, APGD's by more than 3x; warm-started from the last step's impulses the
    interior point needs a handful at every height. The load on the floor is the weight of
    the stack, h g sum(m)."""
    cold, apgd, warm = {}, {}, {}
    for count in (10, 40):
        qp, warm_x, warm_impulse, model = stack_qp(count)
        zeros = np.zeros(qp.n_rows)
        result = InteriorPointSolver(tolerance=1e-6).solve(qp, warm_x, zeros)
        assert result.status is SolveStatus.SOLVED
        cold[count] = result.iterations
        normal = result.impulse[qp.row_start[:-1]]
        assert normal.max() == pytest.approx(1e-3 * 9.81 * model.mass.sum(), rel=1e-4)
        reference = DualSolver(tolerance=1e-6, max_iterations=100_000).solve(qp, warm_x, zeros)
        assert reference.solved
        apgd[count] = reference.iterations
        # the last step's impulses (Clarabel's, at rest) are this step's answer: no iteration
        again = InteriorPointSolver(tolerance=1e-6).solve(qp, warm_x, warm_impulse)
        assert again.status is SolveStatus.SOLVED and again.iterations == 0
        # 10% off: a few Newton steps from there
        near = InteriorPointSolver(tolerance=1e-6).solve(qp, warm_x, 1.1 * warm_impulse)
        assert near.status is SolveStatus.SOLVED
        warm[count] = near.iterations
    assert cold[40] < 2 * cold[10], cold
    assert apgd[40] > 3 * apgd[10], apgd
    assert max(warm.values()) <= 6, warm


def test_empty_problem_is_free_flight():
    qp = ContactQP(n_vars=6, n_rows=0, col_ptr=np.zeros(7, np.int64),
                   row_index=np.zeros(0, np.int64), values=np.zeros(0),
                   q=np.arange(6.0), lower=np.zeros(0), row_start=np.zeros(1, np.int64),
                   same_pattern=False, cone="exact", mu=np.zeros(0))
    result = InteriorPointSolver().solve(qp, np.zeros(6), np.zeros(0))
    assert result.status is SolveStatus.NO_CONTACTS
    assert np.array_equal(result.x, -qp.q)


def one_variable_qp(rows, lower, q=0.0):
    """min 1/2 x^2 + q x  s.t.  a_i x >= lower_i (each row its own frictionless contact)."""
    rows = np.asarray(rows, float)
    return ContactQP(n_vars=1, n_rows=len(rows), col_ptr=np.array([0, len(rows)], np.int64),
                     row_index=np.arange(len(rows), dtype=np.int64), values=rows,
                     q=np.array([q]), lower=np.asarray(lower, float),
                     row_start=np.arange(len(rows) + 1, dtype=np.int64), same_pattern=False,
                     cone="exact", mu=np.zeros(len(rows)))


def test_frictionless_rows_give_the_projection():
    """x >= 1 and x >= 3 with free x = 1 (q = -1): x = 3, the second row's impulse 2, the
    first's 0 (one-row contacts of eq. 18 with mu = 0 are the orthant)."""
    qp = one_variable_qp([1.0, 1.0], [1.0, 3.0], q=-1.0)
    result = InteriorPointSolver(tolerance=1e-10).solve(qp, np.zeros(1), np.zeros(2))
    assert result.status is SolveStatus.SOLVED
    assert result.x[0] == pytest.approx(3.0, rel=1e-9)
    assert result.impulse == pytest.approx([0.0, 2.0], abs=1e-8)


# the solvers that prove infeasibility with the certificate of _dual_kernels.farkas_proves:
# the interior point, and the dual solver (on the blocks and on the CSC) from its last APGD
# iterate once its first attempt misses
CERTIFYING = {"interior_point": lambda: InteriorPointSolver(),
              "dual": lambda: DualSolver(tolerance=1e-6),
              "dual_csc": lambda: DualSolver(tolerance=1e-6, blocks=False)}


@pytest.mark.parametrize("name", CERTIFYING)
def test_squeezed_rows_are_infeasible(name):
    """x >= 1 and -x >= 1 (a body between two walls closing on it): no velocity exists; the
    multipliers diverge along a Farkas ray, and the solver says INFEASIBLE (the dual solver
    within its first attempt: no retry)."""
    qp = one_variable_qp([1.0, -1.0], [1.0, 1.0])
    solver = CERTIFYING[name]()
    result = solver.solve(qp, np.zeros(1), np.zeros(2))
    assert result.status is SolveStatus.INFEASIBLE
    assert not result.solved and "Farkas" in result.detail
    if name != "interior_point":
        assert result.iterations <= solver.settings.max_iterations


@pytest.mark.parametrize("name", CERTIFYING)
@pytest.mark.parametrize("shortfall", [1e-9, 1e-7, 1e-6, 1e-5, 1e-3])
def test_rows_short_of_feasible_are_solved_within_the_tolerance_or_proved_infeasible(
        shortfall, name):
    """x >= 1 and x <= 1 - shortfall (v_ref = 1, tolerance 1e-6): short by less than the
    tolerance, x = 1 - shortfall / 2 misses each row by half of it, so the solve ends SOLVED
    with residual <= 1e-6; short by more, never "solved": INFEASIBLE (the interior point;
    the dual solver where its ray has grown far enough to prove it, as at 1e-3) or at the
    iteration cap. (Before the certificate was checked against the tolerance, 1e-5 and 1e-3
    ended "solved" with residual 0: the multipliers had grown along the Farkas ray until
    gamma - omega g rounded to gamma.) The scene: a column jammed in a channel its own
    width, whose rows a step solved to tolerance leaves a hair short of feasible."""
    qp = one_variable_qp([1.0, -1.0], [1.0, -1.0 + shortfall], q=-0.5)
    result = CERTIFYING[name]().solve(qp, np.zeros(1), np.zeros(2))
    if shortfall <= 1e-6:
        assert result.status is SolveStatus.SOLVED and result.residual <= 1e-6
        assert 1.0 - shortfall - 1e-6 <= result.x[0] <= 1.0 + 1e-6
    elif name == "interior_point" or shortfall >= 1e-3:
        assert result.status is SolveStatus.INFEASIBLE and "Farkas" in result.detail
    else:
        assert result.status in (SolveStatus.INFEASIBLE, SolveStatus.MAX_ITERATIONS)


def test_jammed_column_step_is_never_called_infeasible_below_the_tolerance():
    """Two disks in a channel exactly their width, the top one overlapping the bottom one
    by `overlap`: with wall friction no disk can move, so the rows ask for a separation
    speed overlap / h that no velocity gives. Below the tolerance (1e-6 x v_ref, v_ref =
    g h ~ 0.1 m/s) that is no infeasibility; well above it, it is, and the stepper solves
    the step again without the overlap's recovery (a shallow overlap: 2e-4 of a radius)."""
    h, r = 0.01, 0.05

    def first_step(overlap):
        model, state = scenes.jammed_column(2, overlap / r, r)
        return Simulation(model, state, h, solver=InteriorPointSolver())

    for overlap, infeasible in ((1e-11, False), (1e-9, False), (1e-5, True)):
        sim = first_step(overlap)
        if infeasible:
            with pytest.warns(RuntimeWarning, match="solved without the recovery"):
                stats = sim.step()
            assert stats.solved and "recovery dropped, infeasible with it" in stats.status
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")   # 1e-9 is 0.9 x the tolerance: may stall
                stats = sim.step()
            assert not stats.status.startswith("infeasible")


def test_open_contacts_get_no_impulse_and_separating_spheres_keep_the_cap():
    """Two spheres overlapping by half a radius, no gravity, recovery capped at 0.2 m/s: they
    separate at the cap and then fly apart inside the contact margin. An interior-point
    iterate pushes on every contact (impulses strictly inside the cones), so the open pair's
    solve to tolerance (v_ref = eps / h ~ 12 m/s there) pushed by ~5e-7 m/s a step, always
    outwards: 0.20007 m/s after 190 steps. Open contacts now end with zero impulse and the
    speed stays at the cap to the tolerance's 1e-6."""
    r, cap = 0.05, 0.2
    scene = Scene(dim=3, gravity=np.zeros(3))
    scene.add_material("default", friction=0.5, density=1000.0)
    scene.add_body([0.0, 0.0, 0.5], r)
    scene.add_body([1.5 * r, 0.0, 0.5], r)
    model, state = scene.build()
    solver = InteriorPointSolver()
    solve, results = solver.solve, []
    solver.solve = lambda *problem: results.append(solve(*problem)) or results[-1]
    sim = Simulation(model, state, 1e-3, max_recovery_speed=cap, solver=solver)
    speeds, open_impulses = [], []
    for _ in range(300):
        stats = sim.step()
        speeds.append(float(np.linalg.norm(state.velocity, axis=1).max()))
        if stats.contacts and stats.min_gap > 0.0:
            open_impulses.append(float(np.abs(results[-1].impulse).max()))
    assert all(s.solved for s in sim.history)
    assert open_impulses and max(open_impulses) == 0.0
    assert max(speeds) <= cap * (1 + 1e-6)


def test_iteration_cap_is_retried_once_then_reported():
    qp, warm_x, _, _ = captured_qp(3, cone="exact")
    solver = InteriorPointSolver(tolerance=1e-10, max_iterations=2, retry_factor=2)
    result = solver.solve(qp, warm_x, np.zeros(qp.n_rows))
    assert result.status is SolveStatus.MAX_ITERATIONS and not result.solved
    assert result.iterations == 2 + 4
    assert result.residual > 1e-10 and f"{result.residual:.2e}" in result.detail
    assert np.all(np.isfinite(result.x)) and in_coulomb_cones(qp, result.impulse)
    assert contact_residuals(qp, result.x, result.impulse)["relative"] == \
        pytest.approx(result.residual, rel=1e-9)


def test_zero_friction_contacts_have_one_row_and_match_clarabel():
    qp, warm_x, warm_impulse, _ = captured_qp(3, cone="exact", friction=0.0)
    assert qp.n_rows == qp.row_start.shape[0] - 1
    reference = ClarabelSolver(tolerance=1e-10).solve(qp, warm_x, warm_impulse)
    result = InteriorPointSolver(tolerance=1e-8).solve(qp, warm_x, warm_impulse)
    assert result.status is SolveStatus.SOLVED
    assert objective(qp, result.x) == pytest.approx(objective(qp, reference.x), rel=1e-8)


@pytest.mark.parametrize("dim", [2, 3])
def test_settling_pile_in_simulation_follows_clarabel(dim):
    """A pile settling under gravity for 15 steps, exact cone: every step solved, and the
    bodies where the run with Clarabel puts them (to 1e-5 of a radius: both solve to 1e-8)."""
    import granular
    runs = {}
    for name, solver in (("ip", solver_by_name("interior_point", 1e-8)),
                         ("clarabel", ClarabelSolver(tolerance=1e-10))):
        model, state = granular.settled_pile(dim, 40, friction=0.5).build()
        sim = Simulation(model, state, 1e-3, solver=solver, cone="exact", on_unsolved="raise")
        sim.run(15)
        assert all(s.solved for s in sim.history)
        assert sum(s.rows for s in sim.history) > 0
        runs[name] = (state.position.copy(), sim)
    radius = runs["ip"][1].model.radius.min()
    assert np.abs(runs["ip"][0] - runs["clarabel"][0]).max() < 1e-5 * radius
    assert max(s.iterations for s in runs["ip"][1].history) <= 30
