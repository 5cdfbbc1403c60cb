"""``ebtas scenario new | info | plot``."""
from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from ..errors import ScenarioError
from .common import print_json, print_table


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scenario", help="create, inspect and draw scenario files",
                       description="Create, inspect and draw scenario files (TOML or JSON).")
    ss = p.add_subparsers(dest="scenario_command", metavar="SUBCOMMAND", required=True)

    from ..generate import PRESETS

    new = ss.add_parser("new", help="write a paper preset or a random paper-like scenario",
                        description="Write one of the paper's scenarios or a random paper-like one: square map, "
                                    "jittered-grid cruise points, honeycomb GBSs, shared start/end at opposite "
                                    "corners.")
    new.add_argument("--preset", required=True, choices=[*PRESETS, "random"])
    new.add_argument("--points", type=int, default=20, help="cruise points K (random only; default 20)")
    new.add_argument("--uavs", type=int, default=2, help="UAVs N (random only; default 2)")
    q = new.add_mutually_exclusive_group()
    q.add_argument("--q-mbit", type=float, help="the same data volume at every point [Mbit] (random only)")
    q.add_argument("--q-range", type=_q_range, default=(50.0, 500.0),
                   help="uniform data volume range LO,HI [Mbit] (random only; default 50,500)")
    new.add_argument("--map-m", type=float, default=2000.0, help="side of the square map [m] (default 2000)")
    new.add_argument("--gbs-spacing-m", type=float, default=500.0, help="honeycomb spacing [m] (default 500)")
    new.add_argument("--seed", type=int, default=None, help="layout seed (default: the preset's own, or 0)")
    new.add_argument("-o", "--output", required=True, type=Path, help="file to write (.toml or .json)")
    new.set_defaults(func=cmd_new)

    info = ss.add_parser("info", help="validate a scenario and print counts, derived physics and rates")
    info.add_argument("file", type=Path)
    info.add_argument("--json", action="store_true", help="machine-readable output")
    info.set_defaults(func=cmd_info)

    plot = ss.add_parser("plot", help="draw points (labelled with Q), GBSs and a rate heat map (paper Fig. 4)")
    plot.add_argument("file", type=Path)
    plot.add_argument("-o", "--output", required=True, type=Path, help="PNG to write")
    plot.set_defaults(func=cmd_plot)


def _q_range(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO,HI in Mbit, got {text!r}") from None
    return lo, hi


def cmd_new(args: argparse.Namespace) -> int:
    from ..generate import preset_scenario, provenance, random_scenario
    from ..scenario import save_scenario

    if args.output.suffix.lower() not in (".toml", ".json"):
        raise ScenarioError(f"{args.output}: the output must end in .toml or .json")
    if args.preset == "random":
        if args.points < 1:
            raise ScenarioError(f"--points must be >= 1, got {args.points}")
        if args.uavs < 1 or args.uavs > args.points:
            raise ScenarioError(f"--uavs must be within 1..{args.points} (the points), got {args.uavs}")
        scenario = random_scenario(args.points, args.uavs, 0 if args.seed is None else args.seed, args.q_mbit,
                                   args.q_range, args.map_m, args.gbs_spacing_m)
    else:
        scenario = preset_scenario(args.preset, args.map_m, args.gbs_spacing_m, args.seed)
    command = "ebtas " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:] else "ebtas scenario new"
    header = f"{scenario.description}\n{provenance(command)}"
    save_scenario(scenario, args.output, header=header)
    print(f"wrote {args.output}: {scenario.n_points} cruise points, {len(scenario.gbs)} GBSs, "
          f"{scenario.n_uavs} UAVs")
    return 0


def scenario_info(scenario) -> dict:
    """The data of ``ebtas scenario info --json``."""
    from ..physics.channel import best_gbs_rate
    from ..physics.propulsion import (hover_power, max_endurance_speed, max_range_speed, min_energy_per_metre,
                                      propulsion_power)

    p = scenario.params
    rate, idx = best_gbs_rate(scenario.point_xy, scenario.gbs_xy, p)
    v_me, v_mr = max_endurance_speed(p), max_range_speed(p)
    return {
        "name": scenario.name,
        "counts": {"points": scenario.n_points, "uavs": scenario.n_uavs, "gbs": len(scenario.gbs)},
        "c_max": scenario.c_max,
        "total_q_mbit": float(sum(pt.q_mbit for pt in scenario.cruise_points)),
        "origin": {"lat": scenario.origin.lat, "lon": scenario.origin.lon, "alt_m": scenario.origin.alt_m},
        "propulsion": {"hover_w": hover_power(p), "v_me_mps": v_me, "p_me_w": float(propulsion_power(v_me, p)),
                       "v_mr_mps": v_mr, "p_mr_w": float(propulsion_power(v_mr, p)),
                       "min_energy_per_m_j": min_energy_per_metre(p)},
        "v_max_mps": p.v_max_mps,
        "cruise_points": [{"id": pt.id, "east_m": pt.east_m, "north_m": pt.north_m, "q_mbit": pt.q_mbit,
                           "best_gbs": scenario.gbs[int(i)].id, "rate_mbps": float(r) / 1e6}
                          for pt, r, i in zip(scenario.cruise_points, rate, idx)],
        "gbs": [{"id": g.id, "east_m": g.east_m, "north_m": g.north_m} for g in scenario.gbs],
        "uavs": [{"id": u.id, "start_id": u.start_id, "start_enu_m": list(u.start), "end_id": u.end_id,
                  "end_enu_m": list(u.end)} for u in scenario.uavs],
    }


def cmd_info(args: argparse.Namespace) -> int:
    from ..scenario import load_scenario

    scenario = load_scenario(args.file)
    info = scenario_info(scenario)
    if args.json:
        print_json(info)
        return 0
    c = info["counts"]
    pr = info["propulsion"]
    print(f"{args.file}: {scenario.name}  {scenario.description}".rstrip())
    print(f"  {c['points']} cruise points ({info['total_q_mbit']:.0f} Mbit in all), {c['gbs']} GBSs, "
          f"{c['uavs']} UAVs, c_max {info['c_max']}")
    print(f"  origin {info['origin']['lat']:.7f}, {info['origin']['lon']:.7f}, ground {info['origin']['alt_m']} m AMSL")
    print(f"  hover {pr['hover_w']:.2f} W; max-endurance {pr['v_me_mps']:.2f} m/s at {pr['p_me_w']:.2f} W; "
          f"max-range {pr['v_mr_mps']:.2f} m/s at {pr['p_mr_w']:.2f} W = {pr['min_energy_per_m_j']:.3f} J/m; "
          f"V_max {info['v_max_mps']:g} m/s")
    for u in info["uavs"]:
        print(f"  UAV {u['id']}: {u['start_id']} {tuple(u['start_enu_m'])} -> {u['end_id']} {tuple(u['end_enu_m'])}")
    print_table(["point", "east_m", "north_m", "q_mbit", "best_gbs", "rate_mbps"],
                [[p["id"], p["east_m"], p["north_m"], p["q_mbit"], p["best_gbs"], p["rate_mbps"]]
                 for p in info["cruise_points"]])
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from ..plots import plot_scenario
    from ..scenario import load_scenario

    scenario = load_scenario(args.file)
    plot_scenario(scenario, args.output)
    print(f"wrote {args.output}")
    return 0
