"""Geometry kernels for disk/sphere contacts with each other and with planes.

Gap Phi (eq. 1) is the signed distance: |x_a - x_b| - r_a - r_b between bodies and
(x_a - p) . n_w - r_a for a plane. The normal points from the second body (or wall) to the
first, as in sec. 2.3 of the paper.
"""
import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _separation(position, xa, ya, za, b, three):
    """(e, |x_a - x_b|): the unit vector from body b to body a at (xa, ya, za), vertical
    where the centres coincide (any direction separates them: the vertical one makes the
    pair part upwards rather than producing NaN)."""
    ex = xa - position[b, 0]
    ey = ya - position[b, 1]
    ez = za - position[b, 2] if three else 0.0
    dist = np.sqrt(ex * ex + ey * ey + ez * ez)
    if dist > 0.0:
        ex /= dist
        ey /= dist
        ez /= dist
    else:
        ex, ey, ez = (0.0, 0.0, 1.0) if three else (0.0, 1.0, 0.0)
    return ex, ey, ez, dist


@njit(cache=True)
def build_contacts(position, velocity, velocity_after, radius, material, friction, eps,
                   pair_start, pair_j, wall_point, wall_normal, wall_material, wall_velocity,
                   wall_margin, approach_h, gravity_reach, body_a, body_b, wall, key, gap,
                   normal, mu):
    """Fill contact arrays in key order; body_b = -1 for wall contacts, wall = -1 for pairs.

    key = a * (N + W) + b, with b = N + w for wall w, so keys sort by (a, b) and identify a
    contact across steps. Returns the count (> capacity means: grow and call again).

    Activation (eq. 15): with approach_h = 0 a candidate pair is active when Phi <= eps and a
    wall when Phi <= eps + wall_margin[w] (the wall's travel this step). With approach_h = h
    (adaptive eps) a contact is active when Phi - h max(0, closing speed) <= eps (plus
    gravity_reach = h^2 |g| for walls): the distance it can close within the step, measured
    on the relative normal velocity, so bodies moving together (a shaken bed) keep eps.
    The closing speed is the larger of the two that `velocity` and `velocity_after` give (the
    same array: the step's starting velocity; the step's solved one: a contact that either
    closes, integrate/stepper.py's recheck).
    """
    n, dim = position.shape
    three = dim == 3
    n_walls = wall_point.shape[0]
    stride = n + n_walls
    capacity = body_a.shape[0]
    count = 0
    for a in range(n):
        # the pair's terms in locals: a store to the outputs could alias the inputs as far as
        # the compiler knows, and made it load them again for every candidate (with a scratch
        # direction array a call took 0.41 instead of 0.35 ms on the 3D Brazil nut)
        xa, ya = position[a, 0], position[a, 1]
        za = position[a, 2] if three else 0.0
        for s in range(pair_start[a], pair_start[a + 1]):
            b = pair_j[s]
            ex, ey, ez, dist = _separation(position, xa, ya, za, b, three)
            phi = dist - radius[a] - radius[b]
            closing = -((velocity[a, 0] - velocity[b, 0]) * ex
                        + (velocity[a, 1] - velocity[b, 1]) * ey)
            closing_after = -((velocity_after[a, 0] - velocity_after[b, 0]) * ex
                              + (velocity_after[a, 1] - velocity_after[b, 1]) * ey)
            if three:
                closing -= (velocity[a, 2] - velocity[b, 2]) * ez
                closing_after -= (velocity_after[a, 2] - velocity_after[b, 2]) * ez
            closing = max(closing, closing_after)
            if phi - approach_h * max(closing, 0.0) > eps:
                continue
            if count < capacity:
                normal[count, 0] = ex
                normal[count, 1] = ey
                if three:
                    normal[count, 2] = ez
                body_a[count] = a
                body_b[count] = b
                wall[count] = -1
                key[count] = a * stride + b
                gap[count] = phi
                mu[count] = friction[material[a], material[b]]
            count += 1
        for w in range(n_walls):
            phi = -radius[a]
            closing = 0.0
            closing_after = 0.0
            for d in range(dim):
                phi += (position[a, d] - wall_point[w, d]) * wall_normal[w, d]
                closing -= (velocity[a, d] - wall_velocity[w, d]) * wall_normal[w, d]
                closing_after -= (velocity_after[a, d] - wall_velocity[w, d]) * wall_normal[w, d]
            closing = max(closing, closing_after)
            if approach_h > 0.0:
                reach = eps + approach_h * max(closing, 0.0) + gravity_reach
            else:
                reach = eps + wall_margin[w]
            if phi <= reach:
                if count < capacity:
                    for d in range(dim):
                        normal[count, d] = wall_normal[w, d]
                    body_a[count] = a
                    body_b[count] = -1
                    wall[count] = w
                    key[count] = a * stride + n + w
                    gap[count] = phi
                    mu[count] = friction[material[a], wall_material[w]]
                count += 1
    return count


@njit(cache=True)
def match_keys(previous_keys, keys, previous_index):
    """previous_index[c] = position of keys[c] in previous_keys, or -1 (both sorted)."""
    p = 0
    n_prev = previous_keys.shape[0]
    same = n_prev == keys.shape[0]
    for c in range(keys.shape[0]):
        k = keys[c]
        while p < n_prev and previous_keys[p] < k:
            p += 1
        if p < n_prev and previous_keys[p] == k:
            previous_index[c] = p
            if p != c:
                same = False
        else:
            previous_index[c] = -1
            same = False
    return same


@njit(cache=True)
def left_out_overlap(position, velocity, radius, pair_start, pair_j, wall_point, wall_normal,
                     wall_velocity, keys, h, limit):
    """Whether a candidate pair or body-plane contact whose key is not in `keys` (sorted)
    ends the step with Phi - h c < limit, c its closing speed by `velocity` (the step's
    solved one): the recheck's question (integrate/stepper.py) without building the
    contacts. Gap, normal and closing speed as build_contacts makes them; the candidates
    come in key order, so one walk through `keys` finds the left-out ones."""
    n, dim = position.shape
    three = dim == 3
    n_walls = wall_point.shape[0]
    stride = n + n_walls
    n_keys = keys.shape[0]
    p = 0
    for a in range(n):
        xa, ya = position[a, 0], position[a, 1]
        za = position[a, 2] if three else 0.0
        for s in range(pair_start[a], pair_start[a + 1]):
            b = pair_j[s]
            k = a * stride + b
            while p < n_keys and keys[p] < k:
                p += 1
            if p < n_keys and keys[p] == k:
                continue
            ex, ey, ez, dist = _separation(position, xa, ya, za, b, three)
            closing = -((velocity[a, 0] - velocity[b, 0]) * ex
                        + (velocity[a, 1] - velocity[b, 1]) * ey)
            if three:
                closing -= (velocity[a, 2] - velocity[b, 2]) * ez
            if dist - radius[a] - radius[b] - h * closing < limit:
                return True
        for w in range(n_walls):
            k = a * stride + n + w
            while p < n_keys and keys[p] < k:
                p += 1
            if p < n_keys and keys[p] == k:
                continue
            phi = -radius[a]
            closing = 0.0
            for d in range(dim):
                phi += (position[a, d] - wall_point[w, d]) * wall_normal[w, d]
                closing -= (velocity[a, d] - wall_velocity[w, d]) * wall_normal[w, d]
            if phi - h * closing < limit:
                return True
    return False
