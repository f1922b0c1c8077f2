"""Numba kernels of the dual solver's block form: APGD on the exact cone (eq. 18) over each
contact's dense block of A (qp/blocks.py), gathered once per step, instead of the CSC.

The problem is _dual_kernels.py's: min_{gamma in K} 1/2 |A^T gamma - q|^2 - l.gamma with
x = A^T gamma - q and the gradient g = A x - l. One iteration's two operator passes are two
tight loops over the contacts: x = B^T gamma - q scatters each contact's block into its (at
most twelve) columns, g = B x - l gathers them into its rows; with every contact's rows the
same (3 in 3D, 2 in 2D: `rows`), the loops are written for that width, so the block stays in
registers (a loop over a contact's rows in memory cost 4x, measured). The vector work of an
iteration is fused into three passes over the rows (the projected step with its backtracking
measure, the curvature test, the residual and momentum update).

Body form (3D, three rows per contact): where every contact's columns are one or two bodies'
six consecutive dofs (every 3D scene: a wall or fixed body has none), `body_layout` copies the
(preconditioned) blocks into a fixed 3 x 12 layout with each side's first column (`pair`; a
contact with one body has zeros for its second side, which names the first one's columns),
and the operator passes loop over exactly two six-column groups with contiguous loads:
A^T gamma 1.5-1.8x, A x 1.6-2.7x faster per contact than over twelve column indices on the
captured 1000-sphere bed (docs/solvers.md). The passes read it in the sphere form
(`sphere_layout`): a sphere's block is its 3 x 3 linear block F, its normal and three
scalars, 15 numbers instead of 36 (each pass 1.3x faster on the bed). For the exact cone the
assembler writes that form itself (ContactQP.spheres, qp/_kernels.sphere_form), and
`sphere_operands` scales it without gathering a block. 2D (two rows on bodies
of three dofs) has its own 2 x 6 layout. 3D polyhedral contacts of m facet rows (eq. 16) keep
the 3 x 12 block of [n; mu t1; mu t2] their rows are made of (`facet_layout`), in the sphere
form too: a pass maps a contact's m multipliers onto it and back with the facets' cos and
sin, so it reads 15 numbers a contact, not 12 m. 3D rolling facets (m x R rows, n + mu d_i
+ mu_r rho_j) keep the 5 x 12 block of those three rows and the two rolling rows, which on
spheres are two multiples of the sliding rows' F (`rolling_layout`, `rolling_form`): 17
numbers a contact, not 12 m R (384 for 8 x 4: 4.2x less time an iteration on a 500-sphere
bed's 1944 contacts, the same iterations). Elsewhere (a block of another form) `pair`
is empty (NO_BODIES) and the passes take the column-index loops.

Preconditioning keeps the cone: gamma_c = D_c y_c with D_c = diag(d_n, d_t, d_t) maps the
Coulomb cone of mu onto the one of mu' = mu d_n / d_t (`cone_scaling`), so APGD runs on y with
the blocks' rows scaled by D_c (`scale_rows`) and a Euclidean projection on the widened cone.
For spheres W_c = B_c B_c^T = diag(a, b, b), and d = W^(-1/2) makes every diagonal block the
identity (block Jacobi). The stopping residual is measured in the original variables (the
common natural-map residual), so the scaling changes the path, not what "converged" means.

Variants: every pass is written once, with its loops over contacts or rows as `prange` and
its branches on the form (FORM, ROWS), and compiled per form and thread mode (`_variant`,
`kernels`): serial, where prange is a plain loop, and parallel (numba's parallel=True),
where those loops are split over numba's threads. A scene compiles the variants it calls.
Only A^T gamma is not a loop of independent iterations (two contacts of one body add into
its columns): in parallel each thread scatters its share of the contacts into its own row
of `partial`, and a second loop over the columns sums the rows (a column-major gather does
2.2x the scatter's work and a colouring starts the threads once per colour: docs/solvers.md,
"Threads"). A form's serial and parallel variants give the same iterates up to the order
of the sums. A 3D problem too large for the cache takes a far variant of its form (the
comment at PREFETCH_AHEAD): its passes prefetch the second body of the contacts ahead, and
the exact cone's sphere form is read in single precision.
"""
import functools
import types
from typing import NamedTuple

import numpy as np
from llvmlite import ir
from numba import njit, prange
from numba.core import cgutils
from numba.core import types as numba_types
from numba.extending import intrinsic

from ._dual_kernels import (LIPSCHITZ_DECAY, LIPSCHITZ_GROWTH, _copy, grown_lipschitz,
                            upper_model_holds)
from ._gauss_seidel_kernels import _block_times3

MIXED = 0      # `rows` when contacts differ in their number of rows (1, 2 or 3)
ORTHANT = -1.0     # a contact's mu when its rows are polyhedral facets (eq. 16), not a cone


_PASSES = []              # the Python functions of the passes, compiled per variant

# The forms a problem's blocks come in (`form_of`). Every pass branches on FORM and ROWS,
# constants of the variant it is compiled in (`_variant`), so each variant's machine code
# holds its own form's loops only: numba drops the other branches before it types them.
# (With the form a run-time argument every kernel compiled every form's loops, and a first
# run spent ~20 s of its ~35 s compiling this module.)
BODY3, BODY2, BODY_FACETS, COLUMNS3, COLUMNS2, COLUMN_FACETS, COLUMNS, BODY_ROLLING = range(8)
FACET_ROWS = -1     # ROWS of the facet forms: m >= 4 rows of eq. (16) per contact (or m x R
#                     rolling facets), each kept >= 0
_FORMS = {BODY3: ("body3", 3), BODY2: ("body2", 2), BODY_FACETS: ("body_facets", FACET_ROWS),
          COLUMNS3: ("columns3", 3), COLUMNS2: ("columns2", 2),
          COLUMN_FACETS: ("column_facets", FACET_ROWS), COLUMNS: ("columns", MIXED),
          BODY_ROLLING: ("body_rolling", FACET_ROWS)}
FORM = ROWS = FAR = PARALLEL = None        # each variant's namespace sets them

# numba's fastmath flags of the passes: sums may be reordered (and a * b + c fused), so the
# loops that add up over the contacts (the projected step's |candidate - y|^2, the curvature
# and restart sums) vectorize; no flag that assumes away NaN or inf (the iteration tests
# for them). The iterates move by rounding only (docs/solvers.md).
REORDER_SUMS = {"reassoc", "contract"}


def _pass(function):
    """A pass or kernel: kept as Python, compiled in each variant (`_variant`)."""
    _PASSES.append(function)
    return function


def form_of(rows: int, pair: np.ndarray, body: np.ndarray) -> int:
    """The form of the operands (rows, ..., pair, body): the body form (pair not empty,
    body_layout, facet_layout or rolling_layout: a rolling form's body is longer than the
    sphere form's 15 numbers a contact, rolling_form) or the column-index one, by the
    contacts' rows."""
    bodies = pair.shape[0] > 0
    if rows == 3:
        return BODY3 if bodies else COLUMNS3
    if rows == 2:
        return BODY2 if bodies else COLUMNS2
    if rows > 3:
        if not bodies:
            return COLUMN_FACETS
        return BODY_ROLLING if body.shape[0] > 15 * pair.shape[0] else BODY_FACETS
    return COLUMNS


# ---- operator passes ----------------------------------------------------------------------
# The far variant: past the cache, the passes are bound by memory, not arithmetic. A bed of
# ~10^5 spheres streams ~300 MB through the cache an iteration, which evicts the bodies'
# velocities between passes: each contact's second body (anywhere within a few hundred of
# the first's index) then misses the cache in A x and A^T gamma, one DRAM latency a contact.
# So the variant for a 3D body form of at least FAR_MIN_CONTACTS contacts asks for the
# second body PREFETCH_AHEAD contacts ahead, and (the exact cone's sphere form, which both
# passes read) takes the form in single precision, FAR_DTYPE: 60 bytes a contact instead of
# 120, the sums still in double (the form's rounding, ~6e-8 of each entry, moves the
# iterates as rounding does). The bench bed's shaken solves (docs/solvers.md, "The far
# variant"): 10^5 spheres (420 000 contacts) 0.75x the time with the prefetches, 0.73x of
# that with the single-precision form; 25 000 spheres 0.76x with both, 9000 (38 000
# contacts) 0.94-0.96x (the prefetches alone 1.00x); 1000 spheres fit the cache, where the
# work of either is for nothing, so the usual variant has neither.
PREFETCH_AHEAD = 16
FAR_MIN_CONTACTS = 30_000
FAR_DTYPE = np.float32


def past_cache(pair: np.ndarray) -> bool:
    """Whether a problem of these contacts (a body form's `pair`) takes the far variant."""
    return pair.shape[0] >= FAR_MIN_CONTACTS


@intrinsic
def _prefetch(typingctx, array, index):
    """Prefetch the cache lines of array[index] and array[index + 5] (a body's six dofs may
    straddle two lines) into every cache level (llvm.prefetch)."""
    def codegen(context, builder, signature, args):
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        byte_pointer = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        function = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [byte_pointer, i32, i32, i32]),
            "llvm.prefetch.p0i8")
        for offset in (0, 5):
            at = builder.add(args[1], ir.Constant(args[1].type, offset))
            pointer = builder.bitcast(builder.gep(data, [at]), byte_pointer)
            # (read, locality 3: keep in all levels, data cache)
            builder.call(function, [pointer, ir.Constant(i32, 0), ir.Constant(i32, 3),
                                    ir.Constant(i32, 1)])
        return context.get_dummy_value()
    return numba_types.void(array, index), codegen


NO_BODIES = (np.empty((0, 2), np.int64), np.empty(0))   # (pair, body): no body form


@njit(cache=True, error_model="numpy")
def body_layout(rows, dof, cols, col_start, block, pair, body):
    """The body form of `rows`-row blocks over bodies of `dof` dofs (3D: 3 rows, 6 dofs; 2D:
    2 and 3): pair[c] = the first column of each of the contact's one or two dof groups,
    body[2 dof rows c + rows k + i] = row i of the block's k-th column (k = dof s + m: group
    s, dof m). A contact with one body has a second side of zeros on the first one's columns
    (it adds nothing, and the passes need no branch). Returns False, with pair and body
    unusable, where a contact's columns are not such groups."""
    side_size = dof * rows
    for c in range(col_start.shape[0] - 1):
        c0 = col_start[c]
        width = col_start[c + 1] - c0
        if width != dof and width != 2 * dof:
            return False
        for side in range(2):
            at = (2 * c + side) * side_size
            if dof * side >= width:
                pair[c, side] = pair[c, 0]
                for k in range(side_size):
                    body[at + k] = 0.0
                continue
            first = cols[c0 + dof * side]
            for m in range(dof):
                if cols[c0 + dof * side + m] != first + m:
                    return False
            pair[c, side] = first
            for k in range(side_size):
                body[at + k] = block[rows * (c0 + dof * side) + k]
    return True


@njit(cache=True, error_model="numpy")
def _facet_angles(facets):
    """cos and sin of the facet angles 2 pi k / m of eq. (16)'s d_k (qp/_kernels.py)."""
    cos = np.empty(facets)
    sin = np.empty(facets)
    for k in range(facets):
        cos[k] = np.cos(2.0 * np.pi * k / facets)
        sin[k] = np.sin(2.0 * np.pi * k / facets)
    return cos, sin


NO_SIDE = -1           # _side_start: the contact has one body
NOT_ONE_BODY = -2      # _side_start: the side's six columns are not one body's dofs


@njit(cache=True, inline="always", error_model="numpy")
def _side_start(cols, c0, width, side):
    """The first column of side `side` (0 or 1) of a 3D contact whose `width` columns start
    at cols[c0]: six consecutive dofs of one body, or NO_SIDE (a contact with one body has no
    second side) or NOT_ONE_BODY (its six columns are not one body's)."""
    if 6 * side >= width:
        return NO_SIDE
    first = cols[c0 + 6 * side]
    for m in range(6):
        if cols[c0 + 6 * side + m] != first + m:
            return NOT_ONE_BODY
    return first


@njit(cache=True, error_model="numpy")
def facet_layout(facets, cols, col_start, block, pair, body):
    """The body form of 3D polyhedral contacts of m = `facets` rows each (eq. 16: row k is
    u_k = n + mu d_k, d_k = cos(2 pi k/m) t1 + sin(2 pi k/m) t2, on bodies of 6 dofs): a
    contact's m x 12 block is C B_c with C_k = (1, cos, sin) of facet k and B_c the 3 x 12 block
    of [n; mu t1; mu t2], which `body` holds as body_layout's 3D layout does (row sums over
    the facets recover it: sum_k d_k = 0, sum_k cos^2 = m / 2 for m >= 3). So an operator
    pass reads 3 x 12 numbers per contact, not m x 12. Returns False (pair and body unusable)
    where a contact's columns are not one or two bodies' 6 dofs, or its rows are not facets of
    that form (rolling facets, effects/rolling.py): the rows rebuilt from B_c are checked
    against the block."""
    return rolling_layout(facets, 0, cols, col_start, block, pair, body, np.empty(0))


@njit(cache=True, error_model="numpy")
def rolling_layout(facets, rolling_facets, cols, col_start, block, pair, body, roll):
    """The body form of 3D contacts of m x R rolling facet rows (effects/rolling.py,
    qp/_kernels.rolling_row: row k = i R + j is n + mu d_i + mu_r rho_j on the rotations, with
    d_i, rho_j at the angles 2 pi i / m, 2 pi j / R), m = `facets`, R = `rolling_facets`,
    both >= 3: a contact's block is C B_c with C_ij = (1, cos_i, sin_i, cos_j, sin_j) and B_c
    the 5 x 12 block of [n; mu t1; mu t2; mu_r t1 (rotations); mu_r t2 (rotations)],
    recovered by sums over the facets as facet_layout does over one index. `body` gets its
    first three rows in facet_layout's layout (then sphere_layout's), roll[24 c:] the two
    rolling rows' entries (side, column, row). Returns False (pair, body and roll unusable)
    where a contact's columns are not one or two bodies' 6 dofs, or its rows are not rolling
    facets of that shape (the rows rebuilt from B_c are checked against the block).
    rolling_facets = 0: eq. (16)'s m facet rows alone (facet_layout; roll unused)."""
    cos_i, sin_i = _facet_angles(facets)
    rolling = max(rolling_facets, 1)
    if rolling_facets > 0:
        cos_j, sin_j = _facet_angles(rolling)
    else:           # one "rolling facet" of zero weight: the sums below are facet_layout's
        cos_j, sin_j = np.zeros(1), np.zeros(1)
    rows = facets * rolling
    for c in range(col_start.shape[0] - 1):
        c0 = col_start[c]
        width = col_start[c + 1] - c0
        if width != 6 and width != 12:
            return False
        for side in range(2):
            at = (2 * c + side) * 18
            first = _side_start(cols, c0, width, side)
            if first == NOT_ONE_BODY:
                return False
            if first == NO_SIDE:
                pair[c, side] = pair[c, 0]
                for k in range(18):
                    body[at + k] = 0.0
                if rolling_facets > 0:
                    for k in range(12):
                        roll[(2 * c + side) * 12 + k] = 0.0
                continue
            pair[c, side] = first
            for m in range(6):
                column = rows * (c0 + 6 * side + m)
                n = t1 = t2 = r1 = r2 = size = 0.0
                for i in range(facets):
                    for j in range(rolling):
                        a = block[column + i * rolling + j]
                        n += a
                        t1 += cos_i[i] * a
                        t2 += sin_i[i] * a
                        r1 += cos_j[j] * a
                        r2 += sin_j[j] * a
                        size = max(size, abs(a))
                n /= rows
                t1 *= 2.0 / rows
                t2 *= 2.0 / rows
                r1 *= 2.0 / rows
                r2 *= 2.0 / rows
                if m < 3 and max(abs(r1), abs(r2)) > 1e-12 * size:
                    return False        # a rolling row acts on the rotations only
                for i in range(facets):
                    for j in range(rolling):
                        rebuilt = n + cos_i[i] * t1 + sin_i[i] * t2 + cos_j[j] * r1 + \
                            sin_j[j] * r2
                        if abs(rebuilt - block[column + i * rolling + j]) > 1e-12 * size:
                            return False
                body[at + 3 * m] = n
                body[at + 3 * m + 1] = t1
                body[at + 3 * m + 2] = t2
                if rolling_facets > 0:
                    roll[(2 * c + side) * 12 + 2 * m] = r1
                    roll[(2 * c + side) * 12 + 2 * m + 1] = r2
    return True


@njit(cache=True, error_model="numpy")
def rolling_form(roll, rolling_facets, sphere):
    """The rolling form: the sphere form (sphere_layout) of the rows [n; mu t1; mu t2] in
    sphere[:15 C], then two numbers a contact, and R. A sphere's rolling row j acts on side s's
    rotations as mu_r t_j / sqrt(I_s): a multiple r_s of the sliding row's linear part F_j =
    mu t_j / sqrt(m_a) (r_a = mu_r sqrt(m_a) / (mu sqrt(I_a)), r_b the same with -sqrt(I_b);
    0 for a contact's absent second side), so sphere[15 C + 2 c:] = r_a, r_b, and
    sphere[17 C] = R. Returns False (sphere unusable) where a contact's rolling rows differ
    from that form by more than 1e-12 of their norm."""
    contacts = roll.shape[0] // 24
    tail = 15 * contacts
    for c in range(contacts):
        f = 15 * c + 3              # F_1 and F_2: sphere[f:f + 3], sphere[f + 3:f + 6]
        basis = 0.0
        for k in range(6):
            basis += sphere[f + k] ** 2
        for side in range(2):
            p = (2 * c + side) * 12 + 6     # the rotations' three columns, two rows each
            dot = 0.0
            size = 0.0
            for m in range(3):
                for row in range(2):
                    e = roll[p + 2 * m + row]
                    dot += e * sphere[f + 3 * row + m]
                    size += e * e
            r = dot / basis if basis > 0.0 else 0.0
            misfit = 0.0
            for m in range(3):
                for row in range(2):
                    misfit += (roll[p + 2 * m + row] - r * sphere[f + 3 * row + m]) ** 2
            if misfit > 1e-24 * max(size, 1e-300) and size > 0.0:
                return False
            sphere[tail + 2 * c + side] = r
    sphere[17 * contacts] = rolling_facets
    return True


@njit(cache=True, inline="always", error_model="numpy")
def _multiple_of(body, p, basis, b0):
    """The least-squares multiple s of the 3 x 3 basis[b0:b0 + 9] (row by row) that fits the
    3 x 3 part of a body-form block at body[p:] (column by column), its misfit |part - s
    basis|^2, |part|^2 and |basis|^2."""
    dot = 0.0
    basis_size = 0.0
    for k in range(9):
        v = basis[b0 + k]
        dot += body[p + 3 * (k % 3) + k // 3] * v
        basis_size += v * v
    s = dot / basis_size if basis_size > 0.0 else 0.0
    misfit = 0.0
    size = 0.0
    for k in range(9):
        e = body[p + 3 * (k % 3) + k // 3]
        misfit += (e - s * basis[b0 + k]) ** 2
        size += e * e
    return s, misfit, size, basis_size


@njit(cache=True, error_model="numpy")
def sphere_layout(body, pair, sphere):
    """The sphere form of 3D blocks in body_layout's (or facet_layout's) 3 x 12 layout: 15
    numbers a contact instead of 36. A sphere's lever arm lies along the normal, so
    (qp/_kernels.exact_row) the angular entries of a row u are -R n x u: with F the 3 x 3 block
    of side a's linear dofs (rows [n; t1; t2] as scaled), side b's linear block is beta F and
    the angular ones alpha_a n x F_i, alpha_b n x F_i (row by row), so B_c x = F u with
    u = v_a + beta v_b + (alpha_a w_a + alpha_b w_b) x n, and B_c^T g adds w = F^T g, alpha n x w
    and beta w. sphere[15 c:] = F row by row, the unit n, beta, alpha_a, alpha_b. Returns
    False (sphere unusable) where a contact's block differs from that form by more than 1e-12
    of its norm, or its first row has no linear part."""
    nxf = np.empty(9)         # n x F_i, row by row
    for c in range(pair.shape[0]):
        p = 36 * c
        at = 15 * c
        for i in range(3):
            for m in range(3):
                sphere[at + 3 * i + m] = body[p + 3 * m + i]
        norm = np.sqrt(sphere[at] ** 2 + sphere[at + 1] ** 2 + sphere[at + 2] ** 2)
        if norm == 0.0:
            return False
        n0 = sphere[at] / norm
        n1 = sphere[at + 1] / norm
        n2 = sphere[at + 2] / norm
        for i in range(3):
            f0 = sphere[at + 3 * i]
            f1 = sphere[at + 3 * i + 1]
            f2 = sphere[at + 3 * i + 2]
            nxf[3 * i] = n1 * f2 - n2 * f1
            nxf[3 * i + 1] = n2 * f0 - n0 * f2
            nxf[3 * i + 2] = n0 * f1 - n1 * f0
        beta, misfit_b, size_b, size_f = _multiple_of(body, p + 18, sphere, at)
        alpha_a, misfit_wa, size_wa, _ = _multiple_of(body, p + 9, nxf, 0)
        alpha_b, misfit_wb, size_wb, _ = _multiple_of(body, p + 27, nxf, 0)
        if misfit_b + misfit_wa + misfit_wb > 1e-24 * (size_f + size_b + size_wa + size_wb):
            return False
        sphere[at + 9] = n0
        sphere[at + 10] = n1
        sphere[at + 11] = n2
        sphere[at + 12] = beta
        sphere[at + 13] = alpha_a
        sphere[at + 14] = alpha_b
    return True


@njit(cache=True, inline="always", error_model="numpy")
def _sphere_scatter3(sphere, pair, c, g0, g1, g2, out):
    """B_c^T (g0, g1, g2) for contact c in the sphere form (sphere_layout): its second body's
    six entries added into out, its first body's six returned (the caller holds the first
    body's sums: _scatter)."""
    p = 15 * c
    w0 = sphere[p] * g0 + sphere[p + 3] * g1 + sphere[p + 6] * g2
    w1 = sphere[p + 1] * g0 + sphere[p + 4] * g1 + sphere[p + 7] * g2
    w2 = sphere[p + 2] * g0 + sphere[p + 5] * g1 + sphere[p + 8] * g2
    n0 = sphere[p + 9]
    n1 = sphere[p + 10]
    n2 = sphere[p + 11]
    c0 = n1 * w2 - n2 * w1
    c1 = n2 * w0 - n0 * w2
    c2 = n0 * w1 - n1 * w0
    beta = sphere[p + 12]
    alpha_a = sphere[p + 13]
    alpha_b = sphere[p + 14]
    b = pair[c, 1]
    out[b] += beta * w0
    out[b + 1] += beta * w1
    out[b + 2] += beta * w2
    out[b + 3] += alpha_b * c0
    out[b + 4] += alpha_b * c1
    out[b + 5] += alpha_b * c2
    return w0, w1, w2, alpha_a * c0, alpha_a * c1, alpha_a * c2


@njit(cache=True, inline="always", error_model="numpy")
def _sphere_times3(sphere, c, b, xa0, xa1, xa2, xa3, xa4, xa5, x):
    """B_c x for contact c in the sphere form (sphere_layout): its first body's six entries
    of x given (xa0..xa5: the caller holds them over the body's contacts), its second body's
    (b) read."""
    p = 15 * c
    beta = sphere[p + 12]
    alpha_a = sphere[p + 13]
    alpha_b = sphere[p + 14]
    o0 = alpha_a * xa3 + alpha_b * x[b + 3]
    o1 = alpha_a * xa4 + alpha_b * x[b + 4]
    o2 = alpha_a * xa5 + alpha_b * x[b + 5]
    n0 = sphere[p + 9]
    n1 = sphere[p + 10]
    n2 = sphere[p + 11]
    u0 = xa0 + beta * x[b] + o1 * n2 - o2 * n1
    u1 = xa1 + beta * x[b + 1] + o2 * n0 - o0 * n2
    u2 = xa2 + beta * x[b + 2] + o0 * n1 - o1 * n0
    return (sphere[p] * u0 + sphere[p + 1] * u1 + sphere[p + 2] * u2,
            sphere[p + 3] * u0 + sphere[p + 4] * u1 + sphere[p + 5] * u2,
            sphere[p + 6] * u0 + sphere[p + 7] * u1 + sphere[p + 8] * u2)


@njit(cache=True, inline="always", error_model="numpy")
def _store6(out, a, s0, s1, s2, s3, s4, s5):
    out[a] = s0
    out[a + 1] = s1
    out[a + 2] = s2
    out[a + 3] = s3
    out[a + 4] = s4
    out[a + 5] = s5


@_pass
def _scatter(rows, block, cols, block_start, col_start, row_start, pair, body, lo, hi, gamma,
             out):
    """out[cols_c] += B_c^T gamma_c for the contacts lo..hi-1."""
    if FORM == BODY3 or FORM == BODY_FACETS or FORM == BODY_ROLLING:
        if FORM == BODY_FACETS:
            cos, sin = _facet_angles(rows)
        if FORM == BODY_ROLLING:
            n_contacts = pair.shape[0]
            rolling = int(body[17 * n_contacts])
            cos, sin = _facet_angles(rows // rolling)
            cos_j, sin_j = _facet_angles(rolling)
        # The first body's six sums are held here over its run of contacts (contacts are
        # sorted by their key, first body first: ~4.5 a body on the 3D bed) and stored once,
        # instead of each contact adding into memory what the one before it has just
        # stored: the same additions in the same order, whatever the order of the contacts.
        # A^T gamma 4.6 -> 3.4 ns a contact, the solve 0.92x on the 1000-sphere bed
        # (docs/solvers.md). A contact with one body adds zeros on its second side, which
        # names the first body: what the held sums overwrite.
        run = -1
        s0 = s1 = s2 = s3 = s4 = s5 = 0.0
        for c in range(lo, hi):
            if FAR and c + PREFETCH_AHEAD < hi:
                _prefetch(out, pair[c + PREFETCH_AHEAD, 1])
            if FORM == BODY3:
                g0 = gamma[3 * c]
                g1 = gamma[3 * c + 1]
                g2 = gamma[3 * c + 2]
            elif FORM == BODY_FACETS:       # 3D facets (facet_layout): B_c^T (C^T gamma_c)
                g0 = 0.0
                g1 = 0.0
                g2 = 0.0
                for k in range(rows):
                    gk = gamma[rows * c + k]
                    g0 += gk
                    g1 += cos[k] * gk
                    g2 += sin[k] * gk
            else:       # rolling facets (rolling_layout): C^T gamma_c, five sums
                g0 = g1 = g2 = g3 = g4 = 0.0
                k = rows * c
                for i in range(rows // rolling):
                    for j in range(rolling):
                        gk = gamma[k]
                        g0 += gk
                        g1 += cos[i] * gk
                        g2 += sin[i] * gk
                        g3 += cos_j[j] * gk
                        g4 += sin_j[j] * gk
                        k += 1
            a = pair[c, 0]
            if a != run:
                if run >= 0:
                    _store6(out, run, s0, s1, s2, s3, s4, s5)
                run = a
                s0, s1, s2, s3, s4, s5 = out[a], out[a + 1], out[a + 2], out[a + 3], \
                    out[a + 4], out[a + 5]
            w0, w1, w2, w3, w4, w5 = _sphere_scatter3(body, pair, c, g0, g1, g2, out)
            if FORM == BODY_ROLLING:    # the rolling rows' torque g3 F_1 + g4 F_2, times r_s
                f = 15 * c + 3
                u0 = g3 * body[f] + g4 * body[f + 3]
                u1 = g3 * body[f + 1] + g4 * body[f + 4]
                u2 = g3 * body[f + 2] + g4 * body[f + 5]
                ra = body[15 * n_contacts + 2 * c]
                rb = body[15 * n_contacts + 2 * c + 1]
                w3 += ra * u0
                w4 += ra * u1
                w5 += ra * u2
                b = pair[c, 1]
                out[b + 3] += rb * u0
                out[b + 4] += rb * u1
                out[b + 5] += rb * u2
            s0 += w0
            s1 += w1
            s2 += w2
            s3 += w3
            s4 += w4
            s5 += w5
        if run >= 0:
            _store6(out, run, s0, s1, s2, s3, s4, s5)
    elif FORM == BODY2:        # 2D: two rows, three dofs a side; the first body held as above
        run = -1
        s0 = s1 = s2 = 0.0
        for c in range(lo, hi):
            g0 = gamma[2 * c]
            g1 = gamma[2 * c + 1]
            a = pair[c, 0]
            b = pair[c, 1]
            if a != run:
                if run >= 0:
                    out[run] = s0
                    out[run + 1] = s1
                    out[run + 2] = s2
                run = a
                s0, s1, s2 = out[a], out[a + 1], out[a + 2]
            p = 12 * c
            s0 += body[p] * g0 + body[p + 1] * g1
            s1 += body[p + 2] * g0 + body[p + 3] * g1
            s2 += body[p + 4] * g0 + body[p + 5] * g1
            for m in range(3):
                out[b + m] += body[p + 6 + 2 * m] * g0 + body[p + 7 + 2 * m] * g1
        if run >= 0:
            out[run] = s0
            out[run + 1] = s1
            out[run + 2] = s2
    elif FORM == COLUMNS3:
        for c in range(lo, hi):
            g0 = gamma[3 * c]
            g1 = gamma[3 * c + 1]
            g2 = gamma[3 * c + 2]
            for m in range(col_start[c], col_start[c + 1]):
                p = 3 * m
                out[cols[m]] += block[p] * g0 + block[p + 1] * g1 + block[p + 2] * g2
    elif FORM == COLUMNS2:
        for c in range(lo, hi):
            g0 = gamma[2 * c]
            g1 = gamma[2 * c + 1]
            for m in range(col_start[c], col_start[c + 1]):
                p = 2 * m
                out[cols[m]] += block[p] * g0 + block[p + 1] * g1
    else:
        for c in range(lo, hi):
            r0 = row_start[c]
            nr = row_start[c + 1] - r0
            p = block_start[c]
            for m in range(col_start[c], col_start[c + 1]):
                s = 0.0
                for i in range(nr):
                    s += block[p + i] * gamma[r0 + i]
                out[cols[m]] += s
                p += nr


@_pass
def _transpose_times_minus(rows, block, cols, block_start, col_start, row_start, pair, body,
                           gamma, q, x, partial):
    """x = B^T gamma - q: per contact, its block's columns scattered into x. With
    partial.shape[0] = k > 1 chunks, chunk t's contacts go into partial[t] (one chunk per
    thread in the parallel variant) and x sums the chunks."""
    n_vars = x.shape[0]
    n_contacts = row_start.shape[0] - 1
    chunks = partial.shape[0]
    if chunks <= 1:
        for j in range(n_vars):
            x[j] = -q[j]
        _scatter(rows, block, cols, block_start, col_start, row_start, pair, body, 0,
                 n_contacts, gamma, x)
    else:
        for t in prange(chunks):
            own = partial[t]
            for j in range(n_vars):
                own[j] = 0.0
            _scatter(rows, block, cols, block_start, col_start, row_start, pair, body,
                     t * n_contacts // chunks, (t + 1) * n_contacts // chunks, gamma, own)
        for j in prange(n_vars):
            s = -q[j]
            for t in range(chunks):
                s += partial[t, j]
            x[j] = s


@_pass
def _times_minus(rows, block, cols, block_start, col_start, row_start, pair, body, x, lower,
                 g, partial):
    """g = B x - l: per contact, its columns of x gathered through its block (the branch on
    `rows` outside the loops: inside them the loop ran 4x slower within apgd; the body
    form's 3D and 2D loops are written apart for the same reason: one loop over `dof` and
    `rows` made the 2D gather 2.6x slower, 8.8 -> 23 ns per contact). The parallel
    variant's 3D body forms split the contacts into partial.shape[0] chunks (its threads)."""
    n_contacts = row_start.shape[0] - 1
    if FORM == BODY3 or FORM == BODY_FACETS or FORM == BODY_ROLLING:
        if FORM == BODY_FACETS:
            cos, sin = _facet_angles(rows)
        if FORM == BODY_ROLLING:
            rolling = int(body[17 * n_contacts])
            cos, sin = _facet_angles(rows // rolling)
            cos_j, sin_j = _facet_angles(rolling)
        # each chunk's contacts in order, the first body's six entries of x held over its
        # run of contacts as _scatter holds its sums: A x 3.8 -> 3.3 ns a contact on the
        # 1000-sphere bed (in the parallel variant one chunk a thread: partial's rows)
        chunks = partial.shape[0] if PARALLEL else 1
        for t in prange(chunks):
            run = -1
            xa0 = xa1 = xa2 = xa3 = xa4 = xa5 = 0.0
            for c in range(t * n_contacts // chunks, (t + 1) * n_contacts // chunks):
                if FAR and c + PREFETCH_AHEAD < n_contacts:
                    _prefetch(x, pair[c + PREFETCH_AHEAD, 1])
                a = pair[c, 0]
                if a != run:
                    run = a
                    xa0, xa1, xa2, xa3, xa4, xa5 = x[a], x[a + 1], x[a + 2], x[a + 3], \
                        x[a + 4], x[a + 5]
                y0, y1, y2 = _sphere_times3(body, c, pair[c, 1], xa0, xa1, xa2, xa3, xa4,
                                            xa5, x)
                if FORM == BODY3:
                    g[3 * c] = y0 - lower[3 * c]
                    g[3 * c + 1] = y1 - lower[3 * c + 1]
                    g[3 * c + 2] = y2 - lower[3 * c + 2]
                elif FORM == BODY_FACETS:       # 3D facets (facet_layout): C (B_c x) - l
                    for k in range(rows):
                        r = rows * c + k
                        g[r] = y0 + cos[k] * y1 + sin[k] * y2 - lower[r]
                else:       # rolling facets: the rolling rows F_j . (r_a w_a + r_b w_b)
                    b = pair[c, 1]
                    ra = body[15 * n_contacts + 2 * c]
                    rb = body[15 * n_contacts + 2 * c + 1]
                    o0 = ra * xa3 + rb * x[b + 3]
                    o1 = ra * xa4 + rb * x[b + 4]
                    o2 = ra * xa5 + rb * x[b + 5]
                    f = 15 * c + 3
                    y3 = body[f] * o0 + body[f + 1] * o1 + body[f + 2] * o2
                    y4 = body[f + 3] * o0 + body[f + 4] * o1 + body[f + 5] * o2
                    r = rows * c
                    for i in range(rows // rolling):
                        sliding = y0 + cos[i] * y1 + sin[i] * y2
                        for j in range(rolling):
                            g[r] = sliding + cos_j[j] * y3 + sin_j[j] * y4 - lower[r]
                            r += 1
    elif FORM == BODY2:        # 2D (holding the first body's entries here gained nothing)
        for c in prange(n_contacts):
            y0 = -lower[2 * c]
            y1 = -lower[2 * c + 1]
            a = pair[c, 0]
            b = pair[c, 1]
            for m in range(3):
                p = 12 * c + 2 * m
                xa = x[a + m]
                xb = x[b + m]
                y0 += body[p] * xa + body[p + 6] * xb
                y1 += body[p + 1] * xa + body[p + 7] * xb
            g[2 * c] = y0
            g[2 * c + 1] = y1
    elif FORM == COLUMNS3:
        for c in prange(n_contacts):
            c0 = col_start[c]
            y0, y1, y2 = _block_times3(block, cols, 3 * c0, c0, col_start[c + 1] - c0, x,
                                       lower, 3 * c)
            g[3 * c] = y0
            g[3 * c + 1] = y1
            g[3 * c + 2] = y2
    elif FORM == COLUMNS2:
        for c in prange(n_contacts):
            y0 = -lower[2 * c]
            y1 = -lower[2 * c + 1]
            for m in range(col_start[c], col_start[c + 1]):
                p = 2 * m
                xm = x[cols[m]]
                y0 += block[p] * xm
                y1 += block[p + 1] * xm
            g[2 * c] = y0
            g[2 * c + 1] = y1
    else:
        for c in prange(n_contacts):
            r0 = row_start[c]
            nr = row_start[c + 1] - r0
            for i in range(nr):
                g[r0 + i] = -lower[r0 + i]
            p = block_start[c]
            for m in range(col_start[c], col_start[c + 1]):
                xm = x[cols[m]]
                for i in range(nr):
                    g[r0 + i] += block[p + i] * xm
                p += nr


@_pass
def _evaluate(rows, block, cols, block_start, col_start, row_start, pair, body, q, lower, gamma,
              x, g, partial):
    _transpose_times_minus(rows, block, cols, block_start, col_start, row_start, pair, body,
                           gamma, q, x, partial)
    _times_minus(rows, block, cols, block_start, col_start, row_start, pair, body, x, lower, g,
                 partial)


@_pass
def _sum_squares(v):
    s = 0.0
    for i in prange(v.shape[0]):
        s += v[i] * v[i]
    return s


@_pass
def power_lipschitz(rows, block, cols, block_start, col_start, row_start, pair, body,
                    iterations, work_rows, work_rows2, work_vars, partial):
    """Estimate of L = lambda_max(B B^T) by power iteration from a fixed vector."""
    n_rows = work_rows.shape[0]
    zero_rows = np.zeros(n_rows)
    zero_vars = np.zeros(work_vars.shape[0])
    for i in prange(n_rows):
        work_rows[i] = 1.0 + 0.1 * ((i * 7919) % 13)
    estimate = 0.0
    for _ in range(iterations):
        norm = _sum_squares(work_rows)
        if norm == 0.0:
            return 1.0
        norm = np.sqrt(norm)
        for i in prange(n_rows):
            work_rows[i] /= norm
        _evaluate(rows, block, cols, block_start, col_start, row_start, pair, body, zero_vars,
                  zero_rows, work_rows, work_vars, work_rows2, partial)
        estimate = np.sqrt(_sum_squares(work_rows2))
        for i in prange(n_rows):
            work_rows[i] = work_rows2[i]
    return estimate if estimate > 0.0 else 1.0


# ---- the cone -----------------------------------------------------------------------------
@njit(cache=True, inline="always", error_model="numpy")
def _project(n, t1, t2, nr, mu):
    """Euclidean projection of (n, t1, t2) on {|t| <= mu n} (nr rows: 1 = the half line
    n >= 0, 2 = the 2D cone with t2 = 0). mu = ORTHANT:
    the contact's rows are polyhedral facets (eq. 16), each projected on n >= 0."""
    if nr == 1:
        return max(n, 0.0), 0.0, 0.0
    # selects, not branches, on where the point lies (a bed's contacts lie inside, on and
    # below the cone in no order a branch predictor learns) and on the kind of contact: a
    # branch on mu kept the compiler from vectorizing the projected step over the contacts
    # (4 at a time, 2.2-2.6x faster on the 3D bed, docs/solvers.md). The cone's values of an
    # orthant or frictionless contact are computed and dropped.
    t = np.sqrt(t1 * t1 + t2 * t2)
    inside = t <= mu * n
    nn = n if inside else max((n + mu * t) / (1.0 + mu * mu), 0.0)
    s = 1.0 if inside else mu * nn / max(t, 1e-300)
    friction = mu > 0.0
    orthant = mu == ORTHANT
    return ((nn if friction else max(n, 0.0)),
            (max(t1, 0.0) if orthant else (t1 * s if friction else 0.0)),
            (max(t2, 0.0) if orthant else (t2 * s if friction else 0.0)))


@njit(cache=True, inline="always", error_model="numpy")
def _get(v, r0, nr):
    return v[r0], (v[r0 + 1] if nr > 1 else 0.0), (v[r0 + 2] if nr > 2 else 0.0)


@njit(cache=True, inline="always", error_model="numpy")
def _set(v, r0, nr, a, b, c):
    v[r0] = a
    if nr > 1:
        v[r0 + 1] = b
    if nr > 2:
        v[r0 + 2] = c


@_pass
def _project_all(rows, gamma, row_start, mu):
    """gamma = P_K(gamma) in place, per contact block (rows > 3: facet rows, each >= 0)."""
    if ROWS == FACET_ROWS:
        for i in prange(gamma.shape[0]):
            gamma[i] = max(gamma[i], 0.0)
        return
    for c in prange(row_start.shape[0] - 1):
        r0 = row_start[c]
        nr = row_start[c + 1] - r0
        a, b, d = _get(gamma, r0, nr)
        a, b, d = _project(a, b, d, nr, mu[c])
        _set(gamma, r0, nr, a, b, d)


@njit(cache=True, inline="always", error_model="numpy")
def _residual_term(y, g_scaled, r0, nr, mu, scale, inverse, omega, friction_weight):
    """|(gamma - P_K(gamma - omega g))_c|^2 of one contact (rows r0..r0+nr-1, friction mu)
    in the original variables gamma = scale * y, g = inverse * g_scaled (scale = D,
    inverse = 1 / D of the preconditioned iteration; both 1 without it), its friction rows'
    squares times friction_weight; polyhedral rows (mu = ORTHANT): the largest row's
    square."""
    a, b, d = _get(y, r0, nr)
    sa, sb, sd = _get(scale, r0, nr)
    a, b, d = a * sa, b * sb, d * sd
    ga, gb, gd = _get(g_scaled, r0, nr)
    ia, ib, id_ = _get(inverse, r0, nr)
    pa, pb, pd = _project(a - omega * ga * ia, b - omega * gb * ib, d - omega * gd * id_, nr,
                          mu)
    if mu == ORTHANT:     # per row, as the CSC path's polyhedral measure
        return max((a - pa) ** 2, (b - pb) ** 2, (d - pd) ** 2)
    return (a - pa) ** 2 + friction_weight * (b - pb) ** 2 + friction_weight * (d - pd) ** 2


@_pass
def _residual(rows, y, g_scaled, row_start, mu, scale, inverse, omega, terms,
              friction_weight):
    """The natural-map residual of the original variables, max_c |(gamma - P_K(gamma -
    omega g))_c| / omega (_residual_term) over the Coulomb cones of mu, each contact's
    friction rows weighted by friction_weight (squared terms; 1: the plain 2-norm): the dual
    solver's stopping measure (_dual_kernels.natural_map_residual). rows = 3 or 2: every
    contact has that many rows, a loop the compiler specialises and vectorizes, writing each
    contact's term into `terms` (one per contact) and taking their largest in a second loop
    (as one loop with the largest carried along, or through _residual_term, it stayed
    scalar: 2x slower on the 3D bed)."""
    worst = 0.0
    if ROWS == 3 or ROWS == 2:
        for c in prange(row_start.shape[0] - 1):
            r0 = ROWS * c
            a, b, d = _get(y, r0, ROWS)
            sa, sb, sd = _get(scale, r0, ROWS)
            a, b, d = a * sa, b * sb, d * sd
            ga, gb, gd = _get(g_scaled, r0, ROWS)
            ia, ib, id_ = _get(inverse, r0, ROWS)
            pa, pb, pd = _project(a - omega * ga * ia, b - omega * gb * ib,
                                  d - omega * gd * id_, ROWS, mu[c])
            ea = (a - pa) ** 2
            eb = (b - pb) ** 2
            ed = (d - pd) ** 2
            # a weight of exactly 1 adds the same sums as ea + eb + ed (fused or not)
            terms[c] = max(ea, eb, ed) if mu[c] == ORTHANT else \
                ea + friction_weight * eb + friction_weight * ed
        for c in prange(row_start.shape[0] - 1):
            worst = max(worst, terms[c])
    elif ROWS == FACET_ROWS:      # facet rows, per row as the CSC path's polyhedral measure
        for i in prange(y.shape[0]):
            a = y[i] * scale[i]
            d = a - max(a - omega * g_scaled[i] * inverse[i], 0.0)
            worst = max(worst, d * d)
    else:
        for c in prange(row_start.shape[0] - 1):
            r0 = row_start[c]
            worst = max(worst, _residual_term(y, g_scaled, r0, row_start[c + 1] - r0, mu[c],
                                              scale, inverse, omega, friction_weight))
    return np.sqrt(worst) / omega


@njit(cache=True, error_model="numpy")
def cone_scaling(w, w_start, row_start, mu, scale, mu_scaled):
    """Per contact D_c = diag(d_n, d_t, d_t): d_n = 1 / sqrt(W_nn), d_t = 1 / sqrt of the mean
    tangential diagonal of W_c = B_c B_c^T (one d_t for both tangents, so the cone stays
    circular). gamma_c = D_c y_c maps the Coulomb cone of mu onto the one of
    mu' = mu d_n / d_t (mu_scaled), and the scaled blocks D_c B_c have unit diagonal."""
    for c in range(row_start.shape[0] - 1):
        r0 = row_start[c]
        nr = row_start[c + 1] - r0
        w0 = w_start[c]
        dn = 1.0 / np.sqrt(w[w0]) if w[w0] > 0.0 else 1.0
        scale[r0] = dn
        mu_scaled[c] = mu[c]
        if nr > 1:
            wt = 0.0
            for i in range(1, nr):
                wt += w[w0 + i * nr + i]
            wt /= nr - 1
            dt = 1.0 / np.sqrt(wt) if wt > 0.0 else 1.0
            for i in range(1, nr):
                scale[r0 + i] = dt
            mu_scaled[c] = mu[c] * dn / dt


@njit(cache=True, inline="always", error_model="numpy")
def _sphere_row_norm(form, p, i):
    """|row i|^2 of the sphere-form block at form[p:]: |F_i|^2 (1 + beta^2) + (alpha_a^2 +
    alpha_b^2) |n x F_i|^2 (its linear parts F_i and beta F_i, its angular ones alpha n x F_i)."""
    f0 = form[p + 3 * i]
    f1 = form[p + 3 * i + 1]
    f2 = form[p + 3 * i + 2]
    n0 = form[p + 9]
    n1 = form[p + 10]
    n2 = form[p + 11]
    beta = form[p + 12]
    cross = (n1 * f2 - n2 * f1) ** 2 + (n2 * f0 - n0 * f2) ** 2 + (n0 * f1 - n1 * f0) ** 2
    return ((f0 * f0 + f1 * f1 + f2 * f2) * (1.0 + beta * beta)
            + (form[p + 13] ** 2 + form[p + 14] ** 2) * cross)


@njit(cache=True, error_model="numpy")
def sphere_operands(form, pair, row_start, mu, q, lower, precondition, scaled, scale, inverse,
                    lower_scaled, mu_scaled):
    """The operands of the sphere form made by the assembler (ContactQP.spheres,
    qp/_kernels.sphere_form), without the blocks: W_c = B_c B_c^T of a sphere contact is
    diag(a, b, b) with W_ii = _sphere_row_norm, so cone_scaling's D_c follows in closed form
    (precondition; else D = 1), and `scaled` is the form with F's rows times D_c (scale_rows'
    D B_c); lower_scaled, inverse and mu_scaled as there. Returns (max_i W_ii,
    max_c |(A (-q))_c|_inf): the natural map's 1 / omega and the free motion's part of v_ref
    (dual_solver.residual_scale_omega, reference_velocity), which the CSC gives otherwise."""
    largest = 0.0
    free = 0.0
    for c in range(pair.shape[0]):
        p = 15 * c
        w_n = _sphere_row_norm(form, p, 0)
        w_t1 = _sphere_row_norm(form, p, 1)
        w_t2 = _sphere_row_norm(form, p, 2)
        largest = max(largest, w_n, w_t1, w_t2)
        # |A (-q)| = |A q| exactly (a negation rounds nothing): no negated copy of q
        a = pair[c, 0]
        y0, y1, y2 = _sphere_times3(form, c, pair[c, 1], q[a], q[a + 1], q[a + 2], q[a + 3],
                                    q[a + 4], q[a + 5], q)
        free = max(free, abs(y0), abs(y1), abs(y2))
        dn = 1.0
        dt = 1.0
        if precondition:
            dn = 1.0 / np.sqrt(w_n) if w_n > 0.0 else 1.0
            tangent = 0.5 * (w_t1 + w_t2)
            dt = 1.0 / np.sqrt(tangent) if tangent > 0.0 else 1.0
        r0 = row_start[c]
        mu_scaled[c] = mu[c] * dn / dt
        for i in range(3):
            d = dn if i == 0 else dt
            for m in range(3):
                scaled[p + 3 * i + m] = d * form[p + 3 * i + m]
            scale[r0 + i] = d
            inverse[r0 + i] = 1.0 / d
            lower_scaled[r0 + i] = d * lower[r0 + i]
        for k in range(9, 15):
            scaled[p + k] = form[p + k]
    return largest, free


@njit(cache=True, error_model="numpy")
def scale_rows(block, block_start, row_start, scale, lower, lower_scaled, inverse):
    """B_c <- D_c B_c in place (each block row by its scale), lower_scaled = D l and
    inverse = 1 / D."""
    for c in range(row_start.shape[0] - 1):
        r0 = row_start[c]
        nr = row_start[c + 1] - r0
        for p in range(block_start[c], block_start[c + 1], nr):     # column-major: a column
            for i in range(nr):                                       # holds the nr rows
                block[p + i] *= scale[r0 + i]
        for i in range(r0, r0 + nr):
            lower_scaled[i] = scale[i] * lower[i]
            inverse[i] = 1.0 / scale[i]


# ---- APGD -------------------------------------------------------------------------------
@njit(cache=True, inline="always", error_model="numpy")
def _step_term(y, g_y, step, r0, nr, mu, candidate):
    a, b, d = _get(y, r0, nr)
    ga, gb, gd = _get(g_y, r0, nr)
    pa, pb, pd = _project(a - step * ga, b - step * gb, d - step * gd, nr, mu)
    _set(candidate, r0, nr, pa, pb, pd)
    return (pa - a) ** 2 + (pb - b) ** 2 + (pd - d) ** 2


@_pass
def _step(rows, y, g_y, step, row_start, mu, candidate):
    """candidate = P_K(y - step g_y); returns |candidate - y|^2 (rows = 3: as _residual)."""
    quadratic = 0.0
    if ROWS == 3 or ROWS == 2:
        # _step_term's lines written out: through the inlined function the compiler kept
        # this loop scalar; in the loop body it vectorizes it (with REORDER_SUMS)
        for c in prange(row_start.shape[0] - 1):
            r0 = ROWS * c
            a, b, d = _get(y, r0, ROWS)
            ga, gb, gd = _get(g_y, r0, ROWS)
            pa, pb, pd = _project(a - step * ga, b - step * gb, d - step * gd, ROWS, mu[c])
            _set(candidate, r0, ROWS, pa, pb, pd)
            quadratic += (pa - a) ** 2 + (pb - b) ** 2 + (pd - d) ** 2
    elif ROWS == FACET_ROWS:      # facet rows (eq. 16), each kept >= 0
        for i in prange(y.shape[0]):
            p = max(y[i] - step * g_y[i], 0.0)
            candidate[i] = p
            quadratic += (p - y[i]) ** 2
    else:
        for c in prange(row_start.shape[0] - 1):
            r0 = row_start[c]
            quadratic += _step_term(y, g_y, step, r0, row_start[c + 1] - r0, mu[c], candidate)
    return quadratic


@njit(cache=True, inline="always", error_model="numpy")
def _residual_due(iteration, max_iterations, last, tolerance):
    """Whether apgd, preconditioned, measures its stopping residual after `iteration`
    (counted from 1), `last` being the one it measured last: after each of the first 8, then
    every 4th, the last, and every one once a measured residual came within 2x of the
    tolerance. On the preconditioned blocks of the 3D bed the measure is a pass as costly as
    the projected step (a fifth of an iteration), so a long solve saves most of it, for at
    most 3 iterations past the first one that meets the tolerance; near the tolerance, where
    APGD's residual goes up and down, no iterate is skipped. (The unscaled polyhedral
    iteration checks every iteration: docs/solvers.md, "Stopping measure".)"""
    return (iteration <= 8 or iteration % 4 == 0 or iteration == max_iterations
            or last <= 2.0 * tolerance)


@_pass
def apgd(rows, block, cols, block_start, col_start, row_start, pair, body, q, lower, mu,
         mu_original, scale, inverse, omega, friction_weight, gamma, lipschitz, tolerance,
         max_iterations, preconditioned, x, x_c, g, g_y, g_c, y, candidate, best, partial):
    """Accelerated projected gradient (_dual_kernels.apgd's iteration: Nesterov steps, the
    curvature test of the quadratic upper model, L relaxed by 0.9 per step, gradient
    restarts) on the block form (cones of mu: mu' when preconditioned), from the warm start
    in gamma (projected on K first). Stops when residual(mu_original, scale, inverse, omega,
    friction_weight) <= tolerance, measured after every iteration or, preconditioned, when
    _residual_due. A failed curvature test doubles L, or, preconditioned, sets it from the
    curvature the step measured (_dual_kernels.grown_lipschitz; the unscaled polyhedral
    iteration keeps the doubling: docs/solvers.md, "The step after a failed test").

    On return gamma holds the best iterate seen (lowest residual) and x, g belong to it.
    Returns (iterations, residual, final Lipschitz estimate, converged). x is not carried
    along (g_y follows from g by linearity): it is set at the end. An accepted step swaps
    the names of the iterate's buffers and the candidate's (gamma and candidate, g and g_c)
    instead of copying one into the other, so the caller's gamma and g get the answer copied
    back at the end where they ended up holding the scratch."""
    n = gamma.shape[0]
    gamma_out = gamma
    g_out = g
    _project_all(rows, gamma, row_start, mu)
    _evaluate(rows, block, cols, block_start, col_start, row_start, pair, body, q, lower,
              gamma, x, g, partial)
    terms = np.empty(row_start.shape[0] - 1)     # _residual's, one per contact
    current = _residual(rows, gamma, g, row_start, mu_original, scale, inverse, omega, terms,
                        friction_weight)
    measured = current
    best_residual = current
    _copy(gamma, best)
    best_is_current = True
    if current <= tolerance:
        return 0, current, lipschitz, True
    L = lipschitz
    theta = 1.0
    _copy(gamma, y)
    _copy(g, g_y)
    iterations = 0
    converged = False
    for it in range(max_iterations):
        iterations = it + 1
        while True:
            quadratic = _step(rows, y, g_y, 1.0 / L, row_start, mu, candidate)
            _evaluate(rows, block, cols, block_start, col_start, row_start, pair, body, q, lower,
                      candidate, x_c, g_c, partial)
            # f is quadratic: the upper model holds iff d.(g_c - g_y) <= L |d|^2, d = c - y
            # (_dual_kernels.apgd); s > 0: the step went uphill along g_y (restart)
            curvature = 0.0
            s = 0.0
            for i in prange(n):
                curvature += (candidate[i] - y[i]) * (g_c[i] - g_y[i])
                s += g_y[i] * (candidate[i] - gamma[i])
            if upper_model_holds(curvature, quadratic, L):
                break
            L = grown_lipschitz(curvature, quadratic, L) if preconditioned else \
                LIPSCHITZ_GROWTH * L
        if not preconditioned or _residual_due(iterations, max_iterations, measured,
                                               tolerance):
            current = _residual(rows, candidate, g_c, row_start, mu_original, scale, inverse,
                                omega, terms, friction_weight)
            measured = current
        else:
            current = np.inf
        if current <= tolerance:
            gamma, candidate = candidate, gamma
            g, g_c = g_c, g
            best_residual = current
            best_is_current = True
            converged = True
            break
        theta_new = 0.5 * (-theta * theta + theta * np.sqrt(theta * theta + 4.0))
        momentum = theta * (1.0 - theta) / (theta * theta + theta_new)
        if s > 0.0:
            theta_new = 1.0
            momentum = 0.0
        improved = current < best_residual
        for i in prange(n):
            ci = candidate[i]
            y[i] = ci + momentum * (ci - gamma[i])
            gi = g_c[i]
            g_y[i] = gi + momentum * (gi - g[i])
            if improved:
                best[i] = ci
        gamma, candidate = candidate, gamma
        g, g_c = g_c, g
        if improved:
            best_residual = current
        best_is_current = improved
        theta = theta_new
        L *= LIPSCHITZ_DECAY
    if best_is_current:
        if iterations > 0:
            _copy(x_c, x)
        if gamma is not gamma_out:
            _copy(gamma, gamma_out)
            _copy(g, g_out)
    else:
        _copy(best, gamma_out)
        _evaluate(rows, block, cols, block_start, col_start, row_start, pair, body, q, lower,
                  gamma_out, x, g_out, partial)
    return iterations, best_residual, L, converged


class Kernels(NamedTuple):
    """The kernels the dual solver calls per solve, in one variant."""
    transpose_times_minus: object
    times_minus: object
    power_lipschitz: object
    apgd: object


@functools.cache
def _variant(form: int, parallel: bool, far: bool) -> Kernels:
    """Every pass compiled for one form, serial or parallel, in a namespace of its own (a copy
    of this module's globals with FORM, ROWS and FAR set), where the passes' calls of each
    other resolve to the variant's own. Each is named <name>_<form>[_far][_parallel], so
    numba's cache (keyed by the qualified name) keeps the variants apart. Serial: prange is a
    plain loop; parallel: numba's parallel=True splits the prange loops over its threads.
    far: the far variant, whose operator passes prefetch each contact's second body
    (PREFETCH_AHEAD); the single-precision form it is given on the exact cone is a type of
    the operands, which numba compiles for. (Inlining the passes into the kernels instead,
    inline="always", made the serial apgd compile in 49 s instead of 3.)"""
    name, rows = _FORMS[form]
    namespace = dict(globals(), FORM=form, ROWS=rows, FAR=far, PARALLEL=parallel)
    suffix = f"_{name}" + ("_far" if far else "") + ("_parallel" if parallel else "")
    for function in _PASSES:
        twin = types.FunctionType(function.__code__, namespace, function.__name__ + suffix,
                                  function.__defaults__, function.__closure__)
        twin.__qualname__ = twin.__name__
        twin.__doc__ = function.__doc__
        # parallel=True only where there is a prange to split (numba warns otherwise)
        namespace[function.__name__] = njit(
            cache=True, error_model="numpy", fastmath=REORDER_SUMS,
            parallel=parallel and "prange" in function.__code__.co_names)(twin)
    return Kernels(*(namespace[name] for name in (
        "_transpose_times_minus", "_times_minus", "power_lipschitz", "apgd")))


def kernels(ops: tuple, threads: int) -> Kernels:
    """The kernels for operands ops = (rows, block, cols, block_start, col_start, row_start,
    pair, body) on `threads` numba threads (one: the serial variant); the far variant for a
    3D body form of at least FAR_MIN_CONTACTS contacts."""
    form = form_of(ops[0], ops[6], ops[7])
    far = form in (BODY3, BODY_FACETS) and past_cache(ops[6])
    return _variant(form, threads > 1, far)
