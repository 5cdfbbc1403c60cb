"""``ebtas sweep-balance``: total energy against the spread of the completion times, per strategy and lambda
(see :mod:`ebtas_mav.balance`)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .common import print_table, progress_enabled


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep-balance", help="energy against the spread of T_i per strategy and balance weight "
                                             "lambda (the Pareto picture to pick params.lambda_balance)",
                       description="Plan the scenario with each strategy at each balance weight lambda of P0 "
                                   "(sum_i E_i + phi T_i + lambda |T_i - T_avg|, J/s) and plot total energy "
                                   "against the spread (max T_i - min T_i) and the largest T_i.  lambda changes "
                                   "only EBTAS's outer loop, so the baselines are planned once.  Prints every "
                                   "point, the Pareto front and, per lambda, whether EBTAS has both the lowest "
                                   "energy and the smallest spread (the paper's claim); writes DIR/balance.json "
                                   "and DIR/balance.png.  The figures are the planner's (the point-mass "
                                   "optimum that P0 scores, `ebtas compare --figures ideal`), not the flyable "
                                   "ones.")
    p.add_argument("scenario", type=Path)
    p.add_argument("--lambda", dest="lambdas", default="0,1,10,100",
                   help="comma-separated balance weights lambda [J/s] (default 0,1,10,100)")
    p.add_argument("--strategies", default="region,shortest,ebtas",
                   help="comma-separated strategies (default region,shortest,ebtas)")
    p.add_argument("--workers", type=int, default=None, help="leg-solving processes (default: CPU count; 1 = "
                                                             "in-process)")
    p.add_argument("--seed", type=int, default=0, help="assignment seed (default 0)")
    p.add_argument("--no-outer-loop", action="store_true",
                   help="ebtas without its outer loop (then no strategy depends on lambda)")
    p.add_argument("--data-margin", type=float, default=0.05,
                   help="plan each leg to process (1 + margin) x Q (default 0.05)")
    p.add_argument("--out", required=True, type=Path, help="output directory (created if missing)")
    p.set_defaults(func=cmd_sweep_balance)


def cmd_sweep_balance(args: argparse.Namespace) -> int:
    from ..balance import (CLAIM_HEADERS, POINT_HEADERS, claim_rows, parse_lambdas, plot_balance, sweep_balance)
    from ..errors import ScenarioError
    from ..generate import PAPER_TABLES
    from ..planner import PlannerOptions
    from ..scenario import load_scenario

    lambdas = parse_lambdas(args.lambdas)
    strategies = tuple(s.strip() for s in args.strategies.split(",") if s.strip())
    if not strategies:
        raise ScenarioError(f"--strategies: no strategy in {args.strategies!r}")
    from ..assignment import get_strategy

    for s in strategies:
        get_strategy(s)  # an unknown name fails here, before any planning
    scenario = load_scenario(args.scenario)

    def progress(strategy: str, lam: float) -> None:
        if progress_enabled():
            print(f"planning {strategy} at lambda {lam:g} ...", file=sys.stderr, flush=True)

    sweep = sweep_balance(scenario, lambdas, strategies, seed=args.seed, workers=args.workers,
                          options=PlannerOptions(outer_loop=not args.no_outer_loop, data_margin=args.data_margin),
                          progress=progress)
    args.out.mkdir(parents=True, exist_ok=True)
    tmp = args.out / "balance.json.tmp"
    tmp.write_text(json.dumps(sweep.to_dict(), indent=2) + "\n", encoding="utf-8")
    tmp.replace(args.out / "balance.json")
    plot_balance(sweep, args.out / "balance.png", paper=PAPER_TABLES.get(scenario.name))
    from ..balance import point_rows

    print(f"{scenario.name}: {scenario.n_points} points, {scenario.n_uavs} UAVs, lambda "
          f"{', '.join(f'{v:g}' for v in lambdas)} J/s (* = on the Pareto front of energy and spread)")
    print_table(POINT_HEADERS, point_rows(sweep))
    rows = claim_rows(sweep)
    if rows:
        print("\nthe paper's claim (EBTAS lowest energy and smallest spread), per lambda:")
        print_table(CLAIM_HEADERS, rows)
    print(f"wrote balance.json, balance.png in {args.out}")
    return 0
