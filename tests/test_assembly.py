"""QP assembly against a dense reference, and optimality of the OSQP solution."""
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import minimize

import granular
from granular.qp import dense_reference, kkt_residual


def touching_scene(dim, rng, friction=0.4, moving=True):
    scene = granular.Scene(dim=dim)
    scene.add_material("default", friction=friction)
    scene.add_material("rubber", friction=0.9)
    n_side = 3
    spacing = 0.2
    positions = granular.lattice_pack([n_side] * dim, spacing, origin=np.full(dim, 0.11))
    positions += rng.normal(scale=0.005, size=positions.shape)
    radii = rng.uniform(0.095, 0.105, positions.shape[0])
    velocities = rng.normal(size=positions.shape)
    scene.add_bodies(positions[::2], radii[::2], velocities[::2])
    scene.add_bodies(positions[1::2], radii[1::2], velocities[1::2], material="rubber")
    upper = np.full(dim, 0.11 + spacing * (n_side - 1) + 0.11)
    amplitude = np.zeros(dim)
    amplitude[-1] = 0.01 if moving else 0.0
    scene.add_box(np.zeros(dim), upper, amplitude=amplitude, frequency=5.0 if moving else 0.0)
    return scene.build()


def assembled(model, state, h=1e-3, cone_facets=8, eps=0.05):
    sim = granular.Simulation(model, state, step_size=h, epsilon=eps, cone_facets=cone_facets)
    wall_point, wall_velocity = sim._wall_motion(0.0)
    start, partners = sim.cell_list.update(state.position, eps)
    contacts = sim.contact_finder.find(model, state.position, eps, start, partners, wall_point,
                                        np.zeros(model.walls.count))
    v = state.generalized_velocity()
    force = np.zeros_like(v)
    sim.effects["gravity"].body_forces(None, force)
    momentum = sim.mass_diagonal * v + h * force
    qp = sim.assembler.assemble(contacts, h, momentum, wall_velocity, False)
    return sim, contacts, qp, momentum, wall_velocity


@pytest.mark.parametrize("dim", [2, 3])
def test_assembly_matches_dense_reference(dim, rng):
    model, state = touching_scene(dim, rng)
    h, facets = 1e-3, 6
    sim, contacts, qp, momentum, wall_velocity = assembled(model, state, h, facets)
    assert contacts.count > 10 and np.any(contacts.wall >= 0) and np.any(contacts.body_b >= 0)
    M, k, G, lower = dense_reference(model, contacts, h, momentum, wall_velocity, facets)
    sqrt_m = np.sqrt(np.diag(M))
    # the assembled A is G in mass-scaled variables: A = G M^(-1/2)
    np.testing.assert_allclose(qp.matrix().toarray() * sqrt_m[None, :], G, atol=1e-12)
    np.testing.assert_allclose(qp.lower, lower, atol=1e-12)
    np.testing.assert_allclose(qp.q, k / sqrt_m, atol=1e-12)
    # rows: every contact has friction here, so m rows each (2 in 2D)
    assert qp.n_rows == contacts.count * (2 if dim == 2 else facets)


def test_frictionless_rows_have_no_angular_entries(rng):
    model, state = touching_scene(3, rng, friction=0.0, moving=False)
    model.friction[:] = 0.0
    sim, contacts, qp, *_ = assembled(model, state)
    assert qp.n_rows == contacts.count
    columns = np.repeat(np.arange(qp.n_vars), np.diff(qp.col_ptr))
    assert np.all(columns % 6 < 3), "a frictionless row touched an angular DOF"
    pairs = np.sum(contacts.body_b >= 0)
    assert qp.nnz == 3 * contacts.count + 3 * pairs


@pytest.mark.parametrize("dim", [2, 3])
def test_osqp_solution_is_kkt_optimal_and_matches_slsqp(dim, rng):
    model, state = touching_scene(dim, rng)
    sim, contacts, qp, momentum, wall_velocity = assembled(model, state, h=1e-2, cone_facets=4)
    solver = granular.OSQPSolver(granular.OSQPSettings(tolerance=1e-9))
    result = solver.solve(qp, np.zeros(qp.n_vars), np.zeros(qp.n_rows))
    assert result.solved
    residual = kkt_residual(qp, result.x, result.impulse)
    scale = 1.0 + np.abs(qp.q).max()
    for name, value in residual.items():
        assert value < 1e-6 * scale, (name, value)
    # an independent solver on the dual (bound-constrained, L-BFGS-B) reaches the same
    # objective and velocity (the multipliers themselves need not be unique)
    A = qp.matrix().toarray()

    def dual(beta):
        x = A.T @ beta - qp.q
        return 0.5 * x @ x - qp.lower @ beta, A @ x - qp.lower

    reference = minimize(dual, np.zeros(qp.n_rows), jac=True, method="L-BFGS-B",
                         bounds=[(0, None)] * qp.n_rows,
                         options=dict(ftol=1e-15, gtol=1e-11, maxiter=20000))
    x_reference = A.T @ reference.x - qp.q
    primal = 0.5 * result.x @ result.x + qp.q @ result.x
    assert primal == pytest.approx(-reference.fun, rel=1e-6)
    np.testing.assert_allclose(result.x, x_reference, atol=1e-4 * scale)


def test_solver_object_reused_while_contact_set_is_unchanged():
    """A resting lattice keeps its contact set: one OSQP setup, then value updates only, and
    warm starts cut the iteration count."""
    scene = granular.settled_pile(dim=2, n=36, radius=0.05, polydispersity=0.0)
    model, state = scene.build()
    sim = granular.Simulation(model, state, step_size=1e-3)
    sim.run(30)
    setups = [s.solver_setup for s in sim.history]
    assert setups[0] and not any(setups[5:])
    assert sim.solver.setups == sum(setups)
    first, later = sim.history[0].iterations, np.mean([s.iterations for s in sim.history[10:]])
    assert later <= first


def test_a_scene_compiles_only_its_own_row_family():
    """A first run compiles the kernels its scene calls (numba compiles on the first call):
    a 2D pile on the polyhedral cone compiles the polyhedral writer, never the exact cone's or
    the rolling one's. In a fresh process, since this one may have run the others."""
    code = ("from granular.scene import settled_pile\n"
            "from granular.integrate import Simulation\n"
            "from granular.qp import _kernels\n"
            "model, state = settled_pile(2, 20).build()\n"
            "Simulation(model, state, step_size=1e-3).run(2)\n"
            "print(*(len(w.signatures) for w in (_kernels._write_polyhedral, "
            "_kernels._write_exact, _kernels._write_rolling)))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.split() == ["1", "0", "0"]


def test_the_sphere_forms_bounds_are_the_matrix_writers(rng):
    """The 3D exact cone's bounds come with the sphere form (_kernels.sphere_form, one pass
    over the contacts' tangent bases): those the CSC writer makes, bit for bit, with the
    walls moving every way and the recovery of penetrating contacts capped or not."""
    from granular.qp import QPAssembler
    model, state = touching_scene(3, rng)
    _, contacts, _, momentum, wall_velocity = assembled(model, state)
    moving = rng.normal(0.0, 0.3, wall_velocity.shape)
    assert np.any(contacts.wall >= 0) and np.any(contacts.body_b >= 0)
    for cap in (None, 1.0):
        assembler = QPAssembler(model, 3, "exact", max_recovery_speed=cap)
        qp = assembler.assemble(contacts, 1e-3, momentum, moving, False)
        assert qp.spheres is not None
        bounds = qp.lower.copy()
        qp.values                # the CSC writer runs, its bounds into the spare buffer
        np.testing.assert_array_equal(assembler._spare_lower[: qp.n_rows], bounds)
        assert cap is None or np.any(bounds[qp.row_start[:-1]] == cap)


def test_exact_cone_in_3d_writes_the_matrix_only_when_it_is_read(rng):
    """AssembledQP: the 3D exact cone's QP carries the sphere form, and its CSC is written on
    first read: a stepper on the dual solver writes none, and a late read gives the matrix a
    fresh assembler writes, through layouts the unread steps skipped (the row indices are
    written anew), leaves the bounds an effect changed, and refuses once the assembler's next
    step has rewritten its buffers. A pickle holds the values."""
    import pickle
    from dataclasses import fields
    from granular.contact import ContactSet
    from granular.qp import DualSolver, QPAssembler
    model, state = touching_scene(3, rng)
    stepper = granular.Simulation(model, state.copy(), step_size=1e-3, epsilon=0.05,
                                  cone="exact", solver=DualSolver(tolerance=1e-6))
    stepper.run(3)
    assert stepper.assembler.matrix_writes == 0 and stepper.history[-1].contacts > 10
    sim, contacts, _, momentum, wall_velocity = assembled(model, state)
    fewer = ContactSet(*(getattr(contacts, f.name)[::2] for f in fields(ContactSet)
                         if f.name not in ("wall_material", "wall_angular_velocity")))

    def assemble(assembler, contact_set, same_pattern):
        return assembler.assemble(contact_set, 1e-3, momentum, wall_velocity, same_pattern)

    def reference(contact_set):
        return assemble(QPAssembler(model, 3, "exact"), contact_set, False).matrix().toarray()

    assembler = QPAssembler(model, 3, "exact")
    first = assemble(assembler, contacts, False)
    assemble(assembler, fewer, False)
    late = assemble(assembler, fewer, True)
    assert late.spheres is not None and assembler.matrix_writes == 0
    with pytest.raises(RuntimeError, match="read it within its step"):
        first.values
    late.lower[0] += 1.0                      # a bounds hook (effects) changes a bound
    changed = late.lower.copy()
    np.testing.assert_array_equal(late.matrix().toarray(), reference(fewer))
    np.testing.assert_array_equal(late.lower, changed)
    assert assembler.matrix_writes == 1
    kept = pickle.loads(pickle.dumps(assemble(assembler, contacts, False)))
    assemble(assembler, fewer, False)
    np.testing.assert_array_equal(kept.matrix().toarray(), reference(contacts))
