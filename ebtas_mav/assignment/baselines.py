"""The paper's two baselines (Section IV) and plain k-means as a reference.

* ``region`` — the map (bounding box of points, GBSs, starts and ends) split into N equal blocks: 2 UAVs the
  upper and lower half, 4 the quadrants, other N a ``rows x cols`` grid with ``rows * cols = N`` and the
  columns the largest divisor of N not above ``sqrt(N)`` (a prime N gives horizontal strips).  Block k, counted
  from the top row, left to right, is flown by UAV k.  Counts are balanced only where the split breaks a rule:
  an empty block takes the nearest point a neighbour can spare, a block above ``c_max`` gives its points
  nearest to a block with room.
* ``shortest`` — the partition minimising the total straight-line open-path length of all UAVs from start to
  end (an mTSP), solved by LKH-3 (elkai) on the standard single-TSP transformation; see
  :func:`solve_open_mtsp`.  Every UAV visits at least one point (direct start->end edges are forbidden).
* ``kmeans`` — Lloyd's k-means on positions (k-means++ seeding, ``n_init`` runs, least inertia), then the
  same capacity repair as the region split.
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import AssignmentError
from ..scenario import Scenario
from .base import AssignmentStrategy, check_assignable, register, repair_groups
from .features import AssignmentFeatures


# ---------------------------------------------------------------------- region criterion
def grid_shape(n: int) -> tuple[int, int]:
    """``(rows, cols)`` of the region split: cols = the largest divisor of n with cols <= sqrt(n)."""
    cols = max(c for c in range(1, math.isqrt(n) + 1) if n % c == 0)
    return n // cols, cols


def map_extent(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Lower-left and upper-right corners of the box holding every point, GBS, start and end [m]."""
    xy = np.vstack([scenario.point_xy, scenario.gbs_xy] + [np.array([u.start, u.end]) for u in scenario.uavs])
    return xy.min(axis=0), xy.max(axis=0)


def region_cells(xy: np.ndarray, lo: np.ndarray, hi: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Block number of each point (top row first, left to right) and the distance of each point to each block
    ``(K, n)`` (0 inside)."""
    rows, cols = grid_shape(n)
    size = np.maximum(hi - lo, 1e-9)
    cw, ch = size[0] / cols, size[1] / rows
    col = np.clip(((xy[:, 0] - lo[0]) // cw).astype(int), 0, cols - 1)
    row_from_bottom = np.clip(((xy[:, 1] - lo[1]) // ch).astype(int), 0, rows - 1)
    labels = (rows - 1 - row_from_bottom) * cols + col
    g = np.arange(n)
    x0 = lo[0] + (g % cols) * cw
    y0 = lo[1] + (rows - 1 - g // cols) * ch
    dx = np.maximum(0, np.maximum(x0[None] - xy[:, :1], xy[:, :1] - (x0 + cw)[None]))
    dy = np.maximum(0, np.maximum(y0[None] - xy[:, 1:], xy[:, 1:] - (y0 + ch)[None]))
    return labels, np.hypot(dx, dy)


@register("region")
class RegionStrategy(AssignmentStrategy):
    """Region criterion: each UAV takes its block of the map (deterministic; ``seed`` has no effect)."""

    def _labels(self, scenario, features, c_max):
        lo, hi = map_extent(scenario)
        labels, dist = region_cells(scenario.point_xy, lo, hi, scenario.n_uavs)
        return repair_groups(labels, dist, c_max)

    def _uav_of_group(self, scenario, labels):
        return np.arange(scenario.n_uavs)


# ---------------------------------------------------------------------- k-means
def kmeans(xy: np.ndarray, n: int, rng: np.random.Generator, n_init: int = 10,
           max_iter: int = 100) -> tuple[np.ndarray, np.ndarray, float]:
    """Lloyd's algorithm with k-means++ seeding; the best of ``n_init`` runs: ``(labels, centres, inertia)``."""
    k = len(xy)
    best = (None, None, np.inf)
    for _ in range(n_init):
        centres = [xy[rng.integers(k)]]
        for _ in range(1, n):
            d2 = np.min(((xy[:, None, :] - np.array(centres)[None]) ** 2).sum(-1), axis=1)
            total = d2.sum()
            idx = rng.choice(k, p=d2 / total) if total > 0 else rng.integers(k)
            centres.append(xy[idx])
        c = np.array(centres, dtype=float)
        labels = np.full(k, -1)
        for _ in range(max_iter):
            d2 = ((xy[:, None, :] - c[None]) ** 2).sum(-1)
            new = np.argmin(d2, axis=1)
            for g in range(n):
                if not np.any(new == g):  # an empty cluster takes the point farthest from its centre
                    far = int(np.argmax(d2[np.arange(k), new]))
                    new[far] = g
            if np.array_equal(new, labels):
                break
            labels = new
            c = np.array([xy[labels == g].mean(axis=0) for g in range(n)])
        inertia = float(((xy - c[labels]) ** 2).sum())
        if inertia < best[2]:
            best = (labels.copy(), c, inertia)
    return best


@register("kmeans")
class KMeansStrategy(AssignmentStrategy):
    """Plain k-means on the positions (a reference), capacity repaired to ``1..c_max`` points per UAV."""

    def __init__(self, seed: int = 0, n_init: int = 10, neighbour_half_side_m: float | None = None):
        super().__init__(seed, neighbour_half_side_m)
        self.n_init = int(n_init)

    def _labels(self, scenario, features, c_max):
        xy = scenario.point_xy
        labels, centres, _ = kmeans(xy, scenario.n_uavs, np.random.default_rng(self.seed), self.n_init)
        cost = np.linalg.norm(xy[:, None, :] - centres[None], axis=-1)
        return repair_groups(labels, cost, c_max)


# ---------------------------------------------------------------------- shortest-distance criterion (mTSP)
#: elkai (LKH-3) reads integer weights and overflows above about 2e7 (SOLVERS.md); the forbidden weight is
#: scaled to this value and every real edge below it.
ELKAI_MAX_WEIGHT = 15_000_000


def open_path_length(path_xy: np.ndarray) -> float:
    """Length of a polyline ``(n, 2)`` [m]."""
    return float(np.linalg.norm(np.diff(path_xy, axis=0), axis=1).sum())


def solve_open_mtsp(xy: np.ndarray, starts: np.ndarray, ends: np.ndarray, runs: int = 10) -> list[list[int]]:
    """Open-path mTSP: N paths ``start_u -> points -> end_u`` visiting each point once, each at least one
    point, minimising the total straight-line length; returns the point indices of each UAV's path in order.

    Transformation to one asymmetric TSP over the points plus a start copy ``S_u`` and an end copy ``F_u`` per
    UAV: ``F_u -> S_{u+1}`` costs 0 and is the only edge out of ``F_u`` and into ``S_{u+1}``; ``S -> F``,
    ``S -> S``, ``F -> F`` and ``point -> S`` are forbidden (weight ``M`` above any feasible tour, so an
    optimal tour never uses one; a tour that does raises).  The tour's piece from ``S_u`` to some ``F_v`` is
    one UAV's path.  With a shared start the piece belongs to UAV v (its end), with a shared end to UAV u; if
    both starts and ends differ between UAVs the pairing cannot be forced and :class:`AssignmentError` is raised.
    """
    import elkai

    xy = np.asarray(xy, float)
    starts, ends = np.asarray(starts, float), np.asarray(ends, float)
    k, n = len(xy), len(starts)
    shared_start = np.allclose(starts, starts[0])
    shared_end = np.allclose(ends, ends[0])
    if not (shared_start or shared_end):
        raise AssignmentError("shortest-distance criterion: UAVs with different starts AND different ends are "
                              "not supported (the mTSP transformation cannot pair them)")
    size = k + 2 * n
    s0, f0 = k, k + n
    real = np.full((size, size), np.nan)
    real[:k, :k] = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    real[s0:f0, :k] = np.linalg.norm(starts[:, None] - xy[None], axis=-1)
    real[:k, f0:] = np.linalg.norm(xy[:, None] - ends[None], axis=-1)
    largest = float(np.nanmax(real)) if np.isfinite(np.nanmax(real)) else 1.0
    largest = max(largest, 1e-9)
    forbidden = ELKAI_MAX_WEIGHT
    scale = (forbidden - 1) / (largest * (k + 2 * n + 1))
    w = np.full((size, size), forbidden, dtype=np.int64)
    ok = ~np.isnan(real)
    w[ok] = np.rint(real[ok] * scale).astype(np.int64)
    for u in range(n):
        w[f0 + u, s0 + (u + 1) % n] = 0
    np.fill_diagonal(w, 0)
    tour = elkai.DistanceMatrix(w.tolist()).solve_tsp(runs=runs)[:-1]
    used = [w[a, b] for a, b in zip(tour, tour[1:] + tour[:1])]
    if max(used) >= forbidden:
        raise AssignmentError("shortest-distance criterion: the mTSP solver returned a tour through a forbidden "
                              "edge")
    first = tour.index(s0)
    tour = tour[first:] + tour[:first]
    paths: dict[int, list[int]] = {}
    current: list[int] = []
    start_u = None
    for node in tour:
        if s0 <= node < f0:
            start_u, current = node - s0, []
        elif node >= f0:
            owner = (node - f0) if shared_start else start_u
            paths[owner] = current
        else:
            current.append(node)
    return [paths[u] for u in range(n)]


def repair_path_capacity(paths: list[list[int]], xy: np.ndarray, starts: np.ndarray, ends: np.ndarray,
                         c_max: int) -> list[list[int]]:
    """Move points out of paths longer than ``c_max`` by least-cost removal and cheapest insertion into a path
    with room, one point at a time (a no-op when the mTSP optimum already respects ``c_max``)."""
    paths = [list(p) for p in paths]

    def nodes(u):
        return np.vstack([starts[u], xy[paths[u]].reshape(-1, 2), ends[u]])

    while True:
        over = [u for u, p in enumerate(paths) if len(p) > c_max]
        if not over:
            return paths
        best = None
        for u in over:
            pts = nodes(u)
            for pos in range(len(paths[u])):
                a, p, b = pts[pos], pts[pos + 1], pts[pos + 2]
                saving = np.linalg.norm(a - p) + np.linalg.norm(p - b) - np.linalg.norm(a - b)
                q = xy[paths[u][pos]]
                for v, path in enumerate(paths):
                    if v == u or len(path) >= c_max:
                        continue
                    tv = nodes(v)
                    ins = (np.linalg.norm(tv[:-1] - q, axis=1) + np.linalg.norm(tv[1:] - q, axis=1)
                           - np.linalg.norm(tv[1:] - tv[:-1], axis=1))
                    at = int(np.argmin(ins))
                    cost = ins[at] - saving
                    if best is None or cost < best[0]:
                        best = (cost, u, pos, v, at)
        _, u, pos, v, at = best
        paths[v].insert(at, paths[u].pop(pos))


@register("shortest")
class ShortestDistanceStrategy(AssignmentStrategy):
    """Shortest-distance criterion: the mTSP partition of least total straight-line path length.

    ``runs``: LKH-3 runs (elkai).  LKH's own seed is fixed, so the result is deterministic; ``seed`` has no
    further effect.  Groups above ``c_max`` are repaired by :func:`repair_path_capacity`.
    """

    def __init__(self, seed: int = 0, runs: int = 10, neighbour_half_side_m: float | None = None):
        super().__init__(seed, neighbour_half_side_m)
        self.runs = int(runs)

    def paths(self, scenario: Scenario, c_max: int | None = None) -> list[list[int]]:
        """Each UAV's point indices in path order (UAV order of the scenario)."""
        c_max = check_assignable(scenario, c_max)
        starts = np.array([u.start for u in scenario.uavs], float)
        ends = np.array([u.end for u in scenario.uavs], float)
        paths = solve_open_mtsp(scenario.point_xy, starts, ends, self.runs)
        return repair_path_capacity(paths, scenario.point_xy, starts, ends, c_max)

    def _labels(self, scenario, features: AssignmentFeatures, c_max):
        labels = np.empty(scenario.n_points, dtype=np.int64)
        for u, path in enumerate(self.paths(scenario, c_max)):
            labels[path] = u
        return labels

    def _uav_of_group(self, scenario, labels):
        return np.arange(scenario.n_uavs)
