"""Local search on P1: single-point moves and pairwise swaps, each step taking the best exact improvement.

This is the project's addition on top of Algorithm 1 (the paper stops at the k-means-style loop): Algorithm 1's
variance distance groups *similar* points, so it does not by itself balance the groups' total volume and rate;
a few P1-decreasing moves afterwards close most of the gap to the exhaustive optimum (``benchmarks/assignment.py``
measures both).  It never breaks the capacity ``c_max`` and never empties a group.

Each step ranks every candidate by a cheap estimate (exact Q and R sums, each point's D carried along
unchanged), then scores the best ``candidates`` of them exactly: a move changes ``D`` only for the moved points
and the points inside their ``2d x 2d`` squares, so the exact P1 after a move needs only those rows.
"""
from __future__ import annotations

import numpy as np

from .features import AssignmentFeatures, neighbour_distance
from .objective import group_sums, mean_pairwise_abs_difference, p1_from_sums, p1_of_labels

#: Rank every swap when K is at most this; above it, swaps are the pairs among the points of the best moves.
ALL_SWAPS_MAX_POINTS = 80
#: Size of that pool of points on large instances.
SWAP_POOL_POINTS = 48


def _sum_abs_distance(values: np.ndarray):
    """``v -> sum_h |v - values[h]|`` for arrays of v, by sorting and prefix sums (O(log N) per v)."""
    s = np.sort(values)
    prefix = np.concatenate([[0.0], np.cumsum(s)])
    total, n = prefix[-1], len(s)

    def far(v: np.ndarray) -> np.ndarray:
        below = np.searchsorted(s, v, side="right")
        return v * (2 * below - n) - 2 * prefix[below] + total

    return far


class P1LocalSearch:
    """Best-improvement descent on P1 over moves ``i -> g`` and swaps ``i <-> j``, within ``1..c_max`` per group."""

    def __init__(self, features: AssignmentFeatures, n_groups: int, c_max: int, candidates: int = 128,
                 max_steps: int | None = None):
        self.f = features
        self.n = n_groups
        self.c_max = c_max
        self.candidates = max(1, int(candidates))
        self.max_steps = max_steps
        k = features.n_points
        self.k = k
        near = features.table.near
        self.near = np.vstack([near, np.full((1, near.shape[1]), k)])          # row K = padding
        self.x = np.column_stack([np.zeros(k), features.q_norm, features.r_norm])  # D column filled per state

    # ------------------------------------------------------------------ public
    def run(self, labels: np.ndarray) -> tuple[np.ndarray, float, int]:
        """Descend from ``labels``; return ``(labels, P1, steps taken)``."""
        labels = np.array(labels, dtype=np.int64)
        d_point = self.f.d_norm(labels)
        d_self = self._self_distance(labels, np.arange(self.k))
        p = float(p1_of_labels(self.f, labels, self.n))
        limit = self.max_steps if self.max_steps is not None else 4 * self.k
        steps = 0
        while steps < limit:
            sizes = np.bincount(labels, minlength=self.n)
            x = self.x.copy()
            x[:, 0] = d_point
            sums = np.column_stack([group_sums(x[:, c], labels, self.n)[0] for c in range(3)])  # (N, 3)
            changed, new_labels = self._ranked_candidates(labels, sizes, x, sums, d_self)
            if len(changed) == 0:
                break
            p_new, rows, d_rows = self._exact(labels, d_point, sums, changed, new_labels)
            best = int(np.argmin(p_new))
            if not p_new[best] < p - 1e-12 * max(1.0, abs(p)):
                break
            valid = changed[best] < self.k
            labels[changed[best][valid]] = new_labels[best][valid]
            r = rows[best]
            r = r[r < self.k]
            d_point[r] = d_rows[best][rows[best] < self.k]
            d_self[r] = self._self_distance(labels, r)
            p = float(p_new[best])
            steps += 1
        return labels, p, steps

    # ------------------------------------------------------------------ candidates
    def _ranked_candidates(self, labels, sizes, x, sums, d_self) -> tuple[np.ndarray, np.ndarray]:
        """Moves and swaps allowed by the capacity, best ``candidates`` by the estimated P1.

        Only boundary moves are considered: point i goes to group g only if g has a point inside i's square.

        Returns ``changed`` ``(C, 2)`` point indices (``K`` = none) and ``new_labels`` ``(C, 2)``.
        """
        k, n = self.k, self.n
        # moves i -> g, estimated for every g (the swap pool uses them), kept where the capacity allows
        isolated = self.f.table.half_side_m / self.f.d_scale
        ii, gg = np.nonzero((np.arange(n)[None, :] != labels[:, None]) & (d_self < isolated))
        move_est = self._estimate(sums, x, labels, ii, gg, None, d_self)
        # swaps i <-> j (different groups)
        if k <= ALL_SWAPS_MAX_POINTS:
            si, sj = np.triu_indices(k, 1)
        else:
            ranked = ii[np.argsort(move_est, kind="stable")[:4 * SWAP_POOL_POINTS]]
            _, first = np.unique(ranked, return_index=True)
            pool = ranked[np.sort(first)][:SWAP_POOL_POINTS]
            a, b = np.triu_indices(len(pool), 1)
            si, sj = pool[a], pool[b]
        allowed = (sizes[gg] < self.c_max) & (sizes[labels[ii]] > 1)
        ii, gg, move_est = ii[allowed], gg[allowed], move_est[allowed]
        diff = labels[si] != labels[sj]
        si, sj = si[diff], sj[diff]
        swap_est = self._estimate(sums, x, labels, si, labels[sj], sj, d_self)
        changed = np.concatenate([np.column_stack([ii, np.full(len(ii), k)]), np.column_stack([si, sj])])
        new = np.concatenate([np.column_stack([gg, np.zeros(len(ii), dtype=np.int64)]),
                              np.column_stack([labels[sj], labels[si]])])
        est = np.concatenate([move_est, swap_est])
        if len(est) > self.candidates:
            pick = np.argpartition(est, self.candidates - 1)[:self.candidates]
            pick = pick[np.argsort(est[pick], kind="stable")]
            changed, new = changed[pick], new[pick]
        return changed.astype(np.int64), new.astype(np.int64)

    def _self_distance(self, labels: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``(len(rows), N)``: normalised D of each point in ``rows`` if it alone were in group g (the others
        unchanged).  It depends on the labels of the point's neighbours only, so after a move only the rows
        inside the moved points' squares change."""
        n = self.n
        r = len(rows)
        lab = np.broadcast_to(labels, (n, self.k))
        own = np.broadcast_to(np.arange(n)[:, None], (n, r))
        return (neighbour_distance(self.f.table, lab, np.broadcast_to(rows, (n, r)), own) / self.f.d_scale).T

    def _estimate(self, sums, x, labels, i, g, j, d_self) -> np.ndarray:
        """Estimated P1 after moving points i to groups g (and j to i's group, for swaps).

        Q and R sums are exact; the moved points' D is their D in the new group (``d_self``), the other points'
        D is left as it is.  Only groups ``a = labels[i]`` and ``g`` change, so the pair gaps are updated in
        O(log N) per candidate: the pairs with a third group (sorted prefix sums), plus the pair (a, g).
        """
        c = len(i)
        if c == 0:
            return np.empty(0)
        n = self.n
        a = labels[i]
        out_a = x[i].copy()                                                 # what leaves a / joins g, (C, 3)
        in_g = x[i].copy()
        in_g[:, 0] = d_self[i, g]
        if j is not None:
            out_a -= np.column_stack([d_self[j, a], x[j, 1:]])
            in_g -= x[j]
        new_a = sums[a] - out_a                                             # (C, 3)
        new_g = sums[g] + in_g
        total = sums[:, 0].sum() - out_a[:, 0] + in_g[:, 0]
        if n < 2:
            return total
        pairs = n * (n - 1) / 2
        for col, weight in enumerate(self.f.weights):
            if weight == 0:
                continue
            s = sums[:, col]
            sa, sg, va, vg = s[a], s[g], new_a[:, col], new_g[:, col]
            far = _sum_abs_distance(s)
            far_now = far(s)
            # pairs of a or g with a third group: sum over all groups minus the pairs (a, a), (a, g), (g, g)
            change = (far(va) - np.abs(va - sa) - np.abs(va - sg) - far_now[a] + np.abs(sa - sg)
                      + far(vg) - np.abs(vg - sa) - np.abs(vg - sg) - far_now[g] + np.abs(sg - sa))
            change += np.abs(va - vg) - np.abs(sa - sg)                     # the pair (a, g) itself
            total += weight * (float(mean_pairwise_abs_difference(s)) + change / pairs)
        return total

    # ------------------------------------------------------------------ exact scoring
    def _exact(self, labels, d_point, sums, changed, new_labels):
        """Exact P1 after each candidate, recomputing D only where it can change."""
        k, n = self.k, self.n
        c = len(changed)
        rows = np.concatenate([changed, self.near[changed[:, 0]], self.near[changed[:, 1]]], axis=1)
        rows = np.sort(rows, axis=1)
        dup = np.zeros(rows.shape, dtype=bool)
        dup[:, 1:] = rows[:, 1:] == rows[:, :-1]
        rows = np.where(dup, k, rows)
        lab = np.empty((c, k + 1), dtype=np.int64)
        lab[:, :k] = labels
        lab[:, k] = 0
        ar = np.arange(c)
        lab[ar, changed[:, 0]] = np.where(changed[:, 0] < k, new_labels[:, 0], 0)
        lab[ar, changed[:, 1]] = np.where(changed[:, 1] < k, new_labels[:, 1], 0)
        d_rows = neighbour_distance(self.f.table, lab[:, :k], rows) / self.f.d_scale      # (C, r), 0 on padding
        labels_ext = np.append(labels, 0)
        d_ext = np.append(d_point, 0.0)
        old_lab = labels_ext[rows]
        new_lab = np.take_along_axis(lab, rows, axis=1)
        d_sum = (sums[:, 0][None, :] - group_sums(d_ext[rows], old_lab, n)
                 + group_sums(d_rows, new_lab, n))
        qr = np.vstack([self.x[:, 1:], np.zeros((1, 2))])                                    # row K = nothing
        q_sum = np.broadcast_to(sums[:, 1], (c, n)).copy()
        r_sum = np.broadcast_to(sums[:, 2], (c, n)).copy()
        for col in range(2):
            pts = changed[:, col]
            w = qr[pts]
            old = labels_ext[pts]
            new = np.where(pts < k, new_labels[:, col], 0)
            np.subtract.at(q_sum, (ar, old), w[:, 0])
            np.add.at(q_sum, (ar, new), w[:, 0])
            np.subtract.at(r_sum, (ar, old), w[:, 1])
            np.add.at(r_sum, (ar, new), w[:, 1])
        return p1_from_sums(d_sum, q_sum, r_sum, self.f.weights), rows, d_rows


def iterated_local_search(search: P1LocalSearch, labels: np.ndarray, p1: float, rng: np.random.Generator,
                          kicks: int, swaps_per_kick: int = 3) -> tuple[np.ndarray, float]:
    """Escape local optima: ``kicks`` times, swap ``swaps_per_kick`` random pairs of points of different groups
    (group sizes unchanged, so the capacity holds), descend again, and keep the result if P1 fell."""
    labels = np.array(labels, dtype=np.int64)
    if len(labels) < 2 or search.n < 2:
        return labels, p1
    for _ in range(kicks):
        kicked = labels.copy()
        for _ in range(swaps_per_kick):
            i, j = rng.choice(len(kicked), size=2, replace=False)
            kicked[i], kicked[j] = kicked[j], kicked[i]
        if np.array_equal(kicked, labels):
            continue
        new, p_new, _ = search.run(kicked)
        if p_new < p1 - 1e-12 * max(1.0, abs(p1)):
            labels, p1 = new, p_new
    return labels, p1
