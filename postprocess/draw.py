"""What a picture of one frame shows, shared by the matplotlib and pyvista pictures.

A 2D run is drawn as it is (x right, y up). A 3D run is seen from the front (-y looking
along +y, x right, z up) as a cut-away: only the bodies behind the intruder's centre plane
(y >= y of the intruder) and the intruder itself, so the intruder is never hidden inside the
bed (a run without one, observables.has_intruder: behind the bodies' median y). Small bodies
are blue, bodies of the large size class orange, the intruder red. Heights
are drawn above the floor (the box is held still, the bed moves in it) unless
follow_floor=False.
"""
from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from granular.observables import floor_height, intruder_or_none, size_classes
from .trajectory import Trajectory

SMALL_COLOR = "#3b75af"
LARGE_COLOR = "#ef8636"
INTRUDER_COLOR = "#d62728"
WALL_COLOR = "#444444"


@dataclass
class FrameScene:
    """Bodies and wall pieces of one frame, in 3D coordinates, ready to draw."""

    time: float
    centre: np.ndarray        # (M, 3) shown bodies
    radius: np.ndarray        # (M,)
    kind: np.ndarray          # (M,) 0 small, 1 large class, 2 intruder
    wall_points: np.ndarray   # (P, 3)
    wall_cells: np.ndarray    # (C, 2|4)
    wall_normal: np.ndarray   # (C, 3)


class SceneBuilder:
    def __init__(self, trajectory: Trajectory, intruder: int | None = None,
                 follow_floor: bool = True, cutaway: bool = True):
        from granular.io.vtk import WallSurfaces, pad3

        self.trajectory = trajectory
        self.intruder = intruder_or_none(trajectory, intruder)
        self.large = size_classes(trajectory.radius)
        self.kind = np.where(self.large, 1, 0)
        if self.intruder is not None:
            self.kind[self.intruder] = 2
        self.floor = floor_height(trajectory) if follow_floor else \
            np.zeros(trajectory.frame_count)
        self.cutaway = cutaway and trajectory.dim == 3
        self._pad3 = pad3
        self._bounds = None
        self.surfaces = None
        if trajectory.wall_normal.shape[0]:
            walls = SimpleNamespace(normal=trajectory.wall_normal, group=trajectory.wall_group)
            self.surfaces = WallSurfaces(walls, trajectory.dim)
            # size the open sides once, from the highest the bodies ever get
            for k in range(trajectory.frame_count):
                self.surfaces.patches(trajectory.wall_point[k], trajectory.position[k],
                                      trajectory.radius)

    def frame(self, frame: int) -> FrameScene:
        t = self.trajectory
        k = t.frame_index(frame)
        dim = t.dim
        shift = np.zeros(dim)
        shift[-1] = self.floor[k]
        position = t.position[k] - shift
        shown = np.ones(t.body_count, bool)
        if self.cutaway and self.intruder is None:
            shown = position[:, 1] >= np.median(position[:, 1])
        elif self.cutaway:
            shown = position[:, 1] >= position[self.intruder, 1]
            shown[self.intruder] = True
        if self.surfaces is not None:
            points, cells = self.surfaces.patches(t.wall_point[k] - shift, t.position[k] - shift,
                                                  t.radius)
            normal = self._pad3(t.wall_normal)
        else:
            points, cells, normal = np.zeros((0, 3)), np.zeros((0, 2), int), np.zeros((0, 3))
        return FrameScene(float(t.time[k]), self._pad3(position[shown]), t.radius[shown],
                          self.kind[shown], points, cells, normal)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(low (3,), high (3,)) over all frames, bodies and walls, in drawn coordinates
        (worked out once: a pass over every frame)."""
        if self._bounds is None:
            self._bounds = self._all_frames_bounds()
        return self._bounds

    def _all_frames_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        low, high = np.full(3, np.inf), np.full(3, -np.inf)
        for k in range(self.trajectory.frame_count):
            scene = self.frame(k)
            for pts in (scene.centre - scene.radius[:, None], scene.centre + scene.radius[:, None],
                        scene.wall_points):
                if pts.size:
                    low, high = np.minimum(low, pts.min(0)), np.maximum(high, pts.max(0))
        margin = 0.03 * np.max(high - low)
        return low - margin, high + margin


def kind_colors(kind: np.ndarray) -> list[str]:
    return [(SMALL_COLOR, LARGE_COLOR, INTRUDER_COLOR)[k] for k in kind]


def draw_matplotlib(ax, scene: FrameScene, dim: int, low, high, title: str | None = None):
    """Draw one FrameScene into a matplotlib axes (x horizontal, vertical axis up)."""
    from matplotlib.collections import EllipseCollection

    vertical = 1 if dim == 2 else 2
    order = np.argsort(-scene.centre[:, 1]) if dim == 3 else np.arange(scene.radius.size)
    order = np.concatenate([order[scene.kind[order] != 2], order[scene.kind[order] == 2]])
    # circles in data units as one collection (a Circle patch per body cost 30 ms a panel)
    diameter = 2.0 * scene.radius[order]
    ax.add_collection(EllipseCollection(
        diameter, diameter, np.zeros_like(diameter), units="xy",
        offsets=scene.centre[order][:, [0, vertical]], offset_transform=ax.transData,
        facecolors=kind_colors(scene.kind[order]), edgecolors="k", linewidths=0.3))
    for cell, normal in zip(scene.wall_cells, scene.wall_normal):
        if dim == 3 and abs(normal[1]) > 0.5:
            continue                         # front/back walls: seen face on
        pts = scene.wall_points[cell]
        ax.plot(pts[:, 0], pts[:, vertical], color=WALL_COLOR, linewidth=1.5)
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[vertical], high[vertical])
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=9)
