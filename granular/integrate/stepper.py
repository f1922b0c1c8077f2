"""The fixed-step QP scheme of Anitescu (2005), eq. (14)-(17)."""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, asdict

import numpy as np

from ..contact import ContactFinder, match_previous
from ..effects import effects_for
from ..model import SPEED_LIMIT
from ..neighbor import CellList
from ..qp import QPAssembler, OSQPSolver
from ..qp.solver import Solver, SolveStatus
from ..qp._kernels import map_multipliers
from . import _kernels

# Default eps-active margin as a fraction of the median radius (used when none is given).
DEFAULT_EPSILON_FRACTION = 0.25


class SimulationError(RuntimeError):
    """A step could not be completed (unsolved QP under on_unsolved='raise', NaN state)."""


@dataclass
class StepStats:
    step: int
    time: float
    contacts: int
    rows: int
    nnz: int
    iterations: int
    residual: float        # relative natural-map residual of the solution (qp/solver.py)
    violation: float       # m/s by which the solution leaves the contact cone (qp/solver.py)
    status: str
    solved: bool
    solver_setup: bool
    seconds_neighbor: float
    seconds_assembly: float
    seconds_solve: float
    seconds_integrate: float
    min_gap: float
    epsilon: float = 0.0      # the active-set margin this step used (grows with adaptive_epsilon)

    def as_dict(self) -> dict:
        return asdict(self)


class Simulation:
    """Advances a (Model, State) by the QP time-stepping scheme.

    Each step: eps-active set (eq. 15) by cell list, the QP of eq. (16) with k of eq. (17),
    solve, then q += h v with the new velocity. `history` keeps one StepStats per step.

    cone: 'polyhedral' (eq. 16, default) or 'exact' (eq. 18; a solver with "exact" in its
    `cones`, e.g. DualSolver or ClarabelSolver).

    fallback_solver: a step the solver leaves unsolved (after its own retry) is solved again by
    this one (a solver object, or 'auto': Clarabel, interior point, no warm start, unless the
    solver is Clarabel already); None (default) turns it off. `granular run` uses 'auto'
    (config run.solver.fallback). A step solved by the fallback says so in its status
    ("fallback clarabel: ...") and in a RuntimeWarning.

    on_unsolved: a step that stays unsolved after the fallback: 'warn' (default) keeps going
    with the solver's best iterate and records it in the stats and a warning; 'raise' stops
    with SimulationError.

    max_recovery_speed: caps the -Phi/h term of penetrating contacts (eq. 16 bounds), so an
    overlap separates at most at this speed [m/s]; None (default) is the paper's scheme.

    adaptive_epsilon: a contact is active when Phi - h (closing speed) <= epsilon, with the
    relative normal velocity of the pair (or of body and wall, plus h |g|), so a body faster
    than epsilon / h cannot pass through a wall or another body unseen, while bodies moving
    together keep the plain epsilon (default True; False: Phi <= epsilon as given).

    domain: (lower, upper) corners of a box every body centre must stay in; a step that
    would take a body out stops with SimulationError naming the body and the step, before
    the state changes. None: no check.
    """

    def __init__(self, model, state, step_size: float, epsilon: float | None = None,
                 cone_facets: int = 8, solver=None, on_unsolved: str = "warn",
                 cone: str = "polyhedral", max_recovery_speed: float | None = None,
                 adaptive_epsilon: bool = True, domain=None, fallback_solver=None):
        if not step_size > 0:
            raise ValueError(f"step_size must be > 0, got {step_size}")
        if on_unsolved not in ("warn", "raise"):
            raise ValueError(f"on_unsolved must be 'warn' or 'raise', got {on_unsolved!r}")
        self.model = model
        self.state = state
        self.h = float(step_size)
        self.epsilon = self._default_epsilon(model) if epsilon is None else float(epsilon)
        if not self.epsilon >= 0:
            raise ValueError(f"epsilon must be >= 0, got {epsilon}")
        self.effects = effects_for(model, cone_facets, state, self.h, cone, max_recovery_speed)
        self.cone_facets = self.effects["friction"].facets if "friction" in self.effects else 1
        self.solver = solver or OSQPSolver()
        if not isinstance(self.solver, Solver):
            raise TypeError(f"solver {self.solver!r} lacks the Solver protocol's name, cones, "
                            f"solve and reset (granular/qp/solver.py)")
        # cone: "polyhedral" (eq. 16, cone_facets rows) or "exact" (eq. 18, rows [n; t1; t2])
        if cone not in self.solver.cones:
            raise ValueError(f"solver {self.solver.name!r} cannot solve cone={cone!r}; it "
                             f"supports {self.solver.cones}")
        self.cone = cone
        self.on_unsolved = on_unsolved
        if max_recovery_speed is not None and not max_recovery_speed > 0:
            raise ValueError(f"max_recovery_speed must be > 0 or None, got {max_recovery_speed}")
        self.max_recovery_speed = max_recovery_speed
        self.adaptive_epsilon = bool(adaptive_epsilon)
        self.domain = None
        if domain is not None:
            lower, upper = (np.asarray(c, float).reshape(model.dim) for c in domain)
            if not np.all(upper > lower):
                raise ValueError(f"domain upper corner {upper.tolist()} must exceed the lower "
                                 f"corner {lower.tolist()} on every axis")
            self.domain = (lower, upper)
        if fallback_solver == "auto":
            fallback_solver = None
            if self.solver.name != "clarabel":
                from ..qp import ClarabelSolver
                fallback_solver = ClarabelSolver()
        self.fallback_solver = fallback_solver
        self.fallbacks = 0  # steps the fallback solver had to solve
        self.cell_list = CellList(model.radius, model.dim)
        self.contact_finder = ContactFinder(model.dim, capacity=max(64, 4 * model.body_count))
        rolling = self.effects.get("rolling")
        self.assembler = rolling.assembler(model, self.cone_facets, cone, max_recovery_speed) \
            if rolling else QPAssembler(model, self.cone_facets, cone, max_recovery_speed)
        # issue 7 hooks: only the effects that have one are ever called (effects/__init__.py)
        self._contact_sources = [e for e in self.effects.values() if hasattr(e, "add_contacts")]
        self._contact_forces = [e for e in self.effects.values()
                                if hasattr(e, "add_contact_forces")]
        self._bound_effects = [e for e in self.effects.values() if hasattr(e, "adjust_bounds")]
        self.sqrt_mass = self.assembler.sqrt_mass
        self.mass_diagonal = self.sqrt_mass**2
        self._force = np.zeros(self.assembler.n_vars)
        self._static_wall_velocity = np.zeros((model.walls.count, model.dim))
        self._gravity_magnitude = float(np.linalg.norm(model.gravity))
        self._previous_keys = np.zeros(0, np.int64)
        self._previous_row_start = np.zeros(1, np.int64)
        self._previous_impulse = np.zeros(0)
        self.step_count = 0
        self.history: list[StepStats] = []
        self.contacts = None
        self.impulse = np.zeros(0)

    @staticmethod
    def _default_epsilon(model) -> float:
        positive = model.radius[model.radius > 0]
        if positive.size == 0:
            raise ValueError("epsilon must be given for a scene of point masses (radius 0)")
        return DEFAULT_EPSILON_FRACTION * float(np.median(positive))

    def body_margins(self) -> np.ndarray | None:
        """Per-body growth of the neighbor search's reach this step (adaptive_epsilon): the
        distance the body can travel, h (|v_i| + h |g|), so every pair that could close within
        the step is a candidate; the contact kernel then keeps those whose relative closing
        speed can actually bring them within eps (a shaken bed moving as one keeps eps).
        None when off."""
        if not self.adaptive_epsilon or self.model.body_count == 0:
            return None
        speed = np.sqrt(np.einsum("ij,ij->i", self.state.velocity, self.state.velocity))
        return self.h * (speed + self.h * self._gravity_magnitude)

    def _check_finite_state(self) -> None:
        state = self.state
        for name in ("position", "velocity", "angular_velocity", "orientation"):
            values = getattr(state, name)
            bad = ~np.all(np.isfinite(values), axis=1)
            if bad.any():
                body = int(np.flatnonzero(bad)[0])
                raise SimulationError(f"step {self.step_count} (t={state.time:.6g} s): body "
                                      f"{body} has a non-finite {name} {values[body].tolist()}")

    def _check_domain(self, position) -> None:
        lower, upper = self.domain
        outside = np.any((position < lower) | (position > upper), axis=1)
        if outside.any():
            body = int(np.flatnonzero(outside)[0])
            raise SimulationError(
                f"step {self.step_count} (t={self.state.time:.6g} s): body {body} would leave "
                f"the domain [{lower.tolist()}, {upper.tolist()}] (to {position[body].tolist()}, "
                f"velocity {self.state.velocity[body].tolist()}); {int(outside.sum())} "
                f"bodies outside")

    def _solve(self, qp, warm_x, warm_impulse):
        """The solver, then (a step it leaves unsolved) the fallback solver, which must say so."""
        result = self.solver.solve(qp, warm_x, warm_impulse)
        if result.solved or self.fallback_solver is None:
            return result
        second = self.fallback_solver.solve(qp, warm_x, warm_impulse)
        name, first = self.fallback_solver.name, self.solver.name
        warnings.warn(f"step {self.step_count} (t={self.state.time:.6g} s): {first} left the QP "
                      f"unsolved ({result.message!r}, {result.iterations} iterations); "
                      f"fallback {name}: {second.message!r}", RuntimeWarning, stacklevel=3)
        if not second.solved and np.all(np.isfinite(result.x)) \
                and second.status is not SolveStatus.INFEASIBLE:
            return result
        self.fallbacks += 1
        second.detail = f"fallback {name}: {second.detail} ({first}: {result.message})"
        second.iterations += result.iterations
        return second

    # ---------------------------------------------------------------------------------------
    def _check_bounded(self, v_new: np.ndarray, impulse: np.ndarray) -> None:
        """A step's velocities (rim speed for spins) stay below SPEED_LIMIT and its impulses
        finite, or the run stops before the state takes them."""
        model = self.model
        v = v_new.reshape(model.body_count, model.dof_per_body)
        speed = np.maximum(np.abs(v[:, :model.dim]).max(axis=1),
                           np.abs(v[:, model.dim:]).max(axis=1) * model.radius)
        if speed.max() > SPEED_LIMIT:
            bad = int(np.argmax(speed))
            raise SimulationError(f"step {self.step_count}: body {bad} would move at "
                                  f"{speed[bad]:.3g} m/s, faster than light: the scene has blown "
                                  f"up (gravity, drive or recovery speed too large?)")
        if not np.all(np.isfinite(impulse)):
            raise SimulationError(f"step {self.step_count}: non-finite contact impulse")

    def step(self) -> StepStats:
        model, state, h = self.model, self.state, self.h
        t = state.time
        self._check_finite_state()
        walls = self.effects.get("kinematic_walls")
        wall_point = walls.points(t) if walls else model.walls.point
        wall_velocity = walls.velocity(t, h) if walls else self._static_wall_velocity

        t0 = time.perf_counter()
        margin = self.body_margins()
        pair_start, pair_j = self.cell_list.update(state.position, self.epsilon, margin)
        wall_margin = h * np.sqrt(np.sum(wall_velocity**2, axis=1))
        adaptive = margin is not None
        contacts = self.contact_finder.find(
            model, state.position, self.epsilon, pair_start, pair_j, wall_point, wall_margin,
            state.velocity, wall_velocity, h if adaptive else 0.0,
            h * h * self._gravity_magnitude if adaptive else 0.0)
        # the largest reach any contact of this step had (StepStats.epsilon)
        epsilon = self.epsilon + (2.0 * float(margin.max()) if adaptive else 0.0)
        for effect in self._contact_sources:
            contacts, wall_velocity = effect.add_contacts(t, state.position, epsilon, contacts,
                                                          wall_velocity)
        previous_index, same = match_previous(self._previous_keys, contacts.key)
        t1 = time.perf_counter()

        v = state.generalized_velocity()
        force = self._force
        force[:] = 0.0
        for effect in self.effects.values():
            add = getattr(effect, "add_forces", None)
            if add is not None:
                add(t, force)
        for effect in self._contact_forces:
            effect.add_contact_forces(contacts, force)
        momentum = self.mass_diagonal * v + h * force  # -k of eq. (17)
        qp = self.assembler.assemble(contacts, h, momentum, wall_velocity, same)
        for effect in self._bound_effects:
            effect.adjust_bounds(qp, contacts, momentum / self.mass_diagonal, wall_velocity, h)
        warm_impulse = np.empty(qp.n_rows)
        map_multipliers(previous_index, self._previous_row_start, self._previous_impulse,
                        qp.row_start, warm_impulse)
        t2 = time.perf_counter()

        result = self._solve(qp, self.sqrt_mass * v, warm_impulse)
        t3 = time.perf_counter()

        v_new = result.x / self.sqrt_mass
        if not np.all(np.isfinite(v_new)):
            bad = int(np.flatnonzero(~np.isfinite(v_new))[0] // model.dof_per_body)
            raise SimulationError(f"step {self.step_count}: non-finite velocity of body {bad} "
                                  f"(solver status {result.message!r})")
        if not result.solved:
            message = (f"step {self.step_count} (t={t:.6g} s): QP not solved "
                       f"(status {result.message!r}, {result.iterations} iterations)")
            if result.status is SolveStatus.INFEASIBLE:
                # no velocity satisfies the rows (a body wedged between walls closer than its
                # diameter): the iterate means nothing, so never go on with it
                deepest = int(np.argmin(contacts.gap))
                raise SimulationError(
                    f"{message}: the contact rows cannot all hold, e.g. a body wedged between "
                    f"walls closer than its diameter; deepest contact: body "
                    f"{int(contacts.body_a[deepest])} with "
                    + (f"body {int(contacts.body_b[deepest])}" if contacts.body_b[deepest] >= 0
                       else f"wall {int(contacts.wall[deepest])}")
                    + f", gap {float(contacts.gap[deepest]):.3g} m")
            if self.on_unsolved == "raise":
                raise SimulationError(message)
            warnings.warn(message, RuntimeWarning, stacklevel=2)
        self._check_bounded(v_new, result.impulse)
        if self.domain is not None:
            self._check_domain(state.position + h * v_new.reshape(
                model.body_count, -1)[:, :model.dim])
        state.set_generalized_velocity(v_new)
        _kernels.advance(state.position, state.orientation, state.velocity,
                         state.angular_velocity, h)
        state.time = t + h
        t4 = time.perf_counter()

        self._previous_keys = contacts.key.copy()
        self._previous_row_start = qp.row_start.copy()
        self._previous_impulse = result.impulse
        self.contacts = contacts
        self.impulse = result.impulse
        stats = StepStats(self.step_count, state.time, contacts.count, qp.n_rows, qp.nnz,
                          result.iterations, result.residual, result.violation,
                          result.message, result.solved, result.setup, t1 - t0, t2 - t1,
                          t3 - t2, t4 - t3,
                          float(contacts.gap.min()) if contacts.count else float("inf"),
                          epsilon)
        self.step_count += 1
        self.history.append(stats)
        return stats

    def run(self, steps: int, callback=None) -> None:
        for _ in range(int(steps)):
            stats = self.step()
            if callback is not None:
                callback(self, stats)

    # ---- checkpoint / resume ------------------------------------------------------------------
    def warm_start_data(self) -> dict:
        """What the next step's warm start depends on (saved in checkpoints)."""
        return dict(keys=self._previous_keys, row_start=self._previous_row_start,
                    impulse=self._previous_impulse)

    def restore_warm_start(self, keys, row_start, impulse, step_count: int) -> None:
        self._previous_keys = np.asarray(keys, np.int64)
        self._previous_row_start = np.asarray(row_start, np.int64)
        self._previous_impulse = np.asarray(impulse, float)
        self.step_count = int(step_count)

    def reset_solver(self) -> None:
        """Drop the solver's internal state (OSQP's factorization and adapted rho), so the next
        step starts it afresh. A checkpoint does this in the running and in the resumed run
        alike, which makes a resumed trajectory identical to an uninterrupted one."""
        self.solver.reset()

    # ---- observables ------------------------------------------------------------------------
    def kinetic_energy(self) -> float:
        v = self.state.generalized_velocity()
        return 0.5 * float(v @ (self.mass_diagonal * v))

    def potential_energy(self) -> float:
        return -float(np.sum(self.model.mass * (self.state.position @ self.model.gravity)))
