"""The scene builder users drive from Python (and the config layer drives for YAML scenes)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import Cylinders, Model, Walls, rotational_dof
from ..state import State


PAIR_PROPERTIES = ("friction", "restitution", "rolling_friction", "cohesion")


@dataclass
class Material:
    """Per-body (or per-wall) material.

    Pair rule: every pair property (friction mu, restitution e, rolling_friction mu_r [m],
    cohesion [N]) of a pair is the smaller of the two materials' values, unless
    `Scene.set_pair` (or `set_friction`) gives the pair its own value: the slipperier, less
    elastic, less sticky surface governs (YADE's and Chrono's default for friction; for e the
    same min rule the peers use, granular/peers/contact.py). A wall takes its material's
    values in the same way.
    """

    name: str
    friction: float = 0.5
    density: float = 2500.0
    restitution: float = 0.0       # Newton e (effects/restitution.py); 0: the paper's scheme
    rolling_friction: float = 0.0  # rolling coefficient [m] (effects/rolling.py)
    cohesion: float = 0.0          # adhesive force limit [N] (effects/cohesion.py)


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n == 0.0:
        raise ValueError(f"wall normal must be a non-zero finite vector, got {v.tolist()}")
    return v / n


class Scene:
    """Collects bodies and walls, then `build()` gives the (Model, State) pair a Simulation runs.

    >>> scene = Scene(dim=2)
    >>> scene.add_body([0.0, 1.0], radius=0.1)
    0
    >>> scene.add_plane(point=[0, 0], normal=[0, 1])
    """

    def __init__(self, dim: int = 3, gravity=None):
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim!r}")
        self.dim = dim
        if gravity is None:
            gravity = np.zeros(dim)
            gravity[-1] = -9.81  # the vertical axis is the last coordinate
        self.gravity = np.asarray(gravity, dtype=float)
        if self.gravity.shape != (dim,):
            raise ValueError(f"gravity must have {dim} components, got {self.gravity.tolist()}")
        self.materials: list[Material] = [Material("default")]
        self._pair_values: dict[str, dict[tuple[int, int], float]] = {
            name: {} for name in PAIR_PROPERTIES}
        self._bodies: list[tuple] = []
        self._planes: list[tuple] = []
        self._cylinders: list[tuple] = []
        self._drag = (0.0, 0.0, 0.0)
        self.bounce_speed = 0.1     # restitution acts on contacts approaching faster [m/s]
        self.cohesion_range = 0.05  # cohesion acts on gaps <= this x the smaller radius

    # ---- materials -------------------------------------------------------------------------
    def add_material(self, name: str, friction: float = 0.5, density: float = 2500.0,
                     restitution: float = 0.0, rolling_friction: float = 0.0,
                     cohesion: float = 0.0) -> str:
        """A material; see `Material` for the meaning of each value and the pair rule."""
        if friction < 0:
            raise ValueError(f"material {name!r}: friction must be >= 0, got {friction}")
        if density <= 0:
            raise ValueError(f"material {name!r}: density must be > 0, got {density}")
        if not 0.0 <= restitution <= 1.0:
            raise ValueError(f"material {name!r}: restitution must be in [0, 1], got "
                             f"{restitution}")
        if rolling_friction < 0 or cohesion < 0:
            raise ValueError(f"material {name!r}: rolling_friction and cohesion must be >= 0, "
                             f"got {rolling_friction}, {cohesion}")
        material = Material(name, friction, density, restitution, rolling_friction, cohesion)
        if name == "default":
            self.materials[0] = material
        elif name in self.material_names:
            raise ValueError(f"material {name!r} is defined twice")
        else:
            self.materials.append(material)
        return name

    @property
    def material_names(self) -> list[str]:
        return [m.name for m in self.materials]

    def _material_index(self, name: str) -> int:
        try:
            return self.material_names.index(name)
        except ValueError:
            raise ValueError(f"unknown material {name!r}; defined: {self.material_names}") from None

    def set_friction(self, material_a: str, material_b: str, mu: float) -> None:
        """Override the friction coefficient of one material pair."""
        if mu < 0:
            raise ValueError(f"friction of pair ({material_a}, {material_b}) must be >= 0, got {mu}")
        self.set_pair(material_a, material_b, friction=mu)

    def set_pair(self, material_a: str, material_b: str, **values) -> None:
        """Override pair properties (friction, restitution, rolling_friction, cohesion) of one
        material pair, e.g. set_pair("grain", "wall", restitution=0.9)."""
        a, b = self._material_index(material_a), self._material_index(material_b)
        for key, value in values.items():
            if key not in PAIR_PROPERTIES:
                raise ValueError(f"unknown pair property {key!r}; valid: {PAIR_PROPERTIES}")
            if value < 0 or (key == "restitution" and value > 1):
                raise ValueError(f"{key} of pair ({material_a}, {material_b}) out of range: "
                                 f"{value}")
            self._pair_values[key][(min(a, b), max(a, b))] = float(value)

    def set_drag(self, viscosity: float = 0.0, fluid_density: float = 0.0,
                 drag_coefficient: float = 0.47) -> None:
        """Fluid drag on every body (effects/drag.py): linear Stokes drag F = -6 pi eta R v
        (3D; in 2D the same per-disk coefficient, 2D Stokes flow having no drag law) and
        quadratic drag F = -1/2 rho_f C_d A |v| v, A = pi R^2 (3D) or 2 R (2D, per depth)."""
        if viscosity < 0 or fluid_density < 0 or drag_coefficient < 0:
            raise ValueError("drag: viscosity, fluid_density and drag_coefficient must be >= 0")
        self._drag = (float(viscosity), float(fluid_density), float(drag_coefficient))

    # ---- bodies ----------------------------------------------------------------------------
    def add_body(self, position, radius: float, velocity=None, angular_velocity=None,
                 material: str = "default", mass: float | None = None,
                 inertia: float | None = None) -> int:
        """Add one disk (2D) or sphere (3D); returns its body index.

        mass defaults to density * area (2D, per unit depth) or density * volume (3D); inertia
        defaults to m r^2 / 2 (disk) or 2/5 m r^2 (sphere). A body of radius 0 is a point mass:
        no contact force has a moment about it, so it gets a unit-gyration inertia (= mass) that
        keeps M positive definite and never enters the motion."""
        return self.add_bodies([position], [radius], None if velocity is None else [velocity],
                               None if angular_velocity is None else [angular_velocity],
                               material, None if mass is None else [mass],
                               None if inertia is None else [inertia])[0]

    def add_bodies(self, positions, radii, velocities=None, angular_velocities=None,
                   material: str = "default", masses=None, inertias=None) -> list[int]:
        dim, rot = self.dim, rotational_dof(self.dim)
        positions = np.atleast_2d(np.asarray(positions, dtype=float))
        n = positions.shape[0]
        if positions.shape[1] != dim:
            raise ValueError(f"positions must have {dim} columns, got shape {positions.shape}")
        radii = np.broadcast_to(np.asarray(radii, dtype=float), (n,))
        if np.any(radii < 0) or not np.all(np.isfinite(radii)):
            raise ValueError("radius must be finite and >= 0")
        if not np.all(np.isfinite(positions)):
            raise ValueError("positions must be finite")
        velocities = np.zeros((n, dim)) if velocities is None else \
            np.broadcast_to(np.asarray(velocities, dtype=float), (n, dim))
        angular_velocities = np.zeros((n, rot)) if angular_velocities is None else \
            np.broadcast_to(np.asarray(angular_velocities, dtype=float).reshape(-1, rot), (n, rot))
        mat = self._material_index(material)
        density = self.materials[mat].density
        if masses is None:
            measure = np.pi * radii**2 if dim == 2 else 4.0 / 3.0 * np.pi * radii**3
            masses = density * measure
        masses = np.broadcast_to(np.asarray(masses, dtype=float), (n,))
        if np.any(masses <= 0):
            raise ValueError("mass must be > 0 (a radius-0 body needs an explicit mass)")
        if inertias is None:
            inertias = (0.5 if dim == 2 else 0.4) * masses * radii**2
            inertias = np.where(radii > 0, inertias, masses)
        inertias = np.broadcast_to(np.asarray(inertias, dtype=float), (n,))
        if np.any(inertias <= 0):
            raise ValueError("inertia must be > 0")
        first = len(self._bodies)
        for k in range(n):
            self._bodies.append((positions[k], radii[k], velocities[k], angular_velocities[k],
                                 mat, masses[k], inertias[k]))
        return list(range(first, first + n))

    @property
    def body_count(self) -> int:
        return len(self._bodies)

    def body_positions(self) -> np.ndarray:
        """(N, dim) centres of the bodies added so far."""
        return np.array([body[0] for body in self._bodies]).reshape(-1, self.dim)

    def plane_points(self) -> np.ndarray:
        """(P, dim) reference points of the planes added so far (a box: its corners' faces)."""
        return np.array([plane[0] for plane in self._planes]).reshape(-1, self.dim)

    # ---- walls -----------------------------------------------------------------------------
    def add_plane(self, point, normal, material: str = "default", amplitude=None,
                  frequency: float = 0.0, phase: float = 0.0, group: str | None = None,
                  pause: float = 0.0, start: float = 0.0, velocity=None, path=None) -> None:
        """An infinite plane; bodies live on the side the normal points to. A non-zero
        `amplitude` vector with `frequency` makes it translate as amplitude*sin(2 pi f t + phase)
        from time `start` on; `pause` > 0 rests that long after each period (tapping).
        A piston: `velocity` (a vector) moves it at that constant velocity from `start` on;
        `path` = (times, offsets) adds a piecewise-linear displacement (offsets: one vector
        per time), held at its first and last offsets outside the times."""
        point = np.asarray(point, dtype=float)
        if point.shape != (self.dim,):
            raise ValueError(f"plane point must have {self.dim} components")
        amplitude = np.zeros(self.dim) if amplitude is None else np.asarray(amplitude, float)
        if amplitude.shape != (self.dim,):
            raise ValueError(f"plane amplitude must have {self.dim} components")
        if frequency < 0 or pause < 0 or start < 0:
            raise ValueError(f"plane frequency, pause and start must be >= 0, got "
                             f"{frequency}, {pause}, {start}")
        velocity = np.zeros(self.dim) if velocity is None else np.asarray(velocity, float)
        if velocity.shape != (self.dim,):
            raise ValueError(f"plane velocity must have {self.dim} components")
        if path is not None:
            times = np.asarray(path[0], float).reshape(-1)
            offsets = np.asarray(path[1], float).reshape(times.size, self.dim)
            if times.size < 1 or np.any(np.diff(times) <= 0):
                raise ValueError("plane path times must be increasing")
            path = (times, offsets)
        self._planes.append((point, _unit(normal), self._material_index(material), amplitude,
                             float(frequency), float(phase),
                             group or f"plane{len(self._planes)}", float(pause), float(start),
                             velocity, path))

    def add_cylinder(self, center, radius: float, axis=None, angular_speed: float = 0.0,
                     material: str = "default", start: float = 0.0) -> None:
        """A cylindrical wall (2D: a circle) of the given radius with its inside as the
        domain, rotating about its axis at `angular_speed` [rad/s] from `start` on: a rotating
        drum (effects/drum.py). 3D: `axis` is its direction (required); close the ends with
        planes. The rotation is right-handed about the axis (2D: counter-clockwise)."""
        center = np.asarray(center, float)
        if center.shape != (self.dim,):
            raise ValueError(f"cylinder center must have {self.dim} components")
        if not radius > 0:
            raise ValueError(f"cylinder radius must be > 0, got {radius}")
        if self.dim == 2:
            axis = np.array([0.0, 0.0, 1.0])
        elif axis is None:
            raise ValueError("a 3D cylinder needs its axis")
        else:
            axis = _unit(axis)
        self._cylinders.append((center, axis, float(radius), float(angular_speed),
                                self._material_index(material), float(start)))

    def add_box(self, lower, upper, open_top: bool = False, material: str = "default",
                amplitude=None, frequency: float = 0.0, phase: float = 0.0,
                name: str = "box", pause: float = 0.0, start: float = 0.0) -> None:
        """An axis-aligned box of inward-facing planes; `open_top` leaves out the lid (the
        plane at the top of the last, vertical, axis). The whole box shakes as one."""
        lower, upper = np.asarray(lower, float), np.asarray(upper, float)
        if lower.shape != (self.dim,) or upper.shape != (self.dim,):
            raise ValueError(f"box corners must have {self.dim} components")
        if np.any(upper <= lower):
            raise ValueError(f"box upper corner {upper.tolist()} must exceed lower corner "
                             f"{lower.tolist()} on every axis")
        for axis in range(self.dim):
            e = np.zeros(self.dim)
            e[axis] = 1.0
            self.add_plane(lower, e, material, amplitude, frequency, phase, name, pause, start)
            if not (open_top and axis == self.dim - 1):
                self.add_plane(upper, -e, material, amplitude, frequency, phase, name, pause,
                               start)

    # ---- output ----------------------------------------------------------------------------
    def build(self) -> tuple[Model, State]:
        dim, rot = self.dim, rotational_dof(self.dim)
        n = len(self._bodies)
        cols = list(zip(*self._bodies)) if n else [[]] * 7
        position = np.array(cols[0], dtype=float).reshape(n, dim)
        radius = np.array(cols[1], dtype=float).reshape(n)
        velocity = np.array(cols[2], dtype=float).reshape(n, dim)
        angular_velocity = np.array(cols[3], dtype=float).reshape(n, rot)
        material = np.array(cols[4], dtype=np.int64).reshape(n)
        mass = np.array(cols[5], dtype=float).reshape(n)
        inertia = np.array(cols[6], dtype=float).reshape(n)

        n_mat = len(self.materials)
        tables = {}
        for name in PAIR_PROPERTIES:
            value = np.array([getattr(m, name) for m in self.materials])
            table = np.minimum(value[:, None], value[None, :])
            for (a, b), pair_value in self._pair_values[name].items():
                table[a, b] = table[b, a] = pair_value
            tables[name] = table
        friction = tables["friction"]

        w = len(self._planes)
        pcols = list(zip(*self._planes)) if w else [[]] * 11
        walls = Walls(point=np.array(pcols[0], float).reshape(w, dim),
                      normal=np.array(pcols[1], float).reshape(w, dim),
                      material=np.array(pcols[2], np.int64).reshape(w),
                      amplitude=np.array(pcols[3], float).reshape(w, dim),
                      frequency=np.array(pcols[4], float).reshape(w),
                      phase=np.array(pcols[5], float).reshape(w),
                      group=list(pcols[6]),
                      pause=np.array(pcols[7], float).reshape(w),
                      start=np.array(pcols[8], float).reshape(w),
                      velocity=np.array(pcols[9], float).reshape(w, dim),
                      path=list(pcols[10]))
        z = len(self._cylinders)
        ccols = list(zip(*self._cylinders)) if z else [[]] * 6
        cylinders = Cylinders(center=np.array(ccols[0], float).reshape(z, dim),
                              axis=np.array(ccols[1], float).reshape(z, 3),
                              radius=np.array(ccols[2], float).reshape(z),
                              angular_speed=np.array(ccols[3], float).reshape(z),
                              material=np.array(ccols[4], np.int64).reshape(z),
                              start=np.array(ccols[5], float).reshape(z))
        viscosity, fluid_density, drag_coefficient = self._drag
        area = np.pi * radius**2 if dim == 3 else 2.0 * radius
        drag_linear = 6.0 * np.pi * viscosity * radius
        drag_quadratic = 0.5 * fluid_density * drag_coefficient * area
        if dim == 2:
            orientation = np.zeros((n, 1))
        else:
            orientation = np.zeros((n, 4))
            orientation[:, 0] = 1.0
        model = Model(dim=dim, radius=radius, mass=mass, inertia=inertia, material=material,
                      material_names=self.material_names, friction=friction.reshape(n_mat, n_mat),
                      gravity=self.gravity.copy(), walls=walls,
                      restitution=tables["restitution"],
                      rolling_friction=tables["rolling_friction"],
                      cohesion=tables["cohesion"], bounce_speed=float(self.bounce_speed),
                      cohesion_range=float(self.cohesion_range), drag_linear=drag_linear,
                      drag_quadratic=drag_quadratic, cylinders=cylinders)
        state = State(0.0, position, orientation, velocity, angular_velocity)
        return model, state
