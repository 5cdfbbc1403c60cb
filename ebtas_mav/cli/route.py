"""``ebtas route SCENARIO --strategy NAME [--seed S] [--json]``: assign, then order each UAV's points (P2)."""
from __future__ import annotations

import argparse
from pathlib import Path

from .common import print_json, print_table


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("route", help="assign the cruise points and print each UAV's visit order (P2)",
                       description="Assign the cruise points with a strategy, then order each UAV's points by the "
                                   "hybrid time-energy open TSP (paper Section III-B): the path from the UAV's "
                                   "start through its points to its end with the least total weight W.")
    p.add_argument("file", type=Path, help="scenario file (.toml or .json)")
    p.add_argument("--strategy", default="ebtas", help="assignment strategy: ebtas (default), region, "
                                                       "shortest, ... (see ebtas assign --help)")
    p.add_argument("--seed", type=int, default=0, help="assignment seed (default 0)")
    p.add_argument("--json", action="store_true", help='machine-readable output: {"uavs": [{"id", "route", '
                                                       '"length_m", "weight"}]}')
    p.set_defaults(func=cmd_route)


def routes_from_groups(scenario, groups) -> list:
    """:func:`~ebtas_mav.routing.order_points` for every UAV of the scenario (file order); ``groups`` maps UAV id
    to its point ids (a UAV missing from it flies start -> end)."""
    from ..routing import order_points

    return [order_points(scenario, uav, list(groups.get(uav.id, ()))) for uav in scenario.uavs]


def routes_for(scenario, strategy: str, seed: int = 0) -> list:
    """Assign with the named strategy (``get_strategy(name, seed=...).assign``), then order every UAV's points."""
    from ..assignment import get_strategy

    return routes_from_groups(scenario, get_strategy(strategy, seed=seed).assign(scenario).groups)


def cmd_route(args: argparse.Namespace) -> int:
    from ..scenario import load_scenario

    scenario = load_scenario(args.file)
    routes = routes_for(scenario, args.strategy, args.seed)
    if args.json:
        print_json({"scenario": scenario.name, "strategy": args.strategy, "seed": args.seed,
                    "uavs": [r.to_dict() for r in routes]})
        return 0
    print(f"{scenario.name}: strategy {args.strategy}, seed {args.seed}")
    print_table(["uav", "points", "length_m", "weight_j", "route"],
                [[r.uav_id, len(r.point_ids), r.length_m, r.weight, " -> ".join(r.nodes)] for r in routes])
    print(f"total: {sum(r.length_m for r in routes):.2f} m straight-line, W = {sum(r.weight for r in routes):.2f} J")
    return 0
