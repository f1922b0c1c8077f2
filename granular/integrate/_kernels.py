"""Position update q_{l+1} = q_l + h v_{l+1} (eq. 14), rotations integrated exactly."""
import numpy as np
from numba import njit


@njit(cache=True)
def advance(position, orientation, velocity, angular_velocity, h):
    n, dim = position.shape
    for i in range(n):
        for d in range(dim):
            position[i, d] += h * velocity[i, d]
    if dim == 2:
        for i in range(n):
            orientation[i, 0] += h * angular_velocity[i, 0]
        return
    for i in range(n):
        # constant world-frame w over the step: q <- exp(h w / 2) * q
        wx, wy, wz = angular_velocity[i, 0], angular_velocity[i, 1], angular_velocity[i, 2]
        rate = np.sqrt(wx * wx + wy * wy + wz * wz)
        if rate == 0.0:
            continue
        half = 0.5 * h * rate
        s = np.sin(half) / rate
        dw, dx, dy, dz = np.cos(half), s * wx, s * wy, s * wz
        qw, qx, qy, qz = orientation[i, 0], orientation[i, 1], orientation[i, 2], orientation[i, 3]
        nw = dw * qw - dx * qx - dy * qy - dz * qz
        nx = dw * qx + dx * qw + dy * qz - dz * qy
        ny = dw * qy - dx * qz + dy * qw + dz * qx
        nz = dw * qz + dx * qy - dy * qx + dz * qw
        norm = np.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        orientation[i, 0] = nw / norm
        orientation[i, 1] = nx / norm
        orientation[i, 2] = ny / norm
        orientation[i, 3] = nz / norm


@njit(cache=True, inline="always")
def _mean_row(rows):
    """The mean of the rows (zeros for none)."""
    n, dim = rows.shape
    mean = np.zeros(dim)
    for i in range(n):
        for d in range(dim):
            mean[d] += rows[i, d]
    for d in range(dim):
        mean[d] /= max(n, 1)
    return mean


@njit(cache=True)
def _spread_into(velocity, h, gravity_travel, margin, keep_larger):
    """margin[i] = h |v_i - mean v| + gravity_travel (or the larger of that and margin[i]);
    returns max_i |v_i|."""
    n, dim = velocity.shape
    mean = _mean_row(velocity)
    fastest = 0.0
    for i in range(n):
        about = 0.0
        own = 0.0
        for d in range(dim):
            v = velocity[i, d]
            about += (v - mean[d]) ** 2
            own += v * v
        m = h * np.sqrt(about) + gravity_travel
        if not keep_larger or m > margin[i]:
            margin[i] = m
        fastest = max(fastest, own)
    return np.sqrt(fastest)


@njit(cache=True)
def travel(velocity, velocity_after, h, gravity, margin):
    """The neighbor search's per-body margins and the step's fastest body (Simulation._travel):
    margin[i] = h (|v_i - mean v| + h |g|), of the larger of the two velocities' spreads
    where velocity_after has rows (the recheck); returns max |v_i| over both velocities."""
    fastest = _spread_into(velocity, h, h * h * gravity, margin, False)
    if velocity_after.shape[0]:
        fastest = max(fastest, _spread_into(velocity_after, h, h * h * gravity, margin, True))
    return fastest


@njit(cache=True)
def within_margins(velocity, h, margin, allowance):
    """Whether h |v_i - mean v| <= margin[i] + allowance for every body i."""
    n, dim = velocity.shape
    mean = _mean_row(velocity)
    for i in range(n):
        about = 0.0
        for d in range(dim):
            about += (velocity[i, d] - mean[d]) ** 2
        if h * np.sqrt(about) > margin[i] + allowance:
            return False
    return True


@njit(cache=True)
def largest_spread(after, before):
    """max_i |c_i - mean c| of the change c = after - before (rows of bodies)."""
    n, dim = after.shape
    mean = np.zeros(dim)
    for i in range(n):
        for d in range(dim):
            mean[d] += after[i, d] - before[i, d]
    for d in range(dim):
        mean[d] /= max(n, 1)
    largest = 0.0
    for i in range(n):
        s = 0.0
        for d in range(dim):
            s += (after[i, d] - before[i, d] - mean[d]) ** 2
        largest = max(largest, s)
    return np.sqrt(largest)


@njit(cache=True)
def fastest_rim(velocity, dim, radius):
    """(speed, body) of the body whose largest translational component or rim speed
    (|w| component x radius) is largest; velocity is (bodies, dof), the translation first.
    (Finite velocities: the failure policy stops a non-finite one before this is asked.)"""
    best = -1.0
    body = -1
    for i in range(velocity.shape[0]):
        s = 0.0
        for d in range(velocity.shape[1]):
            s = max(s, abs(velocity[i, d]) * (1.0 if d < dim else radius[i]))
        if s > best:
            best = s
            body = i
    return best, body


@njit(cache=True)
def first_non_finite_row(values):
    """The first row of a 2D array holding a NaN or inf, or -1."""
    for i in range(values.shape[0]):
        for d in range(values.shape[1]):
            if not np.isfinite(values[i, d]):
                return i
    return -1
