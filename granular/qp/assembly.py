"""Builds the mass-scaled QP of eq. (16) for a contact set, reusing buffers between steps."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..model import rotational_dof
from . import _kernels


@dataclass
class ContactQP:
    """min 1/2 |x|^2 + q^T x  s.t.  A x >= lower, with x = M^(1/2) v (see qp/_kernels.py).

    cone = "exact" (eq. 18): contact c's rows are [n; t1; t2] (one row [n] when mu_c = 0) and
    the constraint is (A x - lower)_c in K_mu* = {y_n >= mu_c |y_t|}; its multipliers lie in
    the Coulomb cone {|gamma_t| <= mu_c gamma_n}.

    A is CSC (col_ptr, row_index, values). row_start[c]:row_start[c+1] are contact c's rows.
    `same_pattern` is True when A has exactly the sparsity of the previous step's QP.
    """

    n_vars: int
    n_rows: int
    col_ptr: np.ndarray
    row_index: np.ndarray
    values: np.ndarray
    q: np.ndarray
    lower: np.ndarray
    row_start: np.ndarray
    same_pattern: bool
    cone: str = "polyhedral"       # "polyhedral": A x >= lower (eq. 16), multipliers >= 0
    mu: np.ndarray | None = None   # "exact": per contact, (A x - lower)_c in K_mu* (eq. 18)
    # 3D exact cone, three rows a contact on a moving body a: A's blocks again as (pair,
    # form) in the sphere form (_kernels.sphere_form), which the dual solver's passes read
    # without gathering them out of the CSC; None otherwise
    spheres: tuple | None = None
    # the speed (m/s) a solver's relative tolerance is measured against, where the QP's own
    # (dual_solver.reference_velocity: its largest bound or free contact velocity) would
    # mislead; None: that one. Restitution's correction QP sets its step's: its free motion
    # is the expansion's kick, whose contact velocities (33 m/s on a tapped bed) say nothing
    # about how exactly the answer must hold the rows
    reference_speed: float | None = None

    @property
    def nnz(self) -> int:
        return int(self.col_ptr[-1])

    def matrix(self) -> sp.csc_matrix:
        return sp.csc_matrix((self.values, self.row_index, self.col_ptr),
                             shape=(self.n_rows, self.n_vars))


class AssembledQP(ContactQP):
    """The assembler's QP: A's values and row indices (`row_index`, `values`) are written on
    first use. The dual solver's passes read the sphere form instead (3D exact cone), so a
    step it solves writes no CSC (1.6 ms a step of the 3D Brazil nut's 1000 spheres: half the
    assembly); any other reader (another solver, an effect's pass over A) writes it as before.
    The assembler's buffers are rewritten by its next step, so A must be read within the step
    that assembled it (a later first read raises); a copy or pickle writes it first and holds
    the values."""

    def __init__(self, *fields, write_matrix=None, **named):
        self._write_matrix = write_matrix
        self._row_index = self._values = None
        super().__init__(*fields, **named)

    def _matrix(self):
        if self._values is None:
            self._row_index, self._values = self._write_matrix()
        return self._row_index, self._values

    @property
    def row_index(self) -> np.ndarray:
        return self._matrix()[0]

    @row_index.setter
    def row_index(self, value):
        self._row_index = value

    @property
    def values(self) -> np.ndarray:
        return self._matrix()[1]

    @values.setter
    def values(self, value):
        self._values = value

    def __getstate__(self):
        self._matrix()
        return {**self.__dict__, "_write_matrix": None}


CONES = ("polyhedral", "exact")


def sliding_facets(model, cone_facets: int) -> int:
    """Rows of a frictional contact in the polyhedral cone of eq. (16): 2 in 2D (d = +-t, the
    exact cone), cone_facets in 3D (d_k = cos(2 pi k/m) t1 + sin(2 pi k/m) t2 inscribe the
    circular cone, weaker than Coulomb's by cos(pi/m) at worst); 1 when no pair has friction
    (every contact a single normal row, no angular entries)."""
    if not model.frictional:
        return 1
    if model.dim == 2:
        return 2
    if cone_facets < 3:
        raise ValueError(f"cone_facets must be >= 3 in 3D, got {cone_facets}")
    return int(cone_facets)


class PolyhedralRows:
    """The row family of eq. (16): `facets` rows per frictional contact, one otherwise."""

    family = _kernels.POLYHEDRAL
    rolling_facets = 1
    _no_mu_r = np.zeros(0)
    _no_spin = np.zeros((0, 3))

    def __init__(self, facets: int):
        self.facets = int(facets)

    def contact_data(self, contacts, wall_count: int):
        """Per-step data of the family beyond the contact set: (mu_r per contact, the spin of
        each wall row (W', 3)); unused by this family."""
        return self._no_mu_r, self._no_spin


class ExactRows(PolyhedralRows):
    """The row family of eq. (18): [n; t1; t2] ([n; t] in 2D) per frictional contact."""

    family = _kernels.EXACT


class QPAssembler:
    """Owns the CSC buffers; `assemble` fills them for this step's contacts."""

    def __init__(self, model, cone_facets: int, cone: str = "polyhedral",
                 max_recovery_speed: float | None = None, rows=None,
                 overlap_recovery: float = 1.0):
        """cone_facets: rows of a frictional contact (qp.assembly.sliding_facets);
        cone = "exact": the circular cone of eq. (18) instead, rows [n; t1; t2] (2D [n; t]);
        max_recovery_speed: cap on the -Phi/h term of penetrating contacts (None: eq. 16 as
        is; see qp/_kernels.py); rows: a row family of an effect (effects/rolling.py), which
        replaces the cone's; overlap_recovery: the share of an overlap its bound asks to undo
        in the step (1: eq. 16 as is; qp/_kernels.py's gap_bound)."""
        if cone not in CONES:
            raise ValueError(f"cone must be one of {CONES}, got {cone!r}")
        self.dim = model.dim
        self.cone = cone
        # (share, cap) of the overlaps' recovery term, as the bound kernels take it
        self.recovery = (float(overlap_recovery),
                         np.inf if max_recovery_speed is None else float(max_recovery_speed))
        if rows is None:
            rows = PolyhedralRows(cone_facets) if cone == "polyhedral" else ExactRows(model.dim)
        self.rows = rows
        self.facets = rows.facets
        self.radius = model.radius
        self.n_bodies = model.body_count
        self.wall_count = model.walls.count
        mass_diag = model.mass_diagonal()
        self.sqrt_mass = np.sqrt(mass_diag)
        self.inv_sqrt_mass = 1.0 / self.sqrt_mass
        self.n_vars = mass_diag.shape[0]
        self.col_ptr = np.zeros(self.n_vars + 1, np.int64)
        self.q = np.empty(self.n_vars)
        self.linear_count = np.zeros(self.n_bodies, np.int64)
        self.angular_count = np.zeros(self.n_bodies, np.int64)
        self._contacts_capacity = 0
        self._rows_capacity = 0
        self._nnz_capacity = 0
        self._grow(64, 64 * self.facets, 64 * self.facets * 12)
        self.pattern_writes = 0  # steps that had to write the sparsity pattern
        self.matrix_writes = 0   # steps whose A was written (AssembledQP: on first use)
        self._assembled = 0      # the QPs made, so a QP's late first read of A is caught
        self._pattern_in_buffer = -1   # the layout (pattern_writes) row_index holds

    def _grow(self, contacts, rows, nnz):
        if contacts > self._contacts_capacity:
            self._contacts_capacity = 2 * contacts
            self.row_start = np.zeros(self._contacts_capacity + 1, np.int64)
            self.sphere_pair = np.zeros((self._contacts_capacity, 2), np.int64)
            self.sphere_form = np.zeros(15 * self._contacts_capacity)
            self.angular = np.zeros(self._contacts_capacity, np.bool_)
            self.offset_a = np.zeros((self._contacts_capacity, 2), np.int64)
            self.offset_b = np.zeros((self._contacts_capacity, 2), np.int64)
        if rows > self._rows_capacity:
            self._rows_capacity = 2 * rows
            self.lower = np.empty(self._rows_capacity)
            self._spare_lower = np.empty(self._rows_capacity)   # a late write of A's bounds
        if nnz > self._nnz_capacity:
            self._nnz_capacity = 2 * nnz
            self.row_index = np.empty(self._nnz_capacity, np.int64)
            self.values = np.empty(self._nnz_capacity)

    def warm_start(self, previous_index, previous_row_start, previous_impulse,
                   previous_normal, row_start, normal) -> np.ndarray:
        """warm_start_impulses for this assembler's rows: in 3D the cones' friction rows
        depend on the tangent basis, which may change from step to step, so they are turned
        with both steps' normals (previous_normal None: carried unturned)."""
        turn = self.dim == 3 and previous_normal is not None and \
            self.rows.family in (_kernels.EXACT, _kernels.POLYHEDRAL)
        return warm_start_impulses(previous_index, previous_row_start, previous_impulse,
                                   row_start, *((previous_normal, normal) if turn else ()),
                                   exact=self.rows.family == _kernels.EXACT)

    def assemble(self, contacts, h: float, free_momentum: np.ndarray,
                 wall_velocity: np.ndarray, same_pattern: bool) -> ContactQP:
        """free_momentum = -k of eq. (17) = M v_l + h f: the linear term is M^(-1/2) k.

        same_pattern (the contact ids equal last step's) skips the layout and the row indices:
        only values and bounds are written. With a sphere form (3D exact cone) A itself is
        written when first read (AssembledQP)."""
        c = contacts.count
        self._grow(c, 0, 0)
        rows = self.rows
        mu_r, wall_spin = rows.contact_data(contacts, wall_velocity.shape[0])
        row_start = self.row_start[: c + 1]
        # a pattern can only be reused once one was written (not so after a resume)
        same_pattern = same_pattern and self.pattern_writes > 0
        if not same_pattern:
            _kernels.layout(rows.family, contacts.body_a, contacts.body_b, contacts.mu, mu_r,
                            self.facets, rows.rolling_facets, self.n_bodies, self.dim,
                            row_start, self.angular, self.offset_a, self.offset_b,
                            self.col_ptr, self.linear_count, self.angular_count)
            self._grow(c, int(row_start[c]), int(self.col_ptr[-1]))
            self.pattern_writes += 1
        n_rows, nnz = int(row_start[c]), int(self.col_ptr[-1])
        self._assembled += 1
        assembled = self._assembled
        arguments = (rows.family, contacts.body_a, contacts.body_b, contacts.wall,
                     contacts.gap, contacts.normal, contacts.mu, mu_r, self.radius, h,
                     self.facets, rows.rolling_facets, wall_velocity, wall_spin,
                     self.inv_sqrt_mass, row_start, self.angular, self.offset_a,
                     self.offset_b, self.col_ptr)

        def write(matrix, lower):
            write_pattern = matrix and self._pattern_in_buffer != self.pattern_writes
            _kernels.write_rows(*arguments, matrix, write_pattern, self.row_index,
                                self.values, lower, self.recovery)
            if matrix:
                self._pattern_in_buffer = self.pattern_writes
                self.matrix_writes += 1

        def write_matrix():
            if assembled != self._assembled:
                raise RuntimeError("a QP's matrix was first read after its assembler's next "
                                   "step rewrote the buffers: read it within its step")
            write(True, self._spare_lower)     # the bounds an effect may have changed stay
            return self.row_index[:nnz], self.values[:nnz]

        spheres = self._spheres(contacts, h, wall_velocity)   # with the bounds
        if spheres is None:
            write(True, self.lower)
        np.multiply(free_momentum, -self.inv_sqrt_mass, out=self.q)
        matrix = (None, None) if spheres is not None else \
            (self.row_index[:nnz], self.values[:nnz])
        return AssembledQP(self.n_vars, n_rows, self.col_ptr, *matrix, self.q,
                           self.lower[:n_rows], row_start, same_pattern, self.cone,
                           contacts.mu, spheres, write_matrix=write_matrix)

    def _spheres(self, contacts, h, wall_velocity):
        """ContactQP.spheres for this step's rows (3D exact cone), their bounds written in
        self.lower with them (A waits for a reader the sphere form cannot serve), or None."""
        if self.dim != 3 or self.rows.family != _kernels.EXACT or contacts.count == 0:
            return None
        pair = self.sphere_pair[: contacts.count]
        form = self.sphere_form[: 15 * contacts.count]
        if not _kernels.sphere_form(contacts.body_a, contacts.body_b, contacts.wall,
                                    contacts.gap, contacts.normal, self.radius,
                                    self.inv_sqrt_mass, h, wall_velocity,
                                    self.recovery,
                                    self.row_start[: contacts.count + 1], pair, form,
                                    self.lower):
            return None
        return pair, form


def warm_start_impulses(previous_index: np.ndarray, previous_row_start: np.ndarray,
                        previous_impulse: np.ndarray, row_start: np.ndarray,
                        previous_normal: np.ndarray | None = None,
                        normal: np.ndarray | None = None, exact: bool = False) -> np.ndarray:
    """Each contact's row impulses of the step before (previous_index from
    contact.match_previous), zero for a new contact or one whose row count changed. Given
    both steps' normals (3D rows of the exact cone, exact = True, or of the polyhedral one:
    QPAssembler.warm_start), the friction impulses are turned into this step's tangent basis
    (_kernels.turn_tangential)."""
    out = np.empty(int(row_start[-1]))
    _kernels.map_multipliers(previous_index, previous_row_start, previous_impulse, row_start,
                             out)
    if previous_normal is not None and normal is not None:
        _kernels.turn_tangential(exact, previous_index, previous_row_start, previous_normal,
                                 row_start, normal, out)
    return out


def dense_reference(model, contacts, h, free_momentum, wall_velocity, cone_facets):
    """Plain dense construction of eq. (16) in unscaled velocities, for tests:
    returns (M, k, G, lower) with the QP min 1/2 v^T M v + k^T v s.t. G v >= lower."""
    dim = model.dim
    rot = rotational_dof(dim)
    ndof = dim + rot
    m = 2 if dim == 2 else cone_facets
    M = np.diag(model.mass_diagonal())
    k = -np.asarray(free_momentum, float)
    rows, lower = [], []

    def cross(a, b):
        return np.array([a[0] * b[1] - a[1] * b[0]]) if dim == 2 else np.cross(a, b)

    for c in range(contacts.count):
        n = contacts.normal[c]
        if dim == 2:
            t1, t2 = np.array([-n[1], n[0]]), np.zeros(2)
        else:
            e = np.zeros(3)
            a = np.abs(n)   # the axis after the largest component (qp/_kernels.tangent_basis)
            largest = 2 if a[2] >= a[0] and a[2] >= a[1] else (0 if a[0] >= a[1] else 1)
            e[(largest + 1) % 3] = 1.0
            t1 = np.cross(e, n)
            t1 /= np.linalg.norm(t1)
            t2 = np.cross(n, t1)
        mu = contacts.mu[c]
        directions = [np.cos(2 * np.pi * j / m) * t1 + np.sin(2 * np.pi * j / m) * t2
                      for j in range(m)] if mu > 0 else [np.zeros(dim)]
        a, b = contacts.body_a[c], contacts.body_b[c]
        for d in directions:
            u = n + mu * d
            row = np.zeros(M.shape[0])
            r_a = -model.radius[a] * n
            row[a * ndof: a * ndof + dim] = u
            row[a * ndof + dim: (a + 1) * ndof] = cross(r_a, u)
            bound = -contacts.gap[c] / h
            if b >= 0:
                r_b = model.radius[b] * n
                row[b * ndof: b * ndof + dim] = -u
                row[b * ndof + dim: (b + 1) * ndof] = -cross(r_b, u)
            else:
                bound += u @ wall_velocity[contacts.wall[c]]
            rows.append(row)
            lower.append(bound)
    G = np.array(rows).reshape(len(rows), M.shape[0])
    return M, k, G, np.array(lower)
