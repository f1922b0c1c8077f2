"""matplotlib PNG plots of a run directory (`plot_summary(run_dir)`) and of a peer comparison
(`plot_comparison`)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from granular import observables as obs
from .draw import SceneBuilder, draw_matplotlib
from .trajectory import Trajectory, load_trajectory

DPI = 110


def _pyplot():
    import matplotlib
    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg", "cairo"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    _pyplot().close(fig)
    return path


def _draw_heights(ax, trajectory: Trajectory) -> float:
    """The intruder's top (where the run has one, observables.intruder_or_none) and the bed's
    surface layer on `ax` (means over a shake where the box shakes: the curves the rise time
    is read from, observables.rise_time); returns the rise time (NaN without an intruder)."""
    nut = obs.intruder_or_none(trajectory)
    t = trajectory.time
    surface = obs.surface_height(trajectory, exclude=nut)
    period = obs.shake_period(trajectory)
    others = "other " if nut is not None else ""
    curves = [(surface, "tab:blue", f"bed surface (highest {obs.SURFACE_FRACTION:.0%} of the "
                                    f"{others}centres + their radius)")]
    if nut is not None:
        top = obs.intruder_height(trajectory, nut) + trajectory.radius[nut]
        curves.insert(0, (top, "tab:red", f"intruder (body {nut}, r = "
                                          f"{trajectory.radius[nut]:.3g} m) top"))
    smoothed = period is not None and obs.running_mean(surface, t, period) is not surface
    for values, color, label in curves:
        if smoothed:
            ax.plot(t, values, color=color, alpha=0.25, linewidth=0.8)
            ax.plot(t, obs.running_mean(values, t, period), color=color, linewidth=2,
                    label=label + f", mean over a shake ({period:.3g} s)")
        else:
            ax.plot(t, values, color=color, label=label)
    rise = obs.rise_time(trajectory, nut) if nut is not None else float("nan")
    if np.isfinite(rise):
        ax.axvline(rise, color="k", linestyle="--", linewidth=1,
                   label=f"rise time {rise:.3g} s")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("height above floor [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), fontsize=8, ncol=2)
    return rise


def plot_intruder(trajectory: Trajectory, path: Path) -> Path | None:
    """The intruder's height (None: the run has no intruder)."""
    if obs.intruder_or_none(trajectory) is None:
        return None
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.8))
    rise = _draw_heights(ax, trajectory)
    ax.set_title("Intruder height" + ("" if np.isfinite(rise) else " (it has not surfaced)"))
    return _save(fig, path)


def plot_overview(trajectory: Trajectory, path: Path, count: int = 4,
                  builder: SceneBuilder | None = None) -> Path:
    """The run at a glance: snapshots across the run above the intruder's height (builder:
    the trajectory's SceneBuilder to reuse, with the bounds it found)."""
    plt = _pyplot()
    builder = builder or SceneBuilder(trajectory)
    low, high = builder.bounds()
    frames = np.unique(np.linspace(0, trajectory.frame_count - 1, count).round().astype(int))
    fig = plt.figure(figsize=(3.2 * len(frames), 8.5))
    grid = fig.add_gridspec(2, len(frames), height_ratios=[1.2, 1])
    for i, k in enumerate(frames):
        scene = builder.frame(int(k))
        draw_matplotlib(fig.add_subplot(grid[0, i]), scene, trajectory.dim, low, high,
                        f"t = {scene.time:.4g} s")
    ax = fig.add_subplot(grid[1, :])
    rise = _draw_heights(ax, trajectory)
    n = trajectory.body_count
    intruder = "" if builder.intruder is None else "; intruder in red" + (
        f", surfaced at t = {rise:.3g} s" if np.isfinite(rise) else ", not surfaced yet")
    fig.suptitle(f"{n} {'disks' if trajectory.dim == 2 else 'spheres'}, h = "
                 f"{trajectory.step_size:g} s{intruder}", fontsize=11)
    return _save(fig, path)


def plot_segregation(trajectory: Trajectory, path: Path) -> Path | None:
    large = obs.size_classes(trajectory.radius)
    if large.all() or not large.any():
        return None
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(trajectory.time, obs.segregation_index(trajectory, large), color="tab:purple")
    ax.axhline(0, color="k", linewidth=0.6)
    ax.set_ylim(-1.05, 1.05)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("segregation index")
    ax.set_title(f"Segregation: {int(large.sum())} large vs {int((~large).sum())} small "
                 "(1 = large all on top, 0 = mixed)", fontsize=10)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_packing(trajectory: Trajectory, path: Path, quantile: float = 0.9) -> Path:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(trajectory.time, obs.packing_fraction_series(trajectory, quantile), color="tab:green")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("packing fraction")
    ax.set_title(f"Packing fraction below the bed height ({quantile:.0%} of the centres)",
                 fontsize=10)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_energy(trajectory: Trajectory, path: Path) -> Path:
    plt = _pyplot()
    translational, rotational = obs.kinetic_energy(trajectory)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    unit = "J/m" if trajectory.dim == 2 else "J"
    ax.plot(trajectory.time, translational + rotational, color="k", label="total")
    ax.plot(trajectory.time, translational, color="tab:blue", alpha=0.7, label="translational")
    ax.plot(trajectory.time, rotational, color="tab:orange", alpha=0.7, label="rotational")
    if np.any(translational + rotational > 0):
        ax.set_yscale("log")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"kinetic energy [{unit}]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_snapshots(trajectory: Trajectory, path: Path, count: int = 4,
                   builder: SceneBuilder | None = None) -> Path:
    """Four frames across the run side by side (builder: as plot_overview's)."""
    plt = _pyplot()
    builder = builder or SceneBuilder(trajectory)
    low, high = builder.bounds()
    frames = np.unique(np.linspace(0, trajectory.frame_count - 1, count).round().astype(int))
    fig, axes = plt.subplots(1, len(frames), figsize=(3.2 * len(frames), 4.2), squeeze=False)
    for ax, k in zip(axes[0], frames):
        scene = builder.frame(int(k))
        draw_matplotlib(ax, scene, trajectory.dim, low, high, f"t = {scene.time:.4g} s")
    if builder.intruder is None:
        title = "cut-away at the bodies' median depth" if trajectory.dim == 3 else ""
    else:
        title = "intruder in red" + (", cut-away at the intruder's centre plane"
                                     if trajectory.dim == 3 else "")
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def plot_steps(trajectory: Trajectory, path: Path) -> Path | None:
    columns = [k for k in ("contacts", "iterations", "residual", "seconds_solve")
               if k in trajectory.steps]
    columns += [k for k in trajectory.steps if k not in columns and k not in ("step", "t", "time", "solved", "solver_setup")]
    columns = columns[:4]
    if not columns:
        return None
    plt = _pyplot()
    x = trajectory.steps.get("t", trajectory.steps.get("time"))
    fig, axes = plt.subplots(len(columns), 1, figsize=(7, 1.8 * len(columns)), sharex=True,
                             squeeze=False)
    for ax, key in zip(axes[:, 0], columns):
        y = trajectory.steps[key]
        ax.plot(np.arange(y.size) if x is None else x, y, linewidth=0.8)
        ax.set_ylabel(key, fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("step" if x is None else "time [s]")
    return _save(fig, path)


def plot_summary(run_dir, out_dir=None, quantile: float = 0.9) -> list[Path]:
    """Write the plots of a run into `out_dir` (default run_dir/plots) and return their paths:
    overview (snapshots over the intruder's and the bed's heights), intruder_height (a run
    with an intruder), segregation
    (bidisperse beds), packing_fraction, kinetic_energy,
    snapshots, and steps (solver statistics, when trajectory.h5 has steps/)."""
    run_dir = Path(run_dir)
    trajectory = load_trajectory(run_dir)
    out = Path(out_dir) if out_dir is not None else \
        (run_dir if run_dir.is_dir() else run_dir.parent) / "plots"
    out.mkdir(parents=True, exist_ok=True)
    builder = SceneBuilder(trajectory)       # the overview's and the snapshots' (its bounds)
    plots = {"overview.png": lambda path: plot_overview(trajectory, path, builder=builder),
             "intruder_height.png": lambda path: plot_intruder(trajectory, path),
             "segregation.png": lambda path: plot_segregation(trajectory, path),
             "packing_fraction.png": lambda path: plot_packing(trajectory, path, quantile),
             "kinetic_energy.png": lambda path: plot_energy(trajectory, path),
             "snapshots.png": lambda path: plot_snapshots(trajectory, path, builder=builder),
             "steps.png": lambda path: plot_steps(trajectory, path)}
    written = []
    for name, plot in plots.items():
        path = plot(out / name)
        if path is not None:
            written.append(path)
        else:       # a plot this run has none of: an earlier one of the name is not its own
            (out / name).unlink(missing_ok=True)
    return written


def plot_comparison(runs, out: Path, config: dict) -> list[Path]:
    """PNG plots of granular and the peers side by side (granular compare): kinetic energy,
    ball height or intruder height, bed height and packing fraction over time."""
    from granular.peers.compare import settled_time

    plt = _pyplot()
    trajectories = [(r.code, load_trajectory(r.trajectory)) for r in runs]
    series = {}
    for code, t in trajectories:
        s = {}
        translational, rotational = obs.kinetic_energy(t)
        s["kinetic_energy"] = translational + rotational
        if t.body_count == 1:
            s["ball_height"] = obs.heights(t)[:, 0]
        else:
            nut = obs.intruder_or_none(t)
            if nut is not None:
                s["intruder_height"] = obs.intruder_height(t, nut)
            s["bed_height"] = obs.bed_height(t, exclude=nut)
            s["packing_fraction"] = obs.packing_fraction_series(t)
        series[code] = (t.time, s)
    labels = dict(kinetic_energy="kinetic energy [J]", ball_height="ball centre height [m]",
                  intruder_height="intruder centre height above floor [m]",
                  bed_height="bed height (90% of centres) [m]",
                  packing_fraction="packing fraction below the bed height")
    paths = []
    for name, label in labels.items():
        if not any(name in s for _, s in series.values()):
            continue
        fig, ax = plt.subplots(figsize=(7, 4.2))
        for code, (time_, s) in series.items():
            if name in s:
                ax.plot(time_, s[name], label=code, linewidth=1.4)
        if name == "kinetic_energy":
            ax.set_yscale("symlog", linthresh=1e-9)
        settled = settled_time(config)
        ax.axvline(settled, color="k", linestyle=":", linewidth=1, label="settled from")
        ax.set_xlabel("time [s]")
        ax.set_ylabel(label)
        ax.set_title(f"{config['name']}: {label.split(' [')[0]}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = Path(out) / f"{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def plot_realisations(groups: dict, out: Path, config: dict) -> list[Path]:
    """`granular compare --seeds`: every code's intruder top and bed surface, each averaged
    over a drive period (the curves observables.rise_time reads), the mean over its seeds
    with the range of the seeds shaded, on shared axes. groups: {code label: [trajectory
    paths, one per seed]}."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8.5, 5.0))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (label, paths) in enumerate(groups.items()):
        colour = colours[k % len(colours)]
        tops, surfaces, time = [], [], None
        for path in paths:
            t = load_trajectory(path)
            nut = obs.intruder_index(t)
            period = obs.shake_period(t)
            top = obs.intruder_height(t, nut) + t.radius[nut]
            surface = obs.surface_height(t, exclude=nut)
            if time is None:
                time = t.time
            tops.append(np.interp(time, t.time, obs.running_mean(top, t.time, period)))
            surfaces.append(np.interp(time, t.time, obs.running_mean(surface, t.time, period)))
        tops, surfaces = np.array(tops), np.array(surfaces)
        ax.plot(time, tops.mean(axis=0), color=colour, linewidth=2,
                label=f"{label}: intruder top ({len(paths)} seeds)")
        if len(paths) > 1:
            ax.fill_between(time, tops.min(axis=0), tops.max(axis=0), color=colour, alpha=0.2)
        ax.plot(time, surfaces.mean(axis=0), color=colour, linewidth=1.2, linestyle="--",
                label=f"{label}: bed surface")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("height above floor [m]")
    ax.set_title(f"{config['name']}: intruder top and bed surface (highest "
                 f"{obs.SURFACE_FRACTION:.0%} of the small centres + r),\nmean over a drive "
                 f"period and over the seeds; shaded: the seeds' range", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return [_save(fig, Path(out) / "intruder_rise.png")]
