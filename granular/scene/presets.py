"""Ready scenes. The 2D Brazil nut follows the paper's sec. 10.2: 200 small disks and one
large, mu = 0.5 everywhere, a vertically shaken box, h = 0.1 s, eps = 0.4."""
from __future__ import annotations

import numpy as np

from .builder import Scene
from .generators import lattice_fill


def brazil_nut_2d(small_count: int = 200, small_radius: float = 0.5, size_ratio: float = 3.0,
                  friction: float = 0.5, width: float = 16.0, amplitude: float = 3.0,
                  frequency: float = 0.5, polydispersity: float = 0.2,
                  seed: int = 0) -> Scene:
    """A box `width` wide with the intruder at the bottom centre under a loose lattice of
    small disks. The box shakes vertically as amplitude * sin(2 pi f t); the defaults give
    Gamma = A (2 pi f)^2 / g = 3.0 and one shake every 20 steps of h = 0.1 s, so the
    paper's 75 s are 37 shakes (its text: the nut surfaces after 30-50). Small radii are
    uniform in [(1 - polydispersity) r, r]: equal disks would freeze into a hexagonal crystal
    in 2D, which shaking barely rearranges."""
    rng = np.random.default_rng(seed)
    big_radius = size_ratio * small_radius
    spacing = 2.05 * small_radius
    per_row = int((width - 2 * small_radius) // spacing) + 1
    big_centre = np.array([width / 2, big_radius])
    sites, y = [], small_radius
    while len(sites) < small_count:
        for k in range(per_row):
            x = small_radius + k * spacing + (0.5 * spacing if len(sites) // per_row % 2 else 0)
            if x > width - small_radius:
                continue
            p = np.array([x, y])
            if np.linalg.norm(p - big_centre) >= big_radius + small_radius * 1.05:
                sites.append(p)
        y += spacing * 0.9
    positions = np.array(sites[:small_count])
    positions[:, 0] += rng.uniform(-0.02, 0.02, small_count) * small_radius
    height = positions[:, 1].max() + 6 * small_radius + amplitude
    scene = Scene(dim=2)
    scene.add_material("default", friction=friction, density=1.0)
    radii = small_radius * (1.0 - polydispersity * rng.random(small_count))
    scene.add_bodies(positions, radii)
    scene.add_body(big_centre, big_radius)
    scene.add_box([0.0, 0.0], [width, height], open_top=True,
                  amplitude=[0.0, amplitude], frequency=frequency)
    return scene


def bed_width(small_count: int, small_radius: float = 0.002) -> float:
    """The shaken bed's box width: ten small diameters at 1000 spheres, growing as
    sqrt(small_count / 1000) so the bed depth stays the same."""
    return 20.0 * small_radius * np.sqrt(small_count / 1000.0)


def shaken_bed(small_count: int = 1000, small_radius: float = 0.002,
               intruder_radius: float = 0.006, friction: float = 0.5, density: float = 2500.0,
               amplitude: float = 0.002, frequency: float = 15.0, settle: float = 0.3,
               polydispersity: float = 0.1, seed: int = 0, tiles: int = 1,
               rolling_friction: float = 0.0) -> Scene:
    """The dense 3D bed of issue 11 (the benchmarks' shaken bed): `small_count` glass spheres
    of radius `small_radius` (radii uniform in [(1 - polydispersity) r, r]) on a loose
    lattice (gaps of 5% of a diameter) over one intruder of `intruder_radius` resting on the
    floor centre, in an open square box ten small diameters wide at 1000 spheres, the width
    growing as sqrt(small_count / 1000) so the bed depth (~9 diameters) stays the same at
    every count. The box rests for `settle` seconds, then shakes vertically as
    amplitude * sin(2 pi f (t - settle)) (defaults: 2 mm at 15 Hz, Gamma = 1.8).
    tiles = k > 1: k x k copies of that bed side by side in one box k times as wide (bodies
    tile by tile, each tile's spheres then its intruder), e.g. 10^5 spheres from 100 beds of
    1000 whose settled state bench.tile_capture copies. rolling_friction: mu_r [m] of every
    pair (effects/rolling.py; the bed then needs the polyhedral cone)."""
    rng = np.random.default_rng(seed)
    width = bed_width(small_count, small_radius)
    if width < 2.0 * (intruder_radius + 2.0 * small_radius):
        raise ValueError(f"a bed of {small_count} spheres is {width:g} m wide, too narrow for "
                         f"the intruder (diameter {2 * intruder_radius:g} m) and a sphere on "
                         f"either side; use more spheres or a smaller intruder")
    radii = small_radius * (1.0 - polydispersity * rng.random(small_count))
    intruder = np.array([width / 2, width / 2, intruder_radius])
    # tall enough for the lattice: a layer per (width / spacing)^2 spheres, with room to spare
    per_layer = max(1, int((width - 2 * small_radius) // (2.1 * small_radius)) + 1) ** 2
    height = 2.1 * small_radius * (small_count / per_layer + 4) + 2 * intruder_radius
    lower, upper = np.zeros(3), np.array([width, width, height])
    positions = lattice_fill(lower, upper, radii, spacing_factor=1.05,
                             obstacles_x=intruder[None], obstacles_r=[intruder_radius],
                             rng=rng)
    # sideways jitter inside each site's 5% gap, so the lattice does not fall as a crystal
    positions[:, :2] += (0.04 * small_radius) * (2.0 * rng.random((small_count, 2)) - 1.0)
    positions[:, :2] = np.clip(positions[:, :2], radii[:, None], width - radii[:, None])
    scene = Scene(dim=3)
    scene.add_material("default", friction=friction, density=density,
                       rolling_friction=rolling_friction)
    for i in range(tiles):
        for j in range(tiles):
            offset = np.array([i * width, j * width, 0.0])
            scene.add_bodies(positions + offset, radii)
            scene.add_body(intruder + offset, intruder_radius)
    upper[:2] *= tiles
    scene.add_box(lower, upper + [0.0, 0.0, amplitude], open_top=True,
                  amplitude=[0.0, 0.0, amplitude], frequency=frequency, start=settle)
    return scene
