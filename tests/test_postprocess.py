"""Post-processing from trajectory.h5 alone, on synthetic runs with known answers."""
import sys

import numpy as np
import pytest

h5py = pytest.importorskip("h5py")

import postprocess as pp  # noqa: E402
from granular.cli import main  # noqa: E402
from granular.observables import shake_period  # noqa: E402


def write_trajectory(path, time, position, radius, wall_point, wall_normal, groups,
                     velocity=None, angular_velocity=None, mass=None):
    """The trajectory.h5 layout of docs/design.md ("Contracts")."""
    time = np.asarray(time, float)
    frames, n, dim = position.shape
    rot, ori = (1, 1) if dim == 2 else (3, 4)
    path.mkdir(parents=True, exist_ok=True)
    with h5py.File(path / "trajectory.h5", "w") as f:
        f.attrs.update(dim=dim, h=0.1, epsilon=0.05)
        f["time"] = time
        f["position"] = position
        f["velocity"] = np.zeros_like(position) if velocity is None else velocity
        f["angular_velocity"] = (np.zeros((frames, n, rot)) if angular_velocity is None
                                 else angular_velocity)
        f["orientation"] = np.zeros((frames, n, ori))
        f["radius"] = radius
        f["mass"] = np.ones(n) if mass is None else mass
        walls = f.create_group("walls")
        walls["point"] = wall_point
        walls["normal"] = wall_normal
        walls["group"] = np.array(groups, dtype="S")
        steps = f.create_group("steps")
        steps["time"] = time
        steps["contacts"] = np.arange(frames, dtype=float)
    return path


def box_walls(frames, width, dim, floor=None):
    """Open-top box [0, width]^(dim-1) x [floor, inf): floor, then sides."""
    floor = np.zeros(frames) if floor is None else floor
    normals, points = [], []
    for axis in range(dim):
        for sign in (1, -1):
            if axis == dim - 1 and sign == -1:
                continue
            n = np.zeros(dim)
            n[axis] = sign
            p = np.zeros(dim)
            if sign == -1:
                p[axis] = width
            normals.append(n)
            points.append(p)
    point = np.repeat(np.array(points)[None], frames, axis=0)
    point[:, :, -1] += floor[:, None]
    return point, np.array(normals), ["box"] * len(normals)


def lattice_2d(columns, rows, r):
    x, y = np.meshgrid(r + 2 * r * np.arange(columns), r + 2 * r * np.arange(rows))
    return np.column_stack([x.ravel(), y.ravel()])


@pytest.fixture
def rising_run(tmp_path):
    """A static 2D bed of 10 x 11 disks (r = 0.5, centres at y = 0.5 .. 10.5) in a box that
    moves up and down, and an intruder (r = 1.5) whose height above the floor rises as
    1 + 0.5 t. The bed's surface layer (its top row's centres + r) is at 11.0, which the
    intruder's top 2.5 + 0.5 t reaches at t = 17 s."""
    frames = 41
    time = np.linspace(0.0, 20.0, frames)
    floor = 0.3 * np.sin(2 * np.pi * 0.5 * time)
    bed = lattice_2d(10, 11, 0.5)
    intruder = np.column_stack([np.full(frames, 5.0), 1.0 + 0.5 * time])
    position = np.concatenate([np.repeat(bed[None], frames, axis=0), intruder[:, None]], axis=1)
    position[:, :, 1] += floor[:, None]
    radius = np.append(np.full(len(bed), 0.5), 1.5)
    velocity = np.zeros_like(position)
    velocity[:, -1, 1] = 0.5
    point, normal, groups = box_walls(frames, 10.0, 2, floor)
    return write_trajectory(tmp_path / "rising", time, position, radius, point, normal, groups,
                            velocity=velocity, mass=np.append(np.ones(len(bed)), 9.0))


def test_intruder_height_and_rise_time(rising_run):
    t = pp.load_trajectory(rising_run)
    assert pp.intruder_index(t) == t.body_count - 1
    np.testing.assert_allclose(pp.floor_height(t), 0.3 * np.sin(np.pi * t.time), atol=1e-12)
    np.testing.assert_allclose(pp.intruder_height(t), 1.0 + 0.5 * t.time, atol=1e-12)
    np.testing.assert_allclose(pp.bed_height(t, exclude=t.body_count - 1), 9.5)
    np.testing.assert_allclose(pp.surface_height(t, exclude=t.body_count - 1), 11.0)
    assert pp.rise_time(t) == pytest.approx(17.0)
    # the surface as the mean of every centre + r (5.5 + 0.5): the top reaches 6 at t = 7 s
    assert pp.rise_time(t, fraction=1.0) == pytest.approx(7.0)
    assert pp.rise_time(t, intruder=t.body_count - 2) == pytest.approx(0.0)   # a top-row disk
    translational, rotational = pp.kinetic_energy(t)
    np.testing.assert_allclose(translational, 0.5 * 9.0 * 0.25)
    np.testing.assert_allclose(rotational, 0.0)


def test_rise_time_is_read_from_the_mean_over_a_drive_period(rising_run):
    """An intruder bobbing by 2 with the drive (period 2 s) about the rise of rising_run:
    its top first touches the surface rising to the crest at t = 14.5 s; averaged over a period it
    reaches it at t = 17 s, as the unbobbed one."""
    t = pp.load_trajectory(rising_run)
    time = np.linspace(0.0, 20.0, 801)
    t.time = time
    t.position = np.repeat(t.position[:1], time.size, axis=0)
    t.wall_point = np.repeat(t.wall_point[:1], time.size, axis=0)
    floor = 0.3 * np.sin(np.pi * time)
    t.wall_point[:, :, 1] += floor[:, None] - t.wall_point[0, 0, 1]
    t.position[:, :-1, 1] += (floor - floor[0])[:, None]
    t.position[:, -1, 1] = floor + 1.0 + 0.5 * time + 2.0 * np.sin(np.pi * time)
    assert shake_period(t) == pytest.approx(2.0, rel=0.01)
    assert pp.rise_time(t) == pytest.approx(17.0, abs=0.05)
    unsmoothed = pp.rise_time(t, smooth=False)
    assert 14.0 < unsmoothed < 14.5
    # where 1 + 0.5 t + 2 sin(pi t) + 1.5 first reaches 11, on the way to that crest
    crest = np.linspace(14.0, 14.5, 100001)
    first = crest[np.argmax(2.5 + 0.5 * crest + 2.0 * np.sin(np.pi * crest) >= 11.0)]
    assert unsmoothed == pytest.approx(first, abs=1e-3)


def test_the_drive_period_is_the_recorded_one_where_frames_outpace_the_drive(tmp_path):
    """Frames 0.15 s apart of a 5 Hz shake (6.7 frames a second, under the 10 that the
    frames' own spectrum needs) read as a 1.7 Hz alias: the run records its drive's period,
    and the shakes counted and the means over a shake take that one."""
    from granular import driver
    from scenes import shaken_box_config
    config = shaken_box_config()
    config["run"]["duration"] = 1.5
    config["output"]["frame_interval"] = 0.15
    out = driver.run(config, tmp_path / "run", quiet=True)
    t = pp.load_trajectory(out)
    assert shake_period(t) == pytest.approx(0.2, rel=1e-12)
    t.wall_period = None                   # as a file that does not record it reads
    assert shake_period(t) != pytest.approx(0.2, rel=0.1)
    config["output"]["frame_interval"] = 0.025     # frames fine enough for the spectrum
    fine = pp.load_trajectory(driver.run(config, tmp_path / "fine", quiet=True))
    fine.wall_period = None
    assert shake_period(fine) == pytest.approx(0.2, rel=0.02)


def test_a_mean_over_a_shake_longer_than_the_record_is_the_record_mean():
    """0.3 s of frames of a 2 s shake (a short run of the 2D Brazil nut): each frame's mean
    over the shake is the whole record's, one value a frame."""
    from granular.observables import running_mean
    time = np.arange(21) * 0.015
    values = np.sin(7.0 * time)
    np.testing.assert_allclose(running_mean(values, time, 2.0), values.mean())
    time = np.arange(200) * 0.1                  # 20 frames a period: a sine averages to 0
    mean = running_mean(np.sin(np.pi * time), time, 2.0)
    assert mean.shape == time.shape and np.abs(mean[10:-10]).max() < 1e-12


def test_a_drive_period_is_the_sine_period_plus_the_pause():
    from granular import Scene
    for pause, horizontal in ((0.0, False), (0.3, False), (0.0, True)):
        scene = Scene(dim=2)
        amplitude = [0.01, 0.0] if horizontal else [0.0, 0.01]
        scene.add_box([0, 0], [1, 1], open_top=True, amplitude=amplitude, frequency=4.0,
                      pause=pause)
        scene.add_body([0.5, 0.5], 0.1)
        walls = scene.build()[0].walls
        np.testing.assert_allclose(walls.cycle_periods(), 0.25 + pause)
    scene = Scene(dim=2)
    scene.add_box([0, 0], [1, 1], open_top=True)          # static: no period
    scene.add_body([0.5, 0.5], 0.1)
    assert not np.any(scene.build()[0].walls.cycle_periods())


def test_a_large_intruder_level_with_the_surface_has_surfaced(rising_run):
    """The old criterion (intruder centre at the bed's 90 % centre height, 9.5) misses a large
    intruder whose top is level with the top layer while its centre is lower: r = 2.5 with
    its top at 11.0 has its centre at 8.5."""
    t = pp.load_trajectory(rising_run)
    t.radius[-1] = 2.5
    t.position[:, -1, 1] = pp.floor_height(t) + 8.5
    assert pp.intruder_height(t)[0] < pp.bed_height(t, exclude=t.body_count - 1)[0]
    assert pp.rise_time(t) == pytest.approx(0.0)
    t.position[:, -1, 1] -= 0.2          # 0.2 below the surface: not surfaced
    assert np.isnan(pp.rise_time(t))


def test_never_rises_gives_nan(rising_run):
    t = pp.load_trajectory(rising_run)
    t.position[:, -1, 1] = t.position[0, -1, 1]
    assert np.isnan(pp.rise_time(t))


def test_square_lattice_packing_fraction_is_pi_over_4(tmp_path):
    r = 0.5
    bed = lattice_2d(10, 11, r)
    point, normal, groups = box_walls(1, 10.0, 2)
    run = write_trajectory(tmp_path / "lattice", [0.0], bed[None], np.full(len(bed), r), point,
                           normal, groups)
    t = pp.load_trajectory(run)
    assert pp.packing_fraction(t) == pytest.approx(np.pi / 4, rel=1e-12)
    # any height through a row of centres or between rows gives the same
    for height in (2.0, 5.5, 11.0):
        assert pp.packing_fraction(t, height=height) == pytest.approx(np.pi / 4, rel=1e-12)


def test_cubic_lattice_packing_fraction_is_pi_over_6(tmp_path):
    r, k = 0.5, 6
    grid = r + 2 * r * np.arange(k)
    bed = np.stack(np.meshgrid(grid, grid, grid, indexing="ij"), -1).reshape(-1, 3)
    point, normal, groups = box_walls(1, 2 * r * k, 3)
    run = write_trajectory(tmp_path / "cubic", [0.0], bed[None], np.full(len(bed), r), point,
                           normal, groups)
    t = pp.load_trajectory(run)
    assert pp.packing_fraction(t, height=3.0) == pytest.approx(np.pi / 6, rel=1e-12)
    assert pp.packing_fraction(t, height=2.5) == pytest.approx(np.pi / 6, rel=1e-12)


def test_segregation_index(tmp_path, rng):
    """Large disks all above the small ones: 1; all below: -1; shuffled: about 0."""
    small, large = lattice_2d(10, 6, 0.5), lattice_2d(5, 3, 1.0)
    segregated = np.vstack([small, large + [0.0, 6.0]])
    reversed_ = np.vstack([small + [0.0, 6.0], large])
    radius = np.append(np.full(len(small), 0.5), np.full(len(large), 1.0))
    # a mixed bed: the same sites, radii shuffled over them
    mixed_runs = []
    for _ in range(20):
        order = rng.permutation(len(segregated))
        mixed_runs.append(segregated[order])
    position = np.stack([segregated, reversed_] + mixed_runs)
    point, normal, groups = box_walls(len(position), 10.0, 2)
    run = write_trajectory(tmp_path / "segregation", np.arange(len(position)), position, radius,
                           point, normal, groups)
    t = pp.load_trajectory(run)
    assert pp.size_classes(t.radius).sum() == len(large)
    index = pp.segregation_index(t)
    assert index[0] == pytest.approx(1.0)
    assert index[1] == pytest.approx(-1.0)
    assert abs(index[2:].mean()) < 0.15
    assert np.all(np.abs(index[2:]) < 0.6)


def test_plot_cli_writes_pngs(rising_run, capsys):
    assert main(["plot", str(rising_run)]) == 0
    names = {p.name for p in (rising_run / "plots").iterdir()}
    assert {"intruder_height.png", "kinetic_energy.png", "packing_fraction.png",
            "snapshots.png", "segregation.png", "steps.png"} <= names
    assert "wrote" in capsys.readouterr().out


def test_an_intruder_is_one_body_distinctly_larger_than_the_rest(rng):
    from granular.observables import has_intruder

    bed = rng.uniform(0.002, 0.004, 2000)          # a continuous size distribution
    assert not has_intruder(bed)
    assert has_intruder(np.append(bed, 0.012))     # the Brazil nut's 3x intruder
    assert not has_intruder(np.append(bed, [0.012, 0.012]))      # two of them: a class
    assert not has_intruder(np.array([0.5, 1.5]))  # two bodies are no bed


def test_a_run_without_an_intruder_draws_and_names_none(rising_run, capsys):
    """The rising run's bed alone (equal disks) and a bed of sizes 0.4-0.6 (its largest is
    not an intruder): plots without the intruder's curve or picture (an earlier one of that
    name removed), no red body."""
    from postprocess.draw import SceneBuilder

    t = pp.load_trajectory(rising_run)
    for name, radius in (("equal", np.full(t.body_count - 1, 0.5)),
                         ("spread", np.linspace(0.4, 0.6, t.body_count - 1))):
        point, normal, groups = box_walls(t.frame_count, 10.0, 2, pp.floor_height(t))
        run = write_trajectory(rising_run.parent / name, t.time, t.position[:, :-1], radius,
                               point, normal, groups)
        bed = pp.load_trajectory(run)
        builder = SceneBuilder(bed)
        assert builder.intruder is None and not np.any(builder.kind == 2)
        (run / "plots").mkdir()
        (run / "plots" / "intruder_height.png").write_bytes(b"a picture of an earlier run")
        assert main(["plot", str(run)]) == 0
        names = {p.name for p in (run / "plots").iterdir()}
        assert "overview.png" in names and "intruder_height.png" not in names
    assert "wrote" in capsys.readouterr().out


def test_render_cli_pngs_and_gif(rising_run):
    from PIL import Image

    assert main(["render", str(rising_run), "--frames", "0,-1", "--gif", "--gif-frames",
                 "6"]) == 0
    out = rising_run / "render"
    first, last = Image.open(out / "frame_00000.png"), Image.open(out / "frame_00040.png")
    assert first.size == last.size and first.size[0] > 100
    assert np.any(np.asarray(first) != np.asarray(last))        # the intruder moved
    gif = Image.open(out / "run.gif")
    assert gif.n_frames == 6


def test_render_matplotlib_backend(rising_run):
    from postprocess.render import render

    paths, backend, _ = render(rising_run, frames=[-1], gif=False, backend="matplotlib")
    assert backend == "matplotlib" and paths[0].exists()


def test_cli_refuses_a_directory_without_trajectory(tmp_path, capsys):
    assert main(["plot", str(tmp_path)]) == 2
    assert "trajectory.h5" in capsys.readouterr().err


def test_render_without_pyvista_names_the_viz_extra(rising_run, monkeypatch, capsys):
    import postprocess.render as render_module

    monkeypatch.setitem(sys.modules, "pyvista", None)       # import pyvista raises ImportError
    render_module.pyvista_problem.cache_clear()
    try:
        assert main(["render", str(rising_run), "--frames", "-1", "--backend", "pyvista"]) == 2
        error = capsys.readouterr().err
        assert 'pip install "granular[viz]"' in error and "EGL" not in error
        assert main(["render", str(rising_run), "--frames", "-1"]) == 0
        out = capsys.readouterr().out
        assert "drawn with matplotlib: pyvista is not installed" in out and "viz" in out
    finally:
        render_module.pyvista_problem.cache_clear()


def test_shake_period_is_exact_for_a_record_of_whole_and_half_shakes(rising_run):
    """37.5 shakes of 2 s in 75 s sampled every 0.5 s (the quickstart's frames): the FFT's
    bins alone give 1.97 or 2.03 s; the refined peak gives 2.0 within 0.1%."""
    t = pp.load_trajectory(rising_run)
    for end in (75.0, 76.0, 20.0):
        time = np.arange(0.0, end + 1e-9, 0.5)
        t.time = time
        t.wall_point = np.repeat(t.wall_point[:1], time.size, axis=0)
        t.wall_point[:, :, 1] += 3.0 * np.sin(np.pi * time)[:, None]
        assert shake_period(t) == pytest.approx(2.0, rel=1e-3)
