"""Planning time and memory versus the number of cruise points, and where the time goes.

    python benchmarks/scale.py                        # K = 20, 40, 100, 200, 500 with 1 and 2 workers
    python benchmarks/scale.py --sizes 20x2,200x10 --workers 2 --runs 3
    python benchmarks/scale.py --stages --sizes 40x4,100x6,200x10     # stage times of the planner, no legs
    python benchmarks/scale.py --profile 200x10                         # cProfile of one plan, top functions
    python benchmarks/scale.py --sizes 20x2 --runs 1 --workers 2 --dask-local   # a pool row and a Dask row

Each timed run is a fresh process (``--one``) planning a seeded random paper-like scenario (2 km map scaled
so that the point density stays that of the paper, K = 40 on 2 km) with ``plan_fleet(strategy="ebtas")``, outer
loop on.  Printed per size and worker count (median of ``--runs``): wall time, the planner's own split (leg
solving vs everything else), legs solved (each once: the planner's leg cache is keyed by ends, positions and Q)
against the legs of the final plan (the difference is what the outer loop's candidates cost), and the peak
resident memory of the planning process and of its largest pool worker.

``--dask-local`` adds a row per size (workers ``dask:2``) planned the way ``ebtas plan --dask ADDRESS`` plans:
legs through a Dask ``distributed`` executor (:func:`ebtas_mav.executors.open_executor`), here on a 2-worker
``LocalCluster`` (one thread per worker process, 127.0.0.1) started in the fresh process.  Its wall time is the
plan's alone (the cluster's start-up is printed under the table), its main-process memory includes the
scheduler (which a LocalCluster runs in that process), and its worker memory is the largest worker process's
own peak (``client.run``).  ``--workers ''`` leaves out the pool rows.

``--stages`` times the planner's stages before any leg is solved: EBTAS assignment with its restarts, the
visit order of each group, and the estimated single-point local search the outer loop runs on each candidate
— the parts that grow with K independently of the legs.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import time


for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

#: (K, N): N grows with K (about K/20 above K = 100).
SIZES = ((20, 2), (40, 4), (100, 6), (200, 10), (500, 20))
#: The paper's density: 40 points on a 2 km square.
PAPER_POINTS, PAPER_MAP_M = 40, 2000.0


def map_side_m(k: int) -> float:
    """Map side keeping the paper's point density (at least the paper's 2 km)."""
    return max(PAPER_MAP_M, PAPER_MAP_M * math.sqrt(k / PAPER_POINTS))


def scenario(k: int, n: int, seed: int = 0):
    from ebtas_mav.generate import random_scenario

    return random_scenario(k, n, seed, map_m=map_side_m(k))



#: Worker processes of the ``--dask-local`` cluster (the machine's two cores).
DASK_LOCAL_WORKERS = 2
#: The workers field of a ``--dask-local`` row.
DASK_LABEL = f"dask:{DASK_LOCAL_WORKERS}"


def _peak_rss_kb() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def run_one(k: int, n: int, workers: int | str, seed: int) -> dict:
    """Plan in this process and return the figures (called in a fresh process by :func:`measure`); ``workers``
    :data:`DASK_LABEL` plans on a local Dask cluster (:func:`run_one_dask`)."""
    from ebtas_mav.planner import plan_fleet

    if workers == DASK_LABEL:
        return run_one_dask(k, n, seed)
    sc = scenario(k, n, seed)
    started = time.perf_counter()
    plan = plan_fleet(sc, "ebtas", seed=seed, workers=int(workers))
    wall = time.perf_counter() - started
    return _figures(plan, wall) | {"rss_main_mb": _peak_rss_kb() / 1024,
                                   "rss_worker_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024}


def run_one_dask(k: int, n: int, seed: int) -> dict:
    """Plan with the legs on a fresh 2-worker Dask ``LocalCluster`` (127.0.0.1, one thread per worker process),
    through the executor ``ebtas plan --dask`` uses; worker memory is each worker process's own peak."""
    from distributed import LocalCluster

    from ebtas_mav.executors import dask_client
    from ebtas_mav.planner import plan_fleet

    sc = scenario(k, n, seed)
    t0 = time.perf_counter()
    with LocalCluster(n_workers=DASK_LOCAL_WORKERS, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster, dask_client(cluster.scheduler_address) as client:
        start_s = time.perf_counter() - t0
        started = time.perf_counter()
        plan = plan_fleet(sc, "ebtas", seed=seed, executor=client.get_executor(pure=False))
        wall = time.perf_counter() - started
        workers_kb = client.run(_peak_rss_kb)
    return _figures(plan, wall) | {"rss_main_mb": _peak_rss_kb() / 1024,
                                   "rss_worker_mb": max(workers_kb.values()) / 1024, "cluster_start_s": start_s}


def _figures(plan, wall: float) -> dict:
    legs = [(s.from_id, s.to_id, u.id) for u in plan.uavs for s in u.segments]
    return {"wall_s": wall, "plan_wall_s": plan.info["plan_wall_s"], "leg_wall_s": plan.info["leg_solve_wall_s"],
            "legs_solved": plan.info["legs_solved"], "legs_in_plan": len(legs), "objective_j": plan.objective}


def measure(k: int, n: int, workers: int | str, seed: int,
            timeout_s: float) -> dict | None:
    """One fresh-process run; ``None`` if it did not finish within ``timeout_s``."""
    cmd = [sys.executable, __file__, "--one", f"{k}x{n}", "--workers", str(workers), "--seed", str(seed)]
    try:
        out = subprocess.run(cmd, check=True, capture_output=True, text=True, timeout=timeout_s).stdout
    except subprocess.TimeoutExpired:
        return None
    return json.loads(out.strip().splitlines()[-1])


def stage_times(k: int, n: int, seed: int = 0) -> dict:
    """Seconds spent in each pre-solve stage of the outer loop (planner internals, no leg solved)."""
    from ebtas_mav import planner
    from ebtas_mav.assignment import get_strategy

    sc = scenario(k, n, seed)
    strategy = get_strategy("ebtas", seed=seed)
    t0 = time.perf_counter()
    assignments = strategy.assign_all(sc)
    t1 = time.perf_counter()
    est = planner.LegEstimator(sc, None)
    routes = [planner._order(sc, a.groups, est) for a in assignments]   # includes the leg matrices
    t2 = time.perf_counter()
    calls = {"route": 0}
    original = est.route

    def counted(uav, route):
        calls["route"] += 1
        return original(uav, route)

    est.route = counted
    t_first = None
    for r in routes:
        s = time.perf_counter()
        planner._local_search(sc, est, r)
        t_first = t_first or time.perf_counter() - s
    t3 = time.perf_counter()
    return {"K": k, "N": n, "restarts": len(assignments), "assign_s": t1 - t0, "order_s": t2 - t1,
            "local_search_s": t3 - t2, "first_local_search_s": t_first, "route_estimates": calls["route"],
            "estimated_leg_matrices": len(est._base)}


def profile(k: int, n: int, workers: int, top: int) -> None:
    import cProfile
    import pstats

    from ebtas_mav.planner import plan_fleet

    sc = scenario(k, n)
    prof = cProfile.Profile()
    started = time.perf_counter()
    prof.enable()
    plan = plan_fleet(sc, "ebtas", workers=workers)
    prof.disable()
    print(f"K={k} N={n} workers={workers}: wall {time.perf_counter() - started:.1f} s, legs solved "
          f"{plan.info['legs_solved']}, leg solving {plan.info['leg_solve_wall_s']:.1f} s (main process view)")
    stats = pstats.Stats(prof)
    stats.sort_stats("cumulative").print_stats(top)
    stats.sort_stats("tottime").print_stats(top)


def parse_sizes(text: str | None):
    if text is None:
        return SIZES
    return tuple(tuple(int(v) for v in s.split("x")) for s in text.split(","))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default=None, help="comma-separated KxN (default 20x2,40x4,100x6,200x10,500x20)")
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts (default 1,2; '' for none)")
    ap.add_argument("--dask-local", action="store_true",
                    help=f"also plan each size on a {DASK_LOCAL_WORKERS}-worker Dask LocalCluster (row {DASK_LABEL})")
    ap.add_argument("--runs", type=int, default=3, help="runs per size and worker count (median; default 3)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--stages", action="store_true", help="time the pre-solve stages of the planner instead")
    ap.add_argument("--profile", metavar="KxN", default=None, help="cProfile one plan (2 workers) and print the top")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per timed run before it is reported as "
                                                                 "not finished (default 900)")
    ap.add_argument("--one", metavar="KxN", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()

    if args.one is not None:
        k, n = parse_sizes(args.one)[0]
        print(json.dumps(run_one(k, n, args.workers, args.seed)))
        return
    if args.profile is not None:
        k, n = parse_sizes(args.profile)[0]
        profile(k, n, int(args.workers.split(",")[-1]), 35)
        return
    from ebtas_mav.tables import print_table

    sizes = parse_sizes(args.sizes)
    if args.stages:
        rows = []
        for k, n in sizes:
            s = stage_times(k, n, args.seed)
            rows.append([s["K"], s["N"], s["restarts"], s["assign_s"], s["order_s"], s["local_search_s"],
                         s["first_local_search_s"], s["route_estimates"], s["estimated_leg_matrices"]])
            print_table(["K", "N", "restarts", "assign_s", "order_s", "local_search_s", "first_ls_s",
                         "route_estimates", "leg_matrices"], rows)
            print(flush=True)
        return
    workers: list[int | str] = [int(w) for w in args.workers.split(",") if w.strip()]
    if args.dask_local:
        workers.append(DASK_LABEL)
    headers = ["K", "N", "map_m", "workers", "runs", "wall_s", "legs_s", "other_s", "legs_solved", "legs_in_plan",
               "rss_main_MB", "rss_worker_MB"]
    rows, notes = [], []
    for k, n in sizes:
        for w in workers:
            runs = [measure(k, n, w, args.seed, args.timeout) for _ in range(args.runs)]
            if any(r is None for r in runs):
                rows.append([k, n, round(map_side_m(k)), w, len(runs), f"> {args.timeout:.0f}", "", "", "", "", "",
                             ""])
                print_table(headers, rows)
                print(flush=True)
                continue
            med = {key: statistics.median(r[key] for r in runs) for key in runs[0]}
            rows.append([k, n, round(map_side_m(k)), w, len(runs), med["wall_s"], med["leg_wall_s"],
                         med["plan_wall_s"] - med["leg_wall_s"], int(med["legs_solved"]), int(med["legs_in_plan"]),
                         max(r["rss_main_mb"] for r in runs), max(r["rss_worker_mb"] for r in runs)])
            if w == DASK_LABEL:
                notes.append(f"K={k} N={n} {DASK_LABEL}: LocalCluster start-up {med['cluster_start_s']:.1f} s "
                             "(not in wall_s); rss_main_MB includes the scheduler")
            print_table(headers, rows)
            for note in notes:
                print(note)
            print(flush=True)


if __name__ == "__main__":
    main()
