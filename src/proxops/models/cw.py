"""The Clohessy-Wiltshire step of one trial: truth, and navigation's estimate, over one time step.

`p` is the (6, 6) state transition over one step, transposed for row vectors (``[r v] @ p``,
`proxops.cw.stm`). Each component is summed in a fixed order (position's three terms, then
velocity's), so a trial's bits never depend on its batch. No branch but `frozen`: the functions
also take whole columns (arrays) of a batch.
"""

KERNELS = ("position", "velocity", "propagate")
"""The functions compiled code may call (`proxops.models.register`)."""


def position(p, r0, r1, r2, v0, v1, v2):
    """The position after one step."""
    n0 = (r0 * p[0, 0] + r1 * p[1, 0] + r2 * p[2, 0]) + (v0 * p[3, 0] + v1 * p[4, 0] + v2 * p[5, 0])
    n1 = (r0 * p[0, 1] + r1 * p[1, 1] + r2 * p[2, 1]) + (v0 * p[3, 1] + v1 * p[4, 1] + v2 * p[5, 1])
    n2 = (r0 * p[0, 2] + r1 * p[1, 2] + r2 * p[2, 2]) + (v0 * p[3, 2] + v1 * p[4, 2] + v2 * p[5, 2])
    return n0, n1, n2


def velocity(p, r0, r1, r2, v0, v1, v2):
    """The velocity after one step."""
    u0 = (r0 * p[0, 3] + r1 * p[1, 3] + r2 * p[2, 3]) + (v0 * p[3, 3] + v1 * p[4, 3] + v2 * p[5, 3])
    u1 = (r0 * p[0, 4] + r1 * p[1, 4] + r2 * p[2, 4]) + (v0 * p[3, 4] + v1 * p[4, 4] + v2 * p[5, 4])
    u2 = (r0 * p[0, 5] + r1 * p[1, 5] + r2 * p[2, 5]) + (v0 * p[3, 5] + v1 * p[4, 5] + v2 * p[5, 5])
    return u0, u1, u2


def propagate(p, frozen, r0, r1, r2, v0, v1, v2):
    """Position and velocity after one step; `frozen` (the `paper` profile): the velocity held."""
    n0, n1, n2 = position(p, r0, r1, r2, v0, v1, v2)
    if frozen:
        return n0, n1, n2, v0, v1, v2
    u0, u1, u2 = velocity(p, r0, r1, r2, v0, v1, v2)
    return n0, n1, n2, u0, u1, u2
