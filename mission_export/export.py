"""Fleet plan -> one MAVLink mission per UAV, and the files.

``build_missions(plan, options)`` runs, for every UAV: :func:`~.timing.timed_path_from_plan` ->
:func:`~.timing.simplify_path` (cross-track ``tolerance_m``) -> :func:`~.timing.command_speeds` ->
:func:`~.items.build_items`; ``export_plan(plan, out_dir, formats)`` writes ``uav-<id>.waypoints``,
``uav-<id>.plan``, ``uav-<id>.geojson``, ``uav-<id>.csv`` and ``uav-<id>.parm`` atomically.  The ``.parm``
(Mission Planner parameter file, :mod:`.param_file`; written by default and, in ``ebtas export``, with every
``.waypoints``) holds the autopilot parameters the plan assumes: those of its vehicle profile (``plan.vehicle``,
else the scenario's, else the calibration vehicle; ArduPilot names, PX4 names for a ``px4`` profile).
``ebtas fly --set-params`` applies it before the upload.

Item budget: ArduPilot stores at most 700 mission items on many boards.  A mission above ``item_budget`` gets a
:class:`MissionBudgetWarning` (also listed in ``Mission.warnings``); with ``fit_budget`` the simplification is
tightened first — the cross-track tolerance and the speed threshold are multiplied by 1.5 until the mission fits
(the leg-time tolerance still holds) or only the route nodes are left.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from .errors import ExportError
from ebtas_mav.geodesy import horizontal_to_geodetic
from ebtas_mav.vehicle.items import commanded_speed
from .corridor import TARGET_FRACTION, shape_path
from .items import ItemOptions, MissionItem, build_items
from .timing import (SpeedOptions, TimedPath, command_speeds, mission_timing, simplify_path,
                     timed_path_from_plan)

FORMATS = ("waypoints", "plan", "geojson", "csv", "parm", "params")
#: What ``export_plan`` writes by default: each mission, the parameters it assumes (:func:`with_parameter_file`),
#: the QGC plan.
DEFAULT_FORMATS = ("waypoints", "plan")
END_ACTIONS = ("land", "rtl")
TIGHTEN_FACTOR = 1.5
MAX_TIGHTEN_STEPS = 40


#: The autopilots a mission is written for.
AUTOPILOTS = ("ardupilot", "px4")
#: The parameter file of each autopilot: Mission Planner's ``.parm`` (ArduPilot), QGroundControl's ``.params``.
PARAMETER_FILE_FORMATS = {"ardupilot": "parm", "px4": "params"}
#: How the optimised path is written: spline waypoints (ArduCopter flies them at the commanded speed; plain
#: waypoints are each flown as a rest-to-rest S-curve, slow where they are dense) or plain waypoints.
WAYPOINT_KINDS = ("spline", "waypoint")


class MissionBudgetWarning(UserWarning):
    """A mission has more items than the autopilot's budget."""


@dataclass(frozen=True)
class ExportOptions:
    """How plans become missions.  Every field is validated (``ExportError`` names it and the value)."""

    tolerance_m: float = 2.0              #: cross-track tolerance of the simplification [m]
    speed_threshold_mps: float = 0.5      #: smallest speed change worth a DO_CHANGE_SPEED [m/s]
    leg_time_tolerance: float = 0.02      #: largest relative error of a leg's time
    min_speed_mps: float = 1.0            #: slowest commanded speed; slower planned stretches become holds [m/s]
    whole_second_holds: bool = True       #: ArduPilot: NAV_WAYPOINT hold time in whole seconds (rounded up)
    cruise_acceptance_m: float = 2.0      #: NAV_WAYPOINT acceptance radius at route nodes (WPNAV_RADIUS) [m]
    shape_acceptance_m: float = 5.0       #: acceptance radius at intermediate shape points [m]
    end_action: str = "land"              #: "land" or "rtl"
    item_budget: int = 700                #: warn above this many items (ArduPilot's limit on many boards)
    fit_budget: bool = False              #: tighten the simplification until the mission fits the budget
    firmware: str | None = None           #: "ardupilot" or "px4" (None: the plan vehicle's autopilot)
    fence_margin_m: float | None = 100.0  #: inclusion geofence: the path's bounding box grown by this [m]; None: none
    #: path items: "spline" (NAV_SPLINE_WAYPOINT) or "waypoint" (NAV_WAYPOINT); None: spline for ArduPilot,
    #: waypoint for PX4 (which has no spline items)
    waypoint_kind: str | None = None
    #: spline missions: shape them (extra points, plain waypoints at sharp turns and stops) until the track the
    #: navigation model predicts stays within this of the planned path [m] (:mod:`.corridor`); None: do not
    corridor_m: float | None = 10.0

    def __post_init__(self):
        positive = ("tolerance_m", "min_speed_mps", "cruise_acceptance_m", "shape_acceptance_m")
        for name in positive:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ExportError(f"export option {name}: must be a positive number, got {v!r}")
        for name in ("speed_threshold_mps", "leg_time_tolerance"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
                raise ExportError(f"export option {name}: must be a number >= 0, got {v!r}")
        if self.end_action not in END_ACTIONS:
            raise ExportError(f"export option end_action: {self.end_action!r}, choose {' or '.join(END_ACTIONS)}")
        if self.waypoint_kind is not None and self.waypoint_kind not in WAYPOINT_KINDS:
            raise ExportError(f"export option waypoint_kind: {self.waypoint_kind!r}, choose "
                              f"{' or '.join(WAYPOINT_KINDS)}")
        if self.firmware is not None and self.firmware not in AUTOPILOTS:
            raise ExportError(f"export option firmware: {self.firmware!r}, choose ardupilot or px4")
        if self.firmware == "px4" and self.waypoint_kind == "spline":
            raise ExportError("export option waypoint_kind: 'spline' for a PX4 vehicle, which has no spline "
                              "waypoints (PX4 refuses the whole mission); use 'waypoint'")
        if not isinstance(self.item_budget, int) or self.item_budget < 4:
            raise ExportError(f"export option item_budget: must be an integer >= 4, got {self.item_budget!r}")
        if self.corridor_m is not None and not (isinstance(self.corridor_m, (int, float)) and self.corridor_m > 0
                                                and math.isfinite(self.corridor_m)):
            raise ExportError(f"export option corridor_m: must be a positive number or None, got {self.corridor_m!r}")
        if self.fence_margin_m is not None and not (self.fence_margin_m >= 0):
            raise ExportError(f"export option fence_margin_m: must be >= 0 or None, got {self.fence_margin_m!r}")

    def for_autopilot(self, autopilot: str) -> "ExportOptions":
        """These options with what they leave open decided for a vehicle of ``autopilot`` ("ardupilot", "px4"):
        the firmware, and the waypoint kind (spline for ArduPilot, plain waypoints for PX4)."""
        firmware = self.firmware or autopilot
        return replace(self, firmware=firmware,
                       waypoint_kind=self.waypoint_kind or ("waypoint" if firmware == "px4" else "spline"))

    def speed_options(self, scale: float = 1.0) -> SpeedOptions:
        return SpeedOptions(self.speed_threshold_mps * scale, self.leg_time_tolerance, self.min_speed_mps,
                            self.whole_second_holds)

    def item_options(self) -> ItemOptions:
        return ItemOptions(self.cruise_acceptance_m, self.shape_acceptance_m, self.end_action, self.waypoint_kind)


@dataclass(frozen=True)
class Mission:
    """One UAV's mission: the items (seq 0 = home), home (lat, lon, alt AMSL), the timed path it flies."""

    uav_id: str
    items: list[MissionItem]
    home: tuple[float, float, float]
    timed_path: TimedPath
    planned_time_s: float
    altitude_m: float
    origin: object
    tolerance_m: float
    warnings: tuple[str, ...] = ()
    fence_polygon: list[tuple[float, float]] = field(default_factory=list)
    rally_points: list[tuple[float, float, float]] = field(default_factory=list)
    vehicle: object = None  #: the plan's VehicleProfile (None: the calibration vehicle)
    exclusion_polygons: list = field(default_factory=list)  #: the no-fly zones [(lat, lon), ...] (geofence)

    @property
    def flight_time_s(self) -> float:
        """Kinematic flight time of the items at their commanded speeds (:func:`~.timing.mission_timing`)."""
        return mission_timing(self.items).flight_time_s

    @property
    def cruise_speed_mps(self) -> float:
        """The most-flown commanded speed (distance-weighted), for the ``.plan`` header."""
        p = self.timed_path
        speeds, inverse = np.unique(p.speed_mps, return_inverse=True)
        return float(speeds[np.argmax(np.bincount(inverse, weights=p.lengths_m))])


def _mission_for(plan, uav_plan, options: ExportOptions) -> Mission:
    params = plan.params
    scenario = plan.scenario
    uav = scenario.uav(uav_plan.id)
    full = timed_path_from_plan(uav_plan)
    tolerance, scale = options.tolerance_m, 1.0
    notes: list[str] = []
    for step in range(MAX_TIGHTEN_STEPS + 1):
        simplified = simplify_path(full, tolerance, options.speed_threshold_mps * scale)
        flown = command_speeds(simplified, params.v_max_mps, options.speed_options(scale))
        plain = None
        if options.corridor_m is not None and options.waypoint_kind == "spline":
            # no shape point where it would be taken for a visit of a cruise point (the vehicle's acceptance
            # radius and a metre: the mock's capture)
            flown, plain, shaped = shape_path(flown, [np.asarray(s.waypoints, float) for s in uav_plan.segments],
                                              TARGET_FRACTION * options.corridor_m, avoid=scenario.point_xy,
                                              clear_m=options.shape_acceptance_m + 2.0)
        items = build_items(flown, np.array(uav.start, float), params.h_uav_m, plan.origin, options.item_options(),
                            plain)
        bare = len(simplified.xy) == len(simplified.route_vertex_indices)
        if len(items) <= options.item_budget or not options.fit_budget or bare:
            break
        tolerance *= TIGHTEN_FACTOR
        scale *= TIGHTEN_FACTOR
    if tolerance != options.tolerance_m:
        notes.append(f"UAV {uav_plan.id!r}: simplification tightened to fit {options.item_budget} items: tolerance "
                     f"{tolerance:.3g} m, speed threshold {options.speed_threshold_mps * scale:.3g} m/s")
    if len(items) > options.item_budget:
        message = (f"UAV {uav_plan.id!r}: mission has {len(items)} items, above the budget of "
                   f"{options.item_budget} (ArduPilot's limit on many boards); use fit_budget (--fit-budget) or a "
                   f"larger tolerance")
        warnings.warn(message, MissionBudgetWarning, stacklevel=3)
        notes.append(message)
    home = items[0]
    fence = _fence_polygon(flown, uav, plan.origin, options.fence_margin_m)
    end_lat, end_lon = horizontal_to_geodetic(np.array(uav.end, float), plan.origin)
    rally = [(float(end_lat[0]), float(end_lon[0]), float(params.h_uav_m))]
    from .qgc_plan import no_fly_fence_polygons

    return Mission(uav_plan.id, items, (home.x, home.y, home.z), flown, float(full.flight_time_s),
                   float(params.h_uav_m), plan.origin, tolerance, tuple(notes), fence, rally, plan_vehicle(plan),
                   no_fly_fence_polygons(scenario))


def plan_vehicle(plan):
    """The plan's :class:`~ebtas_mav.vehicle.VehicleProfile`: ``plan.vehicle``, else ``plan.scenario.vehicle``,
    else the calibration vehicle."""
    from ebtas_mav.vehicle import VehicleProfile

    return (getattr(plan, "vehicle", None) or getattr(getattr(plan, "scenario", None), "vehicle", None)
            or VehicleProfile())


def highest_commanded_speed(items) -> float | None:
    """The highest cruise speed a DO_CHANGE_SPEED of a mission sets [m/s], or None without any."""
    speeds = [v for v in map(commanded_speed, items) if v is not None]
    return max(speeds) if speeds else None


def parameter_file_comments(mission: Mission) -> list[str]:
    """The header of ``uav-<id>.parm``: what the file is for, the speed it allows against the speed commanded."""
    from ebtas_mav.vehicle import VehicleProfile

    profile = mission.vehicle or VehicleProfile()
    wp = mission_file_name(mission.uav_id, "waypoints")
    top = highest_commanded_speed(mission.items)
    autopilot = {"ardupilot": "ArduPilot", "px4": "PX4"}.get(profile.autopilot, profile.autopilot)
    lines = [f"ebtas-mav: the {autopilot} parameters UAV {mission.uav_id} must have to fly {wp} as planned",
             "(its vehicle profile, in the autopilot's units). Apply them before the upload:",
             "`ebtas fly PLANDIR --connect URL --set-params`,",
             "or Mission Planner: Config > Full Parameter List > Load from file.",
             f"With these the vehicle holds {profile.hold_speed_mps:.2f} m/s (ANGLE_MAX {profile.angle_max_cdeg:g} cdeg)"
             + (f"; the mission commands up to {top:.2f} m/s." if top is not None else ".")]
    return lines


def write_parameter_file(mission: Mission, target: Path, fmt: str = "parm") -> Path:
    """The parameters of the mission's vehicle profile, in its autopilot's names: ``fmt`` "parm" (Mission
    Planner, ArduPilot only) or "params" (QGroundControl)."""
    from ebtas_mav.vehicle import VehicleProfile

    from .param_file import write_param_file, write_qgc_params

    profile = mission.vehicle or VehicleProfile()
    if fmt == "parm" and profile.autopilot != "ardupilot":
        raise ExportError(f"UAV {mission.uav_id!r}: a .parm file is Mission Planner's, for ArduPilot; the "
                          f"{profile.autopilot} vehicle's parameters are written as .params (QGroundControl)")
    write = write_param_file if fmt == "parm" else write_qgc_params
    return write(profile.parameters(), target, parameter_file_comments(mission))


def _fence_polygon(path: TimedPath, uav, origin, margin_m: float | None) -> list[tuple[float, float]]:
    """An inclusion rectangle: the bounding box of the path, start and end, grown by ``margin_m``."""
    if margin_m is None:
        return []
    xy = np.vstack([path.xy, np.array([uav.start, uav.end], float)])
    lo, hi = xy.min(axis=0) - margin_m, xy.max(axis=0) + margin_m
    corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    lat, lon = horizontal_to_geodetic(corners, origin)
    return [(float(a), float(b)) for a, b in zip(lat, lon)]


def plan_export_options(plan, options: ExportOptions | None = None) -> ExportOptions:
    """``options`` (default: the defaults) with what they leave open decided for ``plan``: the waypoint kind its
    flyable figures were made with and the corridor their missions were shaped to, then the firmware and kind of its vehicle's autopilot
    (:meth:`ExportOptions.for_autopilot`)."""
    options = options or ExportOptions()
    flyable = plan.flyable
    if options.waypoint_kind is None and flyable and flyable.waypoints in WAYPOINT_KINDS:
        options = replace(options, waypoint_kind=flyable.waypoints)
    if flyable:   # the corridor its missions were shaped to (None: a plan from before the shaping, unshaped)
        options = replace(options, corridor_m=flyable.corridor_m)
    return options.for_autopilot(plan_vehicle(plan).autopilot)


def commanded_plan(plan, scales: Mapping[str, Sequence[float]] | None):
    """The plan with each leg's slot durations divided by its scale (UAV id -> one factor per leg): the speeds
    the missions command so that the vehicle, which loses time accelerating and turning, flies each leg in its
    planned time (``mission_export.flyable``; the exporter caps them at V_max)."""
    if not scales:
        return plan
    uavs = []
    for u in plan.uavs:
        k = scales.get(u.id)
        if k is None:
            uavs.append(u)
            continue
        segments = tuple(replace(seg, durations=np.asarray(seg.durations, float) / float(f),
                                 duration_s=seg.duration_s / float(f)) for seg, f in zip(u.segments, k))
        uavs.append(replace(u, segments=segments))
    return replace(plan, uavs=tuple(uavs))


def build_missions(plan, options: ExportOptions | None = None) -> dict[str, Mission]:
    """One :class:`Mission` per UAV of ``plan`` (an :class:`ebtas_mav.plan.FleetPlan`), keyed by UAV id; a plan
    with flyable figures commands the speeds they were flown with (``FlyableFigures.speed_scales``)."""
    options = plan_export_options(plan, options)
    source = commanded_plan(plan, plan.flyable.speed_scales if plan.flyable else None)
    return {u.id: _mission_for(source, u, options) for u in source.uavs}


def mission_file_name(uav_id: str, fmt: str) -> str:
    return f"uav-{uav_id}.{fmt}"


def write_mission(mission: Mission, out_dir: Path, fmt: str, options: ExportOptions) -> Path:
    from .qgc_plan import write_plan_file
    from .qgc_wpl import write_waypoints
    from .track_files import write_track_csv, write_track_geojson

    target = out_dir / mission_file_name(mission.uav_id, fmt)
    if fmt == "waypoints":
        return write_waypoints(mission.items, target)
    if fmt == "plan":
        speed = mission.cruise_speed_mps
        return write_plan_file(mission.items, target, fence_polygons=[mission.fence_polygon] if
                               mission.fence_polygon else [], rally_points=mission.rally_points,
                               cruise_speed_mps=speed, hover_speed_mps=speed, firmware=options.firmware,
                               exclusion_polygons=mission.exclusion_polygons)
    if fmt == "geojson":
        return write_track_geojson(mission.timed_path, mission.origin, mission.altitude_m, mission.uav_id, target)
    if fmt == "csv":
        return write_track_csv(mission.timed_path, mission.origin, mission.altitude_m, target)
    if fmt in ("parm", "params"):
        return write_parameter_file(mission, target, fmt)
    raise ExportError(f"unknown export format {fmt!r}; choose from {', '.join(FORMATS)}")


def with_parameter_file(formats: Sequence[str], autopilot: str = "ardupilot") -> tuple[str, ...]:
    """``formats`` plus the autopilot's parameter file right after ``"waypoints"`` (every ``.waypoints`` gets the
    parameters it is timed for: ``.parm`` for ArduPilot, ``.params`` for PX4; :data:`PARAMETER_FILE_FORMATS`)."""
    out = list(dict.fromkeys(formats))
    fmt = PARAMETER_FILE_FORMATS[autopilot]
    if "waypoints" in out and not {"parm", "params"} & set(out):
        out.insert(out.index("waypoints") + 1, fmt)
    return tuple(out)


def export_plan(plan, out_dir: str | Path, formats: Sequence[str] | None = None,
                options: ExportOptions | None = None) -> list[Path]:
    """Write every UAV's mission in each of ``formats`` to ``out_dir`` (created if needed) as
    ``uav-<id>.<ext>``; each file is written atomically.  The default writes the ``.waypoints``, the parameter
    file beside it (the parameters the plan assumes: ``.parm`` for ArduPilot, ``.params`` for PX4) and the
    ``.plan``.  Returns the paths in (UAV, format) order.  What ``options`` leave open is decided for the plan
    (:func:`plan_export_options`)."""
    autopilot = plan_vehicle(plan).autopilot
    options = plan_export_options(plan, options)
    if formats is None:
        formats = with_parameter_file(DEFAULT_FORMATS, autopilot)
    unknown = [f for f in formats if f not in FORMATS]
    if unknown:
        raise ExportError(f"unknown export format {unknown[0]!r}; choose from {', '.join(FORMATS)}")
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExportError(f"{out}: cannot create the output folder: {exc}") from None
    missions = build_missions(plan, options)
    return [write_mission(m, out, fmt, options) for m in missions.values() for fmt in formats]
