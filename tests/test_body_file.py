"""`kind: file` body groups: a run started from a CSV, a LIGGGHTS data file or a frame of a
trajectory.h5 begins at exactly the file's bodies, and the peers are handed the same ones."""
from __future__ import annotations

import numpy as np
import pytest

from granular import driver
from granular.config import ConfigError, load_config
from granular.io.hdf5 import read_trajectory
from granular.peers import liggghts
from granular.peers.scene import peer_scene
from granular.scene.from_file import read_bodies, write_csv

BOX = dict(kind="box", lower=[0.0, 0.0, 0.0], upper=[0.04, 0.04, 0.1])


def file_config(path, **group):
    return dict(dim=3, name="from_file", bodies=[dict(kind="file", file=dict(path=str(path)),
                                                      **group)],
                container=BOX, run=dict(step_size=0.002, duration=0.004),
                output=dict(frame_interval=0.002, vtk=False, plots=False))


def loose_bodies(n=12, seed=3):
    """Spheres of non-round radii at non-round, non-overlapping places inside BOX."""
    rng = np.random.default_rng(seed)
    radius = 0.003 + 0.001 * rng.random(n)
    k = np.arange(n)
    position = np.column_stack([0.006 + 0.0095 * (k % 3), 0.006 + 0.0095 * (k // 3 % 3),
                                0.005 + 0.0095 * (k // 9)]) + 1e-4 * rng.random((n, 3))
    velocity = 0.01 * rng.standard_normal((n, 3))
    return position, radius, velocity


def first_frame(config, out):
    driver.run(config, out, quiet=True)
    t = read_trajectory(out)
    return t.position[0], t.velocity[0], t.radius


def test_a_run_from_a_csv_starts_at_exactly_its_bodies(tmp_path):
    position, radius, velocity = loose_bodies()
    path = write_csv(tmp_path / "bed.csv", position, radius, velocity)
    x, v, r = first_frame(file_config(path), tmp_path / "run")
    assert np.array_equal(x, position) and np.array_equal(r, radius)
    assert np.array_equal(v, velocity)
    assert np.array_equal(peer_scene(load_config(file_config(path))).position, position)


def test_a_csv_without_radii_takes_the_groups_radius_and_columns_in_any_order(tmp_path):
    position, _, _ = loose_bodies()
    path = tmp_path / "centres.csv"
    rows = ["# centres only", "z,x,y"] + [",".join(repr(float(c)) for c in (z, x, y))
                                         for x, y, z in position]
    path.write_text("\n".join(rows) + "\n")
    config = load_config(file_config(path, radius=0.003))
    assert config["bodies"][0]["count"] == len(position)
    scene = peer_scene(config)
    assert np.array_equal(scene.position, position) and np.all(scene.radius == 0.003)


def liggghts_data(position, radius, velocity, ids) -> str:
    """A data file as LIGGGHTS writes one (write_data), atoms in the order of `ids`, with
    image flags and a Velocities section (spins included)."""
    lines = ["LIGGGHTS data file", "", f"{len(ids)} atoms", "1 atom types", "",
             "-0.1 0.2 xlo xhi", "-0.1 0.2 ylo yhi", "-0.1 0.3 zlo zhi", "",
             "Atoms # granular", ""]
    for k in ids:
        x, y, z = position[k]
        lines.append(f"{k + 1} 1 " + " ".join(repr(float(c)) for c in (2 * radius[k], 2500, x, y, z))
                     + " 0 0 0")
    lines += ["", "Velocities", ""]
    for k in ids:
        lines.append(f"{k + 1} " + " ".join(repr(float(c)) for c in velocity[k]) + " 1.5 0 0")
    return "\n".join(lines) + "\n"


def test_a_run_from_a_liggghts_data_file_starts_at_its_atoms_by_id(tmp_path):
    position, radius, velocity = loose_bodies()
    ids = np.random.default_rng(0).permutation(len(radius))
    path = tmp_path / "bed.data"
    path.write_text(liggghts_data(position, radius, velocity, ids))
    x, v, r = first_frame(file_config(path), tmp_path / "run")
    assert np.array_equal(x, position) and np.array_equal(v, velocity)
    assert np.array_equal(r, 0.5 * (2 * radius))      # the file holds diameters
    assert np.all(read_trajectory(tmp_path / "run").angular_velocity[0, :, 0] == 1.5)


def test_the_peers_data_file_reads_back_to_the_same_doubles(tmp_path):
    position, radius, velocity = loose_bodies()
    config = load_config(file_config(write_csv(tmp_path / "bed.csv", position, radius,
                                               velocity)))
    written = liggghts.write_data(peer_scene(config), tmp_path / "bodies.data")
    back = read_bodies(written, "auto", 3)
    assert np.array_equal(back.position, position) and np.array_equal(back.velocity, velocity)


def test_a_run_from_a_trajectory_frame_starts_at_that_frame(tmp_path):
    position, radius, velocity = loose_bodies()
    source = tmp_path / "settle"
    config = file_config(write_csv(tmp_path / "bed.csv", position, radius, velocity))
    config["run"]["duration"] = 0.02
    driver.run(config, source, quiet=True)
    settled = read_trajectory(source)
    assert not np.array_equal(settled.position[2], settled.position[-1])   # they moved
    for frame, k in ((None, -1), (2, 2)):
        chosen = dict(path=str(source / "trajectory.h5")) | (
            {} if frame is None else dict(frame=frame))
        again = file_config("unused")
        again["bodies"][0]["file"] = chosen
        x, v, _ = first_frame(again, tmp_path / f"from-{k}")
        assert np.array_equal(x, settled.position[k])
        assert np.array_equal(v, settled.velocity[k])


@pytest.mark.parametrize("through, refused", [(0.002, False), (0.009, False), (0.02, True)])
def test_a_body_a_little_through_the_floor_starts_and_one_further_through_is_refused(
        tmp_path, through, refused):
    """A frame of a run holds the overlaps its solves left (the settled bed of the test
    above: 3.7e-10 m into the floor): up to 1 % of a body's radius through a wall it starts;
    further through, it would be thrown back at the recovery speed and is refused."""
    position, radius, velocity = loose_bodies()
    position[0, 2] = radius[0] * (1.0 - through)
    config = file_config(write_csv(tmp_path / "bed.csv", position, radius, velocity))
    if refused:
        with pytest.raises(ConfigError, match=r"^bodies\.0\.file\.path: body 0 of the group .* "
                           r"reaches outside the container box .* more than 1% of its radius"):
            driver.run(config, tmp_path / "run", quiet=True)
        return
    x, _, _ = first_frame(config, tmp_path / "run")
    assert x[0, 2] == position[0, 2]


def test_a_relative_path_is_taken_from_the_config_files_directory(tmp_path):
    position, radius, _ = loose_bodies()
    (tmp_path / "beds").mkdir()
    write_csv(tmp_path / "beds" / "bed.csv", position, radius)
    yaml_path = tmp_path / "beds" / "scene.yaml"
    yaml_path.write_text("dim: 3\nbodies:\n  - {kind: file, file: {path: bed.csv}}\n"
                         "container: {kind: box, lower: [0, 0, 0], upper: [0.04, 0.04, 0.1]}\n"
                         "run: {step_size: 0.002, duration: 0.004}\n")
    config = load_config(yaml_path)
    assert config["bodies"][0]["file"]["path"] == str(tmp_path / "beds" / "bed.csv")


@pytest.mark.parametrize("content, name, group, message", [
    (None, "absent.csv", {}, r"^bodies\.0\.file\.path: no file .*absent\.csv"),
    ("x,y,height,radius\n0.01,0.01,0.01,0.003\n", "bed.csv", {},
     r"^bodies\.0\.file\.path: .* has column 'height'; expected a header row naming x,y,z"),
    ("radius\n0.003\n", "bed.csv", {},
     r"^bodies\.0\.file\.path: .* lacks the columns x,y,z"),
    ("x,y,radius\n0.01,0.01,0.003\n", "bed.csv", {},
     r"^bodies\.0\.file\.path: .* has position columns but not z"),
    ("x,y,z,radius\n0.01,0.01,0.01\n", "bed.csv", {},
     r"^bodies\.0\.file\.path: .* every row after the header must hold 4 numbers"),
    ("x,y,z,radius\n0.01,0.01,abc,0.003\n", "bed.csv", {},
     r"^bodies\.0\.file\.path: .* could not convert string to float"),
    ("x,y,z,radius,vx\n0.01,0.01,0.01,0.003,0\n", "bed.csv", {},
     r"^bodies\.0\.file\.path: .* has velocity columns but not vy,vz"),
    ("x,y,z\n0.01,0.01,0.01\n", "bed.csv", {}, r"^bodies\.0\.radius: missing"),
    ("x,y,z,radius\n0.01,0.01,0.01,0.003\n", "bed.csv", dict(radius=0.003),
     r"^bodies\.0\.radius: the file .* gives every body's radius"),
    ("x,y,z,radius\n0.01,0.01,0.01,-0.003\n", "bed.csv", {}, r"radii must be > 0"),
    ("x,y,z,radius\n", "bed.csv", {}, r"holds no bodies"),
    ("0.01 0.01 0.01 0.003\n", "bed.txt", {},
     r"^bodies\.0\.file\.format: 'auto' cannot tell the format of .*bed\.txt.*'csv', "
     r"'liggghts', 'trajectory'"),
    ("title\n\n1 atoms\n\nAtoms\n\n1 1 0.006 2500 0.01 0.01\n", "bed.data", {},
     r"^bodies\.0\.file\.path: .* line 7: Atoms lines of atom_style granular/sphere hold "
     r"7 or 10 values, got 6"),
    ("title\n\n1 atoms\n", "bed.data", {}, r"has no Atoms section"),
    ("x,y,z,radius\n0.01,0.01,0.01,0.003\n", "bed.h5", {}, r"not a readable granular"),
    ("x,y,z,radius\n0.05,0.01,0.01,0.003\n", "bed.csv", {},
     r"^bodies\.0\.file\.path: body 0 of the group .* reaches outside the container"),
])
def test_bad_files_are_refused_naming_the_key(tmp_path, content, name, group, message):
    path = tmp_path / name
    if content is not None:
        path.write_text(content)
    with pytest.raises(ConfigError, match=message):
        peer_scene(load_config(file_config(path, **group)))


def test_a_frame_past_the_trajectorys_end_names_the_frame_key(tmp_path):
    position, radius, _ = loose_bodies()
    driver.run(file_config(write_csv(tmp_path / "bed.csv", position, radius)),
               tmp_path / "run", quiet=True)
    config = file_config(tmp_path / "run" / "trajectory.h5")
    config["bodies"][0]["file"]["frame"] = 99
    with pytest.raises(ConfigError, match=r"^bodies\.0\.file\.frame: frame 99 out of range"):
        load_config(config)
    config["bodies"][0]["file"].update(frame=0, format="csv")
    with pytest.raises(ConfigError, match=r"^bodies\.0\.file\.path: .* is not a text file"):
        load_config(config)
