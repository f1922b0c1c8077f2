"""Issue 12: impacts against rigid-body theory -- restitution that keeps every step feasible
(a dense bed), at every arrival phase with friction, and Coulomb's law (friction_model
coulomb) against the relaxed cone (ccp) in oblique impacts."""

import numpy as np
import pytest

from granular.integrate import Simulation
from granular.qp import SOLVERS, DualSolver, solver_by_name
from granular.scene import Scene

R = 0.05


def oblique_impact(dim, e, mu, tangential, normal=1.0, gap=0.0, friction_model="ccp",
                   solver=None, cone="exact", h=1e-3, steps=None):
    """A disk (2D) or sphere (3D) without gravity or spin, moving at `tangential` along the
    floor and `normal` towards it, its gap `gap` at the start; returns (normal, tangential,
    spin) velocities after the impact, spin as R w with the sign that turns it into rolling
    (slip = v_t - R w)."""
    scene = Scene(dim=dim, gravity=np.zeros(dim))
    scene.add_material("default", friction=mu, restitution=e)
    up = np.zeros(dim)
    up[-1] = 1.0
    scene.add_plane(np.zeros(dim), up)
    position = up * (R + gap)
    velocity = -normal * up
    velocity[0] = tangential
    scene.add_body(position, R, velocity=velocity)
    model, state = scene.build()
    sim = Simulation(model, state, h, solver=solver or DualSolver(tolerance=1e-10),
                     cone=cone, friction_model=friction_model)
    sim.run(steps or int(gap / (normal * h)) + 6)
    spin = -state.angular_velocity[0, 0] if dim == 2 else state.angular_velocity[0, 1]
    return state.velocity[0, -1], state.velocity[0, 0], R * spin, sim


def shape(dim):
    """I / (m R^2): the slip's inverse mass is (1 + 1/shape) / m."""
    return 0.5 if dim == 2 else 0.4


def coulomb_theory(dim, e, mu, tangential, normal=1.0):
    """Rigid-body impact of a disk/sphere on a floor with Newton/Poisson restitution (the
    same for this decoupled contact) and Coulomb friction: (normal, tangential, R w) after."""
    k = shape(dim)
    stop = tangential / (1 + 1 / k)            # the tangential impulse per mass that sticks
    friction = min(stop, mu * (1 + e) * normal)
    return e * normal, tangential - friction, friction / k


def slide_threshold(dim, mu, e):
    """tan(theta) of the approach above which the contact slides through the whole impact:
    (1 + 1/k) mu (1 + e), 3.5 mu (1 + e) for a sphere."""
    return (1 + 1 / shape(dim)) * mu * (1 + e)


# ---- 2. the arrival phase -------------------------------------------------------------------
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("mu", [0.0, 0.3])
def test_rebound_is_e_at_every_arrival_phase(dim, mu):
    """40 starting gaps spread over one step of travel (and the friction window h mu |v_t|
    beyond it): the normal rebound is e times the approach within 1% at each, sticking
    impacts keep rolling without slip. Before issue 12, friction acted a step before the
    restitution bound: 7 of 40 rebound low."""
    e, h, a = 0.5, 1e-3, 1.0
    tangential = 0.5 * slide_threshold(dim, 0.3, e) * a / (1 + e)   # sticks in the compression
    rebounds, slips = [], []
    for phase in np.linspace(0.0, 1.0, 40, endpoint=False):
        gap = (1.0 + phase) * h * (a + mu * tangential) + 2 * h * a
        vn, vt, spin, _ = oblique_impact(dim, e, mu, tangential, a, gap, h=h)
        rebounds.append(vn / a)
        slips.append(vt - spin)
    assert np.array(rebounds) == pytest.approx(e, rel=0.01)
    if mu > 0:
        assert np.abs(slips) == pytest.approx(0.0, abs=1e-6 * a)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("friction_model,fraction", [("coulomb", 0.9), ("coulomb", 2.0)])
def test_coulomb_impact_is_independent_of_the_arrival_phase(dim, friction_model, fraction):
    """Under Coulomb's law the phase scan holds in every regime: sticking through the whole
    impact though sliding in its compression (0.9 of the slide threshold) and sliding
    throughout (twice the threshold), where the relaxed cone's lift made 24 of 40 arrivals
    never bounce before issue 12."""
    e, mu, h, a = 0.5, 0.3, 1e-3, 1.0
    tangential = fraction * slide_threshold(dim, mu, e) * a
    theory = coulomb_theory(dim, e, mu, tangential, a)
    for phase in np.linspace(0.0, 1.0, 40, endpoint=False):
        after = oblique_impact(dim, e, mu, tangential, a, (2.0 + phase) * h * a, h=h,
                               friction_model=friction_model)[:3]
        assert after == pytest.approx(theory, rel=0.01)


# ---- 3. Coulomb's law against the relaxed cone ------------------------------------------------
def project_on_cone(y, inverse_mass, mu):
    """The nearest point of {y_n >= mu |y_t|} to y = (y_n, y_t) in the metric W^-1 (W =
    diag(inverse_mass)): y itself, the apex, or the best point on one of the two boundary
    rays (a 2D cone is the hull of its rays)."""
    y = np.asarray(y, float)
    if y[0] >= mu * abs(y[1]):
        return y
    metric = 1.0 / np.asarray(inverse_mass)
    best, best_cost = np.zeros(2), float(y @ (metric * y))
    for side in (1.0, -1.0):
        d = np.array([mu, side])
        t = max(0.0, float(d @ (metric * y)) / float(d @ (metric * d)))
        cost = float((y - t * d) @ (metric * (y - t * d)))
        if cost < best_cost:
            best, best_cost = t * d, cost
    return best


def ccp_map(dim, e, mu, tangential, normal=1.0):
    """The three stages of effects/restitution.py for one contact of the relaxed cone, in
    contact space (normal, slip), W = diag(1, 1 + 1/k) / m (m = 1): compression = the cone
    projection of the approach; expansion = e a / (a + lift) of its impulse, friction scaled
    by the alpha that keeps the slip from reversing; correction = the projection again."""
    w = np.array([1.0, 1.0 + 1.0 / shape(dim)])
    free = np.array([-normal, tangential])
    after = project_on_cone(free, w, mu)
    impulse = (after - free) / w
    share = e * normal / (normal + after[0])
    full = after + share * w * impulse
    alpha = 1.0
    if full[1] != after[1]:
        alpha = min(1.0, max(0.0, after[1] / (after[1] - full[1])))
    expanded = after + share * w * impulse * np.array([1.0, alpha])
    final = project_on_cone(expanded, w, mu)
    # back to the body: the slip changes by (1 + 1/k) times the tangential impulse, the
    # body's velocity by the impulse itself, R w by 1/k of it
    tangential_impulse = (final[1] - tangential) / w[1]
    return final[0], tangential + tangential_impulse, -tangential_impulse / shape(dim)


CASES = [(dim, fraction) for dim in (2, 3) for fraction in (0.5, 1.0, 2.0, 4.0)]


@pytest.mark.parametrize("dim,fraction", CASES)
def test_oblique_impact_matches_rigid_body_coulomb_under_coulomb(dim, fraction):
    """Rebound e a, tangential change min(stick, mu (1 + e) a), spin to match, within 1%,
    on both sides of the slide threshold tan(theta) = 3.5 mu (1 + e) (sphere; 3 mu (1 + e)
    for a disk) -- where the relaxed cone rebounds 72% high at twice the threshold."""
    e, mu = 0.5, 0.3
    tangential = fraction * slide_threshold(dim, mu, e)
    after = oblique_impact(dim, e, mu, tangential, friction_model="coulomb")[:3]
    assert after == pytest.approx(coulomb_theory(dim, e, mu, tangential), rel=0.01)


@pytest.mark.parametrize("dim,fraction", CASES)
def test_oblique_impact_follows_the_relaxed_map_under_ccp(dim, fraction):
    e, mu = 0.5, 0.3
    tangential = fraction * slide_threshold(dim, mu, e)
    after = oblique_impact(dim, e, mu, tangential, friction_model="ccp")[:3]
    assert after == pytest.approx(ccp_map(dim, e, mu, tangential), rel=1e-6, abs=1e-8)
    if fraction > 1.0:      # the relaxation's excess over Coulomb's rebound
        assert after[0] > 1.2 * e


def every_solver_and_cone():
    """(solver name, cone) for every solver of the registry and each cone it solves."""
    return [(name, cone) for name in SOLVERS for cone in ("polyhedral", "exact")
            if cone in solver_by_name(name).cones]


@pytest.mark.parametrize("name,cone", every_solver_and_cone())
@pytest.mark.parametrize("dim", [2, 3])
def test_coulomb_fixed_point_works_with_every_solver_and_cone(name, cone, dim):
    e, mu = 0.5, 0.3
    tangential = 2.0 * slide_threshold(dim, mu, e)
    after = oblique_impact(dim, e, mu, tangential, friction_model="coulomb",
                           solver=solver_by_name(name), cone=cone)[:3]
    assert after == pytest.approx(coulomb_theory(dim, e, mu, tangential), rel=0.01)


def test_an_inelastic_sliding_impact_stays_on_the_floor_under_coulomb():
    """e = 0: Coulomb's sphere stops its approach and slides on; the relaxed cone sends it
    off at mu |s| (0.24 m/s here before issue 12)."""
    mu, tangential = 0.3, 2.0 * slide_threshold(3, 0.3, 0.0)
    for model in ("coulomb", "ccp"):
        vn, vt, spin, sim = oblique_impact(3, 0.0, mu, tangential, friction_model=model,
                                           steps=20)
        height = sim.state.position[0, 2] - R
        if model == "coulomb":
            # within the fixed point's tolerance (1e-4 of the speeds), 1/1000 of the ccp lift
            assert abs(vn) < 1e-3 * mu * tangential and abs(height) < 1e-5
            assert vt == pytest.approx(tangential - mu, rel=1e-3)
        else:
            assert vn > 0.1 and height > 1e-3


def sliding_sphere(friction_model, steps=100, h=1e-3):
    """A sphere sliding on a floor under gravity at 3 m/s without spin (mu 0.2): it slides
    for 2 v / (7 mu g) = 0.44 s before it rolls."""
    scene = Scene(dim=3)
    scene.add_material("default", friction=0.2)
    scene.add_plane(np.zeros(3), [0.0, 0.0, 1.0])
    scene.add_body([0.0, 0.0, R], R, velocity=[3.0, 0.0, 0.0])
    model, state = scene.build()
    sim = Simulation(model, state, h, friction_model=friction_model)
    heights = []
    for _ in range(steps):
        sim.step()
        heights.append(state.position[0, 2] - R)
    return np.array(heights), state, sim


def test_the_sliding_lift_vanishes_under_coulomb():
    """The relaxed cone lifts a sliding contact by h mu |v_t| each step (sec. 5.1): the
    sphere hops along the floor; Coulomb's law keeps it on it, and both decelerate at mu g."""
    lifted, ccp_state, _ = sliding_sphere("ccp")
    flat, state, sim = sliding_sphere("coulomb")
    assert lifted.max() > 0.5 * 1e-3 * 0.2 * 2.0 * 1e-3      # h (h mu |v_t|) at least once
    assert np.abs(flat).max() < 1e-7
    assert state.velocity[0, 0] == pytest.approx(3.0 - 0.2 * 9.81 * state.time, rel=1e-6)
    assert "coulomb" in sim.history[-1].status


def test_where_the_fixed_point_stops_short_the_step_keeps_the_ccp_solution():
    from granular.effects.coulomb import CoulombFixedPoint
    e, mu = 0.5, 0.3
    tangential = 2.0 * slide_threshold(3, mu, e)
    capped = CoulombFixedPoint(DualSolver(tolerance=1e-10), max_iterations=0)
    kept = oblique_impact(3, e, mu, tangential, solver=capped)
    relaxed = oblique_impact(3, e, mu, tangential)
    assert kept[:3] == pytest.approx(relaxed[:3], rel=1e-9)
    statuses = [s.status for s in kept[3].history]
    assert any("not converged" in s and "CCP solution kept" in s for s in statuses)
    assert capped.unconverged > 0 and all(s.solved for s in kept[3].history)


# ---- 1. restitution never makes a step infeasible ---------------------------------------------
def wedged_pair(solver, cone, e=0.5):
    """Two disks in a channel, no gravity: disk 1 arrives at the left wall at a = 1 m/s
    (gap h a / 2) while disk 2 sits between it and the right wall with gaps delta << h e a.
    A bound "leave the wall at e a" cannot hold (disk 2 has nowhere to go): the Newton form
    made this QP infeasible; the Poisson stages solve it."""
    h, a, delta, r = 1e-3, 1.0, 1e-5, 0.01
    scene = Scene(dim=2, gravity=[0.0, 0.0])
    scene.add_material("default", friction=0.3, restitution=e)
    arrival = 0.5 * h * a
    width = 4 * r + arrival + 2 * delta
    scene.add_box([0.0, -1.0], [width, 1.0])
    scene.add_bodies(np.array([[r + arrival, 0.0], [3 * r + arrival + delta, 0.0]]), r,
                     velocities=[[-a, 0.0], [0.0, 0.0]])
    model, state = scene.build()
    sim = Simulation(model, state, h, solver=solver, cone=cone, epsilon=0.2 * r,
                     on_unsolved="raise", domain=([0.0, -1.0], [width, 1.0]))
    return sim


@pytest.mark.parametrize("name,cone", every_solver_and_cone())
def test_an_impact_with_nowhere_to_rebound_is_solved(name, cone):
    sim = wedged_pair(solver_by_name(name), cone)
    energy = start = sim.kinetic_energy()
    for _ in range(3):      # the impact, and the pair at rest in the channel
        stats = sim.step()
        assert stats.solved, stats.status
        # never more energy, but for the solver's noise at rest
        assert sim.kinetic_energy() <= energy * (1 + 1e-9) + 1e-9 * start
        energy = sim.kinetic_energy()
    assert sim.effects["restitution"].corrections > 0
    # the pair fills the channel, overlapping by less than a twentieth of the gaps delta
    # (the solvers' tolerances: Gauss-Seidel's default is 1e-2 of the speeds)
    assert sim.contacts.gap.min() > -5e-7


def falling_lattice(side, layers, e=0.5, mu=0.5, r=0.002):
    """side x side x layers touching spheres (r = 2 mm, a few microns of lateral jitter)
    falling 2 cm into a closed box only 0.2 r wider than the lattice: the rows against the
    walls are wedged, so their impacts have little room to rebound."""
    scene = Scene(dim=3)
    scene.add_material("default", friction=mu, restitution=e)
    rng = np.random.default_rng(0)
    spacing = 2.0 * r
    grid = (np.arange(side) + 0.5) * spacing + 0.1 * r
    position = np.array([[x, y, 0.02 + k * spacing] for k in range(layers) for y in grid
                         for x in grid])
    position[:, :2] += rng.uniform(-0.005, 0.005, (len(position), 2)) * r
    scene.add_bodies(position, r)
    upper = np.array([side * spacing + 0.2 * r, side * spacing + 0.2 * r,
                      0.07 + layers * spacing])
    scene.add_box(np.zeros(3), upper)
    model, state = scene.build()
    return model, state, (np.zeros(3), upper)


@pytest.mark.slow
def test_a_dense_bed_with_restitution_settles_with_every_step_solved(full_size):
    """The issue's bed: e = 0.5, mu = 0.5, h = 1/300 s, exact cone, dual solver. With the
    Newton bounds the QP of step 18 was infeasible (Clarabel: PrimalInfeasible) and bodies
    left the box; every step must now be solved and the bed come to rest inside it. CI:
    6 x 6 x 6 spheres for 0.3 s; --full: 10 x 10 x 10 for 0.5 s."""
    side, layers, duration = (10, 10, 0.5) if full_size else (6, 6, 0.3)
    model, state, box = falling_lattice(side, layers)
    sim = Simulation(model, state, 1 / 300, solver=DualSolver(), cone="exact",
                     on_unsolved="raise", domain=box)
    impacts = 0
    start = sim.kinetic_energy() + sim.potential_energy()
    for _ in range(int(round(duration * 300))):
        stats = sim.step()
        assert stats.solved, stats.status
        impacts += sim.effects["restitution"].bounced
    assert impacts > 50
    # at rest: what moves is a tiny part of the energy the fall released
    fall = start - sim.potential_energy()
    assert sim.kinetic_energy() < 1e-4 * fall
    assert np.all((state.position > box[0]) & (state.position < box[1]))


def tapped_bed(spheres=300):
    """A bed of spheres r = 2-4 mm at mu = 1, e = 0.5 in a 5 cm box (configs' `lattice`),
    settled for 0.2 s, then tapped at Gamma = 3, 10 Hz: the floor starts at 0.47 m/s; h = 4 ms,
    exact cone, `auto` (the dual solver at 3e-3 x (1/300) / h)."""
    from granular.config import load_config
    from granular.scene.from_config import build_scene
    from granular.driver import make_simulation
    config = load_config(dict(
        dim=3, materials=[dict(name="default", friction=1.0, density=2500.0, restitution=0.5)],
        bodies=[dict(kind="lattice", count=spheres,
                     size=dict(distribution="uniform", min=0.002, max=0.004))],
        container=dict(kind="box", lower=[0, 0, 0], upper=[0.05, 0.05, 0.3], open_top=True),
        drive=dict(kind="tapping", direction="vertical", gamma=3.0, frequency=10.0, pause=0.1),
        settle=dict(duration=0.2), effects=dict(restitution=True),
        run=dict(step_size=0.004, duration=1.0, cone="exact", solver=dict(name="auto"))))
    model, state = build_scene(config).build()
    return make_simulation(config, model, state)


def test_a_tap_on_a_bed_is_corrected_to_the_steps_tolerance():
    """At the tap's start the expansion's kick gives the correction QP free contact
    velocities of tens of m/s; measured against them, its relative tolerance let the floor
    stay 15-35 mm/s inside the spheres (25-49 um of overlap within 10 steps, on a 2000-sphere
    bed 0.15 m/s and, the step after, an infeasible step that stopped the run). Solved to
    the compression QP's reference speed (ContactQP.reference_speed) the step holds its rows
    within a few times tolerance x the floor's speed V (1.8-3.1 tolerance x V over beds of
    260-340 spheres, the overlap 0.7-1.0 h x tolerance x V; before, 13-30 and 5-10)."""
    sim = tapped_bed()
    tolerance = sim.solver.settings.tolerance
    floor_speed = 3.0 * 9.81 / (2 * np.pi * 10.0)
    start = 50                                  # the first step of the tap (t = 0.2 s)
    sim.run(start)
    tap = [sim.step() for _ in range(10)]
    assert sim.effects["restitution"].corrections > 0
    assert all(s.solved for s in tap)
    assert tap[0].violation < 5 * tolerance * floor_speed
    assert min(s.min_gap for s in tap) > -3 * 0.004 * tolerance * floor_speed


def test_the_config_chooses_the_friction_model():
    from granular.config import ConfigError, load_config
    from granular.driver import make_simulation
    from granular.effects.coulomb import CoulombFixedPoint
    from granular.scene.from_config import build_scene
    raw = dict(dim=2, name="slide", materials=[dict(name="default", friction=0.3)],
               bodies=[dict(kind="single", position=[0.5, 0.05], radius=0.05)],
               container=dict(kind="floor", lower=[0.0, 0.0], upper=[1.0, 1.0]),
               run=dict(step_size=1e-3, duration=0.01, friction_model="coulomb"))
    config = load_config(raw)
    model, state = build_scene(config).build()
    sim = make_simulation(config, model, state)
    assert isinstance(sim.solver, CoulombFixedPoint) and sim.settings.friction_model == "coulomb"
    raw["run"]["friction_model"] = "coulom"
    with pytest.raises(ConfigError, match="run.friction_model.*'ccp', 'coulomb'"):
        load_config(raw)
    with pytest.raises(ValueError, match="friction_model"):
        Simulation(model, state, 1e-3, friction_model="newton")


# ---- 4. a bounce closes a contact the step's activation did not see -------------------------
def bounce_under_a_resting_disk(recheck, dim=2):
    """A disk (radius r) arriving at the floor at 1 m/s with e = 1, and a second one at rest
    5 mm above it (eps = r/4 = 2.5 mm, h = 10 ms): at the step's start the pair separates, so
    the activation (Phi - h max(0, closing) <= eps) leaves it out; the bounce sends the first
    disk up at 1 m/s, which closes the 5 mm within the step by 5 mm more."""
    r, h, gap = 0.01, 1e-2, 5e-3
    scene = Scene(dim=dim, gravity=np.zeros(dim))
    scene.add_material("default", friction=0.0, restitution=1.0)
    up = np.zeros(dim)
    up[-1] = 1.0
    scene.add_plane(np.zeros(dim), up)
    low = up * (r + 0.5e-3)      # touches within the step (1 m/s x 10 ms)
    scene.add_bodies(np.array([low, low + up * (2 * r + gap)]), r,
                     velocities=[-up, np.zeros(dim)])
    model, state = scene.build()
    sim = Simulation(model, state, h, solver=DualSolver(tolerance=1e-8), cone="exact",
                     recheck_contacts=recheck)
    sim.step()
    distance = np.linalg.norm(state.position[1] - state.position[0]) - 2 * r
    return distance, state, sim


@pytest.mark.parametrize("dim", [2, 3])
def test_a_bounce_into_a_pair_the_activation_left_out_is_solved_again(dim):
    unchecked, _, plain = bounce_under_a_resting_disk(False, dim)
    assert unchecked < -4e-3                      # the miss: 5 mm into the resting disk
    assert plain.rechecked_steps == 0
    distance, state, sim = bounce_under_a_resting_disk(True, dim)
    assert sim.rechecked_steps == 1 and sim.contacts.count == 2
    assert distance > -1e-6
    # the bounce (1 m/s up) closes the 5 mm gap within the step: the new contact's row
    # (-Phi/h = -0.5 m/s) lets the lower disk gain 0.5 m/s on the upper one and the rest is
    # shared (the correction stage: a projection in the kinetic metric), so the floor's impulse
    # of 2 m/s per unit mass leaves them at 0.75 and 0.25 m/s, the gap closed, energy lost
    up = state.velocity[:, -1]
    np.testing.assert_allclose(up, [0.75, 0.25], atol=1e-6)


@pytest.mark.parametrize("dim", [2, 3])
def test_a_push_through_a_resting_chain_is_solved_again_until_nothing_is_missed(dim):
    """A disk arriving at 2 m/s (plastic, e = 0) at a resting one 0.5 mm away, two more at
    rest 3 mm apart beyond it (eps = r/4 = 2.5 mm): the neighbor search proposes no pair of
    the resting disks (their reach is eps), the impact sends the first pair on at 1 m/s, and
    the second disk would end the 10 ms step 7 mm inside the third. The first recheck's new
    search finds that pair (the velocities change unalike: 2 h |dv_a - dv_b| > eps); its solve
    moves the third disk into the fourth, which only a second recheck sees. Each pair may close
    its gap within the step and no more (the rows -Phi/h): the four end the step with no
    overlap, momentum kept, no energy gained."""
    r, h = 0.01, 1e-2
    ends = {}
    for recheck in (False, True):
        scene = Scene(dim=dim, gravity=np.zeros(dim))
        scene.add_material("default", friction=0.3)
        up = np.zeros(dim)
        up[-1] = 1.0
        heights = np.cumsum([0.0, 2 * r + 0.5e-3, 2 * r + 3e-3, 2 * r + 3e-3])
        # listed top down: each pair a recheck adds sorts before the ones the solve had (the
        # set's arrays must hold while the next recheck's set is found)
        scene.add_bodies(heights[::-1, None] * up, r,
                         velocities=[0 * up, 0 * up, 0 * up, 2 * up])
        model, state = scene.build()
        sim = Simulation(model, state, h, solver=DualSolver(tolerance=1e-10), cone="exact",
                         recheck_contacts=recheck)
        start = sim.kinetic_energy()
        sim.step()
        gaps = np.linalg.norm(np.diff(state.position, axis=0), axis=1)[::-1] - 2 * r
        ends[recheck] = gaps, state.velocity[:, -1].copy(), sim, start
    gaps, _, sim, _ = ends[False]
    assert gaps[1] < -4e-3 and sim.rechecks == 0
    gaps, up, sim, start = ends[True]
    assert sim.rechecked_steps == 1 and sim.rechecks == 2 and sim.contacts.count == 3
    assert sim.history[0].rechecks == 2
    assert gaps.min() > -1e-7
    assert up.sum() == pytest.approx(2.0, rel=1e-6)
    assert sim.kinetic_energy() <= start


def test_a_recheck_that_runs_out_of_solves_says_so_in_the_status(monkeypatch):
    """The chain above needs two rechecks; allowed one, the step keeps its last solve (the
    third disk ends inside the fourth) and its status says the recheck stopped."""
    from granular.integrate import stepper
    monkeypatch.setattr(stepper, "MAX_RECHECKS", 1)
    r, h = 0.01, 1e-2
    scene = Scene(dim=2, gravity=np.zeros(2))
    scene.add_material("default", friction=0.3)
    heights = np.cumsum([0.0, 2 * r + 0.5e-3, 2 * r + 3e-3, 2 * r + 3e-3])
    scene.add_bodies(np.column_stack([np.zeros(4), heights]), r,
                     velocities=[[0.0, 2.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    model, state = scene.build()
    sim = Simulation(model, state, h, solver=DualSolver(tolerance=1e-10), cone="exact")
    stats = sim.step()
    assert stats.solved and stats.rechecks == 1
    assert stats.status.endswith("contact recheck stopped after 1 solves")
    gaps = np.linalg.norm(np.diff(state.position, axis=0), axis=1) - 2 * r
    assert gaps[2] < -1e-4


def recheck_answers(sim, after, contacts):
    """(whether the searched pairs cover the solved velocity `after`, the recheck's answer
    on them, its answer on a new search with that velocity's margins)."""
    from granular.contact import left_out_overlap
    from granular.integrate import _kernels
    from granular.neighbor import CellList
    model, state = sim.model, sim.state
    margin = np.empty(model.body_count)
    _kernels.travel(state.velocity, after, sim.step_size, sim._gravity_magnitude, margin)
    searched = CellList(model.radius, model.dim).update(state.position, sim.epsilon, margin)
    wall_point, wall_velocity = sim._wall_motion(state.time)
    own, new = (left_out_overlap(model, state.position, after, *pairs, wall_point,
                                 wall_velocity, contacts.key, sim.step_size,
                                 -1e-3 * sim.epsilon)
                for pairs in (sim._pairs, searched))
    return sim._pairs_cover(after), own, new


def test_a_recheck_keeps_the_searched_pairs_only_where_they_hold_every_overlap():
    """Simulation._pairs_cover lets the recheck ask the step's own candidate pairs instead of
    searching again. On a pile with random velocities, reversed by the solve k times as fast
    (a bounce: pairs the start left out as separating close), wherever it says they cover,
    they answer as a new search with the solved velocity's margins does, yes and no both
    occurring. A sphere shot at one beyond the search's reach is where they do not."""
    from granular.scene import settled_pile
    model, state = settled_pile(3, 120, seed=2).build()
    sim = Simulation(model, state, 1e-2, solver=DualSolver(), cone="exact")
    rng = np.random.default_rng(5)
    covered_answers = set()
    for trial in range(300):
        state.velocity[:] = rng.normal(0.0, 0.15, state.velocity.shape)
        _, contacts = sim._find_contacts(sim.contact_finder)
        k = 0.5 + 0.15 * (trial % 30)
        after = -k * state.velocity + rng.normal(0.0, 0.005, state.velocity.shape)
        covered, own, new = recheck_answers(sim, after, contacts)
        if covered:
            assert own == new, trial
            covered_answers.add(own)
    assert covered_answers == {False, True}
    # 10 mm apart (eps = 2.5 mm), at rest: not a candidate pair; shot at 1.5 m/s: 5 mm in
    scene = Scene(dim=3, gravity=np.zeros(3))
    scene.add_material("default", friction=0.5)
    scene.add_bodies(np.array([[0.0, 0, 0], [0.03, 0, 0], [1.0, 0, 0]]), 0.01)
    model, state = scene.build()
    sim = Simulation(model, state, 1e-2, solver=DualSolver(), cone="exact")
    _, contacts = sim._find_contacts(sim.contact_finder)
    assert contacts.count == 0 and sim._pairs[1].size == 0
    after = np.array([[1.5, 0, 0], [0.0, 0, 0], [0.0, 0, 0]])
    assert recheck_answers(sim, after, contacts) == (False, False, True)
