"""``ebtas assign SCENARIO --strategy NAME [--seed S] [--json]``: which cruise points each UAV takes."""
from __future__ import annotations

import argparse
from pathlib import Path

from .common import print_json, print_table


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("assign", help="assign cruise points to UAVs (EBTAS or a baseline) and print P1",
                       description="Assign the cruise points of a scenario to its UAVs with a registered strategy "
                                   "(ebtas, region, shortest, kmeans) and print per UAV its points, their count, "
                                   "total data volume Q, mean best-GBS rate R, the neighbour-distance sum D and "
                                   "the P1 value of the partition.")
    p.add_argument("scenario", type=Path, help="scenario file (.toml or .json)")
    p.add_argument("--strategy", default="ebtas", help="strategy name (default ebtas)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the strategy (default 0)")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_assign)


def assignment_report(scenario, assignment) -> dict:
    """The data of ``ebtas assign --json``: P1 and, per UAV, its points, count, Q, mean R and D-sum."""
    from ..assignment import assignment_features, labels_from_groups
    from ..assignment.features import neighbour_distance
    from ..scenario import MBIT

    features = assignment_features(scenario)
    labels = labels_from_groups(scenario, assignment.groups)
    d = neighbour_distance(features.table, labels)
    uavs = []
    for g, (uav_id, points) in enumerate(assignment.groups.items()):
        member = labels == g
        uavs.append({
            "id": uav_id, "points": list(points), "n_points": int(member.sum()),
            "q_mbit": float(features.q_bits[member].sum() / MBIT),
            "mean_rate_mbps": float(features.rate_bps[member].mean() / MBIT) if member.any() else 0.0,
            "d_sum_m": float(d[member].sum()),
        })
    return {"strategy": assignment.strategy, "p1": assignment.p1, "scenario": scenario.name, "uavs": uavs}


def cmd_assign(args: argparse.Namespace) -> int:
    from ..assignment import get_strategy
    from ..scenario import load_scenario

    scenario = load_scenario(args.scenario)
    strategy = get_strategy(args.strategy, seed=args.seed)
    report = assignment_report(scenario, strategy.assign(scenario))
    if args.json:
        print_json(report)
        return 0
    total_q = sum(u["q_mbit"] for u in report["uavs"])
    qs = [u["q_mbit"] for u in report["uavs"]]
    print(f"{args.scenario}: strategy {report['strategy']} (seed {args.seed}), P1 = {report['p1']:.4f}, "
          f"volume imbalance (max - min) / total = {(max(qs) - min(qs)) / total_q if total_q else 0.0:.2%}")
    print_table(["uav", "n_points", "q_mbit", "mean_rate_mbps", "d_sum_m", "points"],
                [[u["id"], u["n_points"], u["q_mbit"], u["mean_rate_mbps"], u["d_sum_m"], " ".join(u["points"])]
                 for u in report["uavs"]])
    return 0
