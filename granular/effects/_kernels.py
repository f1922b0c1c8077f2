"""Numba kernels of the optional effects (issue 7). Each runs only when its effect is on.

Conventions as in qp/_kernels.py: contact c between body a and body b (or wall w = wall[c],
body_b = -1), normal n from b to a, gap Phi; the lower bound of a row u of eq. (16) is
gap_bound(Phi, h, recovery) + u . v_wall (qp/_kernels.py: the overlap's share and cap).
"""
import numpy as np
from numba import njit

from ..qp._kernels import gap_bound, raise_normal_bound


@njit(cache=True)
def pair_values(body_a, body_b, wall, material, wall_material, table, out):
    """out[c] = table of the material pair of contact c (the second material is the wall's
    for a wall contact): the per-contact value of a pair property (e, mu_r, cohesion)."""
    for c in range(body_a.shape[0]):
        b = body_b[c]
        other = material[b] if b >= 0 else wall_material[wall[c]]
        out[c] = table[material[body_a[c]], other]


@njit(cache=True)
def impact_bounds(body_a, body_b, wall, gap, normal, mu, e, radius, v_free, wall_velocity,
                  h, threshold, recovery, friction_window, row_start, exact, lower,
                  approach_out, impacting, raised):
    """The compression stage of a Poisson impact: the contacts that impact this step, and
    their bounds raised so the stage stops their approach (v_n >= 0) wherever they are
    within the step.

    Relative velocity of the contact points from the free velocities, v_rel = v_a + w_a x
    (-R_a n) - (v_b + w_b x R_b n) (v_b = the wall's velocity for a wall contact), approach
    a = -n . v_rel, slip s = v_rel - (n . v_rel) n. A contact with e > 0 impacts when a >
    `threshold` and its rows can act within the step: Phi <= h (a + w mu |s|), w =
    friction_window. Under the relaxed cone (w = 1) that is when a friction row n + mu d_k
    first binds (eq. 16: u_k . v >= -Phi/h with u_k . v down to -a - mu |s|), so the step that
    first slows the contact by friction is the step its impact is recognised; under the
    Coulomb fixed point friction acts only with the normal row (w = 0).
    The normal part of an impacting contact's bound becomes 0: every row of the contact is
    raised by raised[c] = -gap_bound(Phi, h, recovery) (polyhedral rows u_k = n + mu d_k all
    carry the normal once), exact cone (eq. 18): its normal row only. The impulse of the
    stage is then that of an impact at contact, the same at every arrival phase. Where any
    contact impacts, the penetrating ones (-Phi/h > 0) get the normal bound 0 as well
    (raised[c] < 0), so v = 0 is feasible. approach_out[c] = max(a, 0) for every contact with e > 0;
    impacting[c] = 1 marks the impacting ones. Returns their count."""
    dim = normal.shape[1]
    rel = np.zeros(3)
    count = 0
    for c in range(body_a.shape[0]):
        approach_out[c] = 0.0
        impacting[c] = 0
        raised[c] = 0.0
        if e[c] <= 0.0:
            continue
        a = body_a[c]
        b = body_b[c]
        _contact_velocity(a, b, wall[c], normal, c, radius, v_free, wall_velocity, dim, rel)
        approach = 0.0
        for d in range(dim):
            approach -= normal[c, d] * rel[d]
        slip2 = 0.0
        for d in range(dim):
            t = rel[d] + approach * normal[c, d]
            slip2 += t * t
        approach_out[c] = max(approach, 0.0)
        reach = h * (approach + friction_window * mu[c] * np.sqrt(slip2))
        if approach <= threshold or reach < gap[c]:
            continue
        count += 1
        impacting[c] = 1
        delta = -gap_bound(gap[c], h, recovery)
        raised[c] = delta
        raise_normal_bound(lower, row_start, c, exact, delta)
    if count == 0:
        return 0
    # no recovery in the compression: its impulse is the impact's alone (the correction
    # stage restores -Phi/h), and v = 0 satisfies every row of the stage
    for c in range(body_a.shape[0]):
        undo = gap_bound(gap[c], h, recovery)
        if impacting[c] == 0 and undo > 0.0:
            raised[c] = -undo
            raise_normal_bound(lower, row_start, c, exact, -undo)
    return count


@njit(cache=True, inline="always")
def _contact_velocity(a, b, w, normal, c, radius, v, wall_velocity, dim, rel):
    """rel = velocity of the contact point on a minus that on b (or on wall w); v is (N, ndof)
    with the angular velocity after the dim linear entries (2D: one scalar)."""
    if dim == 2:
        # w x r with r = -R_a n on a, +R_b n on b: w (-r_y, r_x)
        rel[0] = v[a, 0] + v[a, 2] * radius[a] * normal[c, 1]
        rel[1] = v[a, 1] - v[a, 2] * radius[a] * normal[c, 0]
        rel[2] = 0.0
        if b >= 0:
            rel[0] -= v[b, 0] - v[b, 2] * radius[b] * normal[c, 1]
            rel[1] -= v[b, 1] + v[b, 2] * radius[b] * normal[c, 0]
        else:
            rel[0] -= wall_velocity[w, 0]
            rel[1] -= wall_velocity[w, 1]
        return
    nx, ny, nz = normal[c, 0], normal[c, 1], normal[c, 2]
    ra = radius[a]
    # w x (-R n) = -R (w x n)
    rel[0] = v[a, 0] - ra * (v[a, 4] * nz - v[a, 5] * ny)
    rel[1] = v[a, 1] - ra * (v[a, 5] * nx - v[a, 3] * nz)
    rel[2] = v[a, 2] - ra * (v[a, 3] * ny - v[a, 4] * nx)
    if b >= 0:
        rb = radius[b]
        rel[0] -= v[b, 0] + rb * (v[b, 4] * nz - v[b, 5] * ny)
        rel[1] -= v[b, 1] + rb * (v[b, 5] * nx - v[b, 3] * nz)
        rel[2] -= v[b, 2] + rb * (v[b, 3] * ny - v[b, 4] * nx)
    else:
        for d in range(3):
            rel[d] -= wall_velocity[w, d]


@njit(cache=True)
def impact_clusters(body_a, body_b, row_start, impacting, impulse, exact, n_bodies, root,
                    expanding):
    """expanding[c] = 1 for the contacts of the impact clusters: the bodies joined by
    contacts whose compression impulse is positive, wherever such a cluster holds an
    impacting contact (union-find over the bodies; a wall joins nothing). The whole
    cluster's impulse is what stopped the impact -- a falling column stops on the floor
    through every contact of the column -- so the whole of it is repeated in the expansion:
    expanding only the impacting contacts would push the column's first body back with the
    column's impulse, and the kinetic energy would grow. Clusters without an impact (a bed at
    rest) get no expansion, so they stay at rest."""
    for i in range(n_bodies):
        root[i] = i
    contacts = row_start.shape[0] - 1
    for c in range(contacts):
        b = body_b[c]
        if b < 0 or _normal_part(impulse, row_start, c, exact) <= 0.0:
            continue
        ra = _find(root, body_a[c])
        rb = _find(root, b)
        if ra != rb:
            root[max(ra, rb)] = min(ra, rb)
    hit = np.zeros(n_bodies, np.bool_)
    for c in range(contacts):
        if impacting[c]:
            hit[_find(root, body_a[c])] = True
    for c in range(contacts):
        expanding[c] = 1 if impacting[c] or (
            _normal_part(impulse, row_start, c, exact) > 0.0
            and hit[_find(root, body_a[c])]) else 0


@njit(cache=True, inline="always")
def _find(root, i):
    while root[i] != i:
        root[i] = root[root[i]]
        i = root[i]
    return i


@njit(cache=True, inline="always")
def _normal_part(values, row_start, c, exact):
    """The normal part of contact c's rows: the first row (exact cone), the mean of the
    rows (polyhedral, each carrying the normal once)."""
    first = row_start[c]
    if exact:
        return values[first]
    total = 0.0
    for r in range(first, row_start[c + 1]):
        total += values[r]
    return total / (row_start[c + 1] - first)


@njit(cache=True)
def expansion_coefficients(row_start, e, expanding, approach, raised, after, exact, out):
    """out[c] = the share of contact c's compression impulse that its expansion repeats:
    e_c a_c / (a_c + lift_c) for a contact of an impact cluster (a_c its free approach, the
    share is e_c where a_c = 0), 0 for the others.
    lift_c = the normal part of g = A x - l after the compression, measured from the raised
    bound (`after` holds g from the plain bounds, so lift = g_n - raised): zero for a contact
    the compression stopped, mu |s| for one sliding under the relaxed cone (sec. 5.1), whose
    compression impulse also carries that lift. The expansion then repeats e times the
    impulse that stopped the approach, and the lift enters the rebound once, e a + mu |s|
    (Newton's form with the relaxed cone), not (1 + e) times."""
    for c in range(row_start.shape[0] - 1):
        out[c] = 0.0
        if expanding[c] == 0:
            continue
        lift = _normal_part(after, row_start, c, exact) - raised[c]
        out[c] = e[c] if lift <= 0.0 else e[c] * approach[c] / (approach[c] + lift)


@njit(cache=True)
def expansion_multipliers(row_start, e, impulse, after, full, exact, out):
    """The expansion stage of a Poisson impact (Anitescu & Potra 1997): contact c with
    e[c] > 0 (expansion_coefficients) gets e_c times its compression impulse, out = e_c
    (gamma_n + alpha_c gamma_t), in the multipliers of its rows (zero for the others).

    Normal and tangential parts of a contact's multipliers: exact cone (eq. 18), the rows
    [n; t1; t2] themselves; polyhedral (eq. 16), every row u_k = n + mu d_k carries the
    normal once and sum_k d_k = 0, so the mean over the rows is the normal part and the
    deviations from it the friction part (with rolling rows alike). The same split of the
    row values g = A x - l gives the contact's slip coordinates.

    alpha_c in [0, 1]: how much of the compression's friction acts again in the expansion.
    `after` holds g after the compression, `full` g after an expansion with alpha = 1. A
    contact still sliding the same way after that expansion keeps alpha = 1 (friction at its
    Coulomb limit throughout, mu (1 + e) gamma_n in all); one that the full expansion would
    make slide backwards gets the alpha that stops the slip (the least-squares root of the
    slip, linear in alpha): static friction, the contact sticks; one that stuck at the end
    of the compression gets alpha = 0. out stays in the cone (|alpha gamma_t| <= mu gamma_n,
    polyhedral rows >= 0). Returns the count of contacts with an expansion impulse."""
    count = 0
    for c in range(row_start.shape[0] - 1):
        first = row_start[c]
        last = row_start[c + 1]
        for r in range(first, last):
            out[r] = 0.0
        if e[c] <= 0.0:
            continue
        rows = last - first
        if exact:
            normal_gamma = impulse[first]
            normal_after = after[first]
            normal_full = full[first]
            tangent_start = first + 1
        else:
            normal_gamma = 0.0
            normal_after = 0.0
            normal_full = 0.0
            for r in range(first, last):
                normal_gamma += impulse[r]
                normal_after += after[r]
                normal_full += full[r]
            normal_gamma /= rows
            normal_after /= rows
            normal_full /= rows
            tangent_start = first
        if normal_gamma <= 0.0:
            continue
        count += 1
        # alpha = s1 . (s1 - s2) / |s1 - s2|^2, clamped to [0, 1]
        along = 0.0
        change = 0.0
        for r in range(tangent_start, last):
            s1 = after[r] - (0.0 if exact else normal_after)
            s2 = full[r] - (0.0 if exact else normal_full)
            along += s1 * (s1 - s2)
            change += (s1 - s2) * (s1 - s2)
        alpha = 1.0
        if change > 0.0:
            alpha = min(1.0, max(0.0, along / change))
        if exact:
            out[first] = e[c] * normal_gamma
            for r in range(first + 1, last):
                out[r] = e[c] * alpha * impulse[r]
        else:
            for r in range(first, last):
                out[r] = e[c] * (normal_gamma + alpha * (impulse[r] - normal_gamma))
    return count


@njit(cache=True)
def normal_violation(g, row_start, exact):
    """The largest penetration speed of the contacts' normal parts, max_c max(0, -g_n)
    (g = A x - l; the normal part is the first row of an exact-cone contact, the mean of a
    polyhedral one's rows)."""
    worst = 0.0
    for c in range(row_start.shape[0] - 1):
        first = row_start[c]
        last = row_start[c + 1]
        if exact:
            value = g[first]
        else:
            value = 0.0
            for r in range(first, last):
                value += g[r]
            value /= last - first
        worst = max(worst, -value)
    return worst


@njit(cache=True)
def coulomb_shift(g, row_start, mu, exact, shift):
    """De Saxce's shift of the normal bound for the Coulomb fixed point: shift[c] = the
    contact's friction support mu h(s) of its slip s in the iterate (g = A x - l with the
    unshifted bounds). Exact cone: mu_c |g_t| (g_t the tangential rows). Polyhedral rows
    g_k = g_n + mu d_k . s (+ mu_r rho_j . w for rolling): mean_k g_k - min_k g_k, the
    polygon's support max_k(-mu d_k . s), so the most opposed facet row is exactly the
    normal one: with the bound lowered by the shift, the rows say g_n >= 0 and complementarity
    makes the friction impulse oppose the slip at its limit (the sliding branch of Coulomb's
    law) instead of lifting the contact by mu |s| (sec. 5.1). Frictionless contacts: 0."""
    for c in range(row_start.shape[0] - 1):
        first = row_start[c]
        last = row_start[c + 1]
        if last - first == 1:
            shift[c] = 0.0
            continue
        if exact:
            slip2 = 0.0
            for r in range(first + 1, last):
                slip2 += g[r] * g[r]
            shift[c] = mu[c] * np.sqrt(slip2)
        else:
            mean = 0.0
            low = np.inf
            for r in range(first, last):
                mean += g[r]
                low = min(low, g[r])
            shift[c] = mean / (last - first) - low


@njit(cache=True)
def shift_bounds(base, row_start, shift, exact, out):
    """out = base with each contact's normal part lowered by shift[c] (exact cone: the normal
    row; polyhedral: every row of the contact, each carrying the normal once)."""
    for c in range(row_start.shape[0] - 1):
        first = row_start[c]
        last = first + 1 if exact else row_start[c + 1]
        for r in range(first, row_start[c + 1]):
            out[r] = base[r] - (shift[c] if r < last else 0.0)


@njit(cache=True)
def cohesion_forces(body_a, body_b, gap, normal, radius, cohesion, cohesion_range, force, ndof):
    """Adhesion: a contact with cohesion F_c > 0 and gap Phi <= range * min(R_a, R_b) pulls
    its bodies together with F_c along -n on a and +n on b (a constant body force over the
    step). The contact's normal impulse of eq. (14) then carries h F_c more, so the total
    normal impulse may be as low as -h F_c: the pair holds until it is pulled apart by more
    than F_c, and the friction limit is mu (gamma_n + h F_c) (Chrono's NSC cohesion).
    Returns the number of cohesive contacts. force is the generalized force (N * ndof)."""
    dim = normal.shape[1]
    active = 0
    for c in range(body_a.shape[0]):
        fc = cohesion[c]
        if fc <= 0.0:
            continue
        a = body_a[c]
        b = body_b[c]
        reach = radius[a] if b < 0 else min(radius[a], radius[b])
        if gap[c] > cohesion_range * reach:
            continue
        active += 1
        for d in range(dim):
            force[a * ndof + d] -= fc * normal[c, d]
            if b >= 0:
                force[b * ndof + d] += fc * normal[c, d]
    return active


@njit(cache=True)
def cylinder_contacts(position, radius, eps, center, axis, cyl_radius, omega, body_a, gap,
                      normal, cylinder, wall_velocity, wall_angular):
    """Contacts of bodies with cylindrical walls whose inside is the domain (2D: circles).

    With d = (x_a - c) less its axial part and rho = |d|: Phi = R - rho - r_a, n = -d / rho
    (towards the axis, into the domain). The wall point at the contact, p = c + R d / rho,
    moves at omega axis x (p - c) (2D: omega (-d_y, d_x) R / rho): a velocity per contact, so
    each contact gets its own row of wall_velocity. wall_angular holds the wall's angular
    velocity per contact (for rolling rows). cylinder[c] = z. Returns the count
    (> capacity: grow and call again)."""
    n, dim = position.shape
    z_count = cyl_radius.shape[0]
    capacity = body_a.shape[0]
    count = 0
    dvec = np.zeros(3)
    for a in range(n):
        for z in range(z_count):
            for k in range(3):
                dvec[k] = 0.0
            for k in range(dim):
                dvec[k] = position[a, k] - center[z, k]
            if dim == 3:
                along = dvec[0] * axis[z, 0] + dvec[1] * axis[z, 1] + dvec[2] * axis[z, 2]
                for k in range(3):
                    dvec[k] -= along * axis[z, k]
            rho = np.sqrt(dvec[0] ** 2 + dvec[1] ** 2 + dvec[2] ** 2)
            phi = cyl_radius[z] - rho - radius[a]
            if phi > eps or rho == 0.0:
                continue
            if count < capacity:
                body_a[count] = a
                gap[count] = phi
                cylinder[count] = z
                scale = cyl_radius[z] / rho
                for k in range(dim):
                    normal[count, k] = -dvec[k] / rho
                if dim == 2:
                    wall_velocity[count, 0] = -omega[z] * dvec[1] * scale
                    wall_velocity[count, 1] = omega[z] * dvec[0] * scale
                    wall_angular[count, 0] = omega[z]
                else:
                    ax, ay, az = axis[z, 0], axis[z, 1], axis[z, 2]
                    wall_velocity[count, 0] = omega[z] * (ay * dvec[2] - az * dvec[1]) * scale
                    wall_velocity[count, 1] = omega[z] * (az * dvec[0] - ax * dvec[2]) * scale
                    wall_velocity[count, 2] = omega[z] * (ax * dvec[1] - ay * dvec[0]) * scale
                    for k in range(3):
                        wall_angular[count, k] = omega[z] * axis[z, k]
            count += 1
    return count
