"""``ebtas fly``, ``ebtas report`` and ``ebtas demo``: the tool's main job, plan -> export -> upload -> fly ->
telemetry -> report.

This module composes the three packages (planner, exporter, mock vehicle); it is the only one that does.
"""
from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
import sys
import time
from pathlib import Path

from ..errors import EbtasError, PlanFileError
from .common import add_real_autopilot_options, progress_enabled

FLIGHT_DIR = "flight"
DEFAULT_MOCK_SPEEDUP = 50.0
#: Exit status of a flight whose report has failed checks (a vehicle lost, data late, time off, ...).
EXIT_CHECKS_FAILED = 6


def register(sub: argparse._SubParsersAction) -> None:
    f = sub.add_parser("fly", help="upload every UAV's mission, fly them at once, record tlogs, write the report",
                       description="Fly a plan: upload each UAV's mission (verified by downloading it again), arm "
                                   "and start all vehicles at once, record every message to "
                                   "PLANDIR/flight/uav-<id>.tlog, then compare flown against planned and write "
                                   "PLANDIR/flight/report.json and report.png.  Exit status 0 only if every "
                                   f"check passes ({EXIT_CHECKS_FAILED} if some fail).")
    f.add_argument("plandir", type=Path, help="directory with plan.json (and uav-<id>.waypoints from export)")
    target = f.add_mutually_exclusive_group(required=True)
    target.add_argument("--mock", action="store_true", help="start a mock vehicle per UAV on 127.0.0.1 and fly those")
    target.add_argument("--connect", nargs="+", metavar="URL",
                        help="vehicle addresses, one per UAV in plan order: udp:HOST:PORT (the vehicle listens "
                             "there), udpin:HOST:PORT (it sends to us) or tcp:HOST:PORT")
    _flight_options(f)
    f.add_argument("--set-params", action="store_true",
                   help="before the upload, set each vehicle's navigation parameters to what the plan assumes "
                        "(PLANDIR/uav-<id>.parm from `ebtas export`, else the plan's vehicle profile), read them "
                        "back and stop with an error if one differs.  Without it the pre-flight check only reads "
                        "them: before arming it stops (exit 2) when the mission commands a speed the vehicle's "
                        "ANGLE_MAX cannot hold, and warns about every other parameter that differs from the plan's "
                        "profile.  Parameters always go through pymavlink, also with --client mavsdk")
    f.set_defaults(func=cmd_fly)

    r = sub.add_parser("report", help="rebuild the flight report from PLANDIR/flight/*.tlog",
                       description="Rebuild PLANDIR/flight/report.json and report.png from the recorded tlogs and "
                                   "print the tables.")
    r.add_argument("plandir", type=Path)
    r.add_argument("--json", action="store_true", help="print report.json instead of the tables")
    r.add_argument("--no-plot", action="store_true", help="skip report.png")
    r.set_defaults(func=cmd_report)

    d = sub.add_parser("demo", help="plan the paper's 2-UAV scenario, export, fly it on mock vehicles, report",
                       description="The whole job on the paper's 2-UAV / 20-point scenario (Fig. 7's data "
                                   "volumes): plan with EBTAS, export the missions, fly them on mock vehicles at a "
                                   "high speed-up and print the flight report.")
    d.add_argument("--out", type=Path, default=Path("ebtas-demo"), help="output directory (default ./ebtas-demo)")
    d.add_argument("--workers", type=int, default=None, help="leg-solving processes (default: CPU count)")
    _flight_options(d)
    d.set_defaults(func=cmd_demo, mock=True, connect=None)


def _flight_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--speedup", type=float, default=None,
                   help=f"simulated seconds per wall second of the mock (default {DEFAULT_MOCK_SPEEDUP:g} with "
                        "--mock, 1 otherwise); sets the telemetry rates and deadlines")
    p.add_argument("--client", choices=["pymavlink", "mavsdk"], default="pymavlink",
                   help="mission client: our pymavlink implementation (default) or MAVSDK")
    p.add_argument("--loss", type=float, default=0.0, help="mock only: packet loss to inject, both ways (0..1)")
    p.add_argument("--autopilot", choices=["ardupilot", "px4"], default=None,
                   help="mock only: the vehicle flavour (default: the plan vehicle's autopilot)")
    add_real_autopilot_options(p, "mock only, ")
    p.add_argument("--upload-retry", type=float, default=None, metavar="S",
                   help="wall seconds to keep retrying an upload that a vehicle still starting up refuses at the "
                        "item count (NO_SPACE, DENIED, ERROR) before it is an error (default 10)")
    p.add_argument("--link-timeout", type=float, default=5.0,
                   help="wall seconds of silence after which a vehicle counts as lost (default 5)")
    p.add_argument("--no-plot", action="store_true", help="skip report.png")


# ------------------------------------------------------------------------------------------- commands
def cmd_fly(args: argparse.Namespace) -> int:
    from ..plan import load_plan

    plan = load_plan(args.plandir)
    return fly_plan(plan, args.plandir, FlyRequest.from_args(args))


def cmd_report(args: argparse.Namespace) -> int:
    from mission_export.report import build_report, format_report, plot_report, write_report

    from ..plan import load_plan

    plan = load_plan(args.plandir)
    flight_dir = args.plandir / FLIGHT_DIR
    if not flight_dir.is_dir():
        raise PlanFileError(f"{flight_dir}: no flight recorded (run `ebtas fly {args.plandir} --mock` first)")
    report, logs = build_report(plan, flight_dir)
    write_report(report, flight_dir)
    if not args.no_plot:
        plot_report(plan, logs, report, flight_dir / "report.png")
    if args.json:
        json.dump(report.to_dict(), sys.stdout, indent=1)
        sys.stdout.write("\n")
    else:
        print(format_report(report), end="")
    return 0 if report.ok else EXIT_CHECKS_FAILED


def cmd_demo(args: argparse.Namespace) -> int:
    from mission_export.export import export_plan

    from ..generate import preset_scenario
    from ..plan import save_plan
    from ..planner import plan_fleet
    from .plan import with_flyable

    started = time.monotonic()
    scenario = preset_scenario("paper-2uav-fig7")
    print(f"demo: planning {scenario.name} ({scenario.n_points} cruise points, {scenario.n_uavs} UAVs) with EBTAS",
          flush=True)
    plan = with_flyable(plan_fleet(scenario, strategy="ebtas", seed=0, workers=args.workers))
    args.out.mkdir(parents=True, exist_ok=True)
    save_plan(plan, args.out / "plan.json")
    export_plan(plan, args.out)
    figures = plan.figures()
    print(f"demo: planned in {time.monotonic() - started:.0f} s: " + ", ".join(
        f"UAV {u.id} {len(u.points)} points {figures[u.id][0]:.0f} s {figures[u.id][1] / 1e3:.1f} kJ as flown "
        f"(idealised {u.time_s:.0f} s {u.energy_j / 1e3:.1f} kJ)" for u in plan.uavs)
        + f"; missions in {args.out}", flush=True)
    code = fly_plan(plan, args.out, FlyRequest.from_args(args))
    print(f"demo: finished in {time.monotonic() - started:.0f} s; report in {args.out / FLIGHT_DIR / 'report.json'}")
    return code


# ------------------------------------------------------------------------------------------- the flight
def load_missions(plan, plandir: Path) -> dict[str, list]:
    """Each UAV's items: the exported ``uav-<id>.waypoints`` if present (what `ebtas export` wrote), else built
    from the plan with the default export options."""
    from mission_export.export import build_missions, mission_file_name
    from mission_export.qgc_wpl import read_waypoints

    files = {u.id: plandir / mission_file_name(u.id, "waypoints") for u in plan.uavs}
    if all(p.exists() for p in files.values()):
        return {uid: read_waypoints(p) for uid, p in files.items()}
    return {uid: m.items for uid, m in build_missions(plan).items()}


def _preflight(plan, plandir: Path, missions: dict, addresses: dict, set_params: bool) -> None:
    """Set (``--set-params``) and check every vehicle's navigation parameters before the flight
    (:func:`mission_export.gcs.params.prepare_fleet`): one line per UAV; raises on what cannot be flown."""
    from mission_export.export import plan_vehicle
    from mission_export.gcs.params import prepare_fleet

    for r in prepare_fleet(plan_vehicle(plan), missions, addresses, plandir, set_params):
        if r.warnings:
            print(f"ebtas: warning: pre-flight: {r.line()}", file=sys.stderr, flush=True)
        else:
            print(f"fly: pre-flight: {r.line()}", flush=True)


@dataclass(frozen=True)
class FlyRequest:
    """How ``ebtas fly`` and ``ebtas demo`` fly a plan: on mock vehicles or at the ``connect`` addresses, with
    which client, and the mock's options (:func:`fly_plan`)."""

    mock: bool
    connect: tuple[str, ...] = ()
    client: str = "pymavlink"
    speedup: float | None = None        #: default: DEFAULT_MOCK_SPEEDUP with the mock, 1 otherwise
    loss: float = 0.0
    autopilot: str | None = None        #: the mock's flavour (None: the plan vehicle's autopilot)
    nav_model: str = "ardupilot"
    refuse_uploads_s: float | None = None
    upload_retry_s: float | None = None
    link_timeout_s: float = 5.0
    plot: bool = True
    set_params: bool = False

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss < 1.0:
            raise EbtasError(f"--loss: a probability in [0, 1), got {self.loss!r}")
        if self.link_timeout_s <= 0:
            raise EbtasError(f"--link-timeout: must be > 0, got {self.link_timeout_s!r}")
        if self.refuse_uploads_s is not None and not self.refuse_uploads_s >= 0:
            raise EbtasError(f"--refuse-uploads-s: must be >= 0 simulated seconds, got {self.refuse_uploads_s!r}")

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> "FlyRequest":
        return cls(mock=bool(args.mock), connect=tuple(args.connect or ()), client=args.client, speedup=args.speedup,
                   loss=args.loss, autopilot=args.autopilot, nav_model=args.nav_model,
                   refuse_uploads_s=args.refuse_uploads_s, upload_retry_s=args.upload_retry,
                   link_timeout_s=args.link_timeout, plot=not args.no_plot,
                   set_params=getattr(args, "set_params", False))

    @property
    def effective_speedup(self) -> float:
        if self.speedup is not None:
            return self.speedup
        return DEFAULT_MOCK_SPEEDUP if self.mock else 1.0


def fly_plan(plan, plandir: Path, request: FlyRequest) -> int:
    """The main job: pre-flight check, upload, fly every UAV at once, record, report; the exit status."""
    from mission_export.gcs.flight import FlightOptions, fly_fleet
    from mission_export.report import build_report, format_report, plot_report, write_report

    uav_ids = [u.id for u in plan.uavs]
    speedup = request.effective_speedup
    options = FlightOptions(client=request.client, speedup=speedup, link_timeout_s=request.link_timeout_s,
                            **({} if request.upload_retry_s is None else {"startup_retry_s": request.upload_retry_s}))
    missions = load_missions(plan, plandir)
    expected = {u.id: u.time_s + 2 * plan.params.h_uav_m for u in plan.uavs}  # + climb and descent, generously
    flight_dir = plandir / FLIGHT_DIR
    fleet = None
    if request.mock:
        from sitl_mock.fleet import MockFleetProcess, refuse_uploads_s

        order = [u.id for u in plan.scenario.uavs]
        flavour = request.autopilot or plan.scenario.vehicle.autopilot
        # the vehicles run in a process of their own, as a simulator does: in this one they would compete with
        # the clients for the interpreter's lock
        fleet = MockFleetProcess(len(order), scenario=plan.scenario, speedup=speedup, loss=request.loss,
                                 autopilot=flavour, nav_model=request.nav_model,
                                 mission_refuse_until_s=refuse_uploads_s(flavour, speedup,
                                                                         request.refuse_uploads_s))
        fleet.start()
        addresses = {uid: fleet.addresses[order.index(uid)] for uid in uav_ids}
    else:
        if len(request.connect) != len(uav_ids):
            raise EbtasError(f"--connect: {len(request.connect)} address(es) for {len(uav_ids)} UAVs "
                             f"({', '.join(uav_ids)}); give one per UAV in plan order")
        from mission_export.gcs.connection import parse_address

        for address in request.connect:  # a kind the client cannot use: one line now (exit 2), not a timeout
            parse_address(address, request.client)
        addresses = dict(zip(uav_ids, request.connect))
    print(f"fly: {len(uav_ids)} UAVs ({request.client}, speedup {speedup:g}"
          + (f", loss {request.loss:g}" if request.loss else "") + "): "
          + ", ".join(f"{u} -> {addresses[u]} ({len(missions[u])} items)" for u in uav_ids), flush=True)
    try:
        _preflight(plan, plandir, missions, addresses, request.set_params)
        from mission_export.qgc_plan import no_fly_fence_polygons

        zones = no_fly_fence_polygons(plan.scenario)
        outcomes = fly_fleet(missions, addresses, flight_dir, options, expected, show_progress=progress_enabled(),
                             fences={u: zones for u in missions} if zones else None)
    finally:
        if fleet is not None:
            fleet.stop()
    if fleet is not None and fleet.achieved_speedups:
        achieved = fleet.achieved_speedups
        print(f"fly: the mock vehicles ran at {min(achieved):.1f}-{max(achieved):.1f}x of the {speedup:g}x asked "
              "(slower when the machine cannot keep up: their clocks run in lockstep with the work done)", flush=True)
    (flight_dir / "outcomes.json").write_text(json.dumps([o.to_dict() for o in outcomes], indent=1) + "\n",
                                              encoding="utf-8")
    for o in outcomes:
        for note in getattr(o, "notes", ()):
            print(f"fly: warning: {note}", file=sys.stderr)
        line = f"fly: UAV {o.uav_id}: {o.status} after {o.wall_s:.1f} s wall, {o.messages} messages"
        print(line + (f" - {o.error}" if o.error else ""), flush=True)
    report, logs = build_report(plan, flight_dir, outcomes)
    path = write_report(report, flight_dir)
    if request.plot:
        plot_report(plan, logs, report, flight_dir / "report.png")
    print(format_report(report), end="")
    print(f"wrote {path}" + (f" and {flight_dir / 'report.png'}" if request.plot else ""))
    return 0 if report.ok else EXIT_CHECKS_FAILED
