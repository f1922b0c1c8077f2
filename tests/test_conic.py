"""The exact circular cone of eq. (18): its assembly, Clarabel on it, and Lemma 2 (the
polyhedral solutions of eq. 16 converge to it as the facet count m grows)."""
import numpy as np
import pytest

import granular
from granular import OSQPSettings, OSQPSolver, Simulation
from granular.qp import ClarabelSolver, DualSolver, QPAssembler, contact_residuals
from granular.qp.solver import SolveStatus
from solver_helpers import captured_qp, objective


def assemble_both(dim, facets, n=60, steps=4):
    """Eq. (16) with `facets` and eq. (18) for the same contacts, velocities and step."""
    qp_exact, _, _, sim = captured_qp(dim, cone="exact", n=n, steps=steps)
    contacts = sim.contacts
    model = sim.model
    v = sim.state.generalized_velocity()
    momentum = sim.mass_diagonal * v
    walls = np.zeros((model.walls.count, dim))
    h = sim.step_size
    exact = QPAssembler(model, facets, "exact").assemble(contacts, h, momentum, walls, False)
    poly = QPAssembler(model, facets, "polyhedral").assemble(contacts, h, momentum, walls, False)
    return exact, poly, contacts


@pytest.mark.parametrize("dim", [2, 3])
def test_polyhedral_rows_are_facets_of_the_exact_block(dim):
    """Facet k of eq. (16) is n + mu (cos_k t1 + sin_k t2): the same combination of the
    rows [n; t1; t2] of eq. (18), bounds included."""
    facets = 2 if dim == 2 else 6
    exact, poly, contacts = assemble_both(dim, facets)
    E = exact.matrix().toarray()
    P = poly.matrix().toarray()
    assert exact.n_rows == int(np.sum(np.where(contacts.mu > 0, dim, 1)))
    angles = 2 * np.pi * np.arange(facets) / facets
    for c in range(contacts.count):
        e0 = exact.row_start[c]
        p0 = poly.row_start[c]
        mu = contacts.mu[c]
        for k in range(facets):
            if dim == 2:
                weights = np.array([1.0, mu * np.cos(angles[k])])
            else:
                weights = np.array([1.0, mu * np.cos(angles[k]), mu * np.sin(angles[k])])
            np.testing.assert_allclose(weights @ E[e0:e0 + dim], P[p0 + k], atol=1e-12)
            assert weights @ exact.lower[e0:e0 + dim] == pytest.approx(poly.lower[p0 + k],
                                                                       abs=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_clarabel_exact_cone_is_feasible_and_optimal(dim):
    qp, warm_x, warm_impulse, _ = captured_qp(dim, cone="exact")
    result = ClarabelSolver(tolerance=1e-10).solve(qp, warm_x, warm_impulse)
    assert result.solved and result.status is SolveStatus.SOLVED
    check = contact_residuals(qp, result.x, result.impulse)
    assert check["cone"] <= 1e-9 * np.abs(qp.lower).max()   # A x - l in K_mu*
    assert check["stationarity"] < 1e-8 * np.abs(qp.q).max()
    rows = 2 if dim == 2 else 3
    gamma = result.impulse.reshape(-1, rows)
    mu = qp.mu[: gamma.shape[0]]
    tangential = np.linalg.norm(gamma[:, 1:], axis=1)
    assert np.all(tangential <= mu * gamma[:, 0] + 1e-9 * gamma[:, 0].max())


def test_2d_exact_cone_equals_two_facets():
    """In 2D the polyhedral cone with m = 2 (d = +-t) is the circular one: the dual solver on
    eq. (18) and OSQP on eq. (16) agree to their tolerance. Clarabel agrees only to ~1e-5:
    an interior point approaches a degenerate pair (gap ~ 0 and impulse ~ 0, common among
    eps-active contacts) like sqrt(mu), so its natural-map residual stays ~sqrt(tolerance)."""
    exact, poly, _ = assemble_both(2, 2)
    a = DualSolver(tolerance=1e-11).solve(exact, None, np.zeros(exact.n_rows))
    b = OSQPSolver(OSQPSettings(tolerance=1e-10)).solve(poly, -poly.q, np.zeros(poly.n_rows))
    c = ClarabelSolver(tolerance=1e-10).solve(exact, None, None)
    scale = np.abs(b.x).max()
    assert np.abs(a.x - b.x).max() < 1e-8 * scale
    assert np.abs(c.x - b.x).max() < 1e-4 * scale


def sliding_spheres(count=12, mu=0.3, seed=1):
    """Spheres resting on a floor, sliding in every horizontal direction (the tangential
    impulse of each contact points its own way, so the facets matter)."""
    rng = np.random.default_rng(seed)
    scene = granular.Scene(dim=3)
    scene.add_material("default", friction=mu)
    for i in range(count):
        angle = 2 * np.pi * rng.random()
        speed = 0.5 + rng.random()
        scene.add_body([0.5 * i, 0.0, 0.1], 0.1,
                       velocity=[speed * np.cos(angle), speed * np.sin(angle), -0.2])
    scene.add_plane([0.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    return scene.build()


def step_qp(model, state, facets, cone, h=1e-2):
    from solver_helpers import Capture
    capture = Capture(DualSolver(tolerance=1e-12))
    Simulation(model, state.copy(), h, cone_facets=facets, cone=cone, solver=capture).step()
    return capture.qp


def test_lemma2_polyhedral_converges_to_exact_cone():
    """Lemma 2: v^(l+1),m -> v^(l+1) as m -> infinity. The inscribed m-gon lies within
    1 - cos(pi/m) of the circle (second order), but a sliding contact's friction impulse
    snaps to a vertex of the polygon, up to pi/m off the slip direction: the velocity error
    is first order in 1/m (measured: 0.091, 0.025, 0.019, 0.0072, 0.0048 for m = 4..64).
    Eq. (16) is a relaxation of eq. (18) (every facet row is implied by the
    circular constraint), so its optimum is never above eq. (18)'s."""
    model, state = sliding_spheres()
    qp_exact = step_qp(model, state, 8, "exact")
    solver = DualSolver(tolerance=1e-12)
    reference = solver.solve(qp_exact, None, np.zeros(qp_exact.n_rows))
    assert reference.solved
    f_exact = objective(qp_exact, reference.x)
    errors = []
    facet_counts = [4, 8, 16, 32, 64]
    for m in facet_counts:
        qp = step_qp(model, state, m, "polyhedral")
        result = solver.solve(qp, None, np.zeros(qp.n_rows))
        assert result.solved
        errors.append(np.abs(result.x - reference.x).max() / np.abs(reference.x).max())
        assert objective(qp, result.x) <= f_exact + 1e-10 * abs(f_exact)
    errors = np.array(errors)
    assert np.all(np.diff(errors) < 0), errors
    assert errors[-1] < 1e-2, errors
    assert errors[0] / errors[-1] > 8, errors   # ~16 over 16x the facets: first order


def test_stepper_runs_exact_cone_with_both_solvers():
    """Simulation(cone='exact') with the dual solver and with Clarabel: same trajectory."""
    runs = []
    for solver in (DualSolver(tolerance=1e-10), ClarabelSolver(tolerance=1e-10)):
        model, state = granular.settled_pile(3, 60).build()
        sim = Simulation(model, state, 1e-3, solver=solver, cone="exact", on_unsolved="raise")
        sim.run(10)
        runs.append(state.position.copy())
    # to Clarabel's accuracy (see test_2d_exact_cone_equals_two_facets)
    assert np.abs(runs[0] - runs[1]).max() < 1e-5 * model.radius.min()
