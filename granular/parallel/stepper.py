"""One simulation over MPI ranks by spatial decomposition (`mpiexec -n P granular run CONFIG`).

Each rank owns the bodies whose centres lie in its box (parallel/domain.py) and holds, every
step, ghost copies of the other ranks' bodies within reach of its box: 2 r_max + epsilon plus
twice the largest adaptive margin h (|v| + h |g|) of the step (a bound of the one-rank cell
list's reach, integrate/stepper.py `Simulation._travel`), so every pair one of its bodies can
touch is on the rank. A step on each rank:

1. ghosts from the partners (halo.exchange); the rank's bodies and ghosts, ordered by global
   id, form a local Model, so the cell list, the contact kernel and the row kernels run
   unchanged and orient each pair as the one-rank run does;
2. the rank keeps the contacts whose first body (the lower global id; the body of a wall
   contact) it owns: each contact is found on exactly one rank; its persistent key is the
   global one (contact/contacts.py), so warm starts carry over as in the one-rank run;
3. free momentum from the effects' body forces, assembly of its contacts' rows (QPAssembler);
4. the distributed dual solve (distributed_dual.py): the stopping rule is global;
5. its own bodies advance (eq. 14); bodies whose centre left the box migrate to the new owner,
   carrying their contacts' impulses for the next warm start.

A step the distributed solve leaves unsolved (after its own retry) is solved again by the
one-rank fallback solver on rank 0 (the rows of every rank gathered: _gathered_fallback).

What the one-rank stepper has and this one has not: effects other than gravity and drag
(their hooks see contacts or rows across the cut), the Coulomb fixed point and the domain
check. They are refused when the scene asks for them.
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, replace

import numpy as np

from ..contact import ContactFinder, match_previous
from ..contact.contacts import ContactSet
from ..effects import StepContext, effects_for
from ..effects.rolling import RollingResistance
from ..integrate import _kernels as integrate_kernels
from ..integrate.stepper import (SHALLOW_OVERLAP, Simulation, SimulationError, StepStats,
                                 deepest_overlap, dropped_note, recovery_dropped, speeds,
                                 warm_start_data)
from ..model import Model
from ..neighbor import CellList
from ..qp import QPAssembler
from ..qp.assembly import ContactQP, sliding_facets
from ..qp.auto import auto_overlap_recovery
from ..qp.solver import SolveResult, SolveStatus
from ..io.checkpoint import sorted_blocks
from ..state import State
from .distributed_dual import DistributedDual
from .domain import Decomposition, choose_grid, imbalance
from .halo import Halo, exchange

# effects whose hooks act on one body at a time, which a rank can apply to its own bodies
DISTRIBUTED_EFFECTS = ("gravity", "drag")
# a rebalance moves the cut planes when the busiest rank has this many times the mean bodies
REBALANCE_THRESHOLD = 1.25

_STATE_FIELDS = ("position", "orientation", "velocity", "angular_velocity")


@dataclass
class OwnedState(State):
    """A rank's own bodies: their State and their global ids."""

    body_id: np.ndarray = None


class RankedStats:
    """A step's StepStats with the per-rank counts, as log.jsonl records it (rank 0)."""

    def __init__(self, stats, ranks: dict):
        self._stats, self._ranks = stats, ranks

    def __getattr__(self, name):
        return getattr(self._stats, name)

    def as_dict(self) -> dict:
        return dict(self._stats.as_dict(), ranks=self._ranks)


class DistributedSimulation:
    """`model`, `state`: the whole scene, built alike on every rank (from the config); each
    rank keeps its own bodies' state. settings: the StepSettings; dual_settings: the
    DualSettings of the solve; grid: boxes per axis (None: choose_grid from the bed's
    extent). Every method is collective: all ranks call it together."""

    def __init__(self, comm, model, state, settings, dual_settings=None, grid=None,
                 rebalance_every: int = 0, rebalance_threshold: float = REBALANCE_THRESHOLD):
        if settings.epsilon is None:
            settings = replace(settings, epsilon=Simulation._default_epsilon(model))
        # not across ranks yet: a recheck needs the ghosts within the reach of the solved
        # velocities too, a second exchange (docs/parallel.md); the run is the one-rank
        # run with recheck_contacts off
        settings = replace(settings, recheck_contacts=False)
        if settings.overlap_recovery == "auto":      # its solver: the distributed dual's
            settings = replace(settings, overlap_recovery=auto_overlap_recovery(
                model.dim, "dual", RollingResistance.wanted(model)))
        self._refuse_unsupported(model, settings)
        self.comm = comm
        self.rank, self.size = comm.Get_rank(), comm.Get_size()
        self.model = model
        self.settings = settings
        self.dim = model.dim
        self.dof = model.dof_per_body
        self.cone_facets = sliding_facets(model, settings.cone_facets)
        self.solver = DistributedDual(comm, dual_settings)
        self.fallback_solver = settings.fallback_solver
        if self.fallback_solver == "auto":          # as on one rank: the interior point
            from ..qp import ClarabelSolver
            self.fallback_solver = ClarabelSolver()
        self.fallbacks = 0      # steps the fallback solver had to solve
        self.recoveries_dropped = 0     # solves made again without the overlaps' recovery
        self.contact_finder = ContactFinder(model.dim, capacity=max(64, 4 * model.body_count
                                                                    // self.size))
        self._gravity_magnitude = float(np.linalg.norm(model.gravity))
        self._walls_move = bool(np.any(model.walls.moving))
        self._key_stride = model.body_count + model.walls.count
        self.r_max = float(model.radius.max(initial=0.0))
        self.rebalance_every = int(rebalance_every)
        self.rebalance_threshold = float(rebalance_threshold)
        self.rebalances = 0
        if grid is None:
            low, high = state.position.min(axis=0), state.position.max(axis=0)
            grid = choose_grid(high - low, self.size)
        every = np.arange(model.body_count)
        dealt = every % self.size == self.rank
        self.decomposition = Decomposition.balanced(grid, comm, state.position[dealt])
        mine = self.decomposition.rank_of(state.position) == self.rank
        self.time = float(state.time)
        self.gid = every[mine]
        self.local = {name: getattr(state, name)[mine].copy() for name in _STATE_FIELDS}
        self._previous_keys = np.zeros(0, np.int64)
        self._previous_row_start = np.zeros(1, np.int64)
        self._previous_impulse = np.zeros(0)
        self._previous_normal = np.zeros((0, self.dim))
        self.step_count = 0
        self.history: list[StepStats] = []
        self.rank_counts: list[dict] = []   # rank 0: per step, bodies/ghosts/contacts per rank
        self.migrated = 0                   # bodies this rank has handed to another
        self.ghost_ids = np.zeros(0, np.int64)   # the last step's ghosts (global ids)
        self.contact_keys = np.zeros(0, np.int64)  # and the keys of the contacts it owned
        self.last_reach = 0.0                    # and the halo width they were chosen by

    @staticmethod
    def _refuse_unsupported(model, settings) -> None:
        others = [name for name in effects_for(model, settings) if name not in
                  DISTRIBUTED_EFFECTS]
        if others:
            raise ValueError(f"the run over MPI ranks supports the effects "
                             f"{', '.join(DISTRIBUTED_EFFECTS)}; this scene needs "
                             f"{', '.join(others)}: run it on one rank")
        if settings.friction_model != "ccp":
            raise ValueError("run.friction_model: the run over MPI ranks solves 'ccp' only; "
                             "run 'coulomb' on one rank")

    @property
    def epsilon(self) -> float:
        return self.settings.epsilon

    @property
    def step_size(self) -> float:
        return self.settings.step_size

    # ---- collectives -----------------------------------------------------------------------
    def _allreduce(self, values, op):
        from mpi4py import MPI
        buffer = np.array(values, float)
        self.comm.Allreduce(MPI.IN_PLACE, buffer, op={"sum": MPI.SUM, "max": MPI.MAX,
                                                      "min": MPI.MIN}[op])
        return buffer

    # ---- one step --------------------------------------------------------------------------
    def _margins(self, velocity) -> np.ndarray | None:
        """h (|v| + h |g|) for the given bodies: Simulation._travel measures |v| about
        the bodies' mean velocity, which the ranks would have to agree on first; |v| itself
        bounds that (a pair closes by at most h |v_i - v_j| <= h (|v_i| + |v_j|))."""
        if not self.settings.adaptive_epsilon:
            return None
        h = self.step_size
        return h * (speeds(velocity) + h * self._gravity_magnitude)

    def reach(self) -> float:
        """The halo's width this step: 2 r_max + epsilon + twice the largest margin."""
        margin = self._margins(self.local["velocity"])
        largest = 0.0 if margin is None else float(margin.max(initial=0.0))
        largest = float(self._allreduce([largest], "max")[0])
        return 2.0 * self.r_max + self.epsilon + 2.0 * largest, largest

    def _gather_ghosts(self, reach: float):
        """Ghost copies from the partners; returns (partners, sent, received) with sent[p]
        the indices into this rank's own arrays of the bodies sent to p."""
        partners = self.decomposition.partners(self.rank, reach)
        position = self.local["position"]
        sent, outgoing = {}, {}
        for p in partners:
            chosen = np.flatnonzero(self.decomposition.distance_to_box(p, position) <= reach)
            sent[p] = chosen
            outgoing[p] = (self.gid[chosen],) + tuple(self.local[name][chosen]
                                                     for name in _STATE_FIELDS)
        return partners, sent, exchange(self.comm, partners, outgoing)

    def _local_scene(self, partners, sent, received):
        """This rank's bodies and ghosts ordered by global id: (gid, owned mask, State,
        Model, Halo)."""
        parts = [(self.gid,) + tuple(self.local[name] for name in _STATE_FIELDS)]
        parts += [received[p] for p in partners]
        gid = np.concatenate([part[0] for part in parts])
        order = np.argsort(gid, kind="stable")
        where = np.empty_like(order)
        where[order] = np.arange(order.size)
        gid = gid[order]
        owned = np.zeros(gid.size, bool)
        owned[where[: self.gid.size]] = True
        fields = [np.concatenate([part[1 + k] for part in parts])[order]
                  for k in range(len(_STATE_FIELDS))]
        state = State(self.time, *fields)
        ghosts, start = {}, self.gid.size
        for p in partners:
            count = received[p][0].size
            ghosts[p] = where[start: start + count]
            start += count
        halo = Halo(self.comm, {p: where[sent[p]] for p in partners}, ghosts, self.dof)
        m = self.model
        model = Model(m.dim, m.radius[gid], m.mass[gid], m.inertia[gid], m.material[gid],
                      m.material_names, m.friction, m.gravity, m.walls,
                      drag_linear=m.drag_linear[gid], drag_quadratic=m.drag_quadratic[gid])
        return gid, owned, state, model, halo

    def _wall_motion(self):
        walls = self.model.walls
        if not self._walls_move:
            return walls.point, np.zeros((walls.count, self.dim))
        return walls.points_at(self.time), walls.step_velocity(self.time, self.step_size)

    def _own_contacts(self, model, state, gid, owned):
        """The eps-active set of eq. (15) among the local bodies, kept where this rank owns
        the first body; keys made global."""
        h = self.step_size
        wall_point, wall_velocity = self._wall_motion()
        margin = self._margins(state.velocity)
        cells = CellList(model.radius, self.dim)
        pair_start, pair_j = cells.update(state.position, self.epsilon, margin)
        wall_margin = h * np.sqrt(np.sum(wall_velocity**2, axis=1))
        adaptive = margin is not None
        found = self.contact_finder.find(
            model, state.position, self.epsilon, pair_start, pair_j, wall_point, wall_margin,
            state.velocity, wall_velocity, h if adaptive else 0.0,
            h * h * self._gravity_magnitude if adaptive else 0.0)
        keep = owned[found.body_a]
        body_a, body_b, wall = found.body_a[keep], found.body_b[keep], found.wall[keep]
        key = gid[body_a] * self._key_stride + np.where(
            body_b >= 0, gid[np.maximum(body_b, 0)], self.model.body_count + wall)
        contacts = ContactSet(body_a, body_b, wall, key, found.gap[keep],
                              found.normal[keep], found.mu[keep])
        return contacts, wall_velocity

    def step(self) -> StepStats:
        h = self.step_size
        t0 = time.perf_counter()
        reach, largest_margin = self.reach()
        partners, sent, received = self._gather_ghosts(reach)
        gid, owned, state, model, halo = self._local_scene(partners, sent, received)
        self.ghost_ids, self.last_reach = gid[~owned], reach
        contacts, wall_velocity = self._own_contacts(model, state, gid, owned)
        previous_index, _ = match_previous(self._previous_keys, contacts.key)
        self.contact_keys = contacts.key
        t1 = time.perf_counter()
        ctx = StepContext(t=self.time, step_size=h, state=state,
                          reach=self.epsilon + 2.0 * largest_margin,
                          wall_velocity=wall_velocity)
        force = np.zeros(model.body_count * self.dof)
        for effect in effects_for(model, self.settings).values():
            effect.body_forces(ctx, force)
        v = state.generalized_velocity()
        mass_diagonal = model.mass_diagonal()
        assembler = QPAssembler(model, self.cone_facets, self.settings.cone,
                                self.settings.max_recovery_speed,
                                overlap_recovery=self.settings.overlap_recovery)
        qp = assembler.assemble(contacts, h, mass_diagonal * v + h * force, wall_velocity,
                                False)
        warm = assembler.warm_start(previous_index, self._previous_row_start,
                                    self._previous_impulse, self._previous_normal,
                                    qp.row_start, contacts.normal)
        t2 = time.perf_counter()
        owned_dofs = np.repeat(owned, self.dof)
        rows_per_contact = np.diff(qp.row_start)
        row_seed = np.repeat(contacts.key, rows_per_contact) + (
            np.arange(qp.n_rows) - np.repeat(qp.row_start[:-1], rows_per_contact))

        def solve(problem):
            """The distributed solve, then (unsolved) the gathered fallback."""
            result = self.solver.solve(problem, warm, halo, owned_dofs, row_seed)
            if not result.solved and result.status is not SolveStatus.FAILED and \
                    self.fallback_solver is not None:
                result = self._gathered_fallback(problem, gid, owned, warm, result)
            return result

        result = solve(qp)
        if result.status is SolveStatus.INFEASIBLE:     # as on one rank (Simulation._solve)
            depth, where = max(self.comm.allgather(deepest_overlap(contacts, model.radius,
                                                                   gid)))
            if depth <= SHALLOW_OVERLAP:
                relaxed = solve(recovery_dropped(qp, contacts, h, self.settings.recovery))
                warning, relaxed.detail = dropped_note(where, result, relaxed)
                if self.rank == 0:
                    warnings.warn(f"step {self.step_count} (t={self.time:.6g} s): {warning}",
                                  RuntimeWarning, stacklevel=2)
                self.recoveries_dropped += 1
                relaxed.iterations += result.iterations
                result = relaxed
        if result.status is SolveStatus.FAILED:     # the solver's verdict is global
            raise SimulationError(f"step {self.step_count}: non-finite velocity (solver "
                                  f"status {result.message!r})")
        if not result.solved:
            message = (f"step {self.step_count} (t={self.time:.6g} s): QP not solved (status "
                       f"{result.message!r}, {result.iterations} iterations)")
            if result.status is SolveStatus.INFEASIBLE:
                # as on one rank: the iterate of rows no velocity satisfies means nothing
                where = max(self.comm.allgather(deepest_overlap(contacts, model.radius,
                                                                gid)))[1]
                raise SimulationError(f"{message}: the contact rows cannot all hold, e.g. a "
                                      f"body wedged between walls closer than its diameter; "
                                      f"deepest contact: {where}")
            if self.settings.on_unsolved == "raise":
                raise SimulationError(message)
            if self.rank == 0:
                warnings.warn(message, RuntimeWarning, stacklevel=2)
        v_new = (result.x / assembler.sqrt_mass).reshape(-1, self.dof)[owned]
        t3 = time.perf_counter()
        self.local["velocity"][:] = v_new[:, :self.dim]
        self.local["angular_velocity"][:] = v_new[:, self.dim:]
        integrate_kernels.advance(self.local["position"], self.local["orientation"],
                                  self.local["velocity"], self.local["angular_velocity"], h)
        self.time += h
        self._previous_keys = contacts.key.copy()
        self._previous_row_start = qp.row_start.copy()
        self._previous_impulse = result.impulse.copy()
        self._previous_normal = contacts.normal.copy()
        self._migrate(partners)
        if self.rebalance_every and (self.step_count + 1) % self.rebalance_every == 0:
            self.rebalance()
        t4 = time.perf_counter()
        counts = self._allreduce([contacts.count, qp.n_rows, qp.nnz], "sum")
        min_gap = float(self._allreduce([contacts.gap.min(initial=np.inf)], "min")[0])
        self._count_per_rank(int(owned.sum()), int((~owned).sum()), contacts.count)
        stats = StepStats(
            step=self.step_count, time=self.time, contacts=int(counts[0]), rows=int(counts[1]),
            nnz=int(counts[2]), iterations=result.iterations, residual=result.residual,
            violation=result.violation, status=result.message, solved=result.solved,
            solver_setup=False, seconds_neighbor=t1 - t0, seconds_assembly=t2 - t1,
            seconds_solve=t3 - t2, seconds_integrate=t4 - t3, min_gap=min_gap,
            largest_reach=ctx.reach)
        self.step_count += 1
        self.history.append(stats)
        return RankedStats(stats, self.rank_counts[-1]) if self.rank == 0 else stats

    def _gathered_fallback(self, qp, gid, owned, warm, first):
        """A step the distributed solve left unsolved (after its retry with a fresh Lipschitz
        estimate and retry_factor times the iterations): every rank's rows go to rank 0 as
        one QP over the global variables, which the one-rank fallback solver (Clarabel
        under 'auto', as on one rank) solves there; each rank gets back its rows' impulses
        and its bodies' x. Serial, so a last resort: its steps are counted (fallbacks) and
        named in their status and a warning, as on one rank."""
        from scipy import sparse

        dof = self.dof
        local = sparse.csc_matrix((qp.values, qp.row_index, qp.col_ptr),
                                  shape=(qp.n_rows, qp.n_vars)).tocoo()
        columns = np.repeat(gid, dof) * dof + np.tile(np.arange(dof), gid.size)
        owned_columns = columns[np.repeat(owned, dof)]
        part = (local.row, columns[local.col], local.data, qp.n_rows, qp.lower,
                np.diff(qp.row_start), None if qp.mu is None else qp.mu[:qp.row_start.size - 1],
                warm, owned_columns, qp.q[np.repeat(owned, dof)])
        parts = self.comm.gather(part, root=0)
        solved = None
        if self.rank == 0:
            offsets = np.concatenate([[0], np.cumsum([p[3] for p in parts])])
            rows = np.concatenate([p[0] + offsets[k] for k, p in enumerate(parts)])
            n_rows, n_vars = int(offsets[-1]), self.model.body_count * dof
            matrix = sparse.csc_matrix((np.concatenate([p[2] for p in parts]),
                                        (rows, np.concatenate([p[1] for p in parts]))),
                                       shape=(n_rows, n_vars))
            matrix.sort_indices()
            q = np.zeros(n_vars)
            for p in parts:
                q[p[8]] = p[9]
            lengths = np.concatenate([p[5] for p in parts])
            whole = ContactQP(n_vars=n_vars, n_rows=n_rows, col_ptr=matrix.indptr.astype(np.int64),
                              row_index=matrix.indices.astype(np.int64), values=matrix.data,
                              q=q, lower=np.concatenate([p[4] for p in parts]),
                              row_start=np.concatenate([[0], np.cumsum(lengths)]).astype(
                                  np.int64),
                              same_pattern=False, cone=qp.cone,
                              mu=None if qp.mu is None else np.concatenate(
                                  [p[6] for p in parts]))
            result = self.fallback_solver.solve(whole, None, np.concatenate([p[7] for p in
                                                                             parts]))
            solved = (result, offsets)
        result, offsets = self.comm.bcast(solved, root=0)
        name = self.fallback_solver.name
        if self.rank == 0:
            warnings.warn(f"step {self.step_count} (t={self.time:.6g} s): the distributed "
                          f"dual solve left the QP unsolved ({first.message!r}, "
                          f"{first.iterations} iterations); fallback {name} on rank 0: "
                          f"{result.message!r}", RuntimeWarning, stacklevel=3)
        if not result.solved and result.status is not SolveStatus.INFEASIBLE:
            return first
        self.fallbacks += 1
        return SolveResult(x=result.x[columns], impulse=result.impulse[
            offsets[self.rank]:offsets[self.rank + 1]].copy(),
            iterations=first.iterations + result.iterations, status=result.status,
            residual=result.residual, violation=result.violation,
            detail=f"fallback {name}: {result.detail} (dual: {first.message})")

    def run(self, steps: int, callback=None) -> None:
        for _ in range(int(steps)):
            stats = self.step()
            if callback is not None:
                callback(self, stats)

    def _count_per_rank(self, bodies: int, ghosts: int, contacts: int) -> None:
        counts = self.comm.gather((bodies, ghosts, contacts), root=0)
        if self.rank == 0:
            bodies_, ghosts_, contacts_ = (list(c) for c in zip(*counts))
            self.rank_counts.append(dict(bodies=bodies_, ghosts=ghosts_, contacts=contacts_,
                                         imbalance=imbalance(bodies_)))

    # ---- migration and rebalancing ---------------------------------------------------------
    def _migrate(self, partners, everyone: bool = False) -> None:
        """Bodies whose centre left this rank's box go to their new owner with the impulses
        of the contacts they own (the warm start of the next step)."""
        destination = self.decomposition.rank_of(self.local["position"])
        leaving = destination != self.rank
        if not everyone:
            strays = sorted(set(np.unique(destination[leaving]).tolist()) - set(partners))
            problem = None
            if strays:
                body = int(self.gid[leaving][np.isin(destination[leaving], strays)][0])
                problem = (f"step {self.step_count}: body {body} moved further than the halo "
                           f"in one step (to rank {strays[0]}, not a neighbour of rank "
                           f"{self.rank})")
            # every rank stops, not only the one that saw it (the others would wait for it)
            if self.comm.allreduce(problem is not None):
                raise SimulationError(next(p for p in self.comm.allgather(problem) if p))
        targets = list(range(self.size)) if everyone else list(partners)
        targets = [p for p in targets if p != self.rank]
        first_body = self._previous_keys // self._key_stride
        lengths = np.diff(self._previous_row_start)
        row_owner = np.repeat(first_body, lengths)
        outgoing = {}
        for p in targets:
            bodies = np.flatnonzero(destination == p)
            gone = np.isin(first_body, self.gid[bodies])
            rows = np.isin(row_owner, self.gid[bodies])
            outgoing[p] = ((self.gid[bodies],) + tuple(self.local[n][bodies]
                                                      for n in _STATE_FIELDS)
                           + (self._previous_keys[gone], lengths[gone],
                              self._previous_impulse[rows], self._previous_normal[gone]))
        received = exchange(self.comm, targets, outgoing)
        self.migrated += int(leaving.sum())
        stay = ~leaving
        stay_contacts = ~np.isin(first_body, self.gid[leaving])
        stay_rows = np.repeat(stay_contacts, lengths)
        parts = [(self.gid[stay],) + tuple(self.local[n][stay] for n in _STATE_FIELDS)
                 + (self._previous_keys[stay_contacts], lengths[stay_contacts],
                    self._previous_impulse[stay_rows], self._previous_normal[stay_contacts])]
        parts += [received[p] for p in targets]
        gid = np.concatenate([part[0] for part in parts])
        order = np.argsort(gid, kind="stable")
        self.gid = gid[order]
        for k, name in enumerate(_STATE_FIELDS):
            self.local[name] = np.concatenate([part[1 + k] for part in parts])[order]
        self._set_warm_start(*(np.concatenate([part[k] for part in parts])
                               for k in range(5, 9)))

    def _set_warm_start(self, keys, lengths, impulse, normal) -> None:
        """The warm-start data from contact blocks in any order, sorted by key (normal None:
        a checkpoint without them, the tangential impulses carried unturned once)."""
        self._previous_keys, self._previous_row_start, self._previous_impulse, \
            self._previous_normal = sorted_blocks(keys, lengths, impulse, normal)

    def rebalance(self) -> bool:
        """Move the cut planes to the quantiles of the bodies when the busiest rank holds more
        than rebalance_threshold times the mean; bodies then go to their new owners. Returns
        whether it moved them."""
        counts = self.comm.allgather(self.gid.size)
        if imbalance(counts) <= self.rebalance_threshold:
            return False
        self.decomposition = Decomposition.balanced(self.decomposition.grid, self.comm,
                                                    self.local["position"])
        self._migrate([], everyone=True)
        self.rebalances += 1
        return True

    # ---- outputs and checkpoints: each rank its own bodies -----------------------------------
    @property
    def state(self) -> "OwnedState":
        """The State of this rank's own bodies, with their global ids (body_id): what
        driver's writers and checkpoints take from a rank."""
        return OwnedState(self.time, *(self.local[n] for n in _STATE_FIELDS), body_id=self.gid)

    def ranks_summary(self) -> str:
        """The end-of-run line's words on the ranks (driver._summary)."""
        return (f"over {self.size} ranks (grid {'x'.join(map(str, self.decomposition.grid))}, "
                f"{self.rebalances} rebalances)")

    def gather_state(self) -> State | None:
        """The State of every body in global order on rank 0 (None elsewhere)."""
        parts = self.comm.gather((self.gid,) + tuple(self.local[n] for n in _STATE_FIELDS),
                                 root=0)
        if self.rank != 0:
            return None
        gid = np.concatenate([p[0] for p in parts])
        order = np.argsort(gid)
        fields = [np.concatenate([p[1 + k] for p in parts])[order]
                  for k in range(len(_STATE_FIELDS))]
        return State(self.time, *fields)

    def warm_start_data(self) -> dict:
        """This rank's warm start (keys, row_start, impulse and normal of the contacts it
        owns), as its checkpoint part holds it; io/checkpoint.py merges the parts for any
        rank count."""
        return warm_start_data(self._previous_keys, self._previous_row_start,
                               self._previous_impulse, self._previous_normal)

    def restore_warm_start(self, keys, row_start, impulse, step_count: int,
                           normal=None) -> None:
        """Each rank keeps the checkpoint's contacts whose first body it owns."""
        keys = np.asarray(keys, np.int64)
        lengths = np.diff(np.asarray(row_start, np.int64))
        mine = np.isin(keys // self._key_stride, self.gid)
        rows = np.repeat(mine, lengths)
        self._set_warm_start(keys[mine], lengths[mine], np.asarray(impulse, float)[rows],
                             None if normal is None else np.asarray(normal, float)[mine])
        self.step_count = int(step_count)

    def reset_solver(self) -> None:
        self.solver.reset()
