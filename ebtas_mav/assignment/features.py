"""Per-point features of the task assignment (paper Section III-A; MODEL.md, "Task assignment").

* ``D(i)`` — neighbour distance: the nearest point in each of the four axis directions (X+, X-, Y+, Y-) inside
  the ``2d x 2d`` square centred on point i, duplicates counted once, and ``D(i)`` the *mean* distance to that
  set (paper eq. 9 writes a sum, the text says average; MODEL.md takes the mean).  Inside a group the set is
  restricted to the group's own points (``S(i, A)``).  A point with no neighbour in its square gets ``D = d``
  (it is at least ``d`` away from every other point of its group), so isolating a point is never rewarded.
  "Nearest in direction X+" is the nearest (Euclidean) point with ``x_j > x_i`` inside the square; the four
  half-planes overlap, which is how one point can be the nearest in two directions (the paper's Fig. 2).
* ``Q(i)`` — the point's data volume; ``R(i)`` — the best-GBS rate at the point (eq. 3).

Before weighting, ``D``, ``Q`` and ``R`` are divided by their means over the whole point set (MODEL.md), with
``D``'s mean taken from the ungrouped ``D`` so that every partition is scored on the same scale.

Everything is vectorised over a batch of labellings, shape ``(M, K)``: the exhaustive search and the local
search score thousands of partitions per call.
"""
from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from ..errors import AssignmentError
from ..physics.channel import best_gbs_rate
from ..scenario import Scenario

#: Direction order of the candidate tables: X+, X-, Y+, Y-.
DIRECTIONS = ("X+", "X-", "Y+", "Y-")
#: Work per chunk of the batched neighbour search (elements of the (M, r, 4, w) comparison arrays).
_CHUNK_ELEMENTS = 8_000_000


@dataclass(frozen=True, eq=False)
class NeighbourTable:
    """For every point and each of the four axis directions, the other points inside its ``2d x 2d`` square,
    nearest first.

    ``cand[k, i, :]`` are point indices (padded with ``K``, a sentinel that never shares a label) and
    ``dist[k, i, :]`` their Euclidean distances [m] (padded with 0), for direction ``DIRECTIONS[k]``.
    ``near[i, :]`` are all points inside i's square (padded with ``K``); the square relation is symmetric, so
    these are also the points whose ``D`` can change when i changes group.
    """

    half_side_m: float
    cand: np.ndarray
    dist: np.ndarray
    near: np.ndarray

    @property
    def n_points(self) -> int:
        return self.near.shape[0]

    @cached_property
    def cand_by_point(self) -> np.ndarray:
        """``cand`` as ``(K + 1, 4, w)`` int32, with a padding row ``K`` of sentinels."""
        c = np.transpose(self.cand, (1, 0, 2)).astype(np.int32)
        return np.concatenate([c, np.full((1,) + c.shape[1:], self.n_points, dtype=np.int32)])

    @cached_property
    def dist_by_point(self) -> np.ndarray:
        """``dist`` as ``(K + 1, 4, w)``, with a padding row of zeros."""
        d = np.transpose(self.dist, (1, 0, 2))
        return np.concatenate([d, np.zeros((1,) + d.shape[1:])])


def default_half_side(scenario: Scenario) -> float:
    """``d = factor * L / sqrt(K)`` with ``L`` the map side (MODEL.md; factor 2 by default)."""
    return scenario.params.neighbour_d_factor * scenario.map_side_m / math.sqrt(scenario.n_points)


def neighbour_table(xy: np.ndarray, half_side_m: float, no_fly=None) -> NeighbourTable:
    """Build the direction-wise candidate lists of every point within the square ``|dx| <= d, |dy| <= d``.

    With ``no_fly`` (:class:`~ebtas_mav.nofly.NoFlyMap`), the distance of a pair whose straight line touches a
    zone is the length of the shortest path around it (the square stays geometric)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    k = len(xy)
    if not (half_side_m > 0 and math.isfinite(half_side_m)):
        raise AssignmentError(f"neighbour square half side d must be > 0 and finite, got {half_side_m!r}")
    pairs = cKDTree(xy).query_pairs(half_side_m, p=np.inf, output_type="ndarray") if k > 1 \
        else np.empty((0, 2), dtype=int)
    i = np.concatenate([pairs[:, 0], pairs[:, 1]]).astype(np.int64)
    j = np.concatenate([pairs[:, 1], pairs[:, 0]]).astype(np.int64)
    delta = xy[j] - xy[i]
    dist = np.hypot(delta[:, 0], delta[:, 1])
    if no_fly and len(i):
        dist = no_fly.path_lengths(xy[i], xy[j])
    in_direction = (delta[:, 0] > 0, delta[:, 0] < 0, delta[:, 1] > 0, delta[:, 1] < 0)

    def padded(sel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ii, jj, dd = i[sel], j[sel], dist[sel]
        order = np.lexsort((jj, dd, ii))  # by point, then distance, ties by index (deterministic)
        ii, jj, dd = ii[order], jj[order], dd[order]
        start = np.searchsorted(ii, np.arange(k))
        rank = np.arange(len(ii)) - start[ii]
        width = int(rank.max()) + 1 if len(ii) else 1
        c = np.full((k, width), k, dtype=np.int64)
        d = np.zeros((k, width))
        c[ii, rank] = jj
        d[ii, rank] = dd
        return c, d

    tables = [padded(sel) for sel in in_direction]
    width = max(t[0].shape[1] for t in tables)
    cand = np.full((4, k, width), k, dtype=np.int64)
    dd = np.zeros((4, k, width))
    for n, (c, d) in enumerate(tables):
        cand[n, :, :c.shape[1]] = c
        dd[n, :, :d.shape[1]] = d
    near, _ = padded(np.ones(len(i), dtype=bool))
    return NeighbourTable(float(half_side_m), cand, dd, near)


def neighbour_distance(table: NeighbourTable, labels: np.ndarray, rows: np.ndarray | None = None,
                       row_labels: np.ndarray | None = None) -> np.ndarray:
    """``D(i)`` [m] for each labelling (MODEL.md, "Task assignment"): the mean distance to the nearest point of
    the same group in each axis direction inside the square, ``d`` when there is none.

    ``labels``: shape ``(K,)`` or ``(M, K)`` of group numbers (any integers; all equal = the ungrouped ``D``).
    ``rows``: optional ``(M, r)`` point indices to evaluate per labelling (``K`` = a padding row, returns 0);
    by default every point.  ``row_labels``: optional ``(M, r)`` group of each evaluated row in place of its
    own label ("D of point i if it were in group g").  Returns shape ``(K,)``, ``(M, K)`` or ``(M, r)``.
    """
    labels = np.asarray(labels)
    single = labels.ndim == 1
    lab = labels.reshape(1, -1) if single else labels
    m, k = lab.shape
    if k != table.n_points:
        raise AssignmentError(f"labelling has {k} points, the neighbour table {table.n_points}")
    if rows is None:
        rows = np.broadcast_to(np.arange(k), (m, k))
    rows = np.asarray(rows)
    width = table.cand.shape[2]
    chunk = max(1, _CHUNK_ELEMENTS // max(1, rows.shape[1] * width * 4))
    out = np.empty(rows.shape)
    for lo in range(0, m, chunk):
        own = None if row_labels is None else np.asarray(row_labels)[lo:lo + chunk]
        out[lo:lo + chunk] = _neighbour_distance_chunk(table, lab[lo:lo + chunk], rows[lo:lo + chunk], own)
    return out[0] if single else out


def _neighbour_distance_chunk(table: NeighbourTable, lab: np.ndarray, rows: np.ndarray,
                              own: np.ndarray | None) -> np.ndarray:
    m, k = lab.shape
    nothing = np.iinfo(np.int32).min
    # labels extended by a sentinel column that matches nothing (padding candidates and padding rows)
    ext = np.empty((m, k + 1), dtype=np.int32)
    ext[:, :k] = lab
    ext[:, k] = nothing
    own = np.take_along_axis(ext, rows, axis=1) if own is None else own.astype(np.int32)  # (m, r)
    own = np.where(rows == k, nothing + 1, own)                          # padding rows match nothing either
    c = table.cand_by_point[rows]                                        # (m, r, 4, w)
    same = ext.ravel()[c + (np.arange(m) * (k + 1))[:, None, None, None]] == own[..., None, None]
    first = np.argmax(same, axis=3)                                      # (m, r, 4)
    found = np.take_along_axis(same, first[..., None], axis=3)[..., 0]
    nearest = np.where(found, np.take_along_axis(c, first[..., None], axis=3)[..., 0], k)
    nearest_d = np.where(found, table.dist_by_point[rows[..., None], np.arange(4), first], 0.0)
    # duplicates (one point nearest in two directions) count once
    order = np.argsort(nearest, axis=2, kind="stable")
    js = np.take_along_axis(nearest, order, axis=2)
    ds = np.take_along_axis(nearest_d, order, axis=2)
    keep = js < k
    keep[..., 1:] &= js[..., 1:] != js[..., :-1]
    count = keep.sum(axis=2)
    total = (ds * keep).sum(axis=2)
    d = np.where(count > 0, total / np.maximum(count, 1), table.half_side_m)
    return np.where(rows == k, 0.0, d)


def _mean_or_one(values: np.ndarray) -> float:
    mean = float(np.mean(values)) if len(values) else 0.0
    return mean if mean > 0 else 1.0


@dataclass(frozen=True, eq=False)
class AssignmentFeatures:
    """Everything P1 and the strategies need about one scenario's points (MODEL.md, "Task assignment").

    ``q_norm = Q / mean(Q)``, ``r_norm = R / mean(R)``; ``d_scale`` is the mean of the ungrouped ``D`` [m]
    (divide ``D`` by it).  ``weights = (psi, v, w)`` of P1, ``variance_weights = (m, n)`` of eq. 17.
    """

    xy: np.ndarray
    q_bits: np.ndarray
    rate_bps: np.ndarray
    q_norm: np.ndarray
    r_norm: np.ndarray
    d_scale: float
    table: NeighbourTable
    weights: tuple[float, float, float]
    variance_weights: tuple[float, float]

    @property
    def n_points(self) -> int:
        return len(self.q_bits)

    def d_norm(self, labels: np.ndarray) -> np.ndarray:
        """Normalised group-restricted ``D`` for a labelling (or a batch)."""
        return neighbour_distance(self.table, labels) / self.d_scale


_CACHE: "weakref.WeakKeyDictionary[Scenario, dict[float, AssignmentFeatures]]" = weakref.WeakKeyDictionary()


def assignment_features(scenario: Scenario, half_side_m: float | None = None) -> AssignmentFeatures:
    """The features of a scenario (cached per scenario object and square size)."""
    d = default_half_side(scenario) if half_side_m is None else float(half_side_m)
    per_scenario = _CACHE.setdefault(scenario, {})
    if d in per_scenario:
        return per_scenario[d]
    p = scenario.params
    xy = scenario.point_xy
    table = neighbour_table(xy, d, getattr(scenario, "no_fly_map", None))
    rate, _ = best_gbs_rate(xy, scenario.gbs_xy, p)
    d_all = neighbour_distance(table, np.zeros(len(xy), dtype=np.int64))
    q = scenario.q_bits
    feats = AssignmentFeatures(
        xy=xy, q_bits=q, rate_bps=rate, q_norm=q / _mean_or_one(q), r_norm=rate / _mean_or_one(rate),
        d_scale=_mean_or_one(d_all), table=table, weights=(p.weight_psi, p.weight_v, p.weight_w),
        variance_weights=(p.weight_m, p.weight_n))
    per_scenario[d] = feats
    return feats
