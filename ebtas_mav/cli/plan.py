"""``ebtas plan``, ``ebtas compare`` and ``ebtas sweep-q``: the fleet planner and the paper's comparisons."""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

from .common import print_table, progress_enabled

COMPARE_STRATEGIES = ("region", "shortest", "ebtas")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plan", help="plan a fleet: assign, order, optimise every leg; write plan.json, missions, plots",
                       description="Plan the fleet (problem P0): assign the cruise points with a strategy, order "
                                   "each UAV's points (P2), optimise every leg (P3), and write DIR/plan.json, "
                                   "DIR/summary.txt, plots and the MAVLink missions DIR/uav-<id>.waypoints/.plan.")
    p.add_argument("scenario", type=Path)
    _common(p)
    p.add_argument("--out", required=True, type=Path, help="output directory (created if missing)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-missions", action="store_true", help="skip the .waypoints/.plan export")
    p.add_argument("--battery-wh", type=float, default=None,
                   help="usable battery energy per UAV [Wh] (default: the scenario's [vehicle] battery_wh, else 100)")
    p.add_argument("--reserve-fraction", type=float, default=None,
                   help="share of the battery kept in reserve (default: the scenario's [vehicle] reserve_fraction, "
                        "else 0.2); a UAV may plan to spend battery x (1 - reserve)")
    p.add_argument("--rebalance", action="store_true",
                   help="if a UAV needs more than its battery allows, move points to other UAVs until every UAV "
                        "fits (and say what it costs) instead of refusing the plan")
    p.add_argument("--dask", metavar="ADDRESS", default=None,
                   help="solve the legs (and --rebalance's) on the Dask distributed scheduler at ADDRESS (e.g. "
                        "tcp://127.0.0.1:8786) instead of local processes; excludes --workers")
    p.set_defaults(func=cmd_plan)

    c = sub.add_parser("compare", help="plan with region, shortest and ebtas and print the paper's table",
                       description="Plan with the region criterion, the shortest-distance criterion and EBTAS and "
                                   "print the paper's Tables I-II (per-UAV completion time and energy, average "
                                   "time, total energy); write DIR/comparison.json and the figures.")
    c.add_argument("scenario", type=Path)
    _common(c, strategy=False)
    c.add_argument("--out", required=True, type=Path)
    c.set_defaults(func=cmd_compare)

    q = sub.add_parser("sweep-q", help="energy and time versus a uniform data volume Q (paper Fig. 6)")
    q.add_argument("scenario", type=Path)
    _common(q, strategy=False)
    q.add_argument("--q-mbit", default="50,100,200,300,400",
                   help="comma-separated uniform Q values [Mbit] (default 50,100,200,300,400)")
    q.add_argument("--out", required=True, type=Path)
    q.set_defaults(func=cmd_sweep_q)


def _common(p: argparse.ArgumentParser, strategy: bool = True) -> None:
    if strategy:
        p.add_argument("--strategy", default="ebtas", help="assignment strategy: ebtas (default), region, "
                                                           "shortest, kmeans")
    p.add_argument("--workers", type=int, default=None, help="leg-solving processes (default: CPU count; 1 = "
                                                             "in-process)")
    p.add_argument("--seed", type=int, default=0, help="assignment seed (default 0)")
    p.add_argument("--no-outer-loop", action="store_true", help="ebtas: skip the assignment/trajectory outer loop")
    p.add_argument("--data-margin", type=float, default=0.05,
                   help="plan each leg to process (1 + margin) x Q so a real flight still clears its data "
                        "(default 0.05; 0 = exactly the paper's constraint)")
    p.add_argument("--figures", choices=("flyable", "ideal"), default="flyable",
                   help="the figures to report: flyable (default; as the vehicle flies the exported mission, "
                        "by the navigation model of the scenario's vehicle) or ideal (the point-mass optimum)")
    p.add_argument("--autopilot", choices=("ardupilot", "px4"), default=None,
                   help="the autopilot the UAVs fly (default: the scenario's [vehicle] autopilot, else ardupilot); "
                        "another than the scenario's flies that autopilot's default vehicle (PX4: its 1.15.4 "
                        "defaults), whose speed limit the plan keeps to")
    p.add_argument("--waypoints", choices=("spline", "waypoint"), default=None,
                   help="how missions write the path: spline waypoints (the default for ArduPilot, which holds "
                        "the planned speed on them) or plain waypoints (the default, and the only kind, for PX4)")


@dataclass(frozen=True)
class PlanRequest:
    """How the planning commands plan (``ebtas plan``, ``compare``, ``sweep-q``, ``demo``): the planner's options,
    how the missions write the path, which figures decide, and what to do with a plan over its battery."""

    seed: int = 0
    workers: int | None = None            #: leg-solving processes (None: CPU count) where no executor is given
    outer_loop: bool = True               #: ebtas: the assignment/trajectory outer loop
    data_margin: float = 0.05
    waypoints: str | None = None          #: the exporter's waypoint kind (None: the autopilot's, ExportOptions)
    figures: str = "flyable"              #: "flyable" or "ideal": the figures the battery check and tables use
    rebalance: bool = False               #: move points off a UAV over its battery instead of refusing the plan

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> "PlanRequest":
        """The request of a command line (the options a command does not have keep their defaults)."""
        names = ("seed", "workers", "data_margin", "waypoints", "figures", "rebalance")
        given = {name: getattr(args, name) for name in names if getattr(args, name, None) is not None}
        return cls(outer_loop=not getattr(args, "no_outer_loop", False), **given)


class _Progress:
    """Per-leg progress on a terminal (tqdm), silent in pipes and tests."""

    def __init__(self, label: str):
        self.label = label
        self.bar = None

    def __call__(self, stage: str, done: int, total: int) -> None:
        if not progress_enabled():
            return
        from tqdm import tqdm

        if self.bar is None or self.bar.total != total or done == 1:
            if self.bar is not None:
                self.bar.close()
            self.bar = tqdm(total=total, desc=f"{self.label}: {stage}", unit="leg", leave=False, file=sys.stderr)
        self.bar.n = done
        self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def plan_scenario(scenario, strategy: str, request: PlanRequest, executor=None, on_planned=None):
    """Plan ``scenario`` with ``strategy`` and attach the flyable figures; ``on_planned(plan)`` is called with the
    idealised plan before its missions are flown (e.g. to draw its figures meanwhile)."""
    from ..planner import PlannerOptions, plan_fleet
    from ..vehicle.models import warm_up_in_background

    if executor is not None or request.workers == 1:
        warm_up_in_background()   # no pool is forked after this: plan_fleet gets one, or plans here
    progress = _Progress(strategy)
    try:
        plan = plan_fleet(scenario, strategy, seed=request.seed, workers=request.workers, executor=executor,
                          options=PlannerOptions(outer_loop=request.outer_loop, data_margin=request.data_margin),
                          progress=progress)
    finally:
        progress.close()
    if on_planned is not None:
        on_planned(plan)
    return with_flyable(plan, request.waypoints)


def plan_figures(plan) -> dict[str, bytes]:
    """``ebtas plan``'s figures of ``plan`` as PNG bytes by file name."""
    import io

    from ..plots import plot_plan_trajectories, plot_speed_rate

    out = {}
    for name, draw in (("trajectories.png", lambda f: plot_plan_trajectories({plan.strategy: plan}, f)),
                       ("speed-rate.png", lambda f: plot_speed_rate(plan, f))):
        buf = io.BytesIO()
        draw(buf)
        out[name] = buf.getvalue()
    return out


class BackgroundFigures:
    """The figures of a plan drawn beside the flights of its missions: on ``executor`` (the planner's pool, idle
    by then: another core) where given, else in a thread; :meth:`result` returns them for the final plan,
    drawing them again if it is not the plan they were started with (``--rebalance`` moved points), or if the
    job did not run (the pool was shut down first).  The figures depend only on the idealised plan, which the
    flyable figures do not change."""

    def __init__(self):
        self._plan = self._thread = self._error = self._job = None
        self._png: dict[str, bytes] = {}

    def start(self, plan, executor=None) -> None:
        import threading

        self._plan = plan
        if executor is not None:
            self._job = executor.submit(plan_figures, plan)
            return
        self._thread = threading.Thread(target=self._draw, name="ebtas-figures", daemon=True)
        self._thread.start()

    def _draw(self) -> None:
        try:
            self._png = plan_figures(self._plan)
        except BaseException as exc:  # raised again in result()
            self._error = exc

    def wait(self) -> None:
        """Let a drawing under way finish: a daemon thread still inside matplotlib when the interpreter exits
        (an error ended the command) can abort the process instead of its one-line error and exit status."""
        if self._thread is not None:
            self._thread.join()

    def result(self, plan) -> dict[str, bytes]:
        from concurrent.futures import CancelledError
        from concurrent.futures.process import BrokenProcessPool

        self.wait()
        if self._error is not None:
            raise self._error
        if self._plan is None or plan.uavs is not self._plan.uavs:
            return plan_figures(plan)
        if self._job is not None:
            try:
                return self._job.result()
            except (CancelledError, BrokenProcessPool):
                return plan_figures(plan)
        return self._png


def with_flyable(plan, waypoints: str | None = None):
    """The plan with the figures of the flight the vehicle really flies (``mission_export.flyable``), its
    missions written with ``waypoints`` ("spline", "waypoint"; None: the default of the vehicle's autopilot).
    The missions are flown in this process: the flight models are compiled (``vehicle/run_kernel.py``), and a
    pool worker would first pay numba's start, more than the flights take."""
    from mission_export.export import ExportOptions
    from mission_export.flyable import attach_flyable

    return attach_flyable(plan, ExportOptions(waypoint_kind=waypoints))


def plan_summary_rows(plan) -> list[list]:
    rows = []
    for u in plan.uavs:
        b = u.energy_breakdown_j
        rows.append([u.id, len(u.points), u.time_s, u.energy_j, b.get("flight", 0.0), b.get("transmission", 0.0),
                     b.get("computing", 0.0), b.get("hover", 0.0), u.distance_m, u.straight_distance_m,
                     u.bits_onboard / 1e6, u.bits_offloaded / 1e6])
    return rows


SUMMARY_HEADERS = ["uav", "points", "T_s", "E_J", "flight_J", "tx_J", "comp_J", "hover_J", "flown_m", "straight_m",
                   "onboard_Mbit", "offloaded_Mbit"]


def write_summary(plan, out, stream=None) -> None:
    import io

    buf = io.StringIO()
    print(f"{plan.scenario.name}: strategy {plan.strategy}, seed {plan.seed}", file=buf)
    print_table(SUMMARY_HEADERS, plan_summary_rows(plan), out=buf)
    print(f"idealised (point mass): average time {plan.avg_time_s:.1f} s, total energy {plan.total_energy_j:.1f} J, "
          f"P0 objective {plan.objective:.1f} J", file=buf)
    if plan.flyable:
        f = plan.flyable
        figures = plan.figures("flyable")
        print_table(["uav", "T_s flyable", "T_s ideal", "E_J flyable", "E_J ideal", "legs ok"],
                    [[u.id, figures[u.id][0], u.time_s, figures[u.id][1], u.energy_j,
                      f"{sum(l.ok for l in fu.legs)}/{len(fu.legs)}"]
                     for u, fu in zip(plan.uavs, f.uavs)], out=buf)
        print(f"flyable ({f.waypoints} waypoints, as the vehicle flies them): average time {f.avg_time_s:.1f} s, "
              f"total energy {f.total_energy_j:.1f} J, P0 objective {f.objective:.1f} J"
              + (f" ({100 * (f.total_energy_j / plan.total_energy_j - 1):+.1f} % energy over the idealised)"
                 if plan.total_energy_j > 0 else ""), file=buf)
        for line in flyable_notes(plan):
            print(line, file=buf)
    for u in plan.uavs:
        print(f"  {u.id}: {' -> '.join(u.route)}", file=buf)
    text = buf.getvalue()
    _atomic_write(out, text)
    (stream or sys.stdout).write(text)


def flyable_notes(plan) -> list[str]:
    """summary.txt's lines on the flyable figures: the speed iteration's end, the predicted track's largest
    distance from the planned path, and per reason the legs whose flown time stays off their planned time."""
    from ..plan import FlownLeg

    f = plan.flyable
    lines = [f"speed iteration: {f.speed_iterations} rounds, "
             + ("converged (the predicted flight stopped changing)" if f.converged else "stopped before converging")]
    corridor = f" (corridor {f.corridor_m:g} m)" if f.corridor_m else ""
    worst = max(((l.max_deviation_m, u.id, l) for u in f.uavs for l in u.legs), key=lambda x: x[0], default=None)
    if worst:
        lines.append(f"predicted track: at most {worst[0]:.1f} m from the planned path{corridor}, on UAV {worst[1]} "
                     f"{worst[2].from_id}->{worst[2].to_id}")
    for reason, meaning in FlownLeg.NOT_RAISED.items():
        legs = []
        for u, fu in zip(plan.uavs, f.uavs):
            for seg, leg in zip(u.segments, fu.legs):
                if leg.not_raised == reason and seg.duration_s > 0:
                    err = 100 * ((leg.duration_s - seg.hover_s) / seg.duration_s - 1)
                    legs.append(f"{u.id} {leg.from_id}->{leg.to_id} {err:+.1f} %")
        if legs:
            lines.append(f"legs flown off their planned time, {meaning}: {len(legs)}: " + ", ".join(legs))
    return lines


def _atomic_write(path: Path, text: str) -> None:
    _atomic_write_bytes(path, text.encode("utf-8"))


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    tmp.replace(path)


def with_vehicle(scenario, battery_wh: float | None = None, reserve_fraction: float | None = None,
                 autopilot: str | None = None):
    """The scenario with ``battery_wh`` / ``reserve_fraction`` (``--battery-wh`` / ``--reserve-fraction``) applied
    to its vehicle profile, where given, and flown by ``autopilot`` (``--autopilot``): another autopilot's vehicle
    is that autopilot's default vehicle with the scenario's battery; the planner's V_max follows the vehicle
    where it was the vehicle's (the scenario set none), and one above what the new vehicle holds is an error."""
    import dataclasses

    from ..errors import ScenarioError
    from ..vehicle.profile import ProfileError, VehicleProfile

    old = scenario.vehicle
    vehicle = old
    try:
        if autopilot is not None and autopilot != old.autopilot:
            vehicle = VehicleProfile.for_autopilot(autopilot, battery_wh=old.battery_wh,
                                                   reserve_fraction=old.reserve_fraction)
        changes = {k: v for k, v in (("battery_wh", battery_wh), ("reserve_fraction", reserve_fraction))
                   if v is not None}
        vehicle = dataclasses.replace(vehicle, **changes)
    except ProfileError as exc:
        raise ScenarioError(f"{exc} (--battery-wh / --reserve-fraction)") from None
    if vehicle == old:
        return scenario
    params = scenario.params
    if vehicle.hold_speed_mps != old.hold_speed_mps:
        if params.v_max_mps == old.hold_speed_mps:
            params = params.replace(v_max_mps=vehicle.hold_speed_mps)
        elif params.v_max_mps > vehicle.hold_speed_mps * (1 + 1e-9):
            raise ScenarioError(f"--autopilot {autopilot}: the scenario's v_max_mps {params.v_max_mps:g} m/s is "
                                f"more than the {autopilot} vehicle holds ({vehicle.hold_speed_mps:.2f} m/s)")
    return dataclasses.replace(scenario, vehicle=vehicle, params=params)


def check_or_rebalance(plan, request: PlanRequest, stream=None, executor=None):
    """Refuse a plan whose UAV needs more than its battery allows (BatteryError, exit 2), or with ``--rebalance``
    move points until every UAV fits and print what it cost; prints each UAV's share of its battery.  The figures
    compared are those ``request.figures`` names (flyable by default: as the vehicle flies the exported mission).
    ``executor``: where the re-planned legs are solved (default: a pool of ``request.workers``)."""
    from ..battery import battery_summary, check_battery, over_budget, rebalance

    stream = stream or sys.stdout
    kind = request.figures
    if over_budget(plan, kind):
        if not request.rebalance:
            check_battery(plan, kind=kind)
        progress = _Progress("rebalance")
        try:
            result = rebalance(plan, workers=request.workers, executor=executor, progress=progress, kind=kind,
                               refigure=lambda p: with_flyable(p, request.waypoints))  # new routes' figures
        finally:
            progress.close()
        plan = result.plan
        print(result.describe(), file=stream)
    else:
        print(battery_summary(plan, kind), file=stream)
    return plan


def cmd_plan(args: argparse.Namespace) -> int:
    from ..errors import ScenarioError
    from ..plan import save_plan
    from ..scenario import load_scenario

    if args.dask is not None and args.workers is not None:
        raise ScenarioError("--dask and --workers exclude each other (the cluster decides its workers)")
    from ..executors import open_executor

    scenario = with_vehicle(load_scenario(args.scenario), args.battery_wh, args.reserve_fraction, args.autopilot)
    figures = None if args.no_plots else BackgroundFigures()
    # one pool (or the Dask cluster) for the legs, the flyable figures' flights and --rebalance's legs
    try:
        with open_executor(workers=args.workers, dask_address=args.dask) as executor:
            request = PlanRequest.from_args(args)
            plan = plan_scenario(scenario, args.strategy, request, executor,
                                 on_planned=figures and (lambda p: figures.start(p, executor)))
            plan = check_or_rebalance(plan, request, executor=executor)
    except BaseException:
        if figures is not None:
            figures.wait()
        raise
    args.out.mkdir(parents=True, exist_ok=True)
    save_plan(plan, args.out / "plan.json")
    write_summary(plan, args.out / "summary.txt")
    written = [args.out / "plan.json", args.out / "summary.txt"]
    if not args.no_missions:
        from mission_export.export import export_plan

        written += export_plan(plan, args.out)
    if figures is not None:
        for name, png in figures.result(plan).items():
            _atomic_write_bytes(args.out / name, png)
            written.append(args.out / name)
    print(f"wrote {', '.join(str(p.name) for p in written)} in {args.out}")
    return 0


def comparison_dict(plans: dict, kind: str = "flyable") -> dict:
    """Per strategy: average time, total energy, P0, spread of T_i, distances and per-UAV figures, of ``kind``
    ("flyable": as the vehicle flies the plan, where the plans have them; "ideal": the point-mass optimum)."""
    def strategy(p):
        fig = p.figures(kind)
        times = [fig[u.id][0] for u in p.uavs]
        return {"figures": kind if (kind == "ideal" or p.flyable) else "ideal",
                "avg_time_s": sum(times) / len(times), "total_energy_j": sum(fig[u.id][1] for u in p.uavs),
                "objective": p.objective_of(kind), "time_spread_s": max(times) - min(times),
                "distance_m": sum(u.distance_m for u in p.uavs),
                "straight_distance_m": sum(u.straight_distance_m for u in p.uavs),
                "uavs": [{"id": u.id, "time_s": fig[u.id][0], "energy_j": fig[u.id][1], "points": list(u.points)}
                         for u in p.uavs]}

    return {"scenario": next(iter(plans.values())).scenario.name, "figures": kind,
            "strategies": {name: strategy(p) for name, p in plans.items()}}


def print_comparison(comp: dict, out=None) -> None:
    """The paper's Tables I-II: per-UAV time and energy, average time, total energy, per strategy."""
    out = out or sys.stdout
    strategies = comp["strategies"]
    uav_ids = [u["id"] for u in next(iter(strategies.values()))["uavs"]]
    headers = ["performance"] + [f"{s}:{u}" for s in strategies for u in uav_ids]
    rows = [["completion time (s)"] + [u["time_s"] for s in strategies.values() for u in s["uavs"]],
            ["energy (J)"] + [u["energy_j"] for s in strategies.values() for u in s["uavs"]]]
    print_table(headers, rows, out=out)
    print(file=out)
    print_table(["strategy", "avg_time_s", "total_energy_j", "P0", "T_spread_s", "flown_m", "straight_m"],
                [[n, s["avg_time_s"], s["total_energy_j"], s["objective"], s["time_spread_s"], s["distance_m"],
                  s["straight_distance_m"]] for n, s in strategies.items()], out=out)


def cmd_compare(args: argparse.Namespace) -> int:
    from ..plan import save_plan
    from ..plots import plot_distances, plot_plan_trajectories
    from ..scenario import load_scenario

    from ..executors import open_executor

    scenario = with_vehicle(load_scenario(args.scenario), autopilot=args.autopilot)
    with open_executor(workers=args.workers) as executor:  # one pool for every strategy's legs and flights
        request = PlanRequest.from_args(args)
        plans = {name: plan_scenario(scenario, name, request, executor) for name in COMPARE_STRATEGIES}
    args.out.mkdir(parents=True, exist_ok=True)
    comp = comparison_dict(plans, args.figures)
    _atomic_write(args.out / "comparison.json", json.dumps(comp, indent=2) + "\n")
    for name, p in plans.items():
        save_plan(p, args.out / f"plan-{name}.json")
    plot_plan_trajectories(plans, args.out / "trajectories.png")
    plot_distances(plans, args.out / "distances.png")
    print(f"{scenario.name}: {scenario.n_points} points, {scenario.n_uavs} UAVs; {args.figures} figures")
    print_comparison(comp)
    print(f"wrote comparison.json, plan-*.json, trajectories.png, distances.png in {args.out}")
    return 0


def cmd_sweep_q(args: argparse.Namespace) -> int:
    import dataclasses

    from ..errors import ScenarioError
    from ..plots import plot_q_sweep
    from ..scenario import load_scenario

    scenario = with_vehicle(load_scenario(args.scenario), autopilot=args.autopilot)
    try:
        qs = [float(v) for v in args.q_mbit.split(",")]
    except ValueError:
        raise ScenarioError(f"--q-mbit: expected comma-separated numbers, got {args.q_mbit!r}") from None
    if any(q < 0 for q in qs):
        raise ScenarioError(f"--q-mbit: values must be >= 0, got {args.q_mbit!r}")
    from ..executors import open_executor

    results = {name: [] for name in COMPARE_STRATEGIES}
    request = PlanRequest.from_args(args)
    with open_executor(workers=args.workers) as executor:
        for q in qs:
            points = tuple(dataclasses.replace(p, q_mbit=q) for p in scenario.cruise_points)
            sc = dataclasses.replace(scenario, cruise_points=points, name=f"{scenario.name}-q{q:g}")
            for name in COMPARE_STRATEGIES:
                s = comparison_dict({name: plan_scenario(sc, name, request, executor)},
                                    request.figures)["strategies"][name]
                results[name].append({"q_mbit": q, "total_energy_j": s["total_energy_j"],
                                      "avg_time_s": s["avg_time_s"], "objective": s["objective"]})
    args.out.mkdir(parents=True, exist_ok=True)
    _atomic_write(args.out / "sweep-q.json", json.dumps(results, indent=2) + "\n")
    plot_q_sweep(results, args.out / "sweep-q.png")
    print_table(["strategy", "q_mbit", "total_energy_j", "avg_time_s"],
                [[n, r["q_mbit"], r["total_energy_j"], r["avg_time_s"]] for n, rs in results.items() for r in rs])
    print(f"wrote sweep-q.json, sweep-q.png in {args.out}")
    return 0
