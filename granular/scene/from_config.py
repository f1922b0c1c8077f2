"""Builds a Scene from a validated config (granular.config.load_config)."""
from __future__ import annotations

import numpy as np

from ..config.schema import ConfigError
from .builder import Scene
from .from_file import read_bodies
from .generators import lattice_fill, random_pack

G = 9.81


def sample_radii(size: dict, count: int, rng) -> np.ndarray:
    kind = size["distribution"]
    if kind == "mono":
        return np.full(count, size["value"])
    if kind == "bi":
        radii = np.full(count, size["small"])
        n_large = int(round(size["large_fraction"] * count))
        radii[rng.permutation(count)[:n_large]] = size["large"]
        return radii
    if kind == "uniform":
        return rng.uniform(size["min"], size["max"], count)
    radii = size["median"] * np.exp(size["sigma"] * rng.standard_normal(count))
    return np.clip(radii, size["min"] or 0.0, size["max"] or np.inf)


# the share of its radius by which a body may start through a wall of the box
WALL_OVERLAP_SLACK = 0.01


def _check_inside_container(container: dict, positions, radii, key: str, where: str) -> None:
    """A body that starts through a wall of the box would be thrown back in at the recovery
    speed: refused (above an open top is fine: it falls in). An overlap of up to
    WALL_OVERLAP_SLACK of the body's radius is not refused: a frame of a granular run (a
    trajectory.h5 read back as a start) holds the overlaps its solves left, nanometres to a
    few micrometres, which the run pushes apart at once."""
    if container["kind"] != "box":
        return
    lower, upper = np.array(container["lower"]), np.array(container["upper"])
    slack = 1e-9 * np.abs(upper - lower) + WALL_OVERLAP_SLACK * radii[:, None]
    below = positions - radii[:, None] < lower - slack
    above = positions + radii[:, None] > upper + slack
    if container["open_top"]:
        above[:, -1] = False
    outside = np.flatnonzero(np.any(below | above, axis=1))
    if outside.size:
        k = int(outside[0])
        raise ConfigError(f"{key}.{where}: body {k} of the group (centre "
                          f"{positions[k].tolist()}, radius {radii[k]:g}) reaches outside the "
                          f"container box {container['lower']} .. {container['upper']} (by "
                          f"more than {WALL_OVERLAP_SLACK:.0%} of its radius)")


def _placed(group: dict, radii, placed_x, placed_r, rng, key: str) -> np.ndarray:
    """Centres of a generated group (single, lattice, random, pour) clear of earlier bodies."""
    if group["kind"] == "single":
        return np.array([group["position"]])
    lower = np.array(group["region"]["lower"])
    upper = np.array(group["region"]["upper"])
    try:
        if group["kind"] == "lattice":
            return lattice_fill(lower, upper, radii, group["spacing_factor"], placed_x,
                                placed_r, rng)
        return random_pack(lower, upper, radii, rng, obstacles=(placed_x, placed_r))
    except ValueError as error:
        raise ConfigError(f"{key}: {error}") from None


def build_scene(config: dict) -> Scene:
    dim = config["dim"]
    rng = np.random.default_rng(config["run"]["seed"])
    scene = Scene(dim=dim, gravity=config["gravity"])
    effects = config["effects"]
    for material in config["materials"]:
        # a material's restitution is the peers' e; granular's scheme uses it on request
        scene.add_material(material["name"], material["friction"], material["density"],
                           material["restitution"] if effects["restitution"] else 0.0,
                           material["rolling_friction"], material["cohesion"])
    scene.bounce_speed = effects["bounce_speed"]
    scene.cohesion_range = effects["cohesion_range"]
    drag = effects["drag"]
    if drag["viscosity"] > 0 or drag["fluid_density"] > 0:
        scene.set_drag(drag["viscosity"], drag["fluid_density"], drag["drag_coefficient"])
    for pair in config["friction_pairs"]:
        scene.set_friction(pair["a"], pair["b"], pair["friction"])

    placed_x = np.zeros((0, dim))
    placed_r = np.zeros(0)
    for i, group in enumerate(config["bodies"]):
        key = f"bodies.{i}"
        velocity = None if group["velocity"] is None else np.array(group["velocity"])
        spin = None
        if group["kind"] == "file":
            source = group["file"]
            bodies = read_bodies(source["path"], source["format"], dim, source["frame"],
                                 f"{key}.file")
            positions = bodies.position
            radii = bodies.radius if bodies.radius is not None else \
                np.full(bodies.count, group["radius"])
            if velocity is None:
                velocity, spin = bodies.velocity, bodies.angular_velocity
        else:
            radii = sample_radii(group["size"], group["count"], rng)
            positions = _placed(group, radii, placed_x, placed_r, rng, key)
        where = dict(single="position", file="file.path").get(group["kind"], "region")
        _check_inside_container(config["container"], positions, radii, key, where)
        try:            # e.g. a radius so small that the mass or inertia underflows to 0
            scene.add_bodies(positions, radii, velocity, spin, material=group["material"])
        except ValueError as error:
            raise ConfigError(f"{key}: {error}") from None
        placed_x = np.vstack([placed_x, positions])
        placed_r = np.concatenate([placed_r, radii])

    container, drive = config["container"], config["drive"]
    amplitude, frequency, pause, start = np.zeros(dim), 0.0, 0.0, 0.0
    if drive["kind"] != "none":
        frequency = drive["frequency"]
        size = drive["amplitude"]
        if size is None:
            omega = 2 * np.pi * frequency
            size = drive["gamma"] * G / omega / omega  # divided twice: omega^2 may overflow
        amplitude[-1 if drive["direction"] == "vertical" else 0] = size
        pause = drive["pause"] if drive["kind"] == "tapping" else 0.0
        start = drive["start"] if drive["start"] is not None else config["settle"]["duration"]
    if container["kind"] == "box":
        scene.add_box(container["lower"], container["upper"], container["open_top"],
                      container["material"], amplitude, frequency, name="container",
                      pause=pause, start=start)
    elif container["kind"] == "floor":
        up = np.zeros(dim)
        up[-1] = 1.0
        scene.add_plane(container["lower"], up, container["material"], amplitude, frequency,
                        group="container", pause=pause, start=start)
    return scene
