"""The two convexifications of P3 (MODEL.md, "Trajectory per segment"), as plain numpy so tests can check them.

1. **Rate lower bound.**  The rate of eq. 3 depends on the position only through the squared horizontal distance
   ``s = ||q - w_g||^2``.  :func:`rate_bound_slopes` returns, for an expansion point ``s_k``, two slopes
   ``c_left <= c_right`` (both >= 0) such that the concave, piecewise-affine function

       f(s) = min( R(s_k) - c_right (s - s_k),  R(s_k) - c_left (s - s_k) )

   is ``<= R(s)`` for every ``s >= 0`` and equal to it at ``s_k``.  Since ``s(q)`` is convex in ``q`` and both
   slopes are non-negative, ``f(s(q))`` is concave in ``q``: a valid first-order (SCA) lower bound of the rate.
   Where ``R`` is convex in ``s`` (the suburban default, everywhere; checked in the tests) both slopes equal
   ``-R'(s_k)`` and ``f`` is the tangent of ref27.  Where it is not (the urban presets near a GBS, where the
   line-of-sight factor saturates), ``c_right`` is the steepest forward secant and ``c_left`` the flattest
   backward secant, measured on a dense grid, so the bound stays valid.

2. **Induced-power slack (Zeng 2019).**  The induced term of eq. 7 over a slot of length ``l`` and duration
   ``delta`` is ``Pi * w`` with ``w = delta * y`` and ``y^-2 = y^2 + v^2/v0^2``; in per-slot form
   ``delta^4 / w^2 = w^2 + l^2 / v0^2``.  The optimiser relaxes it to ``delta^4/w^2 <= w^2 + l^2/v0^2`` (tight at
   the optimum because ``w`` is minimised) and replaces the convex right side by its first-order expansion at the
   previous iterate.  :func:`induced_slack` gives the exact ``w``, the point of expansion.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..params import SystemParams
from ..physics.channel import rate_from_geometry

#: Forward secant grid: absolute steps in ``s`` [m^2], geometric from 1e-2 m^2 up to 5 km more horizontal range.
_FORWARD_ABS_M2 = np.geomspace(1e-2, 2.5e7, 1200)
#: Backward secant grid: ``s = s_k * frac`` for ``frac`` in [0, 1): uniform, plus geometric close to 1.
_BACKWARD_FRAC = np.unique(np.concatenate([np.linspace(0.0, 1.0, 600, endpoint=False),
                                           1.0 - np.geomspace(1e-6, 0.5, 100)]))
#: Relative margin on the secant slopes of the non-convex case.
_SLOPE_MARGIN = 1e-3
#: Range of ``s`` over which global convexity of ``R(s)`` is checked (0 to 20 km horizontal).
_CONVEXITY_GRID_M = np.concatenate([np.linspace(0.0, 2000.0, 20001), np.linspace(2000.0, 20000.0, 18001)[1:]])


def rate_of_squared_distance(s_m2: np.ndarray, params: SystemParams) -> np.ndarray:
    """Rate of eq. 3 [bit/s] as a function of the squared horizontal distance ``s = ||q - w||^2`` [m^2]."""
    return rate_from_geometry(np.sqrt(np.maximum(np.asarray(s_m2, dtype=float), 0.0)), params)


def rate_derivative(s_m2: np.ndarray, params: SystemParams) -> np.ndarray:
    """``dR/ds`` [bit/s per m^2] by a central difference with a relative step (``<= 0``: the rate falls with s)."""
    s = np.asarray(s_m2, dtype=float)
    h = np.maximum(1e-6 * s, 1e-3)
    lo = np.maximum(s - h, 0.0)
    return (rate_of_squared_distance(s + h, params) - rate_of_squared_distance(lo, params)) / (s + h - lo)


@lru_cache(maxsize=64)
def rate_is_convex_in_squared_distance(params: SystemParams) -> bool:
    """Whether ``R(s)`` is convex on ``s`` in [0, (20 km)^2] (second differences on a dense grid, relative tol 1e-9).

    True for the suburban default, false for the urban presets.  Where true, the tangent is a valid lower bound.
    """
    s = _CONVEXITY_GRID_M ** 2
    r = rate_of_squared_distance(s, params)
    # second divided differences on a non-uniform grid
    d1 = np.diff(r) / np.diff(s)
    d2 = np.diff(d1)
    return bool(np.all(d2 >= -1e-9 * np.abs(d1[:-1]).max()))


def rate_bound_slopes(s_k: np.ndarray, params: SystemParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(R(s_k), c_left, c_right)`` of the concave lower bound described in the module docstring.

    Shapes follow ``s_k``.  ``c_right >= -R'(s_k) >= c_left >= 0`` up to the grid; equality in the convex case.
    """
    s_k = np.asarray(s_k, dtype=float)
    r_k = rate_of_squared_distance(s_k, params)
    tangent = np.maximum(-rate_derivative(s_k, params), 0.0)
    if rate_is_convex_in_squared_distance(params):
        return r_k, tangent, tangent
    # forward secants: the steepest decline to any farther point bounds the right slope from below
    s_fwd = s_k[..., None] + _FORWARD_ABS_M2[1:]
    fwd = (r_k[..., None] - rate_of_squared_distance(s_fwd, params)) / _FORWARD_ABS_M2[1:]
    c_right = np.maximum(tangent, fwd.max(axis=-1))
    # backward secants: the flattest rise to any nearer point bounds the left slope from above
    s_bwd = s_k[..., None] * _BACKWARD_FRAC
    gap = s_k[..., None] - s_bwd
    with np.errstate(divide="ignore", invalid="ignore"):
        bwd = (rate_of_squared_distance(s_bwd, params) - r_k[..., None]) / gap
    bwd = np.where(gap > 0, bwd, np.inf)
    c_left = np.clip(np.minimum(tangent, bwd.min(axis=-1)), 0.0, None)
    c_left = np.minimum(c_left, c_right)
    # margin against the grid (secant maxima are flat, the grid misses them by < 1e-4 relative): lowers the
    # bound away from s_k, keeps it tight at s_k
    return r_k, c_left * (1 - _SLOPE_MARGIN), c_right * (1 + _SLOPE_MARGIN)


def rate_lower_bound(s_m2: np.ndarray, s_k: np.ndarray, params: SystemParams) -> np.ndarray:
    """Evaluate the concave surrogate ``f(s)`` expanded at ``s_k`` (broadcasting ``s`` against ``s_k``)."""
    r_k, c_left, c_right = rate_bound_slopes(s_k, params)
    ds = np.asarray(s_m2, dtype=float) - s_k
    return np.minimum(r_k - c_right * ds, r_k - c_left * ds)


def induced_slack(length_m: np.ndarray, duration_s: np.ndarray, params: SystemParams) -> np.ndarray:
    """Exact slack ``w = delta * y`` [s] of the induced-power term for a slot of length ``l`` and duration ``delta``.

    ``y = (sqrt(1 + v^4/(4 v0^4)) - v^2/(2 v0^2))^(1/2)`` with ``v = l / delta`` (eq. 7), written stably.
    """
    length = np.asarray(length_m, dtype=float)
    delta = np.asarray(duration_s, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(delta > 0, length / delta, 0.0)
    x = v ** 2 / (2.0 * params.v0_mps ** 2)
    return delta * np.sqrt(1.0 / (np.sqrt(1.0 + x ** 2) + x))
