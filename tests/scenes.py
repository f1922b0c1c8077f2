"""Small scenes several test files build the same way."""
import numpy as np

from granular import Scene, Simulation


def sliding_on_floor(dim: int, mu: float, v0: float, r: float):
    """A disk/sphere resting on the floor z = 0 (y = 0 in 2D), sliding at v0 along +x with no
    spin; returns (model, state)."""
    scene = Scene(dim=dim)
    scene.add_material("default", friction=mu)
    centre = np.zeros(dim)
    centre[-1] = r
    velocity = np.zeros(dim)
    velocity[0] = v0
    normal = np.zeros(dim)
    normal[-1] = 1.0
    scene.add_body(centre, radius=r, velocity=velocity)
    scene.add_plane(point=np.zeros(dim), normal=normal)
    return scene.build()


def resting_columns(dim: int, layers: int, columns: int = 1, r: float = 0.1,
                    friction: float = 0.5, density: float | None = None):
    """`columns` columns of `layers` touching bodies (gap 0) on the floor, 3 r apart along x;
    returns (model, state)."""
    scene = Scene(dim=dim)
    material = {} if density is None else {"density": density}
    scene.add_material("default", friction=friction, **material)
    for i in range(columns):
        for k in range(layers):
            p = np.zeros(dim)
            p[0] = 3 * r * i
            p[-1] = r + 2 * r * k
            scene.add_body(p, r)
    normal = np.zeros(dim)
    normal[-1] = 1.0
    scene.add_plane(np.zeros(dim), normal)
    return scene.build()


def shaken_box_config(vtk: bool = False, **run) -> dict:
    """A 2D config: a large disk and 30 small ones in a box shaken at Gamma = 2; 60 steps,
    a frame every 5 steps, a checkpoint every 2 frames."""
    return {
        "dim": 2,
        "materials": [{"name": "default", "friction": 0.4, "density": 1.0}],
        "bodies": [{"kind": "single", "position": [0.5, 0.15], "radius": 0.15},
                   {"kind": "lattice", "count": 30,
                    "size": {"distribution": "uniform", "min": 0.04, "max": 0.05}}],
        "container": {"kind": "box", "lower": [0, 0], "upper": [1, 2]},
        "drive": {"kind": "sinusoidal", "gamma": 2.0, "frequency": 5.0},
        "run": {"step_size": 0.005, "duration": 0.3, **run},
        "output": {"frame_interval": 0.025, "checkpoint_frames": 2, "vtk": vtk,
                   "plots": False},
    }


def interrupt_at(monkeypatch, step_count: int) -> None:
    """Simulation.step raises KeyboardInterrupt (as Ctrl-C would) at that step."""
    original = Simulation.step

    def step(self):
        if self.step_count == step_count:
            raise KeyboardInterrupt
        return original(self)

    monkeypatch.setattr(Simulation, "step", step)


def drifting_pile(dim: int, per_row: int = 3, r: float = 0.009, drift: float = 2.0):
    """A lattice of bodies 2.02 r apart (gaps of 0.02 r, all eps-active) resting on the
    floor of a box, twice as long along x as across, jittered by a fixed seed and all
    sliding along +x at `drift` m/s into the far wall 3 r away: friction on the floor, the
    weight of the layers and the impact load every contact, and bodies cross any cut across
    x within a few steps of 2 ms. Returns (model, state)."""
    from granular import lattice_pack

    counts = [per_row] * dim
    counts[0] = 2 * per_row
    positions = lattice_pack(counts, 2.02 * r, origin=[1.01 * r] * dim)
    jitter = np.random.default_rng(7).uniform(-0.005 * r, 0.005 * r, positions.shape)
    jitter[:, -1] = 0.0
    positions += jitter
    velocities = np.zeros_like(positions)
    velocities[:, 0] = drift
    scene = Scene(dim=dim)
    scene.add_material("glass", friction=0.4, density=2500.0)
    scene.add_bodies(positions, np.full(len(positions), r), velocities=velocities,
                     material="glass")
    upper = positions.max(axis=0) + 4 * r
    upper[-1] = 1.0
    scene.add_box(np.zeros(dim), upper, open_top=True)
    return scene.build()


def jammed_column(dim: int, overlap_fraction: float, r: float = 0.05):
    """(model, state): two equal bodies in a channel exactly their width, walls with
    friction, the top one overlapping the bottom one by overlap_fraction of r: no velocity
    separates them (the top one cannot slide up the walls without the relaxed cone's lift
    away from both), so rows that ask for the overlap's recovery are infeasible."""
    scene = Scene(dim=dim)
    scene.add_material("default", friction=0.5, density=1000.0)
    low = [0.0] * (dim - 1)
    scene.add_body(low + [r], r)
    scene.add_body(low + [3 * r - overlap_fraction * r], r)
    scene.add_box([-r] * (dim - 1) + [0.0], [r] * (dim - 1) + [1.0], open_top=True)
    return scene.build()
