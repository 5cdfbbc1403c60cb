"""Edge weights of the hybrid time-energy open TSP (paper Section III-B, eq. of ``W``; MODEL.md, "Visit order").

For nodes ``i -> j`` of the directed graph (start ``s_I``, the UAV's cruise points, end ``s_F``):

    W(i, j) = Q_i * E_ij / Q_ij,      Q_ij = min(Qhat_ij, Q_i),

with ``E_ij = P(v_ref) L_ij / v_ref`` the energy of the straight flight at the reference speed
``v_ref = min(V_mr, V_max)`` and ``Qhat_ij = rbar_ij L_ij / v_ref`` the bits processable on it (on board plus
best-GBS offload with the GBS compute cap, the integral of :mod:`ebtas_mav.routing.estimate`).  Substituting,

    W(i, j) = max(E_ij, Q_i P(v_ref) / rbar_ij) = P(v_ref) * max(L_ij / v_ref, Q_i / rbar_ij),

i.e. the reference power times the leg time of :func:`~ebtas_mav.routing.estimate.estimate_straight_legs`:
``W = E`` when the straight flight suffices and grows with the time the data needs when it falls short.  This
form is also the continuous extension to ``L = 0`` and to ``Q_i = 0`` (``W = E``), where the literal ratio is
``0/0``.  Edges into the start and out of the end are ``inf`` (ref27), as is the diagonal.
"""
from __future__ import annotations

import numpy as np

from ..params import DEFAULT_PARAMS, SystemParams
from ..physics.propulsion import propulsion_power, reference_speed
from .estimate import mean_processing_rate


def pairwise_lengths(node_xy: np.ndarray, no_fly=None) -> np.ndarray:
    """Straight-line distance between every pair of nodes, shape (n, n) [m]; with ``no_fly``, the length of the
    shortest path around the zones where the line touches one."""
    xy = np.asarray(node_xy, dtype=float).reshape(-1, 2)
    if no_fly:
        return no_fly.path_lengths(xy[:, None, :], xy[None, :, :])
    return np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=-1)


def hybrid_weights(node_xy: np.ndarray, q_bits: np.ndarray, gbs_xy: np.ndarray,
                   params: SystemParams = DEFAULT_PARAMS, start: int | None = 0,
                   end: int | None = -1, no_fly=None) -> np.ndarray:
    """The matrix ``W`` (n, n) [J] over all ordered pairs of ``node_xy`` (n, 2), vectorised.

    ``q_bits[i]`` is the data captured at node ``i`` (0 for the start and the end).  Column ``start`` and row
    ``end`` are set to ``inf`` (no edge into the start, none out of the end); pass ``None`` to keep them.
    With ``no_fly`` (:class:`~ebtas_mav.nofly.NoFlyMap`), a pair whose line touches a zone is flown around it
    (its length and ``rbar`` are the detour's, :mod:`ebtas_mav.routing.estimate`).
    """
    xy = np.asarray(node_xy, dtype=float).reshape(-1, 2)
    q = np.asarray(q_bits, dtype=float).reshape(-1)
    n = len(xy)
    if q.shape != (n,):
        raise ValueError(f"q_bits has {q.size} entries for {n} nodes")
    if np.any(q < 0) or not np.all(np.isfinite(q)):
        raise ValueError("q_bits must be finite and >= 0")
    v_ref = reference_speed(params)
    rbar = mean_processing_rate(xy[:, None, :], xy[None, :, :], gbs_xy, params, no_fly=no_fly)
    length = pairwise_lengths(xy, no_fly)
    with np.errstate(divide="ignore", invalid="ignore"):
        data_time = np.where(q[:, None] > 0, q[:, None] / rbar, 0.0)
    return weights_from_leg_times(np.maximum(length / v_ref, data_time), params, start, end)


def weights_from_leg_times(leg_time_s: np.ndarray, params: SystemParams = DEFAULT_PARAMS, start: int | None = 0,
                           end: int | None = -1) -> np.ndarray:
    """``W = P(v_ref) * T`` (n, n) [J] from the straight-leg times ``T = max(L / v_ref, Q / rbar)`` of every
    ordered pair (module docstring), with the diagonal, column ``start`` and row ``end`` set to ``inf``.

    The planner calls this with the times of its leg matrices
    (:func:`~ebtas_mav.routing.estimate.estimate_straight_legs`), which hold the same ``T``.
    """
    weights = float(propulsion_power(reference_speed(params), params)) * np.array(leg_time_s, dtype=float)
    np.fill_diagonal(weights, np.inf)
    if start is not None:
        weights[:, start] = np.inf
    if end is not None:
        weights[end, :] = np.inf
    return weights
