"""Path discretisation of a leg (MODEL.md, "Trajectory per segment"; ref27 Section IV).

A leg from ``start`` to ``end`` becomes ``n`` slots: waypoints ``q[0..n]`` with both ends fixed and slot
durations ``delta[n]``, each slot no longer than ``Delta_max``.  The slot count grows with the leg's length and,
when the straight flight cannot process the leg's data, with the detour it may need.  The initial path is the
straight line at the reference speed ``min(V_mr, V_max)`` — or, when the straight line touches a no-fly zone,
the shortest path around the zones (:meth:`ebtas_mav.nofly.NoFlyMap.detour`) with a waypoint at each of its
corners and its pieces cut into slots of about equal length (:func:`polyline_path`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import SystemParams
from ..physics.channel import rate_per_gbs
from ..physics.propulsion import reference_speed
from .options import TrajectoryOptions

#: Slot counts a leg is rounded up to when ``quantise_slots`` is set (legs of one size share a compiled problem).
SLOT_LADDER = (4, 5, 6, 8, 10, 12, 14, 16, 20, 24, 28, 32, 40, 48, 56, 64, 80, 96, 112, 128, 160, 192, 256)


@dataclass(frozen=True, eq=False)
class Discretisation:
    """The slots of one leg and its starting point: the straight line at ``speed_mps``."""

    start_xy: np.ndarray
    end_xy: np.ndarray
    n_slots: int
    delta_max_m: float
    gbs_indices: np.ndarray       #: (G,) indices into the scenario's GBS array, nearest to the leg first
    waypoints: np.ndarray         #: (n+1, 2) initial path
    durations: np.ndarray         #: (n,) initial durations [s]
    speed_mps: float
    detour: np.ndarray | None = None  #: (k, 2) the path around no-fly zones the start follows, if any

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.end_xy - self.start_xy))


def point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Horizontal distance [m] from each of ``points`` (P, 2) to the segment ``a``-``b``."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    ab = b - a
    denom = float(ab @ ab)
    t = np.zeros(len(points)) if denom == 0 else np.clip((points - a) @ ab / denom, 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def nearest_gbs(start_xy: np.ndarray, end_xy: np.ndarray, gbs_xy: np.ndarray, count: int) -> np.ndarray:
    """Indices of the ``count`` GBSs nearest to the segment (ties broken by index), nearest first."""
    gbs_xy = np.asarray(gbs_xy, dtype=float).reshape(-1, 2)
    if len(gbs_xy) == 0:
        return np.zeros(0, dtype=int)
    dist = point_segment_distance(gbs_xy, start_xy, end_xy)
    return np.argsort(dist, kind="stable")[:count].astype(int)


def straight_line_capacity_bits(waypoints: np.ndarray, durations: np.ndarray, gbs_xy: np.ndarray,
                                params: SystemParams) -> float:
    """Bits a path can process with every slot's time used: on board at ``f_U/C_U`` plus the best GBS per slot.

    The offload per slot is ``delta * min(best rate at the slot's worse end, f_g/C_U)`` — the estimate of
    MODEL.md's ``Qhat`` used to decide whether a leg needs room for a detour.
    """
    total_time = float(np.sum(durations))
    onboard = params.uav_bits_per_s_max * total_time
    if len(gbs_xy) == 0:
        return onboard
    rates = rate_per_gbs(waypoints, gbs_xy, params)                 # (n+1, G)
    slot_rate = np.minimum(rates[:-1], rates[1:]).max(axis=1)      # best GBS, worse end of the slot
    offload = np.minimum(slot_rate, params.gbs_bits_per_s_max) @ durations
    return float(onboard + offload)


def slot_count(path_budget_m: float, straight_m: float, delta_max_m: float, options: TrajectoryOptions) -> int:
    """Slots for a path of up to ``path_budget_m``: ``ceil(budget / (slot_fill * Delta_max))``, clamped to
    ``[min_slots, max_slots]`` and rounded up the ladder — but never fewer than the straight line needs
    (``ceil(straight / Delta_max)``), whatever ``max_slots`` says."""
    n = math.ceil(path_budget_m / (options.slot_fill * delta_max_m) - 1e-9)
    n = min(max(n, options.min_slots), options.max_slots)
    if options.quantise_slots:
        n = min(next((k for k in SLOT_LADDER if k >= n), n), options.max_slots)
    return int(max(n, math.ceil(straight_m / delta_max_m - 1e-9), 1))


def polyline_slots(pieces_m: np.ndarray, n_slots: int, delta_max_m: float) -> np.ndarray:
    """Slots per piece of a polyline: at least one and ``ceil(piece / Delta_max)`` each, the rest given one at a
    time to the piece with the longest slots.  The total is ``max(n_slots, sum of the minimums)``."""
    pieces = np.asarray(pieces_m, dtype=float)
    count = np.maximum(1, np.ceil(pieces / delta_max_m - 1e-9)).astype(int)
    for _ in range(max(0, n_slots - int(count.sum()))):
        count[int(np.argmax(pieces / count))] += 1
    return count


def polyline_path(polyline: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Waypoints along ``polyline`` (k, 2) with ``counts[i]`` equal slots on piece i; every corner is a waypoint,
    the ends exact."""
    parts = [polyline[:1]]
    for i, c in enumerate(counts):
        t = np.linspace(0.0, 1.0, int(c) + 1)[1:, None]
        parts.append((1.0 - t) * polyline[i] + t * polyline[i + 1])
    path = np.vstack(parts)
    path[0], path[-1] = polyline[0], polyline[-1]
    return path


def straight_path(start_xy: np.ndarray, end_xy: np.ndarray, n_slots: int) -> np.ndarray:
    """``n_slots + 1`` equally spaced waypoints from ``start`` to ``end`` (ends exact)."""
    t = np.linspace(0.0, 1.0, n_slots + 1)[:, None]
    path = (1.0 - t) * start_xy + t * end_xy
    path[0], path[-1] = start_xy, end_xy
    return path


def discretise(start_xy: np.ndarray, end_xy: np.ndarray, q_bits: float, gbs_xy: np.ndarray,
               params: SystemParams, options: TrajectoryOptions, no_fly=None) -> Discretisation:
    """Slots, GBS subset and the straight-line start of one leg (see the module docstring); around the zones of
    ``no_fly`` (a :class:`~ebtas_mav.nofly.NoFlyMap`) when the straight line touches one."""
    start_xy = np.asarray(start_xy, dtype=float).reshape(2)
    end_xy = np.asarray(end_xy, dtype=float).reshape(2)
    gbs_xy = np.asarray(gbs_xy, dtype=float).reshape(-1, 2)
    delta_max = options.delta_max_m if options.delta_max_m is not None else params.delta_max_m
    count = options.max_gbs if options.max_gbs is not None else params.gbs_per_slot
    speed = reference_speed(params)
    if no_fly and bool(no_fly.blocked(start_xy, end_xy)):
        return _discretise_detour(start_xy, end_xy, q_bits, gbs_xy, params, options, no_fly, delta_max, count,
                                  speed)
    indices = nearest_gbs(start_xy, end_xy, gbs_xy, count)
    length = float(np.linalg.norm(end_xy - start_xy))

    def initial(n: int) -> tuple[np.ndarray, np.ndarray]:
        path = straight_path(start_xy, end_xy, n)
        return path, np.full(n, length / n / speed)

    budget = length
    n = slot_count(budget, length, delta_max, options)
    path, durations = initial(n)
    if options.detour and q_bits > 0 and len(indices):
        if straight_line_capacity_bits(path, durations, gbs_xy[indices], params) < q_bits:
            closest = float(point_segment_distance(gbs_xy[indices[:1]], start_xy, end_xy)[0])
            budget = length + 2.0 * closest
            n = slot_count(budget, length, delta_max, options)
            path, durations = initial(n)
    return Discretisation(start_xy=start_xy, end_xy=end_xy, n_slots=n, delta_max_m=delta_max,
                          gbs_indices=indices, waypoints=path, durations=durations, speed_mps=speed)


def _discretise_detour(start_xy, end_xy, q_bits, gbs_xy, params, options, no_fly, delta_max, count, speed
                       ) -> Discretisation:
    """:func:`discretise` for a leg whose straight line touches a no-fly zone: start on the detour."""
    poly = no_fly.detour(start_xy, end_xy)
    pieces = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    keep = np.concatenate([[True], pieces > 1e-9])
    keep[-1] = True
    poly = poly[keep]
    pieces = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    length = float(pieces.sum())
    if len(gbs_xy):
        dist = np.min([point_segment_distance(gbs_xy, poly[i], poly[i + 1]) for i in range(len(pieces))], axis=0)
        indices = np.argsort(dist, kind="stable")[:count].astype(int)
    else:
        dist, indices = np.zeros(0), np.zeros(0, dtype=int)

    def initial(n: int) -> tuple[int, np.ndarray, np.ndarray]:
        counts = polyline_slots(pieces, n, delta_max)
        if counts.sum() > n and options.quantise_slots:   # corners need more slots: next size up the ladder
            counts = polyline_slots(pieces, next((k for k in SLOT_LADDER if k >= counts.sum()), counts.sum()),
                                    delta_max)
        path = polyline_path(poly, counts)
        return int(counts.sum()), path, np.linalg.norm(np.diff(path, axis=0), axis=1) / speed

    n, path, durations = initial(slot_count(length, length, delta_max, options))
    if options.detour and q_bits > 0 and len(indices):
        if straight_line_capacity_bits(path, durations, gbs_xy[indices], params) < q_bits:
            n, path, durations = initial(slot_count(length + 2.0 * float(dist[indices[0]]), length, delta_max,
                                                    options))
    return Discretisation(start_xy=start_xy, end_xy=end_xy, n_slots=n, delta_max_m=delta_max,
                          gbs_indices=indices, waypoints=path, durations=durations, speed_mps=speed, detour=poly)
