"""The penalty DEM peers (LIGGGHTS, YADE): exporters produce scripts the real programs run,
their outputs read back into the trajectory.h5 layout, and physics that must agree.

Tests that need a program skip (with how to install it) when it is absent; CI installs both
(.ci/run). Scenes are small and soft (E = 5 MPa) so the peers' steps are few."""
from __future__ import annotations

import json

import numpy as np
import pytest

from granular.config import ConfigError, load_config
from granular.peers import compare as cmp
from granular.peers import liggghts, yade
from granular.peers.contact import peer_time_step, rayleigh_time
from granular.peers.scene import peer_scene
from granular import observables as obs
from granular.io.hdf5 import read_trajectory as load_trajectory
from postprocess.plots import plot_comparison

SOFT = dict(name="default", friction=0.3, density=2500.0, youngs_modulus=5.0e6,
            poisson_ratio=0.22, restitution=0.5)
PEERS = {"liggghts": liggghts, "yade": yade}


def need(name: str):
    module = PEERS[name]
    if module.executable() is None:
        pytest.skip(f"{name} not installed: {module.INSTALL}")
    return module


def drop_config(restitution=0.5):
    return dict(dim=3, name="drop", materials=[dict(SOFT, restitution=restitution)],
                bodies=[dict(kind="single", position=[0.0, 0.0, 0.05], radius=0.005)],
                container=dict(kind="floor", lower=[0.0, 0.0, 0.0]),
                run=dict(step_size=0.001, duration=0.16),
                output=dict(frame_interval=0.001, vtk=False))


def settle_config():
    return dict(dim=3, name="settle100", materials=[SOFT],
                bodies=[dict(kind="random", count=100,
                             size=dict(distribution="uniform", min=0.0045, max=0.005),
                             region=dict(lower=[0.0, 0.0, 0.0], upper=[0.05, 0.05, 0.12]))],
                container=dict(kind="box", lower=[0.0, 0.0, 0.0], upper=[0.05, 0.05, 0.2]),
                # the 4-facet cone: on the exact one (auto's in 3D) granular reads 0.512,
                # 0.021 below YADE (0.5122 against 0.5139 on the facets)
                run=dict(step_size=0.001, duration=0.4, cone="polyhedral", cone_facets=4,
                         solver=dict(tolerance=1e-4)),
                output=dict(frame_interval=0.01, vtk=False))


def shaken_config():
    """One ball resting on the floor of a box shaken at Gamma = 0.2: it rides the floor."""
    return dict(dim=3, name="ride", materials=[SOFT],
                bodies=[dict(kind="single", position=[0.02, 0.02, 0.005], radius=0.005)],
                container=dict(kind="box", lower=[0.0, 0.0, 0.0], upper=[0.04, 0.04, 0.1]),
                drive=dict(kind="sinusoidal", amplitude=0.002, frequency=5.0),
                settle=dict(duration=0.05),
                run=dict(step_size=0.001, duration=0.3),
                output=dict(frame_interval=0.002, vtk=False))


# ---- without the programs ------------------------------------------------------------------
def test_rayleigh_time_of_glass_and_the_documented_fraction():
    # glass, r = 5 mm: G = 63e9 / 2.44, T_R = pi r sqrt(rho / G) / (0.1631 nu + 0.8766)
    expected = np.pi * 0.005 * np.sqrt(2500 / (63e9 / 2.44)) / (0.1631 * 0.22 + 0.8766)
    assert rayleigh_time(0.005, 2500.0, 63e9, 0.22) == pytest.approx(expected)
    assert 5.0e-6 < expected < 5.6e-6
    scene = peer_scene(load_config(dict(drop_config(), materials=[])))   # default: glass
    assert scene.time_step == pytest.approx(0.2 * expected)
    # the time step goes with the smallest and softest body
    dt = peer_time_step(np.array([0.005, 0.001]), np.array([0, 0]), scene.materials)
    assert dt == pytest.approx(0.2 * rayleigh_time(0.001, 2500.0, 63e9, 0.22))


def test_exported_scripts_carry_the_material_data(tmp_path):
    config = load_config(shaken_config())
    scene = peer_scene(config)
    script = liggghts.export(scene, tmp_path / "lig").read_text()
    assert "youngsModulus peratomtype 5000000" in script
    assert "coefficientRestitution peratomtypepair 1 0.5" in script
    assert "coefficientFriction peratomtypepair 1 0.3" in script
    assert "move/mesh mesh container wiggle amplitude 0 0 0.002 period 0.2" in script
    assert script.index("run 416") < script.index("move/mesh")   # the drive starts at 0.05 s
    assert (tmp_path / "lig" / liggghts.MESH_NAME).read_text().count("facet normal") == 10
    text = yade.export(scene, tmp_path / "yade").read_text()
    assert "young=5000000.0" in text and "poisson=0.22" in text
    assert "damping=0.0" in text and "(0, 0, 0.5)" in text
    compile(text, "granular_scene.py", "exec")          # valid Python for YADE's interpreter


def test_peer_scene_refuses_what_the_peers_cannot_take():
    with pytest.raises(ConfigError, match="3D"):
        peer_scene(load_config(dict(dim=2, bodies=[dict(kind="single", position=[0, 0.1],
                                                        radius=0.01)],
                                    container=dict(kind="floor", lower=[0, 0]),
                                    run=dict(step_size=0.001, duration=0.01))))
    tapping = dict(shaken_config(), drive=dict(kind="tapping", amplitude=0.001,
                                               frequency=5.0, pause=0.1))
    with pytest.raises(ConfigError, match="tapping"):
        peer_scene(load_config(tapping))


def test_rebound_ratio_of_a_synthetic_bounce(tmp_path):
    # free fall from gap 0.045, rebound with e = 0.6, frames every 0.5 ms
    g, r, gap0, e = 9.81, 0.005, 0.045, 0.6
    t_hit = np.sqrt(2 * gap0 / g)
    v_out = e * np.sqrt(2 * g * gap0)
    t = np.arange(0.0, t_hit + 2 * v_out / g * 0.9, 0.0005)
    z = np.where(t < t_hit, gap0 - 0.5 * g * t**2,
                 v_out * (t - t_hit) - 0.5 * g * (t - t_hit)**2) + r
    vz = np.where(t < t_hit, -g * t, v_out - g * (t - t_hit))
    from granular.peers.trajectory import write_peer_trajectory
    scene = peer_scene(load_config(drop_config()))
    position = np.zeros((t.size, 1, 3))
    velocity = np.zeros((t.size, 1, 3))
    position[:, 0, 2], velocity[:, 0, 2] = z, vz
    path = write_peer_trajectory(tmp_path / "trajectory.h5", scene, t, position, velocity)
    assert cmp.rebound_ratio(load_trajectory(path)) == pytest.approx(e, rel=2e-3)


def test_compare_is_a_command():
    from granular.cli import build_parser
    args = build_parser().parse_args(["compare", "configs/brazil_nut_3d.yaml", "--peer",
                                      "yade"])
    assert args.peer == "yade" and args.func is cmp._compare_command
    args = build_parser().parse_args(["compare", "configs/brazil_nut_3d.yaml", "--seeds", "3",
                                      "--stiffness", "5e6", "--stiffness", "63e9:0.3"])
    assert args.seeds == 3 and args.stiffness == ["5e6", "63e9:0.3"] and args.jobs == 1


def test_a_bad_stiffness_is_refused_saying_what_is_valid():
    from granular.peers.seeds import Stiffness
    assert Stiffness.parse("63e9:0.3") == Stiffness(63e9, 0.3)
    assert Stiffness.parse("5e6").label == "E = 5 MPa"
    for text in ("glass", "0", "5e6:-1", "1:2:3"):
        with pytest.raises(ConfigError, match=r"^--stiffness .*expected E in Pa, or E:SPAN"):
            Stiffness.parse(text)


# ---- the real programs -----------------------------------------------------------------------
@pytest.mark.parametrize("name", ["liggghts", "yade"])
def test_a_ball_rides_the_shaken_floor(name, tmp_path):
    """The exported drive moves the peer's container as granular's: a ball resting on the
    floor (Gamma = 0.2 < 1, it never takes off) follows the floor's height."""
    module = need(name)
    scene = peer_scene(load_config(shaken_config()))
    done = module.run(scene, tmp_path, timeout=120)
    assert done.steps == scene.total_steps
    t = load_trajectory(module.read_trajectory(scene, tmp_path, tmp_path / "t.h5", done))
    floor = obs.floor_height(t)
    assert np.ptp(floor) == pytest.approx(0.004, rel=0.01)     # granular's walls, 2 A
    lift = t.position[:, 0, 2] - t.radius[0] - floor            # (minus) the overlap
    assert np.all(np.abs(lift) < 1e-4), np.abs(lift).max()
    moving = t.time > 0.06
    assert np.ptp(t.position[moving, 0, 2]) > 0.0039


@pytest.fixture(scope="module")
def drops(tmp_path_factory):
    """The ball dropped in every code that is present (granular always)."""
    from granular import driver
    base = tmp_path_factory.mktemp("drop")
    config = load_config(drop_config())
    scene = peer_scene(config)
    runs = {"granular": driver.run(config, base / "granular", quiet=True) / "trajectory.h5"}
    for name, module in PEERS.items():
        if module.executable() is not None:
            done = module.run(scene, base / name, timeout=120)
            runs[name] = module.read_trajectory(scene, base / name, base / name / "t.h5", done)
    return {name: load_trajectory(path) for name, path in runs.items()}


@pytest.mark.parametrize("name", ["liggghts", "yade"])
def test_peer_rebound_ratio_is_the_restitution(name, drops):
    need(name)
    assert cmp.rebound_ratio(drops[name]) == pytest.approx(0.5, rel=0.05)


def test_peers_agree_on_the_bounce_and_granular_on_the_fall(drops):
    need("liggghts")
    need("yade")
    ratios = {name: cmp.rebound_ratio(t) for name, t in drops.items()}
    assert ratios["liggghts"] == pytest.approx(ratios["yade"], rel=0.05)
    # granular's scheme is fully inelastic (restitution is issue 7): no rebound at all
    assert ratios["granular"] < 0.02
    # all three hit the floor at the free-fall time sqrt(2 * 0.045 / g)
    for name, t in drops.items():
        gap = obs.heights(t)[:, 0] - t.radius[0]
        hit = t.time[np.argmax(gap <= 1e-4)]
        assert hit == pytest.approx(np.sqrt(2 * 0.045 / 9.81), abs=0.003), name


@pytest.mark.parametrize("name", ["liggghts", "yade"])
def test_an_inelastic_material_runs_in_the_peers_at_their_least_restitution(name, tmp_path):
    """e = 0 (granular's inelastic contacts) reaches the peers as MIN_RESTITUTION, which
    both programs take (LIGGGHTS 3.8 refuses e <= 0.05): the ball hardly rebounds."""
    from granular.peers.contact import MIN_RESTITUTION
    module = need(name)
    scene = peer_scene(load_config(drop_config(restitution=0.0)))
    assert np.all(scene.restitution == MIN_RESTITUTION)
    done = module.run(scene, tmp_path, timeout=120)
    t = load_trajectory(module.read_trajectory(scene, tmp_path, tmp_path / "t.h5", done))
    assert cmp.rebound_ratio(t) < 0.1      # (e = 0.5 gives 0.49: test_peer_rebound_ratio)


@pytest.fixture(scope="module")
def settle_report(tmp_path_factory):
    for name in PEERS:
        need(name)
    out = tmp_path_factory.mktemp("compare")
    return cmp.compare(settle_config(), list(PEERS), out, timeout=300, log=lambda _: None,
                       plot=plot_comparison)


def test_settled_packing_fractions_agree_within_two_hundredths(settle_report):
    summary = json.loads((settle_report / "summary.json").read_text())
    phi = {code: row["packing fraction after settling"] for code, row in summary.items()}
    assert set(phi) == {"granular", "liggghts", "yade"}
    assert all(0.45 < value < 0.64 for value in phi.values()), phi
    assert max(phi.values()) - min(phi.values()) < 0.02, phi
    # at rest: the kinetic energy left is a tiny part of the potential energy of the fall
    for code, row in summary.items():
        assert row["kinetic energy, end [J]"] < 1e-4, code


def test_compare_report_holds_the_numbers_and_plots(settle_report):
    text = (settle_report / "report.md").read_text()
    assert "| quantity | granular | liggghts | yade |" in text
    for row in ("packing fraction after settling", "wall time [s]", "time step [s]",
                "steps taken", "bed height"):
        assert f"| {row}" in text
    steps_row = next(line for line in text.splitlines() if line.startswith("| steps taken"))
    assert steps_row.split("|")[2].strip() == "400"
    for name in ("packing_fraction", "bed_height", "kinetic_energy"):
        assert (settle_report / f"{name}.png").stat().st_size > 1000


# ---- realisations: compare --seeds -----------------------------------------------------------
def small_nut_config():
    """A reduced Brazil nut: 60 spheres (r = 1.8-2 mm) on a lattice over an intruder
    (R = 4 mm) in a 2 x 2 cm box, settled for 0.15 s, then shaken at 15 Hz, A = 1 mm."""
    return dict(dim=3, name="small_nut", materials=[dict(SOFT, friction=0.5)],
                bodies=[dict(kind="single", position=[0.01, 0.01, 0.004], radius=0.004),
                        dict(kind="lattice", count=60,
                             size=dict(distribution="uniform", min=0.0018, max=0.002))],
                container=dict(kind="box", lower=[0, 0, 0], upper=[0.02, 0.02, 0.06]),
                drive=dict(kind="sinusoidal", amplitude=0.001, frequency=15.0),
                settle=dict(duration=0.15),
                run=dict(step_size=1 / 300, duration=0.4, cone="exact",
                         solver=dict(name="auto")),
                output=dict(frame_interval=1 / 300, vtk=False, plots=False))


def test_jitter_moves_every_free_body_within_its_bound_and_makes_no_overlap():
    from granular.peers.seeds import gaps, jittered
    from granular.scene.from_config import build_scene
    model, state = build_scene(load_config(small_nut_config())).build()
    before = gaps(state.position, model.radius, model.walls, np.inf)
    for jitter in (0.02, 0.3):     # 0.3 r is more than the lattice's gaps: the cap decides
        moved = jittered(state.position, model.radius, model.walls, jitter,
                         np.random.default_rng(1))
        step = np.linalg.norm(moved - state.position, axis=1)
        assert np.all(step <= jitter * model.radius + 1e-15)
        assert np.all(step <= 0.45 * np.maximum(before, 0) + 1e-15)
        assert np.count_nonzero(step > 0) > 50      # all but those touching a wall or body
        after = gaps(moved, model.radius, model.walls, np.inf)
        assert np.all(after >= np.minimum(before, 0) - 1e-15)


def small_nut_seeds(out):
    from granular.peers.seeds import Stiffness, compare_seeds
    from postprocess.plots import plot_realisations
    return compare_seeds(small_nut_config(), list(PEERS), 2, out,
                         stiffnesses=[Stiffness(5e6), Stiffness(63e9, 0.01)], timeout=300,
                         log=lambda _: None, plot=plot_realisations)


@pytest.fixture(scope="module")
def seeds_report(tmp_path_factory):
    for name in PEERS:
        need(name)
    return small_nut_seeds(tmp_path_factory.mktemp("seeds"))


def test_a_rerun_keeps_the_finished_runs(seeds_report, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("a finished run was run again")

    summary = (seeds_report / "summary.json").read_text()
    monkeypatch.setattr(cmp, "run_granular", refuse)
    monkeypatch.setattr(cmp, "run_peer", refuse)
    assert small_nut_seeds(seeds_report) == seeds_report
    assert (seeds_report / "summary.json").read_text() == summary


def test_a_finished_run_is_kept_after_the_schema_gains_a_key_and_redone_after_a_change():
    from granular.peers.seeds import reusable
    now = load_config(small_nut_config())
    then = json.loads(json.dumps(now))
    assert reusable(dict(code="yade", config=then), "yade", now) == (True, "")
    del then["run"]["solver"]["fallback"]          # as if the schema gained it since
    keep, note = reusable(dict(code="yade", config=then), "yade", now)
    assert keep and note == "kept, made before the config had run.solver.fallback = " \
        f"{now['run']['solver']['fallback']!r}"
    then["bodies"][1]["count"] = 59
    keep, note = reusable(dict(code="yade", config=then), "yade", now)
    assert not keep and note == "changed since: bodies.1.count: 59 -> 60"
    assert reusable(dict(code="liggghts", config=now), "yade", now) == \
        (False, "it is a liggghts run")
    assert not reusable(dict(code="yade"), "yade", now)[0]    # no config recorded


def test_an_unfinished_run_is_moved_aside_and_a_running_one_refused(tmp_path, monkeypatch):
    import fcntl
    from granular.peers import seeds

    def fake_run(config, out):
        out.mkdir()
        (out / "trajectory.h5").write_text("")
        return cmp.CodeRun("granular", out / "trajectory.h5", 1.5, 0.01, 40)

    monkeypatch.setattr(cmp, "run_granular", fake_run)
    config = load_config(small_nut_config())
    where = tmp_path / "granular"
    where.mkdir()
    (where / "log.jsonl").write_text("{}\n")          # a run that stopped before its end
    run = seeds.run_task(seeds.Task("granular", None, 0, config, where, 10.0, False))
    assert run.note == ("redone (its directory held an unfinished run); the old run is in "
                        "granular.replaced")
    assert (tmp_path / "granular.replaced" / "log.jsonl").exists()
    record = json.loads((where / "run.json").read_text())
    assert (record["wall_time"], record["steps"], record["code"]) == (1.5, 40, "granular")
    assert seeds.reusable(record, "granular", config) == (True, "")

    busy = tmp_path / "busy"
    busy.mkdir()
    with open(busy / ".lock", "a") as lock:      # what the driver holds while it runs
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(liggghts.PeerError, match="is in use by another granular run"):
            seeds.run_task(seeds.Task("granular", None, 0, config, busy, 10.0, False))
    assert (busy / ".lock").exists() and not (tmp_path / "busy.replaced").exists()


def test_a_rerun_after_a_schema_change_keeps_the_run_and_says_so(seeds_report, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("a finished run was run again")

    record = seeds_report / "seed-1" / "yade-E5e+06" / "run.json"
    saved = record.read_text()
    changed = json.loads(saved)
    assert changed["wall_time"] > 0 and changed["steps"] > 0 and changed["config"]
    del changed["config"]["run"]["solver"]["fallback"]
    changed["identity"] = "made-by-older-code"
    record.write_text(json.dumps(changed))
    monkeypatch.setattr(cmp, "run_granular", refuse)
    monkeypatch.setattr(cmp, "run_peer", refuse)
    try:
        small_nut_seeds(seeds_report)
        text = (seeds_report / "report.md").read_text()
        assert "- yade (E = 5 MPa), seed 1: kept, made before the config had " \
            "run.solver.fallback = " in text
    finally:
        record.write_text(saved)
        small_nut_seeds(seeds_report)       # the report as the fixture made it


def test_every_code_of_a_seed_starts_from_the_same_bodies(seeds_report):
    from granular.scene.from_file import read_bodies
    starts = []
    for seed in (0, 1):
        where = seeds_report / f"seed-{seed}"
        files = [read_bodies(where / "bodies" / f"bodies-{k}.csv", "csv", 3) for k in (0, 1)]
        start = np.concatenate([f.position for f in files])
        glass = ("-E5e+06", "-E6.3e+10") if seed == 0 else ("-E5e+06",)  # a timing run
        for code in ["granular"] + [f"yade{tag}" for tag in glass]:
            assert np.array_equal(load_trajectory(where / code).position[0], start), code
        for code in [f"liggghts{tag}" for tag in glass]:    # its dump prints 6 digits
            np.testing.assert_allclose(load_trajectory(where / code).position[0], start,
                                       rtol=1e-5, err_msg=code)
        starts.append(start)
    assert not np.array_equal(starts[0], starts[1])


def test_seeds_report_gives_spread_per_code_band_and_both_stiffnesses(seeds_report):
    text = (seeds_report / "report.md").read_text()
    header = ("| quantity | granular | liggghts (E = 5 MPa) | yade (E = 5 MPa) | granular "
              "inside the peers' band |")
    assert header in text
    phi_row = next(line for line in text.splitlines()
                   if line.startswith("| packing fraction after settling |"))
    assert phi_row.count("±") == 3 and phi_row.rstrip(" |").split("|")[-1].strip() in (
        "yes", "no")
    assert "- intruder rise time [s]: " in text and "- packing fraction after settling: " in text
    assert " Within the run: granular " in text and " seeds, the peers " in text
    assert (seeds_report / "intruder_rise.png").stat().st_size > 1000
    runs = json.loads((seeds_report / "summary.json").read_text())
    # glass runs are timing runs of seed 0 over 0.01 s: dt ~ 1 / sqrt(E)
    for name in PEERS:
        soft = next(r for r in runs if r["code"] == name and r["stiffness"] == 5e6)
        glass = next(r for r in runs if r["code"] == name and r["stiffness"] == 63e9)
        assert glass["simulated"] == pytest.approx(0.01)
        assert soft["time_step"] / glass["time_step"] == pytest.approx(np.sqrt(63e9 / 5e6),
                                                                       rel=1e-6)
        assert f"| {name} (E = 63 GPa) | {glass['time_step']:.3g} | {glass['steps']} | 0.01 |" \
            in text
    # the physics of the settled bed: every code's packing of every seed in one band
    phi = {(r["code"], r["seed"]): r["packing fraction after settling"] for r in runs
           if "packing fraction after settling" in r}
    assert len(phi) == 6 and all(0.45 < v < 0.62 for v in phi.values()), phi
    assert max(phi.values()) - min(phi.values()) < 0.04, phi
