"""The paper's sec. 10.1 (Anitescu 2005): the QP scheme (eq. 16) beside the LCP scheme of
Stewart-Trinkle / Anitescu-Potra on the particle and the bar, Tables 1-2, the initial-contact
examples 2 and 4, and the Painleve rod with high friction."""
import argparse
import json

import numpy as np
import pytest

from granular.paper import PlanarSimulation, PlanarSystem, Plane, bar, point_mass
from granular.paper.examples import EXAMPLES, compare, run_example

G = 9.81


# ---- the rod's contact Jacobian ---------------------------------------------------------------
def test_bar_gap_rows_are_the_gradient_and_tangent_rows_the_end_velocity(rng):
    """grad Phi of each end (Phi = y +- (L/2) sin theta) and the end's tangential velocity
    t^T v, both against finite differences, for an arbitrary pose and a tilted plane."""
    normal = np.array([0.3, 1.0]) / np.hypot(0.3, 1.0)
    system = PlanarSystem([bar(2.0, 1.0, (0.2, 1.5), 0.7)], [Plane((0.0, -0.1), tuple(normal))],
                          friction=0.5)
    q = np.array([0.2, 1.5, 0.7])
    v = rng.normal(size=3)
    _, gaps, N, T = system.contacts(q)
    delta = 1e-6
    for i in range(2):
        grad = np.array([(system.contacts(q + delta * e)[1][i]
                          - system.contacts(q - delta * e)[1][i]) / (2 * delta)
                         for e in np.eye(3)])
        np.testing.assert_allclose(N[i], grad, atol=1e-8)
        end_velocity = (system.point_positions(q + delta * v)[i]
                        - system.point_positions(q - delta * v)[i]) / (2 * delta)
        tangent = np.array([normal[1], -normal[0]])
        assert T[i] @ v == pytest.approx(tangent @ end_velocity, abs=1e-8)
    # on y = 0 the closed forms of the docs: Phi = y -+ sin(theta), grad = (0, 1, -+ cos)
    flat = PlanarSystem([bar(2.0, 1.0, (0.0, 1.5), 0.7)], [Plane()], friction=0.5)
    _, gaps, N, T = flat.contacts(q)
    np.testing.assert_allclose(gaps, [1.5 - np.sin(0.7), 1.5 + np.sin(0.7)])
    np.testing.assert_allclose(N, [[0, 1, -np.cos(0.7)], [0, 1, np.cos(0.7)]], atol=1e-15)
    np.testing.assert_allclose(T, [[1, 0, np.sin(0.7)], [1, 0, -np.sin(0.7)]], atol=1e-15)


# ---- example 1 --------------------------------------------------------------------------------
@pytest.mark.parametrize("scheme", ["qp", "lcp"])
def test_example1_particle_lands_slides_and_stops_where_coulomb_says(scheme):
    """Free fall from y = 3 for t_l = sqrt(6/g), inelastic landing with friction impulse
    mu |v_y|, sliding at mu g: stop at x = v0 t_l + (v0 - mu g t_l)^2 / (2 mu g) = 2.4291."""
    v0, mu = 3.0, 0.3
    t_land = np.sqrt(6.0 / G)
    x_stop = v0 * t_land + (v0 - mu * G * t_land) ** 2 / (2 * mu * G)
    run = run_example(EXAMPLES["particle"], scheme, 1e-3)
    assert all(i.solved for i in run["info"])
    assert run["q"][-1, 0] == pytest.approx(x_stop, rel=2e-3)
    assert abs(run["q"][-1, 1]) < 1e-9 and np.all(np.abs(run["v"][-1]) < 1e-9)
    if scheme == "lcp":  # the LCP holds the sliding particle on the line exactly
        assert np.all(np.abs(run["q"][run["time"] > t_land + 0.01, 1]) < 1e-12)


def test_table1_differences_decrease_with_k():
    rows = compare(EXAMPLES["particle"], ks=[0, 2, 4, 5])
    d = [r["scaled_difference"] for r in rows]
    assert all(a > b for a, b in zip(d, d[1:])), d
    # the paper's column: 5.6e-2 at k = 0, 7.6e-4 at k = 4 (ours within a factor 2.5 of it)
    assert 0.4 < d[0] / 5.6314784e-02 < 2.5
    assert 0.4 < d[2] / 7.6112319e-04 < 2.5
    assert d[-1] / d[0] < 5e-3
    assert all(r["qp_unsolved"] == 0 for r in rows)


# ---- example 2 --------------------------------------------------------------------------------
def test_example2_difference_does_not_vanish_as_h_goes_to_zero():
    """Starting on the line while sliding, the QP's first step has v_y = mu v_x (rows
    (n +- mu t)^T v >= 0 with Phi = 0): a hop of ~(mu v_x)^2/(2g) = 3.5 cm the LCP does not
    make; it stays at ~3.5 cm as h -> 0."""
    mu, v0 = 0.3, 3.0
    hop = []
    for h in (1e-2, 2.5e-3, 1e-3):
        qp = run_example(EXAMPLES["particle_contact"], "qp", h)
        lcp = run_example(EXAMPLES["particle_contact"], "lcp", h)
        assert np.all(np.abs(lcp["q"][:, 1]) < 1e-12)  # LCP: slides on the line
        vx = qp["v"][1, 0]
        assert qp["v"][1, 1] == pytest.approx(mu * vx, rel=1e-6)  # the launch
        assert vx == pytest.approx((v0 - mu * h * G) / (1 + mu**2), rel=1e-6)
        hop.append(np.max(np.abs(qp["q"][:, 1] - lcp["q"][:, 1])))
        # both stop: Coulomb's x = v0^2 / (2 mu g) holds for both to O(h)
        for run in (qp, lcp):
            assert run["q"][-1, 0] == pytest.approx(v0**2 / (2 * mu * G), rel=0.03)
    expected = (mu * v0 / (1 + mu**2)) ** 2 / (2 * G)
    assert hop[-1] == pytest.approx(expected, rel=0.05)
    assert hop[-1] > 0.9 * hop[0]  # not vanishing


# ---- example 3 --------------------------------------------------------------------------------
@pytest.mark.parametrize("scheme", ["qp", "lcp"])
def test_example3_bar_falls_flat_and_comes_to_rest(scheme):
    run = run_example(EXAMPLES["bar"], scheme, 2.5e-3)
    system = run["system"]
    assert all(i.solved for i in run["info"])
    energy = np.array([system.energy(q, v) for q, v in zip(run["q"], run["v"])])
    assert np.all(np.diff(energy) <= 1e-9)  # inelastic contact and friction only dissipate
    gaps = np.array([system.contacts(q)[1].min() for q in run["q"]])
    assert gaps.min() > -(2.5e-3) ** 2 * 20.0  # penetration O(h^2 |v|^2), eq. Theorem 1
    q_end = run["q"][-1]
    assert abs(np.sin(q_end[2])) < 1e-6 and abs(q_end[1]) < 1e-6  # flat on the line
    assert np.all(np.abs(run["v"][-1]) < 1e-6)


def test_qp_solved_by_osqp_equals_its_dual_lcp_solved_by_lemke():
    """eq. (16) and its dual LCP have the same (unique) velocity: OSQP and Lemke agree."""
    a = run_example(EXAMPLES["bar"], "qp", 0.0125, qp_solver="osqp")
    b = run_example(EXAMPLES["bar"], "qp", 0.0125, qp_solver="lemke")
    np.testing.assert_allclose(a["q"], b["q"], atol=1e-7)


def test_table2_differences_decrease_with_k():
    rows = compare(EXAMPLES["bar"], ks=[0, 2, 4, 5])
    d = [r["scaled_difference"] for r in rows]
    assert all(a > b for a, b in zip(d, d[1:])), d
    assert d[-1] / d[0] < 2e-2
    assert all(r["qp_unsolved"] == 0 for r in rows)


# ---- example 4 --------------------------------------------------------------------------------
def test_example4_bar_in_contact_lifts_in_the_qp_and_not_in_the_lcp():
    """Lower end on the line and sliding: the QP's first step launches the end with
    v_n = mu |v_t| (both rows of eq. 16 active would need v_t = 0; one is), the LCP keeps it on
    the line while sliding. The difference of the end's height stays ~0.14 m as h -> 0."""
    ex = EXAMPLES["bar_contact"]
    mu = ex.system().friction
    tip = []
    for h in (1e-2, 2.5e-3, 1e-3):
        qp, lcp = run_example(ex, "qp", h), run_example(ex, "lcp", h)
        system = qp["system"]
        _, _, N, T = system.contacts(qp["q"][0])
        vn, vt = N[0] @ qp["v"][1], T[0] @ qp["v"][1]
        assert vt < 0 and vn == pytest.approx(mu * abs(vt), rel=1e-6)
        _, _, N, _ = system.contacts(lcp["q"][0])
        assert N[0] @ lcp["v"][1] == pytest.approx(0.0, abs=1e-9)
        # LCP: the end slides on the line (it separates only slowly, by rotation, later on)
        assert np.max(lcp["tip_y"][lcp["time"] < 0.3]) < 1e-3 < 0.1 < np.max(qp["tip_y"])
        tip.append(np.max(np.abs(qp["tip_y"] - lcp["tip_y"])))
    assert min(tip) > 0.1 and tip[-1] > 0.9 * tip[0]


# ---- Painleve rod, high friction ---------------------------------------------------------------
@pytest.mark.parametrize("h", [1e-2, 1e-3])
@pytest.mark.parametrize("scheme", ["qp", "lcp"])
def test_painleve_rod_high_friction_stays_bounded_and_every_step_is_solved(scheme, h):
    """mu = 5/3 at angle pi/3 with the sliding end leading: Coulomb's problem has no
    solution with continued sliding (1 + 3cos^2 - 3 mu sin cos < 0). Both schemes must take
    every step (every QP solved, every LCP solved by Lemke), dissipate energy, keep the
    velocity bounded and the penetration O(h^2)."""
    run = run_example(EXAMPLES["painleve"], scheme, h)  # raises on an unsolved QP
    system = run["system"]
    theta = np.pi / 3
    assert 1 + 3 * np.cos(theta) ** 2 - 3 * system.friction * np.sin(theta) * np.cos(theta) < 0
    assert all(i.solved for i in run["info"]) and len(run["info"]) == run["steps"]
    assert max(i.residual for i in run["info"]) < 1e-7
    energy = np.array([system.energy(q, v) for q, v in zip(run["q"], run["v"])])
    assert np.all(np.diff(energy) <= 1e-9)
    speed_bound = np.sqrt(2 * energy[0] / system.mass_diagonal.min())
    assert np.all(np.abs(run["v"]) <= speed_bound)
    gaps = np.array([system.contacts(q)[1].min() for q in run["q"]])
    assert gaps.min() > -20.0 * h**2
    # the end jams at once (tangential impact): no sliding on the first step
    _, _, _, T = system.contacts(run["q"][0])
    assert abs(T[0] @ run["v"][1]) < 1e-6


def test_painleve_over_a_range_of_angles_and_step_sizes_every_qp_solved():
    for theta in np.linspace(0.3, 1.3, 6):
        for h in (0.1, 0.02):
            system = PlanarSystem([bar(2.0, 1.0, (0.0, np.sin(theta)), theta, (-3.0, 0.0))],
                                  [Plane()], friction=5.0 / 3.0)
            run = PlanarSimulation(system, h, "qp", epsilon=1.0).run(int(round(1.5 / h)))
            assert all(i.solved for i in run["info"])
            assert np.all(np.isfinite(run["q"])) and np.abs(run["v"]).max() < 10.0


def test_scheme_is_selected_per_system_and_checked():
    system = PlanarSystem([point_mass(1.0, (0.0, 1.0), (0.0, 0.0))], [Plane()], friction=0.3)
    with pytest.raises(ValueError, match="scheme"):
        PlanarSimulation(system, 0.01, scheme="penalty")
    for scheme in ("qp", "lcp"):
        assert PlanarSimulation(system, 0.01, scheme=scheme).run(200)["q"][-1, 1] == \
            pytest.approx(0.0, abs=1e-12)


# ---- full tables (slow) -----------------------------------------------------------------------
@pytest.mark.slow
def test_full_tables_ratio_k7_over_k0(full_size):
    """All k = 0..7 (--full) or 0..6: each entry below the previous two-step one, and the
    k = 7 / k = 0 ratio near the paper's (6e-4 and 2e-4; ours 3.2e-4 and 8.1e-4, the bar's
    k = 0 entry being much smaller than the paper's, see docs/paper.md)."""
    k_max = 7 if full_size else 6
    for name, bound in (("particle", 1e-3), ("bar", 3e-3)):
        d = [r["scaled_difference"] for r in compare(EXAMPLES[name], ks=range(k_max + 1))]
        assert all(b < a for a, b in zip(d, d[2:])), d
        assert d[-1] / d[0] < bound * (4 if k_max == 6 else 1)


# ---- CLI --------------------------------------------------------------------------------------
def _paper_cli(*argv):
    from granular.paper.cli import register
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["paper", *argv])
    args.func(args)


def test_cli_table1_json_rows(capsys):
    _paper_cli("table1", "--k-max", "2", "--no-figures", "--json")
    result = json.loads(capsys.readouterr().out)
    assert [r["k"] for r in result["rows"]] == [0, 1, 2]
    assert result["rows"][0]["paper"] == pytest.approx(5.6314784e-02)
    assert result["choices"] and result["initial_contact"]["rows"][2]["max_tip_difference"] > 0.03


def test_cli_table2_text_and_figures(tmp_path, capsys):
    _paper_cli("table2", "--k-max", "1", "--out", str(tmp_path))
    text = capsys.readouterr().out
    assert "1.5736018e+00" in text and "does NOT vanish" in text and "mu = 0.5" in text
    for name in ("fig4_bar_trajectory.png", "fig5_bar_contact_trajectory.png",
                 "fig6_bar_contact_tip_y.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
