"""The six built-in controllers of one trial, and the CW targeting they plan with (`proxops.gnc.controllers` states them).

Each controller is one function of one trial's numbers,

    <name>_command(s, k_step, ok, e0, e1, e2, w0, w1, w2, <inputs and memory...>)
        -> (d0, d1, d2, mode, fire, hold_steps, <new memory...>)

with `s` its settings record (a namedtuple of numbers that ``<name>_settings(params, ctx)`` builds
from the controller's parameters and context, and that ``<name>_record(values)`` rebuilds inside
compiled code from the float64 array `pack` makes of it), `k_step` the trial's step, `ok` whether it
has an estimate, `e` and `w` navigation's position and velocity estimates (LVLH, m and m/s), and `d`
the desired velocity. A controller's memory is explicit numbers in and out. Nothing here takes or
returns an array: the compiled hot loop would pay reference counting at every call.

The arithmetic is each controller's batched statement's, operation for operation (numpy's
``maximum``, ``minimum`` and ``clip`` as `maximum`, `minimum`, `clip`: a NaN wins), one trial at a
time on every route (`proxops.models` says which ``exp``, ``pow`` and ``sin`` each calls).
"""

import math
from collections import namedtuple

import numpy as np

KERNELS = ("maximum", "minimum", "clip", "nan_to_num", "norm", "steps", "dominant", "aimed", "targeting",
           "reactive_weights", "reactive_law", "reactive_record", "reactive_command", "reactive_axis_record",
           "reactive_axis_command", "leg_aim", "axis_leg_speed", "leg_plan",
           "deliberative_record", "deliberative_command", "split", "glideslope_range",
           "glideslope_duration_s", "capped_range", "capped_duration_s", "glideslope_pulses", "glideslope_record", "glideslope_command", "hybrid_record", "hybrid_leg",
           "hybrid_command", "lqr_record", "lqr_feedback", "lqr_command")
"""The functions compiled code may call (`proxops.models.register`)."""

REACTIVE, REACTIVE_AXIS, DELIBERATIVE, GLIDESLOPE, HYBRID, LQR, USER = range(7)
"""The controllers' kinds on the fused route (`proxops._fused`, each class's ``fused_part``; `USER`: a user's
kernel, `proxops.gnc.controllers.kernel`)."""

MEMORY_COLUMNS = 5
"""The most memory floats a fused controller keeps per trial (a user's kernel receives and returns all of them)."""
SETTINGS_SIZE = 64
"""The most settings a fused controller packs (every kind's record is read from one padded array)."""

BLIND_LEG = 5
"""Reactive: the mode of the blind leg (after the five behaviours)."""
HOMING, CLOSING, FINAL_APPROACH = 0, 1, 2
"""Deliberative: the modes (and the index of each one's burn time)."""
START, ALIGN, GLIDE, TERMINAL = 0, 1, 2, 3
"""Glideslope: the phases (recorded as mode ``max(phase - 1, 0)``)."""
TRANSFER, FINAL, PATH, KEEPOUT, LIMIT = 0, 1, 2, 3, 4
"""Hybrid: the modes."""
TRACKING, FINAL_CLOSING, REGAIN = 0, 1, 2
"""LQR: the modes."""
MAX_WAYPOINTS = 8
"""Hybrid: the most waypoints a plan takes (its record holds their ranges and the port's)."""


def pack(record) -> np.ndarray:
    """A settings record as the float64 array the batched loops take (tuple fields flattened in order)."""
    out = []
    for x in record:
        out.extend(x if isinstance(x, tuple) else (x,))
    return np.array(out, np.float64)


# ---- helpers

def maximum(a, b):
    """numpy's ``maximum`` of two floats: a NaN if either is one."""
    if b > a or b != b:  # (statements, not a conditional expression: numba inlines those cleanly)
        return b
    return a


def minimum(a, b):
    """numpy's ``minimum`` of two floats: a NaN if either is one."""
    if b < a or b != b:
        return b
    return a


def clip(x, lo, hi):
    """numpy's ``clip`` of a float."""
    return minimum(maximum(x, lo), hi)


def nan_to_num(a):
    """numpy's ``nan_to_num`` of one float64."""
    if a != a:
        return 0.0
    if a == np.inf:
        return 1.7976931348623157e308
    if a == -np.inf:
        return -1.7976931348623157e308
    return a


def norm(x, y, z):
    """The Euclidean norm, its squares summed in order."""
    return np.sqrt((x * x + y * y) + z * z)


def steps(t, dt):
    """Whole steps (>= 1) nearest to the duration `t` (1 for a NaN)."""
    k = np.rint(t / dt)
    if not k >= 1.0:
        return 1
    if k >= 4.0e18:
        return 4000000000000000000
    return int(k)


def dominant(w0, w1, w2, w3, w4):
    """The index of the largest of five weights (numpy's argmax: the first maximum, a NaN first)."""
    best, md = w0, 0
    if best == best:
        for j, wj in enumerate((w1, w2, w3, w4)):
            if wj != wj:
                return j + 1
            if wj > best:
                best, md = wj, j + 1
    return md


# ---- CW targeting

def aimed(n, nt, s, c, h, x0, y0, z0, t0, t1, t2):
    """`targeting` with ``n t`` and its sines given (``s = sin nt``, ``c = cos nt``, ``h = sin(nt / 2)``)."""
    one_minus_c = 2.0 * (h * h)  # 1 - cos(nt) without cancellation at small nt
    b1 = t0 - (4.0 - 3.0 * c) * x0
    b2 = t1 - (6.0 * (s - nt) * x0 + y0)
    b3 = t2 - c * z0
    a, b, d = s / n, 2.0 * one_minus_c / n, (4.0 * s - 3.0 * nt) / n  # Phi_rv = [[a, b, 0], [-b, d, 0], [0, 0, a]]
    det = a * d + b * b
    return (d * b1 - b * b2) / det, (a * b2 + b * b1) / det, b3 / a


def targeting(n, t, x0, y0, z0, t0, t1, t2):
    """The velocity that carries a CW coast (mean motion `n`) from ``(x0, y0, z0)`` to the target ``t`` in time
    `t` (`proxops.cw.targeting_velocity`): the in-plane block by Cramer's rule, the cross-track axis alone."""
    nt = n * t
    return aimed(n, nt, np.sin(nt), np.cos(nt), np.sin(0.5 * nt), x0, y0, z0, t0, t1, t2)


# ---- reactive (and its per-axis variant)

ReactiveSettings = namedtuple("ReactiveSettings", "a b g_scale as_coded unit inch ax lat1 lat2 port0 port1 port2 "
                                                  "blind_leg blind_speed blind_range side dt n")
"""The reactive law's constants (eq. 6 base, eq. 7 amplitude and Gaussian scale, whether as the authors coded it,
the unit speed, the inch), the approach and lateral axes, the port, and the blind leg's: whether there is one, its
speed and range, the side of the port the approach comes from, the time step and the mean motion."""


def reactive_settings(params, ctx, axes, inch_m):
    """`ReactiveSettings` of `proxops.gnc.controllers.reactive.ReactiveParams` (`axes`: approach, lateral, lateral;
    `inch_m`: the inch the law's constants are in, m)."""
    p, port = params, tuple(float(x) for x in ctx.port_lvlh_m)
    g_scale = p.sigma_in**2 if p.gaussian_as_coded else 2.0 * p.sigma_in**2
    blind = p.blind_speed_mps is not None
    return ReactiveSettings(p.a, p.b, g_scale, bool(p.gaussian_as_coded), p.unit_speed_mps, inch_m, *axes, *port, blind,
                            p.blind_speed_mps if blind else 0.0, p.blind_range_m, float(np.sign(port[axes[0]])),
                            float(ctx.dt_s), float(ctx.n_radps))


def reactive_record(v):
    """`ReactiveSettings` from `pack`'s array."""
    return ReactiveSettings(v[0], v[1], v[2], v[3] != 0.0, v[4], v[5], int(v[6]), int(v[7]), int(v[8]), v[9], v[10],
                            v[11], v[12] != 0.0, v[13], v[14], v[15], v[16], v[17])


def reactive_weights(a, b, g_scale, as_coded, inch, ax, lat1, lat2, e0, e1, e2, p0, p1, p2):
    """The five behaviours' weights (eqs. 5-9) at the estimate e from the port p: (the offset along the approach
    axis and the lateral behaviours' proposals' offsets f1, f2, in inches; w0..w4)."""
    rel = ((e0 - p0) / inch, (e1 - p1) / inch, (e2 - p2) / inch)
    dx = rel[ax]
    w0 = np.abs(dx) + 1.0
    w1 = a ** maximum(dx, -700.0)  # the exponent capped against overflow
    g = dx * dx / 2.0 * g_scale if as_coded else dx * dx / g_scale
    # exp(-g) is exactly 0 from g = 746 on (below half the smallest subnormal): skip the C
    # library's slow underflow path, which most steps far from the port would take
    w2 = b * (math.exp(-g) if not g >= 746.0 else 0.0)
    f1, f2 = -rel[lat1], -rel[lat2]
    w3, w4 = f1 * f1 + np.abs(f1), f2 * f2 + np.abs(f2)
    return dx, f1, f2, w0, w1, w2, w3, w4


def reactive_law(a, b, g_scale, as_coded, unit, inch, ax, lat1, lat2, ok, e0, e1, e2, p0, p1, p2):
    """Eq. (4): the weighted proposals at the estimate e (zeros where not `ok`) from the port p, times the unit
    speed: (desired velocity, the dominant behaviour (0 where not `ok`), fire = `ok`)."""
    if not ok:
        e0 = e1 = e2 = 0.0
    dx, f1, f2, w0, w1, w2, w3, w4 = reactive_weights(a, b, g_scale, as_coded, inch, ax, lat1, lat2, e0, e1, e2,
                                                      p0, p1, p2)
    total = (((w0 + w1) + w2) + w3) + w4
    t_ax = (w0 * -np.sign(dx) + w1 * np.sign(dx)) / total
    t_1, t_2 = w3 * np.sign(f1) / total, w4 * np.sign(f2) / total
    out0 = t_ax if ax == 0 else (t_1 if lat1 == 0 else t_2)
    out1 = t_ax if ax == 1 else (t_1 if lat1 == 1 else t_2)
    out2 = t_ax if ax == 2 else (t_1 if lat1 == 2 else t_2)
    md = dominant(w0, w1, w2, w3, w4)
    return out0 * unit, out1 * unit, out2 * unit, (md if ok else 0), ok


def reactive_command(s, k_step, ok, e0, e1, e2, w0, w1, w2, blind_fixes):
    """The reactive controller (`reactive_law`), and its blind leg where the settings have one and navigation has
    counted `blind_fixes` > 0 dropped fixes in a row within the blind range: one CW transfer burn to the port at
    the blind speed on the first such step (or the first within range), then coasting. Called every step."""
    d0, d1, d2, md, fire = reactive_law(s.a, s.b, s.g_scale, s.as_coded, s.unit, s.inch, s.ax, s.lat1, s.lat2, ok,
                                        e0, e1, e2, s.port0, s.port1, s.port2)
    if s.blind_leg and blind_fixes > 0 and ok:
        r = (nan_to_num(e0), nan_to_num(e1), nan_to_num(e2))
        port_ax = (s.port0, s.port1, s.port2)[s.ax]
        r_ax = r[s.ax]
        ahead = s.side * (r_ax - port_ax)  # estimated distance to the port plane
        ahead_prev = s.side * ((r_ax - (w0, w1, w2)[s.ax] * s.dt) - port_ax)
        if ahead <= s.blind_range:
            fire = blind_fixes == 1 or ahead_prev > s.blind_range
            if fire:  # (an estimate already at the port plane aims 1 cm of closing ahead)
                d0, d1, d2 = targeting(s.n, maximum(ahead, 0.01) / s.blind_speed, r[0], r[1], r[2], s.port0,
                                       s.port1, s.port2)
            md = BLIND_LEG
    return d0, d1, d2, md, fire, 1


ReactiveAxisSettings = namedtuple("ReactiveAxisSettings", "a b g_scale unit inch ax lat1 lat2 port0 port1 port2 "
                                                          "lateral_b lateral_den path_scale")
"""The approach axis's reactive constants (eq. 7 as printed), the axes and port, and the lateral axes': the
station keeping's amplitude and ``2 sigma^2`` (in^2), and the path-keeping weights' scale."""


def reactive_axis_settings(params, ctx, axes, inch_m):
    """`ReactiveAxisSettings` of `proxops.gnc.controllers.reactive_axis.ReactiveAxisParams` (`inch_m`: as
    `reactive_settings`)."""
    p, port = params, tuple(float(x) for x in ctx.port_lvlh_m)
    return ReactiveAxisSettings(p.a, p.b, 2.0 * p.sigma_in**2, p.unit_speed_mps, inch_m, *axes, *port, p.lateral_b,
                                2.0 * p.lateral_sigma_in**2, p.path_scale)


def reactive_axis_record(v):
    """`ReactiveAxisSettings` from `pack`'s array."""
    return ReactiveAxisSettings(v[0], v[1], v[2], v[3], v[4], int(v[5]), int(v[6]), int(v[7]), v[8], v[9], v[10],
                                v[11], v[12], v[13])


def reactive_axis_command(s, k_step, ok, e0, e1, e2, w0, w1, w2):
    """The reactive behaviours weighted per axis: eq. (4) over each axis's own behaviours (the lateral ones with a
    station keeping of their own); the mode is the behaviour with the largest share of its axis's weights."""
    if not ok:
        e0 = e1 = e2 = 0.0
    dx, f1, f2, h0, h1, h2, h3, h4 = reactive_weights(s.a, s.b, s.g_scale, False, s.inch, s.ax, s.lat1, s.lat2, e0,
                                                      e1, e2, s.port0, s.port1, s.port2)
    total = (h0 + h1) + h2
    t_ax = (h0 * -np.sign(dx) + h1 * np.sign(dx)) / total
    share0, share1, share2 = h0 / total, h1 / total, h2 / total
    hold1 = s.lateral_b * math.exp(-(f1 * f1) / s.lateral_den)  # eq. (7) on each lateral axis
    path1 = s.path_scale * h3
    t_1, share3 = path1 * np.sign(f1) / (path1 + hold1), path1 / (path1 + hold1)
    share2 = maximum(share2, hold1 / (path1 + hold1))
    hold2 = s.lateral_b * math.exp(-(f2 * f2) / s.lateral_den)
    path2 = s.path_scale * h4
    t_2, share4 = path2 * np.sign(f2) / (path2 + hold2), path2 / (path2 + hold2)
    share2 = maximum(share2, hold2 / (path2 + hold2))
    out0 = t_ax if s.ax == 0 else (t_1 if s.lat1 == 0 else t_2)
    out1 = t_ax if s.ax == 1 else (t_1 if s.lat1 == 1 else t_2)
    out2 = t_ax if s.ax == 2 else (t_1 if s.lat1 == 2 else t_2)
    md = dominant(share0, share1, share2, share3, share4) if ok else 0
    return out0 * s.unit, out1 * s.unit, out2 * s.unit, md, ok, 1


# ---- deliberative

DeliberativeSettings = namedtuple("DeliberativeSettings", "n final_m closing_m t0 t1 t2 hold0 hold1 hold2 "
                                                          "plan_from_fix approach port0 port1 port2 trig u0 u1 u2 "
                                                          "leg_m max_horizon leg_speed leg_time")
"""The mean motion, the final-approach and closing thresholds (widened by 1e-9 relative), each mode's burn time
and hold steps (homing, closing, final approach), whether to plan from the exact fix, the approach speed
(physical), the port, `trig`: each mode's fixed horizon as `targeting` takes it apart (``n t``, its sine and
cosine, the sine of its half; 4 per mode), computed once rather than at every burn, the docking axis, the longest
leg (m), the longest horizon (s, `max_horizon_s`), the fastest first impulse of a far leg (m/s, `leg_plan`) and a
far leg's longest horizon (s)."""


def max_horizon_s(n, max_transfer_s, guard_rad):
    """The longest transfer a planner flies: `max_transfer_s`, and never within `guard_rad` of half an orbit
    (``n t = pi``), where the two-impulse CW transfer's cross-track solution divides by ``sin(n t) = 0`` and the
    in-plane one swings far from the line between its ends (longer horizons come back near ``k pi`` again)."""
    return min(max_transfer_s, (math.pi - guard_rad) / n)


def leg_aim(port0, port1, port2, u0, u1, u2, leg_m, rho, l0, l1, l2, x):
    """The point a leg aims at: the point of the docking axis `u` `leg_m` from the estimate (range `rho` along the
    axis, lateral offset `l`) toward the port, an intermediate waypoint never nearer the port than range `x`; the
    axis point abreast of the estimate where its lateral offset exceeds `leg_m`."""
    back = np.sqrt(maximum(leg_m * leg_m - ((l0 * l0 + l1 * l1) + l2 * l2), 0.0))
    x = maximum(rho - back, x)
    return port0 + x * u0, port1 + x * u1, port2 + x * u2


LEG_BISECTIONS = 20
"""`leg_plan`: the bisections of a far leg's horizon (the horizon is found to ``2**-20`` of its range)."""


def axis_leg_speed(n, port0, port1, port2, u0, u1, u2, approach, t, rho):
    """The speed of the first impulse that carries a CW coast along the docking axis `u`, from the axis point at
    range `rho` to the one a leg (`approach` times `t`) nearer, in `t`."""
    x0, x1, x2 = port0 + rho * u0, port1 + rho * u1, port2 + rho * u2
    b = rho - approach * t
    d0, d1, d2 = targeting(n, t, x0, x1, x2, port0 + b * u0, port1 + b * u1, port2 + b * u2)
    return norm(d0, d1, d2)


def leg_plan(s, t_min, rho, l0, l1, l2, x, e0, e1, e2):
    """A far estimate's leg toward the docking-axis point at range `x` (`s`: a planner's settings, with its mean
    motion, port, axis, approach speed, far-leg speed bound and far-leg horizon): the first impulse of the CW
    transfer to the axis point one leg (the approach speed times the horizon) ahead (`leg_aim`), over the longest
    horizon in ``[t_min, leg_time]`` over which such a leg along the axis from the estimate's range starts at no
    more than `leg_speed` (bisected: far out on R-bar the gravity gradient makes a long leg ask several times the
    approach speed; the horizon depends on the range alone, so the plan changes smoothly along the approach)."""
    port0, port1, port2, u0, u1, u2, approach = s.port0, s.port1, s.port2, s.u0, s.u1, s.u2, s.approach
    t = max(s.leg_time, t_min)
    if not axis_leg_speed(s.n, port0, port1, port2, u0, u1, u2, approach, t, rho) <= s.leg_speed and t_min < t:
        lo, hi = t_min, t
        for _ in range(LEG_BISECTIONS):
            mid = 0.5 * (lo + hi)
            if axis_leg_speed(s.n, port0, port1, port2, u0, u1, u2, approach, mid, rho) <= s.leg_speed:
                lo = mid
            else:
                hi = mid
        t = lo
    c0, c1, c2 = leg_aim(port0, port1, port2, u0, u1, u2, approach * t, rho, l0, l1, l2, x)
    return targeting(s.n, t, e0, e1, e2, c0, c1, c2)


def deliberative_settings(params, ctx, hold_steps):
    """`DeliberativeSettings` of `proxops.gnc.controllers.deliberative.DeliberativeParams` (`hold_steps`: each
    mode's)."""
    p, tol = params, 1.0 + 1e-9  # inclusive thresholds: round values converted between units land inside
    if not p.plan_from_fix and p.approach_speed_mps is None:
        raise ValueError("deliberative: a plan from the estimate (plan_from_fix false) needs approach_speed_mps")
    n = float(ctx.n_radps)
    trig = ()
    for t in p.burn_time_s:
        nt = n * t
        trig += (nt, float(np.sin(nt)), float(np.cos(nt)), float(np.sin(0.5 * nt)))
    approach = 0.0 if p.approach_speed_mps is None else p.approach_speed_mps
    port = tuple(float(x) for x in ctx.port_lvlh_m)
    axis = np.asarray(port) / np.linalg.norm(port) if np.linalg.norm(port) > 0 else np.zeros(3)
    horizon = max_horizon_s(n, p.max_transfer_s, p.horizon_guard_rad)
    return DeliberativeSettings(n, p.final_approach_m * tol, p.closing_m * tol, *p.burn_time_s,
                                *(int(h) for h in hold_steps), bool(p.plan_from_fix), approach, *port, trig,
                                *(float(x) for x in axis), approach * horizon, horizon,
                                approach * (1.0 + p.leg_speed_margin), min(p.leg_time_s, horizon))


def deliberative_record(v):
    """`DeliberativeSettings` from `pack`'s array."""
    trig = (v[14], v[15], v[16], v[17], v[18], v[19], v[20], v[21], v[22], v[23], v[24], v[25])
    return DeliberativeSettings(v[0], v[1], v[2], v[3], v[4], v[5], int(v[6]), int(v[7]), int(v[8]), v[9] != 0.0,
                                v[10], v[11], v[12], v[13], trig, v[26], v[27], v[28], v[29], v[30], v[31],
                                v[32])


def deliberative_command(s, k_step, ok, e0, e1, e2, w0, w1, w2, f0, f1, f2):
    """Sense-Plan-Act: the mode from the estimated distance to the CW origin, and the first impulse of the CW
    transfer to the port over its burn time, from the exact fix `f` (`plan_from_fix`) or from the estimate over
    ``max(burn time, distance / approach speed)`` (at most `max_horizon`) with the speed capped there; an estimate
    more than a leg from the port aims at the axis point a leg ahead (`leg_aim`). Coasts one step where not `ok`."""
    if not ok:
        return 0.0, 0.0, 0.0, 0, False, 1
    dist0 = norm(e0, e1, e2)
    md = FINAL_APPROACH if dist0 <= s.final_m else (CLOSING if dist0 <= s.closing_m else HOMING)
    t = s.t2 if md == FINAL_APPROACH else (s.t1 if md == CLOSING else s.t0)
    hold = s.hold2 if md == FINAL_APPROACH else (s.hold1 if md == CLOSING else s.hold0)
    if s.plan_from_fix:  # over the mode's fixed horizon (its sines computed once: `DeliberativeSettings.trig`)
        j = 4 * md
        d0, d1, d2 = aimed(s.n, s.trig[j], s.trig[j + 1], s.trig[j + 2], s.trig[j + 3], f0, f1, f2, s.port0, s.port1,
                           s.port2)
        return d0, d1, d2, md, True, hold
    dist = norm(e0 - s.port0, e1 - s.port1, e2 - s.port2)
    if dist > s.leg_m:  # far: a leg to the axis point a leg ahead
        rho, l0, l1, l2 = split(s.port0, s.port1, s.port2, s.u0, s.u1, s.u2, e0, e1, e2)
        d0, d1, d2 = leg_plan(s, t, rho, l0, l1, l2, 0.0, e0, e1, e2)
    else:
        horizon = minimum(maximum(t, dist / s.approach), s.max_horizon)
        d0, d1, d2 = targeting(s.n, horizon, e0, e1, e2, s.port0, s.port1, s.port2)
    f = minimum(1.0, s.approach / maximum(norm(d0, d1, d2), 1e-300))
    return d0 * f, d1 * f, d2 * f, md, True, hold


# ---- the docking axis (glideslope, hybrid, lqr)

def split(port0, port1, port2, u0, u1, u2, x0, x1, x2):
    """The range from the port along the docking axis `u` and the lateral offset of the position x."""
    a0, a1, a2 = x0 - port0, x1 - port1, x2 - port2
    rho = (a0 * u0 + a1 * u1) + a2 * u2
    return rho, a0 - rho * u0, a1 - rho * u1, a2 - rho * u2


# ---- glideslope

GlideslopeSettings = namedtuple("GlideslopeSettings", "n dt port0 port1 port2 u0 u1 u2 slope rate n_pulses "
                                                      "align_speed align_min tolerance term_steps sense "
                                                      "max_rate max_period max_dv")
"""The mean motion, the time step, the port and the docking axis, the glideslope's a and c, its pulses, the
alignment transfer's speed, shortest time and tolerance, the terminal re-aim's steps, the steps between senses, the highest range rate, the longest time between pulses (s) and the largest change
per axis a burn gives (the thrusters' per-burn limit)."""


def glideslope_settings(params, ctx, axis):
    """`GlideslopeSettings` of `proxops.gnc.controllers.glideslope.GlideslopeParams` (`axis`: the docking axis)."""
    p, dt = params, float(ctx.dt_s)
    term = steps(p.terminal_period_s, dt)
    return GlideslopeSettings(float(ctx.n_radps), dt, *(float(x) for x in ctx.port_lvlh_m), *(float(x) for x in axis),
                              p.slope_per_s, p.final_rate_mps, int(p.n_pulses), p.align_speed_mps, p.align_min_s,
                              p.align_tolerance_m, term, steps(p.sense_s, dt),
                              p.max_rate_mps, p.max_pulse_period_s, p.max_pulse_dv_mps)


def glideslope_record(v):
    """`GlideslopeSettings` from `pack`'s array."""
    return GlideslopeSettings(v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8], v[9], int(v[10]), v[11], v[12],
                              v[13], int(v[14]), int(v[15]), v[16], v[17], v[18])


def glideslope_range(rho0_m, slope_per_s, final_rate_mps, t_s):
    """``rho(t) = (rho0 + c/a) exp(-a t) - c/a``: the range along the glideslope after t (Hablani et al. 2002)."""
    k = final_rate_mps / slope_per_s
    return (rho0_m + k) * math.exp(-slope_per_s * t_s) - k


def glideslope_duration_s(rho0_m, slope_per_s, final_rate_mps):
    """``T = ln((a rho0 + c) / c) / a``: the time the glideslope takes from range rho0 to the port."""
    return math.log1p(slope_per_s * maximum(rho0_m, 0.0) / final_rate_mps) / slope_per_s


def capped_range(rho0_m, slope_per_s, final_rate_mps, max_rate_mps, t_s):
    """The glideslope with its range rate capped at `max_rate_mps`: from a range beyond ``rho_s = (max rate - c) / a``
    (where ``a rho + c`` reaches the cap) the range falls at the cap until `rho_s`, then as `glideslope_range`."""
    rho_s = (max_rate_mps - final_rate_mps) / slope_per_s
    if not rho0_m > rho_s:
        return glideslope_range(rho0_m, slope_per_s, final_rate_mps, t_s)
    t1 = (rho0_m - rho_s) / max_rate_mps
    if t_s <= t1:
        return rho0_m - max_rate_mps * t_s
    return glideslope_range(rho_s, slope_per_s, final_rate_mps, t_s - t1)


def capped_duration_s(rho0_m, slope_per_s, final_rate_mps, max_rate_mps):
    """The time the capped glideslope (`capped_range`) takes from range rho0 to the port."""
    rho_s = (max_rate_mps - final_rate_mps) / slope_per_s
    if not rho0_m > rho_s:
        return glideslope_duration_s(rho0_m, slope_per_s, final_rate_mps)
    return (rho0_m - rho_s) / max_rate_mps + glideslope_duration_s(rho_s, slope_per_s, final_rate_mps)


def glideslope_pulses(s, duration_s):
    """The glideslope's pulses over `duration_s`: `n_pulses`, or more where they would be over `max_period` apart."""
    n = math.ceil(duration_s / s.max_period)
    if not n > s.n_pulses:
        return s.n_pulses
    return int(n)


def glideslope_command(s, k_step, ok, e0, e1, e2, w0, w1, w2, phase, pulse, rho0, pulse_steps, next_pulse):
    """The glideslope (`proxops.gnc.controllers.glideslope`): a due trial (`k_step` >= `next_pulse`) aligns with
    the axis, starts the glideslope, fires its next pulse, or re-aims on the terminal leg; returns the command
    (the estimated velocity `w` where it does not fire) and the new memory (phase, pulses fired, the range where the
    glideslope began, the steps between pulses, the step of the next pulse). A burn that asks more than `max_dv` on
    an axis (the thrusters give only that) is planned again after `sense` steps: the pulse is not counted and an
    alignment starts again."""
    if not ok:
        e0 = e1 = e2 = 0.0
    rho, l0, l1, l2 = split(s.port0, s.port1, s.port2, s.u0, s.u1, s.u2, e0, e1, e2)
    lat_m = norm(l0, l1, l2)
    due = ok and k_step >= next_pulse
    start_align = due and phase == START and lat_m > s.tolerance
    start_glide = due and ((phase == START and not start_align) or phase == ALIGN)
    duration = capped_duration_s(rho0, s.slope, s.rate, s.max_rate)
    if start_glide:  # a trial on the axis, or one whose alignment transfer has ended, starts its glideslope here
        rho0 = maximum(rho, 0.0)
        duration = capped_duration_s(rho0, s.slope, s.rate, s.max_rate)
        pulse_steps = steps(duration / glideslope_pulses(s, duration), s.dt)
        pulse, phase = 0, GLIDE
    elif start_align:
        phase = ALIGN
    n_pulses = glideslope_pulses(s, duration)
    gliding = due and phase == GLIDE
    fire = start_align or gliding or (due and phase == TERMINAL)
    d0, d1, d2 = w0, w1, w2
    period = s.term_steps
    saturated = False
    if fire:
        if start_align:
            period = steps(maximum(s.align_min, lat_m / s.align_speed), s.dt)
            rho_t = rho
        elif gliding:
            period = pulse_steps
            leg_s = duration / n_pulses
            rho_t = 0.0 if pulse + 1 >= n_pulses else capped_range(rho0, s.slope, s.rate, s.max_rate,
                                                                   (pulse + 1) * leg_s)
        else:  # terminal: close at c along the axis and regain the axis within one re-aim period, which shrinks
            # to the sense period over the last c x period: a bias in the dead-reckoned velocity parks a re-aim
            # that bias times its period off the port (after a long approach, more than the capture radius)
            period = steps(clip(rho / s.rate, s.sense * s.dt, s.term_steps * s.dt), s.dt)
            rho_t = maximum(rho - s.rate * period * s.dt, 0.0)
        d0, d1, d2 = targeting(s.n, period * s.dt, e0, e1, e2, s.port0 + rho_t * s.u0, s.port1 + rho_t * s.u1,
                               s.port2 + rho_t * s.u2)
        saturated = np.abs(d0 - w0) > s.max_dv or np.abs(d1 - w1) > s.max_dv or np.abs(d2 - w2) > s.max_dv
    if saturated:  # the burn falls short: plan it again from where it leaves the trial, one sense later
        period = s.sense
        if start_align:
            phase = START
    elif gliding:
        pulse += 1
        if pulse >= n_pulses:
            # the last pulse's leg is flown with terminal re-aims: they catch the drift a bias in the
            # dead-reckoned velocity builds up over a whole leg, where it would miss the port
            phase, period = TERMINAL, s.term_steps
    if fire:
        next_pulse = k_step + period
    hold = min(max(next_pulse - k_step, 1), s.sense) if ok else 1
    return d0, d1, d2, max(phase - 1, 0), fire, hold, phase, pulse, rho0, pulse_steps, next_pulse


# ---- hybrid

HybridSettings = namedtuple("HybridSettings", "n port0 port1 port2 u0 u1 u2 n_wp ranges radius approach replan "
                                              "replan_steps tan_corridor min_halfwidth keepout_m keepout_speed "
                                              "keepout_weight path_time path_weight speed_gain port_speed "
                                              "leg_m max_horizon leg_speed leg_time port_horizon")
"""The mean motion, the port and the docking axis, the waypoints (their count, and `ranges`: their ranges along
the axis, then the port's 0, padded with zeros to ``MAX_WAYPOINTS + 1``), the waypoint radius, the approach speed,
the re-plan period (s, and in steps), the corridor (tangent of its half-angle, half-width at the port), the
keep-out behaviour's trigger radius (sphere and margin), speed and weight, path keeping's time and weight, the
speed limit's gain and port speed, the longest leg (m), the longest horizon (s, `max_horizon_s`), the fastest
first impulse of a far leg (m/s, `leg_plan`), a far leg's longest horizon (s) and the shortest horizon to the port
(s)."""


def hybrid_settings(params, ctx, axis, replan_steps):
    """`HybridSettings` of `proxops.gnc.controllers.hybrid.HybridParams`."""
    p = params
    if len(p.waypoints_m) > MAX_WAYPOINTS:
        raise ValueError(f"hybrid: at most {MAX_WAYPOINTS} waypoints, got {len(p.waypoints_m)}")
    ranges = tuple(float(x) for x in p.waypoints_m) + (0.0,) * (MAX_WAYPOINTS + 1 - len(p.waypoints_m))
    horizon = max_horizon_s(float(ctx.n_radps), p.max_transfer_s, p.horizon_guard_rad)
    return HybridSettings(float(ctx.n_radps), *(float(x) for x in ctx.port_lvlh_m), *(float(x) for x in axis),
                          len(p.waypoints_m), ranges, p.waypoint_radius_m, p.approach_speed_mps,
                          replan_steps * ctx.dt_s, int(replan_steps), float(np.tan(np.radians(p.corridor_deg))),
                          p.corridor_min_halfwidth_m, p.keepout_radius_m + p.keepout_margin_m, p.keepout_speed_mps,
                          p.keepout_weight, p.path_time_s, p.path_weight, p.speed_gain_per_s, p.port_speed_mps,
                          p.approach_speed_mps * horizon, horizon, p.approach_speed_mps * (1.0 + p.leg_speed_margin),
                          min(p.leg_time_s, horizon), p.port_min_horizon_s)


def hybrid_record(v):
    """`HybridSettings` from `pack`'s array."""
    ranges = (v[8], v[9], v[10], v[11], v[12], v[13], v[14], v[15], v[16])
    return HybridSettings(v[0], v[1], v[2], v[3], v[4], v[5], v[6], int(v[7]), ranges, v[17], v[18], v[19],
                          int(v[20]), v[21], v[22], v[23], v[24], v[25], v[26], v[27], v[28], v[29], v[30], v[31],
                          v[32], v[33], v[34])


def hybrid_leg(s, rho, e0, e1, e2, leg):
    """The waypoint aimed at (`n_wp`: the port): where not started (`leg` < 0) the first waypoint inside the
    estimate's range, then past every waypoint the estimate has reached."""
    if leg < 0:
        leg = 0
        if rho != rho:  # (numpy's searchsorted puts a NaN last)
            leg = s.n_wp
        for j in range(s.n_wp):
            if s.ranges[j] >= rho - s.radius:
                leg = j + 1
    for _ in range(s.n_wp):
        x = s.ranges[leg]
        if leg < s.n_wp and norm(e0 - (s.port0 + x * s.u0), e1 - (s.port1 + x * s.u1),
                                 e2 - (s.port2 + x * s.u2)) < s.radius:
            leg += 1
    return leg


def hybrid_command(s, k_step, ok, e0, e1, e2, w0, w1, w2, leg):
    """The hybrid (`proxops.gnc.controllers.hybrid`): a speed-capped CW transfer to the waypoint aimed at (over at
    most `max_horizon`; one more than a leg away: to the axis point a leg ahead, `leg_aim`), blended
    by eq. (4) with the keep-out and path-keeping behaviours that fire, then the speed limit. Returns the command
    and the new waypoint index (`leg`, unchanged where not `ok`)."""
    if not ok:
        e0 = e1 = e2 = 0.0
    rho, l0, l1, l2 = split(s.port0, s.port1, s.port2, s.u0, s.u1, s.u2, e0, e1, e2)
    new_leg = hybrid_leg(s, rho, e0, e1, e2, leg)
    x = s.ranges[new_leg]
    c0, c1, c2 = s.port0 + x * s.u0, s.port1 + x * s.u1, s.port2 + x * s.u2
    dist = norm(e0 - c0, e1 - c1, e2 - c2)
    if dist > s.leg_m:  # far: a leg to the axis point a leg ahead
        p0, p1, p2 = leg_plan(s, s.replan, rho, l0, l1, l2, x, e0, e1, e2)
    else:
        # (to the port at least `port_horizon`, not the re-plan period: a bias in the dead-reckoned velocity parks
        # the plan that bias times its horizon off the port, outside the corridor, where keep-out pushes it away)
        shortest = s.port_horizon if new_leg >= s.n_wp else s.replan
        horizon = minimum(maximum(shortest, dist / s.approach), s.max_horizon)
        p0, p1, p2 = targeting(s.n, horizon, e0, e1, e2, c0, c1, c2)
    f = minimum(1.0, s.approach / maximum(norm(p0, p1, p2), 1e-300))
    p0, p1, p2 = p0 * f, p1 * f, p2 * f
    # the reactive layer: which safety behaviours fire, and the blend
    outside = norm(l0, l1, l2) > maximum(s.min_halfwidth, maximum(rho, 0.0) * s.tan_corridor)
    r_m = norm(e0, e1, e2)
    keepout = ok and outside and r_m < s.keepout_m
    path = ok and outside and new_leg >= 1
    w_ko = s.keepout_weight if keepout else 0.0
    w_path = s.path_weight if path else 0.0
    g = s.keepout_speed / maximum(r_m, 1e-300)
    k0, k1, k2 = g * e0, g * e1, g * e2
    plan_along = (p0 * s.u0 + p1 * s.u1) + p2 * s.u2
    ko_along = (k0 * s.u0 + k1 * s.u1) + k2 * s.u2
    along = (plan_along + w_ko * ko_along) / (1.0 + w_ko)
    den = (1.0 + w_ko) + w_path
    v0 = along * s.u0 + ((p0 - plan_along * s.u0) + w_ko * (k0 - ko_along * s.u0) + w_path * (-l0 / s.path_time)) / den
    v1 = along * s.u1 + ((p1 - plan_along * s.u1) + w_ko * (k1 - ko_along * s.u1) + w_path * (-l1 / s.path_time)) / den
    v2 = along * s.u2 + ((p2 - plan_along * s.u2) + w_ko * (k2 - ko_along * s.u2) + w_path * (-l2 / s.path_time)) / den
    limit = clip(s.speed_gain * norm(e0 - s.port0, e1 - s.port1, e2 - s.port2), s.port_speed, s.approach)
    speed = norm(v0, v1, v2)
    limited = ok and speed > limit * (1.0 + 1e-9)  # the plan's own cap at the approach speed is not a firing
    f = limit / maximum(speed, 1e-300) if limited else 1.0
    md = KEEPOUT if keepout else (PATH if path else (LIMIT if limited else (FINAL if new_leg >= s.n_wp else TRANSFER)))
    return v0 * f, v1 * f, v2 * f, (md if ok else 0), ok, s.replan_steps, (new_leg if ok else leg)


# ---- lqr

LQRSettings = namedtuple("LQRSettings", "port0 port1 port2 u0 u1 u2 rhs_x rhs_vy rhs_vx rhs_z period period_steps "
                                        "gain min_speed max_speed tan_corridor min_halfwidth error_limit "
                                        "integral_zone k_r k_v k_z")
"""The port and the docking axis, the CW acceleration's coefficients (``3 n^2``, ``2 n``, ``-2 n``, ``-n^2``), the
control period (s, and in steps), the reference speed's gain and limits, the corridor (tangent of its half-angle,
half-width at the port), the fed-back offset's limit, the integral's zone, and the gain's position, velocity and
integral blocks (row-major (3, 3) each, transposed: ``u_c = sum_j e_j k[3 j + c]``)."""


def lqr_settings(params, ctx, axis, period_steps, gain_t):
    """`LQRSettings` of `proxops.gnc.controllers.lqr.LQRParams` (`gain_t`: the gain's blocks, transposed)."""
    p, n = params, ctx.n_radps
    return LQRSettings(*(float(x) for x in ctx.port_lvlh_m), *(float(x) for x in axis), float(3.0 * n**2),
                       float(2.0 * n), float(-2.0 * n), float(-(n**2)), float(period_steps * ctx.dt_s),
                       int(period_steps), p.approach_gain_per_s, p.min_speed_mps, p.max_speed_mps,
                       float(np.tan(np.radians(p.corridor_deg))), p.corridor_min_halfwidth_m, p.error_limit_m,
                       p.integral_zone_m, *(tuple(float(x) for x in np.reshape(k, -1)) for k in gain_t))


def lqr_record(v):
    """`LQRSettings` from `pack`'s array."""
    k_r = (v[19], v[20], v[21], v[22], v[23], v[24], v[25], v[26], v[27])
    k_v = (v[28], v[29], v[30], v[31], v[32], v[33], v[34], v[35], v[36])
    k_z = (v[37], v[38], v[39], v[40], v[41], v[42], v[43], v[44], v[45])
    return LQRSettings(v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8], v[9], v[10], int(v[11]), v[12], v[13],
                       v[14], v[15], v[16], v[17], v[18], k_r, k_v, k_z)


def lqr_feedback(k_r, k_v, k_z, c, a0, a1, a2, b0, b1, b2, z0, z1, z2):
    """Component `c` of ``K [a, b, z]``, each block's row map summed in order, then the blocks."""
    ka = (a0 * k_r[c] + a1 * k_r[3 + c]) + a2 * k_r[6 + c]
    kb = (b0 * k_v[c] + b1 * k_v[3 + c]) + b2 * k_v[6 + c]
    kz = (z0 * k_z[c] + z1 * k_z[3 + c]) + z2 * k_z[6 + c]
    return (ka + kb) + kz


def lqr_command(s, k_step, ok, e0, e1, e2, w0, w1, w2, z0, z1, z2):
    """The corridor's LQR (`proxops.gnc.controllers.lqr`): the impulse ``u_ff - K [sat(e_r), e_v, z]`` on the
    estimated velocity, toward the reference on the docking axis nearest the estimate; returns the command and
    the new integrated position error `z` (integrated where `ok` near the axis)."""
    if not ok:
        e0 = e1 = e2 = 0.0
    rho, l0, l1, l2 = split(s.port0, s.port1, s.port2, s.u0, s.u1, s.u2, e0, e1, e2)
    speed = clip(s.gain * np.abs(rho), s.min_speed, s.max_speed)
    halfwidth = maximum(s.min_halfwidth, np.abs(rho) * s.tan_corridor)
    e_len = norm(l0, l1, l2)
    inside = clip(2.0 - e_len / halfwidth, 0.0, 1.0)  # 1 inside the corridor, 0 beyond twice its half-width
    k = -np.sign(rho) * speed * inside
    q0, q1, q2 = k * s.u0, k * s.u1, k * s.u2  # the reference velocity
    md = REGAIN if inside < 1.0 else (FINAL_CLOSING if speed <= s.min_speed else TRACKING)
    # feedforward: cancel the CW acceleration of the reference motion (at r - e_r) over the period
    f0 = -s.period * (s.rhs_x * (e0 - l0) + s.rhs_vy * q1)
    f1 = -s.period * (s.rhs_vx * q0)
    f2 = -s.period * (s.rhs_z * (e2 - l2))
    g = s.error_limit / maximum(e_len, s.error_limit)
    a0, a1, a2, b0, b1, b2 = l0 * g, l1 * g, l2 * g, w0 - q0, w1 - q1, w2 - q2
    d0 = w0 + (f0 - lqr_feedback(s.k_r, s.k_v, s.k_z, 0, a0, a1, a2, b0, b1, b2, z0, z1, z2))
    d1 = w1 + (f1 - lqr_feedback(s.k_r, s.k_v, s.k_z, 1, a0, a1, a2, b0, b1, b2, z0, z1, z2))
    d2 = w2 + (f2 - lqr_feedback(s.k_r, s.k_v, s.k_z, 2, a0, a1, a2, b0, b1, b2, z0, z1, z2))
    if ok and e_len < s.integral_zone:
        z0, z1, z2 = z0 + s.period * l0, z1 + s.period * l1, z2 + s.period * l2
    return d0, d1, d2, (md if ok else 0), ok, s.period_steps, z0, z1, z2
