"""The position estimators of one trial, one axis at a time (`proxops.gnc.estimators` states them)."""

KERNELS = ("hold_axis", "random_walk_start", "random_walk_predict", "random_walk_variance", "random_walk_update")
"""The functions compiled code may call (`proxops.models.register`)."""


def hold_axis(x, z, valid):
    """No filter: the latest valid measurement, the previous estimate where it dropped out."""
    return z if valid else x


def random_walk_start(x, p, z, first, p0):
    """The random-walk filter's prior: the first valid measurement `z` with variance `p0` (where `first`)."""
    return (z, p0) if first else (x, p)


def random_walk_predict(p, started, q):
    """The random walk's prediction of a started filter: ``P += Q``."""
    return p + q if started else p


def random_walk_variance(sigma, update, r, reported):
    """The variance of a measurement: the square of its stated `sigma` where the filter weighs by it
    (`reported`; 0 where it does not update), else the filter's fixed `r`."""
    if reported:
        s = sigma if update else 0.0
        return s * s
    return r


def random_walk_update(x, p, z, r, update):
    """The scalar update with a measurement `z` of variance `r` (where `update`): ``K = P / (P + R)``,
    ``x += K (z - x)``, ``P = (1 - K) P``."""
    k = p / (p + r)
    if update:
        return x + k * (z - x), (1.0 - k) * p
    return x, p
