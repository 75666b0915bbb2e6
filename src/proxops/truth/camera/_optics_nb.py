"""The numba kernels of image formation (`proxops.truth.camera.optics`): composing a window, exposing it.

A separate module, imported only where numba runs: each kernel is a module-level function (numba's
cache reloads those across processes). Each evaluates, per pixel and channel, exactly the
expressions its numpy twin in `optics` evaluates, in the same order and precision, so the bits are
the same (tests compare them). The numeric coefficients come in as arrays (`optics._NOISE_COEF` and
the float32 ones `optics._expose_args` builds), not as globals: numba freezes globals into its cache,
which would go stale if they were edited; the few structural ones left here (hash multipliers, table
offsets) mirror `optics`, and the bit-equality test would catch a mismatch. The expose kernel uses
numpy's error model (no zero-division checks), without which LLVM does not vectorise its first pass; its
per-row stages are ``inline="always"`` helpers, compiled into it under that model (no call per row).
"""

import math

import numba
import numpy as np

_U1 = np.uint64(1)
_U8 = np.uint64(8)
_LOW32 = np.uint64(0xFFFFFFFF)
_H1 = np.uint64(0x7FEB352D)
_H2 = np.uint64(0x846CA68B)
_U15 = np.uint64(15)
_U16 = np.uint64(16)
_INV_K = 51  # optics._INV_K
_POW2 = _INV_K + 201  # optics._POW2


@numba.njit(inline="always")
def _log(x, c):  # pragma: no cover - compiled: optics._log_numpy for one value
    m, e = math.frexp(x)
    if m < c[0]:
        m = m * 2.0
        e = e - 1
    s = (m - 1.0) / (m + 1.0)
    s2 = s * s
    t = c[8]
    for i in range(7, 1, -1):
        t = t * s2 + c[i]
    return e * c[1] + (2.0 * s) * t


@numba.njit(inline="always")
def _exp_neg(lam, c):  # pragma: no cover - compiled: optics._exp_neg_numpy for one value
    x = -lam
    n = np.floor(x * c[9] + 0.5)
    r = (x - n * c[10]) - n * c[11]
    r2 = r * r
    r4 = r2 * r2
    s0 = (c[12] + c[13] * r) + (c[14] + c[15] * r) * r2
    s1 = (c[16] + c[17] * r) + (c[18] + c[19] * r) * r2
    s2 = (c[20] + c[21] * r) + c[22] * r2
    return ((s0 + s1 * r4) + s2 * (r4 * r4)) * c[_POW2 + int(-n)]


@numba.njit(inline="always")
def _ppnd(p, c):  # pragma: no cover - compiled: optics._ppnd_numpy for one value
    a, b, cc, d = 25, 31, 36, 42
    if p < c[46]:
        q = math.sqrt(-2.0 * _log(p, c))
        return ((((((c[cc] * q + c[cc + 1]) * q + c[cc + 2]) * q + c[cc + 3]) * q + c[cc + 4]) * q + c[cc + 5])
                / ((((c[d] * q + c[d + 1]) * q + c[d + 2]) * q + c[d + 3]) * q + 1.0))
    if p > 1.0 - c[46]:
        q = math.sqrt(-2.0 * _log(1.0 - p, c))
        return -((((((c[cc] * q + c[cc + 1]) * q + c[cc + 2]) * q + c[cc + 3]) * q + c[cc + 4]) * q + c[cc + 5])
                 / ((((c[d] * q + c[d + 1]) * q + c[d + 2]) * q + c[d + 3]) * q + 1.0))
    q = p - 0.5
    r = q * q
    return ((((((c[a] * r + c[a + 1]) * r + c[a + 2]) * r + c[a + 3]) * r + c[a + 4]) * r + c[a + 5]) * q
            / (((((c[b] * r + c[b + 1]) * r + c[b + 2]) * r + c[b + 3]) * r + c[b + 4]) * r + 1.0))


@numba.njit(cache=True, nogil=True)
def compose(img, coverage, background, has_background, glare, out):  # pragma: no cover - compiled
    """out = img / 255 + background * (1 - coverage) + glare, float32 as optics._compose_numpy."""
    inv255 = np.float32(1.0 / 255.0)
    one = np.float32(1.0)
    h, w = img.shape[0], img.shape[1]
    for i in range(h):
        for j in range(w):
            clear = one - coverage[i, j]
            for ch in range(3):
                scene = (background[i, j, ch] * clear + glare) if has_background else (np.float32(0.0) * clear + glare)
                out[i, j, ch] = np.float32(img[i, j, ch]) * inv255 + scene


@numba.njit(inline="always")
def _h32(x):  # pragma: no cover - compiled: optics._h32 (numba widens uint32 products to 64 bits: mask them)
    x = x ^ (x >> _U16)
    x = (x * _H1) & _LOW32
    x = x ^ (x >> _U15)
    x = (x * _H2) & _LOW32
    return x ^ (x >> _U16)


@numba.njit(inline="always")
def _bright_e(lam, z, read2, sixth, one, three_halves, small_e):  # pragma: no cover - compiled: optics._bright_e
    lam_g = max(lam, small_e)  # below it the value is redone (pass 2): keep s > 0
    s = np.sqrt(lam_g + read2)
    g = (lam_g * sixth) / ((s * s) * s)
    g2 = g * g
    return lam + s * ((z + g * (z * z - one)) * ((one - g2) + (three_halves * g2) * g2))


@numba.njit(inline="always")
def _uniform_hash(base, j, fr, key_a, key_b):  # pragma: no cover - compiled: optics.noise_hash for one value
    """The 32-bit hash of value j of a row whose counters start at `base`, frame `fr`, under one key pair."""
    return _h32((_h32((((base + np.uint64(j)) << _U1) | fr) ^ key_a) + key_b) & _LOW32)


@numba.njit(inline="always")
def _central_z(h, acklam, inv24, half, one):  # pragma: no cover - compiled: optics._z32_numpy's central branch
    """(q, z) of a hash's top 24 bits: q = u - 1/2, z = Acklam's central quantile (float32; a tail when |q| is
    beyond q_tail). `acklam` = (a0..a5, b0..b4)."""
    a0, a1, a2, a3, a4, a5, b0, b1, b2, b3, b4 = acklam
    u = (np.float32(np.int32(h >> _U8)) + half) * inv24
    q = u - half
    r = q * q
    return q, ((((((a0 * r + a1) * r + a2) * r + a3) * r + a4) * r + a5) * q
               / (((((b0 * r + b1) * r + b2) * r + b3) * r + b4) * r + one))


@numba.njit(inline="always")
def _dn(e, adc):  # pragma: no cover - compiled: the end of optics._expose_numpy for one value
    """Electrons -> the 8-bit value: full-well clip, gain, rounding, ADC range. `adc` = (full, dn_per_e, zero,
    half, top)."""
    full, dn_per_e, zero, half, top = adc
    e = min(max(e, zero), full)
    return np.uint8(min(max(np.floor(e * dn_per_e + half), zero), top))


@numba.njit(inline="always")
def _first_pass(src, row_out, flag, base, fr, keys, noisy, scale_e, g, adc):  # pragma: no cover - compiled
    """Pass 1 of a row: every value at the skew-corrected Gaussian of its central quantile (or noise-free), the
    tail and dark values flagged; True where any is. `g` = (acklam, inv24, read2, sixth, three_halves, q_tail,
    small_e)."""
    acklam, inv24, read2, sixth, three_halves, q_tail, small_e = g
    _, _, zero, half, _ = adc
    one = np.float32(1.0)
    any_flag = False
    for j in range(src.shape[0]):
        lam = max(src[j], zero) * scale_e
        if noisy:
            q, z = _central_z(_uniform_hash(base, j, fr, keys[0], keys[1]), acklam, inv24, half, one)
            e = _bright_e(lam, z, read2, sixth, one, three_halves, small_e)
            f = (abs(q) > q_tail) | (lam < small_e)
            flag[j] = f
            any_flag = any_flag | f
        else:
            e = lam
        row_out[j] = _dn(e, adc)
    return any_flag


@numba.njit(inline="always")
def _redo_flagged(src, row_out, flag, base, fr, keys, scale_e, g, adc, c, dark):  # pragma: no cover - compiled
    """Pass 2 of a row: the flagged bright values at Acklam's tail quantiles, one by one; the dark ones (below
    small_e) gathered into `dark` (index, mean electrons, shot uniform) for `_dark_values`. Returns their number."""
    _, _, read2, sixth, three_halves, _, small_e = g
    d_idx, d_lam, d_u = dark[0], dark[1], dark[2]
    zero, one = np.float32(0.0), np.float32(1.0)
    n_dark = 0
    for j in range(src.shape[0]):
        if not flag[j]:
            continue
        lam = max(src[j], zero) * scale_e
        u_shot = (float(np.int64(_uniform_hash(base, j, fr, keys[0], keys[1]))) + 0.5) * c[49]
        if lam < small_e:  # the exact Poisson, below
            d_idx[n_dark] = j
            d_lam[n_dark] = float(lam)
            d_u[n_dark] = u_shot
            n_dark += 1
            continue
        # a tail quantile of the Gaussian
        e = _bright_e(lam, np.float32(_ppnd(u_shot, c)), read2, sixth, one, three_halves, small_e)
        row_out[j] = _dn(e, adc)
    return n_dark


@numba.njit(inline="always")
def _poisson_counts(n_dark, d_lam, d_u, d_p, d_cdf, d_k, c):  # pragma: no cover - compiled
    """d_k[:n_dark] = the Poisson counts of means d_lam at uniforms d_u.

    Inversion by sequential search (optics._poisson_inversion_numpy), the row's dark values in lock step so
    that the loop vectorises: the count is the number of k whose CDF before it is below u."""
    for t in range(n_dark):
        p = _exp_neg(d_lam[t], c)
        d_p[t] = p
        d_cdf[t] = p
        d_k[t] = 0.0
    for k in range(1, 201):  # optics._MAX_POISSON_K
        inv_k = c[_INV_K + k]
        n_active = 0
        for t in range(n_dark):
            below = d_u[t] > d_cdf[t]
            d_k[t] = d_k[t] + (1.0 if below else 0.0)
            n_active += 1 if below else 0
            p = (d_p[t] * d_lam[t]) * inv_k
            d_p[t] = p
            d_cdf[t] = d_cdf[t] + p
        if n_active == 0:
            break


@numba.njit(inline="always")
def _dark_values(row_out, n_dark, dark, base, fr, keys, g, adc, read32, c):  # pragma: no cover - compiled
    """The row's dark values: their Poisson counts plus read noise (the central quantiles vectorised, as _z32,
    then the tails), written through the ADC."""
    acklam, inv24, _, _, _, q_tail, _ = g
    d_idx, d_lam, d_u, d_p, d_cdf, d_k, d_h2, d_z, d_tail = dark
    half, one = np.float32(0.5), np.float32(1.0)
    _poisson_counts(n_dark, d_lam, d_u, d_p, d_cdf, d_k, c)
    n_tail = 0
    for t in range(n_dark):
        h2 = _uniform_hash(base, d_idx[t], fr, keys[2], keys[3])
        d_h2[t] = h2
        q, z = _central_z(h2, acklam, inv24, half, one)
        d_z[t] = z
        tail = abs(q) > q_tail
        d_tail[t] = tail
        n_tail += 1 if tail else 0
    if n_tail:
        for t in range(n_dark):
            if d_tail[t]:
                d_z[t] = np.float32(_ppnd((float(np.int64(d_h2[t])) + 0.5) * c[49], c))
    for t in range(n_dark):
        row_out[d_idx[t]] = _dn(np.float32(d_k[t]) + read32 * d_z[t], adc)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def expose(lin, scale_e, full_well_e, dn_per_e, read_e, keys, row0, col0, frame, noisy, c, c32, out):  # pragma: no cover
    """The sensor, as optics._expose_numpy: electrons, shot and read noise keyed per pixel, full well, ADC.

    Per row: pass 1 (one branch-free loop, which LLVM vectorises) gives every value the skew-corrected
    Gaussian at its central quantile and flags the rest; pass 2 redoes the flagged ones: Acklam's tails one
    by one, and the values below the threshold together (exact Poisson by inversion in lock step, then
    their read noise), in loops that vectorise too."""
    h, w = lin.shape[0], lin.shape[1]
    n_row = 3 * w
    flat = lin.reshape(h, n_row)
    dst = out.reshape(h, n_row)
    acklam = (c32[4], c32[5], c32[6], c32[7], c32[8], c32[9], c32[10], c32[11], c32[12], c32[13], c32[14])
    # inv24, read2, sixth, three_halves, q_tail, small_e
    g = (acklam, c32[0], c32[1], c32[2], c32[3], c32[15], c32[16])
    adc = (full_well_e, dn_per_e, np.float32(0.0), np.float32(0.5), np.float32(255.0))
    fr = np.uint64(frame)
    keys = (keys[0], keys[1], keys[2], keys[3])  # scalars, which LLVM keeps in registers
    flag = np.zeros(n_row, np.bool_)
    dark = (np.empty(n_row, np.int64), np.empty(n_row), np.empty(n_row), np.empty(n_row), np.empty(n_row),
            np.empty(n_row), np.empty(n_row, np.uint64), np.empty(n_row, np.float32), np.empty(n_row, np.bool_))
    for i in range(h):
        # the counter of value (row, col, channel, frame): ((row * 8192 + col) * 3 + channel) * 2 + frame
        base = np.uint64(((row0 + i) * 8192 + col0) * 3)
        src, row_out = flat[i], dst[i]
        if not _first_pass(src, row_out, flag, base, fr, keys, noisy, scale_e, g, adc):
            continue
        n_dark = _redo_flagged(src, row_out, flag, base, fr, keys, scale_e, g, adc, c, dark)
        if n_dark:
            _dark_values(row_out, n_dark, dark, base, fr, keys, g, adc, c32[17], c)
