"""Scene building from configs: size distributions, packs, pouring and drives."""
import numpy as np
import pytest

from granular.config import ConfigError, load_config
from granular.scene.from_config import build_scene, sample_radii


def test_size_distributions():
    rng = np.random.default_rng(1)
    mono = sample_radii(dict(distribution="mono", value=0.01), 100, rng)
    assert np.all(mono == 0.01)
    bi = sample_radii(dict(distribution="bi", small=0.01, large=0.03, large_fraction=0.25),
                      200, rng)
    assert set(np.unique(bi)) == {0.01, 0.03} and np.sum(bi == 0.03) == 50
    uniform = sample_radii(dict(distribution="uniform", min=0.01, max=0.02), 5000, rng)
    assert 0.01 <= uniform.min() and uniform.max() <= 0.02
    assert uniform.mean() == pytest.approx(0.015, rel=0.01)
    lognormal = sample_radii(dict(distribution="lognormal", median=0.01, sigma=0.2, min=0.006,
                                  max=0.02), 20000, rng)
    assert np.median(lognormal) == pytest.approx(0.01, rel=0.02)
    assert np.std(np.log(lognormal)) == pytest.approx(0.2, rel=0.05)
    assert lognormal.min() >= 0.006 and lognormal.max() <= 0.02


def scene(bodies, **extra):
    config = {"dim": 2, "bodies": bodies,
              "container": {"kind": "box", "lower": [0, 0], "upper": [1, 2]},
              "run": {"step_size": 0.01, "duration": 1.0}, **extra}
    return build_scene(load_config(config)).build()


def no_overlap(model, state):
    d = np.linalg.norm(state.position[:, None] - state.position[None], axis=2)
    np.fill_diagonal(d, np.inf)
    return np.all(d >= model.radius[:, None] + model.radius[None] - 1e-12)


@pytest.mark.parametrize("kind", ["lattice", "random", "pour"])
def test_packs_avoid_the_intruder_and_each_other_inside_the_region(kind):
    bodies = [{"kind": "single", "position": [0.5, 0.5], "radius": 0.15},
              {"kind": kind, "count": 60,
               "size": {"distribution": "uniform", "min": 0.02, "max": 0.03},
               "region": {"lower": [0, 0], "upper": [1, 1.5]}}]
    model, state = scene(bodies)
    assert model.body_count == 61 and no_overlap(model, state)
    small = state.position[1:]
    r = model.radius[1:, None]
    assert np.all(small - r >= -1e-12) and np.all(small + r <= np.array([1, 1.5]) + 1e-12)


def test_a_region_too_small_is_refused_naming_the_group():
    bodies = [{"kind": "random", "count": 500, "radius": 0.05}]
    with pytest.raises(ConfigError, match=r"^bodies\.0: could not place body"):
        scene(bodies)


def test_drive_starts_after_settling_and_gamma_sets_the_amplitude():
    bodies = [{"kind": "lattice", "count": 10, "radius": 0.05}]
    model, _ = scene(bodies, drive={"kind": "sinusoidal", "gamma": 2.0, "frequency": 5.0},
                     settle={"duration": 0.3})
    walls = model.walls
    amplitude = 2.0 * 9.81 / (2 * np.pi * 5.0) ** 2
    np.testing.assert_allclose(walls.amplitude[:, 1], amplitude)
    assert np.all(walls.start == 0.3)
    np.testing.assert_array_equal(walls.points_at(0.29), walls.point)
    shifted = walls.points_at(0.3 + 0.05)  # a quarter period in: the crest
    np.testing.assert_allclose(shifted[:, 1] - walls.point[:, 1], amplitude)


def test_tapping_rests_between_taps():
    bodies = [{"kind": "lattice", "count": 10, "radius": 0.05}]
    model, _ = scene(bodies, drive={"kind": "tapping", "amplitude": 0.01, "frequency": 10.0,
                                    "pause": 0.4})
    walls = model.walls
    lift = [walls.points_at(t)[0, 1] for t in (0.025, 0.2, 0.45, 0.525)]
    # one period (0.1 s) of motion, 0.4 s at rest, then the next tap
    assert lift[0] == pytest.approx(0.01)
    assert lift[1] == 0.0
    assert lift[2] == 0.0
    assert lift[3] == pytest.approx(0.01)


def test_horizontal_drive_moves_along_the_first_axis():
    bodies = [{"kind": "lattice", "count": 10, "radius": 0.05}]
    model, _ = scene(bodies, drive={"kind": "sinusoidal", "direction": "horizontal",
                                    "amplitude": 0.01, "frequency": 2.0})
    assert np.all(model.walls.amplitude[:, 0] == 0.01)
    assert np.all(model.walls.amplitude[:, 1] == 0.0)


@pytest.mark.parametrize("upper, radii, message", [
    ([1.0, 1.0], [0.0, 0.0], "finite spacing .* got radius 0 m"),
    ([1.0, 1.0], [0.1, float("nan")], "finite spacing"),
    ([1.0, 1.0], [1e308], "finite spacing .* got radius 1e\\+308 m"),
    ([float("inf"), 1.0], [0.1], "region must be finite"),
    ([1e308, 1.0], [0.1], "region must be finite"),
])
def test_a_degenerate_lattice_is_a_clear_error_not_a_numpy_warning(upper, radii, message):
    import warnings
    from granular.scene.generators import lattice_fill
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=message):
            lattice_fill([-1e308 if upper[0] == 1e308 else 0.0, 0.0], upper, radii)


def test_a_lattice_in_a_huge_region_fills_one_row_without_overflow():
    import warnings
    from granular.scene.generators import lattice_fill
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sites = lattice_fill([0.0, 0.0], [1e300, 1.0], np.full(5, 0.1))
    assert sites.shape == (5, 2) and np.all(sites[:, 1] == 0.1)


def test_a_radius_whose_mass_underflows_names_the_body_group():
    from pathlib import Path
    config = load_config(Path(__file__).parents[1] / "configs" / "brazil_nut_2d.yaml",
                         ["bodies.0.radius=1e-132"])
    with pytest.raises(ConfigError, match="^bodies.0: "):
        build_scene(config).build()
