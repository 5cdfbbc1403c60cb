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

    from ..generate import DEFAULT_LAYOUT, LAYOUTS, PRESETS
    from ..sites import DEFAULT_MAX_DISTANCE_M, DEFAULT_MERGE_M, DEFAULT_RADIOS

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
    new.add_argument("--layout", choices=list(LAYOUTS), default=None,
                     help="GBS layout: " + ", ".join(f"{n} (honeycomb {s:g} m)" for n, s in LAYOUTS.items())
                          + f"; default {DEFAULT_LAYOUT}, calibrated to the paper's Table I (docs/DECISIONS.md)")
    new.add_argument("--gbs-spacing-m", type=float, default=None,
                     help="honeycomb spacing [m]; overrides --layout")
    new.add_argument("--seed", type=int, default=None, help="layout seed (default: the preset's own, or 0)")
    new.add_argument("--autopilot", choices=["ardupilot", "px4"], default=None,
                     help="the autopilot the UAVs fly: its default vehicle goes in [vehicle] (default ardupilot: "
                          "the ArduCopter calibration vehicle; px4: PX4 1.15.4's defaults)")
    new.add_argument("--battery-wh", type=float, default=None,
                     help="usable battery per UAV [Wh], written as it is (default: sized so that the scenario "
                          "plans: the vehicle's 100 Wh where it carries the estimated routes x 1.25, or else the "
                          "largest need of the scenario's plan with 5 %% to spare; else the least 5 Wh step that "
                          "carries that need so)")
    new.add_argument("--reserve-fraction", type=float, default=None,
                     help="share of the battery kept in reserve (default 0.2); the battery is sized with it")
    new.add_argument("-o", "--output", required=True, type=Path, help="file to write (.toml or .json)")
    new.set_defaults(func=cmd_new)

    imp = ss.add_parser("import", help="make a scenario from a real site: points and cell sites in lat/lon",
                        description="Make a scenario from a real site: inspection points (GeoJSON Point features, "
                                    "CSV with lat/lon/Q columns, or KML placemarks) and ground base stations (a CSV "
                                    "of cell sites in OpenCelliD's layout, or GeoJSON points), converted to east/"
                                    "north metres about the origin with pymap3d (WGS84); the scenario keeps the "
                                    "geodetic positions too.")
    imp.add_argument("--points", required=True, type=Path, help="inspection points: .geojson/.json, .csv or .kml")
    imp.add_argument("--gbs", required=True, type=Path, help="cell sites: .csv (OpenCelliD layout) or .geojson")
    imp.add_argument("--uavs", required=True, type=int, help="number of UAVs N")
    imp.add_argument("--start", required=True, help="LAT,LON where every UAV starts (also the default origin)")
    imp.add_argument("--end", help="LAT,LON where every UAV ends (default: the start)")
    imp.add_argument("--no-fly", type=Path, help="no-fly zones: GeoJSON Polygon features")
    imp.add_argument("--no-fly-margin-m", type=float, default=None,
                     help="margin kept around each zone [m] (default: the zone's margin_m property, else 20)")
    imp.add_argument("--q-property", default="q_mbit",
                     help="property / column / ExtendedData name of each point's data volume [Mbit] (default q_mbit)")
    imp.add_argument("--gbs-radio", default=",".join(DEFAULT_RADIOS),
                     help=f"cell radio types kept, comma-separated, or 'all' (default {','.join(DEFAULT_RADIOS)})")
    imp.add_argument("--gbs-max-m", type=float, default=DEFAULT_MAX_DISTANCE_M,
                     help=f"keep cell sites within this distance of the nearest point [m] (default "
                          f"{DEFAULT_MAX_DISTANCE_M:g})")
    imp.add_argument("--gbs-merge-m", type=float, default=DEFAULT_MERGE_M,
                     help=f"cells closer than this are one site [m] (default {DEFAULT_MERGE_M:g})")
    imp.add_argument("--origin", help="LAT,LON of the local east/north frame (default: the start)")
    imp.add_argument("--ground-alt-m", type=float, default=488.0,
                     help="ground altitude AMSL at the origin [m] (home altitude of the missions; default 488, the "
                          "SITL field's)")
    imp.add_argument("--name", help="scenario name (default: the output file's stem)")
    imp.add_argument("-o", "--output", required=True, type=Path, help="file to write (.toml or .json)")
    imp.set_defaults(func=cmd_import)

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
    from ..generate import layout_spacing, preset_scenario, provenance, random_scenario
    from ..scenario import save_scenario

    if args.output.suffix.lower() not in (".toml", ".json"):
        raise ScenarioError(f"{args.output}: the output must end in .toml or .json")
    if args.layout is not None and args.gbs_spacing_m is not None:
        raise ScenarioError("--layout and --gbs-spacing-m exclude each other (a layout is a spacing)")
    spacing = layout_spacing(args.layout, args.gbs_spacing_m)
    if args.preset == "random":
        if args.points < 1:
            raise ScenarioError(f"--points must be >= 1, got {args.points}")
        if args.uavs < 1 or args.uavs > args.points:
            raise ScenarioError(f"--uavs must be within 1..{args.points} (the points), got {args.uavs}")
        scenario = random_scenario(args.points, args.uavs, 0 if args.seed is None else args.seed, args.q_mbit,
                                   args.q_range, args.map_m, spacing)
    else:
        scenario = preset_scenario(args.preset, args.map_m, spacing, args.seed)
    from .plan import with_vehicle

    scenario = with_vehicle(scenario, args.battery_wh, args.reserve_fraction, args.autopilot)
    if args.battery_wh is not None:
        battery_note, took = (f"battery_wh = {args.battery_wh:g} (given with --battery-wh, not sized: `ebtas plan` "
                              "says if a UAV needs more)"), ""
    else:
        fmt = "json" if args.output.suffix.lower() == ".json" else "toml"
        scenario, sizing = _with_sized_battery(scenario, fmt)
        battery_note = sizing.describe()
        took = "" if sizing.seconds is None else f" (planned in {sizing.seconds:.0f} s)"
    command = "ebtas " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:] else "ebtas scenario new"
    header = f"{scenario.description}\n{provenance(command, spacing)}\nBattery: {battery_note}."
    save_scenario(scenario, args.output, header=header)
    print(f"wrote {args.output}: {scenario.n_points} cruise points, {len(scenario.gbs)} GBSs, "
          f"{scenario.n_uavs} UAVs; {battery_note}{took}")
    return 0


def _with_sized_battery(scenario, fmt: str = "toml"):
    """The scenario with a battery it plans with, and the :class:`~ebtas_mav.battery.BatterySizing` saying which
    and why.

    The screen (each UAV's estimated route energy x ``SCREEN_FACTOR``) settles most scenarios in a second or
    two; where it does not, the scenario as it will be read back from its ``fmt`` file is planned exactly as
    ``ebtas plan`` plans it by default (strategy ebtas, seed 0, the flyable figures; per-leg progress on a
    terminal) and the battery sized for that plan's largest need.  The planner does not look at the battery,
    so ``ebtas plan`` of the written file plans the same routes and figures and fits them."""
    import dataclasses
    import time

    from ..battery import size_battery

    sizing = size_battery(scenario)
    if sizing.raised:
        vehicle = scenario.vehicle
        print(f"sizing the battery: the estimate puts UAV {sizing.uav_id} at {sizing.need_j / 1e3:.0f} kJ, more "
              f"than the {vehicle.energy_budget_j / 1e3:.1f} kJ the vehicle's {vehicle.battery_wh:g} Wh allows; "
              f"planning its {scenario.n_points} points and {scenario.n_uavs} UAVs as `ebtas plan` does to size it",
              file=sys.stderr, flush=True)
        start = time.perf_counter()
        needs, figures = _planned_needs(_read_back(scenario, fmt))
        sizing = size_battery(scenario, needs, figures, time.perf_counter() - start)
    if sizing.raised:
        vehicle = dataclasses.replace(scenario.vehicle, battery_wh=sizing.battery_wh)
        scenario = dataclasses.replace(scenario, vehicle=vehicle)
    return scenario, sizing


def _read_back(scenario, fmt: str):
    """The scenario as ``ebtas plan`` will read it from its written file (floats round-trip exactly; the check
    is cheap and keeps the sizing's plan the very one of the file)."""
    import json
    import tomllib

    from ..scenario import dumps_scenario, scenario_from_dict

    text = dumps_scenario(scenario, fmt)
    return scenario_from_dict(json.loads(text) if fmt == "json" else tomllib.loads(text), scenario.name)


def _planned_needs(scenario) -> tuple[dict[str, float], str]:
    """UAV id -> need [J] of the plan ``ebtas plan`` makes of ``scenario`` by default, and what its E_i are."""
    from ..battery import battery_use
    from ..executors import open_executor
    from .plan import PlanRequest, load_flyable, plan_scenario

    request = PlanRequest()
    load_flyable()
    with open_executor() as executor:
        plan = plan_scenario(scenario, "ebtas", request, executor)
    uses = battery_use(plan, request.figures)
    return {b.uav_id: b.need_j for b in uses}, uses[0].figures


def cmd_import(args: argparse.Namespace) -> int:
    from ..scenario import Origin, save_scenario
    from ..geodesy import geodetic_to_horizontal
    from ..sites import build_site_scenario, parse_lat_lon, read_cell_sites, read_points, select_cell_sites

    if args.output.suffix.lower() not in (".toml", ".json"):
        raise ScenarioError(f"{args.output}: the output must end in .toml or .json")
    for flag, value in (("--gbs-max-m", args.gbs_max_m), ("--gbs-merge-m", args.gbs_merge_m)):
        if not value >= 0:
            raise ScenarioError(f"{flag} must be >= 0, got {value!r}")
    start = parse_lat_lon(args.start, "--start")
    end = parse_lat_lon(args.end, "--end") if args.end else start
    o_lat, o_lon = parse_lat_lon(args.origin, "--origin") if args.origin else start
    origin = Origin(o_lat, o_lon, float(args.ground_alt_m))
    points = read_points(args.points, args.q_property)
    cells = read_cell_sites(args.gbs)
    radios = None if args.gbs_radio.strip().lower() == "all" else [r for r in args.gbs_radio.split(",") if r.strip()]
    stats: dict = {}
    point_xy = geodetic_to_horizontal([p.lat for p in points], [p.lon for p in points], origin)
    stations = select_cell_sites(cells, point_xy, origin, radios, args.gbs_max_m, args.gbs_merge_m,
                                 source=str(args.gbs), stats=stats)
    zones = None
    if args.no_fly is not None:
        from ..nofly import load_no_fly_geojson

        kw = {} if args.no_fly_margin_m is None else {"margin_m": args.no_fly_margin_m}
        zones = load_no_fly_geojson(args.no_fly, origin, **kw)
    name = args.name or args.output.stem
    command = "ebtas " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:] else "ebtas scenario import"
    description = (f"site: {len(points)} points from {args.points.name}, {len(stations)} GBSs from {args.gbs.name}"
                   + (f", no-fly zones from {args.no_fly.name}" if args.no_fly else ""))
    scenario = build_site_scenario(points, stations, args.uavs, start, end, origin, name, description, no_fly=zones)
    header = (f"{description}\nGenerated by: {command}\nPositions: east/north metres about the origin on its "
              "ground tangent plane (pymap3d, WGS84); lat/lon are the imported positions.")
    save_scenario(scenario, args.output, header=header)
    print(f"wrote {args.output}: {scenario.n_points} cruise points, {len(scenario.gbs)} GBSs (of {stats['rows']} "
          f"cell rows: {stats['other_radio']} of other radio types, {stats['too_far']} beyond {args.gbs_max_m:g} m, "
          f"{stats['merged']} merged into a site within {args.gbs_merge_m:g} m), {scenario.n_uavs} UAVs"
          + (f", {len(zones)} no-fly zones" if zones else "")
          + f"; origin {origin.lat:.7f}, {origin.lon:.7f}, {origin.alt_m:g} m AMSL")
    return 0


def _geo(item) -> dict:
    return {} if getattr(item, "lat", None) is None else {"lat": item.lat, "lon": item.lon}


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
        "cruise_points": [{"id": pt.id, "east_m": pt.east_m, "north_m": pt.north_m, **_geo(pt), "q_mbit": pt.q_mbit,
                           "best_gbs": scenario.gbs[int(i)].id, "rate_mbps": float(r) / 1e6}
                          for pt, r, i in zip(scenario.cruise_points, rate, idx)],
        "gbs": [{"id": g.id, "east_m": g.east_m, "north_m": g.north_m, **_geo(g)} for g in scenario.gbs],
        "uavs": [{"id": u.id, "start_id": u.start_id, "start_enu_m": list(u.start), "end_id": u.end_id,
                  "end_enu_m": list(u.end),
                  **({} if getattr(u, "start_geo", None) is None else {"start_geo": list(u.start_geo)}),
                  **({} if getattr(u, "end_geo", None) is None else {"end_geo": list(u.end_geo)})}
                 for u in scenario.uavs],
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
        geo = "".join(f" ({u[k][0]:.7f}, {u[k][1]:.7f})" if k in u else "" for k in ("start_geo",))
        geo_end = f" ({u['end_geo'][0]:.7f}, {u['end_geo'][1]:.7f})" if "end_geo" in u else ""
        print(f"  UAV {u['id']}: {u['start_id']} {tuple(u['start_enu_m'])}{geo} -> {u['end_id']} "
              f"{tuple(u['end_enu_m'])}{geo_end}")
    geodetic = any("lat" in p for p in info["cruise_points"] + info["gbs"])
    geo_cols = ["lat", "lon"] if geodetic else []

    def geo_of(item: dict) -> list:
        return [f"{item['lat']:.7f}", f"{item['lon']:.7f}"] if "lat" in item else (["-", "-"] if geodetic else [])

    print_table(["point", "east_m", "north_m", *geo_cols, "q_mbit", "best_gbs", "rate_mbps"],
                [[p["id"], p["east_m"], p["north_m"], *geo_of(p), p["q_mbit"], p["best_gbs"], p["rate_mbps"]]
                 for p in info["cruise_points"]])
    if geodetic:
        print_table(["gbs", "east_m", "north_m", "lat", "lon"],
                    [[g["id"], g["east_m"], g["north_m"], *geo_of(g)] for g in info["gbs"]])
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from ..plots import plot_scenario
    from ..scenario import load_scenario

    scenario = load_scenario(args.file)
    plot_scenario(scenario, args.output)
    print(f"wrote {args.output}")
    return 0
