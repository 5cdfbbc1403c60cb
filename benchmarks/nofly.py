"""What no-fly zones cost: random small scenarios planned with 1-3 random zones and without them.

    python benchmarks/nofly.py [--scenarios 10] [--points 8] [--uavs 2] [--map-m 1200] [--workers 2]
                               [--no-outer-loop]

Each scenario (``random_scenario(points, uavs, seed)`` on a ``map-m`` square, dense GBS layout) is planned by
``plan_fleet`` (EBTAS, outer loop on unless told otherwise) without zones, then gets 1, 2 or 3 zones
(``ebtas_mav.nofly.random_zones``: convex, 150-400 m across, 20 m margin, centred near the middle of legs of
that plan, so that they block flights that would be flown; no route node inside) and is planned again.  Per scenario: the total energy and average completion time both ways, the
energy the zones cost, how many planned legs had to leave their straight line, and the independent check of the
plan with zones: the least distance [m] of any planned sample (20 per slot) beyond a zone's margin, from shapely
on the zone's polygon itself (>= 0: every sample outside every buffered zone).
"""
from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
import shapely
from shapely.geometry import Polygon

from ebtas_mav.generate import random_scenario
from ebtas_mav.nofly import random_zones
from ebtas_mav.planner import PlannerOptions, default_executor, plan_fleet
from ebtas_mav.scenario import scenario_from_dict


def clearance_beyond_margin(scenario, plan, per_slot: int = 20) -> float:
    t = np.linspace(0.0, 1.0, per_slot + 1)
    worst = np.inf
    for u in plan.uavs:
        for seg in u.segments:
            wp = np.asarray(seg.waypoints, float)
            xy = (wp[:-1, None] + t[None, :, None] * np.diff(wp, axis=0)[:, None]).reshape(-1, 2)
            for z in scenario.no_fly:
                d = float(np.min(shapely.distance(Polygon(z.polygon), shapely.points(xy)))) - z.margin_m
                worst = min(worst, d)
    return worst


def legs_around(scenario, plan) -> tuple[int, int]:
    m = scenario.no_fly_map
    n = blocked = 0
    for u in plan.uavs:
        for seg in u.segments:
            n += 1
            blocked += bool(m.blocked(np.asarray(seg.waypoints[0]), np.asarray(seg.waypoints[-1])))
    return blocked, n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenarios", type=int, default=10)
    ap.add_argument("--points", type=int, default=8)
    ap.add_argument("--uavs", type=int, default=2)
    ap.add_argument("--map-m", type=float, default=1200.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-outer-loop", action="store_true")
    args = ap.parse_args()
    options = PlannerOptions(outer_loop=not args.no_outer_loop)
    executor = default_executor(args.workers)
    print(f"{'seed':>4} {'zones':>5} {'E_free_kJ':>10} {'E_zones_kJ':>10} {'cost_kJ':>8} {'cost_%':>7} "
          f"{'T_free_s':>8} {'T_zones_s':>9} {'legs_around':>11} {'clear_m':>8} {'wall_s':>7}")
    costs, rel = [], []
    try:
        for k in range(args.scenarios):
            seed = 100 + k
            count = 1 + k % 3
            free = random_scenario(args.points, args.uavs, seed=seed, map_m=args.map_m)
            t0 = time.perf_counter()
            p_free = plan_fleet(free, "ebtas", seed=0, executor=executor, options=options)
            legs = [(s.waypoints[0], s.waypoints[-1]) for u in p_free.uavs for s in u.segments]
            zones = random_zones(free, count, seed, across=legs)
            zoned = scenario_from_dict(dataclasses.replace(free, no_fly=zones).to_dict(), f"seed {seed}")
            p_zone = plan_fleet(zoned, "ebtas", seed=0, executor=executor, options=options)
            wall = time.perf_counter() - t0
            e0 = sum(u.energy_j for u in p_free.uavs)
            e1 = sum(u.energy_j for u in p_zone.uavs)
            clear = clearance_beyond_margin(zoned, p_zone)
            around, n = legs_around(zoned, p_zone)
            costs.append(e1 - e0)
            rel.append((e1 - e0) / e0)
            print(f"{seed:>4} {count:>5} {e0 / 1e3:>10.2f} {e1 / 1e3:>10.2f} {(e1 - e0) / 1e3:>8.2f} "
                  f"{100 * (e1 - e0) / e0:>7.2f} {p_free.avg_time_s:>8.1f} {p_zone.avg_time_s:>9.1f} "
                  f"{f'{around}/{n}':>11} {clear:>8.2f} {wall:>7.1f}")
    finally:
        if executor is not None:
            executor.shutdown()
    print(f"zone cost: mean {np.mean(costs) / 1e3:.2f} kJ ({100 * np.mean(rel):.2f} %), median "
          f"{100 * np.median(rel):.2f} %, range {100 * min(rel):.2f} .. {100 * max(rel):.2f} %")


if __name__ == "__main__":
    main()
