"""What a step decides for one trial: divergence, the running diagnostics, capture, collision, the time limit,
and passive safety (whether the free drift from a state enters the keep-out sphere).

Outcome and collision codes are `proxops.sim.Outcome` and `Collision`'s: 0 running, 1 docked,
2 collision, 3 timeout, 4 diverged; collision 1 keep-out, 2 hard contact.
"""

from collections import namedtuple

import numpy as np

from proxops.models import cw, orbits

KERNELS = ("limits", "diverged", "track", "contact", "decide", "after_step", "chord_within", "drift_enters",
           "account", "passive_check")
"""The functions compiled code may call (`proxops.models.register`)."""

Limits = namedtuple("Limits", "cone_cos cone_range near_m capture_l1 capture_radius contact_max keepout max_steps "
                              "frozen every_step paper_capture port0 port1 port2 axis0 axis1 axis2 reach2 capture2 "
                              "keepout2 event_m safe_steps safe_every safe_range safe_h safe_r2")
"""A configuration's decisions (`limits` builds it): the approach cone's cosine and range, the `near_m` of
the speed diagnostic, the paper's L1 capture distance (< 0: none), the capture radius, the contact speed
limit, the keep-out radius (< 0: none), the time limit in steps; whether velocities are frozen (paper),
capture is tested at every step (physical) and by the L1 distance (paper); the port's and the docking
axis' components (numbers, not arrays: compiled code passes a record of numbers for free); and what follows: the square of the diagnostics' reach, the widened squares of the capture and
keep-out radii, and `event_m`, the distance beyond which nothing but the closest approach is decided; then passive
safety's: the free drift's length in prediction steps (0: not checked), the steps between checks, the distance
from the port within which nothing is checked, the prediction step, s, and the square of the radius of the sphere
about the CW origin the free drift must stay out of."""

def limits(values, flags, port, axis):
    """`Limits` from its first eight fields and passive safety's five (`values`, floats, in order), the next three
    (`flags`), the port and the axis (`proxops.sim.Model.decisions` builds `values` and `flags`)."""
    cone_cos, cone_range, near_m, capture_l1 = values[0], values[1], values[2], values[3]
    capture_radius, contact_max, keepout, max_steps = values[4], values[5], values[6], int(values[7])
    reach = max(near_m, cone_range)
    keepout2 = keepout * keepout * (1.0 + 1e-6) if keepout > 0.0 else -1.0
    return Limits(cone_cos, cone_range, near_m, capture_l1, capture_radius, contact_max, keepout, max_steps,
                  flags[0], flags[1], flags[2], port[0], port[1], port[2], axis[0], axis[1], axis[2], reach * reach,
                  capture_radius * capture_radius * (1.0 + 1e-6), keepout2, max(reach, capture_radius, capture_l1),
                  int(values[8]), int(values[9]), values[10], values[11], values[12] * values[12])


def diverged(r0, r1, r2, v0, v1, v2):
    """True where a component of the state is not finite (their sum first: one test for a finite state)."""
    if np.isfinite(((r0 + r1) + (r2 + v0)) + (v1 + v2)):
        return False
    return not (np.isfinite(r0) and np.isfinite(r1) and np.isfinite(r2) and np.isfinite(v0) and np.isfinite(v1)
                and np.isfinite(v2))


def track(lim, k, r0, r1, r2, v0, v1, v2, closest, closest_step, vmax, n_cone):
    """The diagnostics after the truth reached (r, v) at step `k`: the closest approach to the port and its
    step, the highest speed within `near_m` of the port, the steps inside the cone's range but outside it."""
    a0, a1, a2 = r0 - lim.port0, r1 - lim.port1, r2 - lim.port2
    d2 = (a0 * a0 + a1 * a1) + a2 * a2
    if d2 < closest * closest:
        closest, closest_step = np.sqrt(d2), k
    if d2 <= lim.reach2:
        d = np.sqrt(d2)
        if d <= lim.near_m:
            speed = np.sqrt((v0 * v0 + v1 * v1) + v2 * v2)
            if speed > vmax:
                vmax = speed
        along = (a0 * lim.axis0 + a1 * lim.axis1) + a2 * lim.axis2
        if d <= lim.cone_range and along < d * lim.cone_cos:
            n_cone += 1
    return closest, closest_step, vmax, n_cone


def contact(lim, r0, r1, r2, v0, v1, v2):
    """(outcome, collision) of the truth at (r, v) by the capture and collision tests alone: docked within
    the capture criteria, else a collision in the keep-out sphere or at the port too fast, else running.
    A square root only where its test can hold (above the widened squares, the root is surely above)."""
    a0, a1, a2 = r0 - lim.port0, r1 - lim.port1, r2 - lim.port2
    if lim.paper_capture:
        return (1 if (np.abs(a0) + np.abs(a1)) + np.abs(a2) < lim.capture_l1 else 0), 0
    d2 = (a0 * a0 + a1 * a1) + a2 * a2
    near = d2 <= lim.capture2 and np.sqrt(d2) <= lim.capture_radius
    rr = (r0 * r0 + r1 * r1) + r2 * r2
    keepout = rr < lim.keepout2 and np.sqrt(rr) < lim.keepout
    if not (near or keepout):
        return 0, 0
    if near and not np.sqrt((v0 * v0 + v1 * v1) + v2 * v2) > lim.contact_max:
        return 1, 0
    return 2, (1 if keepout else 2)


def decide(lim, k, due, r0, r1, r2, v0, v1, v2):
    """(outcome, collision) of a running trial after the step that reached step `k`: capture and collision
    (at every step, or where the controller is `due` at `k` with the paper's criteria), then the time limit."""
    out, why = 0, 0
    if lim.every_step or due:
        out, why = contact(lim, r0, r1, r2, v0, v1, v2)
    if out == 0 and k >= lim.max_steps:
        out = 3
    return out, why


def after_step(lim, k, due, finite_check, r0, r1, r2, v0, v1, v2, closest, closest_step, vmax, n_cone):
    """Everything decided after a running trial's step reached step `k`, in order: divergence (where
    `finite_check`: a non-finite state diverges, and nothing else is decided), the diagnostics, then capture,
    collision and the time limit. Returns (outcome, collision, closest, closest_step, vmax, n_cone)."""
    if finite_check and diverged(r0, r1, r2, v0, v1, v2):
        return 4, 0, closest, closest_step, vmax, n_cone
    closest, closest_step, vmax, n_cone = track(lim, k, r0, r1, r2, v0, v1, v2, closest, closest_step, vmax,
                                                n_cone)
    out, why = decide(lim, k, due, r0, r1, r2, v0, v1, v2)
    return out, why, closest, closest_step, vmax, n_cone


def chord_within(a0, a1, a2, b0, b1, b2, radius2):
    """True when the segment from a to b comes within the sphere about the CW origin of squared radius `radius2`."""
    d0, d1, d2 = b0 - a0, b1 - a1, b2 - a2
    dd = (d0 * d0 + d1 * d1) + d2 * d2
    s = 0.0
    if dd > 0.0:
        s = min(max(-((a0 * d0 + a1 * d1) + a2 * d2) / dd, 0.0), 1.0)
    c0, c1, c2 = a0 + s * d0, a1 + s * d1, a2 + s * d2
    return (c0 * c0 + c1 * c1) + c2 * c2 < radius2


def drift_enters(lim, orbit, m, t, p, r0, r1, r2, v0, v1, v2):
    """True when the free drift from (r, v), with no further burn, enters the sphere of passive safety within
    `lim.safe_steps` prediction steps: of the truth beyond CW where `orbit` (`orbits.propagate` with `m`, the
    truth's settings at the prediction step, from the target's state `t`), else of the CW map `p` over the
    prediction step. Each step's chord is tested (`chord_within`): between the steps' ends the path is taken as
    straight."""
    for _ in range(lim.safe_steps):
        if orbit:
            t, n0, n1, n2, u0, u1, u2 = orbits.propagate(m, t, r0, r1, r2, v0, v1, v2)
        else:
            n0, n1, n2, u0, u1, u2 = cw.propagate(p, False, r0, r1, r2, v0, v1, v2)
        if chord_within(r0, r1, r2, n0, n1, n2, lim.safe_r2):
            return True
        r0, r1, r2, v0, v1, v2 = n0, n1, n2, u0, u1, u2
    return False


def account(k, unsafe, since, count, first):
    """A trial's passive-safety record after a check at step `k` found its state `unsafe` or not: (the step its
    unsafe run began, -1 while safe; the steps of its closed unsafe runs; its first unsafe step, -1 before)."""
    if since >= 0:
        count += k - since
    if unsafe and first < 0:
        first = k
    return (k if unsafe else -1), count, first


def unsafe_steps(k, since, count):
    """The steps not passively safe of a trial at step `k` (numbers or whole columns): its closed runs, and the
    run under way."""
    return count + np.where(since >= 0, k - since, 0)


def passive_check(lim, k, orbit, m, t, p, r0, r1, r2, v0, v1, v2, since, count, first, due):
    """A trial's passive-safety record (since, count, first, the step its next check is due) after a controller's
    step `k`: within `lim.safe_range` of the port nothing is unsafe (the final approach: an unsafe run under way
    ends there); elsewhere, from step `due` on, the state's drift is checked (`drift_enters`), `account`ed, and
    the next check falls `lim.safe_every` steps later."""
    a0, a1, a2 = r0 - lim.port0, r1 - lim.port1, r2 - lim.port2
    near = (a0 * a0 + a1 * a1) + a2 * a2 <= lim.safe_range * lim.safe_range
    if not near and k < due:
        return since, count, first, due
    # (one call of `account`: numba's inliner mis-scopes a function inlined twice into one caller's branches)
    unsafe = False if near else drift_enters(lim, orbit, m, t, p, r0, r1, r2, v0, v1, v2)
    since, count, first = account(k, unsafe, since, count, first)
    return since, count, first, (due if near else k + lim.safe_every)
