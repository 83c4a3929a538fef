"""The force laws of the bending simulation, in one place.

Every function is elementwise and uses only arithmetic and numpy ufuncs, so
the same source serves the vectorised numpy path (arrays with a leading batch
axis) and the compiled kernel (numba compiles them on scalars where it calls
them; ``register_jitable`` leaves them ordinary Python functions otherwise).
Characteristic tables are indexed on their first axis (``xs[k]``): a (K,)
vector in the kernel, a (K, N, ...) array in the numpy path.
"""

from __future__ import annotations

import numpy as np

try:  # plain Python functions that numba may also compile where the kernel calls them
    from numba.extending import register_jitable as _jitable
except ImportError:  # pragma: no cover

    def _jitable(func):
        return func


@_jitable
def pwl_slopes(xs, ys, n):
    """Segment slopes of the table (K, ...): computed once per design, not per step."""
    slopes = np.empty_like(xs)
    x0 = 0.0 * xs[0]
    y0 = 0.0 * ys[0]
    for k in range(n):
        slopes[k] = (ys[k] - y0) / (xs[k] - x0)
        x0 = xs[k]
        y0 = ys[k]
    return slopes


@_jitable
def pwl_segment(acc, x, x0, x1, slope):
    """``acc`` plus the share of x in the segment [x0, x1] of a table, times its slope.

    :func:`pwl_with_slopes` is the sum of these over the table's segments in order,
    then :func:`pwl_extension`; the compiled kernel sums them the same way for a
    whole block of designs at once. A zero-width segment (x0 = x1) adds 0.
    """
    return acc + slope * np.minimum(np.maximum(x - x0, 0.0), x1 - x0)


@_jitable
def pwl_extension(acc, x, x_last, slope):
    """``acc`` plus the last slope continued beyond the table's last point ``x_last``."""
    return acc + slope * np.maximum(x - x_last, 0.0)


@_jitable
def pwl_with_slopes(x, xs, slopes, n):
    """:func:`pwl` from the table's abscissae and precomputed :func:`pwl_slopes`."""
    acc = 0.0 * x
    x0 = 0.0 * xs[0]
    slope = 0.0 * x
    for k in range(n):
        slope = slopes[k]
        acc = pwl_segment(acc, x, x0, xs[k], slope)
        x0 = xs[k]
    return pwl_extension(acc, x, x0, slope)


@_jitable
def pwl(x, xs, ys, n):
    """Piecewise-linear function through (0, 0) and (xs[k], ys[k]) for x >= 0.

    Written as a sum of clipped ramps, which needs no search and no branches;
    beyond the last point the last slope continues (as MADYMO extrapolates).
    """
    return pwl_with_slopes(x, xs, pwl_slopes(xs, ys, n), n)


@_jitable
def pwl_energy_segment(acc, x, x0, x1, slope):
    """``acc`` plus the energy of the segment [x0, x1] of slope ``slope`` up to x.

    :func:`pwl_energy` sums these in order, then :func:`pwl_energy_extension`. A
    zero-width segment of slope 0 adds 0.
    """
    dx = x1 - x0
    c = np.minimum(np.maximum(x - x0, 0.0), dx)
    return acc + slope * (0.5 * c * c + dx * np.maximum(x - x1, 0.0))


@_jitable
def pwl_energy_extension(acc, x, x_last, slope):
    """``acc`` plus the energy of the last slope continued beyond ``x_last``."""
    e = np.maximum(x - x_last, 0.0)
    return acc + 0.5 * slope * e * e


@_jitable
def pwl_energy(x, xs, ys, n):
    """Integral of :func:`pwl` from 0 to x >= 0 (stored elastic energy)."""
    acc = 0.0 * x
    x0 = 0.0
    y0 = 0.0
    slope = 0.0 * x
    for k in range(n):
        slope = (ys[k] - y0) / (xs[k] - x0)
        acc = pwl_energy_segment(acc, x, x0, xs[k], slope)
        x0 = xs[k]
        y0 = ys[k]
    return pwl_energy_extension(acc, x, x0, slope)


@_jitable
def pwl_odd(x, xs, ys, n):
    """Loading function mirrored through the origin for negative arguments."""
    return np.sign(x) * pwl(np.abs(x), xs, ys, n)


@_jitable
def pwl_odd_with_slopes(x, xs, slopes, n):
    """:func:`pwl_odd` with precomputed slopes."""
    return np.sign(x) * pwl_with_slopes(np.abs(x), xs, slopes, n)


@_jitable
def pwl_odd_energy(x, xs, ys, n):
    """Elastic energy of :func:`pwl_odd` at x."""
    return pwl_energy(np.abs(x), xs, ys, n)


@_jitable
def damping_torque(rate, c, rate_limit, exponent):
    """Restraint damping torque.

    Linear ``c * rate`` up to ``|rate| = rate_limit``; above it the paper's
    full-scale law, ``c * rate_limit * (|rate| / rate_limit) ** exponent``, which
    is continuous at the knee and limits rate sensitivity (Carter and Hayes bone
    strength ~ strain rate ** 0.06). ``rate_limit = inf`` gives the pure linear
    damping used in the bending simulations.
    """
    r = np.abs(rate)
    return (
        np.sign(rate) * c * np.minimum(r, rate_limit) * np.maximum(r / rate_limit, 1.0) ** exponent
    )


@_jitable
def damping_slope(rate, c, rate_limit, exponent):
    """d(:func:`damping_torque`)/d(rate): ``c`` up to the knee, the power law's slope above."""
    # arithmetic, not np.where, so that numba compiles it for scalars; rate_limit = inf
    # gives (0 -> 1) ** (e - 1) = 1 and the linear slope
    above = np.abs(rate) > rate_limit
    power = exponent * np.maximum(np.abs(rate) / rate_limit, 1.0) ** (exponent - 1.0)
    return c * (1.0 + above * (power - 1.0))


def restraint_torque(phi, phi_rate, xs, slopes, n, c, rate_limit, exponent):
    """Cardan restraint torque ``f_el(phi) + f_damp(phi_rate)`` (elastic, damping).

    ``slopes`` are :func:`pwl_slopes` of the loading table (xs, ys).
    """
    return pwl_odd_with_slopes(phi, xs, slopes, n), damping_torque(
        phi_rate, c, rate_limit, exponent
    )


@_jitable
def contact_elastic_force(penetration, xs, slopes, n, area):
    """Elastic normal force of one facet: stress(penetration) x facet area (0 when clear).

    ``xs``/``slopes`` are the contact characteristic (the skin's, or the rig's pad) and
    its :func:`pwl_slopes`; penetration is radial, from the impactor's axis.
    """
    return pwl_with_slopes(np.maximum(penetration, 0.0), xs, slopes, n) * area


@_jitable
def contact_normal_force(elastic, penetration, rate, damping, area):
    """Total normal force of a facet: elastic plus ``damping x area x penetration rate``.

    Contact damping is a stress per unit penetration rate (Pa s/m). The facet only
    pushes, so the total is clipped at zero and vanishes when the facet is clear.
    """
    return (penetration > 0.0) * np.maximum(elastic + damping * area * rate, 0.0)


@_jitable
def friction_force(slip, normal, mu, v_reg):
    """Regularised Coulomb friction opposing ``slip``: ``-mu N s / sqrt(s^2 + v_reg^2)``.

    The smooth law replaces the sticking/slipping switch by a steep viscous zone of
    width ``v_reg`` around zero slip, so an explicit step stays stable.
    """
    return -mu * normal * slip / np.sqrt(slip * slip + v_reg * v_reg)


@_jitable
def support_normal_force(depth, rate, stiffness, damping, bilateral):
    """Support reaction along the loading axis: a stiff spring-damper.

    A roller on its plate only pushes (unilateral, ``depth`` its penetration); a pivot
    pin holds both ways (bilateral, ``depth`` its displacement from rest).
    """
    if bilateral:
        return stiffness * depth + damping * rate
    return (depth > 0.0) * np.maximum(stiffness * depth + damping * rate, 0.0)


@_jitable
def support_elastic_energy(depth, stiffness, bilateral):
    """Energy stored in a support's normal spring."""
    if bilateral:
        return 0.5 * stiffness * depth * depth
    d = np.maximum(depth, 0.0)
    return 0.5 * stiffness * d * d


@_jitable
def axial_spring_force(x, rate, stiffness, damping, gap):
    """Axial force of a pinned pivot or an axial stop: acts beyond ``gap`` of free travel."""
    excess = np.maximum(np.abs(x) - gap, 0.0)
    engaged = np.abs(x) > gap
    return -(stiffness * np.sign(x) * excess + engaged * damping * rate)


@_jitable
def axial_spring_energy(x, stiffness, gap):
    """Energy stored in an axial spring (see :func:`axial_spring_force`)."""
    excess = np.maximum(np.abs(x) - gap, 0.0)
    return 0.5 * stiffness * excess * excess
