"""Body generators: lattices, random non-overlapping packs, a ready pile for benchmarks."""
from __future__ import annotations

import numpy as np

from .builder import Scene


def lattice_pack(counts, spacing: float, origin=None) -> np.ndarray:
    """Centres of a rectangular lattice, counts = (nx, ny[, nz]); the last axis is vertical."""
    counts = [int(c) for c in counts]
    origin = np.zeros(len(counts)) if origin is None else np.asarray(origin, float)
    axes = [origin[d] + spacing * np.arange(c) for d, c in enumerate(counts)]
    grid = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grid], axis=1)


def random_pack(lower, upper, radii, rng=None, max_attempts: int = 200,
                obstacles=None) -> np.ndarray:
    """Random sequential placement of non-overlapping disks/spheres inside the box
    [lower + r, upper - r], avoiding the bodies `obstacles = (centres, radii)`. Raises
    ValueError if the radii do not fit (too dense for random sequential addition, which jams
    near 55% area / 38% volume fraction)."""
    rng = np.random.default_rng(rng)
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    radii = np.asarray(radii, float)
    order = np.argsort(-radii)  # big ones first, they are the hardest to place
    dim = lower.shape[0]
    n = radii.shape[0]
    fixed_x, fixed_r = obstacles if obstacles is not None else (np.zeros((0, dim)), np.zeros(0))
    cell = 2.0 * max(radii.max() if radii.size else 0.0, 1e-12)
    all_x = np.vstack([np.zeros((n, dim)), np.asarray(fixed_x, float).reshape(-1, dim)])
    all_r = np.concatenate([radii, np.asarray(fixed_r, float)])
    placed = all_x[:n]
    buckets: dict[tuple, list[int]] = {}
    for j in range(n, all_r.shape[0]):
        # an obstacle larger than a cell is entered in every cell it may touch
        lo = np.floor((all_x[j] - all_r[j]) / cell).astype(int)
        hi = np.floor((all_x[j] + all_r[j]) / cell).astype(int)
        for offset in np.ndindex(*(hi - lo + 1)):
            buckets.setdefault(tuple(lo + offset), []).append(j)
    for count, i in enumerate(order):
        r = radii[i]
        lo, hi = lower + r, upper - r
        if np.any(hi < lo):
            raise ValueError(f"a body of radius {r} does not fit in the box")
        for _ in range(max_attempts):
            x = lo + rng.random(dim) * (hi - lo)
            key = tuple(np.floor(x / cell).astype(int))
            ok = True
            for offset in np.ndindex(*([3] * dim)):
                neighbor = tuple(k + o - 1 for k, o in zip(key, offset))
                for j in buckets.get(neighbor, ()):
                    if np.sum((all_x[j] - x) ** 2) < (r + all_r[j]) ** 2:
                        ok = False
                        break
                if not ok:
                    break
            if ok:
                placed[i] = x
                buckets.setdefault(key, []).append(i)
                break
        else:
            raise ValueError(f"could not place body {count + 1} of {n} at random after "
                             f"{max_attempts} attempts: the region is too small for them "
                             f"(enlarge the region or use kind: lattice)")
    return placed.copy()


def lattice_fill(lower, upper, radii, spacing_factor=1.05, obstacles_x=None, obstacles_r=None,
                 rng=None) -> np.ndarray:
    """Centres on a lattice filling the region from its floor (last axis) upwards, rows
    offset by half a spacing (hexagonal in 2D), skipping sites that overlap the obstacles.
    Bodies are assigned to sites in random order so a size mix is spread evenly."""
    rng = np.random.default_rng(rng)
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    radii = np.asarray(radii, float)
    dim = lower.shape[0]
    n = radii.shape[0]
    r_max = radii.max()
    with np.errstate(over="ignore", invalid="ignore"):   # overflow is refused just below
        spacing = 2.0 * r_max * spacing_factor
        extent = upper - lower
    obstacles_x = np.zeros((0, dim)) if obstacles_x is None else np.asarray(obstacles_x)
    obstacles_r = np.zeros(0) if obstacles_r is None else np.asarray(obstacles_r)
    if not (np.all(np.isfinite(radii)) and r_max > 0 and np.isfinite(spacing)):
        raise ValueError(f"a lattice needs a finite spacing 2 r spacing_factor > 0; got "
                         f"radius {r_max:g} m, spacing_factor {spacing_factor:g}")
    if not np.all(np.isfinite(extent)):
        raise ValueError(f"the lattice's region must be finite; got {lower} .. {upper}")
    # no row needs more than n sites: a wider region only leaves them unused
    counts = np.minimum(np.floor((upper[:-1] - lower[:-1] - 2 * r_max) / spacing), n - 1) \
        .astype(int) + 1
    if np.any(counts < 1):
        raise ValueError(f"the region is narrower than one body (diameter {2 * r_max:g} m)")
    sites = []
    layer = 0
    height = lower[-1] + r_max
    while len(sites) < n:
        if height > upper[-1] - r_max:
            raise ValueError(f"only {len(sites)} of {n} bodies fit in the region on a lattice "
                             f"of spacing {spacing:g} m; enlarge the region")
        shift = 0.5 * spacing * (layer % 2)
        for index in np.ndindex(*counts):
            x = lower[:-1] + r_max + shift + spacing * np.array(index)
            if np.any(x > upper[:-1] - r_max):
                continue
            p = np.append(x, height)
            if obstacles_r.size and np.any(np.linalg.norm(obstacles_x - p, axis=1)
                                           < obstacles_r + r_max * spacing_factor):
                continue
            sites.append(p)
        layer += 1
        height += spacing * (np.sqrt(3) / 2 if dim == 2 else 1.0)
    sites = np.array(sites[:n])
    return sites[rng.permutation(n)]


def settled_pile(dim: int, n: int, radius: float = 0.01, polydispersity: float = 0.1,
                 friction: float = 0.5, seed: int = 0) -> Scene:
    """A dense pile of n disks/spheres in a box, ready to settle: a square/cubic lattice
    of spacing 2 * radius (gaps up to 2 * polydispersity * radius), slightly jittered
    sideways, radii uniform in [(1 - polydispersity) r, r]. Every lattice neighbour is within
    the default eps-active range, so the contact count is that of a settled bed."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil((n / 2.0) ** (1.0 / dim))) if dim == 3 else int(np.ceil(np.sqrt(n)))
    # a bed about twice as wide as it is tall
    horizontal = max(1, side if dim == 2 else int(np.ceil(np.sqrt(n / max(1, side // 2)))))
    layers = int(np.ceil(n / horizontal ** (dim - 1)))
    counts = [horizontal] * (dim - 1) + [layers]
    spacing = 2.0 * radius
    centres = lattice_pack(counts, spacing, origin=np.full(dim, radius))[:n]
    radii = radius * (1.0 - polydispersity * rng.random(n))
    jitter = (radius - radii)[:, None] * (2.0 * rng.random((n, dim)) - 1.0)
    jitter[:, -1] = radii - radius  # every body sits on its lattice cell's floor
    scene = Scene(dim=dim)
    scene.add_material("default", friction=friction)
    scene.add_bodies(centres + jitter, radii)
    upper = np.array([horizontal * spacing] * (dim - 1) + [layers * spacing * 1.5])
    scene.add_box(np.zeros(dim), upper, open_top=True)
    return scene
