"""Exact reference: the P1-optimal partition of a 2-UAV scenario by exhaustive search (K <= 20).

Every split into two non-empty groups of at most ``c_max`` points is scored with the same vectorised P1 as the
strategies (:func:`~ebtas_mav.assignment.objective.p1_of_labels`), in chunks.  P1 is symmetric in the two
groups, so point 0 stays in group 0 and only ``2^(K-1)`` masks are enumerated; the capacity filter removes
most of them (K = 20, c_max = 11: 260 338 of 524 288).  Tests and benchmarks use it to state EBTAS's gap.
"""
from __future__ import annotations

import numpy as np

from ..errors import AssignmentError
from ..scenario import Scenario
from .base import Assignment, check_assignable, match_groups_to_uavs
from .features import assignment_features
from .objective import p1_of_labels

#: Largest K the exhaustive search accepts.
MAX_POINTS = 20
_CHUNK = 1 << 15


def feasible_masks(k: int, c_max: int) -> np.ndarray:
    """Bit masks of group 1 (point 0 always in group 0) with both groups in ``1..c_max`` points."""
    masks = np.arange(1 << (k - 1), dtype=np.int64) << 1              # bit 0 (point 0) always clear
    ones = np.zeros(len(masks), dtype=np.int64)
    for b in range(1, k):
        ones += (masks >> b) & 1
    keep = (ones >= max(1, k - c_max)) & (ones <= min(c_max, k - 1))
    return masks[keep]


def exhaustive_two_groups(scenario: Scenario, c_max: int | None = None,
                          half_side_m: float | None = None) -> tuple[np.ndarray, float, int]:
    """``(labels, P1, candidates scored)`` of the P1-optimal 2-group partition (ties: the smallest mask)."""
    if scenario.n_uavs != 2:
        raise AssignmentError(f"exhaustive search is for 2 UAVs, scenario {scenario.name!r} has {scenario.n_uavs}")
    k = scenario.n_points
    if k > MAX_POINTS:
        raise AssignmentError(f"exhaustive search is for K <= {MAX_POINTS} cruise points, got {k}")
    cap = check_assignable(scenario, c_max)
    features = assignment_features(scenario, half_side_m)
    masks = feasible_masks(k, cap)
    bits = np.arange(k, dtype=np.int64)
    best_p, best_mask = np.inf, None
    for lo in range(0, len(masks), _CHUNK):
        chunk = masks[lo:lo + _CHUNK]
        labels = ((chunk[:, None] >> bits[None, :]) & 1).astype(np.int64)
        p = p1_of_labels(features, labels, 2)
        i = int(np.argmin(p))
        if p[i] < best_p:
            best_p, best_mask = float(p[i]), int(chunk[i])
    labels = (best_mask >> bits) & 1
    return labels.astype(np.int64), best_p, len(masks)


def exhaustive_assignment(scenario: Scenario, c_max: int | None = None) -> Assignment:
    """The P1-optimal partition as an :class:`Assignment` (strategy name ``"exhaustive"``)."""
    labels, p, _ = exhaustive_two_groups(scenario, c_max)
    uav_of_group = match_groups_to_uavs(scenario, scenario.point_xy, labels)
    ids = scenario.point_ids
    groups = {scenario.uavs[int(uav_of_group[g])].id: tuple(ids[i] for i in np.flatnonzero(labels == g))
              for g in range(2)}
    return Assignment("exhaustive", {u.id: groups[u.id] for u in scenario.uavs}, p)
