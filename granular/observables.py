"""Observables of a granular bed, each a plain function of a Trajectory.

Heights are measured along the vertical (last) axis from the floor: the lowest
upward-facing wall (inward normal with vertical component > 0.5) at each frame, or z = 0
when there is none. A body's height is its centre's height.

- intruder_height: the intruder's centre height per frame; the intruder is the largest body
  unless given (has_intruder: whether a run has one, one body 1.5x the next radius).
- bed_height: a quantile (default 0.9) of the other bodies' centre heights per frame.
- surface_height: the bed's surface layer per frame, the mean of centre + radius over the
  highest `fraction` (default 5 %, at least one) of the other bodies' centres.
- rise_time: the first time the intruder's top (centre + radius) reaches surface_height,
  both smoothed over one drive period (running_mean over shake_period; unsmoothed when the
  floor does not move), linearly interpolated between frames; NaN if it never does. This is
  what a picture of the bed shows: the intruder surfaced when its top is level with the top
  layer, whatever the depth of its centre.
- segregation_index: for two size classes (split at the widest gap in the sorted radii),
  S = (<z>_large - <z>_small) / (<z>_large - <z>_small)_segregated, where the denominator is
  the same difference after handing the n_large highest heights of this frame to the large
  class (when S < 0: the n_large lowest). S = 1: every large body above every small one;
  ~0: mixed; -1: every large one below every small one. Number-weighted means, so it does not depend on the bed height.
- packing_fraction: the area (2D) or volume (3D) of the bodies below the bed height H
  (bodies cut by z = H count with their part below, a circular segment or spherical cap),
  divided by the container's cross-section times H. The cross-section is the width (2D) or
  area (3D) between the side walls (axis-aligned planes with horizontal normals), or the
  bodies' horizontal extent where there are none.
- kinetic_energy: translational sum m v^2 / 2 and rotational sum I w^2 / 2 per frame, with
  I of a solid disk (m r^2 / 2) or sphere (2 m r^2 / 5), the scene builder's default.
"""
from __future__ import annotations

import numpy as np

from .io.hdf5 import Trajectory

UPWARD = 0.5


def floor_height(trajectory: Trajectory) -> np.ndarray:
    """(F,) vertical coordinate of the lowest upward-facing wall's point (0 with no floor)."""
    upward = trajectory.wall_normal[:, -1] > UPWARD if trajectory.wall_normal.size else \
        np.zeros(0, bool)
    if not np.any(upward):
        return np.zeros(trajectory.frame_count)
    return np.min(trajectory.wall_point[:, upward, -1], axis=1)


def heights(trajectory: Trajectory) -> np.ndarray:
    """(F, N) centre height of every body above the floor."""
    return trajectory.position[:, :, -1] - floor_height(trajectory)[:, None]


# a Brazil-nut scene's intruder: its radius at least this times the next largest one
INTRUDER_RATIO = 1.5


def has_intruder(radius: np.ndarray) -> bool:
    """One body distinctly larger than the rest (INTRUDER_RATIO x the next radius, among at
    least three): a Brazil-nut scene. The largest of a continuous size distribution (radii
    2-4 mm) is not one."""
    radii = np.sort(radius)
    return radii.size >= 3 and radii[-1] >= INTRUDER_RATIO * radii[-2]


def intruder_or_none(trajectory: Trajectory, intruder: int | None = None) -> int | None:
    """The intruder's index, given or (has_intruder) the largest body; None where the run
    has none, so that a picture or a table of it names no intruder."""
    if intruder is not None or has_intruder(trajectory.radius):
        return intruder_index(trajectory, intruder)
    return None


def intruder_index(trajectory: Trajectory, intruder: int | None = None) -> int:
    if intruder is None:
        return int(np.argmax(trajectory.radius))
    if not -trajectory.body_count <= intruder < trajectory.body_count:
        raise ValueError(f"intruder {intruder} is not a body index (the run has "
                         f"{trajectory.body_count} bodies)")
    return int(intruder) % trajectory.body_count


def intruder_height(trajectory: Trajectory, intruder: int | None = None) -> np.ndarray:
    """(F,) the intruder's centre height above the floor."""
    return heights(trajectory)[:, intruder_index(trajectory, intruder)]


def bed_height(trajectory: Trajectory, quantile: float = 0.9,
               exclude: int | None = None) -> np.ndarray:
    """(F,) the `quantile` of the centre heights of all bodies but `exclude`."""
    if not 0.0 <= quantile <= 1.0:
        raise ValueError(f"quantile must be in [0, 1], got {quantile}")
    z = heights(trajectory)
    if exclude is not None and trajectory.body_count > 1:
        z = np.delete(z, exclude, axis=1)
    return np.quantile(z, quantile, axis=1)


SURFACE_FRACTION = 0.05


def surface_height(trajectory: Trajectory, fraction: float = SURFACE_FRACTION,
                   exclude: int | None = None) -> np.ndarray:
    """(F,) height of the bed's surface layer: the mean of centre height + radius over the
    highest `fraction` of the centres of all bodies but `exclude` (at least one body)."""
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    z, radius = heights(trajectory), trajectory.radius
    if exclude is not None and trajectory.body_count > 1:
        z, radius = np.delete(z, exclude, axis=1), np.delete(radius, exclude)
    count = max(1, int(round(fraction * radius.size)))
    highest = np.argsort(z, axis=1)[:, -count:]
    return np.mean(np.take_along_axis(z, highest, axis=1) + radius[highest], axis=1)


def intruder_gap(trajectory: Trajectory, intruder: int | None = None,
                 fraction: float = SURFACE_FRACTION, smooth: bool = True) -> np.ndarray:
    """(F,) the intruder's top minus the bed's surface layer, averaged over one drive period
    when `smooth` and the floor moves: >= 0 once it has surfaced."""
    index = intruder_index(trajectory, intruder)
    top = intruder_height(trajectory, index) + trajectory.radius[index]
    gap = top - surface_height(trajectory, fraction, exclude=index)
    return running_mean(gap, trajectory.time, shake_period(trajectory)) if smooth else gap


def rise_time(trajectory: Trajectory, intruder: int | None = None,
              fraction: float = SURFACE_FRACTION, smooth: bool = True) -> float:
    """First time the intruder's top reaches the bed's surface layer, both smoothed over a
    drive period (module docstring), interpolated between frames; NaN when it never does."""
    gap = intruder_gap(trajectory, intruder, fraction, smooth)
    reached = np.flatnonzero(gap >= 0.0)
    if reached.size == 0:
        return float("nan")
    k = int(reached[0])
    if k == 0:
        return float(trajectory.time[0])
    t0, t1, g0, g1 = trajectory.time[k - 1], trajectory.time[k], gap[k - 1], gap[k]
    return float(t0 + (t1 - t0) * (-g0) / (g1 - g0))


def size_classes(radius: np.ndarray, threshold: float | None = None) -> np.ndarray:
    """(N,) bool, True for the large class: radius above `threshold`, by default the middle
    (geometric mean) of the widest gap between consecutive sorted radii."""
    radius = np.asarray(radius, dtype=float)
    if threshold is None:
        ordered = np.unique(radius[radius > 0])
        if ordered.size < 2:
            return np.zeros(radius.shape, bool)
        log_gap = np.diff(np.log(ordered))
        k = int(np.argmax(log_gap))
        threshold = float(np.sqrt(ordered[k] * ordered[k + 1]))
    return radius > threshold


def segregation_index(trajectory: Trajectory, large: np.ndarray | None = None) -> np.ndarray:
    """(F,) S = (<z>_L - <z>_S) / (same for the fully segregated assignment); see the module
    docstring. `large`: (N,) bool mask of the large class (default: size_classes)."""
    large = size_classes(trajectory.radius) if large is None else np.asarray(large, bool)
    n_large = int(large.sum())
    n_small = large.size - n_large
    if n_large == 0 or n_large == large.size:
        raise ValueError("the segregation index needs two classes of bodies; all "
                         f"{large.size} are in one (radii {np.unique(trajectory.radius)})")
    z = heights(trajectory)
    difference = z[:, large].mean(axis=1) - z[:, ~large].mean(axis=1)
    ordered = np.sort(z, axis=1)
    on_top = ordered[:, -n_large:].mean(axis=1) - ordered[:, :-n_large].mean(axis=1)
    at_bottom = ordered[:, -n_small:].mean(axis=1) - ordered[:, :-n_small].mean(axis=1)
    scale = np.where(difference >= 0, on_top, at_bottom)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(scale > 0, difference / scale, 0.0)


def _part_below(radius: np.ndarray, depth: np.ndarray, dim: int) -> np.ndarray:
    """Area (2D) or volume (3D) of a disk/sphere of `radius` below a plane that is `depth`
    above its centre (depth <= -r: nothing, depth >= r: all)."""
    r = radius
    d = np.clip(depth, -r, r)
    h = r + d                                       # height of the part below the plane
    if dim == 2:                                    # circular segment of height h
        cosine = np.divide(r - h, r, out=np.zeros_like(r), where=r > 0)
        return r**2 * np.arccos(np.clip(cosine, -1, 1)) \
            - (r - h) * np.sqrt(np.maximum(2 * r * h - h**2, 0.0))
    return np.pi * h**2 * (3 * r - h) / 3.0


def _cross_section(trajectory: Trajectory, frame: int) -> float:
    dim = trajectory.dim
    points, normals = trajectory.wall_point[frame], trajectory.wall_normal
    position, radius = trajectory.position[frame], trajectory.radius
    section = 1.0
    for axis in range(dim - 1):
        lower = [p[axis] for p, n in zip(points, normals) if n[axis] > 1 - 1e-9]
        upper = [p[axis] for p, n in zip(points, normals) if n[axis] < -1 + 1e-9]
        low = max(lower) if lower else float(np.min(position[:, axis] - radius))
        high = min(upper) if upper else float(np.max(position[:, axis] + radius))
        section *= high - low
    return section


def packing_fraction(trajectory: Trajectory, frame: int = -1, quantile: float = 0.9,
                     height: float | None = None) -> float:
    """Solid fraction of the bed below its height H (default: bed_height at `quantile`,
    all bodies); see the module docstring."""
    k = trajectory.frame_index(frame)
    z = heights(trajectory)[k]
    if height is None:
        height = float(np.quantile(z, quantile))
    if not height > 0:
        raise ValueError(f"bed height must be > 0 for a packing fraction, got {height}")
    solid = _part_below(trajectory.radius, height - z, trajectory.dim).sum()
    return float(solid / (_cross_section(trajectory, k) * height))


def packing_fraction_series(trajectory: Trajectory, quantile: float = 0.9) -> np.ndarray:
    return np.array([packing_fraction(trajectory, k, quantile)
                     for k in range(trajectory.frame_count)])


def moment_of_inertia(trajectory: Trajectory) -> np.ndarray:
    factor = 0.5 if trajectory.dim == 2 else 0.4
    return factor * trajectory.mass * trajectory.radius**2


def kinetic_energy(trajectory: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """(translational (F,), rotational (F,)) kinetic energy [J] (per unit depth in 2D)."""
    translational = 0.5 * np.einsum("n,fnd->f", trajectory.mass, trajectory.velocity**2)
    rotational = 0.5 * np.einsum("n,fnd->f", moment_of_inertia(trajectory),
                                 trajectory.angular_velocity**2)
    return translational, rotational


def shake_period(trajectory: Trajectory) -> float | None:
    """The period [s] of the floor's drive, None when the floor has none: as the run
    recorded it (Trajectory.wall_period), else the dominant frequency of the floor's height
    over the frames (None too with few frames). Only the recorded one holds where the
    frames outpace the drive: frames 0.05 s apart read a 12 Hz shake as the 8 Hz alias."""
    recorded = trajectory.wall_period
    if recorded is not None and recorded.size:
        floors = recorded[trajectory.wall_normal[:, -1] > UPWARD]
        driven = floors[floors > 0.0]
        return float(driven.max()) if driven.size else None
    floor = floor_height(trajectory)
    if trajectory.frame_count < 8 or np.ptp(floor) <= 1e-12 * max(1.0, np.abs(floor).max()):
        return None
    dt = float(np.median(np.diff(trajectory.time)))
    centred = floor - floor.mean()
    spectrum = np.abs(np.fft.rfft(centred))
    spectrum[0] = 0.0
    k = int(np.argmax(spectrum))
    if k == 0:
        return None
    # the FFT's bins are 1 / (record length) apart: 37.5 shakes in 75 s read as a period of
    # 1.97 or 2.03 s, and the headline's shake count by one. The peak is refined on a fine
    # frequency grid within a bin of it (the transform evaluated there directly).
    bin_width = 1.0 / (floor.size * dt)
    fine = np.linspace((k - 1) * bin_width, (k + 1) * bin_width, 401)[1:]
    phase = np.exp(-2j * np.pi * np.outer(fine, trajectory.time))
    return 1.0 / float(fine[np.argmax(np.abs(phase @ centred))])


def running_mean(values: np.ndarray, time: np.ndarray, window: float | None) -> np.ndarray:
    """Centred moving average over `window` seconds (values unchanged when it spans < 2
    frames); near the ends the window shrinks. A window of an even number n of frames is
    n + 1 frames with half weights at both ends, so that it stays centred and still averages
    a signal of period n frames to its mean."""
    values = np.asarray(values, dtype=float)
    if window is None or values.size < 2:
        return values
    dt = float(np.median(np.diff(time)))
    n = int(round(window / dt))
    if n < 2:
        return values
    kernel = np.ones(n + 1 - n % 2)
    if n % 2 == 0:
        kernel[[0, -1]] = 0.5
    # the centred part of the full convolution: mode="same" returns the kernel's length
    # where the window outlasts the record (a 2 s shake over 0.3 s of frames)
    centred = slice((kernel.size - 1) // 2, (kernel.size - 1) // 2 + values.size)
    total = np.convolve(values, kernel)[centred]
    count = np.convolve(np.ones_like(values), kernel)[centred]
    return total / count
