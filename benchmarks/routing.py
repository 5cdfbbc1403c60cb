"""Visit-order solver against its peers on paper-like hybrid time-energy weights.

    python benchmarks/routing.py [--seeds 5] [--sizes 10,20,50,200] [--ortools-limit 2]

For each size n: n uniform random cruise points in a 2 km map, Q uniform 50..500 Mbit, honeycomb GBSs 500 m
apart, start and end at opposite corners; the matrix is :func:`ebtas_mav.routing.hybrid_weights`.  Solvers:

* ``ours``     — :func:`ebtas_mav.routing.solve_open_path` (exact <= 13 inner points, else LKH-3 1 run + polish);
* ``elkai``    — elkai (LKH-3) as a user would call it: its default 10 runs, dummy-edge open-path trick, no polish;
* ``ortools``  — OR-Tools routing with guided local search, native start/end, ``--ortools-limit`` seconds;
* ``local``    — our plain nearest-neighbour + Or-opt/2-opt descent (the alternative the choice is measured
  against; not part of the "best of").

Printed per n and solver: the path weight relative to the best of (ours, elkai, ortools) on the same instance,
and the solve time — medians over the seeds; the weight-matrix time is printed too.  OR-Tools is needed only here
(``pip install ortools``); without it its column says so.
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from ebtas_mav.generate import honeycomb  # noqa: E402
from ebtas_mav.params import SystemParams  # noqa: E402
from ebtas_mav.routing import hybrid_weights, solve_open_path  # noqa: E402
from ebtas_mav.routing.tsp import lkh_open_path, local_search_open_path, path_cost  # noqa: E402

MAP_M = 2000.0


def instance(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xy = np.vstack([[0.0, 0.0], rng.uniform(0, MAP_M, (n, 2)), [MAP_M, MAP_M]])
    q = np.r_[0.0, rng.uniform(50e6, 500e6, n), 0.0]
    return hybrid_weights(xy, q, honeycomb(MAP_M, 500.0), SystemParams())


def solve_elkai(w: np.ndarray) -> list[int]:
    return lkh_open_path(w, 0, len(w) - 1, runs=10, polish=False)


def solve_ortools(w: np.ndarray, limit_s: float) -> list[int]:
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    n = len(w)
    finite = w[np.isfinite(w)]
    scale = 1e6 / finite.max()                     # OR-Tools takes int64 arc costs
    cost = np.where(np.isfinite(w), np.rint(w * scale), 10 ** 12).astype(np.int64)
    manager = pywrapcp.RoutingIndexManager(n, 1, [0], [n - 1])
    routing = pywrapcp.RoutingModel(manager)
    table = cost.tolist()
    cb = routing.RegisterTransitCallback(lambda i, j: table[manager.IndexToNode(i)][manager.IndexToNode(j)])
    routing.SetArcCostEvaluatorOfAllVehicles(cb)
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    params.time_limit.FromMilliseconds(int(limit_s * 1000))
    solution = routing.SolveWithParameters(params)
    index, path = routing.Start(0), []
    while not routing.IsEnd(index):
        path.append(manager.IndexToNode(index))
        index = solution.Value(routing.NextVar(index))
    return path + [manager.IndexToNode(index)]


def timed(fn, *args):
    start = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--sizes", default="10,20,50,200")
    ap.add_argument("--ortools-limit", type=float, default=2.0, help="OR-Tools time limit [s] (default 2)")
    args = ap.parse_args()
    try:
        import ortools  # noqa: F401
        have_ortools = True
    except ImportError:
        have_ortools = False
        print("OR-Tools is not installed (pip install ortools): its column is left out")
    solvers = {"ours": lambda w: solve_open_path(w, 0, len(w) - 1), "elkai": solve_elkai,
               "local": lambda w: local_search_open_path(w, 0, len(w) - 1)}
    if have_ortools:
        solvers["ortools"] = lambda w: solve_ortools(w, args.ortools_limit)
    peers = [s for s in ("ours", "elkai", "ortools") if s in solvers]

    print(f"median of {args.seeds} seeds; weight relative to the best of ({', '.join(peers)}) on each instance")
    print(f"{'n':>4} {'weights_s':>9} " + " ".join(f"{s + '_rel':>12} {s + '_s':>9}" for s in solvers))
    for n in (int(x) for x in args.sizes.split(",")):
        rel = {s: [] for s in solvers}
        secs = {s: [] for s in solvers}
        w_secs = []
        for seed in range(args.seeds):
            w, t = timed(instance, n, seed)
            w_secs.append(t)
            cost = {}
            for name, fn in solvers.items():
                path, t = timed(fn, w)
                assert path[0] == 0 and path[-1] == n + 1 and sorted(path) == list(range(n + 2)), name
                cost[name] = path_cost(w, path)
                secs[name].append(t)
            best = min(cost[s] for s in peers)
            for name in solvers:
                rel[name].append(cost[name] / best - 1)
        cells = " ".join(f"{100 * statistics.median(rel[s]):+11.3f}% {statistics.median(secs[s]):9.3f}"
                         for s in solvers)
        print(f"{n:>4} {statistics.median(w_secs):9.3f} {cells}")
        worst = {s: max(rel[s]) for s in solvers}
        print(f"{'':>4} {'worst':>9} " + " ".join(f"{100 * worst[s]:+11.3f}% {'':>9}" for s in solvers))


if __name__ == "__main__":
    main()
