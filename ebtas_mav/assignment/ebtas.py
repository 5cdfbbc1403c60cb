"""EBTAS balanced clustering: the paper's Algorithm 1 ("Cruise Point Clustering"), with restarts.

One restart (Algorithm 1):

1. random initial centres: N distinct cruise points drawn from the seed (line 1);
2. assign every point to the cluster of least *modified distance* (eq. 17, :func:`modified_distance`);
3. update the centres as the members' mean feature vector (eq. 11);
4. clusters above ``c_max`` shed their ``z_j - c_max`` points farthest from the centre, farthest first, each to
   the nearest centre whose cluster is below ``c_max`` (lines 10-13, :func:`shed_overflow`);
5. score the clustering with P1 (line 15); stop when P1 falls below the threshold, after ``max_iter``
   iterations, or when an iteration changes nothing (the loop is deterministic, so it would repeat).

The restart keeps its best-P1 iteration.  Then (the project's addition, ``polish=True``) the best
``polish_top`` restarts are refined by :class:`~ebtas_mav.assignment.local_search.P1LocalSearch`, and the best
of them by an iterated local search (random kicks, descent, keep if better).  Restarts use
``numpy.random.default_rng(seed)``, so a seed gives one result.

Feature vector of eq. 17, ``S_i = (position, q_i, r_i)`` (:func:`clustering_features`): positions in units of
the D feature's ``d``, ``q`` and ``r`` divided by their means (MODEL.md).
"""
from __future__ import annotations

import numpy as np

from ..errors import AssignmentError
from ..scenario import Scenario
from .base import Assignment, AssignmentStrategy, canonical_labels, check_assignable, register
from .features import AssignmentFeatures
from .local_search import P1LocalSearch, iterated_local_search
from .objective import p1_of_labels


#: Iterated-local-search kicks used by default on small instances (each costs a few milliseconds there).
AUTO_KICKS = 30
#: Largest K that gets the default kicks; above it a kick's descent is too slow for the benefit.
AUTO_KICKS_MAX_POINTS = 100


def clustering_features(features: AssignmentFeatures) -> np.ndarray:
    """Eq. 17's weighted feature vectors, shape ``(K, 4)``: ``(x/d, y/d, sqrt(m) q, sqrt(n) r)``.

    Squared Euclidean distances in this space are ``|dpos|^2 + m |dq|^2 + n |dr|^2``, so a cluster's mean
    squared distance to its mean is ``kappa + m nu + n varpi`` (the variances of eq. 18).  ``q`` and ``r`` are
    divided by their means (MODEL.md); positions are measured in units of ``d``, the half side of the D
    feature's neighbour square (about two point spacings), so that one neighbour step of distance weighs about
    as much as a typical difference of normalised volume or rate, whatever the size of the map and of K.
    """
    xy = (features.xy - features.xy.mean(axis=0)) / features.table.half_side_m
    m, n = features.variance_weights
    return np.column_stack([xy, np.sqrt(m) * features.q_norm, np.sqrt(n) * features.r_norm])


def cluster_stats(fw: np.ndarray, labels: np.ndarray, n_groups: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(counts z, centres c (eq. 11), variances)`` of each cluster; unassigned points (label -1) ignored.

    The variance is the mean squared weighted distance to the centre, ``kappa + m nu + n varpi`` (eq. 18).
    """
    member = labels >= 0
    lab = labels[member]
    pts = fw[member]
    z = np.bincount(lab, minlength=n_groups).astype(float)
    sums = np.column_stack([np.bincount(lab, weights=pts[:, c], minlength=n_groups) for c in range(fw.shape[1])])
    centres = sums / np.maximum(z, 1)[:, None]
    sq = np.bincount(lab, weights=((pts - centres[lab]) ** 2).sum(axis=1), minlength=n_groups)
    return z, centres, sq / np.maximum(z, 1)


def squared_distances(fw: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """``||fw_i - c_j||^2``, shape ``(K, N)`` (clipped at 0 against rounding)."""
    e2 = (fw ** 2).sum(axis=1)[:, None] - 2.0 * fw @ centres.T + (centres ** 2).sum(axis=1)[None, :]
    return np.maximum(e2, 0.0)


def modified_distance(fw: np.ndarray, labels: np.ndarray, n_groups: int,
                      stats: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Eq. 17, ``L_ij = kappa_ij + m nu_ij + n varpi_ij``: the mean over all clusters of the within-cluster
    variance after point i moves into cluster j (MODEL.md decides "mean over all clusters, after the move").

    Only cluster j (gaining i) and i's own cluster a (losing it) change, so ``L_ij`` is returned relative to
    the unchanged state: ``L_ia = 0`` and ``L_ij = (dvar_j(+i) + dvar_a(-i)) / N`` with the exact one-point
    update ``dvar_j(+i) = (z_j e_ij^2 / (z_j + 1) - var_j) / (z_j + 1)``.  A point that is the last member of
    its cluster stays (clusters never empty); an unassigned point (label -1) only adds.  Shape ``(K, N)``.
    ``stats``: :func:`cluster_stats` of ``labels`` if already computed.
    """
    z, centres, var = cluster_stats(fw, labels, n_groups) if stats is None else stats
    e2 = squared_distances(fw, centres)
    add = (z * e2 / (z + 1) - var) / (z + 1)
    own = labels >= 0
    a = np.where(own, labels, 0)
    ka = np.arange(len(labels))
    za = z[a]
    with np.errstate(divide="ignore", invalid="ignore"):
        removed = np.where(za > 1, (za * var[a] - za * e2[ka, a] / (za - 1)) / (za - 1) - var[a], np.inf)
    out = (add + np.where(own, removed, 0.0)[:, None]) / n_groups
    out[ka[own], a[own]] = 0.0
    return out


def shed_overflow(fw: np.ndarray, labels: np.ndarray, n_groups: int, c_max: int) -> np.ndarray:
    """Algorithm 1 lines 10-13: every cluster above ``c_max`` sheds its ``z_j - c_max`` points farthest from its
    centre, each to the nearest centre whose cluster is below ``c_max``.

    Vectorised in rounds: the shed points, in priority order (cluster by cluster, farthest first), each pick the
    nearest centre with room; a cluster accepts as many as it has room for, in priority order, and the points
    it turns away choose again among the clusters still open.
    """
    labels = labels.copy()
    z, centres, _ = cluster_stats(fw, labels, n_groups)
    sizes = z.astype(np.int64)
    over = np.flatnonzero(sizes > c_max)
    if not len(over):
        return labels
    e2 = squared_distances(fw, centres)
    shed = []
    for j in over:
        members = np.flatnonzero(labels == j)
        shed.append(members[np.argsort(-e2[members, j], kind="stable")][:sizes[j] - c_max])
        sizes[j] = c_max
    pending = np.concatenate(shed)
    while len(pending):
        room = c_max - sizes
        target = np.argmin(np.where(room[None, :] > 0, e2[pending], np.inf), axis=1)
        # rank of each point among those choosing the same target, in priority order
        order = np.argsort(target, kind="stable")
        start = np.searchsorted(target[order], np.arange(n_groups))
        rank = np.empty(len(pending), dtype=np.int64)
        rank[order] = np.arange(len(pending)) - start[target[order]]
        accepted = rank < room[target]
        labels[pending[accepted]] = target[accepted]
        sizes += np.bincount(target[accepted], minlength=n_groups)
        pending = pending[~accepted]
    return labels


def _refill_empty(fw: np.ndarray, labels: np.ndarray, centres: np.ndarray, n_groups: int) -> np.ndarray:
    """A cluster emptied by the simultaneous reassignment takes back the point nearest its old centre."""
    labels = labels.copy()
    while True:
        sizes = np.bincount(labels, minlength=n_groups)
        empty = np.flatnonzero(sizes == 0)
        if not len(empty):
            return labels
        j = empty[0]
        e2 = ((fw - centres[j]) ** 2).sum(axis=1)
        labels[int(np.argmin(np.where(sizes[labels] > 1, e2, np.inf)))] = j


@register("ebtas")
class EbtasStrategy(AssignmentStrategy):
    """EBTAS (Algorithm 1) with ``restarts`` random initialisations, keeping the best P1.

    Parameters: ``restarts`` (10), ``max_iter`` per restart (30), ``p1_threshold`` (stop a restart once P1 is
    below it; 0 = never early), ``polish`` (P1 local search after Algorithm 1, on by default), ``polish_top``
    (how many of the best distinct restarts to polish; ``None`` = all), ``polish_candidates`` (exactly scored
    candidates per local-search step), ``kicks`` (iterated local search on the best partition: random 3-swap
    kicks followed by descent; ``None`` = :data:`AUTO_KICKS` when K <= :data:`AUTO_KICKS_MAX_POINTS`, else 0),
    ``neighbour_half_side_m`` (the ``d`` of the D feature; default MODEL.md).
    """

    def __init__(self, seed: int = 0, restarts: int = 10, max_iter: int = 30, p1_threshold: float = 0.0,
                 polish: bool = True, polish_top: int | None = 3, polish_candidates: int = 128,
                 kicks: int | None = None, neighbour_half_side_m: float | None = None):
        super().__init__(seed, neighbour_half_side_m)
        for name, value in (("restarts", restarts), ("max_iter", max_iter), ("polish_candidates", polish_candidates)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise AssignmentError(f"strategy 'ebtas': {name} must be a positive integer, got {value!r}")
        if polish_top is not None and (not isinstance(polish_top, (int, np.integer)) or polish_top < 1):
            raise AssignmentError(f"strategy 'ebtas': polish_top must be a positive integer or None, got {polish_top!r}")
        self.restarts = int(restarts)
        self.max_iter = int(max_iter)
        self.p1_threshold = float(p1_threshold)
        self.polish = bool(polish)
        self.polish_top = polish_top
        self.polish_candidates = int(polish_candidates)
        if kicks is not None and (isinstance(kicks, bool) or not isinstance(kicks, (int, np.integer)) or kicks < 0):
            raise AssignmentError(f"strategy 'ebtas': kicks must be a non-negative integer or None, got {kicks!r}")
        self.kicks = kicks

    # ------------------------------------------------------------------ one restart
    def cluster_once(self, features: AssignmentFeatures, fw: np.ndarray, n_groups: int, c_max: int,
                     rng: np.random.Generator) -> tuple[np.ndarray, float, int]:
        """Algorithm 1 from one random set of centres: ``(best labels, its P1, iterations run)``."""
        k = len(fw)
        labels = np.full(k, -1, dtype=np.int64)
        labels[rng.choice(k, size=n_groups, replace=False)] = np.arange(n_groups)
        best_labels, best_p = None, np.inf
        iterations = 0
        for iterations in range(1, self.max_iter + 1):
            stats = cluster_stats(fw, labels, n_groups)
            centres = stats[1]
            new = np.argmin(modified_distance(fw, labels, n_groups, stats), axis=1)
            new = _refill_empty(fw, new, centres, n_groups)
            new = shed_overflow(fw, new, n_groups, c_max)
            p = float(p1_of_labels(features, new, n_groups))
            if p < best_p:
                best_labels, best_p = new, p
            if p < self.p1_threshold or np.array_equal(new, labels):
                break
            labels = new
        return best_labels, best_p, iterations

    # ------------------------------------------------------------------ all restarts
    def assign_all(self, scenario: Scenario) -> list[Assignment]:
        """The best assignment of each restart, distinct partitions only, sorted by P1 (best first).

        With ``polish``, the best ``polish_top`` restarts appear polished, plus the iterated-local-search result
        when kicks run; the first entry is what :meth:`assign` returns.
        """
        c_max = check_assignable(scenario)
        features = self.features(scenario)
        n = scenario.n_uavs
        fw = clustering_features(features)
        rng = np.random.default_rng(self.seed)
        found: dict[bytes, tuple[float, np.ndarray]] = {}
        for _ in range(self.restarts):
            labels, p, _ = self.cluster_once(features, fw, n, c_max, rng)
            key = canonical_labels(labels).tobytes()
            if key not in found:
                found[key] = (p, labels)
        ranked = sorted(found.values(), key=lambda t: t[0])
        if self.polish:
            search = P1LocalSearch(features, n, c_max, candidates=self.polish_candidates)
            top = len(ranked) if self.polish_top is None else self.polish_top
            polished = [search.run(labels)[:2][::-1] for _, labels in ranked[:top]]
            kicks = self.kicks if self.kicks is not None else (
                AUTO_KICKS if scenario.n_points <= AUTO_KICKS_MAX_POINTS else 0)
            if kicks:
                best = min(range(len(polished)), key=lambda t: polished[t][0])
                labels, p = iterated_local_search(search, polished[best][1], polished[best][0], rng, kicks)
                polished.insert(0, (p, labels))
            merged: dict[bytes, tuple[float, np.ndarray]] = {}
            for p, labels in polished + ranked[top:]:
                merged.setdefault(canonical_labels(labels).tobytes(), (p, labels))
            ranked = sorted(merged.values(), key=lambda t: t[0])
        return [self._package(scenario, features, labels, c_max) for _, labels in ranked]

    def assign(self, scenario: Scenario) -> Assignment:
        return self.assign_all(scenario)[0]
