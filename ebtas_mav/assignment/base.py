"""The shared shape of every assignment strategy, the registry and the small helpers they share.

A strategy is like a scikit-learn estimator: parameters and ``seed`` in the constructor, one method
``assign(scenario) -> Assignment``.  Subclasses implement ``_labels(scenario, features) -> (labels, uav_of_group)``
and register with :func:`register`; the base class checks the inputs (N <= K, ``N * c_max >= K``), checks the
result (every point once, no empty group, none above ``c_max``) and attaches P1.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..errors import AssignmentError
from ..scenario import Scenario
from .features import AssignmentFeatures, assignment_features
from .objective import p1_of_labels


@dataclass(frozen=True)
class Assignment:
    """The cruise points of each UAV: ``groups[uav_id]`` (set semantics; order carries no meaning)."""

    strategy: str
    groups: dict[str, tuple[str, ...]]
    p1: float | None = None

    def partition_key(self) -> frozenset[frozenset[str]]:
        """The partition without the UAV labels (two assignments with equal keys split the points alike)."""
        return frozenset(frozenset(g) for g in self.groups.values())


#: name -> strategy class; filled by :func:`register`.
STRATEGIES: dict[str, type["AssignmentStrategy"]] = {}


def register(name: str) -> Callable[[type], type]:
    """Class decorator: make a strategy available to :func:`get_strategy` under ``name``."""

    def deco(cls: type) -> type:
        cls.name = name
        STRATEGIES[name] = cls
        return cls

    return deco


def get_strategy(name: str, seed: int = 0, **params: Any) -> "AssignmentStrategy":
    """Build a registered strategy; an unknown name raises :class:`AssignmentError` listing the known ones."""
    if name not in STRATEGIES:
        raise AssignmentError(f"unknown assignment strategy {name!r}; choose one of {', '.join(STRATEGIES)}")
    try:
        return STRATEGIES[name](seed=seed, **params)
    except TypeError as exc:
        raise AssignmentError(f"strategy {name!r}: {exc}") from None


def check_assignable(scenario: Scenario, c_max: int | None = None) -> int:
    """Reject N > K and ``N * c_max < K``; return the capacity ``c_max`` in force."""
    k, n = scenario.n_points, scenario.n_uavs
    cap = scenario.c_max if c_max is None else int(c_max)
    if n > k:
        raise AssignmentError(f"scenario {scenario.name!r}: {n} UAVs but only {k} cruise points "
                              f"(every UAV needs at least one)")
    if cap < 1 or n * cap < k:
        raise AssignmentError(f"scenario {scenario.name!r}: c_max {cap} too small: {n} UAVs x {cap} = {n * cap} "
                              f"< {k} cruise points")
    return cap


def canonical_labels(labels: np.ndarray) -> np.ndarray:
    """Relabel groups by first occurrence (0 for the group of point 0, ...): equal for equal partitions."""
    labels = np.asarray(labels)
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.argsort(np.argsort(first))
    return rank[inverse]


def match_groups_to_uavs(scenario: Scenario, xy: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """``uav_of_group[g]``: the UAV index for each group, minimising the summed distance from each UAV's start
    and end to its group's centroid (Hungarian method).  With a shared start and end every matching costs the
    same and group g goes to UAV g."""
    n = scenario.n_uavs
    centroids = np.array([xy[labels == g].mean(axis=0) for g in range(n)])
    starts = np.array([u.start for u in scenario.uavs], dtype=float)
    ends = np.array([u.end for u in scenario.uavs], dtype=float)
    cost = (np.linalg.norm(centroids[:, None, :] - starts[None], axis=-1)
            + np.linalg.norm(centroids[:, None, :] - ends[None], axis=-1))
    if np.allclose(cost, cost[:, :1]):
        return np.arange(n)
    rows, cols = linear_sum_assignment(cost)
    out = np.empty(n, dtype=np.int64)
    out[rows] = cols
    return out


def repair_groups(labels: np.ndarray, cost: np.ndarray, c_max: int) -> np.ndarray:
    """Make every group hold between 1 and ``c_max`` points by single-point moves of least extra cost.

    ``cost[i, g]`` is how bad it is for point i to be in group g.  An empty group takes the point whose move
    into it costs least among groups that can spare one; an overfull group gives up the point whose move to a
    group below capacity costs least.  Groups that are already fine are left alone.
    """
    labels = np.array(labels, dtype=np.int64)
    k, n = cost.shape
    if n > k or n * c_max < k:
        raise AssignmentError(f"cannot repair: {n} groups, {k} points, c_max {c_max}")
    idx = np.arange(k)
    while True:
        sizes = np.bincount(labels, minlength=n)
        extra = cost - cost[idx, labels][:, None]
        empty = np.flatnonzero(sizes == 0)
        if len(empty):
            g = empty[0]
            donors = sizes[labels] > 1
            i = int(np.argmin(np.where(donors, extra[:, g], np.inf)))
            labels[i] = g
            continue
        over = sizes > c_max
        if not over.any():
            return labels
        allowed = np.where(over[labels][:, None] & (sizes < c_max)[None, :], extra, np.inf)
        i, g = np.unravel_index(int(np.argmin(allowed)), allowed.shape)
        labels[i] = g


class AssignmentStrategy:
    """Base class: ``assign(scenario)`` checks, calls ``_labels`` and packages an :class:`Assignment`."""

    name = "?"

    def __init__(self, seed: int = 0, neighbour_half_side_m: float | None = None):
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise AssignmentError(f"strategy {self.name!r}: seed must be an integer, got {seed!r}")
        self.seed = int(seed)
        self.neighbour_half_side_m = neighbour_half_side_m

    def features(self, scenario: Scenario) -> AssignmentFeatures:
        return assignment_features(scenario, self.neighbour_half_side_m)

    def _labels(self, scenario: Scenario, features: AssignmentFeatures, c_max: int) -> np.ndarray:
        """Group number (0..N-1) of every point; group g is flown by UAV g unless the subclass matches them."""
        raise NotImplementedError

    def _uav_of_group(self, scenario: Scenario, labels: np.ndarray) -> np.ndarray:
        return match_groups_to_uavs(scenario, scenario.point_xy, labels)

    def assign(self, scenario: Scenario) -> Assignment:
        c_max = check_assignable(scenario)
        features = self.features(scenario)
        labels = self._labels(scenario, features, c_max)
        return self._package(scenario, features, labels, c_max)

    def _package(self, scenario: Scenario, features: AssignmentFeatures, labels: np.ndarray,
                 c_max: int, uav_of_group: np.ndarray | None = None) -> Assignment:
        labels = np.asarray(labels, dtype=np.int64)
        n = scenario.n_uavs
        if labels.shape != (scenario.n_points,) or labels.min() < 0 or labels.max() >= n:
            raise AssertionError(f"strategy {self.name!r} produced invalid labels {labels!r}")
        sizes = np.bincount(labels, minlength=n)
        if sizes.min() < 1 or sizes.max() > c_max:
            raise AssertionError(f"strategy {self.name!r} produced group sizes {sizes.tolist()} (c_max {c_max})")
        if uav_of_group is None:
            uav_of_group = self._uav_of_group(scenario, labels)
        ids = scenario.point_ids
        groups = {scenario.uavs[int(uav_of_group[g])].id: tuple(ids[i] for i in np.flatnonzero(labels == g))
                  for g in range(n)}
        groups = {u.id: groups[u.id] for u in scenario.uavs}
        return Assignment(self.name, groups, float(p1_of_labels(features, labels, n)))

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in vars(self).items())
        return f"{type(self).__name__}({params})"
