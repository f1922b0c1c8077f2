"""The projected Gauss-Seidel solver (qp/gauss_seidel.py) against Clarabel on the same QPs,
its exact local solve against a brute-force small problem, stacks, warm starts, the failure
policy and the coloured parallel sweep."""
import numpy as np
import pytest

import granular
from granular import Scene, Simulation, SimulationError
from granular.qp import ClarabelSolver, ContactQP, GaussSeidelSolver, contact_residuals
import scenes
from solver_helpers import Capture, captured_qp, objective
from scenes import sliding_on_floor


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("cone", ["polyhedral", "exact"])
def test_gauss_seidel_matches_clarabel(dim, cone):
    """Same QP (eq. 16 or 18): equal objective, the common residual small, the multipliers in
    K (they need not equal Clarabel's: facet multipliers are not unique)."""
    qp, warm_x, warm_impulse, _ = captured_qp(dim, cone)
    reference = ClarabelSolver(tolerance=1e-10).solve(qp, warm_x, warm_impulse)
    result = GaussSeidelSolver(tolerance=1e-9, max_iterations=3000).solve(
        qp, warm_x, np.zeros(qp.n_rows))
    assert reference.solved and result.solved
    assert objective(qp, result.x) == pytest.approx(objective(qp, reference.x), rel=1e-7)
    measures = contact_residuals(qp, result.x, result.impulse)
    assert measures["relative"] < 1e-8
    assert measures["stationarity"] < 1e-12 * np.abs(qp.q).max()   # x = A^T gamma - q
    assert result.residual == pytest.approx(measures["relative"])
    if cone == "exact":
        blocks = np.diff(qp.row_start)
        starts = qp.row_start[:-1][blocks > 1]
        gamma_t = np.hypot(result.impulse[starts + 1],
                           result.impulse[starts + 2] if dim == 3 else 0.0)
        mu = qp.mu[: blocks.shape[0]][blocks > 1]
        assert np.all(gamma_t <= mu * result.impulse[starts] * (1 + 1e-12) + 1e-300)
    if cone == "polyhedral":
        assert np.all(result.impulse >= 0.0)


def one_contact_qp(block, lower, q, mu):
    """A ContactQP of one contact whose rows are `block` (dense): the whole problem is then
    the local problem, which the local solve must answer exactly in one sweep."""
    rows, n_vars = block.shape
    csc = __import__("scipy.sparse", fromlist=["csc_matrix"]).csc_matrix(block)
    csc.sort_indices()
    return ContactQP(n_vars, rows, csc.indptr.astype(np.int64), csc.indices.astype(np.int64),
                     csc.data.astype(float), np.asarray(q, float), np.asarray(lower, float),
                     np.array([0, rows], np.int64), False, "exact", np.array([mu]))


def sphere_pair_block(rng, dim):
    """The exact-cone rows [n; t1; t2] of two spheres (radii, masses random), mass-scaled as
    in qp/_kernels.exact_row: W = B B^T = diag(a, b, b), b = a (1 + m R^2 / I) summed."""
    from granular.qp._kernels import tangent_basis
    normal = rng.normal(size=(1, dim))
    normal /= np.linalg.norm(normal)
    t1, t2 = (np.array(t) for t in tangent_basis(normal, 0)[1:])
    n = normal[0]
    rot = 1 if dim == 2 else 3
    ndof = dim + rot
    block = np.zeros((dim, 2 * ndof))
    tangents = [t1[:dim]] + ([t2] if dim == 3 else [])
    cross = [np.array([1.0])] if dim == 2 else [t2, -t1]
    for body, sign in ((0, 1.0), (1, -1.0)):
        radius, mass = rng.uniform(0.5, 2.0), rng.uniform(0.5, 3.0)
        inertia = (0.5 if dim == 2 else 0.4) * mass * radius ** 2
        lin = slice(body * ndof, body * ndof + dim)
        ang = slice(body * ndof + dim, (body + 1) * ndof)
        block[0, lin] = sign * n / np.sqrt(mass)
        for k, (t, nxt) in enumerate(zip(tangents, cross)):
            block[k + 1, lin] = sign * t / np.sqrt(mass)
            block[k + 1, ang] = -radius * nxt / np.sqrt(inertia)
    return block


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("shape", ["spheres", "general"])
def test_local_solve_is_exact(dim, shape):
    """One contact, many random loads: one sweep gives Clarabel's answer of the small
    cone problem (the closed form for two spheres, W = diag(a, b, b); the projected-gradient
    solve for a general block). Sticking, sliding and separating cases all occur."""
    rng = np.random.default_rng(7)
    regimes = set()
    for _ in range(40):
        if shape == "spheres":
            block = sphere_pair_block(rng, dim)
            w = block @ block.T
            assert np.allclose(w, np.diag(np.diag(w)), atol=1e-12)
            assert w[1, 1] == pytest.approx(w[-1, -1])
            assert w[1, 1] / w[0, 0] == pytest.approx(3.5 if dim == 3 else 3.0)
        else:
            block = rng.normal(size=(dim, 2 * dim + 2))
        mu = rng.uniform(0.1, 1.0)
        q = rng.normal(size=block.shape[1])
        lower = rng.normal(size=dim) * 0.5
        qp = one_contact_qp(block, lower, q, mu)
        result = GaussSeidelSolver(tolerance=1e-300, max_iterations=1, retry_factor=0).solve(
            qp, np.zeros(qp.n_vars), np.zeros(dim))
        # exact: the local cone complementarity conditions hold to round-off
        gamma = result.impulse
        velocity = block @ (block.T @ gamma - q) - lower
        measures = contact_residuals(qp, block.T @ gamma - q, gamma)
        assert measures["natural_map"] < 1e-11 * (np.abs(velocity).max() + np.abs(q).max())
        assert measures["cone"] < 1e-12 * np.abs(q).max()
        assert np.linalg.norm(gamma[1:]) <= mu * gamma[0] * (1 + 1e-12) + 1e-300
        # and agree with the interior point to its accuracy
        reference = ClarabelSolver(tolerance=1e-10).solve(qp, np.zeros(qp.n_vars),
                                                          np.zeros(dim))
        assert reference.solved
        scale = max(np.abs(reference.impulse).max(), 1e-3)
        assert np.abs(result.impulse - reference.impulse).max() < 1e-4 * scale
        regimes.add("open" if gamma[0] < 1e-9 else
                    "slide" if np.linalg.norm(gamma[1:]) > mu * gamma[0] * (1 - 1e-9)
                    else "stick")
    assert regimes == {"open", "slide", "stick"}


def test_euclidean_projection_after_a_w_step_is_wrong():
    """Why the local solve scales the cone: a W^-1 step followed by a plain projection on the
    Coulomb cone is not the local minimiser when the contact slides (b = 3.5 a)."""
    rng = np.random.default_rng(3)
    from granular.qp._dual_kernels import project
    mismatched = 0
    for _ in range(20):
        block = sphere_pair_block(rng, 3)
        mu = 0.3
        q = rng.normal(size=block.shape[1])
        qp = one_contact_qp(block, np.zeros(3), q, mu)
        exact = GaussSeidelSolver(tolerance=1e-300, max_iterations=1, retry_factor=0).solve(
            qp, np.zeros(qp.n_vars), np.zeros(3)).impulse
        w = block @ block.T
        naive = -np.linalg.solve(w, block @ (-q))
        project(naive, naive, np.array([0, 3]), np.array([mu]), True)
        if np.linalg.norm(exact[1:]) > mu * exact[0] * (1 - 1e-9) and exact[0] > 0:
            mismatched += np.abs(naive - exact).max() > 1e-3 * np.abs(exact).max()
    assert mismatched > 0


def stack(n_bodies, dim=3, r=0.01, friction=0.5):
    """A column of n touching spheres on a floor."""
    return scenes.resting_columns(dim, n_bodies, 1, r, friction)


@pytest.mark.parametrize("cone", ["polyhedral", "exact"])
def test_tall_stack_rests_warm_started(cone):
    """20 spheres on a floor: the load of the whole column must reach the floor contact each
    step. Cold, that takes O(n^2) sweeps (Gauss-Seidel on the chain's Laplacian); warm-started
    from the step before, a small fraction of that. The column stays, the floor carries it."""
    model, state = stack(20)
    sim = Simulation(model, state, 1e-3, solver=GaussSeidelSolver(tolerance=1e-3,
                                                                  max_iterations=5000),
                     cone=cone, on_unsolved="raise")
    sim.run(30)
    cold = sim.history[0].iterations
    assert cold > 500
    assert max(s.iterations for s in sim.history[-20:]) <= cold / 5
    assert np.abs(state.velocity).max() < 1e-2 * 9.81e-3    # h g = 9.81e-3 m/s
    floor = np.flatnonzero(sim.contacts.body_b < 0)
    assert floor.size == 1
    rows = slice(sim.assembler.row_start[floor[0]], sim.assembler.row_start[floor[0] + 1])
    weight = model.mass.sum() * 9.81 * 1e-3     # the floor's impulse per step
    assert sim.impulse[rows].sum() == pytest.approx(weight, rel=1e-2)


def test_failure_policy_retries_then_reports():
    """Short of the tolerance after max_iterations sweeps: retry_factor x more; still short,
    status max iterations with the residual in the detail, and the stepper raises."""
    qp, warm_x, _, _ = captured_qp(3, n=200, steps=6)
    result = GaussSeidelSolver(tolerance=1e-14, max_iterations=2, retry_factor=3).solve(
        qp, warm_x, np.zeros(qp.n_rows))
    assert not result.solved
    assert result.iterations == 2 + 6
    assert result.status == "max iterations"
    assert "sweeps" in result.detail
    retried = GaussSeidelSolver(tolerance=1e-6, max_iterations=2, retry_factor=500).solve(
        qp, warm_x, np.zeros(qp.n_rows))
    assert retried.solved and retried.iterations > 2
    model, state = granular.settled_pile(3, 60).build()
    sim = Simulation(model, state, 1e-3, solver=GaussSeidelSolver(
        tolerance=1e-14, max_iterations=1, retry_factor=1), on_unsolved="raise")
    with pytest.raises(SimulationError, match="not solved"):
        sim.run(3)


@pytest.mark.parametrize("cone", ["polyhedral", "exact"])
def test_coloured_parallel_sweep_agrees(cone):
    """The colour-by-colour prange sweep solves the same problem: no two contacts of one
    colour share a body, and the answer matches the serial sweep to the tolerance."""
    qp, warm_x, warm_impulse, _ = captured_qp(3, cone, n=200, steps=6)
    serial = GaussSeidelSolver(tolerance=1e-8, max_iterations=3000).solve(
        qp, warm_x, warm_impulse)
    solver = GaussSeidelSolver(tolerance=1e-8, max_iterations=3000, parallel=True)
    parallel = solver.solve(qp, warm_x, warm_impulse)
    assert serial.solved and parallel.solved
    assert solver.last_colours >= 2
    assert objective(qp, parallel.x) == pytest.approx(objective(qp, serial.x), rel=1e-7)
    assert parallel.residual < 1e-6


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("cone", ["polyhedral", "exact"])
def test_slide_to_roll_with_gauss_seidel(dim, cone):
    """A sphere (disk) set down sliding ends rolling at 5/7 (2/3) of its speed."""
    mu, v0, r, h = 0.2, 1.0, 0.1, 1e-3
    model, state = sliding_on_floor(dim, mu, v0, r)
    sim = Simulation(model, state, step_size=h, solver=GaussSeidelSolver(tolerance=1e-10),
                     cone=cone, on_unsolved="raise")
    sim.run(400)
    k = 0.5 if dim == 2 else 0.4
    assert state.velocity[0, 0] / v0 == pytest.approx(1.0 / (1.0 + k), rel=1e-6)
    assert abs(state.position[0, -1] - r) < 1e-8


def hollow_pile(nx=6, layers=6, r=0.01, friction=0.5):
    """Spheres of one size stacked layer on layer, each upper sphere in the hollow of four
    below (body-centred tetragonal), in a box: a dense pile at rest from the first step."""
    scene = Scene(dim=3)
    scene.add_material("default", friction=friction)
    for k in range(layers):
        shift = r if k % 2 else 0.0
        for i in range(nx - (k % 2)):
            for j in range(nx - (k % 2)):
                scene.add_body([r + 2 * r * i + shift, r + 2 * r * j + shift,
                                r + k * r * np.sqrt(2)], r)
    scene.add_box(np.zeros(3), [2 * r * nx, 2 * r * nx, 10 * r * layers], open_top=True)
    return scene.build()


@pytest.mark.parametrize("cone", ["polyhedral", "exact"])
def test_resting_pile_warm_start(cone):
    """Issue 11: the stepper's warm start (impulses mapped by contact id, scaled) starts a
    resting pile's step far below the cold residual, and Gauss-Seidel then needs at most 10
    sweeps (exact cone; the polyhedral one in the median: its 8 facet rows per contact are
    nearly parallel, and a few steps take more)."""
    model, state = hollow_pile()
    capture = Capture(GaussSeidelSolver(max_iterations=3000))
    sim = Simulation(model, state, 1e-3, solver=capture, cone=cone, on_unsolved="raise")
    sim.run(40)
    qp = capture.qp
    from granular.qp._dual_kernels import transpose_times_minus
    x = np.empty(qp.n_vars)
    transpose_times_minus(qp.col_ptr, qp.row_index, qp.values, capture.warm_impulse, qp.q, x)
    warm = contact_residuals(qp, x, capture.warm_impulse)["relative"]
    cold = contact_residuals(qp, -qp.q, np.zeros(qp.n_rows))["relative"]
    assert warm <= 0.1 * cold
    sweeps = [s.iterations for s in sim.history[-20:]]
    if cone == "exact":
        assert max(sweeps) <= 10
    else:
        assert np.median(sweeps) <= 10
    assert np.abs(state.velocity).max() < 1e-2 * 9.81e-3     # at rest: << h g


def test_tangent_basis_stays_put_near_axes():
    """The warm start's tangential impulses are in the contact's tangent basis: noise on a
    near-axis normal (every contact of a stacked pile, a floor, a side wall) must not turn
    the basis. It turns only where two components of n are equal and largest."""
    from granular.qp._kernels import tangent_basis
    rng = np.random.default_rng(5)
    for axis in range(3):
        for sign in (1.0, -1.0):
            base = np.zeros(3)
            base[axis] = sign
            normals = base + 1e-6 * rng.normal(size=(200, 3))
            normals /= np.linalg.norm(normals, axis=1)[:, None]
            first = np.zeros((200, 3))
            for c in range(200):
                t1, t2 = (np.array(t) for t in tangent_basis(normals, c)[1:])
                first[c] = t1
                assert abs(t1 @ normals[c]) < 1e-12 and abs(t2 @ normals[c]) < 1e-12
                assert np.cross(normals[c], t1) @ t2 == pytest.approx(1.0)
            assert np.all(np.abs(first - first[0]) < 1e-5)


def test_warm_start_turns_friction_into_the_new_tangent_basis():
    """A normal that crosses the 45-degree surface where tangent_basis changes (x and y
    components swap as the largest) gets a basis turned by ~118 degrees here: the carried
    tangential impulses must be turned with it, so the friction impulse stays the world
    vector it was (less its part along the new normal); unturned it points that far off.
    Contacts whose normal did not move keep their impulses exactly."""
    from granular.qp._kernels import tangent_basis
    from granular.qp.assembly import warm_start_impulses
    old = np.array([[0.60, 0.61, 0.52], [0.0, 0.0, 1.0]])
    new = np.array([[0.61, 0.60, 0.52], [0.0, 0.0, 1.0]])
    old /= np.linalg.norm(old, axis=1)[:, None]
    new /= np.linalg.norm(new, axis=1)[:, None]
    row_start = np.array([0, 3, 6])
    impulse = np.array([2.0, 0.3, -0.7, 1.0, 0.2, 0.1])
    index = np.array([0, 1])

    def friction(normals, c, rows):
        _, t1, t2 = (np.array(t) for t in tangent_basis(normals, c))
        return rows[1] * t1 + rows[2] * t2

    turned = warm_start_impulses(index, row_start, impulse, row_start, old, new, exact=True)
    carried = friction(old, 0, impulse[:3])
    expected = carried - (carried @ new[0]) * new[0]
    np.testing.assert_allclose(friction(new, 0, turned[:3]), expected, atol=1e-12)
    assert turned[0] == impulse[0]
    np.testing.assert_array_equal(turned[3:], impulse[3:])
    unturned = warm_start_impulses(index, row_start, impulse, row_start)
    assert np.linalg.norm(friction(new, 0, unturned[:3]) - expected) > 0.5 * np.linalg.norm(
        expected)
    # polyhedral rows (eq. 16, m = 8 facets d_k at 2 pi k / m): the multipliers move to the
    # facets nearest their old directions: normal impulse kept, friction within pi / m
    m = 8
    angles = 2 * np.pi * np.arange(m) / m

    def facet_friction(normals, c, beta):
        _, t1, t2 = (np.array(t) for t in tangent_basis(normals, c))
        return beta @ (np.cos(angles)[:, None] * t1 + np.sin(angles)[:, None] * t2)

    beta = np.array([0.0, 0.5, 2.0, 0.3, 0.0, 0.0, 0.1, 0.0])
    facets = np.concatenate([beta, 0.5 * beta])
    facet_start = np.array([0, m, 2 * m])
    turned = warm_start_impulses(index, facet_start, facets, facet_start, old, new)
    assert turned[:m].sum() == pytest.approx(beta.sum())
    carried = facet_friction(old, 0, beta)
    now = facet_friction(new, 0, turned[:m])
    cosine = now @ carried / (np.linalg.norm(now) * np.linalg.norm(carried))
    assert cosine > np.cos(np.pi / m) - 1e-3
    np.testing.assert_array_equal(turned[m:], facets[m:])
    unturned = facet_friction(new, 0, warm_start_impulses(index, facet_start, facets,
                                                          facet_start)[:m])
    assert unturned @ carried < 0.0      # ~118 degrees off


def test_warm_start_at_rest_is_never_worse_than_a_cold_start():
    """A 3D pile settling on the exact cone: from its tenth step on, the impulses the stepper
    carries over start every solve nearer the answer (relative natural-map residual) than
    zeros do. Before the warm start turned friction into the new tangent basis, 2 of these
    30 steps started worse than cold (contacts near 45 degrees, whose basis flips)."""
    from granular.qp import _dual_kernels
    from granular.qp.dual_solver import DualSolver
    from granular.scene import settled_pile

    starts = []

    class Probe(DualSolver):
        def solve(self, qp, warm_x, warm_impulse):
            gamma = np.array(warm_impulse, float)
            x = np.empty(qp.n_vars)
            _dual_kernels.transpose_times_minus(qp.col_ptr, qp.row_index, qp.values, gamma,
                                                qp.q, x)
            starts.append((contact_residuals(qp, x, gamma)["relative"],
                           contact_residuals(qp, -qp.q, np.zeros(qp.n_rows))["relative"]))
            return super().solve(qp, warm_x, warm_impulse)

    model, state = settled_pile(3, 200, friction=0.5).build()
    sim = Simulation(model, state, step_size=1e-2, solver=Probe(tolerance=1e-3), cone="exact")
    sim.run(40)
    warm, cold = np.array(starts[10:]).T
    assert np.all(warm < cold), f"warm {warm[warm >= cold]} vs cold {cold[warm >= cold]}"


def test_scaled_warm_start_minimises_the_dual_objective():
    """scale_warm_start picks s >= 0 minimising 1/2 |s A^T gamma - q|^2 - s l.gamma: no
    other multiple does better, and doubled (stale) impulses come back to the original."""
    from granular.qp.dual_solver import scale_warm_start
    qp, _, _, sim = captured_qp(3, "exact")
    A = qp.matrix()
    gamma = 2.0 * sim.impulse

    def dual(g):
        return 0.5 * float(np.sum((A.T @ g - qp.q) ** 2)) - float(qp.lower @ g)

    scaled = gamma.copy()
    x = A.T @ scaled - qp.q
    s = scale_warm_start(qp, scaled, x)
    assert np.allclose(x, A.T @ scaled - qp.q)
    for other in (0.0, 0.9 * s, 1.1 * s, 1.0):
        assert dual(scaled) <= dual(other * gamma) + 1e-15
    assert 0.3 < s < 0.7


def test_auto_picks_a_real_solver_and_config_defaults_keep_the_solvers_own():
    """run.solver.name defaults to auto; auto returns a real solver chosen by dimension and
    cone; a null tolerance or iteration limit leaves the chosen solver's own default. In 3D,
    on either cone, its tolerance is the shaken-bed knee at that study's step, tighter in
    proportion for longer steps (the run's step size reaches it from the config); in 2D and
    with 3D rolling resistance the dual solver's own 1e-5."""
    from granular.config.loader import load_config
    from granular.driver import make_simulation
    from granular.qp import DualSolver, GaussSeidelSettings, solver_by_name
    exact_3d = solver_by_name("auto", dim=3, cone="exact")
    assert exact_3d.name == "dual" and exact_3d.settings.tolerance == 3e-3
    from granular.bench.step import SHAKEN_BED_STEP
    from granular.qp.auto import STEP_3D
    assert STEP_3D == SHAKEN_BED_STEP       # the knee's step is the study's
    for cone in ("exact", "polyhedral"):
        for h, tolerance in ((1e-3, 3e-3), (1 / 300, 3e-3), (1 / 150, 1.5e-3), (1e-2, 1e-3)):
            chosen = solver_by_name("auto", dim=3, cone=cone, step_size=h)
            assert chosen.name == "dual"
            assert chosen.settings.tolerance == pytest.approx(tolerance, rel=1e-12)
    assert solver_by_name("auto", dim=3, cone="exact", tolerance=1e-5).settings.tolerance == 1e-5
    for dim, cone in ((2, "exact"), (2, "polyhedral")):
        chosen = solver_by_name("auto", dim=dim, cone=cone)
        assert chosen.name == "dual" and chosen.settings.tolerance == 1e-5
    with pytest.raises(ValueError, match="give dim"):
        solver_by_name("auto")
    config = load_config({"dim": 3, "bodies": [{"kind": "single", "position": [0, 0, 0.1],
                                                "radius": 0.01}],
                          "container": {"kind": "floor", "lower": [0, 0, 0]},
                          "run": {"step_size": 0.01, "duration": 0.02, "cone": "exact"}})
    assert config["run"]["solver"]["name"] == "auto"
    assert config["run"]["solver"]["tolerance"] is None
    model, state = granular.scene.from_config.build_scene(config).build()
    sim = make_simulation(config, model, state)
    assert isinstance(sim.solver, DualSolver)
    assert sim.solver.settings.tolerance == pytest.approx(1e-3, rel=1e-12)
    assert solver_by_name("gauss_seidel").settings == GaussSeidelSettings()
    assert solver_by_name("dual", None, None).settings.tolerance == DualSolver().settings.tolerance
    # rolling resistance: Clarabel at its own tolerance in 2D, the dual solver in 3D at the
    # rolling bed's knee (docs/solvers.md: the polyhedral cone's 1e-5), and a config's
    # materials decide it
    assert solver_by_name("auto", dim=2, rolling=True).name == "clarabel"
    rolling = solver_by_name("auto", dim=3, rolling=True)
    assert rolling.name == "dual" and rolling.settings.tolerance == 1e-5
    for mu_r, name in ((0.0, "dual"), (1e-4, "clarabel")):
        config = load_config({"dim": 2, "materials": [{"name": "default", "friction": 0.5,
                                                       "rolling_friction": mu_r}],
                              "bodies": [{"kind": "single", "position": [0, 0.1],
                                          "radius": 0.01}],
                              "container": {"kind": "floor", "lower": [0, 0]},
                              "run": {"step_size": 0.01, "duration": 0.02}})
        model, state = granular.scene.from_config.build_scene(config).build()
        assert make_simulation(config, model, state).solver.name == name
