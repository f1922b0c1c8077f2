"""The fixed-step QP scheme of Anitescu (2005), eq. (14)-(17)."""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, asdict, replace

import numpy as np

from ..contact import ContactFinder, left_out_overlap, match_previous, merge_kept
from ..effects import HOOKS, StepContext, effects_for
from ..effects.coulomb import CoulombFixedPoint
from ..model import SPEED_LIMIT
from ..neighbor import CellList
from ..effects.rolling import RollingResistance
from ..qp import QPAssembler, OSQPSolver, solver_by_name
from ..qp.auto import auto_cone, auto_overlap_recovery
from ..qp import _kernels as qp_kernels
from ..qp.assembly import sliding_facets
from ..qp.solver import Solver, SolveStatus
from . import _kernels
from .settings import StepSettings

# Default eps-active margin as a fraction of the median radius (used when none is given).
DEFAULT_EPSILON_FRACTION = 0.25
# Solves a step may add when its solved velocity closes contacts it left out (recheck_contacts),
# and the overlap (a fraction of eps) a left-out contact may end the step with before it does
MAX_RECHECKS = 8
RECHECK_OVERLAP = 1e-3
# A step whose rows no velocity satisfies (the fallback proved it) with its deepest overlap at
# most this fraction of the smaller radius there is solved again without the overlaps'
# recovery (the -Phi/h > 0 of eq. 16 / 18 dropped: v = the box's motion then satisfies every
# row, so it is solved); deeper, the scene itself is wrong (a body wedged between walls closer
# than its diameter) and the run stops. A dense bed shaken with high friction (mu = 1) in a
# box reaches such a step with overlaps of ~1-2 % of a radius: the relaxed cone lifts a
# contact that slides along a wall by h mu |v_t|, so a bed packed wall to wall cannot rise
# while its overlaps push it apart, at any fraction of their recovery (docs/effects.md).
SHALLOW_OVERLAP = 0.1


def deepest_overlap(contacts, radius, ids=None) -> tuple[float, str]:
    """The deepest overlap of the contacts over the smaller radius of its pair (a wall
    contact's: the body's; 0 where nothing overlaps) and the contact, named: its bodies
    (ids: their global ids, else the indices) and gap."""
    if contacts.count == 0:
        return 0.0, "no contact"
    b = contacts.body_b
    smaller = np.where(b >= 0, np.minimum(radius[contacts.body_a], radius[np.maximum(b, 0)]),
                       radius[contacts.body_a])
    depth = np.maximum(-contacts.gap, 0.0) / np.maximum(smaller, 1e-300)
    c = int(np.argmax(depth))
    ids = np.arange(radius.shape[0]) if ids is None else ids
    other = f"body {int(ids[b[c]])}" if b[c] >= 0 else f"wall {int(contacts.wall[c])}"
    return float(depth[c]), (f"body {int(ids[contacts.body_a[c]])} with {other}, gap "
                             f"{float(contacts.gap[c]):.3g} m, {100 * depth[c]:.2g} % of its "
                             f"radius")


def recovery_dropped(qp, contacts, step_size, recovery):
    """qp without its overlaps' recovery (qp/_kernels.drop_recovery; recovery: the
    settings' (share, cap) the bounds were made with), the same pattern."""
    lower = qp.lower.copy()
    qp_kernels.drop_recovery(contacts.gap, step_size, recovery, qp.row_start,
                             getattr(qp, "cone", "polyhedral") == "exact", lower)
    return replace(qp, lower=lower, same_pattern=True)


def dropped_note(where: str, infeasible, relaxed) -> tuple[str, str]:
    """The warning's text and the status detail of a step solved without the recovery."""
    warning = (f"no velocity undoes the overlaps at the speed their recovery asks (deepest: "
               f"{where}); solved without the recovery, the overlaps kept this step: "
               f"{relaxed.message!r}")
    detail = "; ".join(filter(None, [
        f"overlaps' recovery dropped, infeasible with it (deepest: {where}; "
        f"{infeasible.message})", relaxed.detail]))
    return warning, detail


class SimulationError(RuntimeError):
    """A step could not be completed (unsolved QP under on_unsolved='raise', NaN state)."""


def speeds(velocity: np.ndarray) -> np.ndarray:
    """|v_i| per body."""
    return np.sqrt(np.einsum("ij,ij->i", velocity, velocity))


def warm_start_data(keys, row_start, impulse, normal) -> dict:
    """A stepper's warm start as checkpoints keep it (warm_ + each name): the contacts' keys,
    row_start and impulses, and their normals, which turn the friction impulses into the
    next step's tangent basis (qp/_kernels.turn_tangential); left out while unknown (resumed
    from a checkpoint that had none, before the first step)."""
    data = dict(keys=keys, row_start=row_start, impulse=impulse)
    if normal is not None:
        data["normal"] = normal
    return data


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
    # the largest eps-active reach any contact of the step had: epsilon, plus twice the
    # largest per-body margin under adaptive_epsilon
    largest_reach: float = 0.0
    # solves the recheck of the contact set added (recheck_contacts; iterations include them)
    rechecks: int = 0

    def as_dict(self) -> dict:
        return asdict(self)


class Simulation:
    """Advances a (Model, State) by the QP time-stepping scheme.

    Each step: eps-active set (eq. 15) by cell list, the QP of eq. (16) with k of eq. (17),
    solve, then q += h v with the new velocity. `history` keeps one StepStats per step.

    The stepper's settings are a StepSettings (integrate/settings.py): given whole
    (settings=), or as its fields: Simulation(model, state, 1e-3, epsilon=5e-4, cone="exact").
    solver: a Solver (qp/solver.py), or a registered name ("auto", "dual", ...: qp.
    solver_by_name, at its own tolerance, `auto` at its knee for the scene and step);
    default `default_solver` (OSQPSolver()). cone="auto": the one `auto_cone` picks for the
    scene's dimension and effects and that solver (qp/auto.py), as a config's `run.cone:
    auto` does; the resolved cone is the one in `settings`.
    """

    @staticmethod
    def default_solver(model, settings: StepSettings) -> Solver:
        """The solver of a Simulation given none: OSQP, whose 1e-6 tolerance the Python API's
        users and the tests' figures assume (the config's default is `auto`). The test suite's
        `--solver NAME` replaces it to run the hard cases with every solver."""
        return OSQPSolver()

    def __init__(self, model, state, step_size: float | None = None, solver=None,
                 settings: StepSettings | None = None, **options):
        if settings is None:
            settings = StepSettings(step_size=step_size, **options)
        elif step_size is not None or options:
            raise TypeError("give the stepper's settings either as settings= or as fields, "
                            "not both")
        if settings.epsilon is None:
            settings = replace(settings, epsilon=self._default_epsilon(model))
        rolling = RollingResistance.wanted(model)
        if settings.cone == "auto":
            # no solver given: default_solver's, OSQP
            name = solver if isinstance(solver, str) else getattr(solver, "name", "osqp")
            settings = replace(settings, cone=auto_cone(model.dim, name, rolling))
        if isinstance(solver, str):
            solver = solver_by_name(solver, dim=model.dim, cone=settings.cone,
                                    step_size=settings.step_size, rolling=rolling)
        self.solver = solver or self.default_solver(model, settings)
        if not isinstance(self.solver, Solver):
            raise TypeError(f"solver {self.solver!r} lacks the Solver protocol's name, cones, "
                            f"solve and reset (granular/qp/solver.py)")
        if settings.overlap_recovery == "auto":
            settings = replace(settings, overlap_recovery=auto_overlap_recovery(
                model.dim, self.solver.name, rolling))
        self.model = model
        self.state = state
        self.settings = settings
        self.effects = effects_for(model, settings)
        self.cone_facets = sliding_facets(model, settings.cone_facets)
        if settings.cone not in self.solver.cones:
            raise ValueError(f"solver {self.solver.name!r} cannot solve cone={settings.cone!r}; "
                             f"it supports {self.solver.cones}")
        self.domain = self._domain_box(model, settings.domain)
        self.fallback_solver = self._fallback(settings.fallback_solver)
        if settings.friction_model == "coulomb":
            self.solver = CoulombFixedPoint(self.solver)
            if self.fallback_solver is not None:
                self.fallback_solver = CoulombFixedPoint(self.fallback_solver)
        self.fallbacks = 0  # steps the fallback solver had to solve
        self.recoveries_dropped = 0  # solves made again without the overlaps' recovery (_solve)
        self.cell_list = CellList(model.radius, model.dim)
        self.contact_finder = ContactFinder(model.dim, capacity=max(64, 4 * model.body_count))
        # the recheck follows the velocities, as the reach of adaptive_epsilon does
        self._recheck = settings.recheck_contacts and settings.adaptive_epsilon \
            and model.body_count > 0
        # two, taken in turn: a recheck compares its set with the one the last solve used,
        # whose arrays must stay intact while the new one is found
        self._recheck_finders = [ContactFinder(model.dim, capacity=max(64, 4 * model.body_count))
                                 for _ in range(2 if self._recheck else 0)]
        self.rechecked_steps = 0  # steps solved again with the contacts the recheck found
        self.rechecks = 0         # those solves (at most MAX_RECHECKS a step)
        # each hook is called only on the effects that override it (effects/base.py)
        self._hooks = {hook: [e for e in self.effects.values() if type(e).overrides(hook)]
                       for hook in HOOKS}
        self.assembler = self._assembler()
        self.sqrt_mass = self.assembler.sqrt_mass
        self.mass_diagonal = self.sqrt_mass**2
        self._force = np.zeros(self.assembler.n_vars)
        self._walls_move = bool(np.any(model.walls.moving))
        self._static_wall_velocity = np.zeros((model.walls.count, model.dim))
        self._wall_motion_at = (None,)
        self._gravity_magnitude = float(np.linalg.norm(model.gravity))
        self._margin = np.empty(model.body_count)        # _travel's, reused every search
        self._searched_margin = np.zeros(model.body_count)  # the last search's (_search)
        self._previous_keys = np.zeros(0, np.int64)
        self._previous_row_start = np.zeros(1, np.int64)
        self._previous_impulse = np.zeros(0)
        self._previous_normal = np.zeros((0, model.dim))
        self.step_count = 0
        self.history: list[StepStats] = []
        self.contacts = None
        self.impulse = np.zeros(0)

    @property
    def step_size(self) -> float:
        return self.settings.step_size

    @property
    def epsilon(self) -> float:
        return self.settings.epsilon

    @staticmethod
    def _domain_box(model, domain):
        if domain is None:
            return None
        lower, upper = (np.asarray(c, float).reshape(model.dim) for c in domain)
        if not np.all(upper > lower):
            raise ValueError(f"domain upper corner {upper.tolist()} must exceed the lower "
                             f"corner {lower.tolist()} on every axis")
        return lower, upper

    def _fallback(self, fallback):
        if fallback != "auto":
            return fallback
        if self.solver.name == "clarabel":
            return None
        from ..qp import ClarabelSolver
        return ClarabelSolver()

    def _assembler(self) -> QPAssembler:
        """The QP assembler, with the row family of the effect that brings one (or the
        cone's)."""
        families = [e.rows() for e in self._hooks["rows"]]
        if len(families) > 1:
            raise ValueError(f"effects {[e.name for e in self._hooks['rows']]} each bring "
                             f"their own rows; at most one can")
        return QPAssembler(self.model, self.cone_facets, self.settings.cone,
                           self.settings.max_recovery_speed,
                           rows=families[0] if families else None,
                           overlap_recovery=self.settings.overlap_recovery)

    @staticmethod
    def _default_epsilon(model) -> float:
        positive = model.radius[model.radius > 0]
        if positive.size == 0:
            raise ValueError("epsilon must be given for a scene of point masses (radius 0)")
        return DEFAULT_EPSILON_FRACTION * float(np.median(positive))

    def _travel(self, velocity_after=None) -> tuple[np.ndarray | None, float]:
        """(margins, reach) of the neighbor search this step (adaptive_epsilon; (None, eps)
        when off). margins: each body's growth of the search's reach, the distance it can
        travel relative to the bodies' mean motion, h (|v_i - v_mean| + h |g|). A pair closes
        by at most h |v_i - v_j|, no more than the sum of its two margins, so every pair that
        could close within the step is a candidate, and a bed shaken or falling as one keeps
        small cells (to |v_i| alone the 2D quickstart's box, at up to 9 m/s, made cells of a
        metre). The contact kernel keeps the candidates whose closing speed can bring them
        within eps, and tests every body against the walls on their relative velocity.
        reach: eps plus twice the largest travel of a body, h (|v_i| + h |g|): the widest
        eps-active range a contact with a still or moving boundary can need (StepContext.
        reach, which the drum's contacts use). velocity_after (the recheck): of both
        velocities, the larger."""
        if not self.settings.adaptive_epsilon or self.model.body_count == 0:
            return None, self.epsilon
        h = self.step_size
        after = self.state.velocity[:0] if velocity_after is None else velocity_after
        fastest = _kernels.travel(self.state.velocity, after, h, self._gravity_magnitude,
                                  self._margin)
        return self._margin, self.epsilon + 2.0 * h * (fastest + h * self._gravity_magnitude)

    def _check_finite_state(self) -> None:
        state = self.state
        for name in ("position", "velocity", "angular_velocity", "orientation"):
            values = getattr(state, name)
            body = _kernels.first_non_finite_row(values)
            if body >= 0:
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

    # ---- one step ---------------------------------------------------------------------------
    def step(self) -> StepStats:
        self._check_finite_state()
        t0 = time.perf_counter()
        ctx, contacts = self._find_contacts(self.contact_finder)
        seconds = dict(neighbor=time.perf_counter() - t0, assembly=0.0, solve=0.0)
        v = self.state.generalized_velocity()
        qp, result = self._contact_solve(ctx, contacts, v, seconds)
        rechecks = 0
        for recheck in range(MAX_RECHECKS if self._recheck else 0):
            t = time.perf_counter()
            missed = self._missed_contacts(contacts, result.x / self.sqrt_mass,
                                           self._recheck_finders[recheck % 2])
            seconds["neighbor"] += time.perf_counter() - t
            if missed is None:
                break
            rechecks += 1
            solved = (contacts.key.copy(), qp.row_start.copy(), result.impulse,
                      contacts.normal.copy())
            ctx, contacts = missed
            done = result.iterations
            qp, result = self._contact_solve(ctx, contacts, v, seconds, solved)
            result.iterations += done
        if rechecks == MAX_RECHECKS:   # its last solve was not rechecked: the log says so
            result.detail = "; ".join(filter(None, [
                result.detail, f"contact recheck stopped after {MAX_RECHECKS} solves"]))
        self.rechecks += rechecks
        self.rechecked_steps += rechecks > 0
        t = time.perf_counter()
        v_new = result.x / self.sqrt_mass
        self._apply_failure_policy(result, v_new, contacts)
        self._check_bounded(v_new, result.impulse)
        t3 = time.perf_counter()
        seconds["solve"] += t3 - t
        self._integrate(v_new)
        for effect in self._hooks["after_step"]:
            effect.after_step(ctx, result)
        t4 = time.perf_counter()
        self._previous_keys = contacts.key.copy()
        self._previous_row_start = qp.row_start.copy()
        self._previous_impulse = result.impulse
        self._previous_normal = contacts.normal.copy()
        self.contacts = contacts
        self.impulse = result.impulse
        stats = StepStats(
            step=self.step_count, time=self.state.time, contacts=contacts.count,
            rows=qp.n_rows, nnz=qp.nnz, iterations=result.iterations,
            residual=result.residual, violation=result.violation, status=result.message,
            solved=result.solved, solver_setup=result.setup,
            seconds_neighbor=seconds["neighbor"], seconds_assembly=seconds["assembly"],
            seconds_solve=seconds["solve"], seconds_integrate=t4 - t3,
            min_gap=float(contacts.gap.min()) if contacts.count else float("inf"),
            largest_reach=ctx.reach, rechecks=rechecks)
        self.step_count += 1
        self.history.append(stats)
        return stats

    def _contact_solve(self, ctx, contacts, v, seconds, solved=None):
        """The QP of the contacts and its solution (with the effects' after-solve stages);
        adds the assembly and solve times to `seconds`. Warm-started from the last step's
        impulses, or (a recheck) from those of `solved` = (keys, row_start, impulse, normal),
        the solve of this step it extends."""
        t1 = time.perf_counter()
        keys, row_start, impulse, normal = solved or (
            self._previous_keys, self._previous_row_start, self._previous_impulse,
            self._previous_normal)
        previous_index, same = match_previous(keys, contacts.key)
        free_momentum = self._free_momentum(ctx, contacts, v)
        qp = self._assemble(ctx, contacts, free_momentum, same and solved is None)
        warm_impulse = self.assembler.warm_start(previous_index, row_start, impulse, normal,
                                                 qp.row_start, contacts.normal)
        t2 = time.perf_counter()

        def solve(problem, warm_x, warm_impulse):
            return self._solve(problem, warm_x, warm_impulse, contacts)

        result = solve(qp, self.sqrt_mass * v, warm_impulse)
        for effect in self._hooks["after_solve"]:
            result = effect.after_solve(ctx, qp, result, solve)
        seconds["assembly"] += t2 - t1
        seconds["solve"] += time.perf_counter() - t2
        return qp, result

    def _missed_contacts(self, contacts, v_new, finder):
        """The recheck (settings.recheck_contacts): the contacts active by the step's starting
        or its solved velocity, with those the solve had, if one the step left out would end
        it overlapping, else None.
        The activation measures the closing speed at the step's start; the solve can change it
        within the step (a bounce, a push through a chain), and a pair it then closes overlaps
        by up to h times that speed before the next step sees it."""
        model = self.model
        # contiguous, as the search's own velocities are: one compiled build_contacts, not two
        after = np.ascontiguousarray(
            v_new.reshape(model.body_count, model.dof_per_body)[:, :model.dim])
        search = self._pairs_may_close(after, self.state.velocity)
        if not self._hooks["extra_contacts"]:      # a drum's contacts come from a find only
            if search and not self._pairs_cover(after):
                self._search(self._travel(after)[0])
                search = False
            if not self._left_out_overlap(contacts, after):
                return None
        ctx, found = self._find_contacts(finder, after, search)
        union = merge_kept(contacts, found, model.walls.count)
        index, _ = match_previous(contacts.key, union.key)
        new = np.flatnonzero(index < 0)
        if new.size == 0:
            return None
        b, w = union.body_b[new], union.wall[new]
        other = np.empty((new.size, model.dim))
        pair = b >= 0
        other[pair] = after[b[pair]]
        other[~pair] = ctx.wall_velocity[w[~pair]]
        closing = -np.einsum("ij,ij->i", after[union.body_a[new]] - other, union.normal[new])
        if np.all(union.gap[new] - self.step_size * closing >= -RECHECK_OVERLAP * self.epsilon):
            return None
        return ctx, union

    def _search(self, margin) -> None:
        """The neighbor search's candidate pairs for the margins of _travel (kept for
        _pairs_cover)."""
        self._pairs = self.cell_list.update(self.state.position, self.epsilon, margin)
        if margin is not None:
            self._searched_margin[:] = margin

    def _pairs_cover(self, after) -> bool:
        """Whether the last search's pairs hold every pair that could end the step
        overlapping at the solved velocity `after`, so that _left_out_overlap may ask them
        without a new search. A pair they lack is farther apart than eps + m_a + m_b (m the
        margins they were searched with) and closes by at most h |v_a - w| + h |v_b - w| for
        any w: if h |v_i - mean v| <= m_i + eps / 2 for every body, it ends the step apart. A
        step whose solve slows the bed's relative motion (a landing, a push that stops it)
        keeps its searched pairs."""
        return bool(_kernels.within_margins(after, self.step_size, self._searched_margin,
                                            0.5 * self.epsilon * (1.0 - 1e-9)))

    def _left_out_overlap(self, contacts, after) -> bool:
        """Whether a candidate pair or plane contact the set leaves out would end the step
        overlapping by more than RECHECK_OVERLAP eps at the solved velocity `after`: the
        question _missed_contacts asks of the contacts it would build, answered on the
        candidates (contact/_kernels.left_out_overlap). Its bound is loosened by rounding's
        size, so it never says no where the built contacts say yes: where it says yes they
        are built and decide."""
        wall_point, wall_velocity = self._wall_motion(self.state.time)
        pair_start, pair_j = self._pairs
        limit = -RECHECK_OVERLAP * self.epsilon * (1.0 - 1e-9)
        return left_out_overlap(self.model, self.state.position, after, pair_start, pair_j,
                                wall_point, wall_velocity, contacts.key, self.step_size, limit)

    def _pairs_may_close(self, after, before) -> bool:
        """Whether a pair the neighbor search did not propose could end the step overlapping.
        Such a pair was not active, Phi > eps + h max(0, c) with c its closing speed at the
        start, and overlaps at the end, Phi < h c' with c' the solved one's: so
        h (c' - c) > eps, and c' - c <= |dv_a - dv_b| <= 2 max_i |dv_i - mean dv| (dv the
        step's change of velocity, after - before). A bed pushed as one, or falling, changes
        its velocities alike and needs no new search; the walls' contacts are rechecked in any
        case."""
        return 2.0 * self.step_size * _kernels.largest_spread(after, before) > self.epsilon

    def _wall_motion(self, t: float):
        """The walls' points at t and their mean velocity over the step (kept for t: a step's
        search and its recheck both ask)."""
        walls = self.model.walls
        if not self._walls_move:
            return walls.point, self._static_wall_velocity
        h = self.step_size
        if self._wall_motion_at[0] != (t, h):
            self._wall_motion_at = ((t, h), walls.points_at(t), walls.step_velocity(t, h))
        return self._wall_motion_at[1:]

    def _find_contacts(self, finder, velocity_after=None, search=True):
        """The eps-active set of eq. (15), with the effects' extra contacts; the step's
        context. velocity_after (the recheck): also the contacts that velocity closes;
        search=False keeps the neighbor search's last candidate pairs."""
        model, state, h = self.model, self.state, self.step_size
        wall_point, wall_velocity = self._wall_motion(state.time)
        margin, reach = self._travel(velocity_after)
        if search:
            self._search(margin)
        pair_start, pair_j = self._pairs
        wall_margin = h * np.sqrt(np.sum(wall_velocity**2, axis=1))
        adaptive = margin is not None
        contacts = finder.find(
            model, state.position, self.epsilon, pair_start, pair_j, wall_point, wall_margin,
            state.velocity, wall_velocity, h if adaptive else 0.0,
            h * h * self._gravity_magnitude if adaptive else 0.0, velocity_after)
        ctx = StepContext(t=state.time, step_size=h, state=state,
                          reach=reach,
                          wall_velocity=wall_velocity)
        for effect in self._hooks["extra_contacts"]:
            contacts = effect.extra_contacts(ctx, contacts)
        return ctx, contacts

    def _free_momentum(self, ctx, contacts, v) -> np.ndarray:
        """M v + h f = -k of eq. (17), f the effects' body and contact forces."""
        force = self._force
        force[:] = 0.0
        for effect in self._hooks["body_forces"]:
            effect.body_forces(ctx, force)
        for effect in self._hooks["contact_forces"]:
            effect.contact_forces(ctx, contacts, force)
        return self.mass_diagonal * v + self.step_size * force

    def _assemble(self, ctx, contacts, free_momentum, same_pattern):
        """The QP of eq. (16) with the effects' bounds; same_pattern: A has the sparsity the
        assembler's last QP had."""
        qp = self.assembler.assemble(contacts, self.step_size, free_momentum,
                                     ctx.wall_velocity, same_pattern)
        for effect in self._hooks["bounds"]:
            effect.bounds(ctx, qp, contacts, free_momentum / self.mass_diagonal)
        return qp

    def _solve(self, qp, warm_x, warm_impulse, contacts):
        """_solve_once; where that proves the rows infeasible and the contacts' deepest overlap
        is shallow (SHALLOW_OVERLAP), _solve_once again without the overlaps' recovery, which
        the result's status and a warning say."""
        result = self._solve_once(qp, warm_x, warm_impulse)
        if result.status is not SolveStatus.INFEASIBLE:
            return result
        depth, where = deepest_overlap(contacts, self.model.radius)
        if depth > SHALLOW_OVERLAP:
            return result
        relaxed = self._solve_once(recovery_dropped(qp, contacts, self.step_size,
                                                    self.settings.recovery),
                                   warm_x, warm_impulse)
        warning, relaxed.detail = dropped_note(where, result, relaxed)
        warnings.warn(f"step {self.step_count} (t={self.state.time:.6g} s): {warning}",
                      RuntimeWarning, stacklevel=3)
        self.recoveries_dropped += 1
        relaxed.iterations += result.iterations
        return relaxed

    def _solve_once(self, qp, warm_x, warm_impulse):
        """The solver, then (a step it leaves unsolved) the fallback solver, which must say so.
        A step the solver proved infeasible goes to no fallback: no solver does better than a
        proof (SolveStatus.INFEASIBLE), and on a large bed the fallback's own proof costs as
        much as a few hundred steps (docs/effects.md)."""
        result = self.solver.solve(qp, warm_x, warm_impulse)
        if result.solved or result.status is SolveStatus.INFEASIBLE \
                or self.fallback_solver is None:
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

    def _apply_failure_policy(self, result, v_new, contacts) -> None:
        """A non-finite velocity or an infeasible QP stops the run; an unsolved one warns or
        stops (settings.on_unsolved)."""
        if not np.all(np.isfinite(v_new)):
            bad = int(np.flatnonzero(~np.isfinite(v_new))[0] // self.model.dof_per_body)
            raise SimulationError(f"step {self.step_count}: non-finite velocity of body {bad} "
                                  f"(solver status {result.message!r})")
        if result.solved:
            return
        message = (f"step {self.step_count} (t={self.state.time:.6g} s): QP not solved "
                   f"(status {result.message!r}, {result.iterations} iterations)")
        if result.status is SolveStatus.INFEASIBLE:
            # no velocity satisfies the rows, even without the recovery of overlaps too deep
            # to drop (SHALLOW_OVERLAP: a body wedged between walls closer than its
            # diameter): the iterate means nothing, so never go on with it
            raise SimulationError(
                f"{message}: the contact rows cannot all hold, e.g. a body wedged between "
                f"walls closer than its diameter; deepest contact: "
                f"{deepest_overlap(contacts, self.model.radius)[1]}")
        if self.settings.on_unsolved == "raise":
            raise SimulationError(message)
        warnings.warn(message, RuntimeWarning, stacklevel=3)

    def _check_bounded(self, v_new: np.ndarray, impulse: np.ndarray) -> None:
        """A step's velocities (rim speed for spins) stay below SPEED_LIMIT and its impulses
        finite, or the run stops before the state takes them."""
        model = self.model
        speed, bad = _kernels.fastest_rim(v_new.reshape(model.body_count, model.dof_per_body),
                                          model.dim, model.radius)
        if speed > SPEED_LIMIT:
            raise SimulationError(f"step {self.step_count}: body {bad} would move at "
                                  f"{speed:.3g} m/s, faster than light: the scene has blown "
                                  f"up (gravity, drive or recovery speed too large?)")
        if _kernels.first_non_finite_row(impulse.reshape(-1, 1)) >= 0:
            raise SimulationError(f"step {self.step_count}: non-finite contact impulse")

    def _integrate(self, v_new) -> None:
        """q += h v_new (eq. 14's position update), orientations exactly for constant w."""
        model, state, h = self.model, self.state, self.step_size
        if self.domain is not None:
            self._check_domain(state.position + h * v_new.reshape(
                model.body_count, -1)[:, :model.dim])
        state.set_generalized_velocity(v_new)
        _kernels.advance(state.position, state.orientation, state.velocity,
                         state.angular_velocity, h)
        state.time = state.time + h

    def run(self, steps: int, callback=None) -> None:
        for _ in range(int(steps)):
            stats = self.step()
            if callback is not None:
                callback(self, stats)

    # ---- checkpoint / resume ------------------------------------------------------------------
    def warm_start_data(self) -> dict:
        """What the next step's warm start depends on (saved in checkpoints)."""
        return warm_start_data(self._previous_keys, self._previous_row_start,
                               self._previous_impulse, self._previous_normal)

    def restore_warm_start(self, keys, row_start, impulse, step_count: int,
                           normal=None) -> None:
        """normal: the contacts' normals (warm_start_data's), which turn the friction impulses
        into the next step's tangent basis; None (a checkpoint written before they were
        kept): carried unturned."""
        self._previous_keys = np.asarray(keys, np.int64)
        self._previous_row_start = np.asarray(row_start, np.int64)
        self._previous_impulse = np.asarray(impulse, float)
        self._previous_normal = None if normal is None else np.asarray(normal, float)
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
