"""Time parametrisation of a UAV's optimised path, its simplification to a flyable mission, and the kinematic
flight time of a mission.

From plan to mission path, in three steps:

1. :func:`timed_path_from_plan` — concatenate the legs of a :class:`~ebtas_mav.plan.UavPlan`: every optimiser
   waypoint with its planned arrival time, the hold ``hover_s`` at each cruise point, and the speed of every piece
   (length / duration; constant on each piece, MODEL.md "Trajectory per segment").  Zero-length pieces (the UAV
   waiting in place) become hold time at that vertex.
2. :func:`simplify_path` — per leg, shapely's Douglas–Peucker simplification with a cross-track tolerance
   (default 2 m).  Route nodes (start, cruise points, end) are leg ends and always kept.  Each kept piece takes
   the time of the original pieces it replaces, so every kept vertex is reached at its planned time.
3. :func:`command_speeds` — a piecewise-constant commanded speed with few changes: a *run* of consecutive
   pieces shares one speed, the run's length over its planned time, so the run takes exactly its planned time;
   a run grows while every piece's planned speed stays within ``speed_threshold_mps`` (default 0.5 m/s) of the
   run speed, and neighbouring runs whose speeds differ by no more than the threshold are merged — also across
   cruise points — as long as every leg's time stays within ``leg_time_tolerance`` (default 2 %) of the plan.
   So a speed change is emitted only where the planned speed changes by more than the threshold, unless keeping
   a leg's time needs it.  Pieces slower than ``min_speed_mps`` (the optimiser slowing down to offload) are
   flown at that speed or more, and the time left over becomes a hold at the piece's start.

Holds for ArduPilot are whole seconds (NAV_WAYPOINT param 1): with ``whole_second_holds`` the cruise-point holds
are **rounded up**, which can only lengthen the mission by under 1 s per cruise point; a fractional hold at a
shape point (a wait in place inside a leg) keeps its whole seconds and flies the fraction on the next piece, and
the holds made in step 3 are whole seconds with the piece's speed adjusted — both leave the time unchanged.

:func:`mission_timing` computes the kinematic flight time of mission items at their commanded speeds (piecewise
constant speed, no acceleration): from the top of the take-off climb to the arrival over the end point, holds
included, climb and landing excluded — the quantity the plan's ``time_s`` measures.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .errors import ExportError
from ebtas_mav.vehicle.commands import DO_CHANGE_SPEED, NAV_DELAY, NAV_LAND, NAV_RETURN_TO_LAUNCH, NAV_TAKEOFF
from ebtas_mav.vehicle.items import commanded_speed, hold_time_s, is_waypoint

from .flown import nav_items
from .items import MissionItem
from .timed_path import TimedPath

__all__ = ["TimedPath", "SpeedOptions", "timed_path_from_plan", "simplify_path", "command_speeds",
           "cross_track_error_m", "speed_breakpoints", "mission_timing", "MissionTiming", "NavStep"]

#: Pieces shorter than this are "in place" (their time becomes hold time) [m].
ZERO_LENGTH_M = 1e-6


# ---------------------------------------------------------------------------------------- 1. from the plan
def timed_path_from_plan(uav_plan) -> TimedPath:
    """The full-resolution timed path of one UAV (step 1 of the module docstring).

    ``uav_plan`` is an :class:`ebtas_mav.plan.UavPlan`: its segments' ``waypoints`` and ``durations`` give the
    pieces, ``hover_s`` the hold at each segment's ``from`` node.  Raises :class:`ExportError` naming the UAV and
    the segment when a leg does not connect to the previous one or a piece has length but no time.
    """
    if not uav_plan.segments:
        raise ExportError(f"UAV {uav_plan.id!r}: the plan has no segments (route {list(uav_plan.route)})")
    xy: list[np.ndarray] = []
    hold: list[float] = []
    durations: list[float] = []
    legs: list[int] = []
    node_ids: list[str | None] = []
    for k, seg in enumerate(uav_plan.segments):
        wp = np.asarray(seg.waypoints, float)
        du = np.asarray(seg.durations, float)
        where = f"UAV {uav_plan.id!r}, segment {k} ({seg.from_id} -> {seg.to_id})"
        if wp.ndim != 2 or wp.shape[1] != 2 or len(wp) != len(du) + 1 or len(du) == 0:
            raise ExportError(f"{where}: {len(wp)} waypoints do not match {len(du)} durations")
        if not (np.all(np.isfinite(wp)) and np.all(np.isfinite(du)) and np.all(du >= 0)):
            raise ExportError(f"{where}: waypoints and durations must be finite, durations >= 0")
        if k == 0:
            xy.append(wp[0])
            hold.append(float(seg.hover_s))
            node_ids.append(seg.from_id)
        else:
            gap = float(np.linalg.norm(wp[0] - xy[-1]))
            if gap > 1e-6 or seg.from_id != node_ids[-1]:
                raise ExportError(f"{where}: does not start where segment {k - 1} ends "
                                  f"({node_ids[-1]!r}, gap {gap:.3g} m)")
            hold[-1] += float(seg.hover_s)
        lengths = np.linalg.norm(np.diff(wp, axis=0), axis=1)
        for i in range(len(du)):
            last = i == len(du) - 1
            if lengths[i] <= ZERO_LENGTH_M:
                # waiting in place: hold time at the current vertex (which, at a leg's end, becomes the node)
                if last:
                    if node_ids[-1] is not None:
                        raise ExportError(f"{where}: the leg has no length (from and to coincide)")
                    xy[-1] = wp[-1]
                    node_ids[-1] = seg.to_id
                hold[-1] += float(du[i])
                continue
            if du[i] <= 0:
                raise ExportError(f"{where}: piece {i} is {lengths[i]:.3f} m long but has duration {float(du[i])!r}")
            xy.append(wp[i + 1])
            hold.append(0.0)
            durations.append(float(du[i]))
            legs.append(k)
            node_ids.append(seg.to_id if last else None)
    xy_a = np.array(xy, float)
    hold_a = np.array(hold, float)
    dur_a = np.array(durations, float)
    lengths_a = np.linalg.norm(np.diff(xy_a, axis=0), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = np.where(dur_a > 0, lengths_a / np.where(dur_a > 0, dur_a, 1.0), 0.0)
    arrival = np.concatenate([[0.0], np.cumsum(hold_a[:-1] + dur_a)])
    return TimedPath(xy_a, hold_a, dur_a, speed, tuple(node_ids), arrival, np.array(legs, dtype=int))


# ---------------------------------------------------------------------------------------- 2. simplification
def _kept_indices(xy: np.ndarray, tolerance_m: float) -> np.ndarray:
    """Indices of the vertices shapely's Douglas–Peucker simplification keeps (ends always kept)."""
    if len(xy) <= 2 or tolerance_m <= 0:
        return np.arange(len(xy))
    from shapely.geometry import LineString

    simplified = np.asarray(LineString(xy).simplify(tolerance_m, preserve_topology=False).coords)
    if len(simplified) < 2 or not (np.array_equal(simplified[0], xy[0]) and np.array_equal(simplified[-1], xy[-1])):
        return np.arange(len(xy))  # degenerate (closed) leg: keep everything
    kept = [0]
    j = 1
    for point in simplified[1:-1]:  # kept coordinates are original vertices, in order
        while j < len(xy) - 1 and not np.array_equal(xy[j], point):
            j += 1
        if j >= len(xy) - 1:
            return np.arange(len(xy))
        kept.append(j)
        j += 1
    kept.append(len(xy) - 1)
    return np.array(kept, dtype=int)


def speed_breakpoints(path: TimedPath, speed_threshold_mps: float | None) -> np.ndarray:
    """Vertices the simplification must keep besides the route nodes: those with a hold, and those where the
    planned speed leaves the running mean speed (length / time) of the stretch since the last breakpoint by more
    than ``speed_threshold_mps`` — so merging collinear points never averages a slow-down away."""
    keep = set(np.nonzero(path.hold_s > 0)[0].tolist())
    if speed_threshold_mps is not None:
        lengths, durations, speeds = path.lengths_m, path.durations_s, path.speed_mps
        length = time = 0.0
        for k in range(len(speeds)):
            starts_leg = k == 0 or path.leg_index[k] != path.leg_index[k - 1]
            if not starts_leg and time > 0 and abs(speeds[k] - length / time) > speed_threshold_mps:
                keep.add(k)
                length = time = 0.0
            elif starts_leg:
                length = time = 0.0
            length += lengths[k]
            time += durations[k]
    return np.array(sorted(keep), dtype=int)


def simplify_path(path: TimedPath, tolerance_m: float, speed_threshold_mps: float | None = None) -> TimedPath:
    """Merge nearly collinear vertices (step 2).  Route nodes and :func:`speed_breakpoints` split the path into
    stretches, each simplified on its own with shapely's Douglas–Peucker at ``tolerance_m``.  Every original vertex
    stays within ``tolerance_m`` of the kept piece that replaces it; kept vertices keep their planned arrival
    times; holds at removed vertices (none, with breakpoints) are folded into the replacing piece's time."""
    anchors = sorted(set(path.route_vertex_indices.tolist())
                     | set(speed_breakpoints(path, speed_threshold_mps).tolist()))
    keep: list[int] = []
    for a, b in zip(anchors[:-1], anchors[1:]):
        idx = _kept_indices(path.xy[a:b + 1], tolerance_m) + a
        keep.extend(idx[:-1].tolist())
    keep.append(int(anchors[-1]))
    return _restrict(path, np.array(keep, dtype=int))


def _restrict(path: TimedPath, keep: np.ndarray) -> TimedPath:
    """The path through the vertices ``keep`` (sorted indices), each piece taking the covered time."""
    arrival_plan = path.arrival_s  # as described by the path itself (holds + durations)
    xy = path.xy[keep]
    hold = path.hold_s[keep]
    # time of a kept piece: from leaving vertex a (after its hold) to arriving at vertex b
    durations = arrival_plan[keep[1:]] - (arrival_plan[keep[:-1]] + hold[:-1])
    lengths = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = np.where(durations > 0, lengths / np.where(durations > 0, durations, 1.0), 0.0)
    return TimedPath(xy, hold, durations, speed, tuple(path.node_ids[k] for k in keep),
                     path.planned_arrival_s[keep], path.leg_index[keep[:-1]])


def cross_track_error_m(original: TimedPath, simplified: TimedPath) -> float:
    """Largest distance of an original vertex from the simplified piece that replaced it [m] (independent of
    shapely: plain point-to-segment geometry)."""
    pos = {}
    j = 0
    for k in range(len(simplified.xy)):  # match simplified vertices to original indices in order
        while not np.array_equal(original.xy[j], simplified.xy[k]):
            j += 1
        pos[k] = j
    worst = 0.0
    for k in range(len(simplified.xy) - 1):
        a, b = simplified.xy[k], simplified.xy[k + 1]
        ab = b - a
        denom = float(ab @ ab)
        for p in original.xy[pos[k]:pos[k + 1] + 1]:
            t = 0.0 if denom == 0 else min(1.0, max(0.0, float((p - a) @ ab) / denom))
            worst = max(worst, float(np.linalg.norm(p - (a + t * ab))))
    return worst


# ---------------------------------------------------------------------------------------- 3. commanded speeds
@dataclass(frozen=True)
class SpeedOptions:
    speed_threshold_mps: float = 0.5
    leg_time_tolerance: float = 0.02
    min_speed_mps: float = 1.0
    whole_second_holds: bool = True


def _slow_piece_holds(lengths, durations, v_min, v_max, whole_seconds) -> tuple[np.ndarray, np.ndarray]:
    """Split each piece slower than ``v_min`` into a hold at its start and a flight at ``v_min`` or faster,
    keeping the piece's time.  Returns (extra hold per piece start, new flight durations)."""
    extra = np.zeros_like(durations)
    new = durations.copy()
    for i, (length, t) in enumerate(zip(lengths, durations)):
        if t <= 0 or length / t >= v_min:
            continue
        spare = t - length / v_min                      # > 0: time to spend holding
        h = math.ceil(spare) if whole_seconds else spare
        if whole_seconds and t - h < length / v_max:    # no whole-second hold fits: hold a second less
            h = max(0, math.floor(spare))
        extra[i] = h
        new[i] = t - h
    return extra, new


def command_speeds(path: TimedPath, v_max_mps: float, options: SpeedOptions = SpeedOptions()) -> TimedPath:
    """The mission path: ``path`` (already simplified) with a piecewise-constant commanded speed and whole-second
    holds (step 3 of the module docstring).  Every commanded speed is in ``[min(min_speed, slowest piece),
    v_max]``, and every leg time within ``leg_time_tolerance`` of ``path``'s, up to the rounding up of cruise
    point holds."""
    lengths = path.lengths_m
    if np.any(lengths <= 0):
        raise ExportError("a mission path cannot have zero-length pieces (simplify first)")
    hold = path.hold_s.copy()
    durations = path.durations_s.copy()
    if options.whole_second_holds:  # a fractional hold at a shape point: its fraction is flown, not held
        shape = np.array([nid is None for nid in path.node_ids[:-1]])
        fraction = np.where(shape, hold[:-1] - np.floor(hold[:-1]), 0.0)
        hold[:-1] -= fraction
        durations += fraction
    extra_hold, durations = _slow_piece_holds(lengths, durations, options.min_speed_mps, v_max_mps,
                                              options.whole_second_holds)
    hold[:-1] += extra_hold
    n = len(lengths)
    legs = path.leg_index
    ideal = lengths / durations
    threshold = options.speed_threshold_mps

    # runs: greedy within each leg
    runs: list[list[int]] = []
    for i in range(n):
        if runs and legs[runs[-1][-1]] == legs[i]:
            cand = runs[-1] + [i]
            c = lengths[cand].sum() / durations[cand].sum()
            if np.all(np.abs(ideal[cand] - c) <= threshold):
                runs[-1] = cand
                continue
        runs.append([i])

    n_legs = int(legs.max()) + 1
    planned_leg = np.bincount(legs, weights=durations, minlength=n_legs)      # flight time per leg
    allowed = options.leg_time_tolerance * (path.leg_times_s() if path.n_legs == n_legs else planned_leg)

    def run_speed(run):
        return min(lengths[run].sum() / durations[run].sum(), v_max_mps)

    commanded = np.empty(n)
    for run in runs:
        commanded[run] = run_speed(run)
    flown_leg = np.bincount(legs, weights=lengths / commanded, minlength=n_legs)

    # merge neighbouring runs with close speeds, closest pair first, while every leg keeps its time
    while len(runs) > 1:
        speeds = np.array([commanded[r[0]] for r in runs])
        gaps = np.abs(np.diff(speeds))
        merged = False
        for j in np.argsort(gaps, kind="stable"):
            if gaps[j] > threshold:
                break
            cand = runs[j] + runs[j + 1]
            c = run_speed(cand)
            trial = flown_leg + np.bincount(legs[cand], weights=lengths[cand] / c - lengths[cand] / commanded[cand],
                                            minlength=n_legs)
            touched = np.unique(legs[cand])
            if np.all(np.abs(trial[touched] - planned_leg[touched]) <= allowed[touched]):
                runs[j:j + 2] = [cand]
                commanded[cand] = c
                flown_leg = trial
                merged = True
                break
        if not merged:
            break

    if options.whole_second_holds:
        is_node = np.array([nid is not None for nid in path.node_ids])
        hold[is_node] = np.maximum(np.ceil(hold[is_node] - 1e-9), 0.0)
    return TimedPath(path.xy.copy(), hold, lengths / commanded, commanded, path.node_ids,
                     path.planned_arrival_s.copy(), legs.copy())


# ---------------------------------------------------------------------------------------- kinematic time
@dataclass(frozen=True)
class NavStep:
    """One positional step of a mission as the kinematic model flies it."""

    seq: int
    command: int
    distance_m: float
    speed_mps: float
    flight_s: float
    hold_s: float
    arrival_s: float      #: arrival over the item's position, from the top of the take-off climb


@dataclass(frozen=True)
class MissionTiming:
    """The kinematic flight of a mission at its commanded speeds (piecewise constant speed, no acceleration)."""

    flight_time_s: float                          #: top of climb -> over the end point, holds included
    length_m: float                               #: horizontal length of the same stretch
    hold_s: float                                 #: total hold time in it
    speed_profile: tuple[tuple[int, float], ...]  #: (seq of the DO_CHANGE_SPEED, speed) in mission order
    steps: tuple[NavStep, ...] = field(default=())
    default_speed_used: bool = False              #: a leg was flown before any DO_CHANGE_SPEED


def mission_timing(items: Sequence[MissionItem], default_speed_mps: float = 10.0) -> MissionTiming:
    """Fly ``items`` (item 0 home) kinematically: the horizontal distance between successive positions (in
    metres about home, :func:`~mission_export.flown.nav_items`) divided by the cruise speed the last
    DO_CHANGE_SPEED set (:func:`ebtas_mav.vehicle.items.commanded_speed`; ``default_speed_mps`` — ArduCopter's
    WPNAV_SPEED default — before any), plus the holds (:func:`~ebtas_mav.vehicle.items.hold_time_s`).  The
    take-off climb and the landing descent are not counted; the clock stops at NAV_LAND (after the flight over to
    its position) or at RTL (which returns home, not part of the planned time)."""
    if not items:
        raise ExportError("an empty mission has no timing")
    nav, _ = nav_items(items)
    here = np.zeros(2)
    speed = default_speed_mps
    speed_set = False
    used_default = False
    clock = length = holds = 0.0
    airborne = False
    profile: list[tuple[int, float]] = []
    steps: list[NavStep] = []
    for it in nav:
        if it.command == DO_CHANGE_SPEED:
            commanded = commanded_speed(it)
            if commanded is not None:
                speed = commanded
                speed_set = True
                profile.append((it.seq, speed))
            continue
        if it.command == NAV_TAKEOFF:
            airborne = True
            continue
        if it.command == NAV_RETURN_TO_LAUNCH:
            break
        if it.command == NAV_DELAY and airborne:
            h = hold_time_s(it)
            clock += h
            holds += h
            continue
        if not (is_waypoint(it) or it.command == NAV_LAND):
            continue
        target = np.array([it.east, it.north]) if it.east is not None else here
        d = float(np.linalg.norm(target - here)) if airborne else 0.0
        if d > 0 and not speed_set:
            used_default = True
        t = d / speed if d > 0 else 0.0
        h = hold_time_s(it) if airborne else 0.0
        clock += t
        length += d
        here = target
        steps.append(NavStep(it.seq, it.command, d, speed, t, h, clock))
        if it.command == NAV_LAND:
            break
        clock += h
        holds += h
    return MissionTiming(clock, length, holds, tuple(profile), tuple(steps), used_default)
