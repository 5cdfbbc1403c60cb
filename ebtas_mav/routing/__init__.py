"""Visit order of one UAV's cruise points: the hybrid time-energy open TSP (paper Section III-B, P2).

* :mod:`.estimate` — the straight-flight integral (on board + best-GBS offload with the compute cap) shared by
  the weights and by the planner's fast leg proxy :func:`straight_leg_estimate`;
* :mod:`.weights` — ``W(i, j) = Q_i E_ij / min(Qhat_ij, Q_i)`` over all ordered pairs (:func:`hybrid_weights`);
* :mod:`.tsp` — :func:`solve_open_path`, exact Held–Karp for small sets and LKH-3 + Or-opt/2-opt beyond.

:func:`order_points` composes them for a scenario's UAV and returns a :class:`Route`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..errors import AssignmentError
from .estimate import LegEstimate, StraightLegs, estimate_straight_legs, straight_leg_estimate
from .tsp import EXACT_MAX_INNER, path_cost, solve_open_path
from .weights import hybrid_weights, pairwise_lengths

__all__ = ["Route", "order_points", "solve_open_path", "straight_leg_estimate", "estimate_straight_legs",
           "LegEstimate", "StraightLegs", "hybrid_weights", "route_weights", "EXACT_MAX_INNER"]


@dataclass(frozen=True)
class Route:
    """One UAV's visit order and its straight-line figures."""

    uav_id: str
    nodes: tuple[str, ...]     #: (uav.start_id, point ids in visit order..., uav.end_id)
    length_m: float            #: straight-line length of the path [m] (around no-fly zones where they block)
    weight: float              #: total W of the path [J] (MODEL.md, "Visit order")

    @property
    def point_ids(self) -> tuple[str, ...]:
        """The cruise points in visit order (without the start and end)."""
        return self.nodes[1:-1]

    def to_dict(self) -> dict:
        return {"id": self.uav_id, "route": list(self.nodes), "length_m": self.length_m, "weight": self.weight}


def _resolve_uav(scenario, uav):
    return scenario.uav(uav) if isinstance(uav, str) else uav


def route_weights(scenario, uav, point_ids: Sequence[str],
                  weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Node positions (start, points..., end) and the weight matrix ``W`` of :func:`hybrid_weights` for them.

    ``weights``, if given, is that matrix already computed (the planner takes it from its leg matrices,
    :meth:`ebtas_mav.planner.LegEstimator.route_weights`); only its shape is checked.
    """
    uav = _resolve_uav(scenario, uav)
    ids = list(point_ids)
    seen: set[str] = set()
    for pid in ids:
        if pid in seen:
            raise AssignmentError(f"UAV {uav.id!r}: cruise point {pid!r} appears twice in its group")
        seen.add(pid)
    idx = [scenario.point_index(pid) for pid in ids]
    xy = np.vstack([np.asarray(uav.start, dtype=float)[None, :], scenario.point_xy[idx].reshape(-1, 2),
                    np.asarray(uav.end, dtype=float)[None, :]])
    if weights is not None:
        if np.shape(weights) != (len(xy), len(xy)):
            raise ValueError(f"weights has shape {np.shape(weights)} for {len(xy)} route nodes")
        return xy, np.asarray(weights, dtype=float)
    q = np.concatenate([[0.0], scenario.q_bits[idx], [0.0]])
    return xy, hybrid_weights(xy, q, scenario.gbs_xy, scenario.params, start=0, end=len(xy) - 1,
                              no_fly=getattr(scenario, "no_fly_map", None))


def order_points(scenario, uav, point_ids: Sequence[str], method: str = "auto",
                 weights: np.ndarray | None = None) -> Route:
    """Order ``point_ids`` for ``uav`` (a :class:`~ebtas_mav.scenario.Uav` or its id) by problem P2.

    Exact (Held–Karp) up to :data:`~ebtas_mav.routing.tsp.EXACT_MAX_INNER` points, LKH-3 + Or-opt/2-opt beyond
    (``method`` as in :func:`solve_open_path`).  ``weights`` is the ``W`` matrix over (start, points..., end)
    when the caller already has it (see :func:`route_weights`).  Raises
    :class:`~ebtas_mav.errors.AssignmentError` for a point listed twice and
    :class:`~ebtas_mav.errors.ScenarioError` for an unknown point id.
    """
    uav = _resolve_uav(scenario, uav)
    ids = list(point_ids)
    xy, weights = route_weights(scenario, uav, ids, weights)
    order = solve_open_path(weights, 0, len(xy) - 1, method=method)
    names = [uav.start_id] + ids + [uav.end_id]
    lengths = pairwise_lengths(xy, getattr(scenario, "no_fly_map", None))
    length = float(sum(lengths[a, b] for a, b in zip(order[:-1], order[1:])))
    return Route(uav_id=uav.id, nodes=tuple(names[i] for i in order), length_m=length,
                 weight=path_cost(weights, order))
