"""ParaView output: the .vtu frames and the .pvd read back with meshio and pyvista."""
import os
import xml.etree.ElementTree as ElementTree

import numpy as np
import pytest

meshio = pytest.importorskip("meshio")
pv = pytest.importorskip("pyvista")

from granular.io.vtk import VTKWriter, quaternion  # noqa: E402
from granular.scene.builder import Scene  # noqa: E402


def _scene(dim, rng, bodies=12):
    scene = Scene(dim=dim)
    scene.add_material("glass", friction=0.3, density=2.0)
    scene.add_material("steel", friction=0.3, density=7.0)
    lower, upper = np.zeros(dim), np.full(dim, 10.0)
    positions = rng.uniform(2.0, 8.0, (bodies, dim))
    radii = rng.uniform(0.2, 0.5, bodies)
    scene.add_bodies(positions[: bodies // 2], radii[: bodies // 2], material="glass")
    scene.add_bodies(positions[bodies // 2:], radii[bodies // 2:], material="steel")
    scene.add_box(lower, upper, open_top=True, amplitude=np.eye(dim)[-1] * 0.5, frequency=1.0)
    tilted = np.ones(dim) / np.sqrt(dim)
    scene.add_plane(np.zeros(dim), tilted, "glass", group="ramp")
    return scene.build()


def _moved(state, rng, t):
    s = state.copy()
    s.time = t
    s.position += rng.normal(0, 0.1, s.position.shape)
    s.velocity[:] = rng.normal(0, 1, s.velocity.shape)
    s.angular_velocity[:] = rng.normal(0, 1, s.angular_velocity.shape)
    if s.dim == 2:
        s.orientation[:] = rng.uniform(-3, 3, s.orientation.shape)
    else:
        q = rng.normal(size=s.orientation.shape)
        s.orientation[:] = q / np.linalg.norm(q, axis=1, keepdims=True)
    return s


def _write_run(tmp_path, dim, rng, frames=3):
    model, state = _scene(dim, rng)
    times = [0.0, 0.05, 0.1, 0.15, 0.2][:frames]
    states = [_moved(state, rng, t) for t in times]
    writer = VTKWriter(tmp_path, model)
    for t, s in zip(times, states):
        writer.write_frame(t, s, model.walls.points_at(t))
    writer.close()
    return model, states, times, tmp_path / "vtk"


def _pad(a):
    return np.hstack([a, np.zeros((a.shape[0], 3 - a.shape[1]))])


@pytest.mark.parametrize("dim", [2, 3])
def test_meshio_reads_frames(tmp_path, rng, dim):
    model, states, times, vtk = _write_run(tmp_path, dim, rng)
    for k, s in enumerate(states):
        mesh = meshio.read(vtk / f"frame_{k:05d}.vtu")
        assert mesh.points.shape == (model.body_count, 3)
        np.testing.assert_array_equal(mesh.points, _pad(s.position))
        assert mesh.cells[0].type == "vertex" and len(mesh.cells[0].data) == model.body_count
        data = mesh.point_data
        np.testing.assert_array_equal(data["radius"], model.radius)
        np.testing.assert_array_equal(data["velocity"], _pad(s.velocity))
        np.testing.assert_array_equal(data["body_id"], np.arange(model.body_count))
        np.testing.assert_array_equal(data["species"], model.material)
        np.testing.assert_allclose(np.linalg.norm(data["orientation"], axis=1), 1.0)
        if dim == 2:
            np.testing.assert_array_equal(data["angular_velocity"][:, :2], 0.0)
            np.testing.assert_array_equal(data["angular_velocity"][:, 2],
                                          s.angular_velocity[:, 0])
        else:
            np.testing.assert_array_equal(data["angular_velocity"], s.angular_velocity)
            np.testing.assert_array_equal(data["orientation"], s.orientation)


def test_2d_angle_is_rotation_about_z():
    angle = np.array([[0.0], [np.pi / 2], [np.pi]])
    q = quaternion(angle)
    np.testing.assert_allclose(q, [[1, 0, 0, 0], [np.sqrt(0.5), 0, 0, np.sqrt(0.5)],
                                   [0, 0, 0, 1]], atol=1e-15)


@pytest.mark.parametrize("dim", [2, 3])
def test_pyvista_reads_pvd_with_times(tmp_path, rng, dim):
    model, states, times, vtk = _write_run(tmp_path, dim, rng)
    reader = pv.PVDReader(str(vtk / "frames.pvd"))
    assert reader.time_values == pytest.approx(times)
    for t, s in zip(times, states):
        reader.set_active_time_value(t)
        blocks = reader.read()
        bodies, walls = blocks[0], blocks[1]
        np.testing.assert_array_equal(bodies.points, _pad(s.position))
        np.testing.assert_array_equal(bodies["radius"], model.radius)
        np.testing.assert_array_equal(bodies["velocity"], _pad(s.velocity))
        assert walls.n_cells == model.walls.count
        # a Glyph of spheres scaled by radius x 2 (ParaView's recipe) gives the right spheres
        glyphs = bodies.glyph(geom=pv.Sphere(radius=0.5), scale="radius", factor=2.0,
                              orient=False)
        assert glyphs.bounds[1] == pytest.approx(np.max(s.position[:, 0] + model.radius),
                                                 rel=1e-3)


@pytest.mark.parametrize("dim", [2, 3])
def test_walls_are_finite_patches_on_their_planes(tmp_path, rng, dim):
    model, states, times, vtk = _write_run(tmp_path, dim, rng)
    for k, t in enumerate(times):
        walls = pv.read(vtk / f"walls_{k:05d}.vtu")
        cell_type = pv.CellType.LINE if dim == 2 else pv.CellType.QUAD
        assert set(walls.celltypes) == {cell_type}
        points = model.walls.points_at(t)
        for i in range(model.walls.count):
            corners = walls.get_cell(i).points[:, :dim]
            gaps = (corners - points[i]) @ model.walls.normal[i]
            np.testing.assert_allclose(gaps, 0.0, atol=1e-9)      # on the plane
            assert np.ptp(corners, axis=0).max() > 1.0              # of finite size
            np.testing.assert_allclose(walls["normal"][i][:dim], model.walls.normal[i])
        box = [i for i, g in enumerate(model.walls.group) if g == "box"]
        box_points = np.vstack([walls.get_cell(i).points[:, :dim] for i in box])
        floor = points[box[0]]
        # box faces are clipped to the box: nothing outside [0, 10] sideways
        for axis in range(dim - 1):
            assert box_points[:, axis].min() == pytest.approx(floor[axis])
            assert box_points[:, axis].max() == pytest.approx(10.0 + floor[axis])


def test_pvd_lists_each_frame_and_truncate(tmp_path, rng):
    model, states, times, vtk = _write_run(tmp_path, 2, rng, frames=5)
    assert not [p for p in os.listdir(vtk) if p.endswith(".tmp")]
    # the entries appended frame by frame make the file a full rewrite would
    appended = (vtk / "frames.pvd").read_bytes()
    VTKWriter(vtk, model)._write_pvd()
    assert (vtk / "frames.pvd").read_bytes() == appended
    root = ElementTree.parse(vtk / "frames.pvd").getroot()
    parts = [(float(d.get("timestep")), d.get("part"), d.get("file")) for d in root.iter("DataSet")]
    assert parts[:2] == [(0.0, "0", "frame_00000.vtu"), (0.0, "1", "walls_00000.vtu")]
    assert len(parts) == 10
    # resume: a new writer continues the collection after truncating to the checkpoint
    writer = VTKWriter(vtk, model)
    assert writer.frame_count == 5
    writer.truncate(3)
    assert sorted(os.listdir(vtk)) == sorted(
        ["frames.pvd"] + [f"frame_{k:05d}.vtu" for k in range(3)]
        + [f"walls_{k:05d}.vtu" for k in range(3)])
    writer.write_frame(0.3, states[0], model.walls.points_at(0.3))
    reader = pv.PVDReader(str(vtk / "frames.pvd"))
    assert reader.time_values == pytest.approx([0.0, 0.05, 0.1, 0.3])
    assert (vtk / "frame_00003.vtu").exists()


@pytest.mark.parametrize("open_top", [False, True])
def test_box_faces_turn_about_their_inward_normal_and_enclose_the_bodies(open_top, rng):
    """Each face of a 3D box is drawn as a quad in its wall's plane whose right-hand normal
    ((p1 - p0) x (p3 - p0)) is the wall's inward normal, spanning the box (an open top: up
    to the highest body)."""
    from types import SimpleNamespace
    from granular.io.vtk import WallSurfaces
    normals = [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]] + \
        ([] if open_top else [[0, 0, -1]])
    normal = np.array(normals, float)
    lower, upper = np.array([0.0, -1.0, 0.5]), np.array([2.0, 1.0, 3.0])
    points = np.where(normal > 0, lower, 0.0) + np.where(normal < 0, upper, 0.0)
    surfaces = WallSurfaces(SimpleNamespace(normal=normal, group=["box"] * len(normals)), 3)
    position = lower + (upper - lower) * rng.random((50, 3)) * 0.8
    radius = np.full(50, 0.05)
    corners, cells = surfaces.patches(points, position, radius)
    assert cells.shape == (len(normals), 4)
    span_low, span_high = lower.copy(), upper.copy()
    if open_top:
        span_high[2] = (position[:, 2] + radius).max()
    for i, cell in enumerate(cells):
        quad = corners[cell]
        turn = np.cross(quad[1] - quad[0], quad[3] - quad[0])
        assert np.dot(turn, normal[i]) > 0 and np.allclose(np.cross(turn, normal[i]), 0)
        assert np.allclose((quad - points[i]) @ normal[i], 0)      # in the wall's plane
        others = normal[i] == 0
        assert np.allclose(quad.min(axis=0)[others], span_low[others])
        assert np.allclose(quad.max(axis=0)[others], span_high[others])


def test_a_pvd_torn_by_a_kill_keeps_its_whole_entries_and_is_repaired(tmp_path, rng):
    """A kill inside the write that appends a frame's entry can leave the .pvd cut anywhere
    in the entry or the closing tags: the next writer (a resume) keeps every whole entry,
    and its first frame writes a collection ParaView reads again."""
    model, states, times, vtk = _write_run(tmp_path, 3, rng, frames=4)
    whole = (vtk / "frames.pvd").read_bytes()
    last_frame = whole.rindex(b'<DataSet timestep="0.15" group="" part="0"')
    for cut, kept in ((last_frame + 17, 3), (len(whole) - 9, 4)):
        (vtk / "frames.pvd").write_bytes(whole[:cut])
        writer = VTKWriter(vtk, model)
        assert writer.times == pytest.approx(times[:kept])
        writer.truncate(kept)
        writer.write_frame(0.5, states[0], model.walls.points_at(0.5))
        reader = pv.PVDReader(str(vtk / "frames.pvd"))
        assert reader.time_values == pytest.approx(times[:kept] + [0.5])
