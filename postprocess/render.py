"""Pictures of frames and an animated GIF of a run, with pyvista off screen (spheres or disks
coloured by size class, the intruder red, the walls grey; the 3D view is the cut-away of
`postprocess.draw`). pyvista comes with the `viz` extra (pip install "granular[viz]"); where
it is not installed, or VTK cannot open an off-screen window (no EGL/OSMesa library on the
machine), the same pictures are drawn with matplotlib instead, and `render` says why.

pyvista's off-screen rendering needs, on a headless Linux machine, the system's libEGL with a
Mesa driver (Debian/Ubuntu: libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri) or an X server
(xvfb); the vtk wheel itself ships no GL driver.
"""
from __future__ import annotations

import importlib
import os
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np

from .draw import INTRUDER_COLOR, LARGE_COLOR, SMALL_COLOR, WALL_COLOR, SceneBuilder, \
    draw_matplotlib
from .trajectory import load_trajectory

WINDOW = (560, 640)
GIF_FRAMES = 80
_PROBE = ("import pyvista as pv; p = pv.Plotter(off_screen=True, window_size=(32, 32)); "
          "p.add_mesh(pv.Sphere()); p.screenshot(return_img=True); p.close()")


def _headless_environment() -> None:
    """Without a display, ask VTK for its EGL window directly (no failed X11 attempt)."""
    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")


NOT_INSTALLED = 'pyvista is not installed (it comes with pip install "granular[viz]")'
NO_GL = ("pyvista cannot render off screen on this machine (no EGL/OSMesa GL library or X "
         "display; Debian/Ubuntu: apt-get install libegl1 libgl1 libegl-mesa0 "
         "libgl1-mesa-dri)")


@lru_cache(maxsize=1)
def pyvista_problem() -> str | None:
    """Why pyvista cannot render off screen here (NOT_INSTALLED or NO_GL), None when it can;
    probed in a child process (a missing GL library can abort the process, not raise)."""
    try:
        importlib.import_module("pyvista")
    except ImportError:
        return NOT_INSTALLED
    _headless_environment()
    try:
        probe = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, timeout=60,
                               env=dict(os.environ))
    except (OSError, subprocess.TimeoutExpired):
        return NO_GL
    return None if probe.returncode == 0 else NO_GL


def choose_backend(backend: str = "auto") -> tuple[str, str | None]:
    """(backend to draw with, why not pyvista when auto fell back to matplotlib)."""
    if backend not in ("auto", "pyvista", "matplotlib"):
        raise ValueError(f"render backend must be auto, pyvista or matplotlib, got {backend!r}")
    if backend == "auto":
        problem = pyvista_problem()
        return ("matplotlib", problem) if problem else ("pyvista", None)
    if backend == "pyvista" and pyvista_problem():
        raise ValueError(f"{pyvista_problem()}; use --backend matplotlib")
    return backend, None


class _PyvistaPainter:
    def __init__(self, builder: SceneBuilder, window=WINDOW):
        import pyvista as pv

        _headless_environment()
        pv.OFF_SCREEN = True
        self.pv = pv
        self.builder = builder
        self.dim = builder.trajectory.dim
        self.low, self.high = builder.bounds()
        self.plotter = pv.Plotter(off_screen=True, window_size=list(window))
        self.plotter.set_background("white")
        resolution = 16 if builder.trajectory.body_count < 3000 else 10
        if self.dim == 2:
            self.glyph = pv.Disc(inner=0.0, outer=1.0, normal=(0, 0, 1), c_res=resolution)
        else:
            self.glyph = pv.Sphere(radius=1.0, theta_resolution=resolution,
                                   phi_resolution=resolution)

    def _bodies(self, scene, kinds):
        shown = np.isin(scene.kind, kinds)
        if not shown.any():
            return None
        cloud = self.pv.PolyData(scene.centre[shown])
        cloud["radius"] = scene.radius[shown]
        return cloud.glyph(geom=self.glyph, scale="radius", orient=False)

    def image(self, frame: int) -> np.ndarray:
        scene = self.builder.frame(frame)
        p = self.plotter
        p.clear_actors()
        for kinds, color in (([0], SMALL_COLOR), ([1], LARGE_COLOR), ([2], INTRUDER_COLOR)):
            mesh = self._bodies(scene, kinds)
            if mesh is not None:
                p.add_mesh(mesh, color=color, smooth_shading=self.dim == 3,
                           show_edges=False, lighting=self.dim == 3, render=False)
        for cell, normal in zip(scene.wall_cells, scene.wall_normal):
            pts = scene.wall_points[cell]
            if self.dim == 2:
                p.add_mesh(self.pv.Line(pts[0], pts[1]), color=WALL_COLOR, line_width=3,
                           render=False)
            elif abs(normal[1]) < 0.5:          # the front (cut) and back walls stay hidden
                face = self.pv.PolyData(pts, faces=[4, 0, 1, 2, 3])
                p.add_mesh(face, color=WALL_COLOR, opacity=0.12, render=False)
                p.add_mesh(face.extract_feature_edges(boundary_edges=True, feature_edges=False,
                                                      manifold_edges=False),
                           color=WALL_COLOR, line_width=2, render=False)
        p.add_text(f"t = {scene.time:.4g} s", position="upper_edge", font_size=11,
                   color="black", render=False)
        centre = 0.5 * (self.low + self.high)
        span = self.high - self.low
        vertical = 1 if self.dim == 2 else 2
        p.enable_parallel_projection()
        if self.dim == 2:
            p.camera_position = [(centre[0], centre[1], 10 * span.max()), tuple(centre),
                                 (0, 1, 0)]
        else:
            p.camera_position = [(centre[0], centre[1] - 10 * span.max(), centre[2]),
                                 tuple(centre), (0, 0, 1)]
        aspect = WINDOW[0] / WINDOW[1]
        p.camera.parallel_scale = 0.5 * max(span[vertical], span[0] / aspect) * 1.08
        p.render()
        return p.screenshot(return_img=True)

    def close(self):
        self.plotter.close()


class _MatplotlibPainter:
    def __init__(self, builder: SceneBuilder, window=WINDOW):
        self.builder = builder
        self.low, self.high = builder.bounds()
        self.window = window

    def image(self, frame: int) -> np.ndarray:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        dpi = 100
        fig = plt.figure(figsize=(self.window[0] / dpi, self.window[1] / dpi), dpi=dpi)
        ax = fig.add_axes([0.02, 0.02, 0.96, 0.92])
        scene = self.builder.frame(frame)
        draw_matplotlib(ax, scene, self.builder.trajectory.dim, self.low, self.high,
                        f"t = {scene.time:.4g} s")
        fig.canvas.draw()
        image = np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()
        plt.close(fig)
        return image

    def close(self):
        pass


def _painter(builder, backend):
    return _PyvistaPainter(builder) if backend == "pyvista" else _MatplotlibPainter(builder)


def render(run_dir, frames=(0, -1), gif: bool = False, out_dir=None, backend: str = "auto",
           gif_frames: int = GIF_FRAMES, frame_seconds: float = 0.08
           ) -> tuple[list[Path], str, str | None]:
    """PNG pictures of `frames` (negative: from the end) into out_dir (default run_dir/render)
    as frame_NNNNN.png, and with gif=True run.gif of up to `gif_frames` evenly spaced frames.
    Returns (paths written, backend used, why not pyvista where auto chose matplotlib)."""
    from PIL import Image

    run_dir = Path(run_dir)
    trajectory = load_trajectory(run_dir)
    out = Path(out_dir) if out_dir is not None else \
        (run_dir if run_dir.is_dir() else run_dir.parent) / "render"
    out.mkdir(parents=True, exist_ok=True)
    indices = [trajectory.frame_index(int(f)) for f in frames]
    backend, fallback_reason = choose_backend(backend)
    builder = SceneBuilder(trajectory)
    painter = _painter(builder, backend)
    written = []
    try:
        for k in dict.fromkeys(indices):
            path = out / f"frame_{k:05d}.png"
            Image.fromarray(painter.image(k)).save(path)
            written.append(path)
        if gif:
            count = min(gif_frames, trajectory.frame_count)
            chosen = np.unique(np.linspace(0, trajectory.frame_count - 1, count).round()
                               .astype(int))
            images = [Image.fromarray(painter.image(int(k))) for k in chosen]
            palette = [im.convert("P", palette=Image.Palette.ADAPTIVE, colors=64) for im in images]
            path = out / "run.gif"
            palette[0].save(path, save_all=True, append_images=palette[1:],
                            duration=int(1000 * frame_seconds), loop=0, optimize=False)
            written.append(path)
    finally:
        painter.close()
    return written, backend, fallback_reason
