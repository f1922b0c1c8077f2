"""The matrix-free dual solver (APGD) against OSQP/Clarabel on the same QPs, its optimality
conditions, warm starts, the failure policy, and a physics case run with it."""
import numpy as np
import pytest

import granular
from granular import OSQPSettings, OSQPSolver, Simulation, SimulationError
from granular.qp import ClarabelSolver, DualSolver, contact_residuals, kkt_residual
import scenes
from solver_helpers import Capture, captured_qp, objective
from scenes import sliding_on_floor


@pytest.mark.parametrize("dim", [2, 3])
def test_dual_matches_osqp_on_polyhedral_qp(dim):
    """Same QP of eq. (16): equal objective and velocities (the multipliers need not agree:
    with m facets per contact they are not unique), and KKT conditions met."""
    qp, warm_x, warm_impulse, _ = captured_qp(dim)
    reference = OSQPSolver(OSQPSettings(tolerance=1e-10)).solve(qp, warm_x, warm_impulse)
    result = DualSolver(tolerance=1e-10).solve(qp, warm_x, np.zeros(qp.n_rows))
    assert result.solved and reference.solved
    f_ref = objective(qp, reference.x)
    assert objective(qp, result.x) == pytest.approx(f_ref, rel=1e-8, abs=1e-14)
    scale = np.abs(reference.x).max()
    assert np.abs(result.x - reference.x).max() < 1e-5 * scale
    kkt = kkt_residual(qp, result.x, result.impulse)
    assert kkt["stationarity"] < 1e-12          # x = A^T gamma - q by construction
    assert kkt["dual"] == 0.0                   # gamma >= 0 by projection
    residual = contact_residuals(qp, result.x, result.impulse)
    assert residual["relative"] < 1e-9
    assert residual["cone"] < 1e-9 * np.abs(qp.lower).max()


def test_dual_matches_clarabel_on_exact_cone():
    """Eq. (18): APGD with Coulomb-cone projections vs. the interior point on the SOCP."""
    qp, warm_x, warm_impulse, _ = captured_qp(3, cone="exact")
    reference = ClarabelSolver(tolerance=1e-10).solve(qp, warm_x, warm_impulse)
    result = DualSolver(tolerance=1e-9).solve(qp, warm_x, np.zeros(qp.n_rows))
    assert reference.solved and result.solved
    assert objective(qp, result.x) == pytest.approx(objective(qp, reference.x), rel=1e-7)
    assert np.abs(result.x - reference.x).max() < 1e-4 * np.abs(reference.x).max()
    gamma = result.impulse.reshape(-1, 3)
    mu = qp.mu[: gamma.shape[0]]
    # multipliers in the Coulomb cones, velocities in the dual cones (to the tolerance)
    assert np.all(np.hypot(gamma[:, 1], gamma[:, 2]) <= mu * gamma[:, 0] * (1 + 1e-12) + 1e-15)
    residual = contact_residuals(qp, result.x, result.impulse)
    assert residual["relative"] < 1e-8


def resting_columns(dim, layers=6, columns=3, r=0.1):
    """Columns of touching bodies (gap 0) on a floor: at rest, the same impulses every step."""
    return scenes.resting_columns(dim, layers, columns, r)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("cone", ["polyhedral", "exact"])
def test_warm_start_reduces_iterations(dim, cone):
    """The impulses of the step before, mapped by persistent contact id, start the solve at
    its end: on resting columns a warm solve takes a fraction of the cold one's iterations,
    and the stepper (which warm-starts) needs few once at rest."""
    model, state = resting_columns(dim)
    capture = Capture(DualSolver(tolerance=1e-8))
    sim = Simulation(model, state, 1e-3, solver=capture, cone=cone, on_unsolved="raise")
    sim.run(20)
    qp = capture.qp
    cold = DualSolver(tolerance=1e-8).solve(qp, capture.warm_x, np.zeros(qp.n_rows))
    warm = DualSolver(tolerance=1e-8).solve(qp, capture.warm_x, capture.warm_impulse)
    assert cold.solved and warm.solved
    assert warm.iterations <= cold.iterations // 2
    assert np.mean([s.iterations for s in sim.history[-10:]]) <= cold.iterations / 4
    assert np.abs(warm.x - cold.x).max() <= 1e-6 * np.abs(qp.q).max()
    assert np.abs(state.velocity).max() < 1e-6      # still at rest


def test_failure_policy_retries_then_reports():
    """A solve short of its tolerance is retried with retry_factor x the iterations; still
    short, it says so (solved False, status names the residual) and the stepper raises."""
    qp, warm_x, _, _ = captured_qp(3, n=200, steps=6)
    result = DualSolver(tolerance=1e-12, max_iterations=3, retry_factor=2).solve(
        qp, warm_x, np.zeros(qp.n_rows))
    assert not result.solved
    assert result.iterations == 3 + 6
    assert "max iterations" in result.status
    assert result.residual > 1e-12
    # a retry that succeeds is accepted
    retried = DualSolver(tolerance=1e-6, max_iterations=5, retry_factor=400).solve(
        qp, warm_x, np.zeros(qp.n_rows))
    assert retried.solved and retried.iterations > 5
    model, state = granular.settled_pile(3, 60).build()
    sim = Simulation(model, state, 1e-3, solver=DualSolver(tolerance=1e-14, max_iterations=2,
                                                           retry_factor=1),
                     on_unsolved="raise")
    with pytest.raises(SimulationError, match="not solved"):
        sim.run(3)


def test_osqp_rejects_exact_cone():
    model, state = granular.settled_pile(3, 8).build()
    with pytest.raises(ValueError, match="cannot solve cone='exact'"):
        Simulation(model, state, 1e-3, cone="exact")
    with pytest.raises(ValueError, match="cannot solve cone='round'"):
        Simulation(model, state, 1e-3, cone="round", solver=DualSolver())


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("cone", ["polyhedral", "exact"])
def test_slide_to_roll_with_dual_solver(dim, cone):
    """A disk/sphere put down sliding at v0 without spin on a flat ends rolling at
    v0 / (1 + I/(m r^2)) = 2/3 v0 (disk), 5/7 v0 (sphere): angular momentum about the contact
    point is conserved through the sliding phase."""
    mu, v0, r, h = 0.2, 1.0, 0.1, 1e-3
    model, state = sliding_on_floor(dim, mu, v0, r)
    sim = Simulation(model, state, step_size=h, solver=DualSolver(tolerance=1e-10), cone=cone,
                     on_unsolved="raise")
    sim.run(400)
    k = 0.5 if dim == 2 else 0.4
    assert state.velocity[0, 0] / v0 == pytest.approx(1.0 / (1.0 + k), rel=1e-6)
    spin = state.angular_velocity[0, 0] if dim == 2 else -state.angular_velocity[0, 1]
    assert spin == pytest.approx(-state.velocity[0, 0] / r, rel=1e-6)
    assert abs(state.position[0, -1] - r) < 1e-8
    assert all(s.solved for s in sim.history)


def test_dual_settled_pile_energy_does_not_grow():
    """A settling pile stepped by the dual solver loses energy (nothing drives it)."""
    model, state = granular.settled_pile(3, 200).build()
    sim = Simulation(model, state, 1e-3, solver=DualSolver(tolerance=1e-6), cone="exact")
    energies = []
    for _ in range(20):
        sim.step()
        energies.append(sim.kinetic_energy() + sim.potential_energy())
    assert all(s.solved for s in sim.history)
    assert np.all(np.diff(energies) <= 1e-9 * abs(energies[0]))


def _frictionless_subset(qp, every=3):
    """The exact-cone QP with every `every`-th contact made frictionless (its tangent rows
    dropped, mu = 0): contacts of 1 and 3 (2D: 2) rows mixed in one problem."""
    from granular.qp.assembly import ContactQP
    keep, starts, mu = [], [0], []
    for c in range(qp.row_start.shape[0] - 1):
        rows = list(range(qp.row_start[c], qp.row_start[c + 1]))
        if c % every == 0:
            rows = rows[:1]
        keep += rows
        starts.append(len(keep))
        mu.append(0.0 if len(rows) == 1 else qp.mu[c])
    a = qp.matrix()[keep].tocsc()
    a.sort_indices()
    return ContactQP(qp.n_vars, len(keep), a.indptr.astype(np.int64),
                     a.indices.astype(np.int64), a.data, qp.q, qp.lower[keep],
                     np.array(starts, np.int64), False, cone="exact", mu=np.array(mu))


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("mixed", [False, True])
def test_block_form_matches_csc_and_clarabel(dim, mixed):
    """The exact cone on per-contact dense blocks: without the preconditioner it is the CSC
    iteration in another layout (the same iterates, so the same count); preconditioned, it
    reaches the same solution as the CSC path and as Clarabel's interior point, also with
    frictionless (one-row) and frictional contacts mixed."""
    qp, warm_x, warm_impulse, _ = captured_qp(dim, cone="exact", n=120)
    if mixed:
        qp = _frictionless_subset(qp)
    zero = np.zeros(qp.n_rows)
    reference = ClarabelSolver(tolerance=1e-10).solve(qp, warm_x, warm_impulse)
    csc = DualSolver(tolerance=1e-9, blocks=False).solve(qp, warm_x, zero)
    plain = DualSolver(tolerance=1e-9, precondition=False).solve(qp, warm_x, zero)
    pre = DualSolver(tolerance=1e-9).solve(qp, warm_x, zero)
    assert reference.solved and csc.solved and plain.solved and pre.solved
    scale = np.abs(reference.x).max()
    assert plain.iterations == csc.iterations
    assert np.abs(plain.x - csc.x).max() < 1e-12 * scale
    for result in (csc, pre):
        assert objective(qp, result.x) == pytest.approx(objective(qp, reference.x), rel=1e-7)
        assert np.abs(result.x - reference.x).max() < 1e-4 * scale
    assert np.abs(pre.x - csc.x).max() < 1e-6 * scale
    assert contact_residuals(qp, pre.x, pre.impulse)["relative"] < 1e-8


@pytest.mark.parametrize("dim, dof", [(2, 3), (3, 6)])
def test_body_form_passes_match_the_column_passes(dim, dof):
    """The blocks in the body form (two groups of a body's dofs per contact) give A^T gamma - q
    and A x - l as the column-index passes and the CSC do; a layout whose columns are not
    whole bodies (a group out of order, or 3D's twelve columns read as 2D's groups of three)
    is refused, so those keep the column passes."""
    from granular.qp import _dual_block_kernels as bk
    from granular.qp.blocks import ContactBlocks
    from granular.qp.dual_solver import with_body_form
    qp, warm_x, _, _ = captured_qp(dim, cone="exact", n=120)
    rows = dim
    contacts = qp.row_start.shape[0] - 1
    b = ContactBlocks().gather(qp, True, np.ascontiguousarray(qp.mu[:contacts]))
    pair = np.empty((contacts, 2), np.int64)
    body = np.empty(2 * dof * rows * contacts)
    assert bk.body_layout(rows, dof, b["cols"], b["col_start"], b["block"], pair, body)
    assert np.any(pair[:, 1] == pair[:, 0]) and np.any(pair[:, 1] != pair[:, 0])  # walls, pairs
    columns = (rows, b["block"], b["cols"], b["block_start"], b["col_start"], qp.row_start)
    laid = with_body_form((*columns, *bk.NO_BODIES), ContactBlocks())   # 3D: the sphere form
    assert laid[7].shape[0] == {2: 12, 3: 15}[dim] * contacts
    for ops in ((*columns, *bk.NO_BODIES), laid):
        _assert_passes_match_the_csc(qp, ops)
    shuffled = b["cols"].copy()
    shuffled[b["col_start"][5] + 1], shuffled[b["col_start"][5] + 2] = \
        shuffled[b["col_start"][5] + 2], shuffled[b["col_start"][5] + 1]
    assert not bk.body_layout(rows, dof, shuffled, b["col_start"], b["block"], pair, body)
    if dim == 3:
        assert not bk.body_layout(2, 3, b["cols"], b["col_start"], b["block"], pair, body)


def test_sphere_form_refuses_blocks_that_are_not_spheres():
    """The sphere form holds a block as F, n and three scalars because a sphere's lever arm
    lies along its normal; a block whose angular entries say otherwise (one changed by 1e-6
    of the largest) is refused, and with_body_form then keeps the column passes."""
    from granular.qp import _dual_block_kernels as bk
    from granular.qp.blocks import ContactBlocks
    from granular.qp.dual_solver import with_body_form
    qp, _, _, _ = captured_qp(3, cone="exact", n=120)
    contacts = qp.row_start.shape[0] - 1
    b = ContactBlocks().gather(qp, True, np.ascontiguousarray(qp.mu[:contacts]))
    pair = np.empty((contacts, 2), np.int64)
    body = np.empty(36 * contacts)
    assert bk.body_layout(3, 6, b["cols"], b["col_start"], b["block"], pair, body)
    sphere = np.empty(15 * contacts)
    assert bk.sphere_layout(body, pair, sphere)
    bent = body.copy()
    bent[36 * 7 + 9 + 3 * 1 + 2] += 1e-6 * np.abs(body).max()  # side a, angular dof 1, row t2
    assert not bk.sphere_layout(bent, pair, sphere)
    columns = (3, b["block"], b["cols"], b["block_start"], b["col_start"], qp.row_start,
               *bk.NO_BODIES)
    bent_block = b["block"].copy()
    bent_block[3 * (b["col_start"][7] + 4) + 2] += 1e-6 * np.abs(b["block"]).max()
    ops = with_body_form((3, bent_block, *columns[2:]), ContactBlocks())
    assert bk.form_of(ops[0], ops[6], ops[7]) == bk.COLUMNS3


def test_assembled_sphere_form_is_the_fitted_one_and_solves_alike():
    """The assembler's sphere form (ContactQP.spheres, qp/_kernels.sphere_form: 15 numbers a
    contact from its normal and its bodies' radii and masses) is the one the dual solver fits
    to the blocks it gathers out of the CSC (body_layout, sphere_layout), for walls and body
    pairs alike; a solve on it, preconditioned or not, takes the same iterations to the same
    answer as one on the gathered blocks. QPs of other rows (2D, facets, frictionless) have
    none."""
    import dataclasses
    from granular.qp import _dual_block_kernels as bk
    from granular.qp.blocks import ContactBlocks
    from granular.qp.dual_solver import with_body_form
    qp, warm_x, warm_impulse, _ = captured_qp(3, cone="exact", n=120)
    pair, form = qp.spheres
    gathered = dataclasses.replace(qp, spheres=None)
    contacts = qp.row_start.shape[0] - 1
    blocks = ContactBlocks()
    b = blocks.gather(gathered, True, np.ascontiguousarray(qp.mu[:contacts]), gram=False)
    laid = with_body_form((3, b["block"], b["cols"], b["block_start"], b["col_start"],
                           qp.row_start, *bk.NO_BODIES), blocks)
    assert np.any(pair[:, 1] == pair[:, 0]) and np.any(pair[:, 1] != pair[:, 0])  # walls, pairs
    assert np.array_equal(laid[6], pair)
    assert np.allclose(laid[7], form, rtol=0, atol=1e-14 * np.abs(form).max())
    for precondition in (True, False):
        on_form, on_blocks = (DualSolver(tolerance=1e-6, precondition=precondition).solve(
            problem, warm_x, warm_impulse) for problem in (qp, gathered))
        assert on_form.solved and on_form.iterations == on_blocks.iterations
        assert abs(on_form.residual - on_blocks.residual) <= 1e-9 * on_blocks.residual
        assert np.allclose(on_form.impulse, on_blocks.impulse, rtol=0,
                           atol=1e-10 * np.abs(on_blocks.impulse).max())
    for dim, cone, friction in ((2, "exact", 0.5), (3, "polyhedral", 0.5), (3, "exact", 0.0)):
        assert captured_qp(dim, cone=cone, friction=friction)[0].spheres is None


@pytest.mark.parametrize("cone", ["exact", "polyhedral"])
def test_far_variant_solves_alike(monkeypatch, cone):
    """A 3D problem of at least FAR_MIN_CONTACTS contacts takes the far variant: operator
    passes that prefetch each contact's second body and, on the exact cone, the sphere form
    in single precision (FAR_DTYPE). A prefetch moves no value, so on polyhedral rows (their
    facet form stays in double) that variant takes the same iterations to the same impulses,
    bit for bit; on the exact cone the form's rounding (~6e-8) moves the iterates by rounding
    only: the same iterations to within two, the same velocities to 1e-6 of the largest.
    (The threshold is lowered to take the variant on a small pile.)"""
    from granular.qp import _dual_block_kernels as bk
    qp, warm_x, warm_impulse, _ = captured_qp(3, cone=cone, n=120)
    answers, forms = [], []
    original = bk.kernels
    for threshold in (bk.FAR_MIN_CONTACTS, 0):
        monkeypatch.setattr(bk, "FAR_MIN_CONTACTS", threshold)
        chosen = []

        def recording(ops, threads):
            taken = original(ops, threads)
            chosen.append((taken.apgd.py_func.__name__, ops[7].dtype))
            return taken
        monkeypatch.setattr(bk, "kernels", recording)
        for precondition in (True, False):
            answers.append(DualSolver(tolerance=1e-6, precondition=precondition).solve(
                qp, warm_x, warm_impulse))
        assert chosen and all(name.endswith("_far") == (threshold == 0) for name, _ in chosen)
        forms.append({dtype for _, dtype in chosen})
    monkeypatch.setattr(bk, "kernels", original)
    exact = cone == "exact"
    assert forms == [{np.dtype(np.float64)},
                     {np.dtype(bk.FAR_DTYPE if exact else np.float64)}]
    for usual, far in zip(answers[:2], answers[2:]):
        assert usual.solved and far.solved and usual.iterations > 5
        if exact:
            assert abs(far.iterations - usual.iterations) <= 2
            assert np.abs(far.x - usual.x).max() <= 1e-6 * np.abs(usual.x).max()
            assert far.residual <= 1e-6
        else:
            assert far.iterations == usual.iterations
            assert np.array_equal(far.impulse, usual.impulse) and np.array_equal(far.x, usual.x)


@pytest.mark.parametrize("dim,cone", [(2, "polyhedral"), (2, "exact"), (3, "exact")])
def test_rounding_floor_stops_a_solve_whose_speeds_are_rounding(dim, cone):
    """A fast disk (sphere) hits an equal one at 150 m/s: after the impact both move at 75 m/s
    and their contact's bound is 1e-14 m/s, so v_ref is at the rounding level of the contact
    velocity's terms and tolerance x v_ref below what double precision resolves. Each such
    step stops at the rounding floor (dual_solver.stopping_threshold) within a few
    iterations, instead of running to the cap on rounding noise (30 000 iterations, unsolved,
    before the floor); the impact shares the momentum."""
    from granular import Scene
    r, speed = 0.05, 150.0
    scene = Scene(dim=dim, gravity=[0.0] * dim)
    scene.add_material("default", friction=0.5 if cone == "exact" else 0.0, density=1000.0)
    scene.add_body([0.0] * dim, r, velocity=[speed] + [0.0] * (dim - 1))
    scene.add_body([0.6] + [0.0] * (dim - 1), r)
    model, state = scene.build()
    sim = Simulation(model, state, 1e-3, solver=DualSolver(), cone=cone)
    sim.run(10)
    assert all(s.solved for s in sim.history)
    assert max(s.iterations for s in sim.history) <= 10
    np.testing.assert_allclose(state.velocity[:, 0], [speed / 2, speed / 2], rtol=1e-6)


def test_polyhedral_rows_on_blocks_are_the_csc_iteration():
    """2D polyhedral rows (two facets of eq. 16 per contact) go through the block passes with
    each row projected on >= 0 and no scaling: the CSC path's iterates (same count, same x)
    and its residual measure, on the quickstart-like settling pile."""
    qp, warm_x, warm_impulse, _ = captured_qp(2, n=120)
    assert qp.cone == "polyhedral" and np.diff(qp.row_start).max() == 2
    csc = DualSolver(tolerance=1e-8, blocks=False).solve(qp, warm_x, warm_impulse)
    blocks = DualSolver(tolerance=1e-8).solve(qp, warm_x, warm_impulse)
    assert csc.solved and blocks.solved and blocks.iterations == csc.iterations > 10
    assert np.abs(blocks.x - csc.x).max() < 1e-10 * np.abs(csc.x).max()
    assert blocks.residual == pytest.approx(
        contact_residuals(qp, blocks.x, blocks.impulse)["relative"], rel=1e-6)
    assert blocks.impulse.min() >= 0.0


def _assert_passes_match_the_csc(qp, ops):
    """A^T gamma - q and A x - l through the block passes of ops are the CSC's, to rounding,
    at random gamma and x."""
    from granular.qp import _dual_block_kernels as bk
    from granular.qp._dual_kernels import times_minus, transpose_times_minus
    rng = np.random.default_rng(4)
    gamma, x = rng.normal(size=qp.n_rows), rng.normal(size=qp.n_vars)
    out_x, out_g = np.empty(qp.n_vars), np.empty(qp.n_rows)
    bk.kernels(ops, 1).transpose_times_minus(*ops, gamma, qp.q, out_x, np.empty((1, qp.n_vars)))
    bk.kernels(ops, 1).times_minus(*ops, x, qp.lower, out_g, np.empty((1, qp.n_vars)))
    csc_x, csc_g = np.empty(qp.n_vars), np.empty(qp.n_rows)
    transpose_times_minus(qp.col_ptr, qp.row_index, qp.values, gamma, qp.q, csc_x)
    times_minus(qp.col_ptr, qp.row_index, qp.values, x, qp.lower, csc_g)
    assert np.allclose(out_x, csc_x, rtol=0, atol=1e-12 * np.abs(csc_x).max())
    assert np.allclose(out_g, csc_g, rtol=0, atol=1e-12 * np.abs(csc_g).max())


def test_facet_form_passes_match_the_csc():
    """3D polyhedral contacts (eq. 16, m = 8 facet rows each) in the facet form: each block
    is kept as the 3 x 12 block of [n; mu t1; mu t2] it is made of (in the sphere form), and
    A^T gamma - q and A x - l through it are the CSC's. A block whose rows are not such facets (one entry
    changed) is refused, so it keeps the column passes."""
    from granular.qp import _dual_block_kernels as bk
    from granular.qp.blocks import ContactBlocks
    qp, _, _, _ = captured_qp(3, cone="polyhedral", n=120)
    sizes = np.diff(qp.row_start)
    assert np.all(sizes == 8)
    contacts = sizes.shape[0]
    b = ContactBlocks().gather(qp, False, np.zeros(contacts))
    pair = np.empty((contacts, 2), np.int64)
    body = np.empty(36 * contacts)
    assert bk.facet_layout(8, b["cols"], b["col_start"], b["block"], pair, body)
    sphere = np.empty(15 * contacts)
    assert bk.sphere_layout(body, pair, sphere)
    ops = (8, b["block"], b["cols"], b["block_start"], b["col_start"], qp.row_start, pair, sphere)
    _assert_passes_match_the_csc(qp, ops)
    changed = b["block"].copy()
    changed[8 * b["col_start"][5] + 3] *= 1.01
    assert not bk.facet_layout(8, b["cols"], b["col_start"], changed, pair, body)


def test_rolling_form_passes_match_the_csc():
    """3D rolling facets (effects/rolling.py: 8 sliding x 4 rolling rows a contact) in the
    rolling form: each block kept as the 5 x 12 block of [n; mu t1; mu t2] and the two
    rolling rows it is made of (17 numbers a contact in the sphere form), and A^T gamma - q
    and A x - l through it are the CSC's. Blocks whose rows are plain facets, or not of
    that shape (one entry changed), are refused: they keep their own passes."""
    from granular.qp import _dual_block_kernels as bk
    from granular.qp.blocks import ContactBlocks
    from granular.qp.dual_solver import with_body_form
    qp, _, _, _ = captured_qp(3, cone="polyhedral", n=120, rolling=2e-4)
    sizes = np.diff(qp.row_start)
    assert np.all(sizes == 32)
    contacts = sizes.shape[0]
    blocks = ContactBlocks()
    b = blocks.gather(qp, False, np.zeros(contacts))
    ops = with_body_form((32, b["block"], b["cols"], b["block_start"], b["col_start"],
                          qp.row_start, *bk.NO_BODIES), blocks)
    assert bk.form_of(ops[0], ops[6], ops[7]) == bk.BODY_ROLLING
    pair = ops[6]
    assert np.any(pair[:, 1] == pair[:, 0]) and np.any(pair[:, 1] != pair[:, 0])  # walls, pairs
    _assert_passes_match_the_csc(qp, ops)
    pair, body = np.empty((contacts, 2), np.int64), np.empty(36 * contacts)   # the refusals'
    roll = np.empty(24 * contacts)
    assert not bk.facet_layout(32, b["cols"], b["col_start"], b["block"], pair, body)
    assert not bk.rolling_layout(4, 8, b["cols"], b["col_start"], b["block"], pair, body, roll)
    changed = b["block"].copy()
    changed[32 * b["col_start"][5] + 3] *= 1.01
    assert not bk.rolling_layout(8, 4, b["cols"], b["col_start"], changed, pair, body, roll)
    facets, _, _, _ = captured_qp(3, cone="polyhedral", n=120)
    b = ContactBlocks().gather(facets, False, np.zeros(facets.row_start.shape[0] - 1))
    assert not bk.rolling_layout(4, 2, b["cols"], b["col_start"], b["block"], pair, body, roll)


def test_3d_rolling_facets_on_blocks_are_the_csc_iteration():
    """The dual solver on 3D rolling facets takes the rolling form: the CSC path's iteration
    (the same count to 1 %, the same answer to the tolerance: the two paths' sums round
    apart, and the rolling directions are the slow ones, so their answers differ by ~10-50x
    the tolerance, shrinking with it) and its residual measure."""
    qp, warm_x, warm_impulse, _ = captured_qp(3, cone="polyhedral", n=120, rolling=2e-4)
    csc = DualSolver(tolerance=1e-8, blocks=False).solve(qp, warm_x, warm_impulse)
    blocks = DualSolver(tolerance=1e-8).solve(qp, warm_x, warm_impulse)
    assert csc.solved and blocks.solved and csc.iterations > 1000
    assert abs(blocks.iterations - csc.iterations) <= 0.01 * csc.iterations
    assert np.abs(blocks.x - csc.x).max() < 1e-6 * np.abs(csc.x).max()
    assert blocks.residual == pytest.approx(
        contact_residuals(qp, blocks.x, blocks.impulse)["relative"], rel=1e-6)
    assert blocks.impulse.min() >= 0.0


def test_3d_facets_on_blocks_are_the_csc_iteration():
    """The dual solver on 3D polyhedral rows (8 facets) takes the facet form: the CSC path's
    iteration (the same count, the same answer to rounding) and its residual measure."""
    qp, warm_x, warm_impulse, _ = captured_qp(3, cone="polyhedral", n=120)
    csc = DualSolver(tolerance=1e-8, blocks=False).solve(qp, warm_x, warm_impulse)
    blocks = DualSolver(tolerance=1e-8).solve(qp, warm_x, warm_impulse)
    assert csc.solved and blocks.solved and csc.iterations > 10
    assert abs(blocks.iterations - csc.iterations) <= 2
    assert np.abs(blocks.x - csc.x).max() < 1e-8 * np.abs(csc.x).max()
    assert blocks.residual == pytest.approx(
        contact_residuals(qp, blocks.x, blocks.impulse)["relative"], rel=1e-6)
    assert blocks.impulse.min() >= 0.0


@pytest.mark.parametrize("dim", [2, 3])
def test_preconditioned_solution_meets_the_cone_conditions(dim):
    """Eq. (18)'s conditions at the preconditioned answer, checked in the original variables:
    every impulse in its Coulomb cone (exactly: the widened cone of the scaled variables maps
    back onto it), every contact velocity g = A x - l in the dual cone g_n >= mu |g_t|, and
    complementarity gamma_c . g_c = 0, each to the solve's tolerance."""
    model, state = resting_columns(dim)
    capture = Capture(DualSolver(tolerance=1e-4))
    Simulation(model, state, 1e-3, solver=capture, cone="exact").run(5)
    qp, warm_x = capture.qp, capture.warm_x
    result = DualSolver(tolerance=1e-9).solve(qp, warm_x, np.zeros(qp.n_rows))
    assert result.solved
    rows = dim
    gamma = result.impulse.reshape(-1, rows)
    g = (qp.matrix() @ result.x - qp.lower).reshape(-1, rows)
    mu = qp.mu[: gamma.shape[0]]
    v = max(np.abs(qp.lower).max(), np.abs(qp.matrix() @ qp.q).max())
    gamma_t = np.linalg.norm(gamma[:, 1:], axis=1)
    g_t = np.linalg.norm(g[:, 1:], axis=1)
    assert np.all(gamma_t <= mu * gamma[:, 0] * (1 + 1e-12) + 1e-15)
    assert np.all(mu * g_t - g[:, 0] <= 1e-8 * v)
    assert np.abs(np.sum(gamma * g, axis=1)).max() <= 1e-8 * v * np.abs(gamma).max()
    # the answer is not trivial: the columns' contacts carry their weight
    assert np.sum(gamma[:, 0] > 1e-3 * gamma[:, 0].max()) >= gamma.shape[0] // 2


def test_block_form_failure_policy():
    """The preconditioned block form keeps the failure policy: a retry with retry_factor x
    the iterations, then MAX_ITERATIONS with the measure reached, and the stepper raises."""
    qp, warm_x, _, _ = captured_qp(3, cone="exact", n=200, steps=6)
    result = DualSolver(tolerance=1e-12, max_iterations=3, retry_factor=2).solve(
        qp, warm_x, np.zeros(qp.n_rows))
    assert not result.solved
    assert result.iterations == 3 + 6
    assert result.status == "max iterations"
    assert "relative residual" in result.detail and result.residual > 1e-12
    assert result.residual == pytest.approx(
        contact_residuals(qp, result.x, result.impulse)["relative"], rel=1e-6)
    retried = DualSolver(tolerance=1e-6, max_iterations=5, retry_factor=400).solve(
        qp, warm_x, np.zeros(qp.n_rows))
    assert retried.solved and retried.iterations > 5
    model, state = granular.settled_pile(3, 60).build()
    sim = Simulation(model, state, 1e-3, cone="exact", on_unsolved="raise",
                     solver=DualSolver(tolerance=1e-14, max_iterations=2, retry_factor=1))
    with pytest.raises(SimulationError, match="not solved"):
        sim.run(3)


@pytest.mark.parametrize("start, tolerance, long",
                         [("warm", 1e-3, False), ("cold", 1e-8, True)])
def test_sparse_residual_checks_stop_within_three_iterations_of_the_crossing(start, tolerance,
                                                                             long):
    """The preconditioned block APGD (here 3D) measures its residual on a sparser schedule
    (_residual_due): from the same start it follows the same iterates as checking every
    iteration, so it stops no earlier, at most 3 iterations later (where the crossing is
    inside the first 8 iterations, at the same one), and what it returns meets the
    tolerance by the solver-independent measure."""
    from granular.qp import _dual_block_kernels as bk
    from granular.qp.blocks import ContactBlocks
    from granular.qp.dual_solver import residual_scale_omega, with_body_form
    qp, warm_x, warm_impulse, _ = captured_qp(3, cone="exact", n=120)
    contacts = qp.row_start.shape[0] - 1
    mu = np.ascontiguousarray(qp.mu[:contacts])
    blocks = ContactBlocks()
    b = blocks.gather(qp, True, mu)
    scale, inverse, lower = (np.empty(qp.n_rows) for _ in range(3))
    cone_mu = np.empty(contacts)
    bk.cone_scaling(b["w"], b["w_start"], qp.row_start, mu, scale, cone_mu)
    bk.scale_rows(b["block"], b["block_start"], qp.row_start, scale, qp.lower, lower, inverse)
    ops = with_body_form((3, b["block"], b["cols"], b["block_start"], b["col_start"],
                          qp.row_start, *bk.NO_BODIES), blocks)
    kernels = bk.kernels(ops, 1)
    omega = residual_scale_omega(qp, np.empty(qp.n_rows))
    v_ref = max(np.abs(qp.lower).max(), 1e-300)
    runs = []
    for sparse in (False, True):
        gamma = (np.array(warm_impulse, dtype=float) if start == "warm"
                 else np.zeros(qp.n_rows)) / scale
        rows_work = [np.empty(qp.n_rows) for _ in range(6)]    # g, g_y, g_c, y, candidate, best
        x, x_c = np.empty(qp.n_vars), np.empty(qp.n_vars)
        iterations, residual, _, converged = kernels.apgd(
            *ops, qp.q, lower, cone_mu, mu, scale, inverse, omega, 1.0, gamma, 1.0,
            tolerance * v_ref, 20000, sparse, x, x_c, *rows_work, np.empty((1, qp.n_vars)))
        assert converged and residual <= tolerance * v_ref
        impulse = gamma * scale
        assert contact_residuals(qp, x, impulse)["natural_map"] <= tolerance * v_ref * (1 + 1e-9)
        runs.append(iterations)
    every, sparse = runs
    assert (every > 8) == long
    assert every <= sparse <= every + 3
    if not long:
        assert sparse == every


def _split_natural_map(qp, x, impulse):
    """Each contact's natural-map residual (eq. 18's cone, numpy, apart from the solvers):
    (normal part, friction part) of (gamma - P_K(gamma - omega g)) / omega, g = A x - l."""
    from granular.qp.dual_solver import residual_scale_omega
    omega = residual_scale_omega(qp, np.empty(qp.n_rows))
    gamma = impulse.reshape(-1, 3)
    z = gamma - omega * (qp.matrix() @ x - qp.lower).reshape(-1, 3)
    mu = qp.mu[: gamma.shape[0]]
    n, t = z[:, 0], np.linalg.norm(z[:, 1:], axis=1)
    inside = t <= mu * n
    p_n = np.where(inside, n, np.maximum((n + mu * t) / (1 + mu * mu), 0.0))
    p_t = z[:, 1:] * np.where(inside, 1.0, mu * p_n / np.maximum(t, 1e-300))[:, None]
    return (np.abs(gamma[:, 0] - p_n) / omega,
            np.linalg.norm(gamma[:, 1:] - p_t, axis=1) / omega)


def test_friction_tolerance_holds_the_friction_rows_to_their_own_tolerance():
    """friction_tolerance (3D exact cone): the answer's normal rows meet `tolerance` and its
    friction rows friction_tolerance, by the residual measured apart from the solver, in
    fewer iterations than the plain measure takes for both at `tolerance` (the friction
    rows converge last); friction_tolerance = tolerance is the plain measure, to the bit."""
    from granular.qp.dual_solver import reference_velocity
    qp, warm_x, warm_impulse, _ = captured_qp(3, cone="exact", n=200, steps=6)
    tolerance = 1e-4
    plain = DualSolver(tolerance=tolerance).solve(qp, warm_x, warm_impulse)
    same = DualSolver(tolerance=tolerance, friction_tolerance=tolerance).solve(
        qp, warm_x, warm_impulse)
    assert np.array_equal(same.impulse, plain.impulse) and same.iterations == plain.iterations
    loose = DualSolver(tolerance=tolerance, friction_tolerance=10 * tolerance).solve(
        qp, warm_x, warm_impulse)
    assert plain.solved and loose.solved and loose.iterations < plain.iterations
    v_ref = reference_velocity(qp)
    normal, friction = _split_natural_map(qp, loose.x, loose.impulse)
    measure = np.sqrt(normal**2 + (friction / 10) ** 2).max()
    assert measure <= tolerance * v_ref * (1 + 1e-9)
    assert loose.residual == pytest.approx(measure / v_ref, rel=1e-6)
    # the friction rows are where it stopped early: the plain measure is past the tolerance
    assert np.sqrt(normal**2 + friction**2).max() > tolerance * v_ref
    with pytest.raises(ValueError, match="friction_tolerance must be a positive number"):
        DualSolver(friction_tolerance=0.0)


def _friction_config(name, cone="exact", dim=3, **solver):
    from granular.config import load_config
    return load_config({
        "dim": dim,
        "bodies": [{"kind": "lattice", "count": 8, "radius": 0.05}],
        "container": {"kind": "box", "lower": [0] * dim, "upper": [1] * dim},
        "run": {"step_size": 0.01, "duration": 0.02, "cone": cone,
                "solver": {"name": name, **solver}},
    })


def test_config_friction_tolerance_reaches_the_solver_and_auto_takes_3x_on_3d_cones():
    """run.solver.friction_tolerance: auto on the 3D exact cone holds the friction rows to
    3x its tolerance (knee or given) unless the key says otherwise; the dual solver by name,
    and auto elsewhere, to the tolerance itself; a bad value names the key."""
    from granular.config import ConfigError
    from granular.driver import make_simulation
    from granular.qp import auto
    from granular.scene.from_config import build_scene

    def settings(config):
        model, state = build_scene(config).build()
        return make_simulation(config, model, state).solver.settings

    knee = settings(_friction_config("auto"))
    assert knee.tolerance == pytest.approx(auto.TOLERANCE_3D / 3)     # h = 10 ms
    assert knee.friction_tolerance == pytest.approx(3 * knee.tolerance)
    given = settings(_friction_config("auto", tolerance=1e-4))
    assert given.friction_tolerance == pytest.approx(3e-4)
    assert settings(_friction_config("auto", friction_tolerance=2e-2)).friction_tolerance == 2e-2
    assert settings(_friction_config("dual", tolerance=1e-4)).friction_tolerance is None
    assert settings(_friction_config("auto", cone="polyhedral")).friction_tolerance is None
    assert settings(_friction_config("auto", dim=2)).friction_tolerance is None
    with pytest.raises(ConfigError, match=r"^run\.solver\.friction_tolerance: got 0"):
        _friction_config("auto", friction_tolerance=0)


def test_a_failed_step_sets_the_lipschitz_estimate_from_the_curvature_it_measured():
    """After a failed upper-model test APGD takes twice the curvature the step measured
    along d (r = d.(g_c - g_y) / |d|^2 > L), never less than twice L, at most 16 L, and a
    curvature that is not a number doubles L."""
    from granular.qp._dual_kernels import grown_lipschitz, upper_model_holds
    L = 3.0
    for r in (3.3, 4.5, 11.0):       # r / L from 1.1 (just failed) to 3.7
        curvature, quadratic = r * 0.02, 0.02
        assert not upper_model_holds(curvature, quadratic, L)
        grown = grown_lipschitz(curvature, quadratic, L)
        assert grown == pytest.approx(max(2.0 * r, 2.0 * L), rel=1e-14)
        assert upper_model_holds(curvature, quadratic, grown)
    assert grown_lipschitz(1e6, 1.0, L) == 16.0 * L
    assert grown_lipschitz(np.nan, 1.0, L) == 2.0 * L
    assert grown_lipschitz(np.inf, 1.0, L) == 16.0 * L


def test_the_three_row_cone_projection_gives_the_block_projections_values():
    """project() takes blocks that all have three rows in a loop of its own: the values of
    the per-block projection (_project_block) for points inside, on and below the cone,
    frictionless contacts among them, and the general loop where a block has other rows."""
    from granular.qp._dual_kernels import _project_block, project
    rng = np.random.default_rng(7)
    contacts = 600
    z = rng.normal(size=3 * contacts) * np.tile([1.0, 0.4, 0.4], contacts)
    z[0::3] += 0.5          # normal rows mostly positive: many points inside, many not
    z[0:3] = [1.0, 0.3, 0.4]                     # inside (|t| = 0.5 = mu n)
    z[3:6] = [-1.0, 0.3, 0.4]                    # below
    z[6:9] = [0.0, 0.0, 0.0]
    z[9:12] = [-0.0, 0.0, -0.0]
    mu = np.where(rng.random(contacts) < 0.2, 0.0, rng.uniform(0.1, 1.0, contacts))
    mu[0] = 0.5
    z[12:15] = [-1.0, 0.0, 0.0]                  # frictionless, pulling, no tangent
    mu[4] = 0.0
    row_start = np.arange(0, 3 * contacts + 1, 3)
    fast = np.empty_like(z)
    project(z, fast, row_start, mu, True)
    expected = np.empty_like(z)
    for c in range(contacts):
        _project_block.py_func(z, expected, 3 * c, 3, mu[c])
    assert np.array_equal(fast.view(np.int64), expected.view(np.int64))
    assert np.array_equal(fast[0:3], z[0:3]) and np.array_equal(fast[3:6], np.zeros(3))
    kinds = [np.all(fast[3 * c:3 * c + 3] == z[3 * c:3 * c + 3]) for c in range(contacts)]
    assert 50 < sum(kinds) < contacts - 50          # some inside, some projected
    mixed = np.concatenate([[0, 1], row_start[1:] + 1])      # one one-row block first
    z_mixed = np.concatenate([[-0.5], z])
    out = np.empty_like(z_mixed)
    project(z_mixed, out, mixed, np.concatenate([[0.0], mu]), True)
    assert out[0] == 0.0 and np.array_equal(out[1:], expected)
