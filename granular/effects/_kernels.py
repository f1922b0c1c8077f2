"""Numba kernels of the optional effects (issue 7). Each runs only when its effect is on.

Conventions as in qp/_kernels.py: contact c between body a and body b (or wall w = wall[c],
body_b = -1), normal n from b to a, gap Phi; the lower bound of a row u of eq. (16) is
-Phi/h + u . v_wall, capped on the recovery side by max_recovery.
"""
import numpy as np
from numba import njit


@njit(cache=True)
def pair_values(body_a, body_b, wall, material, wall_material, table, out):
    """out[c] = table of the material pair of contact c (the second material is the wall's
    for a wall contact): the per-contact value of a pair property (e, mu_r, cohesion)."""
    for c in range(body_a.shape[0]):
        b = body_b[c]
        other = material[b] if b >= 0 else wall_material[wall[c]]
        out[c] = table[material[body_a[c]], other]


@njit(cache=True)
def restitution_bounds(body_a, body_b, wall, gap, normal, e, v_free, wall_velocity, h,
                       threshold, max_recovery, row_start, exact, lower):
    """Newton restitution in the bounds of eq. (16) / eq. (18).

    Approach speed a = -n . (v_a - v_b) of the free velocities (v_b = the wall's velocity for a
    wall contact; the rotational parts of the contact velocities have no normal component for
    disks and spheres). A contact with e > 0 that approaches faster than `threshold` and
    closes its gap within the step (a h >= Phi) must leave at least at e a: the normal part of
    its bound becomes max(min(-Phi/h, max_recovery), e a), i.e. every row of the contact is
    raised by the same delta = max(0, e a - min(-Phi/h, max_recovery)). Polyhedral rows
    u_k = n + mu d_k (eq. 16) all get delta, so n.v_rel + mu d_k.v_rel >= e a (+ u_k . v_wall):
    a contact that slides during the impact leaves at e a + mu |v_t| (the relaxation of
    sec. 5.1 in velocity form). Exact cone (eq. 18): only the normal row [n] gets delta.
    Returns the number of contacts that bounce this step. v_free is (N, ndof)."""
    dim = normal.shape[1]
    bounced = 0
    for c in range(body_a.shape[0]):
        if e[c] <= 0.0:
            continue
        a = body_a[c]
        b = body_b[c]
        approach = 0.0
        for d in range(dim):
            other = v_free[b, d] if b >= 0 else wall_velocity[wall[c], d]
            approach -= normal[c, d] * (v_free[a, d] - other)
        if approach <= threshold or approach * h < gap[c]:
            continue
        delta = e[c] * approach - min(-gap[c] / h, max_recovery)
        if delta <= 0.0:
            continue
        bounced += 1
        last = row_start[c] + 1 if exact else row_start[c + 1]
        for r in range(row_start[c], last):
            lower[r] += delta
    return bounced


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
