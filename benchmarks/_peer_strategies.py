"""Peer assignment strategies for the benchmarks only (not part of the planner's runtime).

What a user would reach for instead of EBTAS, each as a strategy object with ``assign(scenario) -> Assignment``
and a ``name``, so that :func:`ebtas_mav.planner.plan_fleet` runs our same ordering (P2) and trajectory (P3)
stages after it:

* :class:`OrToolsMinMaxStrategy` (``ortools-minmax``) — a min-max multi-vehicle routing problem solved by
  OR-Tools' routing library: every UAV flies an open path from its start to its end, the cost is the largest
  route length (a *global span cost* on the distance dimension) plus the total length as a tie-breaker, every
  UAV takes between 1 and ``c_max`` points.  Guided local search with a time limit.
* :class:`KMeansConstrainedStrategy` (``kmeans-constrained``) — capacity-constrained k-means on the positions
  (``k-means-constrained``, a min-cost-flow k-means): clusters of ``floor(K/N)`` to ``ceil(K/N)`` points, i.e.
  equal counts, never above ``c_max``.

Both are benchmark-only dependencies (``ortools``, ``k-means-constrained``); :func:`require` names the missing
package in a clear message.
"""
from __future__ import annotations

import importlib
import math

import numpy as np

from ebtas_mav.assignment.base import AssignmentStrategy
from ebtas_mav.errors import AssignmentError

#: OR-Tools routing needs integer arc costs: metres are scaled by this factor (decimetre resolution).
ORTOOLS_COST_PER_M = 10
#: Weight of the largest route length (the span) relative to the total length in the OR-Tools objective.
ORTOOLS_SPAN_COEFFICIENT = 100


def require(module: str, package: str):
    """Import ``module`` or raise a clear :class:`ImportError` naming the pip package to install."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ImportError(f"this benchmark needs the {package!r} package (pip install {package}); "
                          f"importing {module!r} failed: {exc}") from None


def ortools_time_limit_s(n_points: int) -> float:
    """Search time of the OR-Tools peer: 1 s plus 20 ms per point (its guided local search always uses all of
    it; SOLVERS.md)."""
    return 1.0 + 0.02 * n_points


class OrToolsMinMaxStrategy(AssignmentStrategy):
    """Min-max multi-vehicle open routing (OR-Tools, span cost); the groups are the routes' points.

    ``time_limit_s``: guided-local-search budget (default :func:`ortools_time_limit_s`).  OR-Tools' search is
    deterministic for a given time budget up to timing effects; ``seed`` has no effect.
    """

    name = "ortools-minmax"

    def __init__(self, seed: int = 0, time_limit_s: float | None = None, neighbour_half_side_m: float | None = None):
        super().__init__(seed, neighbour_half_side_m)
        self.time_limit_s = time_limit_s

    def routes(self, scenario, c_max: int) -> list[list[int]]:
        """Each UAV's point indices in the order OR-Tools flies them (UAV order of the scenario)."""
        pywrapcp = require("ortools.constraint_solver.pywrapcp", "ortools")
        enums = require("ortools.constraint_solver.routing_enums_pb2", "ortools")
        k, n = scenario.n_points, scenario.n_uavs
        # nodes: the K points, then one start and one end node per UAV
        xy = np.vstack([scenario.point_xy, np.array([u.start for u in scenario.uavs], float),
                        np.array([u.end for u in scenario.uavs], float)])
        cost = np.rint(np.linalg.norm(xy[:, None] - xy[None], axis=-1) * ORTOOLS_COST_PER_M).astype(np.int64)
        starts = [k + u for u in range(n)]
        ends = [k + n + u for u in range(n)]
        manager = pywrapcp.RoutingIndexManager(len(xy), n, starts, ends)
        routing = pywrapcp.RoutingModel(manager)
        cost_list = cost.tolist()

        def arc_cost(i, j):
            return cost_list[manager.IndexToNode(i)][manager.IndexToNode(j)]

        transit = routing.RegisterTransitCallback(arc_cost)
        routing.SetArcCostEvaluatorOfAllVehicles(transit)
        routing.AddDimension(transit, 0, int(cost.max()) * (k + 2), True, "distance")
        routing.GetDimensionOrDie("distance").SetGlobalSpanCostCoefficient(ORTOOLS_SPAN_COEFFICIENT)

        def demand(i):
            return 1 if manager.IndexToNode(i) < k else 0

        count = routing.RegisterUnaryTransitCallback(demand)
        routing.AddDimensionWithVehicleCapacity(count, 0, [int(c_max)] * n, True, "count")
        count_dim = routing.GetDimensionOrDie("count")
        for v in range(n):  # every UAV takes at least one point
            count_dim.CumulVar(routing.End(v)).SetMin(1)

        search = pywrapcp.DefaultRoutingSearchParameters()
        search.first_solution_strategy = enums.FirstSolutionStrategy.PATH_CHEAPEST_ARC
        search.local_search_metaheuristic = enums.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
        limit = self.time_limit_s if self.time_limit_s is not None else ortools_time_limit_s(k)
        search.time_limit.FromMilliseconds(int(limit * 1000))
        solution = routing.SolveWithParameters(search)
        if solution is None:
            raise AssignmentError(f"ortools-minmax: no routing solution for scenario {scenario.name!r} "
                                  f"({k} points, {n} UAVs, c_max {c_max}) within {limit:.1f} s")
        routes = []
        for v in range(n):
            index, path = routing.Start(v), []
            while not routing.IsEnd(index):
                node = manager.IndexToNode(index)
                if node < k:
                    path.append(node)
                index = solution.Value(routing.NextVar(index))
            routes.append(path)
        return routes

    def _labels(self, scenario, features, c_max):
        labels = np.empty(scenario.n_points, dtype=np.int64)
        for u, path in enumerate(self.routes(scenario, c_max)):
            labels[path] = u
        return labels

    def _uav_of_group(self, scenario, labels):
        return np.arange(scenario.n_uavs)  # route v is flown by vehicle v


class KMeansConstrainedStrategy(AssignmentStrategy):
    """Capacity-constrained k-means on positions: clusters of ``floor(K/N)..min(ceil(K/N), c_max)`` points.

    ``n_init``: k-means restarts (best inertia kept); ``seed`` is the ``random_state``.  Clusters are matched to
    UAVs by the shared Hungarian step of the base class (start/end to centroid).
    """

    name = "kmeans-constrained"

    def __init__(self, seed: int = 0, n_init: int = 10, neighbour_half_side_m: float | None = None):
        super().__init__(seed, neighbour_half_side_m)
        self.n_init = int(n_init)

    def _labels(self, scenario, features, c_max):
        module = require("k_means_constrained", "k-means-constrained")
        k, n = scenario.n_points, scenario.n_uavs
        size_max = min(math.ceil(k / n), c_max)
        model = module.KMeansConstrained(n_clusters=n, size_min=k // n, size_max=size_max, n_init=self.n_init,
                                         random_state=self.seed)
        return np.asarray(model.fit_predict(scenario.point_xy.astype(float)), dtype=np.int64)


#: The benchmark peers by name.
PEERS = {cls.name: cls for cls in (OrToolsMinMaxStrategy, KMeansConstrainedStrategy)}
