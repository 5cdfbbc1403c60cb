"""The P1 objective of the task assignment (paper Section III-A; MODEL.md, "Task assignment").

For two groups A, B the paper writes ``||D^T C||_1 + ||E (Y^T C O)||_1`` with ``Y = (D, Q, R)``,
``E = diag(psi, v, w)``, ``O = [1, -1]^T``: the total neighbour distance of both groups plus the weighted
absolute differences of the groups' D-, Q- and R-sums.  For N groups (Algorithm 1, line 15) the difference
term is the mean over all ``N(N-1)/2`` pairs of groups; the total distance term stays a total.  ``D`` is the
group-restricted neighbour distance ``S(i, A)``; ``D``, ``Q`` and ``R`` are normalised by their means first.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from ..errors import AssignmentError
from ..scenario import Scenario
from .features import AssignmentFeatures, assignment_features


def mean_pairwise_abs_difference(sums: np.ndarray) -> np.ndarray:
    """Mean of ``|s_g - s_h|`` over all pairs ``g < h`` along the last axis (0 for a single group).

    Uses the sorted identity ``sum_{g<h} |s_g - s_h| = sum_k (2k - N + 1) s_(k)`` (k from 0, ascending order).
    """
    s = np.sort(np.asarray(sums, dtype=float), axis=-1)
    n = s.shape[-1]
    if n < 2:
        return np.zeros(s.shape[:-1])
    coeff = 2 * np.arange(n) - n + 1
    return (s * coeff).sum(axis=-1) / (n * (n - 1) / 2)


def group_sums(values: np.ndarray, labels: np.ndarray, n_groups: int) -> np.ndarray:
    """``sum_{i in g} values[..., i]`` per group: labels ``(M, K)``, values ``(K,)`` or ``(M, K)`` -> ``(M, N)``."""
    labels = np.atleast_2d(labels)
    m, k = labels.shape
    vals = np.broadcast_to(values, (m, k))
    idx = labels + n_groups * np.arange(m)[:, None]
    return np.bincount(idx.ravel(), weights=vals.ravel(), minlength=m * n_groups).reshape(m, n_groups)


def p1_from_sums(sum_d: np.ndarray, sum_q: np.ndarray, sum_r: np.ndarray,
                 weights: Sequence[float]) -> np.ndarray:
    """P1 from per-group sums of normalised D, Q, R (shape ``(..., N)``): total D plus weighted mean pair gaps."""
    psi, v, w = weights
    return (np.sum(sum_d, axis=-1) + psi * mean_pairwise_abs_difference(sum_d)
            + v * mean_pairwise_abs_difference(sum_q) + w * mean_pairwise_abs_difference(sum_r))


def p1_of_labels(features: AssignmentFeatures, labels: np.ndarray, n_groups: int) -> np.ndarray:
    """P1 of one labelling ``(K,)`` (returns a float array of shape ``()``) or a batch ``(M, K)`` -> ``(M,)``.

    ``labels[i]`` in ``0..n_groups-1`` is the group of point i; groups may be empty (sums 0).
    """
    labels = np.asarray(labels)
    single = labels.ndim == 1
    lab = np.atleast_2d(labels)
    d = features.d_norm(lab)
    out = p1_from_sums(group_sums(d, lab, n_groups), group_sums(features.q_norm, lab, n_groups),
                       group_sums(features.r_norm, lab, n_groups), features.weights)
    return out[0] if single else out


def labels_from_groups(scenario: Scenario, groups: Mapping[str, Sequence[str]]) -> np.ndarray:
    """Group number of every cruise point (groups numbered in the mapping's order); checks that every point
    is assigned exactly once and names the offending point otherwise."""
    labels = np.full(scenario.n_points, -1, dtype=np.int64)
    owner: dict[int, str] = {}
    for g, (uav_id, point_ids) in enumerate(groups.items()):
        for pid in point_ids:
            i = scenario.point_index(pid)
            if labels[i] >= 0:
                raise AssignmentError(f"cruise point {pid!r} is assigned twice (to {owner[i]!r} and {uav_id!r})")
            labels[i] = g
            owner[i] = uav_id
    missing = [scenario.point_ids[i] for i in np.flatnonzero(labels < 0)]
    if missing:
        raise AssignmentError(f"{len(missing)} cruise point(s) not assigned to any UAV: "
                              f"{', '.join(map(repr, missing[:5]))}{' ...' if len(missing) > 5 else ''}")
    return labels


def p1_objective(scenario: Scenario, groups: Mapping[str, Sequence[str]],
                 half_side_m: float | None = None) -> float:
    """P1 (MODEL.md, "Task assignment") of a partition ``{uav id: point ids}`` with any number of groups."""
    labels = labels_from_groups(scenario, groups)
    return float(p1_of_labels(assignment_features(scenario, half_side_m), labels, len(groups)))
