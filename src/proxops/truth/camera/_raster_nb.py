"""The numba kernel of the fast renderer (`proxops.truth.camera.fast`): an analytic ray caster of the target.

A separate module, imported only by `fast` (numba's cache reloads its module-level functions across
processes). Every view of a batch is cast in one call. The camera looks along -x with a fixed attitude
(`geometry.R_CAM_FROM_LVLH`), so the ray through image point (u, v) is ``cam + t (-1, X, -Y)`` with
``X = (u - cx) / fx``, ``Y = (v - cy) / fy``, and ``t`` is the depth: a marker disc (plane x = const)
projects to an axis-aligned ellipse (the reference's inscribed polygon of it, tested by angle sector) and
a box's +x face to a rectangle; a box's side faces are found by the slab test. Per pixel, each
multisample position takes the nearest surface it hits; each surface a pixel's samples hit is shaded
at the pixel centre's ray on that surface's plane (what a multisampling rasterizer does), with the
reference renderer's Phong terms; each sample's colour is quantised to 8 bits and the samples averaged
(the multisample resolve). A pixel whose footprint one surface holds entirely (`_row_labels`) is shaded
once without casting its samples, and a front surface's colours at a pixel, which depend on the pixel
and the material alone, are kept once computed (`_surface`).
"""

import math

import numba
import numpy as np

_NONE = -1


@numba.njit(inline="always")
def _box_hit(cam, X, Y, lo, hi):  # pragma: no cover - compiled
    """(t, face) where the ray enters the box (face = axis * 2 + 1 on the high side), or (inf, -1)."""
    d0, d1, d2 = -1.0, X, -Y
    t_in, t_out, face = -np.inf, np.inf, -1
    for a in range(3):
        da = d0 if a == 0 else (d1 if a == 1 else d2)
        if da == 0.0:
            if cam[a] < lo[a] or cam[a] > hi[a]:
                return np.inf, -1
            continue
        t_lo, t_hi = (lo[a] - cam[a]) / da, (hi[a] - cam[a]) / da
        f = a * 2  # entering through the low side
        if t_lo > t_hi:
            t_lo, t_hi = t_hi, t_lo
            f = a * 2 + 1
        if t_lo > t_in:
            t_in, face = t_lo, f
        t_out = min(t_out, t_hi)
    if t_in > t_out or t_out <= 0.0 or t_in <= 0.0:
        return np.inf, -1
    return t_in, face


@numba.njit(inline="always")
def _in_polygon(du, dv, segments):  # pragma: no cover - compiled
    """Whether the point (du, dv) of a disc's unit circumcircle (image axes: du along +y, dv along -z) lies in
    its regular `segments`-gon with a vertex at angle 0 (the reference's triangle fan), or in the circle where
    `segments` is 0."""
    rr = du * du + dv * dv
    if rr > 1.0:
        return False
    if segments == 0:
        return True
    half = math.pi / segments
    apothem = math.cos(half)
    if rr <= apothem * apothem:
        return True
    a = math.atan2(-dv, du)  # the angle in the marker plane, from +y toward +z
    mid = (math.floor(a / (2.0 * half)) + 0.5) * (2.0 * half)
    return du * math.cos(mid) - dv * math.sin(mid) <= apothem


@numba.njit(inline="always")
def _hit(cam, u, v, k, disc_px, discs, boxes, box_px, segments):  # pragma: no cover - compiled
    """The surface the ray through (u, v) hits first: disc i -> i, box b face f -> n_disc + 6 b + f; -1 none."""
    n_disc = discs.shape[0]
    best_t, best = np.inf, _NONE
    for i in range(n_disc):
        if _in_polygon((u - disc_px[i, 0]) * disc_px[i, 4], (v - disc_px[i, 1]) * disc_px[i, 5], segments):
            t = cam[0] - discs[i, 0]
            if t < best_t:
                best_t, best = t, i
    X, Y = (u - k[2]) / k[0], (v - k[3]) / k[1]
    for b in range(boxes.shape[0]):
        # box_px: +x face rectangle (u0, u1, v0, v1) and its depth, then the projected bounding box (u0, u1, v0, v1)
        if box_px[b, 4] > 0.0 and box_px[b, 0] <= u <= box_px[b, 1] and box_px[b, 2] <= v <= box_px[b, 3]:
            t, f = box_px[b, 4], 1
        elif box_px[b, 5] <= u <= box_px[b, 6] and box_px[b, 7] <= v <= box_px[b, 8]:
            t, f = _box_hit(cam, X, Y, boxes[b, 0:3], boxes[b, 3:6])
        else:
            continue
        if t < best_t:
            best_t, best = t, n_disc + 6 * b + f
    return best


@numba.njit(inline="always")
def _pow(x, e):  # pragma: no cover - compiled
    """x ** e, by repeated squaring where e is a whole number up to 1024 (the shipped materials'), else pow."""
    n = int(e)
    if n != e or n < 0 or n > 1024:
        return x**e
    r = 1.0
    while n:
        if n & 1:
            r *= x
        x *= x
        n >>= 1
    return r


@numba.njit(inline="always")
def _unorm8(x):  # pragma: no cover - compiled
    return math.floor(min(max(x, 0.0), 1.0) * 255.0 + 0.5)


@numba.njit(inline="always")
def _shade(cam, Xc, Yc, s, discs, disc_mat, boxes, box_mat, mats, light, out_on, out_off):  # pragma: no cover
    """The reference renderer's fragment (Phong: ambient, sun diffuse + Blinn specular, the LED at the camera)
    of surface `s` at the pixel centre's ray, as 8-bit values into out_on, out_off (3,)."""
    n_disc = discs.shape[0]
    n0, n1, n2 = 0.0, 0.0, 0.0
    if s < n_disc:
        axis, coord, m = 0, discs[s, 0], disc_mat[s]
        n0 = 1.0
    else:
        b, f = (s - n_disc) // 6, (s - n_disc) % 6
        axis = f // 2
        coord = boxes[b, 3 + axis] if f % 2 else boxes[b, axis]
        sign = 1.0 if f % 2 else -1.0
        if axis == 0:
            n0 = sign
        elif axis == 1:
            n1 = sign
        else:
            n2 = sign
        m = box_mat[b]
    d0, d1, d2 = -1.0, Xc, -Yc
    da = d0 if axis == 0 else (d1 if axis == 1 else d2)
    t = (coord - cam[axis]) / da if da != 0.0 else cam[0] - coord
    if axis == 0 and t > 0.0:  # a front surface: (camera - point) / t, so that the colour is the pixel's alone
        c0, c1, c2 = 1.0, -d1, -d2
    else:
        c0, c1, c2 = t, -t * d1, -t * d2  # camera - point
    inv = 1.0 / math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    c0, c1, c2 = c0 * inv, c1 * inv, c2 * inv
    nc = n0 * c0 + n1 * c1 + n2 * c2
    if nc < 0.0:  # two-sided
        n0, n1, n2, nc = -n0, -n1, -n2, -nc
    ks, shin = mats[m, 3], mats[m, 4]
    s0, s1, s2, sun_i, led, ambient, gain = light[0], light[1], light[2], light[3], light[4], light[5], light[6]
    nl = n0 * s0 + n1 * s1 + n2 * s2
    spec = 0.0
    if nl > 0.0:
        h0, h1, h2 = s0 + c0, s1 + c1, s2 + c2
        hn = math.sqrt(h0 * h0 + h1 * h1 + h2 * h2)
        spec = ks * _pow(max((n0 * h0 + n1 * h1 + n2 * h2) / hn, 0.0), shin)
    led_spec = ks * _pow(nc, shin)
    for ch in range(3):
        kd = mats[m, ch]
        c = ambient * kd
        if nl > 0.0:
            c += sun_i * (kd * nl + spec)
        out_off[ch] = _unorm8(gain * c)
        c += led * (kd * nc + led_spec)
        out_on[ch] = _unorm8(gain * c)


@numba.njit
def _screen(cam, k, discs, boxes, disc_px, box_px):  # pragma: no cover - compiled
    """Each disc's image ellipse (uc, vc, ru, rv, 1 / ru, 1 / rv) and each box's +x face rectangle, its depth and its projected
    bounding box (`_hit`); a box the camera is not wholly in front of gets no rectangle and the whole image."""
    fx, fy, cx, cy = k[0], k[1], k[2], k[3]
    for i in range(discs.shape[0]):
        z = cam[0] - discs[i, 0]
        if z <= 0.0:
            disc_px[i, 0], disc_px[i, 1], disc_px[i, 2], disc_px[i, 3] = -1e30, -1e30, 1e-30, 1e-30
            disc_px[i, 4], disc_px[i, 5] = 1e30, 1e30
            continue
        disc_px[i, 0] = cx + fx * (discs[i, 1] - cam[1]) / z
        disc_px[i, 1] = cy + fy * (cam[2] - discs[i, 2]) / z
        disc_px[i, 2] = fx * discs[i, 3] / z
        disc_px[i, 3] = fy * discs[i, 3] / z
        disc_px[i, 4], disc_px[i, 5] = 1.0 / disc_px[i, 2], 1.0 / disc_px[i, 3]
    for b in range(boxes.shape[0]):
        lo, hi = boxes[b, 0:3], boxes[b, 3:6]
        z = cam[0] - hi[0]
        if z <= 0.0:
            box_px[b, 4] = -1.0
            box_px[b, 5], box_px[b, 6], box_px[b, 7], box_px[b, 8] = -np.inf, np.inf, -np.inf, np.inf
            continue
        box_px[b, 0], box_px[b, 1] = cx + fx * (lo[1] - cam[1]) / z, cx + fx * (hi[1] - cam[1]) / z
        box_px[b, 2], box_px[b, 3] = cy + fy * (cam[2] - hi[2]) / z, cy + fy * (cam[2] - lo[2]) / z
        box_px[b, 4] = z
        u0, u1, v0, v1 = np.inf, -np.inf, np.inf, -np.inf
        for xs in (lo[0], hi[0]):
            zc = cam[0] - xs
            for ys in (lo[1], hi[1]):
                for zs in (lo[2], hi[2]):
                    u, v = cx + fx * (ys - cam[1]) / zc, cy + fy * (cam[2] - zs) / zc
                    u0, u1, v0, v1 = min(u0, u), max(u1, u), min(v0, v), max(v1, v)
        box_px[b, 5], box_px[b, 6], box_px[b, 7], box_px[b, 8] = u0, u1, v0, v1


@numba.njit(inline="always")
def _in_disc(u, v, disc_px, i, inner):  # pragma: no cover - compiled
    """Whether (u, v) lies within `inner` times disc i's circumcircle."""
    du, dv = (u - disc_px[i, 0]) * disc_px[i, 4], (v - disc_px[i, 1]) * disc_px[i, 5]
    return du * du + dv * dv <= inner * inner


_FAR = 1 << 40
"""A column no window reaches: the edge of an interval that is unbounded on that side."""

_REACH = 1.0 + 1e-6
"""A footprint farther than this from a disc's centre (in circumradii) has no sample on it, whatever the rounding."""


@numba.njit(inline="always")
def _lo_edge(x, s):  # pragma: no cover - compiled
    """The smallest column c with ``not (c + s < x)`` (a footprint's edge against a surface's, in the
    arithmetic the per-pixel test would use)."""
    if not x > -1e300:
        return -_FAR
    if not x < 1e300:
        return _FAR
    c = np.int64(math.ceil(x - s))
    while not (c - 1 + s < x):
        c -= 1
    while c + s < x:
        c += 1
    return c


@numba.njit(inline="always")
def _hi_edge(x, s):  # pragma: no cover - compiled
    """The largest column c with ``not (c + s > x)``."""
    if not x < 1e300:
        return _FAR
    if not x > -1e300:
        return -_FAR
    c = np.int64(math.floor(x - s))
    while not (c + 1 + s > x):
        c += 1
    while c + s > x:
        c -= 1
    return c


@numba.njit(inline="always")
def _corners_in(col, s_lo_u, s_hi_u, v0, v1, disc_px, i, inner):  # pragma: no cover - compiled
    """Whether the footprint of column `col` (rows v0..v1) lies within disc i's inscribed circle (all four
    corners, `_in_disc`): then every sample is on the disc's polygon."""
    u0, u1 = col + s_lo_u, col + s_hi_u
    return (_in_disc(u0, v0, disc_px, i, inner) and _in_disc(u1, v0, disc_px, i, inner)
            and _in_disc(u0, v1, disc_px, i, inner) and _in_disc(u1, v1, disc_px, i, inner))


@numba.njit(inline="always")
def _inside_cols(s_lo_u, s_hi_u, v0, v1, disc_px, i, inner):  # pragma: no cover - compiled
    """The columns (first, last; first > last where none) whose footprint `_corners_in` disc i. Each corner's
    test is monotone in the distance of its column from the disc's centre (every operation in it is), so the
    columns form one interval, symmetric about the footprint-centred column m up to rounding: if it holds any,
    it holds one of round(m) - 1 .. round(m) + 1 (one farther would put round(m) well inside); its edges are
    walked to from the analytic ones with the test itself."""
    m = disc_px[i, 0] - 0.5 * (s_lo_u + s_hi_u)
    c = np.int64(math.floor(m + 0.5))
    if _corners_in(c, s_lo_u, s_hi_u, v0, v1, disc_px, i, inner):
        start = c
    elif _corners_in(c - 1, s_lo_u, s_hi_u, v0, v1, disc_px, i, inner):
        start = c - 1
    elif _corners_in(c + 1, s_lo_u, s_hi_u, v0, v1, disc_px, i, inner):
        start = c + 1
    else:
        return np.int64(1), np.int64(0)
    dv = max(abs(v0 - disc_px[i, 1]), abs(v1 - disc_px[i, 1])) * disc_px[i, 5]
    half = disc_px[i, 2] * math.sqrt(max(inner * inner - dv * dv, 0.0)) - 0.5 * (s_hi_u - s_lo_u)
    lo = min(start, np.int64(math.floor(m - half)))
    while lo < start and not _corners_in(lo, s_lo_u, s_hi_u, v0, v1, disc_px, i, inner):
        lo += 1
    while _corners_in(lo - 1, s_lo_u, s_hi_u, v0, v1, disc_px, i, inner):
        lo -= 1
    hi = max(start, np.int64(math.ceil(m + half)))
    while hi > start and not _corners_in(hi, s_lo_u, s_hi_u, v0, v1, disc_px, i, inner):
        hi -= 1
    while _corners_in(hi + 1, s_lo_u, s_hi_u, v0, v1, disc_px, i, inner):
        hi += 1
    return lo, hi


@numba.njit(inline="always")
def _row_spans(s_lo_u, s_hi_u, v0, v1, order, disc_px, box_px, inner, spans):  # pragma: no cover - compiled
    """For one row (footprint rows v0..v1), spans[q] = the columns (first, last of each) where surface order[q]
    may reach the footprint, then where it holds it wholly, as exact intervals (`_lo_edge`, `_hi_edge`,
    `_inside_cols`). `order`: the surfaces nearest first, each wholly in front of the next (`FastRenderer`'s
    check), so the first one a footprint may reach decides it (`_row_labels`). `inner`: the discs' inscribed
    radius over their circumradius (a footprint within it is inside the polygon)."""
    for q in range(order.shape[0]):
        kind, i = order[q, 0], order[q, 1]
        spans[q, 0], spans[q, 1], spans[q, 2], spans[q, 3] = 1, 0, 1, 0
        if kind == 0:
            uc, vc, ru, rv = disc_px[i, 0], disc_px[i, 1], disc_px[i, 2], disc_px[i, 3]
            if v1 < vc - rv or v0 > vc + rv:
                continue
            # where the footprint may reach the disc: its circumcircle grown by a margin far above rounding
            # (a column left out has every sample outside the disc, as `_hit` tests them), clipped to its box
            dv = 0.0 if v0 <= vc <= v1 else min(abs(v0 - vc), abs(v1 - vc)) * disc_px[i, 5]
            if dv >= _REACH:
                continue
            half = ru * math.sqrt(_REACH * _REACH - dv * dv)
            spans[q, 0] = max(_lo_edge(uc - ru, s_hi_u), np.int64(math.floor(uc - half - s_hi_u)) - 1)
            spans[q, 1] = min(_hi_edge(uc + ru, s_lo_u), np.int64(math.ceil(uc + half - s_lo_u)) + 1)
            spans[q, 2], spans[q, 3] = _inside_cols(s_lo_u, s_hi_u, v0, v1, disc_px, i, inner)
            continue
        if box_px[i, 4] > 0.0 and box_px[i, 2] <= v0 and v1 <= box_px[i, 3]:
            spans[q, 2], spans[q, 3] = _lo_edge(box_px[i, 0], s_lo_u), _hi_edge(box_px[i, 1], s_hi_u)
        if not (v1 < box_px[i, 7] or v0 > box_px[i, 8]):
            spans[q, 0], spans[q, 1] = _lo_edge(box_px[i, 5], s_hi_u), _hi_edge(box_px[i, 6], s_lo_u)


@numba.njit(inline="always")
def _paint(label, c0, lo, hi, value):  # pragma: no cover - compiled
    """label[col - c0] = value for the columns lo..hi inside the row's window."""
    a, b = max(lo - c0, 0), min(hi - c0, label.shape[0] - 1)
    for j in range(a, b + 1):
        label[j] = value


@numba.njit(inline="always")
def _row_labels(c0, order, n_disc, spans, label):  # pragma: no cover - compiled
    """label[j] = the one surface every sample of column c0 + j hits (-1: none), or -2 where it may hit more
    than one (then each sample is cast), for the row whose `_row_spans` are `spans`: the surfaces painted
    farthest first, so that each column keeps the nearest one that may reach it."""
    label[:] = _NONE
    for q in range(order.shape[0] - 1, -1, -1):
        kind, i = order[q, 0], order[q, 1]
        if kind == 0:
            _paint(label, c0, spans[q, 0], spans[q, 1], -2)
            _paint(label, c0, max(spans[q, 0], spans[q, 2]), min(spans[q, 1], spans[q, 3]), i)
        else:
            _paint(label, c0, spans[q, 0], spans[q, 1], -2)
            _paint(label, c0, spans[q, 2], spans[q, 3], n_disc + 6 * i + 1)


@numba.njit(inline="always")
def _surface(s, col, row, cam, Xc, Yc, discs, disc_mat, boxes, box_mat, mats, light, table, out_on, out_off):  # pragma: no cover
    """Surface s's 8-bit colours at pixel (col, row) into out_on, out_off. A surface facing +x (a disc, a box's
    front) is seen along the same direction (1, -X, Y) at a pixel whatever its depth and the camera's
    position, so its colours are a function of the pixel and its material alone: those come from (and go
    into, on first use) `table` (materials, rows, cols, 7: on rgb, off rgb, filled)."""
    n_disc = discs.shape[0]
    if s < n_disc:
        front = cam[0] > discs[s, 0]
    else:
        front = (s - n_disc) % 6 == 1 and cam[0] > boxes[(s - n_disc) // 6, 3]
    if not front:  # a side face, or a front one the camera is behind (seen from its back)
        _shade(cam, Xc, Yc, s, discs, disc_mat, boxes, box_mat, mats, light, out_on, out_off)
        return
    m = disc_mat[s] if s < n_disc else box_mat[(s - n_disc) // 6]
    if not table[m, row, col, 6]:
        _shade(cam, Xc, Yc, s, discs, disc_mat, boxes, box_mat, mats, light, out_on, out_off)
        for ch in range(3):
            table[m, row, col, ch] = np.uint8(out_on[ch])
            table[m, row, col, 3 + ch] = np.uint8(out_off[ch])
        table[m, row, col, 6] = 1
        return
    for ch in range(3):
        out_on[ch] = table[m, row, col, ch]
        out_off[ch] = table[m, row, col, 3 + ch]


@numba.njit(inline="always")
def _front_materials(cam, discs, disc_mat, boxes, box_mat, surf_mat):  # pragma: no cover - compiled
    """surf_mat[s] = the material of surface s (`_hit`'s numbering) where `_surface` takes its colours from the
    table (a +x-facing surface the camera is in front of), else -1."""
    n_disc = discs.shape[0]
    for i in range(n_disc):
        surf_mat[i] = disc_mat[i] if cam[0] > discs[i, 0] else -1
    for b in range(boxes.shape[0]):
        for f in range(6):
            surf_mat[n_disc + 6 * b + f] = box_mat[b] if f == 1 and cam[0] > boxes[b, 3] else -1


@numba.njit(cache=True, nogil=True)
def render_views(cams, rois, offsets, k, discs, disc_mat, boxes, box_mat, mats, light, samples, order, table, on,
                 off, alpha):  # pragma: no cover
    """Cast every view's window into the flat outputs.

    cams (n, 3) m; rois (n, 4) (col0, row0, width, height); offsets (n,) each view's first row in the flat
    outputs (row-major pixels of its window); k = (fx, fy, cx, cy, disc segments); discs (nd, 4) = (x, y, z,
    radius) m, each the regular polygon of k[4] sides inscribed in its radius (0: the circle); boxes (nb, 6) =
    (low corner, high corner) m; disc_mat, box_mat their material rows of mats (nm, 5) = (diffuse rgb,
    specular, shininess); light = (sun direction (3,), sun, LED, ambient, gain); samples (ns, 2) the
    multisample offsets from the pixel's top-left corner, px; order (m, 2) the surfaces (kind 0 disc, 1 box;
    index) nearest first, each wholly in front of the next, or empty where they are not (then every sample of
    every pixel is cast); table the front surfaces' colours per material and pixel (`_surface`). on, off
    (N, 3) uint8 and alpha (N,) uint8 (the covered samples' share of 255, rounded) are written."""
    n_disc, n_samp = discs.shape[0], samples.shape[0]
    disc_px, box_px = np.empty((n_disc, 6)), np.empty((boxes.shape[0], 9))
    ids = np.empty(n_samp, np.int64)
    surf_mat = np.empty(n_disc + 6 * boxes.shape[0], np.int64)
    spans = np.empty((order.shape[0], 4), np.int64)
    label = np.empty(max(rois[:, 2].max(), 1) if rois.shape[0] else 1, np.int64)
    s_on, s_off = np.zeros(3), np.zeros(3)
    acc_on, acc_off = np.zeros(3), np.zeros(3)
    s_lo_u, s_hi_u = samples[:, 0].min() - 0.5, samples[:, 0].max() - 0.5
    s_lo_v, s_hi_v = samples[:, 1].min() - 0.5, samples[:, 1].max() - 0.5
    segments = int(k[4])
    inner = math.cos(math.pi / segments) if segments else 1.0
    for view in range(cams.shape[0]):
        cam = cams[view]
        _screen(cam, k, discs, boxes, disc_px, box_px)
        _front_materials(cam, discs, disc_mat, boxes, box_mat, surf_mat)
        c0, r0, w, h = rois[view, 0], rois[view, 1], rois[view, 2], rois[view, 3]
        for i in range(h):
            row = r0 + i
            if order.shape[0]:
                _row_spans(s_lo_u, s_hi_u, row + s_lo_v, row + s_hi_v, order, disc_px, box_px, inner, spans)
                _row_labels(c0, order, n_disc, spans, label[:w])
            for j in range(w):
                col = c0 + j
                p = offsets[view] + i * w + j
                Xc, Yc = (col - k[2]) / k[0], (row - k[3]) / k[1]
                one = -2
                if order.shape[0]:
                    one = label[j]
                if one == _NONE:
                    for ch in range(3):
                        on[p, ch], off[p, ch] = 0, 0
                    alpha[p] = 0
                    continue
                if one >= 0:
                    m = surf_mat[one]
                    if m >= 0 and table[m, row, col, 6]:  # a front surface's colours, already in the table
                        for ch in range(3):
                            on[p, ch], off[p, ch] = table[m, row, col, ch], table[m, row, col, 3 + ch]
                    else:
                        _surface(one, col, row, cam, Xc, Yc, discs, disc_mat, boxes, box_mat, mats, light, table, s_on,
                                 s_off)
                        for ch in range(3):
                            on[p, ch], off[p, ch] = np.uint8(s_on[ch]), np.uint8(s_off[ch])
                    alpha[p] = 255
                    continue
                same, covered = True, 0
                for s in range(n_samp):
                    ids[s] = _hit(cam, col - 0.5 + samples[s, 0], row - 0.5 + samples[s, 1], k, disc_px, discs, boxes, box_px,
                                  segments)
                    same = same and ids[s] == ids[0]
                    covered += 1 if ids[s] != _NONE else 0
                if same:
                    if ids[0] == _NONE:
                        for ch in range(3):
                            on[p, ch], off[p, ch] = 0, 0
                        alpha[p] = 0
                        continue
                    _surface(ids[0], col, row, cam, Xc, Yc, discs, disc_mat, boxes, box_mat, mats, light, table, s_on, s_off)
                    for ch in range(3):
                        on[p, ch], off[p, ch] = np.uint8(s_on[ch]), np.uint8(s_off[ch])
                    alpha[p] = 255
                    continue
                acc_on[:] = 0.0
                acc_off[:] = 0.0
                for s in range(n_samp):
                    if ids[s] == _NONE:
                        continue
                    _surface(ids[s], col, row, cam, Xc, Yc, discs, disc_mat, boxes, box_mat, mats, light, table, s_on, s_off)
                    for ch in range(3):
                        acc_on[ch] += s_on[ch]
                        acc_off[ch] += s_off[ch]
                half = 0.5 * n_samp
                for ch in range(3):
                    on[p, ch] = np.uint8(math.floor((acc_on[ch] + half) / n_samp))
                    off[p, ch] = np.uint8(math.floor((acc_off[ch] + half) / n_samp))
                alpha[p] = np.uint8(math.floor((255.0 * covered + half) / n_samp))
