"""``ebtas export PLAN --format ... --out DIR`` and ``ebtas mission show FILE``.

Both top-level commands live here: ``export`` re-exports a saved plan as MAVLink missions and map files,
``mission show`` prints a mission file's items, its length, its kinematic flight time at the commanded speeds,
the flight time the navigation model predicts for the vehicle (``ebtas_mav.vehicle``) and its speed profile.
"""
from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from .common import print_json, print_table


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="write a saved plan as MAVLink missions (.waypoints, .plan) and map files",
                       description="Export a plan.json as one mission per UAV: QGC WPL 110 (.waypoints), QGC "
                                   ".plan, and the timed path as GeoJSON / CSV.  Files are uav-<id>.<ext>.  Every "
                                   ".waypoints comes with the autopilot parameters the plan assumes (its vehicle "
                                   "profile), in the autopilot's names: uav-<id>.parm for ArduPilot (WPNAV_SPEED, "
                                   "ANGLE_MAX, ...; Mission Planner's NAME,VALUE format), uav-<id>.params for PX4 "
                                   "(MPC_XY_VEL_MAX, ...; QGroundControl's format), for `ebtas fly --set-params` "
                                   "or a ground station's parameter load.")
    p.add_argument("plan", type=Path, help="plan.json (or a folder holding one)")
    p.add_argument("--format", dest="formats", action="append", metavar="FMT",
                   help="waypoints, plan, geojson, csv, parm or params; repeat or comma-separate (default: waypoints,"
                        "plan; the autopilot's parameter file is added with waypoints)")
    p.add_argument("--out", required=True, type=Path, help="output folder (created if needed)")
    add_export_options(p)
    p.set_defaults(func=cmd_export)

    m = sub.add_parser("mission", help="inspect mission files", description="Inspect mission files.")
    ms = m.add_subparsers(dest="mission_command", metavar="SUBCOMMAND", required=True)
    show = ms.add_parser("show", help="items, length, flight time at the commanded speeds and speed profile",
                         description="Print a .waypoints or .plan file's items in a table, the mission's length, "
                                     "its kinematic flight time at the commanded speeds (top of climb to the end "
                                     "point, holds included) and its speed profile.")
    show.add_argument("file", type=Path)
    show.add_argument("--default-speed", type=float, default=10.0,
                      help="speed before the first DO_CHANGE_SPEED [m/s] (default 10, ArduCopter WPNAV_SPEED)")
    show.add_argument("--parm", type=Path, default=None,
                      help="the vehicle's parameter file for the predicted flight (default: the .parm beside FILE "
                           "if there is one, else the calibration vehicle)")
    show.add_argument("--json", action="store_true", help="machine-readable output")
    show.set_defaults(func=cmd_mission_show)


def add_export_options(p: argparse.ArgumentParser) -> None:
    """The mission-shaping options (shared with ``ebtas plan --out``, which may call this too)."""
    g = p.add_argument_group("mission shaping")
    g.add_argument("--tolerance-m", type=float, default=2.0, help="cross-track tolerance of the path "
                                                                   "simplification [m] (default 2)")
    g.add_argument("--speed-threshold", type=float, default=0.5,
                   help="smallest speed change that gets a DO_CHANGE_SPEED [m/s] (default 0.5)")
    g.add_argument("--end", choices=["land", "rtl"], default="land",
                   help="finish with NAV_LAND at the end point (default) or a waypoint there and RTL")
    g.add_argument("--fit-budget", action="store_true",
                   help="tighten the simplification until each mission has at most --item-budget items")
    g.add_argument("--item-budget", type=int, default=700, help="warn above this many items (default 700)")
    g.add_argument("--firmware", choices=["ardupilot", "px4"], default=None,
                   help="the autopilot the missions are written for (default: the plan vehicle's, "
                        "[vehicle] autopilot)")
    g.add_argument("--fractional-holds", action="store_true",
                   help="keep hold times exact instead of whole seconds rounded up (PX4 accepts fractions)")


def export_options_from_args(args: argparse.Namespace):
    from mission_export.export import ExportOptions

    return ExportOptions(tolerance_m=args.tolerance_m, speed_threshold_mps=args.speed_threshold,
                         end_action=args.end, fit_budget=args.fit_budget, item_budget=args.item_budget,
                         firmware=args.firmware, whole_second_holds=not args.fractional_holds)


def _formats(raw: list[str] | None, autopilot: str) -> tuple[str, ...]:
    """The formats asked for; a ``.waypoints`` always gets its parameter file (the parameters it is timed for:
    ``.parm`` for ArduPilot, ``.params`` for PX4)."""
    from mission_export.export import DEFAULT_FORMATS, with_parameter_file

    if not raw:
        return with_parameter_file(DEFAULT_FORMATS, autopilot)
    out: list[str] = []
    for chunk in raw:
        out.extend(f.strip() for f in chunk.split(",") if f.strip())
    return with_parameter_file(out, autopilot)


def cmd_export(args: argparse.Namespace) -> int:
    from mission_export.export import MissionBudgetWarning, build_missions, plan_export_options, write_mission
    from mission_export.timing import mission_timing

    from ..plan import load_plan

    plan = load_plan(args.plan)
    options = plan_export_options(plan, export_options_from_args(args))
    formats = _formats(args.formats, options.firmware)
    from mission_export.export import FORMATS
    from mission_export.errors import ExportError

    for f in formats:
        if f not in FORMATS:
            raise ExportError(f"--format: unknown format {f!r}; choose from {', '.join(FORMATS)}")
    args.out.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MissionBudgetWarning)  # printed below from Mission.warnings
        missions = build_missions(plan, options)
    rows = []
    for uav_id, mission in missions.items():
        written = [write_mission(mission, args.out, fmt, options) for fmt in formats]
        timing = mission_timing(mission.items)
        planned = plan.uav(uav_id).time_s
        rows.append([uav_id, len(mission.items), len(timing.speed_profile), round(timing.length_m, 1),
                     round(planned, 1), round(timing.flight_time_s, 1),
                     f"{100 * (timing.flight_time_s - planned) / planned:+.2f}%" if planned else "-",
                     " ".join(p.name for p in written)])
        for note in mission.warnings:
            print(f"ebtas: warning: {note}", file=sys.stderr)
    print(f"exported {len(missions)} missions to {args.out}")
    print_table(["uav", "items", "speed_changes", "length_m", "planned_s", "mission_s", "diff", "files"], rows)
    return 0


def _read_mission_file(path: Path):
    from mission_export.errors import MissionFileError

    suffix = path.suffix.lower()
    if suffix == ".plan":
        from mission_export.qgc_plan import read_plan_file

        return read_plan_file(path)
    if suffix in (".waypoints", ".txt", ".mission"):
        from mission_export.qgc_wpl import read_waypoints

        return read_waypoints(path)
    raise MissionFileError(f"{path}: unknown mission file type {suffix!r} (use .waypoints or .plan)")


def predicted_flight(items, parm: Path | None) -> dict:
    """The flight the navigation model predicts for ``items`` on the vehicle of ``parm`` (a .parm file), else the
    calibration vehicle: reach time of each item from the top of the take-off climb, and the flight time."""
    from ebtas_mav.vehicle import VehicleProfile
    from mission_export.flown import predict_flight
    from mission_export.param_file import read_param_file

    profile, source = VehicleProfile(), "the calibration vehicle (ArduCopter SITL, ANGLE_MAX 60 deg)"
    if parm is not None:
        profile, source = VehicleProfile.from_parameters(read_param_file(parm)), f"the parameters in {parm}"
    track = predict_flight(items, profile)
    takeoff = next((it.seq for it in items if it.command == 22 and it.seq in track.reached), None)
    t0 = track.reached[takeoff] if takeoff is not None else 0.0
    waypoints = [it.seq for it in items if it.command in (16, 82, 19) and it.seq in track.reached]
    end = track.reached[waypoints[-1]] if waypoints else t0
    return {"vehicle": source, "hold_speed_mps": profile.hold_speed_mps, "flight_time_s": end - t0,
            "reached_s": {seq: t - t0 for seq, t in track.reached.items()}}


def mission_summary(items, default_speed_mps: float, parm: Path | None = None) -> dict:
    """The data ``ebtas mission show --json`` prints."""
    from mission_export.items import command_name
    from mission_export.timing import mission_timing

    timing = mission_timing(items, default_speed_mps)
    arrival = {s.seq: s for s in timing.steps}
    predicted = predicted_flight(items, parm)
    return {
        "predicted": {k: v for k, v in predicted.items() if k != "reached_s"},
        "items": [{"seq": it.seq, "command": it.command, "name": command_name(it.command), "frame": it.frame,
                   "params": [it.param1, it.param2, it.param3, it.param4], "lat": it.x, "lon": it.y, "alt": it.z,
                   "arrival_s": arrival[it.seq].arrival_s if it.seq in arrival else None,
                   "predicted_s": predicted["reached_s"].get(it.seq)}
                  for it in items],
        "n_items": len(items),
        "length_m": timing.length_m,
        "flight_time_s": timing.flight_time_s,
        "hold_s": timing.hold_s,
        "speed_profile": [{"seq": seq, "speed_mps": v} for seq, v in timing.speed_profile],
        "default_speed_used": timing.default_speed_used,
    }


def cmd_mission_show(args: argparse.Namespace) -> int:
    items = _read_mission_file(args.file)
    parm = args.parm
    if parm is None and args.file.with_suffix(".parm").exists():
        parm = args.file.with_suffix(".parm")
    summary = mission_summary(items, args.default_speed, parm)
    if args.json:
        print_json(summary)
        return 0
    rows = []
    for it in summary["items"]:
        p = it["params"]
        rows.append([it["seq"], it["name"], it["frame"], f"{p[0]:.6g}", f"{p[1]:.6g}", f"{it['lat']:.7f}",
                     f"{it['lon']:.7f}", f"{it['alt']:.2f}",
                     "" if it["arrival_s"] is None else f"{it['arrival_s']:.1f}",
                     "" if it["predicted_s"] is None else f"{it['predicted_s']:.1f}"])
    print(f"{args.file}: {summary['n_items']} items (seq 0 = home)")
    print_table(["seq", "command", "frame", "p1", "p2", "lat", "lon", "alt_m", "arrival_s", "flown_s"], rows)
    pred = summary["predicted"]
    print(f"length {summary['length_m']:.1f} m; flight time at the commanded speeds {summary['flight_time_s']:.1f} s"
          f" (top of climb to the end point, {summary['hold_s']:.0f} s of holds)")
    print(f"predicted flown time {pred['flight_time_s']:.1f} s "
          f"({pred['flight_time_s'] / summary['flight_time_s']:.2f}x the commanded) by the navigation model for "
          f"{pred['vehicle']}, which holds {pred['hold_speed_mps']:.1f} m/s; flown_s: when each item is reached"
          if summary["flight_time_s"] > 0 else f"predicted flown time {pred['flight_time_s']:.1f} s")
    profile = summary["speed_profile"]
    if profile:
        speeds = [s["speed_mps"] for s in profile]
        print(f"speed profile: {len(profile)} changes, {min(speeds):.2f}..{max(speeds):.2f} m/s: "
              + ", ".join(f"#{s['seq']} {s['speed_mps']:.2f}" for s in profile[:12])
              + (" ..." if len(profile) > 12 else ""))
    else:
        print("speed profile: no DO_CHANGE_SPEED")
    if summary["default_speed_used"]:
        print(f"note: some legs fly before any DO_CHANGE_SPEED, timed at --default-speed {args.default_speed:g} m/s")
    return 0
