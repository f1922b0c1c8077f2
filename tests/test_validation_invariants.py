"""Physics invariants of the QP time-stepping of Anitescu (2005), eq. (14)-(17).

Each test states a property that follows from the scheme's mathematics (or from mechanics) and
would fail if the implementation got the physics wrong:

1. Energy. With every eps-active gap Phi >= 0 (and static walls) all lower bounds -Phi/h of
   eq. (16) are <= 0, so v = 0 is feasible. The new velocity u is the M-norm projection of the
   free velocity v_free = v + h M^-1 f onto a convex set K containing 0, so the variational
   inequality (v_free - u)^T M (0 - u) <= 0 gives |u|_M^2 <= u^T M v_free. With
   E = 1/2 v^T M v - sum m g.x evaluated at (q_{l+1}, v_{l+1}) this becomes, exactly,
       E_{l+1} - E_l <= -1/2 |v_{l+1} - v_l|_M^2 <= 0,
   with or without gravity (in free flight it is an equality: dE = -1/2 m h^2 |g|^2).
   Where a gap is negative its bound -Phi/h > 0 can add at most sum beta |Phi| / h.
2. Non-penetration (Theorem 1: I(q) <= C h^2). For disks/spheres the gap |x_a - x_b| - R_a - R_b
   is convex in the positions and a plane's gap is linear, so the linearization used in eq. (16)
   is a lower bound of the true gap: satisfying it means no penetration at all in the next step
   (the paper says so in sec. 10.2: "When the bodies involved are all circular, satisfying the
   linearized condition results in the bodies not penetrating"). The O(h^2) term of Theorem 1's
   proof is still there, as a *separation*: Phi(q_{l+1}) - [Phi(q_l) + h n^T v_rel] lies in
   [0, h^2 |v_rel,t|^2 / (2 (R_a + R_b))]. Both are checked, and the h^2 scaling of the latter.
3. The sliding lift of sec. 5.1: with the relaxed cone, a sliding contact sits at
   Phi = h mu |v_slip| exactly (O(h)); a body that *starts* touching while sliding is launched
   with v_n ~ mu |v_slip| instead, a hop that does not vanish as h -> 0 (sec. 10.1, example 2).
4. A settled pile at rest stays at rest (static friction holds in the relaxed scheme).
5. Effects cost only what the scene calls for: one row per frictionless contact, m per
   frictional contact (2 in 2D).
"""
import numpy as np
import pytest

import granular
from granular import OSQPSettings, OSQPSolver, Scene, Simulation

G = 9.81


def tight_solver():
    return OSQPSolver(OSQPSettings(tolerance=1e-9))


def gravity_vector(dim):
    g = np.zeros(dim)
    g[-1] = -G
    return g


def random_box(dim, n=30, mu=0.3, gravity=False, seed=1):
    """n disks/spheres at random, non-overlapping, in a closed unit box, random linear and
    angular velocities (|v| ~ 1 m/s, |w| ~ 5 rad/s)."""
    rng = np.random.default_rng(seed)
    radii = rng.uniform(0.04, 0.06, n) if dim == 2 else rng.uniform(0.06, 0.09, n)
    lower, upper = np.zeros(dim), np.ones(dim)
    positions = granular.random_pack(lower, upper, radii, rng=rng)
    scene = Scene(dim, gravity=gravity_vector(dim) if gravity else np.zeros(dim))
    scene.add_material("default", friction=mu)
    rot = 1 if dim == 2 else 3
    scene.add_bodies(positions, radii, rng.normal(size=(n, dim)),
                     angular_velocities=rng.normal(scale=5.0, size=(n, rot)))
    scene.add_box(lower, upper)
    return scene.build()


def total_energy(sim):
    return sim.kinetic_energy() + sim.potential_energy()


def energy_steps(sim, steps, energy):
    """Per step: (E_{l+1} - E_l, 1/2 |v_{l+1} - v_l|_M^2, min eps-active gap at q_l)."""
    out = np.empty((steps, 3))
    e = energy(sim)
    for i in range(steps):
        v = sim.state.generalized_velocity()
        stats = sim.step()
        e_new = energy(sim)
        dv = sim.state.generalized_velocity() - v
        out[i] = e_new - e, 0.5 * dv @ (sim.mass_diagonal * dv), stats.min_gap
        e = e_new
    return out


# ---- 1. energy ------------------------------------------------------------------------------
@pytest.mark.parametrize("dim", [2, 3])
def test_kinetic_energy_never_increases_in_closed_box(dim):
    """Zero gravity, closed box, mu = 0.3, 30 bodies with random v and w, default solver.

    Asserted per step: KE_{l+1} <= KE_l - 1/2 |dv|_M^2 + 1e-6 KE_l (the projection bound of the
    module docstring; 1e-6 relative is for OSQP's 1e-6 tolerance). Measured (h = 2 ms, 1000 steps):
    largest relative increase of KE ~ 1e-11 (2D) and ~ 5e-15 (3D); KE falls 617 -> 8.6 J (2D) and
    201 -> 4.9 J (3D) through inelastic, frictional collisions."""
    model, state = random_box(dim)
    sim = Simulation(model, state, step_size=2e-3)
    ke0 = sim.kinetic_energy()
    steps = energy_steps(sim, 1000, Simulation.kinetic_energy)
    d_ke, dissipated, min_gap = steps.T
    ke_before = ke0 + np.concatenate([[0.0], np.cumsum(d_ke)[:-1]])
    print(f"\n{dim}D: KE {ke0:.4g} -> {sim.kinetic_energy():.4g} J; max relative increase "
          f"{np.max(d_ke / ke_before):.3g}; max (dKE + |dv|^2/2)/KE "
          f"{np.max((d_ke + dissipated) / ke_before):.3g}; min gap {np.min(min_gap):.3g} m")
    # the test exercised collisions, not free flight
    assert sum(s.contacts for s in sim.history) > 100
    assert sim.kinetic_energy() < 0.5 * ke0
    assert np.all(d_ke <= 1e-6 * ke_before)
    assert np.all(d_ke + dissipated <= 1e-6 * ke_before)


def test_free_flight_energy_loss_is_exactly_half_m_h2_g2():
    """The energy bound is tight: in free flight q += h v_{l+1} (symplectic Euler) loses exactly
    1/2 m h^2 |g|^2 per step, which is -1/2 |dv|_M^2 with dv = h g."""
    scene = Scene(dim=2)
    scene.add_body([0.0, 10.0], radius=0.1, velocity=[1.0, 2.0])
    model, state = scene.build()
    h = 1e-2
    sim = Simulation(model, state, step_size=h)
    d_e, dissipated, _ = energy_steps(sim, 20, total_energy).T
    expected = 0.5 * model.mass[0] * h**2 * G**2
    np.testing.assert_allclose(dissipated, expected, rtol=1e-9)
    np.testing.assert_allclose(d_e, -expected, rtol=1e-6)


@pytest.mark.parametrize("dim,steps", [(2, 1500), (3, 800)])
def test_total_energy_never_increases_with_gravity(dim, steps):
    """Gravity on, closed box, mu = 0.3, 30 bodies, default solver: the bodies collide, fall and
    (2D) come to rest.

    Asserted per step: E_{l+1} - E_l <= -1/2 |dv|_M^2 + 1e-7 E_scale, E = KE + PE, E_scale = the
    initial energy above the floor (KE_0 + sum m g z_0). Justification: module docstring, item 1
    (exact for Phi >= 0; a gap short of 0 by the solver's accuracy, ~1e-9 m here, can give back
    at most beta |Phi| / h, and the QP is solved to 1e-6, so the slack is solver accuracy).
    Measured: max (dE + |dv|^2/2) = 9e-13 J (2D, E_scale 3.5e3 J) and 5e-6 J (3D, E_scale 1e3 J)."""
    model, state = random_box(dim, gravity=True)
    sim = Simulation(model, state, step_size=2e-3)
    e_scale = sim.kinetic_energy() + G * float(np.sum(model.mass * state.position[:, -1]))
    e0 = total_energy(sim)
    d_e, dissipated, min_gap = energy_steps(sim, steps, total_energy).T
    excess = d_e + dissipated
    print(f"\n{dim}D: E {e0:.5g} -> {total_energy(sim):.5g} J (scale {e_scale:.4g} J); max dE "
          f"{np.max(d_e):.3g} J; max (dE + |dv|^2/2) {np.max(excess):.3g} J; min gap "
          f"{np.min(min_gap):.3g} m")
    assert sum(s.contacts for s in sim.history) > 1000
    assert total_energy(sim) < e0 - 0.1 * e_scale  # it dissipated, a lot
    assert np.all(excess <= 1e-7 * e_scale)
    assert np.all(d_e <= 1e-7 * e_scale)


# ---- 2. non-penetration, and the O(h^2) term --------------------------------------------------
R = 0.05


def disk_rolling_off_disk(mu):
    """A disk resting on the floor with another on top, 0.1 R off centre: the top one rolls or
    slides off over the curved contact and falls."""
    scene = Scene(dim=2)
    scene.add_material("default", friction=mu)
    scene.add_body([0.0, R], R)
    scene.add_body([0.1 * R, 3.0 * R], R)
    scene.add_plane([0.0, 0.0], [0.0, 1.0])
    return scene.build()


def toppling_column(mu=0.3, n=6, seed=0):
    """n disks stacked with small random sideways offsets on a floor: the column topples."""
    rng = np.random.default_rng(seed)
    scene = Scene(dim=2)
    scene.add_material("default", friction=mu)
    x = rng.uniform(-0.05, 0.05, n) * R
    y = R + 2.0 * R * 1.001 * np.arange(n)
    scene.add_bodies(np.stack([x, y], axis=1), R)
    scene.add_box([-1.0, 0.0], [1.0, 2.0], open_top=True)
    return scene.build()


def collapsing_pyramid(mu=0.2, rows=4, seed=0):
    """A triangular stack of 10 disks (3% horizontal gaps) that spreads and collapses."""
    rng = np.random.default_rng(seed)
    scene = Scene(dim=2)
    scene.add_material("default", friction=mu)
    centres = [[(2 * k + r) * R * 1.03 + rng.uniform(-0.02, 0.02) * R,
                R + r * np.sqrt(3.0) * R * 1.02]
               for r in range(rows) for k in range(rows - r)]
    scene.add_bodies(np.array(centres), R)
    scene.add_box([-0.6, 0.0], [1.0, 2.0], open_top=True)
    return scene.build()


def penetration_run(build, h, duration):
    """Run at step h with a 1e-9 solver; return the most negative eps-active gap seen and the
    per-step linearization error of the body pairs, with its curvature bound."""
    model, state = build()
    sim = Simulation(model, state, step_size=h, solver=tight_solver())
    worst = np.inf
    errors, bounds = [], []
    for _ in range(int(round(duration / h))):
        stats = sim.step()
        worst = min(worst, stats.min_gap)
        c, p, v = sim.contacts, sim.state.position, sim.state.velocity
        pair = c.body_b >= 0
        a, b, n = c.body_a[pair], c.body_b[pair], c.normal[pair]
        dv = v[a] - v[b]
        v_n = np.sum(n * dv, axis=1)
        predicted = c.gap[pair] + h * v_n          # linearized gap of eq. (16) at q_{l+1}
        radii = model.radius[a] + model.radius[b]
        actual = np.linalg.norm(p[a] - p[b], axis=1) - radii
        errors.append(actual - predicted)
        # |d + h dv| <= (|d| + h v_n) + h^2 |dv_t|^2 / (2 (|d| + h v_n)), |d| + h v_n >= R_a + R_b
        bounds.append(h**2 * (np.sum(dv**2, axis=1) - v_n**2) / (2.0 * (predicted + radii)))
    worst = min(worst, sim.step().min_gap)  # the gaps of the final configuration too
    assert all(s.solved for s in sim.history)
    return worst, np.concatenate(errors), np.concatenate(bounds)


@pytest.mark.parametrize("name,build,duration", [
    ("frictionless disk rolling off a disk", lambda: disk_rolling_off_disk(0.0), 0.5),
    ("frictional disk rolling off a disk", lambda: disk_rolling_off_disk(0.3), 0.5),
    ("toppling column of 6", toppling_column, 1.0),
    ("collapsing pyramid of 10", collapsing_pyramid, 1.0),
])
def test_no_penetration_and_second_order_separation(name, build, duration):
    """Same scene, same physical time, at h = 2 ms and 1 ms, solver tolerance 1e-9.

    Theorem 1's I(q) <= C h^2 holds here in its strongest form, I(q) = 0 (module docstring,
    item 2), so a ratio "penetration(h) / penetration(h/2) ~ 4" has nothing to measure
    (measured worst gap: 0 or -3e-17 m, round-off, at both h). Asserted instead:
      * worst eps-active gap over the run >= -1e-9 R at both h (an O(h^2) penetration would be
        ~1e-5 m = 2e-4 R here);
      * the linearization error of every pair contact is >= 0 (convexity) and <= its curvature
        bound h^2 |v_rel,t|^2 / (2 (R_a + R_b));
      * its maximum over the run scales as h^2: ratio (h vs h/2) in (3, 6); measured 4.01, 3.98,
        4.11, 3.93; and stays small: < 2e-3 R at h = 2 ms (measured 2.4e-5 to 5.3e-5 m)."""
    worst, errors = {}, {}
    for h in (2e-3, 1e-3):
        worst[h], err, bound = penetration_run(build, h, duration)
        assert np.all(err >= -1e-12 * R), f"{name}: linearized gap above the true gap"
        assert np.all(err <= bound + 1e-15), f"{name}: O(h^2) term above its curvature bound"
        errors[h] = err.max()
    ratio = errors[2e-3] / errors[1e-3]
    print(f"\n{name}: worst gap {worst[2e-3]:.3g} / {worst[1e-3]:.3g} m; max linearization "
          f"error {errors[2e-3]:.3g} / {errors[1e-3]:.3g} m, ratio {ratio:.3f}")
    assert worst[2e-3] >= -1e-9 * R and worst[1e-3] >= -1e-9 * R
    assert 3.0 < ratio < 6.0
    assert errors[2e-3] < 2e-3 * R


# ---- 3. the sliding lift of sec. 5.1 ----------------------------------------------------------
MU, V0 = 0.3, 3.0


def sliding_disk(h, drop, duration):
    """A disk (R = 0.05) released `drop` above a flat floor with v = (3, 0), w = 0, mu = 0.3.
    Returns per step: time, gap above the floor, v_y, slip (v_x + w R, contact-point speed),
    v_x, w, and the total contact impulse."""
    scene = Scene(dim=2)
    scene.add_material("default", friction=MU)
    scene.add_body([0.0, R + drop], R, velocity=[V0, 0.0])
    scene.add_plane([0.0, 0.0], [0.0, 1.0])
    model, state = scene.build()
    sim = Simulation(model, state, step_size=h, solver=tight_solver())
    out = np.empty((int(round(duration / h)), 7))
    for i in range(out.shape[0]):
        sim.step()
        y, (vx, vy) = sim.state.position[0, 1], sim.state.velocity[0]
        w = sim.state.angular_velocity[0, 0]
        out[i] = sim.state.time, y - R, vy, vx + w * R, vx, w, sim.impulse.sum()
    assert all(s.solved for s in sim.history)
    return out.T


def test_sliding_lift_is_h_mu_slip_and_halves_with_h():
    """The disk lands (dropped 0.2 R) and slides until it rolls. In the sliding phase the
    active facet of the relaxed cone, v_n - mu |v_slip| >= -Phi/h, makes the new gap exactly
    Phi_{l+1} = h mu |v_slip,l+1|: that is the lift, O(h), and zero once rolling.

    Asserted at h = 2 ms and 1 ms: gap == h mu |slip| to 1e-6 (relative) on every sliding step;
    max lift == h mu (slip after landing) and halves with h (ratio in (1.8, 2.2); measured
    1.79e-3 m -> 8.6e-4 m, ratio 2.08 (the slip left after the impact differs a little, 2.99 vs
    2.87 m/s), i.e. 3.6% -> 1.7% of R); the gap returns to 0 when rolling starts.
    Mechanics, also asserted: the slip decelerates at mu g (1 + m R^2 / I) = 3 mu g (after an
    impact transient that decays by 3 mu^2 / (1 + 3 mu^2) per step, as predicted); the angular
    momentum about the contact point is conserved (the contact impulse acts at that point), so
    the disk ends rolling at v = 2/3 v0 = 2 m/s."""
    lifts = {}
    for h in (2e-3, 1e-3):
        t, gap, vy, slip, vx, w, impulse = sliding_disk(h, drop=0.2 * R, duration=0.45)
        first = int(np.argmax(impulse > 0))   # landing step
        rolling = np.abs(slip) < 1e-9
        assert first > 0 and rolling[-1]
        roll = int(np.argmax(rolling[first:])) + first
        sliding = np.arange(first, roll)
        assert sliding.size > 100
        np.testing.assert_allclose(gap[sliding], h * MU * np.abs(slip[sliding]), rtol=1e-6)
        lifts[h] = gap[sliding].max()
        assert lifts[h] == pytest.approx(h * MU * slip[first], rel=1e-6)
        assert lifts[h] <= h * MU * V0
        assert np.all(np.abs(gap[roll + 1:]) < 1e-9 * R)
        # Coulomb sliding: d(slip)/dt = -3 mu g once the normal impulse is m g h per step.
        # Right after the impact it is larger: with Phi = h mu s, v_n,l+1 = mu (s_l+1 - s_l)
        # and ds = -3 mu (normal impulse) / m, so the excess deceleration decays
        # geometrically, by 3 mu^2 / (1 + 3 mu^2) = 0.2126 per step.
        deceleration = -np.diff(slip[sliding]) / h
        excess = deceleration - 3.0 * MU * G
        np.testing.assert_allclose(excess[1:5] / excess[:4], 3 * MU**2 / (1 + 3 * MU**2),
                                   rtol=1e-4)
        np.testing.assert_allclose(deceleration[20:], 3.0 * MU * G, rtol=1e-6)
        np.testing.assert_allclose(vx[-1], 2.0 / 3.0 * V0, rtol=1e-6)
        np.testing.assert_allclose(w[-1], -vx[-1] / R, rtol=1e-6)
        print(f"\nh = {h:g}: landing at t = {t[first]:.4f} s, slip then {slip[first]:.4f} m/s, "
              f"max lift {lifts[h]:.4g} m = {lifts[h] / (h * MU * slip[first]):.6f} h mu slip; "
              f"rolling from t = {t[roll]:.4f} s at v = {vx[-1]:.6f} m/s")
    ratio = lifts[2e-3] / lifts[1e-3]
    print(f"lift ratio h / (h/2) = {ratio:.4f}")
    assert 1.8 < ratio < 2.2


def test_launch_from_initial_contact_does_not_vanish_with_h():
    """The same disk *starting* in contact (Phi = 0) while sliding. On the first step the active
    facet gives v_n = mu |v_slip|: projecting (v0, -g h, 0) onto v_y - mu (v_x + w R) >= 0 in the
    M-norm (I = m R^2 / 2) gives lambda / m = (mu v0 + g h) / (1 + 3 mu^2) and
        v_y,1 = (mu v0 + g h) / (1 + 3 mu^2) - g h   (0.70 m/s at h = 2 ms).
    The disk then hops to ~ v_y,1^2 / (2 g) = 0.5 R, whatever h: the O(h) lift of the previous
    test needs Phi ~ h mu |v_slip| already. This is the scheme, not the code: the paper's
    sec. 10.1, example 2 reports for this case "a difference between the solutions that does
    not disappear as the time step goes to 0". Asserted: v_y,1 matches the analytic projection
    to 1e-7, the hop height is v_y,1^2 / (2 g) to 5%, and it is the same at h and h/2 (ratio in
    (0.9, 1.1); measured 2.600e-2 m and 2.580e-2 m)."""
    hops = {}
    for h in (2e-3, 1e-3):
        t, gap, vy, slip, vx, w, impulse = sliding_disk(h, drop=0.0, duration=0.2)
        expected = (MU * V0 + G * h) / (1.0 + 3.0 * MU**2) - G * h
        assert vy[0] == pytest.approx(expected, rel=1e-7)
        hops[h] = gap.max()
        assert hops[h] == pytest.approx(expected**2 / (2.0 * G), rel=0.05)
        print(f"\nh = {h:g}: first-step v_y {vy[0]:.6f} m/s (analytic {expected:.6f}); "
              f"hop {hops[h]:.4g} m = {hops[h] / R:.3f} R")
    assert 0.9 < hops[2e-3] / hops[1e-3] < 1.1


# ---- 4. a settled pile stays at rest ---------------------------------------------------------
def test_settled_pile_stays_at_rest():
    """settled_pile(2, 50, radius r = 1 cm, mu = 0.5) in its box, h = 2 ms, default solver.
    Settled = KE < 1e-9 M g r (M = total mass per unit depth; M g r = 3.47 J here): reached
    after 750 steps at KE = 1.5e-12 M g r. Then 2000 more steps (4 s), twice:

    (a) as settled. The remaining KE (5.3e-12 J) is one bottom-row disk rolling freely on the
        floor at 3e-6 m/s without slipping: rigid disks have no rolling resistance, so that is
        correct mechanics, not creep. Bounded: KE never exceeds its start value + 1e-12 M g r
        (measured max increase 4e-15 J); no body moves farther than the speed the initial KE
        allows, sqrt(2 KE_0 / m_min) * 4 s (1.6e-5 m), nor than 5e-3 r (measured 1.3e-5 m =
        1.3e-3 r); the potential energy changes by < 1e-7 M g r (measured 3e-9 J).
    (b) velocities then set to zero. Static friction must hold the pile exactly: max
        displacement < 1e-5 r (measured 2.4e-9 m = 2.4e-7 r, solver accuracy), KE < 1e-12 M g r
        (measured 3e-15 J), |dPE| < 1e-7 M g r (measured 1.2e-8 J = 3.4e-9 M g r)."""
    r = 0.01
    model, state = granular.settled_pile(2, 50, radius=r, friction=0.5, seed=3).build()
    sim = Simulation(model, state, step_size=2e-3)
    mgr = float(model.mass.sum()) * G * r
    for _ in range(60):
        sim.run(50)
        if sim.kinetic_energy() < 1e-9 * mgr:
            break
    assert sim.kinetic_energy() < 1e-9 * mgr, "the pile did not settle in 3000 steps"
    settled_after = sim.step_count

    def rest(steps=2000):
        p0, ke0, pe0 = sim.state.position.copy(), sim.kinetic_energy(), sim.potential_energy()
        ke, pe = np.empty(steps), np.empty(steps)
        for i in range(steps):
            sim.step()
            ke[i], pe[i] = sim.kinetic_energy(), sim.potential_energy()
        drift = np.linalg.norm(sim.state.position - p0, axis=1).max()
        return ke0, ke, np.abs(pe - pe0).max(), drift, steps * sim.step_size

    ke0, ke, dpe, drift, duration = rest()
    speed_bound = np.sqrt(2.0 * ke0 / model.mass.min())
    print(f"\nsettled after {settled_after} steps, KE = {ke0:.3g} J = {ke0 / mgr:.3g} M g r")
    print(f"(a) as settled: max drift {drift:.3g} m = {drift / r:.3g} r (energy bound "
          f"{speed_bound * duration:.3g} m); KE max {ke.max():.3g} J, end {ke[-1]:.3g} J; "
          f"max |dPE| {dpe:.3g} J")
    assert ke.max() <= ke0 + 1e-12 * mgr
    assert drift <= 1.05 * speed_bound * duration + 1e-6 * r
    assert drift < 5e-3 * r
    assert dpe < 1e-7 * mgr

    sim.state.velocity[:] = 0.0
    sim.state.angular_velocity[:] = 0.0
    _, ke, dpe, drift, _ = rest()
    print(f"(b) from rest: max drift {drift:.3g} m = {drift / r:.3g} r; KE max {ke.max():.3g} J; "
          f"max |dPE| {dpe:.3g} J")
    assert drift < 1e-5 * r
    assert ke.max() < 1e-12 * mgr
    assert dpe < 1e-7 * mgr
    assert all(s.solved for s in sim.history)


# ---- 5. rows per contact ---------------------------------------------------------------------
def touching_bed(dim, mu, pair_mu=None):
    """A settled_pile bed (every lattice neighbour eps-active) with one material, or with two
    materials whose cross pair gets friction pair_mu."""
    scene = granular.settled_pile(dim, 24 if dim == 2 else 27, radius=0.05, friction=mu)
    if pair_mu is None:
        return scene.build(), None
    model, state = scene.build()
    other = Scene(dim)
    other.add_material("default", friction=mu)
    other.add_material("slick", friction=mu)
    other.set_friction("default", "slick", pair_mu)
    half = state.position.shape[0] // 2
    other.add_bodies(state.position[:half], model.radius[:half])
    other.add_bodies(state.position[half:], model.radius[half:], material="slick")
    for point, normal in zip(model.walls.point, model.walls.normal):
        other.add_plane(point, normal)
    return other.build(), half


@pytest.mark.parametrize("dim,mu,facets,per_contact", [
    (2, 0.0, 8, 1), (3, 0.0, 8, 1), (2, 0.4, 8, 2), (3, 0.4, 8, 8), (3, 0.4, 6, 6)])
def test_rows_per_contact(dim, mu, facets, per_contact):
    """Frictionless: one (normal) row per contact, and no angular entries (n x n = 0), so a pair
    row has 2 dim nonzeros and a wall row dim. Frictional: one row per cone facet, cone_facets in
    3D and always 2 in 2D (the exact cone, d = +-t). Checked on every one of 30 steps."""
    (model, state), _ = touching_bed(dim, mu)
    sim = Simulation(model, state, step_size=1e-3, cone_facets=facets)
    assert sim.assembler.n_vars == model.body_count * (3 if dim == 2 else 6)
    for _ in range(30):
        stats = sim.step()
        assert stats.contacts > model.body_count
        assert stats.rows == per_contact * stats.contacts
        if mu == 0.0:
            walls = int(np.sum(sim.contacts.body_b < 0))
            assert stats.nnz == dim * (2 * (stats.contacts - walls) + walls)


def test_rows_per_contact_mixed_friction():
    """Two materials with mu = 0.4 each but mu = 0 across the pair (the walls are "default"):
    the cross contacts get one row, all others cone_facets rows."""
    (model, state), half = touching_bed(3, 0.4, pair_mu=0.0)
    sim = Simulation(model, state, step_size=1e-3, cone_facets=8)
    for _ in range(10):
        stats = sim.step()
        c = sim.contacts
        a_slick = c.body_a >= half
        b_slick = c.body_b >= half            # walls (body_b = -1) are "default"
        cross = a_slick != b_slick
        assert 0 < cross.sum() < c.count
        assert np.all(c.mu[cross] == 0.0) and np.all(c.mu[~cross] == 0.4)
        assert stats.rows == cross.sum() + 8 * (c.count - cross.sum())
