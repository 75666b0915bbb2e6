"""The CW Kalman filter of one trial: covariance prediction, burns and position fixes
(`proxops.gnc.cw_kalman.CWKalman` states the model).

A trial's state is its position ``x`` (3,), the rest ``v`` (3,): the velocity, or (6,): the
velocity and a constant acceleration bias, and the covariance ``p`` (m, m) of ``[x, v]`` (m = 6 or
9), updated in place; ``w`` is a (3, m) scratch row block the caller owns (nothing here
allocates). Sums over the state's entries run in a fixed order, so a trial's bits do not
depend on the route or the batch it is in.

`cov_predict`, `cov_add` and `bias_drift` have no branch: given ``p`` and ``fp`` as (m, m, n)
stacks of whole columns (and ``x``, ``v`` as (3, n), (6, n)) they predict n trials at once, with
the same bits.
"""

KERNELS = ("cov_predict", "cov_add", "bias_drift", "burn_variance", "cov_burn", "fuse", "scalar_update",
           "joseph_update", "first_fix", "fuse_directions", "direction_update")
"""The functions compiled code may call (`proxops.models.register`)."""
OUTLINED = ("cov_predict", "cov_add", "bias_drift", "fuse", "scalar_update", "joseph_update", "first_fix",
            "fuse_directions", "direction_update")
"""Compiled as functions of their own, not inlined (`proxops.models.register`)."""


def cov_predict(phi, p, fp):
    """``p <- (Phi p Phi^T + (Phi p Phi^T)^T) / 2`` in place (`fp`: scratch of p's shape)."""
    m = p.shape[0]
    for a in range(m):
        for b in range(m):
            s = phi[a, 0] * p[0, b]
            for j in range(1, m):
                s = s + phi[a, j] * p[j, b]
            fp[a, b] = s
    for a in range(m):
        for b in range(a, m):
            o_ab = fp[a, 0] * phi[b, 0]
            o_ba = fp[b, 0] * phi[a, 0]
            for k in range(1, m):
                o_ab = o_ab + fp[a, k] * phi[b, k]
                o_ba = o_ba + fp[b, k] * phi[a, k]
            s = 0.5 * (o_ab + o_ba)
            p[a, b] = s
            p[b, a] = s


def cov_add(p, q):
    """``p <- p + Q`` in place, for a symmetric `q` of p's size (a step's process noise), exactly symmetric."""
    m = p.shape[0]
    for a in range(m):
        for b in range(a, m):
            s = p[a, b] + q[a, b]
            p[a, b] = s
            p[b, a] = s


def bias_drift(gamma, x, v):
    """The mean's share of a constant acceleration bias ``b = v[3:6]`` over one step, in place: ``[x, v[:3]] +=
    Gamma b`` (`gamma`: (6, 3), the bias's column block of the augmented transition)."""
    for a in range(3):
        x[a] = x[a] + ((gamma[a, 0] * v[3] + gamma[a, 1] * v[4]) + gamma[a, 2] * v[5])
    for a in range(3):
        v[a] = v[a] + ((gamma[3 + a, 0] * v[3] + gamma[3 + a, 1] * v[4]) + gamma[3 + a, 2] * v[5])


def burn_variance(dv, tau, scale_error, bias, vrw2):
    """The variance one axis's reported change `dv` carries: ``(dv s)^2 + (tau b)^2 + vrw^2 tau``, for a burn
    lasting `tau`."""
    sc = dv * scale_error
    bi = tau * bias
    return sc * sc + (bi * bi + vrw2 * tau)


def cov_burn(p, d0, d1, d2, accel, scale_error, bias, vrw2):
    """A reported burn (d0, d1, d2): each axis's `burn_variance` added to its velocity variance, in place; the
    burn lasts its largest axis over the thrust acceleration `accel` (no time without one)."""
    tau = 0.0
    if accel > 0.0:
        tau = max(max(abs(d0), abs(d1)), abs(d2)) / accel
    p[3, 3] = p[3, 3] + burn_variance(d0, tau, scale_error, bias, vrw2)
    p[4, 4] = p[4, 4] + burn_variance(d1, tau, scale_error, bias, vrw2)
    p[5, 5] = p[5, 5] + burn_variance(d2, tau, scale_error, bias, vrw2)


def fuse(x, v, p, started, valid, z, sigma, rel, w):
    """One position fix fused into the trial's state in place; returns the new `started`.

    `z`, `sigma`, `rel`: the measured position, its stated 1-sigma and that sigma's part proportional to the
    position (3-tuples; `rel` zeros where there is none). That part's variance is evaluated at the filter's
    prediction, ``R = (sigma^2 - (rel z)^2) + (rel x)^2`` (the first fix, without a prediction, at `z`). The
    first valid fix sets the position and its variance and zeroes the position-velocity correlation; later
    ones update each axis in turn (`scalar_update`). An invalid fix changes nothing."""
    first = valid and not started
    update = valid and started
    for a in range(3):
        s = sigma[a] if valid else 0.0
        ra = rel[a] if valid else 0.0
        za = z[a] if valid else 0.0
        xp = x[a] if update else za
        t = s * s - (ra * za) * (ra * za)
        w[0, a] = (t if not t < 0.0 else 0.0) + (ra * xp) * (ra * xp)
    if first:
        first_fix(x, p, z)
        for a in range(3):
            p[a, a] = w[0, a]
    if update:
        for a in range(3):
            scalar_update(x, v, p, a, z[a], w[0, a], w)
    return started or valid


def first_fix(x, p, z):
    """A first position fix `z` (3-tuple): the position set to it, and its rows and columns of the covariance `p`
    zeroed (the caller writes the fix's own covariance into the position block)."""
    for a in range(3):
        x[a] = z[a]
        for b in range(p.shape[0]):
            p[a, b] = 0.0
            p[b, a] = 0.0


def scalar_update(x, v, p, axis, z, r, w):
    """The Kalman update with one position component ``z = x[axis] + noise(r)``, in Joseph form written with
    exactly symmetric terms (`joseph_update`, with the column ``c = p[:, axis]`` and ``s = c[axis] + r``). Nothing
    where ``s`` is not positive (an exact sensor on an exact estimate). Rows 1 and 2 of `w` hold c and k."""
    s = p[axis, axis] + r
    if not s > 0.0:
        return
    for j in range(p.shape[0]):
        w[1, j] = p[j, axis]
    joseph_update(x, v, p, s, z - x[axis], w)


def joseph_update(x, v, p, s, innov, w):
    """A scalar measurement's update, in Joseph form written with exactly symmetric terms: with the column
    ``c = P H^T`` in row 1 of `w`, the innovation's variance `s` and the innovation `innov`, ``k = c / s`` (row 2 of
    `w`), ``[x, v] += k innov`` and ``p <- p - (k c^T + c k^T) + s k k^T``."""
    n = p.shape[0]
    for j in range(n):
        w[2, j] = w[1, j] / s
    for j in range(3):
        x[j] = x[j] + w[2, j] * innov
    for j in range(n - 3):
        v[j] = v[j] + w[2, 3 + j] * innov
    for j in range(n):
        for m in range(n):
            p[j, m] = (p[j, m] - (w[2, j] * w[1, m] + w[2, m] * w[1, j])) + s * (w[2, j] * w[2, m])


def fuse_directions(x, v, p, started, valid, z, u, s, w):
    """One position fix whose error is independent along three orthonormal directions, fused into the trial's
    state in place; returns the new `started`.

    `z`: the measured position (3-tuple); `u`: (3, 3), row k the unit direction k (LVLH); `s`: the 1-sigma along
    each direction (3-tuple). The fix's covariance is ``R = sum_k s_k^2 u_k u_k^T``. The first valid fix sets the
    position to `z`, its covariance to `R` and zeroes the position-velocity correlation; later ones update along
    each direction in turn (`direction_update`: sequential scalar updates are exact for noises independent along
    the directions). An invalid fix changes nothing."""
    if valid and not started:
        first_fix(x, p, z)
        for a in range(3):
            for b in range(3):
                p[a, b] = ((s[0] * s[0]) * (u[0, a] * u[0, b]) + (s[1] * s[1]) * (u[1, a] * u[1, b])) \
                    + (s[2] * s[2]) * (u[2, a] * u[2, b])
    elif valid:
        for k in range(3):
            direction_update(x, v, p, u[k, 0], u[k, 1], u[k, 2], z, s[k] * s[k], w)
    return started or valid


def direction_update(x, v, p, h0, h1, h2, z, r, w):
    """The Kalman update with one component of a position fix, ``h . z = h . x + noise(r)`` for the unit direction
    ``h = (h0, h1, h2)``, as `scalar_update` (`joseph_update` with the column ``c = p[:, :3] h`` and
    ``s = h . c[:3] + r``). Nothing where ``s`` is not positive. Rows 1 and 2 of `w` hold c and k."""
    for j in range(p.shape[0]):
        w[1, j] = (p[j, 0] * h0 + p[j, 1] * h1) + p[j, 2] * h2
    s = ((h0 * w[1, 0] + h1 * w[1, 1]) + h2 * w[1, 2]) + r
    if not s > 0.0:
        return
    innov = ((h0 * z[0] + h1 * z[1]) + h2 * z[2]) - ((h0 * x[0] + h1 * x[1]) + h2 * x[2])
    joseph_update(x, v, p, s, innov, w)
