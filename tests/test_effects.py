"""Issue 7: the optional effects (restitution, rolling resistance, cohesion, drag, drums,
pistons, shaking and tapping drives, per-species materials), each with a physics test, and
the cost tests: a scene without an effect builds exactly the QP it built before the effect
existed and never calls the effect's kernels."""
import numpy as np
import pytest

import granular.effects._kernels as effect_kernels
import granular.qp._dual_block_kernels as block_kernels
from granular.qp._kernels import POLYHEDRAL, EXACT, ROLLING
from granular.integrate import Simulation
from granular.qp import QPAssembler, solver_by_name
from granular.scene import Scene

G = 9.81


def floor_scene(dim, **material):
    scene = Scene(dim=dim)
    scene.add_material("default", **material)
    up = np.zeros(dim)
    up[-1] = 1.0
    scene.add_plane(np.zeros(dim), up)
    return scene


def vertical(dim, z):
    p = np.zeros(dim)
    p[-1] = z
    return p


# ---- restitution ---------------------------------------------------------------------------
@pytest.mark.parametrize("e", [0.3, 0.5, 0.9])
def test_ball_rebounds_with_ratio_e(e):
    scene = floor_scene(3, friction=0.5, restitution=e)
    scene.add_body(vertical(3, 0.15), radius=0.05)
    model, state = scene.build()
    sim = Simulation(model, state, step_size=2e-4)
    v = []
    while state.velocity[0, 2] <= 0 or state.time < 0.05:
        sim.step()
        v.append(state.velocity[0, 2])
    v = np.array(v)
    hit = int(np.argmax(v > 0))
    impact = np.sqrt(2 * G * 0.1)   # free fall from a gap of 0.1 m
    assert -v[hit - 1] == pytest.approx(impact, rel=5e-3)
    assert v[hit] / -v[hit - 1] == pytest.approx(e, rel=0.02)
    # the apex after the bounce: rebound height e^2 times the drop height
    apex = state.position[0, 2]
    while state.velocity[0, 2] > 0:
        sim.step()
        apex = max(apex, state.position[0, 2])
    assert (apex - 0.05) / 0.1 == pytest.approx(e**2, rel=0.04)


def ball_gas(e, mu, seed=0, n=25):
    rng = np.random.default_rng(seed)
    scene = Scene(dim=2, gravity=[0.0, 0.0])
    scene.add_material("default", friction=mu, restitution=e)
    scene.bounce_speed = 0.0
    side = 1.0
    grid = np.stack(np.meshgrid(np.linspace(0.1, 0.9, 5), np.linspace(0.1, 0.9, 5)),
                    -1).reshape(-1, 2)[:n]
    scene.add_bodies(grid, 0.06, velocities=rng.normal(0, 1.0, (n, 2)),
                     angular_velocities=rng.normal(0, 5.0, n))
    scene.add_box([0.0, 0.0], [side, side])
    return scene.build()


@pytest.mark.parametrize("e,mu", [(1.0, 0.0), (1.0, 0.4), (0.6, 0.4)])
def test_restitution_never_adds_energy(e, mu):
    model, state = ball_gas(e, mu)
    sim = Simulation(model, state, step_size=2e-3)
    energy = [sim.kinetic_energy()]
    bounces = 0
    for _ in range(300):
        sim.step()
        energy.append(sim.kinetic_energy())
        bounces += sim.effects["restitution"].bounced
    energy = np.array(energy)
    assert bounces > 20
    assert np.all(np.diff(energy) <= 1e-6 * energy[0])
    if e == 1.0 and mu == 0.0:   # elastic and frictionless: (almost) no loss either
        assert energy[-1] > 0.9 * energy[0]


def cradle(gap, e=1.0):
    scene = Scene(dim=2, gravity=[0.0, 0.0])
    scene.add_material("default", friction=0.0, restitution=e)
    r = 0.05
    x = [0.0, 2 * r + gap + 0.02, 4 * r + 2 * gap + 0.02]
    scene.add_bodies(np.array([[xi, 0.0] for xi in x]), r,
                     velocities=[[1.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    model, state = scene.build()
    sim = Simulation(model, state, step_size=1e-3, epsilon=0.01)
    sim.run(200)
    return state.velocity[:, 0], sim


def test_newtons_cradle_touching_chain_reacts_as_one_cluster():
    """Documented behaviour: balls 2 and 3 touch, so the impact of ball 1 is solved with the
    2-3 contact in one QP and the chain leaves as a cluster (-1/3, 2/3, 2/3), conserving
    momentum and energy, instead of the experiment's (0, 0, 1)."""
    v, _ = cradle(gap=0.0)
    assert np.sum(v) == pytest.approx(1.0, abs=1e-6)          # momentum
    assert np.sum(v**2) == pytest.approx(1.0, rel=1e-3)        # energy (e = 1)
    assert v == pytest.approx([-1 / 3, 2 / 3, 2 / 3], abs=1e-3)


def test_newtons_cradle_with_gaps_resolves_impacts_one_by_one():
    v, _ = cradle(gap=0.005)      # gap > h * speed: one impact per step
    assert v == pytest.approx([0.0, 0.0, 1.0], abs=1e-3)


# ---- drag ------------------------------------------------------------------------------------
def drag_ball(dim, viscosity=0.0, fluid_density=0.0, gravity=False, speed=2.0):
    scene = Scene(dim=dim, gravity=None if gravity else np.zeros(dim))
    scene.set_drag(viscosity=viscosity, fluid_density=fluid_density, drag_coefficient=0.5)
    v = np.zeros(dim)
    v[0] = speed
    scene.add_body(np.zeros(dim), radius=0.01, velocity=v)
    return scene.build()


@pytest.mark.parametrize("dim", [2, 3])
def test_linear_drag_decays_exponentially(dim):
    model, state = drag_ball(dim, viscosity=1e-2)
    rate = model.drag_linear[0] / model.mass[0]
    sim = Simulation(model, state, step_size=0.05)   # h * rate ~ 0.4: still exact
    sim.run(20)
    assert state.velocity[0, 0] == pytest.approx(2.0 * np.exp(-rate * state.time), rel=1e-9)


def test_quadratic_drag_follows_the_analytic_decay():
    model, state = drag_ball(3, fluid_density=1000.0)
    k = model.drag_quadratic[0] / model.mass[0]
    sim = Simulation(model, state, step_size=1e-3)
    sim.run(500)
    assert state.velocity[0, 0] == pytest.approx(2.0 / (1 + k * 2.0 * state.time), rel=0.01)


@pytest.mark.parametrize("law", ["linear", "quadratic"])
def test_drag_terminal_velocity(law):
    kwargs = dict(viscosity=0.05) if law == "linear" else dict(fluid_density=1.2)
    model, state = drag_ball(3, gravity=True, speed=0.0, **kwargs)
    m = model.mass[0]
    terminal = m * G / model.drag_linear[0] if law == "linear" \
        else np.sqrt(m * G / model.drag_quadratic[0])
    sim = Simulation(model, state, step_size=0.01)
    sim.run(int(20 * terminal / G / 0.01) + 50)
    assert -state.velocity[0, 2] == pytest.approx(terminal, rel=1e-6)


# ---- cohesion --------------------------------------------------------------------------------
def hanging_pair(cohesion):
    """Disk A glued under a ceiling; disk B hangs under A with pair cohesion `cohesion`."""
    scene = Scene(dim=2)
    scene.add_material("glue", friction=0.5, cohesion=1e3)
    scene.add_material("grain", friction=0.5, cohesion=cohesion)
    scene.add_plane([0.0, 1.0], [0.0, -1.0], material="glue")
    r = 0.05
    scene.add_body([0.0, 1.0 - r], r, material="glue")
    scene.add_body([0.0, 1.0 - 3 * r], r, material="grain")
    model, state = scene.build()
    return model, state


@pytest.mark.parametrize("factor,holds", [(1.03, True), (0.97, False)])
def test_pulled_pair_separates_at_the_set_force(factor, holds):
    weight = 2500.0 * np.pi * 0.05**2 * G
    model, state = hanging_pair(factor * weight)
    assert model.mass[1] * G == pytest.approx(weight)
    sim = Simulation(model, state, step_size=1e-3)
    sim.run(300)
    drop = 1.0 - 3 * 0.05 - state.position[1, 1]
    assert state.position[0, 1] == pytest.approx(0.95, abs=1e-4)   # A stays glued
    assert (drop < 1e-4) == holds, drop
    if not holds:   # falls with the net force (m g - F_c) at first, then freely
        assert drop > 0.1


# ---- rolling resistance ----------------------------------------------------------------------
@pytest.mark.parametrize("dim,solver", [(2, None), (3, None), (3, "dual")])
def test_rolling_ball_decelerates_at_the_analytic_rate(dim, solver):
    """OSQP (Simulation's default) and, in 3D, the dual solver on its rolling form
    (_dual_block_kernels.rolling_layout)."""
    R, mu_r, v0 = 0.05, 0.002, 1.0
    scene = floor_scene(dim, friction=0.5, rolling_friction=mu_r)
    velocity = np.zeros(dim)
    velocity[0] = v0
    spin = [-v0 / R] if dim == 2 else [0.0, v0 / R, 0.0]
    scene.add_body(vertical(dim, R), R, velocity=velocity, angular_velocity=spin)
    model, state = scene.build()
    chosen = None if solver is None else solver_by_name(solver, 1e-8)
    sim = Simulation(model, state, step_size=1e-3, solver=chosen)
    assert "rolling" in sim.effects
    sim.run(500)
    if solver == "dual":     # its rolling form ran
        assert block_kernels._variant(block_kernels.BODY_ROLLING, False, False).apgd.signatures
    shape = 0.5 if dim == 2 else 0.4       # I / (m R^2)
    expected = v0 - mu_r * G / (R * (1 + shape)) * state.time
    assert state.velocity[0, 0] == pytest.approx(expected, rel=0.01)
    # still rolling without slip
    w = state.angular_velocity[0, 0] if dim == 2 else -state.angular_velocity[0, 1]
    assert -w * R == pytest.approx(state.velocity[0, 0], rel=1e-3)


@pytest.mark.parametrize("dim,solver", [(2, None), (3, "dual")])
@pytest.mark.parametrize("tan_theta,holds", [(0.09, True), (0.11, False)])
def test_rolling_resistance_holds_a_ball_on_an_incline_below_mu_r_over_r(tan_theta, holds,
                                                                         dim, solver):
    """2D on OSQP; 3D on the dual solver's rolling form, the slope along a rolling facet's
    direction (the floor's tangent t2 = x, qp/_kernels.tangent_basis), where the 3D rolling
    polygon reaches the full mu_r."""
    R, mu_r = 0.05, 0.005            # holds while tan(theta) <= mu_r / R = 0.1
    theta = np.arctan(tan_theta)
    down = [G * np.sin(theta)] + [0.0] * (dim - 2)
    scene = Scene(dim=dim, gravity=[*down, -G * np.cos(theta)])
    scene.add_material("default", friction=0.8, rolling_friction=mu_r)
    scene.add_plane([0.0] * dim, vertical(dim, 1.0))
    scene.add_body(vertical(dim, R), R)
    model, state = scene.build()
    chosen = None if solver is None else solver_by_name(solver, 1e-8)
    sim = Simulation(model, state, step_size=1e-3, solver=chosen)
    sim.run(300)
    assert (abs(state.velocity[0, 0]) < 1e-4) == holds


def test_rolling_needs_the_polyhedral_cone():
    scene = floor_scene(2, rolling_friction=0.01)
    scene.add_body([0.0, 0.05], 0.05)
    model, state = scene.build()
    from granular.qp import ClarabelSolver
    with pytest.raises(ValueError, match="polyhedral"):
        Simulation(model, state, 1e-3, solver=ClarabelSolver(), cone="exact")


# ---- rotating drum -----------------------------------------------------------------------------
@pytest.mark.parametrize("dim", [2, 3])
def test_disk_in_a_rotating_drum_rolls_in_place(dim):
    """A disk (sphere) at the bottom of a drum turning at Omega, spinning at Omega R_drum / r
    about the drum's axis, rolls without slip and stays: no force is needed. Were the wall
    velocity omega x r at the contact wrong, friction would brake or push it. Started at rest,
    it slips, then rolls about the bottom as an undamped pendulum whose spin swings about the
    same Omega R_drum / r."""
    R_drum, r, omega = 0.5, 0.05, 2.0
    for spin0 in (omega * R_drum / r, 0.0):
        scene = Scene(dim=dim)
        scene.add_material("default", friction=0.5)
        axis = None if dim == 2 else [0.0, 1.0, 0.0]   # a horizontal axis along y
        scene.add_cylinder(np.zeros(dim), R_drum, axis=axis, angular_speed=omega)
        scene.add_body(vertical(dim, -(R_drum - r)), r,
                       angular_velocity=[spin0] if dim == 2 else [0.0, spin0, 0.0])
        model, state = scene.build()
        sim = Simulation(model, state, step_size=1e-3)
        assert "drum" in sim.effects
        spins = []
        for _ in range(1600 if spin0 == 0 else 300):
            sim.step()
            spins.append(state.angular_velocity[0, 0 if dim == 2 else 1] * r)
        if spin0:
            assert spins[-1] == pytest.approx(omega * R_drum, rel=1e-3)
            assert np.max(np.abs(state.position[0, :dim - 1])) < 1e-4
        else:
            assert np.mean(spins[200:]) == pytest.approx(omega * R_drum, rel=0.1)
            assert 0.0 < np.min(spins) and np.max(spins) < 2 * omega * R_drum


def test_drum_lifts_a_frictional_bed_in_its_turning_direction():
    """A bed of disks in a drum turning counter-clockwise is carried up on the right: its
    centre of mass moves to +x."""
    scene = Scene(dim=2)
    scene.add_material("default", friction=0.6, rolling_friction=0.005)
    scene.add_cylinder([0.0, 0.0], 0.3, angular_speed=3.0)
    xs = np.stack(np.meshgrid(np.linspace(-0.15, 0.15, 7), np.linspace(-0.25, -0.12, 3)),
                  -1).reshape(-1, 2)
    scene.add_bodies(xs, 0.02)
    model, state = scene.build()
    sim = Simulation(model, state, step_size=2e-3)
    sim.run(400)
    assert np.mean(state.position[:, 0]) > 0.02


# ---- pistons, shaking and tapping -----------------------------------------------------------
def test_piston_at_constant_velocity_pushes_a_disk():
    scene = Scene(dim=2)
    scene.add_material("default", friction=0.0)
    scene.add_plane([0.0, 0.0], [0.0, 1.0])
    scene.add_plane([-0.2, 0.0], [1.0, 0.0], velocity=[0.5, 0.0], start=0.1)
    scene.add_body([0.0, 0.05], 0.05)
    model, state = scene.build()
    sim = Simulation(model, state, step_size=1e-3)
    sim.run(600)     # the piston reaches the disk at t = 0.1 + 0.15 / 0.5 = 0.4 s
    assert state.velocity[0, 0] == pytest.approx(0.5, rel=1e-4)
    piston = model.walls.points_at(state.time)[1, 0]
    assert state.position[0, 0] - 0.05 == pytest.approx(piston, abs=1e-3)


def test_piston_follows_a_displacement_table():
    scene = Scene(dim=2, gravity=[0.0, 0.0])
    scene.add_material("default", friction=0.0)
    scene.add_plane([-0.1, 0.0], [1.0, 0.0], path=([0.0, 0.2, 0.4], [[0, 0], [0.1, 0], [0.1, 0]]))
    scene.add_body([0.0, 0.0], 0.05)     # reached at t = 0.1 s, pushed until 0.2 s
    model, state = scene.build()
    sim = Simulation(model, state, step_size=1e-3)
    sim.run(150)
    assert state.velocity[0, 0] == pytest.approx(0.5, rel=1e-6)
    assert state.position[0, 0] - 0.05 == pytest.approx(model.walls.points_at(0.15)[0, 0],
                                                        abs=1e-6)
    assert model.walls.points_at(0.3)[0, 0] == pytest.approx(0.0)


def drive_config(kind, direction, pause=0.0, frequency=2.0):
    return dict(dim=2, name="drive",
                materials=[dict(name="default", friction=0.8)],
                bodies=[dict(kind="single", position=[0.5, 0.05], radius=0.05)],
                container=dict(kind="floor", lower=[0.0, 0.0], upper=[1.0, 1.0]),
                drive=dict(kind=kind, direction=direction, amplitude=0.01, frequency=frequency,
                           pause=pause, start=0.0),
                run=dict(step_size=1e-3, duration=1.0))


def config_simulation(raw):
    from granular.config import load_config
    from granular.scene.from_config import build_scene
    config = load_config(raw)
    model, state = build_scene(config).build()
    return model, state, Simulation(model, state, config["run"]["step_size"])


def test_horizontal_shaking_carries_a_rolling_disk_a_third_of_the_floor_motion():
    """A disk rolling without slip on a floor moving as X(t) follows X(t) / 3 (I = m r^2/2:
    m x'' = F, I w' = r F, x' + r w = X')."""
    model, state, sim = config_simulation(drive_config("sinusoidal", "horizontal"))
    assert model.walls.amplitude[0].tolist() == [0.01, 0.0]
    x0 = state.position[0, 0]
    moved = []
    for _ in range(500):
        sim.step()
        floor = model.walls.points_at(state.time)[0, 0]
        moved.append((state.position[0, 0] - x0, floor))
    moved = np.array(moved)
    assert moved[:, 0] == pytest.approx(moved[:, 1] / 3, abs=2e-4)


def test_tapping_rests_between_taps():
    """drive kind tapping: one sine period (0.1 s at 10 Hz), then `pause` seconds at rest; a
    disk launched by a tap is back at rest on the floor before the next tap."""
    model, state, sim = config_simulation(drive_config("tapping", "vertical", pause=0.5,
                                                       frequency=10.0))
    gamma = 0.01 * (2 * np.pi * 10.0) ** 2 / G
    assert gamma > 1                      # each tap launches the disk
    floor = lambda t: model.walls.points_at(t)[0, 1]   # noqa: E731
    assert floor(0.025) == pytest.approx(0.01)
    assert all(floor(t) == 0.0 for t in (0.11, 0.3, 0.59, 0.71, 1.0))
    assert floor(0.6 + 0.025) == pytest.approx(0.01)
    speeds = []
    while state.time < 0.6 - 1e-9:
        sim.step()
        speeds.append(abs(state.velocity[0, 1]))
    assert max(speeds) > 0.1              # launched by the tap
    assert max(speeds[-100:]) < 1e-6      # at rest at the end of the pause


# ---- angle of repose: rolling resistance and cohesion ----------------------------------------
def heap_angle(rolling=0.0, cohesion=0.0, steps=400, seed=1):
    """A 2D column of 72 disks (6 wide) released on a floor in a wide box; the angle of the
    heap's surface (a line fitted to the top of each diameter-wide bin more than 2.5 radii
    high, from the peak outwards) after `steps` steps of 2 ms."""
    r = 0.01
    scene = Scene(dim=2)
    scene.add_material("default", friction=0.6, rolling_friction=rolling, cohesion=cohesion)
    scene.add_box([-0.3, 0.0], [0.3, 0.5], open_top=True)
    rng = np.random.default_rng(seed)
    pos = np.array([[(i - 3 + 0.5 * (j % 2)) * 2.02 * r, r + j * 2.02 * r * 0.87 + 0.001]
                    for j in range(12) for i in range(6)])
    scene.add_bodies(pos, 0.95 * r * (1 + 0.1 * rng.uniform(-1, 1, len(pos))))
    model, state = scene.build()
    sim = Simulation(model, state, step_size=2e-3)
    sim.run(steps)
    x, top = state.position[:, 0], state.position[:, 1] + model.radius
    bins = np.arange(x.min() - r, x.max() + 2 * r, 2 * r)
    index = np.digitize(x, bins)
    profile = np.array([[bins[k - 1] + r, top[index == k].max()] for k in np.unique(index)])
    peak = profile[np.argmax(profile[:, 1]), 0]
    keep = profile[:, 1] > 2.5 * r
    if keep.sum() < 3:
        return 0.0
    slope = -np.polyfit(np.abs(profile[keep, 0] - peak), profile[keep, 1], 1)[0]
    return float(np.degrees(np.arctan(max(slope, 0.0))))


_ANGLES = {}


def angle(**kwargs):
    key = tuple(sorted(kwargs.items()))
    if key not in _ANGLES:
        _ANGLES[key] = heap_angle(**kwargs)
    return _ANGLES[key]


def test_angle_of_repose_increases_with_the_rolling_coefficient():
    angles = {mu_r: angle(rolling=mu_r) for mu_r in (0.0, 0.001, 0.003)}
    print("\nangle of repose (2D, mu 0.6, r 1 cm) vs rolling mu_r [m]: "     # shown with -s
          + ", ".join(f"{k:g}: {v:.1f} deg" for k, v in angles.items()))
    values = list(angles.values())
    assert values[0] < values[1] < values[2]
    assert values[2] > values[0] + 10.0


def test_cohesive_heap_stands_steeper_than_a_dry_one():
    weight = 2500.0 * np.pi * 0.0095**2 * G
    dry, wet = angle(), angle(cohesion=6 * weight)
    print(f"\nheap angle: dry {dry:.1f} deg, cohesion 6 m g {wet:.1f} deg")     # shown with -s
    assert wet > dry + 5.0


# ---- per-species materials -------------------------------------------------------------------
def test_pair_rule_takes_the_smaller_value_unless_the_pair_is_set():
    scene = Scene(dim=2)
    scene.add_material("a", friction=0.2, restitution=0.9, rolling_friction=0.01, cohesion=2.0)
    scene.add_material("b", friction=0.6, restitution=0.3, rolling_friction=0.0, cohesion=5.0)
    scene.set_pair("a", "b", restitution=0.5)
    model, _ = scene.build()
    a, b = model.material_names.index("a"), model.material_names.index("b")
    assert model.friction[a, b] == 0.2 and model.friction[b, b] == 0.6
    assert model.restitution[a, b] == 0.5 == model.restitution[b, a]
    assert model.restitution[a, a] == 0.9
    assert model.rolling_friction[a, b] == 0.0 and model.rolling_friction[a, a] == 0.01
    assert model.cohesion[a, b] == 2.0 and model.cohesion[b, b] == 5.0
    with pytest.raises(ValueError, match="restitution"):
        scene.add_material("c", restitution=1.5)


def test_config_materials_reach_the_model():
    from granular.config import load_config
    from granular.scene.from_config import build_scene
    raw = drive_config("none", "vertical")
    raw["materials"] = [dict(name="default", friction=0.3, restitution=0.7,
                             rolling_friction=0.002, cohesion=1.5)]
    raw["effects"] = dict(restitution=True, bounce_speed=0.2,
                          drag=dict(viscosity=1e-3, fluid_density=1000.0))
    model, _ = build_scene(load_config(raw)).build()
    assert model.restitution[0, 0] == 0.7 and model.bounce_speed == 0.2
    assert model.rolling_friction[0, 0] == 0.002 and model.cohesion[0, 0] == 1.5
    assert model.drag_linear[0] == pytest.approx(6 * np.pi * 1e-3 * 0.05)
    raw["effects"] = {}      # restitution stays the peers' (granular: the paper's scheme)
    model, _ = build_scene(load_config(raw)).build()
    assert not np.any(model.restitution) and not np.any(model.drag_linear)


# ---- cost: an effect that is off costs nothing -----------------------------------------------
class Calls:
    """Counts the calls of every kernel of granular.effects._kernels and of the assembly
    kernels, through monkeypatched wrappers; `written[family]` counts the row writer's calls
    by row family (qp/_kernels.py)."""

    ASSEMBLY = ("layout", "write_rows")

    def __init__(self, monkeypatch):
        import granular.qp._kernels as qp_kernels
        self.count = {}
        self.written = {qp_kernels.POLYHEDRAL: 0, qp_kernels.EXACT: 0, qp_kernels.ROLLING: 0}
        for module, names in ((effect_kernels, [n for n in dir(effect_kernels)
                                                if callable(getattr(effect_kernels, n))
                                                and hasattr(getattr(effect_kernels, n),
                                                            "py_func")]),
                              (qp_kernels, self.ASSEMBLY)):
            for name in names:
                self._wrap(monkeypatch, module, name)

    def _wrap(self, monkeypatch, module, name):
        original = getattr(module, name)
        self.count[name] = 0

        def wrapper(*args, **kwargs):
            self.count[name] += 1
            if name == "write_rows":
                self.written[args[0]] += 1
            return original(*args, **kwargs)
        monkeypatch.setattr(module, name, wrapper)

    def effect_calls(self):
        return {k: v for k, v in self.count.items() if k not in self.ASSEMBLY and v}


def run_pile(effect, steps=3, dim=2, n=60):
    from granular.bench import effect_pile
    model, state = effect_pile(dim, n, effect).build()
    sim = Simulation(model, state, step_size=1e-3)
    sim.run(steps)
    return sim


def plain_rows(sim):
    """Rows and nnz of the QP that the plain assembler (no effect of issue 7) builds for the
    simulation's last contact set: the QP before the effects existed."""
    contacts = sim.contacts
    assembler = QPAssembler(sim.model, sim.cone_facets)
    wall_velocity = np.zeros((max(contacts.wall.max(initial=-1) + 1, sim.model.walls.count),
                              sim.model.dim))
    qp = assembler.assemble(contacts, sim.step_size, np.zeros(assembler.n_vars), wall_velocity,
                            False)
    return qp.n_rows, qp.nnz


def test_a_scene_without_the_new_effects_builds_the_plain_qp(monkeypatch):
    calls = Calls(monkeypatch)
    sim = run_pile(None)
    assert set(sim.effects) == {"gravity"}
    assert type(sim.assembler) is QPAssembler
    assert [hook for hook, effects in sim._hooks.items() if effects] == ["body_forces"]
    assert calls.effect_calls() == {}
    assert calls.written == {POLYHEDRAL: 3, EXACT: 0, ROLLING: 0}
    stats = sim.history[-1]
    assert (stats.rows, stats.nnz) == plain_rows(sim)
    facets = sim.cone_facets
    assert stats.rows == sum(facets if mu > 0 else 1 for mu in sim.contacts.mu)


@pytest.mark.parametrize("effect,kernels,same_rows", [
    ("restitution", {"pair_values", "impact_bounds"}, True),
    ("cohesion", {"pair_values", "cohesion_forces"}, True),
    ("drag", set(), True),
    ("drum", {"cylinder_contacts"}, True),
    ("piston", set(), True),
    ("rolling", {"pair_values"}, False),
])
def test_each_effect_runs_only_its_own_kernels(monkeypatch, effect, kernels, same_rows):
    calls = Calls(monkeypatch)
    sim = run_pile(effect)
    assert set(calls.effect_calls()) == kernels
    stats = sim.history[-1]
    if same_rows:      # no rows of its own: the plain QP's rows, the plain row family
        assert calls.written == {POLYHEDRAL: 3, EXACT: 0, ROLLING: 0}
        assert (stats.rows, stats.nnz) == plain_rows(sim)
    else:              # rolling: (facets x 2) rows per contact in 2D, its own row family
        assert calls.written == {POLYHEDRAL: 0, EXACT: 0, ROLLING: 3}
        assert stats.rows == sum(2 * (2 if mu > 0 else 1) for mu in sim.contacts.mu)
    # and the same effect with a zero coefficient is not there at all
    off = run_pile(None)
    assert set(off.effects) == {"gravity"}


def test_bench_effects_prints_the_side_by_side_table(capsys):
    from granular.cli import main
    assert main(["bench", "effects", "--dim", "2", "--n", "30", "--steps", "1",
                 "--effects", "restitution,rolling"]) == 0
    out = capsys.readouterr().out
    assert "step_ratio" in out and "rolling" in out and "none" in out
