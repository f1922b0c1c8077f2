"""Issue 6: hard cases stay numerically stable; bad input and faults lose nothing.

Every test is marked `hard`. By default (CI) each runs at a small size; `pytest -m hard --full`
runs the sizes the issue names (10^4 steps for the stacks, 10^4 spheres for the dense pile).
The figures each test prints (`-s`) are the ones quoted in the README's Robustness section.

`pytest -m hard --solver NAME` runs them with another solver than OSQP (tests/conftest.py).
A bound that is about stability (energy never grows, nothing tunnels or explodes, every step
solved or said to be unsolved) is the same for every solver. A bound that is about accuracy
(a penetration, a drift, a speed at rest) was written for OSQP (tolerance 1e-6 on
x = M^(1/2) v, then polished to the exact active set) and Clarabel (1e-8); a solver that
stops at a relative natural-map residual (dual, interior_point, gauss_seidel: qp/solver.py)
promises velocities to tolerance x v_ref, v_ref the step's reference speed (the largest
bound or free-flight approach speed of its rows), so `speed_error(sim, v_ref)` adds that to
the bound, and `overlap_error(sim, v_ref)` to a position bound: h x that, over the share of
an overlap a step undoes (`overlap_recovery`, 0.5 for the dual solver in 3D: the overlaps
its error leaves settle 1 / share deeper). The accuracy bounds thus stay as tight
as they were for OSQP. Where a 3D pile's rows include contacts not yet touching, their
bounds (gap / h, up to the reach / h: `reach_speed`) are its largest, and set v_ref.

The Painleve rod with mu = 5/3 starting in contact is tests/test_paper.py
(test_painleve_rod_high_friction_stays_bounded_and_every_step_is_solved and the sweep over
angles and step sizes); here only the variant sliding INTO contact is added.
"""
from __future__ import annotations

import dataclasses
import errno
import json
import os
import signal
import subprocess
import sys
import time
import warnings

import h5py
import numpy as np
import pytest
import yaml

import granular
from granular import Scene, Simulation, SimulationError, cli, driver
from granular.config import load_config
from granular.scene.from_config import build_scene
from granular.io.hdf5 import TrajectoryWriter, committed_frames, open_trajectory
from granular.paper import PlanarSimulation, PlanarSystem, Plane, bar
from granular.integrate import StepSettings
from granular.qp import QPAssembler, solver_by_name
from granular.qp.osqp_solver import OSQPSettings, OSQPSolver

import scenes

pytestmark = pytest.mark.hard

G = 9.81


def report(name, **figures):
    print(f"\n[hard] {name}: " + ", ".join(f"{k} = {v:.3g}" if isinstance(v, float) else
                                          f"{k} = {v}" for k, v in figures.items()))


def run_checked(sim, steps):
    """Runs `steps` steps; every QP solved, every velocity finite. Returns the stats."""
    sim.run(steps)
    unsolved = [s for s in sim.history if not s.solved]
    assert not unsolved, f"unsolved steps: {[(s.step, s.status) for s in unsolved[:5]]}"
    assert np.all(np.isfinite(sim.state.position)) and np.all(np.isfinite(sim.state.velocity))
    return sim.history


def min_gap(history):
    return min(s.min_gap for s in history)


# solvers whose tolerance holds the velocities to within 1e-6 absolute (OSQP, polished) or
# tighter (Clarabel): the accuracy bounds below were written for them
REFERENCE_SOLVERS = ("osqp", "clarabel")
# solvers that prove a QP infeasible (a Farkas certificate; the dual solver's from its last
# APGD iterate once its first attempt misses); Gauss-Seidel cannot and stops at its sweep cap
# instead, leaving the step unsolved (and said so)
PROVE_INFEASIBILITY = ("osqp", "clarabel", "interior_point", "dual")


def solver_name(sim) -> str:
    return sim.solver.name


def speed_error(sim, v_ref: float) -> float:
    """The velocity error (m/s) the running solver's tolerance allows on a step whose
    reference speed is v_ref: 0 for the reference solvers (the bounds assume them), else
    its relative tolerance x v_ref (module docstring)."""
    if solver_name(sim) in REFERENCE_SOLVERS:
        return 0.0
    solver = getattr(sim.solver, "inner", sim.solver)      # under the Coulomb fixed point
    return float(solver.settings.tolerance) * v_ref


def overlap_error(sim, v_ref: float) -> float:
    """The overlap (m) the running solver's velocity error builds at a contact whose step has
    the reference speed v_ref: h x speed_error, over the share of an overlap a step undoes
    (module docstring)."""
    return sim.step_size * speed_error(sim, v_ref) / sim.settings.overlap_recovery


def reach_speed(history, h: float) -> float:
    """The largest bound a step's rows can have, gap / h of a contact eps-active at the
    step's largest reach (eq. 16): in a pile the largest bound, and so the reference speed a
    relative tolerance is measured against (qp/dual_solver.py: v_ref = max |l|, ...)."""
    return max(s.largest_reach for s in history) / h


def fall_speed(state) -> float:
    """The fastest a body of a settling pile moves: free fall over the pile's height."""
    height = state.position[:, -1]
    return float(np.sqrt(2 * G * (height.max() - height.min())))


# ---- Painleve: high friction sliding into contact --------------------------------------------
@pytest.mark.parametrize("h", [1e-2, 1e-3])
def test_painleve_rod_sliding_into_contact(h):
    """mu = 5/3 > 4/3, the rod at pi/3 falls onto the line while its lower end slides ahead
    at 3 m/s (Painleve's inconsistent configuration, reached by an impact rather than from
    rest in contact): every QP solved, energy never grows, velocities bounded, penetration
    O(h^2)."""
    theta, mu = np.pi / 3, 5.0 / 3.0
    lower_end = 0.05
    centre = (0.0, lower_end + np.sin(theta))
    system = PlanarSystem([bar(2.0, 1.0, centre, theta, (-3.0, -1.0))], [Plane()],
                          friction=mu)
    steps = int(round(1.5 / h))
    run = PlanarSimulation(system, h, "qp", epsilon=1.0).run(steps)
    assert all(i.solved for i in run["info"]) and len(run["info"]) == steps
    energy = np.array([system.energy(q, v) for q, v in zip(run["q"], run["v"])])
    assert np.all(np.diff(energy) <= 1e-9 * abs(energy[0]))
    speed_bound = np.sqrt(2 * energy[0] / system.mass_diagonal.min())
    assert np.abs(run["v"]).max() <= speed_bound
    gaps = np.array([system.contacts(q)[1].min() for q in run["q"]])
    assert gaps.min() > -20.0 * h**2
    report(f"painleve into contact h={h:g}", max_speed=float(np.abs(run["v"]).max()),
           speed_bound=float(speed_bound), penetration=float(-min(gaps.min(), 0.0)),
           energy_lost=float(energy[0] - energy[-1]))


# ---- tall stacks at rest ----------------------------------------------------------------------
R_STACK = 0.05


def column(dim, count=20, r=R_STACK, mu=0.5):
    """`count` disks/spheres stacked in a channel (2D) / square tube (3D) exactly their
    diameter wide. (A free-standing column of disks is an unstable equilibrium: round-off
    grows at about 40/s and it falls, as it would in reality.)"""
    scene = Scene(dim=dim)
    scene.add_material("default", friction=mu, density=1000.0)
    for i in range(count):
        p = np.zeros(dim)
        p[-1] = r + 2 * r * i
        scene.add_body(p, r)
    lower, upper = -np.full(dim, r), np.full(dim, r)
    lower[-1], upper[-1] = 0.0, 2 * r * count + 1.0
    scene.add_box(lower, upper, open_top=True)
    return scene.build()


def pyramid(rows=10, r=R_STACK, mu=0.5):
    """A 2D hexagonal pyramid of `rows` rows (55 disks for 10) between walls touching the
    bottom row's ends."""
    scene = Scene(dim=2)
    scene.add_material("default", friction=mu, density=1000.0)
    for row in range(rows):
        for k in range(rows - row):
            scene.add_body([r + 2 * r * k + r * row, r + row * np.sqrt(3) * r], r)
    scene.add_box([0.0, 0.0], [2 * r * rows, 2 * r * rows + 1.0], open_top=True)
    return scene.build()


@pytest.mark.parametrize("name", ["disks", "spheres", "pyramid"])
def test_tall_stack_stays_at_rest(name, full_size):
    model, state = {"disks": lambda: column(2), "spheres": lambda: column(3),
                    "pyramid": pyramid}[name]()
    steps = 10_000 if full_size else 600
    sim = Simulation(model, state, 1e-3)
    top = int(np.argmax(state.position[:, -1]))
    start = state.position[top].copy()
    energy = []
    sim.run(steps, callback=lambda s, _: energy.append(s.kinetic_energy()))
    assert all(s.solved for s in sim.history)
    drift = float(np.linalg.norm(state.position[top] - start))
    potential_scale = float(model.mass.sum() * G * R_STACK)
    report(f"stack {name} ({model.body_count} bodies, {steps} steps, h=1e-3)",
           top_drift_m=drift, max_kinetic_energy_J=max(energy),
           penetration_m=float(-min(min_gap(sim.history), 0.0)))
    # at rest v_ref is one step's free fall, g h (module docstring)
    error, overlap = speed_error(sim, G * 1e-3), overlap_error(sim, G * 1e-3)
    assert drift < 1e-7 * R_STACK / 0.05 * 10 + model.body_count * overlap  # 1e-6 m
    assert max(energy) < 1e-9 * potential_scale + 0.5 * model.mass.sum() * error**2
    assert min_gap(sim.history) > -1e-7 - overlap


# ---- large mass ratios -----------------------------------------------------------------------
def bed(columns=8, layers=4, r=0.02, mu=0.5):
    """A 2D hexagonal bed between walls touching its even rows: stable under load (a square
    lattice is not: it buckles sideways after ~2 s whatever sits on it)."""
    scene = Scene(dim=2)
    scene.add_material("default", friction=mu, density=1000.0)
    for layer in range(layers):
        shift = layer % 2
        for k in range(columns - shift):
            scene.add_body([r + 2 * r * k + r * shift, r + layer * np.sqrt(3) * r], r)
    scene.add_box([0.0, 0.0], [2 * r * columns, 1.0], open_top=True)
    return scene, float(2 * r + (layers - 1) * np.sqrt(3) * r)


@pytest.mark.parametrize("ratio", [1000.0, 1e-3])
def test_mass_ratio_body_on_a_bed(ratio, full_size):
    """A disk 1000x heavier (or lighter) than the bed's disks rests on a 4-layer hexagonal bed:
    every step solved, no body sinks into another by more than the solver tolerance allows,
    the top body stays put."""
    r = 0.02
    scene, height = bed(r=r)
    light = 1000.0 * np.pi * r**2
    # in the groove of the top row (an even number of layers: the top row is shifted)
    heavy_index = scene.add_body([9 * r, height - r + np.sqrt(3) * r], r,
                                 mass=ratio * light,
                                 inertia=0.5 * ratio * light * r**2)
    model, state = scene.build()
    steps = 3000 if full_size else 400
    sim = Simulation(model, state, 1e-3)
    start = state.position[heavy_index].copy()
    history = run_checked(sim, steps)
    sink = float(start[-1] - state.position[heavy_index, -1])
    speed = float(np.abs(state.velocity).max())
    report(f"mass ratio {ratio:g} on a bed", top_body_sink_m=sink,
           penetration_m=float(-min(min_gap(history), 0.0)), max_speed_end=speed,
           max_iterations=max(s.iterations for s in history))
    # OSQP's tolerance 1e-6 is on x = M^(1/2) v: a light body's velocity is known to
    # 1e-6 / sqrt(m)
    error, overlap = speed_error(sim, G * 1e-3), overlap_error(sim, G * 1e-3)
    assert abs(sink) < 1e-6 + 4 * overlap
    assert speed < 1e-6 / np.sqrt(model.mass.min()) + error
    assert min_gap(history) > -1e-6 * max(ratio, 1.0) ** 0.5 * 1e-2 - overlap


def test_size_ratio_10_intruder_in_a_dense_bed(full_size):
    """A disk of 10x the radius (100x the mass) dropped on a dense polydisperse bed: the
    cell list queries it rather than binning it, every step is solved, it does not sink
    through the bed and the bed does not gain energy."""
    r = 0.01
    columns = 60 if full_size else 30
    layers = 12 if full_size else 6
    scene = Scene(dim=2)
    scene.add_material("default", friction=0.5, density=1000.0)
    rng = np.random.default_rng(1)
    centres = granular.lattice_pack([columns, layers], 2 * r, origin=[r, r])
    scene.add_bodies(centres, r * (1 - 0.1 * rng.random(len(centres))))
    big = 10 * r
    intruder = scene.add_body([columns * r, layers * 2 * r + big + 0.01], big)
    scene.add_box([0, 0], [columns * 2 * r, 2.0], open_top=True)
    model, state = scene.build()
    sim = Simulation(model, state, 1e-3)
    history = run_checked(sim, 1500 if full_size else 500)
    bottom = state.position[intruder, 1] - big
    report(f"10:1 intruder on {model.body_count - 1} disks", intruder_bottom_m=float(bottom),
           bed_top_m=float(layers * 2 * r), penetration_m=float(-min(min_gap(history), 0)),
           kinetic_energy_end_J=sim.kinetic_energy())
    # the square-lattice bed gives way under it (it rearranges, as it would), but the
    # intruder never reaches the floor and nothing gains energy
    assert bottom > 4 * r
    assert min_gap(history) > -1e-6 - overlap_error(sim, np.sqrt(2 * G * 0.01))
    assert sim.kinetic_energy() < 0.05 * model.mass[intruder] * G * big


# ---- dense piles ------------------------------------------------------------------------------
def shake(model, amplitude, frequency, start):
    walls = model.walls
    walls.amplitude[:, -1] = amplitude
    walls.frequency[:] = frequency
    walls.start[:] = start


def test_dense_pile_mu_1_settles_then_shaken(full_size):
    """10^4 spheres at mu = 1 with --full (80 in CI): settle, then shake the box at
    Gamma = 2: every step solved, no penetration beyond 1e-6 r per step, no explosion
    (speeds stay below the box's peak speed plus free fall)."""
    n = 10_000 if full_size else 80
    r = 0.01
    model, state = granular.settled_pile(3, n, radius=r, friction=1.0).build()
    h = 1e-3
    settle, shaking = (300, 500) if full_size else (100, 100)
    frequency = 10.0
    amplitude = 2.0 * G / (2 * np.pi * frequency) ** 2
    shake(model, amplitude, frequency, start=settle * h)
    sim = Simulation(model, state, h)
    history = run_checked(sim, settle)
    settled_energy = sim.kinetic_energy()
    history = run_checked(sim, shaking)
    speed = float(np.linalg.norm(state.velocity, axis=1).max())
    wall_speed = amplitude * 2 * np.pi * frequency
    report(f"dense pile {n} spheres mu=1", kinetic_energy_settled_J=settled_energy,
           max_speed_shaken=speed, wall_peak_speed=wall_speed,
           penetration_m=float(-min(min_gap(history), 0.0)),
           max_iterations=max(s.iterations for s in history))
    v_ref = max(wall_speed + G * h, reach_speed(history, h))
    assert min_gap(history) > -1e-6 * r * 100 - overlap_error(sim, v_ref)
    assert speed < 3 * wall_speed + G * shaking * h


def test_zero_friction_pile_settles_with_one_row_per_contact():
    model, state = granular.settled_pile(3, 200, radius=0.01, friction=0.0).build()
    sim = Simulation(model, state, 1e-3)
    v_ref = fall_speed(state)
    history = run_checked(sim, 200)
    v_ref = max(v_ref, reach_speed(history, 1e-3))
    assert all(s.rows == s.contacts for s in history)
    assert min_gap(history) > -1e-7 - overlap_error(sim, v_ref)
    energy = sim.kinetic_energy()
    report("zero friction pile (200 spheres)", kinetic_energy_end_J=energy,
           penetration_m=float(-min(min_gap(history), 0.0)))


def test_mixed_friction_per_material():
    """Three materials (mu 0, 0.3, 1.2, one pair overridden to 2): every contact gets its
    pair's mu, the pile settles with every step solved."""
    scene = Scene(dim=2)
    for name, mu in (("ice", 0.0), ("glass", 0.3), ("rubber", 1.2)):
        scene.add_material(name, friction=mu, density=1000.0)
    scene.set_friction("glass", "rubber", 2.0)
    r = 0.01
    centres = granular.lattice_pack([20, 9], 2 * r, origin=[r, r])
    for k, name in enumerate(("ice", "glass", "rubber")):
        scene.add_bodies(centres[k::3], r * 0.95, material=name)
    scene.add_box([0, 0], [0.4, 1.0], open_top=True, material="glass")
    model, state = scene.build()
    sim = Simulation(model, state, 1e-3)
    v_ref = fall_speed(state)
    history = run_checked(sim, 300)
    contacts = sim.contacts
    table = model.friction
    other = np.where(contacts.body_b >= 0, model.material[np.maximum(contacts.body_b, 0)],
                     model.walls.material[np.maximum(contacts.wall, 0)])
    np.testing.assert_array_equal(contacts.mu, table[model.material[contacts.body_a], other])
    assert set(np.round(contacts.mu, 6)) >= {0.0, 0.3, 2.0}
    assert min_gap(history) > -1e-7 - overlap_error(sim, v_ref)
    report("mixed mu pile (180 disks)", kinetic_energy_end_J=sim.kinetic_energy())


# ---- deep initial overlap ---------------------------------------------------------------------
def overlapping_scene(dim=2, r=0.05, gravity=True):
    """A pair overlapping by half a radius and a body half a radius into the floor."""
    scene = Scene(dim=dim, gravity=None if gravity else np.zeros(dim))
    scene.add_material("default", friction=0.5, density=1000.0)
    p = np.zeros(dim)
    p[-1] = 0.5
    scene.add_body(p, r)
    p[0] = 1.5 * r
    scene.add_body(p, r)
    p[0], p[-1] = 1.0, 0.5 * r
    scene.add_body(p, r)
    up = np.zeros(dim)
    up[-1] = 1.0
    scene.add_plane(np.zeros(dim), up)
    return scene.build()


@pytest.mark.parametrize("dim", [2, 3])
def test_deep_overlap_separates_at_most_at_the_recovery_speed(dim):
    cap, h, r = 0.2, 1e-3, 0.05
    model, state = overlapping_scene(dim, r, gravity=False)
    sim = Simulation(model, state, h, max_recovery_speed=cap)
    speeds = []
    sim.run(400, callback=lambda s, _: speeds.append(np.linalg.norm(s.state.velocity,
                                                                    axis=1).max()))
    assert all(s.solved for s in sim.history)
    pair_gap = np.linalg.norm(state.position[1] - state.position[0]) - 2 * r
    floor_gap = state.position[2, -1] - r
    # the cap is a bound of the rows: a solver stopping at a relative residual may pass it
    # by its tolerance x v_ref (the cap is the largest bound)
    assert max(speeds) <= cap * (1 + 1e-6) + speed_error(sim, cap)
    assert pair_gap > -1e-9 and floor_gap > -1e-9      # separated within ~0.025/0.2 s
    # uncapped (the paper's eq. 16): the whole overlap in one step, |Phi|/h = 25 m/s
    model, state = overlapping_scene(dim, r, gravity=False)
    free = Simulation(model, state, h, overlap_recovery=1.0)
    free.run(3)
    explosive = float(np.linalg.norm(state.velocity, axis=1).max())
    assert explosive > 0.5 * r / 2 / h
    report(f"deep overlap r/2 {dim}D", max_speed_capped=float(max(speeds)), cap=cap,
           max_speed_uncapped=explosive)


def test_recovery_cap_and_share_are_in_both_kernels():
    """The bounds of eq. (16) and eq. (18) alike (the CSC rows, and the exact cone's sphere
    form): min(-share Phi/h, cap) for Phi < 0, -Phi/h for Phi >= 0."""
    model, state = overlapping_scene(3, 0.05)
    sim = Simulation(model, state, 1e-3)
    sim.step()
    # the floor contact at a gap of 1 mm instead: both signs
    contacts = dataclasses.replace(sim.contacts, gap=sim.contacts.gap * np.array([1.0, -0.04]))
    assert contacts.gap[0] < 0 < contacts.gap[1]
    for cone, facets in (("polyhedral", 8), ("exact", 3)):
        for cap in (None, 0.2):
            for share in (1.0, 0.3):
                assembler = QPAssembler(model, facets, cone, max_recovery_speed=cap,
                                        overlap_recovery=share)
                qp = assembler.assemble(contacts, 1e-3, np.zeros(assembler.n_vars),
                                        np.zeros((model.walls.count, 3)), False)
                gap = contacts.gap
                expected = np.where(gap < 0, -share * gap / 1e-3, -gap / 1e-3)
                if cap is not None:
                    expected = np.minimum(expected, cap)
                np.testing.assert_allclose(qp.lower[qp.row_start[:-1]], expected,
                                           err_msg=f"{cone} cap {cap} share {share}")


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("share", [1.0, 0.5, 0.25])
def test_an_overlap_separates_at_its_share_of_the_recovery_speed(dim, share):
    """overlap_recovery = share: the first step asks that share of each overlap back, so a
    body half a radius into the floor and a pair overlapping by as much separate at share x
    |Phi| / h; without gravity they keep that speed and are apart after 1 / share steps,
    still overlapping by (1 - k share) |Phi| after k < 1 / share steps."""
    h, r = 1e-3, 0.05
    overlap = 0.5 * r
    model, state = overlapping_scene(dim, r, gravity=False)
    sim = Simulation(model, state, h, solver="clarabel", overlap_recovery=share)
    assert sim.settings.overlap_recovery == share
    speed = share * overlap / h
    for k in range(1, round(1 / share) + 1):
        sim.step()
        assert sim.history[-1].solved
        assert state.velocity[2, -1] == pytest.approx(speed, rel=1e-6)
        assert state.velocity[1, 0] - state.velocity[0, 0] == pytest.approx(speed, rel=1e-6)
        left = max(1.0 - k * share, 0.0) * overlap
        pair_gap = np.linalg.norm(state.position[1] - state.position[0]) - 2 * r
        assert state.position[2, -1] - r == pytest.approx(-left, abs=1e-9)
        assert pair_gap == pytest.approx(-left, abs=1e-9)


def test_overlap_recovery_auto_is_half_for_the_3d_dual_solver_and_1_elsewhere():
    """auto_overlap_recovery, as the Simulation resolves it: the dual solver's loose solves in
    3D (without rolling resistance) get 0.5; 2D, the reference solvers, a share given, 1 or
    what was given. Bad shares are refused, naming the field."""
    for dim, solver, asked, share in ((3, "dual", "auto", 0.5), (3, "auto", "auto", 0.5),
                                      (3, "dual", 1.0, 1.0), (3, "clarabel", "auto", 1.0),
                                      (3, "osqp", "auto", 1.0), (2, "dual", "auto", 1.0),
                                      (2, "dual", 0.5, 0.5)):
        model, state = overlapping_scene(dim)
        sim = Simulation(model, state, 1e-3, solver=solver, overlap_recovery=asked)
        assert sim.settings.overlap_recovery == share, (dim, solver, asked)
        assert sim.settings.recovery == (share, np.inf)
    for bad in (0, 0.0, -0.5, 1.5, True, "half", None):
        with pytest.raises(ValueError, match="overlap_recovery"):
            StepSettings(step_size=1e-3, overlap_recovery=bad)


def bad_generator_pack(mu=0.5, r=0.02):
    rng = np.random.default_rng(3)
    scene = Scene(dim=2)
    scene.add_material("default", friction=mu, density=1000.0)
    scene.add_bodies(rng.uniform([r, r], [0.4 - r, 0.3], (80, 2)), r)
    scene.add_box([0, 0], [0.4, 2.0], open_top=True)
    return scene.build()


def test_bad_generator_pack_separates_without_explosion():
    """80 disks dropped at random into a box without any overlap check (overlaps up to
    near-coincidence). The cap bounds each contact's separation rate; a body caught in a
    chain of overlaps against a wall must clear them all, so body speeds compound along the
    chain (measured: 7x the cap), but stay an order of magnitude below the uncapped scheme's
    first step (98 m/s; its second step is an infeasible QP, found after 6e4 OSQP
    iterations, so not repeated here)."""
    r, cap, h = 0.02, 0.5, 1e-3
    model, state = bad_generator_pack(r=r)
    sim = Simulation(model, state, h, max_recovery_speed=cap)
    initial = float(-sim.contact_finder.find(model, state.position, 0.0,
                                             *sim.cell_list.update(state.position, 0.0),
                                             model.walls.point,
                                             np.zeros(model.walls.count)).gap.min())
    speeds = []
    sim.run(1000, callback=lambda s, _: speeds.append(np.linalg.norm(s.state.velocity,
                                                                    axis=1).max()))
    assert all(s.solved for s in sim.history)
    capped = max(speeds[:50])
    assert capped < 10 * cap
    final = min(s.min_gap for s in sim.history[-50:])
    model, state = bad_generator_pack(r=r)
    # the plain scheme's first step (the recheck would solve it again with the contacts
    # its 98 m/s reach, an explosion's worth of them, which OSQP does not finish)
    free = Simulation(model, state, h, recheck_contacts=False)
    free.step()
    uncapped = float(np.linalg.norm(state.velocity, axis=1).max())
    report("bad generator pack (80 disks)", deepest_initial_overlap_m=initial,
           max_speed_capped=float(capped), cap=cap, max_speed_uncapped=uncapped,
           penetration_end_m=float(-min(final, 0.0)))
    assert initial > r / 2 and final > -1e-6 - overlap_error(sim, cap)
    assert uncapped > 5 * capped


# ---- fast impacts ---------------------------------------------------------------------------
@pytest.mark.parametrize("dim", [2, 3])
def test_fast_body_does_not_tunnel_into_a_wall(dim):
    """200 m/s at h = 1e-3 moves 0.2 m per step, 16x eps (a quarter radius of 5 cm): the
    per-step eps = max(eps, h * approach speed) sees the wall in time and the body stops at
    it. With the margin fixed (adaptive_epsilon=False) the wall is seen only once the body
    is 3 cm deep in it, and -Phi/h throws it back at 80 m/s: the test of the test (eq. 16's
    whole overlap a step, overlap_recovery 1, whatever the solver's own share)."""
    r, speed, h = 0.05, 200.0, 1e-3
    results = {}
    for adaptive in (True, False):
        scene = Scene(dim=dim, gravity=np.zeros(dim))
        p = np.zeros(dim)
        p[0] = 0.5 + 0.07
        v = np.zeros(dim)
        v[0] = -speed
        scene.add_body(p, r, velocity=v)
        e = np.zeros(dim)
        e[0] = 1.0
        scene.add_plane(np.zeros(dim), e)
        model, state = scene.build()
        sim = Simulation(model, state, h, adaptive_epsilon=adaptive, overlap_recovery=1.0)
        gaps = []
        sim.run(20, callback=lambda s, _: gaps.append(s.state.position[0, 0] - r))
        results[adaptive] = (min(gaps), float(np.abs(state.velocity).max()))
    penetration_allowed = 1e-9 + overlap_error(sim, speed)
    assert results[True][0] > -penetration_allowed and results[True][1] < 1e-5 * speed
    assert results[False][0] < -0.02 and results[False][1] > 50.0
    report(f"fast impact on a wall {dim}D", speed=speed, eps_over_h=0.0125 / h,
           penetration_adaptive=-results[True][0], penetration_fixed_eps=-results[False][0],
           rebound_fixed_eps=results[False][1])


def test_fast_body_does_not_tunnel_through_another_body():
    r, speed, h = 0.05, 150.0, 1e-3
    scene = Scene(dim=2, gravity=[0, 0])
    scene.add_material("default", friction=0.0, density=1000.0)
    scene.add_body([0.0, 0.0], r, velocity=[speed, 0.0])
    scene.add_body([0.6, 0.0], r)
    model, state = scene.build()
    sim = Simulation(model, state, h)
    history = run_checked(sim, 10)
    assert state.position[1, 0] > state.position[0, 0] + 2 * r - 1e-9
    assert min_gap([s for s in history if s.contacts]) > -1e-9
    # the plastic impact of the scheme: equal masses share the momentum
    np.testing.assert_allclose(state.velocity[:, 0], [speed / 2, speed / 2], rtol=1e-6)
    assert max(s.largest_reach for s in history) >= h * speed
    # with the margin fixed the bullet passes through the target unseen
    model, state = scene.build()
    Simulation(model, state, h, adaptive_epsilon=False).run(10)
    assert state.position[0, 0] > state.position[1, 0] + 2 * r


# ---- step-size extremes ---------------------------------------------------------------------
STEP_SIZES = [1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 0.1, 0.5]


@pytest.mark.parametrize("h", STEP_SIZES)
def test_step_size_extremes_column_rests_and_ball_lands(h):
    """A 5-disk column at rest and a ball dropped from 25 cm onto a floor, from h = 1e-6 to
    h = 0.5 s: every step solved, nothing sinks, the ball comes to rest on the floor."""
    count = 5
    model, state = column(2, count=count)
    sim = Simulation(model, state, h)
    start = state.position.copy()
    run_checked(sim, 200)
    drift = float(np.abs(state.position - start).max())
    # at rest v_ref is the free fall of one step, g h; each of the column's contacts may be
    # off by h x the velocity error
    assert drift < 1e-8 + count * overlap_error(sim, G * h)
    scene = Scene(dim=2)
    scene.add_body([0.0, 0.3], 0.05)
    scene.add_plane([0.0, 0.0], [0.0, 1.0])
    model, state = scene.build()
    sim = Simulation(model, state, h)
    steps = int(min(1.0 / h, 2000))
    history = run_checked(sim, steps)
    impact = np.sqrt(2 * G * 0.25)
    # the landing step's reference speed is its free-flight approach, the impact plus g h
    assert min(s.min_gap for s in history) > -1e-9 - overlap_error(sim, impact + G * h)
    if h * steps >= 0.3:
        resting = speed_error(sim, G * h)
        assert state.position[0, 1] == pytest.approx(0.05, abs=1e-9 + overlap_error(sim, G * h))
        assert abs(state.velocity[0, 1]) < 1e-9 + resting


def test_what_breaks_first_at_large_h_is_the_sliding_lift():
    """What breaks first as h grows is not the solve (above) but the relaxation of the
    cone (paper sec. 5.1, tests/test_paper.py example 2): a body sliding at v_t leaves the
    surface at mu v_t (v_t the contact point's slip), a hop of h mu v_t in the first step,
    which at h = 0.1 s, mu = 0.5 and 5 m/s is 2 radii of a 5 cm disk."""
    mu, r, v0 = 0.5, 0.05, 5.0
    lifts = {}
    for h in (1e-3, 1e-2, 0.1):
        scene = Scene(dim=2)
        scene.add_material("default", friction=mu)
        scene.add_body([0.0, r], r, velocity=[v0, 0.0])
        scene.add_plane([0, 0], [0, 1])
        model, state = scene.build()
        sim = Simulation(model, state, h)
        sim.step()
        lifts[h] = float(state.position[0, 1] - r)
        slip = state.velocity[0, 0] + r * state.angular_velocity[0, 0]  # contact point
        assert lifts[h] == pytest.approx(h * mu * slip, rel=1e-4)
    report("sliding lift of the first step over the radius",
           **{f"h={k:g}": v / r for k, v in lifts.items()})
    assert lifts[0.1] > 1.5 * r and lifts[1e-3] < 0.05 * r


# ---- degenerate geometry --------------------------------------------------------------------
@pytest.mark.parametrize("dim", [2, 3])
def test_coincident_centres_separate_vertically(dim):
    scene = Scene(dim=dim)
    p = np.zeros(dim)
    p[-1] = 0.5
    scene.add_body(p, 0.05)
    scene.add_body(p, 0.05)
    up = np.zeros(dim)
    up[-1] = 1.0
    scene.add_plane(np.zeros(dim), up)
    model, state = scene.build()
    h, cap = 1e-3, 1.0
    sim = Simulation(model, state, h, max_recovery_speed=cap)
    run_checked(sim, 600)
    # defined behaviour: the normal of coincident centres is the vertical, the pair ends
    # stacked on the floor, one on the other
    error = overlap_error(sim, cap)
    np.testing.assert_allclose(np.sort(state.position[:, -1]), [0.05, 0.15],
                               atol=1e-7 + error)
    np.testing.assert_allclose(state.position[:, :-1], 0.0, atol=1e-9 + error)


def test_body_exactly_on_a_wall_stays_exactly():
    scene = Scene(dim=3)
    scene.add_body([0.0, 0.0, 0.05], 0.05)
    scene.add_body([0.3, 0.0, 0.0], 0.0, mass=1.0)      # a point mass on the floor
    scene.add_plane([0, 0, 0], [0, 0, 1])
    model, state = scene.build()
    h = 1e-3
    sim = Simulation(model, state, h)
    run_checked(sim, 100)
    np.testing.assert_allclose(state.position[:, 2], [0.05, 0.0],
                               atol=1e-12 + overlap_error(sim, G * h))


def jammed_column(dim, overlap_fraction, cone):
    """scenes.jammed_column on the dual solver (`auto`), Clarabel as its fallback."""
    model, state = scenes.jammed_column(dim, overlap_fraction)
    return Simulation(model, state, 0.01, cone=cone,
                      solver=solver_by_name("auto", dim=dim, cone=cone, step_size=0.01),
                      fallback_solver="auto")


@pytest.mark.parametrize("dim, cone", [(2, "polyhedral"), (3, "exact")])
def test_a_shallow_wedge_is_solved_without_its_recovery_and_a_deep_one_stops_the_run(dim, cone):
    """A step whose rows the dual solver proves infeasible (its Farkas certificate, after
    its first attempt's budget: no retry, no fallback) is solved again without the overlaps'
    recovery where the deepest overlap is shallow (2e-3 of a radius): solved, its status and a
    warning say so, and the overlap is kept, neither pushed apart nor grown. At 0.2 of a
    radius (past SHALLOW_OVERLAP) the scene itself is wrong and the run stops as before."""
    sim = jammed_column(dim, 2e-3, cone)
    before = sim.state.position.copy()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        stats = sim.step()
    said = [str(w.message) for w in caught]
    assert len(said) == 1, said
    assert "solved without the recovery, the overlaps kept this step" in said[0], said
    assert stats.solved and "overlaps' recovery dropped, infeasible with it" in stats.status
    assert "infeasible: Farkas certificate" in stats.status and sim.fallbacks == 0
    assert stats.iterations < 2 * sim.solver.settings.max_iterations   # the first attempt's
    assert sim.recoveries_dropped == 1
    # to the solve's accuracy over the step: h x tolerance x v_ref (3D's 1e-3 x g h) < 1e-6 m,
    # where the recovery would have undone the 1e-4 m
    gap = np.linalg.norm(sim.state.position[1] - sim.state.position[0]) - 0.1
    assert gap == pytest.approx(-2e-3 * 0.05, abs=2e-6)
    assert np.allclose(sim.state.position, before, atol=2e-6)
    deep = jammed_column(dim, 0.2, cone)
    with pytest.raises(SimulationError, match="cannot all hold.*body 0 with body 1.*20 % of"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            deep.step()


def test_zero_size_and_too_narrow_boxes_are_clear_errors():
    scene = Scene(dim=2)
    with pytest.raises(ValueError, match="must exceed lower corner"):
        scene.add_box([0, 0], [0, 1])
    with pytest.raises(ValueError, match="container.upper"):
        load_config({"dim": 2, "bodies": [{"kind": "single", "position": [0, 0.5],
                                           "radius": 0.1}],
                     "container": {"lower": [0, 0], "upper": [0, 1]},
                     "run": {"step_size": 1e-3, "duration": 0.01}})
    # a box narrower than the body in it: no velocity satisfies both side walls
    scene.add_body([0.0, 0.5], 0.1)
    scene.add_box([-0.05, 0.0], [0.05, 2.0], open_top=True)
    model, state = scene.build()
    sim = Simulation(model, state, 1e-3)
    if sim.solver.name not in PROVE_INFEASIBILITY:
        # the solver stops at its iteration cap: the step is unsolved and says so, and the
        # fallback (Clarabel) proves the rows infeasible, which stops the run
        with pytest.warns(RuntimeWarning, match="QP not solved"):
            assert not sim.step().solved
        model, state = scene.build()
        sim = Simulation(model, state, 1e-3, fallback_solver="auto")
    with pytest.raises(SimulationError, match="cannot all hold.*body 0 with wall"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sim.step()
    assert np.all(np.isfinite(state.position)) and state.position[0, 1] == 0.5


# ---- faults: NaN, leaving the domain --------------------------------------------------------
def small_config(**run):
    return {
        "dim": 2,
        "materials": [{"name": "default", "friction": 0.4, "density": 1.0}],
        "bodies": [{"kind": "lattice", "count": 20, "radius": 0.05}],
        "container": {"kind": "box", "lower": [0, 0], "upper": [1, 2]},
        "run": {"step_size": 0.005, "duration": 0.3, **run},
        "output": {"frame_interval": 0.025, "checkpoint_frames": 2, "vtk": False,
                   "plots": False},
    }


@pytest.mark.parametrize("field, body", [("position", 3), ("angular_velocity", 11),
                                         ("orientation", 0)])
def test_a_non_finite_state_stops_the_step_naming_body_and_field(field, body):
    model, state = build_scene(load_config(small_config())).build()
    sim = Simulation(model, state, step_size=0.005)
    sim.run(2)
    getattr(sim.state, field)[body, -1] = np.inf
    with pytest.raises(SimulationError, match=f"^step 2 .*: body {body} has a non-finite "
                                              f"{field} "):
        sim.step()


def test_nan_stops_the_run_naming_body_and_step_after_checkpoint(tmp_path, monkeypatch):
    original = Simulation.step

    def step(self):
        if self.step_count == 17:
            self.state.velocity[7, 1] = np.nan
        return original(self)

    monkeypatch.setattr(Simulation, "step", step)
    with pytest.raises(SimulationError) as error:
        driver.run(small_config(), tmp_path / "run", quiet=True)
    message = str(error.value)
    assert "step 17" in message and "body 7" in message and "non-finite velocity" in message
    assert "checkpoint of step 17" in message and "\n" not in message
    checkpoint = np.load(tmp_path / "run" / "checkpoint.npz")
    assert int(checkpoint["step_count"]) == 17
    with h5py.File(tmp_path / "run" / "trajectory.h5") as f:
        assert f["steps/contacts"].shape == (17,) and not f.attrs["complete"]
        assert f["time"][-1] == pytest.approx(17 * 0.005)
    assert len((tmp_path / "run" / "log.jsonl").read_text().splitlines()) == 17


def test_body_leaving_the_domain_stops_the_run(tmp_path, capsys):
    """A body shot upwards out of the open box leaves the default domain (the box grown by
    its own size on every side): one line on stderr naming the body and the step, the
    checkpoint holds the last state inside."""
    config = small_config(duration=1.0)
    config["bodies"].append({"kind": "single", "position": [0.5, 1.5], "radius": 0.05,
                             "velocity": [0.0, 30.0]})
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(config))
    code = cli.main(["run", str(path), "--out", str(tmp_path / "run"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 1 and len(err.splitlines()) == 1, err
    assert "body 20 would leave the domain" in err and "step " in err
    resolved = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())
    assert resolved["run"]["domain"] == {"lower": [-1.0, -2.0], "upper": [2.0, 4.0]}
    checkpoint = np.load(tmp_path / "run" / "checkpoint.npz")
    assert checkpoint["position"][20, 1] <= 4.0


# ---- faults: solver trouble -----------------------------------------------------------------
def test_unsolved_osqp_step_falls_back_to_clarabel_and_says_so(tmp_path):
    """OSQP held to 1 iteration (and a retry of 1) cannot solve a settled pile's QP: the
    fallback (Clarabel) does, the step's status says so in log.jsonl and trajectory.h5, a
    warning is raised, and the motion equals the well-solved one."""
    config = small_config(duration=0.05)
    config["run"]["solver"] = {"max_iterations": 1}
    with pytest.warns(RuntimeWarning, match="fallback clarabel"):
        out = driver.run(config, tmp_path / "run", quiet=True)
    records = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    fallback = [r for r in records if "fallback clarabel" in r["status"]]
    assert fallback and all(r["solved"] for r in records)
    reference = driver.run(small_config(duration=0.05), tmp_path / "reference", quiet=True)
    with h5py.File(out / "trajectory.h5") as a, h5py.File(reference / "trajectory.h5") as b:
        np.testing.assert_allclose(a["position"][:], b["position"][:], atol=1e-6)
        assert a.attrs["complete"]
    # without a fallback and with on_unsolved: raise the run stops with a message
    config["run"]["solver"]["fallback"] = "none"
    config["run"]["on_unsolved"] = "raise"
    with pytest.raises(SimulationError, match="QP not solved"):
        driver.run(config, tmp_path / "strict", quiet=True)


def test_fallback_in_the_python_api():
    model, state = granular.settled_pile(2, 40).build()
    weak = OSQPSolver(OSQPSettings(max_iterations=1, retry_factor=1, polish=False))
    sim = Simulation(model, state, 1e-3, solver=weak, fallback_solver="auto",
                     on_unsolved="raise")
    with pytest.warns(RuntimeWarning, match="osqp left the QP unsolved"):
        sim.run(5)
    assert sim.fallbacks >= 1 and all(s.solved for s in sim.history)


# ---- faults: SIGKILL mid-run ----------------------------------------------------------------
def test_sigkill_mid_run_leaves_a_readable_trajectory_and_resume_completes(tmp_path):
    config = small_config(duration=3.0, step_size=0.002)
    config["bodies"][0]["count"] = 60
    config["output"].update(frame_interval=0.01, checkpoint_frames=5)
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(config))
    out = tmp_path / "run"
    process = subprocess.Popen([sys.executable, "-m", "granular.cli", "run", str(path),
                                "--out", str(out), "--quiet"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    log = out / "log.jsonl"
    deadline = time.time() + 120
    try:
        while time.time() < deadline and process.poll() is None:
            if log.exists() and len(log.read_bytes().splitlines()) > 120:
                break
            time.sleep(0.05)
        assert process.poll() is None, process.stderr.read().decode()
        os.kill(process.pid, signal.SIGKILL)
        process.wait(30)
    finally:
        if process.poll() is None:
            process.kill()
    with open_trajectory(out / "trajectory.h5") as f:   # marked as open by the killed writer
        frames = committed_frames(f, verify=True)
        assert frames > 1
        position = f["position"][:frames]
        assert np.all(np.isfinite(position)) and np.all(np.diff(f["time"][:frames]) > 0)
        assert not f.attrs["complete"]
    checkpoint_frames = int(np.load(out / "checkpoint.npz")["frames"])
    assert 1 <= checkpoint_frames <= frames
    assert cli.main(["resume", str(out), "--quiet"]) == 0
    with h5py.File(out / "trajectory.h5", "r") as f:
        assert f.attrs["complete"]
        assert f["time"].shape[0] == 301
        np.testing.assert_allclose(f["time"][:], np.arange(301) * 0.01, atol=1e-9)
        np.testing.assert_array_equal(f["position"][:checkpoint_frames],
                                      position[:checkpoint_frames])
    assert len(log.read_text().splitlines()) == 1500
    report("SIGKILL mid-run", frames_readable_after_kill=frames,
           checkpoint_frames=checkpoint_frames)


# ---- faults: full disk / unwritable output ---------------------------------------------------
@pytest.mark.parametrize("fail_at_frame", [0, 3])
def test_full_disk_is_a_clear_error_and_nothing_is_marked_complete(tmp_path, monkeypatch,
                                                                    capsys, fail_at_frame):
    original = TrajectoryWriter.write_frame

    def write_frame(self, *args):
        if self.frames == fail_at_frame:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return original(self, *args)

    monkeypatch.setattr(TrajectoryWriter, "write_frame", write_frame)
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(small_config(duration=0.1)))
    code = cli.main(["run", str(path), "--out", str(tmp_path / "run"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert "No space left on device" in err
    monkeypatch.undo()
    if fail_at_frame == 0:   # nothing to resume from: the directory is left empty for a rerun
        assert "nothing was kept" in err
        assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [driver.LOCK_NAME]
        return
    assert "incomplete" in err and f"holds {fail_at_frame} frames" in err
    with open_trajectory(tmp_path / "run" / "trajectory.h5") as f:
        assert not f.attrs["complete"] and committed_frames(f) == fail_at_frame


def test_output_directory_that_cannot_be_created_is_refused_before_the_run(tmp_path,
                                                                          capsys):
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(small_config()))
    blocker = tmp_path / "file"
    blocker.write_text("")
    code = cli.main(["run", str(path), "--out", str(blocker / "run"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "cannot write there" in err and len(err.splitlines()) == 1
    assert not (blocker.parent / "run").exists()


# ---- config fuzzing -------------------------------------------------------------------------
from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

from granular.config.schema import Field, ListOf, Section  # noqa: E402
from granular.config.spec import ROOT  # noqa: E402


def field_paths(section, prefix=()):
    for f in section.fields:
        path = (*prefix, f.name)
        if isinstance(f, Field):
            yield path
        elif isinstance(f, Section):
            yield path
            yield from field_paths(f, path)
        elif isinstance(f, ListOf):
            yield path
            yield from field_paths(f.item, (*path, 0))


def fuzz_base():
    config = small_config(duration=0.01)
    config["drive"] = {"kind": "sinusoidal", "gamma": 2.0, "frequency": 5.0}
    return config


PATHS = sorted(set(field_paths(ROOT)), key=str)
WRONG = st.one_of(st.none(), st.booleans(), st.integers(-1000, 1000),
                  st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12),
                  st.lists(st.one_of(st.integers(-5, 5), st.text(max_size=3)), max_size=4),
                  st.dictionaries(st.text(max_size=6), st.integers(), max_size=3))


def set_path(data, path, value):
    node = data
    for part in path[:-1]:
        if isinstance(node, list):
            node = node[part] if part < len(node) else node.append({}) or node[-1]
        else:
            node = node.setdefault(part, {})
            if not isinstance(node, (dict, list)):
                return
    if isinstance(node, list):
        node.append(value)
    elif isinstance(node, dict):
        node[path[-1]] = value


class RunStarted(Exception):
    pass


def check_cli_rejects_or_runs(tmp_path, text, monkeypatch, capsys):
    """`granular run` on `text`: exit 0 (a valid scene; the run is stubbed) or exit 2 with one
    line on stderr that begins with the key at fault, and no run started."""
    started = []
    monkeypatch.setattr(driver, "_advance",
                        lambda config, out, sim, identity, resume, quiet, comm=None:
                        started.append(out) or out)
    # the stubbed run writes no trajectory to draw (output.plots may be drawn as true)
    monkeypatch.setattr(cli.Pictures, "run", staticmethod(lambda out: []))
    path = tmp_path / "fuzz.yaml"
    path.write_text(text)
    out = tmp_path / f"out{len(list(tmp_path.iterdir()))}"
    code = cli.main(["run", str(path), "--out", str(out), "--quiet"])
    captured = capsys.readouterr()
    if code == 0:
        assert started
        return
    err = captured.err.strip()
    assert code == 2, err
    assert not started and not (out / "trajectory.h5").exists()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    # the message begins with the key at fault (a dotted path from a top-level section, or
    # an unknown key, named) or, for text that is not YAML at all, with the file
    keys = tuple(f"granular: {f.name}" for f in ROOT.fields) + (f"granular: {path}",)
    assert err.startswith(keys) or ": unknown key; valid keys here: " in err, err


# derandomize: CI runs the same 200 cases every time, so a failure is reproducible and a
# landing never depends on luck; explore new cases with --hypothesis-seed=random.
FUZZ = settings(max_examples=200, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])


@FUZZ
@given(path=st.sampled_from(PATHS), value=WRONG)
def test_fuzz_wrong_values_name_the_key(tmp_path, monkeypatch, capsys, path, value):
    data = fuzz_base()
    set_path(data, path, value)
    check_cli_rejects_or_runs(tmp_path, yaml.safe_dump(data), monkeypatch, capsys)


@FUZZ
@given(cut=st.integers(0, 10_000), length=st.integers(0, 40), junk=st.text(max_size=8))
def test_fuzz_malformed_yaml_is_one_line(tmp_path, monkeypatch, capsys, cut, length, junk):
    text = yaml.safe_dump(fuzz_base())
    cut = cut % max(len(text), 1)
    check_cli_rejects_or_runs(tmp_path, text[:cut] + junk + text[cut + length:], monkeypatch,
                              capsys)
