"""Open asymmetric Hamiltonian paths with a fixed start and end (problem P2's combinatorial core).

:func:`solve_open_path` is the one entry point: given a weight matrix ``W`` (n, n) — any non-negative floats,
``inf`` for a forbidden edge, the diagonal ignored — it returns the node order ``[start, ..., end]`` visiting
every node once with the least total weight it can find:

* **exact** Held–Karp dynamic programming (:func:`held_karp_open_path`) when at most
  :data:`EXACT_MAX_INNER` nodes lie between the ends — vectorised over subsets, under 0.01 s at 13, 0.1 s at 16;
* beyond that, **LKH-3** through ``elkai`` (:func:`lkh_open_path`, one run) on an integer-scaled copy of ``W``
  with the open path turned into a tour (edge end -> start free, every other edge out of the end or into the
  start penalised), then polished on the exact float weights by asymmetric-aware Or-opt and 2-opt
  (:func:`improve_open_path`).

The choice is by measurement (``benchmarks/routing.py``, paper-like W, median of 5 seeds): this pipeline was the
best of itself, elkai with 10 runs and OR-Tools guided local search (2 s) at n = 10, 20, 50 and 200 (worst seed
+0.002 % at 200) in 0.04 s at n = 50 and 0.7 s at n = 200; our plain Or-opt/2-opt descent alone is +0.5 to +0.9 %
(worst +1.4 %), OR-Tools +0.3 % at 50 and +1.0 % at 200 after its full 2 s, elkai with 10 runs ties but takes
0.2 s at 50 and 6 s at 200.
"""
from __future__ import annotations

import numpy as np

#: Largest number of nodes strictly between start and end solved exactly (Held–Karp).
EXACT_MAX_INNER = 13
#: Every integer weight handed to LKH stays below this (LKH overflows at about 2.2e7; SOLVERS.md).
LKH_WEIGHT_LIMIT = 10_000_000
#: LKH runs per solve (each run is a full Lin–Kernighan search from a new initial tour).
LKH_RUNS = 1

METHODS = ("auto", "exact", "lkh", "local")


def path_cost(weights: np.ndarray, path: list[int] | np.ndarray) -> float:
    """Total weight of consecutive edges of ``path`` (``inf`` if it uses a forbidden edge)."""
    p = np.asarray(path, dtype=int)
    if len(p) < 2:
        return 0.0
    return float(np.asarray(weights, dtype=float)[p[:-1], p[1:]].sum())


def _check(weights: np.ndarray, start: int, end: int) -> tuple[np.ndarray, int, int]:
    w = np.asarray(weights, dtype=float)
    if w.ndim != 2 or w.shape[0] != w.shape[1]:
        raise ValueError(f"weights must be a square matrix, got shape {w.shape}")
    n = w.shape[0]
    if n < 2:
        raise ValueError(f"an open path needs a start and an end: {n} node(s) given")
    for name, value in (("start", start), ("end", end)):
        if not -n <= int(value) < n:
            raise ValueError(f"{name} {value} is not a node index of a {n}-node matrix")
    start, end = int(start) % n, int(end) % n
    if start == end:
        raise ValueError(f"start and end must differ (both {start})")
    off = ~np.eye(n, dtype=bool)
    if np.isnan(w[off]).any() or (w[off] < 0).any():
        raise ValueError("weights must be >= 0 (inf for a forbidden edge), not NaN or negative")
    return w, start, end


def _inner_nodes(n: int, start: int, end: int) -> np.ndarray:
    return np.array([i for i in range(n) if i not in (start, end)], dtype=int)


def _no_path(w: np.ndarray, path: list[int]) -> ValueError:
    bad = [(a, b) for a, b in zip(path[:-1], path[1:]) if not np.isfinite(w[a, b])]
    return ValueError(f"no open path of finite weight exists through all {len(w)} nodes "
                      f"(the best path found uses forbidden edges {bad[:5]})")


# ------------------------------------------------------------------------------------------ exact
def held_karp_open_path(weights: np.ndarray, start: int = 0, end: int = -1) -> list[int]:
    """Exact least-weight open path start -> (every other node) -> end by Held–Karp DP, O(2^m m^2), m inner nodes.

    ``cost[S, j]`` = least weight from ``start`` through the inner-node set ``S`` ending at ``j in S``;
    ``cost[S, j] = min_i cost[S - {j}, i] + W[i, j]``, evaluated layer by layer of ``|S|``, all ``S`` of a layer
    and all ``i`` at once.
    """
    w, start, end = _check(weights, start, end)
    inner = _inner_nodes(len(w), start, end)
    m = len(inner)
    if m == 0:
        path = [start, end]
    else:
        if m > 20:
            raise ValueError(f"Held–Karp with {m} inner nodes would need {2 ** m * m:,} states; use the heuristic")
        inner_w = w[np.ix_(inner, inner)].copy()
        np.fill_diagonal(inner_w, np.inf)
        full = 1 << m
        cost = np.full((full, m), np.inf)
        parent = np.full((full, m), -1, dtype=np.int8)
        singles = 1 << np.arange(m)
        cost[singles, np.arange(m)] = w[start, inner]
        masks = np.arange(full)
        popcount = np.bitwise_count(masks)
        for size in range(2, m + 1):
            layer = masks[popcount == size]
            for j in range(m):
                sel = layer[(layer >> j) & 1 == 1]
                cand = cost[sel ^ (1 << j)] + inner_w[:, j][None, :]
                best = np.argmin(cand, axis=1)
                cost[sel, j] = cand[np.arange(len(sel)), best]
                parent[sel, j] = best
        total = cost[full - 1] + w[inner, end]
        j = int(np.argmin(total))
        if not np.isfinite(total[j]):
            raise ValueError(f"no open path of finite weight exists through all {len(w)} nodes")
        order = []
        mask = full - 1
        while j >= 0:
            order.append(int(inner[j]))
            prev = int(parent[mask, j])
            mask ^= 1 << j
            j = prev if mask else -1
        path = [start] + order[::-1] + [end]
    if not np.isfinite(path_cost(w, path)):
        raise _no_path(w, path)
    return path


# ------------------------------------------------------------------------------------------ local search
def _finite_big(w: np.ndarray) -> np.ndarray:
    """``w`` with ``inf`` replaced by a finite weight larger than any path of finite edges."""
    n = len(w)
    off = ~np.eye(n, dtype=bool)
    finite = w[off & np.isfinite(w)]
    big = (finite.max() if finite.size else 1.0) * n * 4.0 + 1.0
    out = np.where(np.isfinite(w), w, big)
    np.fill_diagonal(out, 0.0)
    return out


def nearest_neighbour_path(weights: np.ndarray, start: int = 0, end: int = -1) -> list[int]:
    """Greedy path: from ``start`` always to the cheapest unvisited inner node, then to ``end``."""
    w, start, end = _check(weights, start, end)
    left = set(_inner_nodes(len(w), start, end).tolist())
    path = [start]
    while left:
        cand = sorted(left)
        nxt = cand[int(np.argmin(w[path[-1], cand]))]
        path.append(nxt)
        left.remove(nxt)
    return path + [end]


def improve_open_path(weights: np.ndarray, path: list[int], max_iter: int = 100_000) -> list[int]:
    """Best-improvement descent with asymmetric-aware moves until no move improves (ends stay fixed).

    Moves, each evaluated for every position at once:

    * **Or-opt**: move a segment of 1–3 consecutive inner nodes elsewhere, in its own or reversed orientation;
    * **2-opt**: reverse a stretch ``p[i..k]``; with asymmetric weights the reversed stretch's inner edges change
      too, and are costed through prefix sums of the forward and the backward edge weights.
    """
    w = _finite_big(np.asarray(weights, dtype=float))
    p = np.asarray(path, dtype=int).copy()
    n = len(p)
    if n <= 3:
        return p.tolist()
    eps = 1e-12 * max(1.0, float(np.abs(w).max()))
    for _ in range(max_iter):
        best_delta, best_move = -eps, None
        # ---- 2-opt: reverse p[i..k], 1 <= i < k <= n-2
        fwd = w[p[:-1], p[1:]]                    # edge u: p[u] -> p[u+1]
        bwd = w[p[1:], p[:-1]].copy()             # edge u reversed
        bwd[0] = bwd[-1] = 0.0                    # never inside a reversed stretch; keeps prefix sums exact
        f_pre = np.concatenate([[0.0], np.cumsum(fwd)])
        b_pre = np.concatenate([[0.0], np.cumsum(bwd)])
        i = np.arange(1, n - 1)[:, None]
        k = np.arange(1, n - 1)[None, :]
        valid = k > i
        ii, kk = np.broadcast_arrays(i, k)
        delta = (w[p[ii - 1], p[kk]] + w[p[ii], p[np.minimum(kk + 1, n - 1)]]
                 - fwd[ii - 1] - fwd[np.minimum(kk, n - 2)]
                 + (b_pre[kk] - b_pre[ii]) - (f_pre[kk] - f_pre[ii]))
        delta = np.where(valid, delta, np.inf)
        a = np.unravel_index(np.argmin(delta), delta.shape)
        if delta[a] < best_delta:
            best_delta, best_move = float(delta[a]), ("2opt", int(ii[a]), int(kk[a]))
        # ---- Or-opt: segment p[i..i+l-1] moved between p[j] and p[j+1]
        for length in (1, 2, 3):
            if n - 2 < length + 1:
                break
            i = np.arange(1, n - length)[:, None]            # segment start, segment inside 1..n-2
            last = i + length - 1
            j = np.arange(0, n - 1)[None, :]                 # insert after p[j]
            ii, jj = np.broadcast_arrays(i, j)
            ll = last + 0 * jj
            valid = (jj < ii - 1) | (jj > ll)
            removed = fwd[ii - 1] + fwd[ll] - w[p[ii - 1], p[np.minimum(ll + 1, n - 1)]]
            inner_fwd = f_pre[ll] - f_pre[ii]
            inner_bwd = sum(w[p[np.minimum(ii + t + 1, n - 1)], p[ii + t]] for t in range(length - 1)) \
                if length > 1 else 0.0
            jn = np.minimum(jj + 1, n - 1)
            add_keep = w[p[jj], p[ii]] + w[p[ll], p[jn]] - fwd[jj]
            add_flip = w[p[jj], p[ll]] + w[p[ii], p[jn]] - fwd[jj] + (inner_bwd - inner_fwd)
            for flip, added in ((False, add_keep), (True, add_flip)):
                if flip and length == 1:
                    continue
                delta = np.where(valid, added - removed, np.inf)
                a = np.unravel_index(np.argmin(delta), delta.shape)
                if delta[a] < best_delta:
                    best_delta, best_move = float(delta[a]), ("oropt", int(ii[a]), length, int(jj[a]), flip)
        if best_move is None:
            break
        if best_move[0] == "2opt":
            _, i0, k0 = best_move
            p[i0:k0 + 1] = p[i0:k0 + 1][::-1]
        else:
            _, i0, length, j0, flip = best_move
            seg = p[i0:i0 + length]
            seg = seg[::-1] if flip else seg
            rest = np.concatenate([p[:i0], p[i0 + length:]])
            at = j0 + 1 if j0 < i0 else j0 + 1 - length
            p = np.concatenate([rest[:at], seg, rest[at:]])
    return p.tolist()


def local_search_open_path(weights: np.ndarray, start: int = 0, end: int = -1) -> list[int]:
    """Nearest-neighbour start improved by :func:`improve_open_path` (the plain heuristic, for comparison)."""
    w, start, end = _check(weights, start, end)
    return improve_open_path(w, nearest_neighbour_path(w, start, end))


# ------------------------------------------------------------------------------------------ LKH-3
def lkh_open_path(weights: np.ndarray, start: int = 0, end: int = -1, runs: int = LKH_RUNS,
                  polish: bool = True) -> list[int]:
    """Open path by LKH-3 (``elkai``), then (``polish``) Or-opt/2-opt on the float weights.

    The open path is the tour of an ATSP in which ``end -> start`` costs 0 and every other edge out of ``end``
    or into ``start`` — and every forbidden edge — costs ``C``, 1.5 times the nearest-neighbour path (so any tour
    that pays ``C`` is worse than the best path); should LKH still return one, the plain descent's path is used.  LKH reads integers: weights are scaled so that ``C`` maps to
    :data:`LKH_WEIGHT_LIMIT` (see SOLVERS.md on elkai's integer input and overflow).
    """
    import elkai

    w, start, end = _check(weights, start, end)
    n = len(w)
    if n - 2 <= 1:
        return held_karp_open_path(w, start, end)
    greedy = nearest_neighbour_path(w, start, end)
    upper = path_cost(w, greedy)
    if not np.isfinite(upper):
        off = ~np.eye(n, dtype=bool)
        finite = w[off & np.isfinite(w)]
        upper = float(finite.max()) * n if finite.size else 1.0
    penalty = 1.5 * upper if upper > 0 else 1.0
    tour_w = np.where(np.isfinite(w), w, penalty)
    tour_w[end, :] = penalty
    tour_w[:, start] = penalty
    tour_w[end, start] = 0.0
    np.fill_diagonal(tour_w, 0.0)
    scale = LKH_WEIGHT_LIMIT / penalty
    matrix = np.rint(tour_w * scale).astype(np.int64).tolist()
    tour = elkai.DistanceMatrix(matrix).solve_tsp(runs=runs)[:-1]
    pos = tour.index(start)
    path = tour[pos:] + tour[:pos]
    if path[-1] != end or len(path) != n or not np.isfinite(path_cost(w, path)):
        path = improve_open_path(w, greedy)     # LKH paid a penalty edge: fall back on the plain descent
    elif polish:
        path = improve_open_path(w, path)
    if not np.isfinite(path_cost(w, path)):
        raise _no_path(w, path)
    return [int(x) for x in path]


# ------------------------------------------------------------------------------------------ entry point
def solve_open_path(weights: np.ndarray, start: int = 0, end: int = -1, method: str = "auto") -> list[int]:
    """Least-weight open path ``[start, ..., end]`` through every node of the asymmetric matrix ``weights``.

    ``method``: ``"auto"`` (exact up to :data:`EXACT_MAX_INNER` inner nodes, LKH-3 + polish beyond),
    ``"exact"``, ``"lkh"`` or ``"local"`` (nearest neighbour + Or-opt/2-opt).  Raises ``ValueError`` for a
    malformed matrix or when no path of finite weight exists.
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    w, start, end = _check(weights, start, end)
    inner = len(w) - 2
    if method == "exact" or (method == "auto" and inner <= EXACT_MAX_INNER):
        return held_karp_open_path(w, start, end)
    if method == "local":
        path = local_search_open_path(w, start, end)
        if not np.isfinite(path_cost(w, path)):
            raise _no_path(w, path)
        return path
    return lkh_open_path(w, start, end)
