"""How an ArduCopter-like autopilot flies a mission: the track and its timing (DESIGN.md, "The vehicle").

Pure numpy, no MAVLink.  :class:`Navigator` steps the flight in fixed steps of simulated time (the mock vehicle
calls it every tick); :func:`fly_mission` runs it to the end and returns the :class:`FlownTrack`.  The model was
written from the flights recorded on ArduCopter 4.5.6 SITL (``ardupilot-sitl/``), not from the autopilot's code;
``benchmarks/navigation.py`` prints its fit against every one of them.

What the recordings show, and how the model reproduces it:

* **Along-track motion is jerk- and acceleration-limited**: from a stop the vehicle needs ~10 s to reach 18 m/s.
  The model moves along the mission's polyline with speed ``v``, acceleration ``a`` and jerk ``|da/dt| <= J``,
  ``|a| <= A`` (``J``, ``A`` from ``WPNAV_JERK`` / ``WPNAV_ACCEL`` times fitted factors, :class:`Fit`).  Each step
  it takes the largest acceleration that (1) approaches the cruise speed without overshoot
  (``v + a^2 / 2J <= V``) and (2) still lets it meet every speed cap ahead with a jerk-limited braking manoeuvre
  (:func:`braking_distance`).
* **Cruise speed** of a leg: the last DO_CHANGE_SPEED (param 2, ground or air speed) executed before the leg,
  else ``WPNAV_SPEED``; never more than the speed the airframe holds (``VehicleProfile.hold_speed_mps``: the
  lean-angle limit).  DO items after a waypoint run when that waypoint is reached, so a speed change takes
  effect *after* the waypoint (the vehicle passes it at the old speed).
* **Short legs are slow**: the autopilot plans each straight leg as a rest-to-rest S-curve, so a leg of length
  ``L`` is never flown faster than the peak of that curve, :func:`leg_peak_speed` (25 m: 5.1 m/s, 100 m:
  12.9 m/s, whatever the commanded speed).  The speed entering a leg is capped by it too.
* **Corners**: at a waypoint where the track turns by ``theta`` the speed is at most
  :func:`corner_speed` (``g(theta) cot(theta/2)``, ``g`` fitted to the reach times: 20 deg 9.5 m/s, 45 deg 6.4,
  90 deg 5.2, 135 deg 3.0, 180 deg 0; the recorded minimum speeds are lower, 9.7 / 5.6 / 2.9 / 1.3, but brief);
  the vehicle passes within ~1 m of the point (the model: through it).
* **Spline waypoints** (NAV_SPLINE_WAYPOINT, 82) carry no leg or corner cap.  The path between them is a cubic
  Hermite curve whose tangent at a waypoint is the vector from the previous to the next waypoint (next to a
  straight leg: along it; from a stop: a tenth of the chord), the two tangents of a leg scaled down together where
  they add up to more than 4 chords.  The recorded tracks follow it: their positions lie within 4 m of the
  model's path on every calibration flight and within 17 m on the plan flown, where the vehicle swings 40-110 m
  past sharp turns and comes back (a path with half those tangents, the Catmull-Rom curve, is up to 86 m off).
* **Speed on spline legs**: along-track acceleration, braking and jerk of their own (from rest ~1.1 m/s^2, braking
  ~1.4 m/s^2: 14 m/s to 0 in 75 m).  The speed is capped by the lateral acceleration, ``sqrt(A_lat / k)``, with
  ``k`` the curvature of the smoother Catmull-Rom curve through the same waypoints (each cap at the same fraction
  of its leg) and the curvature of the flown curve averaged over ``Fit.curvature_window_m``: the flown curve
  bends harder within each leg than the vehicle slows for (an S-bend of 25 m legs is flown at 10-12 m/s), but a
  spline leaving a long straight for short legs bends hard and is flown slowly, as recorded.  No bend caps it
  below ``Fit.spline_min_speed_mps``: even through a reversal the vehicle's speed dips lower only for a moment
  as its velocity swings round (recorded: 2.1 m/s, 17 m/s 2 s later).
* **Look-ahead on spline legs**: the vehicle brakes only for what lies within the current and the next leg and
  within ``Fit.spline_lookahead_m``; it sees the stop that ends the run only on the leg that ends there (recorded:
  braking for a 16 m/s corner starts 55-80 m before it, for the last waypoint on entering its leg).  Too fast to
  stop there, it brakes all the way, passes the stop (reached then: 16 m/s passes a last waypoint 40 m after
  the one before at 12.7 m/s), brakes to a halt straight on and flies back to it.
* **Stops**: a waypoint with a hold time (param 1, seconds), the last waypoint before a LAND / LOITER / RTL /
  the mission end, is a stop (speed 0); it counts as reached ``Fit.stop_settle_s`` after the stop, or, with a
  hold, when the hold is over (as ArduCopter's "Reached command #N").
* **Take-off** (NAV_TAKEOFF): a vertical jerk-limited climb at ``WPNAV_SPEED_UP`` to its altitude, then the
  horizontal motion begins.  **Landing** (NAV_LAND): fly to its position if it has one, stop, descend at
  ``WPNAV_SPEED_DN`` to ``LAND_ALT_LOW`` (10 m) and at ``LAND_SPEED`` below.  RTL: fly home, land.
  NAV_LOITER_TIME: fly there, stop, hold param 1 s.  NAV_DELAY: hold param 1 s where it is.
* A pass-through waypoint counts as reached when the vehicle passes it.
"""
from __future__ import annotations

import bisect
import functools
import math
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from .commands import (DO_CHANGE_SPEED, NAV_DELAY, NAV_LAND, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH,
                       NAV_SPLINE_WAYPOINT, NAV_TAKEOFF, NAV_WAYPOINT)
from .items import NavItem, commanded_speed, hold_time_s, is_stop, is_waypoint
from .kinematics import ARRIVE_M, braking_distance, jerk_dt
from .profile import VehicleProfile

NAV_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF,
                          NAV_SPLINE_WAYPOINT, NAV_DELAY})
#: Altitude [m] below which ArduCopter lands at LAND_SPEED instead of WPNAV_SPEED_DN (LAND_ALT_LOW default).
LAND_ALT_LOW_M = 10.0
#: Length [m] of the straight past a spline run's stop on which an overrun brakes to a halt (far more than any
#: braking distance).
OVERRUN_EXTENSION_M = 1000.0
#: Room [m] by which a stop on a spline leg must be out of braking reach before it counts as overrun.
OVERRUN_MARGIN_M = 0.5
#: Speed [m/s] below which an overrun has come to a halt.
HALT_MPS = 0.05


@dataclass(frozen=True)
class Fit:
    """The constants fitted to the ArduCopter 4.5.6 SITL recordings (``benchmarks/navigation.py --fit``).

    They scale the autopilot's own parameters to what the vehicle really does (its position controller lags the
    S-curve it plans, so the effective limits are a little lower than the parameters).
    """

    accel_factor: float = 0.964         #: effective A = factor * WPNAV_ACCEL
    jerk_factor: float = 0.699          #: effective J = factor * WPNAV_JERK
    leg_jerk_factor: float = 0.882      #: jerk of the rest-to-rest leg curve that caps short legs
    corner_knots_deg: tuple[float, ...] = (20.0, 45.0, 90.0, 135.0)
    corner_gain: tuple[float, ...] = (1.676, 2.657, 5.197, 7.242)  #: g(theta) at the knots [m/s]
    lateral_accel_factor: float = 1.413  #: spline lateral acceleration limit = factor * WPNAV_ACCEL
    spline_accel_factor: float = 0.476   #: along-track acceleration on spline legs = factor * effective A
    spline_decel_factor: float = 0.562   #: ... and braking
    spline_jerk_factor: float = 1.242    #: along-track jerk on spline legs = factor * effective J
    spline_tangent_scale: float = 0.966  #: scales the 4-chord bound on a spline leg's two end tangents
    spline_tangent_gain: float = 1.0     #: flown tangent at a waypoint between spline legs = gain * (next - previous)
    curvature_window_m: float = 50.4     #: the flown curve's bends cap the speed averaged over this length [m]
    spline_lookahead_m: float = 85.7     #: on a spline leg, speed caps further ahead than this are not seen [m]
    spline_min_speed_mps: float = 3.0    #: no bend of a spline caps the speed below this [m/s]
    stop_settle_s: float = 0.286        #: a stop counts as reached this long after the vehicle stops
    vertical_accel_mps2: float = 0.728  #: take-off and landing vertical acceleration limit
    vertical_jerk_mps3: float = 0.8     #: ... and jerk
    speed_tau_s: float = 0.273          #: time constant of the last part of a speed change [s]

DEFAULT_FIT = Fit()


# ------------------------------------------------------------------------------------------------ 1-D kinematics
def leg_peak_speed(length_m: float, accel: float, jerk: float) -> float:
    """Peak speed [m/s] of a rest-to-rest jerk-limited S-curve over ``length_m``: the most a straight leg of that
    length is flown at.  Jerk-limited (``v < A^2/J``): ``L = 2 v sqrt(v/J)``; else ``L = v (v/A + A/J)``."""
    if length_m <= 0.0:
        return 0.0
    v = (0.5 * length_m * math.sqrt(jerk)) ** (2.0 / 3.0)
    if v * jerk <= accel * accel:
        return v
    b = accel / jerk
    return (-b + math.sqrt(b * b + 4.0 * length_m / accel)) / (2.0 / accel)


def corner_speed(turn_rad: float, fit: Fit = DEFAULT_FIT) -> float:
    """Speed cap [m/s] at a waypoint where the track turns by ``turn_rad``: ``g(theta) cot(theta / 2)`` with
    ``g`` interpolated between the fitted knots (constant beyond them); ``inf`` for a straight pass."""
    if turn_rad <= 1e-6:
        return math.inf
    if turn_rad >= math.pi - 1e-9:
        return 0.0
    g = float(np.interp(math.degrees(turn_rad), fit.corner_knots_deg, fit.corner_gain))
    return g / math.tan(0.5 * turn_rad)


@dataclass
class Axis:
    """A 1-D jerk-limited mover: position ``s``, speed ``v``, acceleration ``a``."""

    s: float = 0.0
    v: float = 0.0
    a: float = 0.0

    def step(self, dt: float, v_cruise: float, caps: Sequence[tuple[float, float]], accel: float, jerk: float,
             stop_at: float | None, tau: float = 0.0, decel: float | None = None,
             plan_decel: float | None = None) -> None:
        """Advance ``dt`` towards ``v_cruise`` while every cap ``(s_i, v_i)`` ahead (and a stop at ``stop_at``)
        stays reachable; the target's along-track position is never passed.  ``decel``: the braking limit where
        it differs from ``accel``; ``plan_decel``: the deceleration the braking for the caps and the stop is
        planned with where it is gentler still (``None``: ``decel``) — a lower cruise speed is still approached at
        up to ``decel``."""
        v, a = self.v, self.a
        if decel is None:
            decel = accel
        brake = decel if plan_decel is None else plan_decel
        lo, hi = max(-decel, a - jerk * dt), min(accel, a + jerk * dt)
        # the largest acceleration from which the speed still settles on v_cruise without overshoot at the end of
        # the step: with v' = v + (a + a') dt / 2, solve v' + a'^2 / 2J = v_cruise for a' (mirrored from above)
        sign = 1.0 if v_cruise >= v else -1.0
        gap = sign * (v_cruise - v) - 0.5 * sign * a * dt
        disc = 0.25 * dt * dt + 2.0 * gap / jerk
        want = sign * jerk * (-0.5 * dt + math.sqrt(disc)) if disc > 0 else -sign * jerk * dt
        if tau > 0.0:  # the velocity loop's lag: the last part of a speed change is exponential
            want = sign * min(sign * want, abs(v_cruise - v) / tau) if sign * want > 0 else want
        a_next = min(max(want, lo), hi)
        if not self._feasible(a_next, dt, caps, brake, jerk, stop_at):
            good, bad = lo, a_next
            if self._feasible(lo, dt, caps, brake, jerk, stop_at):
                for _ in range(10):
                    mid = 0.5 * (good + bad)
                    if self._feasible(mid, dt, caps, brake, jerk, stop_at):
                        good = mid
                    else:
                        bad = mid
            a_next = good
        v_next = v + 0.5 * (a + a_next) * dt
        if v_next < 0.0:  # stopped inside the step
            v_next, a_next = 0.0, 0.0
        ds = 0.5 * (v + v_next) * dt
        self.s += ds
        self.v, self.a = v_next, a_next
        if stop_at is not None and (self.s >= stop_at - ARRIVE_M or (self.v < 0.05 and stop_at - self.s < 0.05)):
            self.s, self.v, self.a = stop_at, 0.0, 0.0

    def _feasible(self, a_next: float, dt: float, caps, accel: float, jerk: float, stop_at: float | None) -> bool:
        v1 = self.v + 0.5 * (self.a + a_next) * dt
        if v1 < 0.0:
            return True
        s1 = self.s + 0.5 * (self.v + v1) * dt
        reach = braking_distance(v1, a_next, 0.0, accel, jerk)
        if stop_at is not None and s1 + reach > stop_at + 1e-6:
            return False
        for s_cap, v_cap in caps:
            gap = s_cap - s1
            if gap > reach:
                break
            if v1 > v_cap and braking_distance(v1, a_next, v_cap, accel, jerk) > max(gap, 0.0) + 1e-6:
                return False
        return True


# ------------------------------------------------------------------------------------------------ missions
@dataclass
class FlownTrack:
    """What :func:`fly_mission` returns: samples every ``sample_s`` and the time each nav item was reached."""

    t: np.ndarray
    east: np.ndarray
    north: np.ndarray
    up: np.ndarray
    speed: np.ndarray                 #: horizontal ground speed [m/s]
    climb: np.ndarray                 #: vertical speed [m/s], up positive
    reached: dict[int, float]         #: seq -> seconds since the start of the flight
    landed_s: float | None = None     #: touch-down time, if the mission lands


@dataclass
class _Run:
    """A stretch of horizontal flight from ``start`` through waypoints to a stop."""

    points: np.ndarray                 #: (n+1, 2): the start, then each waypoint
    ups: np.ndarray                    #: altitude at each point
    seqs: list[int]                    #: seq of each waypoint (points[1:])
    s_points: np.ndarray               #: along-track position of each point
    caps: list[tuple[float, float]]    #: (s, v_max) at the pass-through waypoints
    leg_caps: np.ndarray               #: per leg: speed cap of the leg's own length (inf for splines)
    spline_legs: np.ndarray            #: per leg: True where it ends at a spline waypoint
    speeds: list[float | None]         #: per leg: DO_CHANGE_SPEED executed on reaching its start (None: keep)
    holds: list[float]                 #: per waypoint: hold time [s] (stop) or -1 (pass through)
    stop_index: int                    #: index in seqs of the waypoint where the run stops
    geom_xy: np.ndarray                #: the flown path as a dense polyline (splines sampled)
    geom_s: np.ndarray                 #: along-track position of each of its vertices

    def __post_init__(self) -> None:
        self.caps_s = [c[0] for c in self.caps]     # for bisection
        self.s_points_list = self.s_points.tolist()
        self.ups_list = self.ups.tolist()
        self.spline_legs_list = self.spline_legs.tolist()
        self._kernel_arrays: RunArrays | None = None
        self.limits: np.ndarray | None = None    #: (straight, spline) x (accel, decel, jerk): set by the navigator

    @functools.cached_property
    def geom_s_list(self) -> list[float]:
        return self.geom_s.tolist()

    @functools.cached_property
    def geom_list(self) -> list[list[float]]:
        return self.geom_xy.tolist()

    def kernel_arrays(self) -> "RunArrays":
        """The run as :func:`ebtas_mav.vehicle.run_kernel.fly_run` takes it."""
        if self._kernel_arrays is None:
            caps = np.asarray(self.caps, float).reshape(-1, 2)
            speeds = np.array([math.nan if v is None else v for v in self.speeds], float)
            contiguous = np.ascontiguousarray
            self._kernel_arrays = RunArrays(
                contiguous(self.s_points, float), np.asarray(self.holds, float), contiguous(self.leg_caps, float),
                contiguous(self.spline_legs, bool), speeds, self.stop_index, contiguous(caps[:, 0]),
                contiguous(caps[:, 1]), contiguous(self.geom_s, float), contiguous(self.geom_xy[:, 0], float),
                contiguous(self.geom_xy[:, 1], float), contiguous(self.ups, float), self.limits)
        return self._kernel_arrays


class RunArrays(NamedTuple):
    """A :class:`_Run` as arrays, in the order :func:`ebtas_mav.vehicle.run_kernel.fly_run` takes them."""

    s_points: np.ndarray
    holds: np.ndarray
    leg_caps: np.ndarray
    spline_legs: np.ndarray
    speeds: np.ndarray         #: NaN: no speed change
    stop_index: int
    caps_s: np.ndarray
    caps_v: np.ndarray
    geom_s: np.ndarray
    geom_x: np.ndarray
    geom_y: np.ndarray
    ups: np.ndarray
    limits: np.ndarray


class MissionStepper:
    """What the navigators of both autopilots share (:class:`Navigator`, :class:`ebtas_mav.vehicle.px4
    .Px4Navigator`): the mission's items flown one phase at a time.  A subclass sets ``items``, ``index``,
    ``phase``, ``time``, ``done``, ``v_east``, ``v_north`` and defines ``_begin`` (start the item at ``index``,
    setting ``phase``; ``"next"`` when it completed at once) and one ``_step_<phase>(dt)`` per phase."""

    @property
    def speed(self) -> float:
        return math.hypot(self.v_east, self.v_north)

    def step(self, dt: float) -> list[int]:
        """Advance ``dt`` seconds; the seqs of the items reached in it."""
        reached: list[int] = []
        self.time += dt
        if self.done:
            return reached
        guard = 0
        while self.phase == "next" and not self.done and guard < 10_000:
            guard += 1
            reached += self._begin()
        if self.done:
            self.v_east = self.v_north = 0.0
            return reached
        handler = getattr(self, "_step_" + self.phase)
        reached += handler(dt)
        while self.phase == "next" and not self.done and guard < 10_000:  # items that complete at once
            guard += 1
            reached += self._begin()
        return reached

    def _item(self) -> NavItem | None:
        return self.items[self.index] if self.index < len(self.items) else None

    def _index_of(self, seq: int) -> int:
        return next(k for k, it in enumerate(self.items) if it.seq == seq)

    def _item_by_seq(self, seq: int) -> NavItem:
        return self.items[self._index_of(seq)]


def record_flight(nav: MissionStepper, dt: float, sample_s: float, max_time_s: float,
                  fast_run=None) -> FlownTrack:
    """Step ``nav`` to the end of its mission (or ``max_time_s``) and return its track, sampled every
    ``sample_s`` (and at the end), with the first time each seq was reached.  ``fast_run(nav, every, n, emit,
    reached)``, where given, may fly a stretch at once (handing its samples to ``emit`` as rows of
    :func:`samples`, returning the new step count) or return None."""
    every = max(1, int(round(sample_s / dt)))
    rows: list = []                    # the per-tick samples since the last stretch
    blocks: list[np.ndarray] = []
    reached: dict[int, float] = {}

    def emit(block: np.ndarray) -> None:
        if rows:
            blocks.append(np.array(rows, float).reshape(-1, 6))
            rows.clear()
        blocks.append(block)

    n = 0
    while not nav.done and nav.time < max_time_s:
        if fast_run is not None:
            done = fast_run(nav, every, n, emit, reached)
            if done is not None:
                n = done
                continue
        for seq in nav.step(dt):
            reached.setdefault(seq, nav.time)
        n += 1
        if n % every == 0 or nav.done:
            rows.append((nav.time, nav.east, nav.north, nav.up, nav.speed, nav.climb))
    emit(np.zeros((0, 6)))
    data = np.vstack(blocks)
    return FlownTrack(data[:, 0], data[:, 1], data[:, 2], data[:, 3], data[:, 4], data[:, 5], reached,
                      nav.time if nav.landed else None)


def samples(buffer: np.ndarray) -> np.ndarray:
    """A compiled stretch's samples (time, east, north, up, v_east, v_north, climb) as track rows (time, east,
    north, up, speed, climb); the speed is ``MissionStepper.speed``'s ``math.hypot`` (numpy's differs in the last
    bit)."""
    out = np.delete(buffer, 5, axis=1)
    out[:, 4] = np.fromiter(map(math.hypot, buffer[:, 4].tolist(), buffer[:, 5].tolist()), float, len(buffer))
    return out


class Navigator(MissionStepper):
    """Flies a mission item list step by step (the mock vehicle's autopilot; :func:`fly_mission` runs it through).

    ``start``: the vehicle's ``(east, north, up)`` when the mission starts; ``vertical_speed``: its climb rate
    then.  ``step(dt)`` returns the seqs reached in that step (nav items, in order); :attr:`done` once the
    mission is over (landed, or after its last item).
    """

    def __init__(self, items: Sequence[NavItem], profile: VehicleProfile, start: tuple[float, float, float],
                 vertical_speed: float = 0.0, fit: Fit = DEFAULT_FIT, first: int | None = None,
                 cruise_speed: float | None = None, home: tuple[float, float] = (0.0, 0.0)):
        self.items = list(items)
        self.profile = profile
        self.fit = fit
        self.accel = fit.accel_factor * profile.accel_mps2
        self.jerk = fit.jerk_factor * profile.jerk_mps3
        self.leg_jerk = fit.leg_jerk_factor * profile.jerk_mps3
        self.lateral_accel = fit.lateral_accel_factor * profile.accel_mps2
        self.home = home
        self.east, self.north, self.up = map(float, start)
        self.v_east = self.v_north = 0.0
        self.vertical = Axis(self.up, vertical_speed, 0.0)
        self.cruise = min(cruise_speed if cruise_speed is not None else profile.default_speed_mps,
                          profile.hold_speed_mps)
        self.index = 0 if first is None else next((k for k, it in enumerate(self.items) if it.seq >= first),
                                                  len(self.items))
        self.time = 0.0
        self.done = False
        self.landed = False
        self.phase: str = "next"
        self._run: _Run | None = None
        self._axis: Axis | None = None
        self._next_wp = 0
        self._wait_until = 0.0
        self._pending: list[int] = []
        self._land_target = 0.0
        self._overrun = False          #: braking for a spline run's stop that cannot be met in its last leg
        self._passed = False           #: ... and the stop is passed: braking to a halt beyond it
        self._early: set[int] = set()  #: stops reported when passed (not again when flown back to)

    # ------------------------------------------------------------------ state
    @property
    def current_seq(self) -> int | None:
        """The nav item being flown (MISSION_CURRENT): the next waypoint of a run, else the item at ``index``."""
        if self._run is not None and self._next_wp < len(self._run.seqs):
            return self._run.seqs[self._next_wp]
        if self.index < len(self.items):
            return self.items[self.index].seq
        return None

    @property
    def climb(self) -> float:
        return self.vertical.v

    # ------------------------------------------------------------------ stepping
    def _begin(self) -> list[int]:
        """Start the item at ``index`` (DO items run at once); sets ``phase``."""
        it = self._item()
        if it is None:
            self.done = True
            return []
        if it.command == DO_CHANGE_SPEED:
            self._apply_speed(it)
            self.index += 1
            return []
        if it.command == NAV_TAKEOFF:
            target = it.up if it.up is not None and it.up > 0 else max(self.up, 1.0)
            self._climb_to = max(target, self.up)
            self.phase = "takeoff"
            return []
        if is_waypoint(it):
            self._start_run()
            self.phase = "run"
            return []
        if it.command == NAV_DELAY:
            self._wait_until = self.time + hold_time_s(it)
            self.phase = "delay"
            return []
        if it.command in (NAV_LAND, NAV_RETURN_TO_LAUNCH):
            xy = (it.east, it.north) if it.command == NAV_LAND else self.home
            if xy[0] is not None and xy[1] is not None and math.hypot(xy[0] - self.east, xy[1] - self.north) > 0.5:
                self._start_run(target=(float(xy[0]), float(xy[1])))
                self.phase = "run"
            else:
                self.phase = "land"
            return []
        # an item this model does not fly: skip it
        self.index += 1
        return [it.seq]

    def _apply_speed(self, it: NavItem) -> None:
        speed = commanded_speed(it)
        if speed is not None:
            self.cruise = min(speed, self.profile.hold_speed_mps)

    # ------------------------------------------------------------------ take-off, delay, land
    def _step_takeoff(self, dt: float) -> list[int]:
        ax = self.vertical
        ax.step(dt, self.profile.climb_mps, (), self.fit.vertical_accel_mps2, self.fit.vertical_jerk_mps3,
                self._climb_to)
        self.up = ax.s
        if ax.s >= self._climb_to - ARRIVE_M:
            ax.v = ax.a = 0.0
            seq = self._item().seq
            self.index += 1
            self.phase = "next"
            return [seq]
        return []

    def _step_delay(self, dt: float) -> list[int]:
        self.v_east = self.v_north = 0.0
        if self.time >= self._wait_until - 1e-9:
            seq = self._item().seq
            self.index += 1
            self.phase = "next"
            return [seq]
        return []

    def _step_hold(self, dt: float) -> list[int]:
        self.v_east = self.v_north = 0.0
        if self.time >= self._wait_until - 1e-9:
            self._finish_run()
            return [self._hold_seq]
        return []

    def _step_land(self, dt: float) -> list[int]:
        self.v_east = self.v_north = 0.0
        it = self._item()
        speed = self.profile.descent_mps if self.up > LAND_ALT_LOW_M else self.profile.land_mps
        self.up = max(0.0, self.up - speed * dt)
        self.vertical = Axis(self.up, -speed, 0.0)
        if self.up <= 0.0:
            self.up = 0.0
            self.vertical = Axis(0.0, 0.0, 0.0)
            self.landed = True
            self.done = True
            self.index += 1
            return [it.seq]
        return []

    # ------------------------------------------------------------------ horizontal runs
    def _start_run(self, target: tuple[float, float] | None = None) -> None:
        """Collect the waypoints from ``index`` up to the next stop into a :class:`_Run`."""
        pts = [(self.east, self.north)]
        ups = [self.up]
        seqs, holds, kinds, speeds = [], [], [], []
        pending_speed: float | None = None
        if target is not None:
            it = self._item()
            pts.append(target)
            ups.append(self.up)
            seqs.append(it.seq)
            holds.append(0.0)
            kinds.append(NAV_WAYPOINT)
            speeds.append(None)
            stop_index = 0
        else:
            k = self.index
            stop_index = -1
            while k < len(self.items):
                it = self.items[k]
                if it.command == DO_CHANGE_SPEED:
                    speed = commanded_speed(it)
                    if speed is not None:
                        pending_speed = min(speed, self.profile.hold_speed_mps)
                    k += 1
                    continue
                if not is_waypoint(it):
                    break
                if it.east is None or it.north is None:
                    break
                pts.append((it.east, it.north))
                ups.append(it.up if it.up is not None else ups[-1])
                seqs.append(it.seq)
                kinds.append(it.command)
                speeds.append(pending_speed)
                pending_speed = None
                stop = is_stop(it)
                holds.append(hold_time_s(it) if stop else -1.0)
                k += 1
                if stop:
                    break
            stop_index = len(seqs) - 1
            if holds and holds[-1] < 0:
                holds[-1] = 0.0
            if not seqs:  # a waypoint without a position: skip it
                it = self._item()
                self.index += 1
                self.phase = "next"
                self._pending.append(it.seq)
                return
        self._make_run(pts, ups, seqs, holds, kinds, speeds, stop_index)

    def _make_run(self, pts, ups, seqs, holds, kinds, speeds, stop_index) -> None:
        points = np.asarray(pts, float)
        seg = np.diff(points, axis=0)
        spline_legs = np.array([kinds[j] == NAV_SPLINE_WAYPOINT for j in range(len(seg))], bool)
        geom_xy, geom_s, s_points, lateral_caps = self._geometry(points, spline_legs)
        lengths = np.diff(s_points)
        leg_caps = np.array([math.inf if spline_legs[j] else leg_peak_speed(lengths[j], self.accel, self.leg_jerk)
                             for j in range(len(lengths))])
        caps = list(lateral_caps)
        for j in range(len(seqs) - 1):  # the waypoint between leg j and leg j+1
            if holds[j] >= 0:
                caps.append((s_points[j + 1], 0.0))
                continue
            v = leg_caps[j + 1]
            if not (spline_legs[j] and spline_legs[j + 1]):
                v = min(v, corner_speed(_turn(seg[j], seg[j + 1]), self.fit))
            caps.append((s_points[j + 1], v))
        caps.sort()
        self._run = _Run(points, np.asarray(ups, float), seqs, s_points, caps, leg_caps, spline_legs, speeds, holds,
                         stop_index, geom_xy, geom_s)
        self._run.limits = np.array([self._limits(False), self._limits(True)], float)
        self._axis = Axis(0.0, self.speed, 0.0)
        self._next_wp = 0
        self._leg = 0
        self._overrun = self._passed = False

    def _geometry(self, points: np.ndarray, spline_legs: np.ndarray):
        """The run's path: straight legs as they are, spline legs as cubic Hermite curves (:meth:`_curve`), with a
        straight past a spline stop for an overrun.  Returns the dense polyline, its along-track positions, the
        positions of the waypoints, and ``(s, v)`` caps where the curvature ``k`` limits the speed to
        ``sqrt(A_lat / k)`` (never below ``Fit.spline_min_speed_mps``): the curvature of the smoother Catmull-Rom
        curve through the same waypoints (tangent gain 1/2), each cap moved to the same fraction of its leg on the
        flown curve, and that of the flown curve averaged over ``Fit.curvature_window_m``."""
        if not spline_legs.any():
            s_points = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
            return points, s_points, s_points, []
        xy, s, s_points = self._curve(points, spline_legs, self.fit.spline_tangent_gain)
        if spline_legs[-1]:
            # beyond the stop, straight on along the end tangent: where an overrun brakes to a halt
            d = xy[-1] - xy[-2]
            xy = np.vstack([xy, xy[-1] + OVERRUN_EXTENSION_M * d / float(np.hypot(*d))])
            s = np.append(s, s[-1] + OVERRUN_EXTENSION_M)
        cr_xy, cr_s, cr_points = self._curve(points, spline_legs, 0.5)
        inner, curvature = _curvature(cr_xy, cr_s, 0.0)
        # a cap's position on the flown curve: the same fraction of the same leg
        leg = np.clip(np.searchsorted(cr_points, inner, side="right") - 1, 0, len(cr_points) - 2)
        span = cr_points[leg + 1] - cr_points[leg]
        frac = np.where(span > 0, (inner - cr_points[leg]) / np.where(span > 0, span, 1.0), 0.0)
        flown_s = s_points[leg] + frac * (s_points[leg + 1] - s_points[leg])
        at, bends = [flown_s], [curvature]
        if self.fit.curvature_window_m > 0:  # and the wider bends of the flown curve itself
            n_flown = len(xy) - (1 if spline_legs[-1] else 0)
            f_inner, f_curv = _curvature(xy[:n_flown], s[:n_flown], self.fit.curvature_window_m)
            at.append(f_inner)
            bends.append(f_curv)
        caps = []
        hold = self.profile.hold_speed_mps
        for where, k in zip(at, bends):
            bent = np.flatnonzero(k > 0)
            v = np.maximum(np.sqrt(self.lateral_accel / k[bent]), self.fit.spline_min_speed_mps)
            slow = v < hold
            caps.extend(zip(where[bent][slow].tolist(), v[slow].tolist()))
        return xy, s, s_points, caps

    def _curve(self, points: np.ndarray, spline_legs: np.ndarray, gain: float):
        """The dense polyline through ``points`` (straight legs straight, spline legs cubic Hermite curves with
        tangent gain ``gain``, :func:`spline_piece`), its along-track positions and those of the points."""
        n = len(points) - 1
        pieces = [points[:1]]
        for j in range(n):
            p0, p1 = points[j], points[j + 1]
            if not spline_legs[j] or float(np.hypot(*(p1 - p0))) <= 0:
                pieces.append(p1[None, :])
                continue
            pieces.append(spline_piece(points, spline_legs, j, gain, self.fit.spline_tangent_scale)[1:])
        xy = np.vstack(pieces)
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
        # each piece ends at its leg's end point (at u = 1 the Hermite basis is exactly (0, 0, 1, 0))
        ends = np.cumsum([len(piece) for piece in pieces]) - 1
        return xy, s, s[ends]

    def _step_run(self, dt: float) -> list[int]:
        run, ax = self._run, self._axis
        reached: list[int] = list(self._pending)
        self._pending.clear()
        if self._next_wp >= len(run.seqs):
            self._finish_run()
            return reached
        leg = min(self._leg, len(run.leg_caps) - 1)
        v_cruise = min(self.cruise, run.leg_caps[leg])
        stop_s = run.s_points[run.stop_index + 1]
        accel, decel, jerk = self._limits(run.spline_legs_list[leg])
        if self._passed:  # past the stop: brake to a halt straight on, then fly back to it
            ax.step(dt, 0.0, (), accel, jerk, None, self.fit.speed_tau_s, decel)
            self._set_position(ax.s, ax.v)
            if ax.v < HALT_MPS:
                self._return_to_stop()
            return reached
        stop_at, horizon = spline_horizon(run, self._next_wp, leg)
        if stop_at is not None and run.spline_legs[leg] and (
                self._overrun or braking_distance(ax.v, ax.a, 0.0, decel, jerk) > stop_s - ax.s + OVERRUN_MARGIN_M):
            self._overrun = True      # too fast to stop at it: brake all the way and pass it
            stop_at, v_cruise = None, 0.0
        # the caps ahead within reach of this step and a full stop (sorted by position: a bisection, not a scan)
        reach = ax.s + (ax.v + abs(ax.a) * dt) * dt + braking_distance(ax.v + abs(ax.a) * dt + jerk_dt(jerk, dt),
                                                                     max(ax.a, 0.0), 0.0, decel, jerk) + 1.0
        look = self.fit.spline_lookahead_m if run.spline_legs_list[leg] else math.inf
        caps = run.caps[bisect.bisect_left(run.caps_s, ax.s - 1e-9):
                        bisect.bisect_right(run.caps_s, min(reach, horizon, ax.s + look))]
        ax.step(dt, v_cruise, caps, accel, jerk, stop_at, self.fit.speed_tau_s, decel)
        # passed waypoints
        while self._next_wp < len(run.seqs) and ax.s >= run.s_points[self._next_wp + 1] - ARRIVE_M:
            j = self._next_wp
            if run.holds[j] >= 0:  # the stop
                if ax.v > 0.0:
                    if self._overrun:  # passed at speed: reached now (a hold waits until it is flown back to)
                        self._passed = True
                        if run.holds[j] == 0.0:
                            reached.append(run.seqs[j])
                            self._early.add(run.seqs[j])
                    break
                self._set_position(ax.s, 0.0)
                self._stop_reached_at = self.time + self.fit.stop_settle_s
                self.phase = "settle"
                return reached
            reached.append(run.seqs[j])
            self._advance_leg(j)
        self._set_position(ax.s, ax.v)
        return reached

    def _limits(self, spline: bool) -> tuple[float, float, float]:
        """Along-track acceleration, braking and jerk limits on a straight or a spline leg."""
        if not spline:
            return self.accel, self.accel, self.jerk
        fit = self.fit
        return (self.accel * fit.spline_accel_factor, self.accel * fit.spline_decel_factor,
                self.jerk * fit.spline_jerk_factor)

    def _fast_path(self) -> bool:
        """Whether :func:`_fly_run` may fly the current run on: not once an overrun of a spline run's stop has
        begun (only :meth:`_step_run` flies that; the kernel hands back where it would begin)."""
        return not self._passed and not self._overrun

    def _return_to_stop(self) -> None:
        """After an overrun: a straight run from here back to the stop that was passed."""
        run = self._run
        j = run.stop_index
        point = run.points[j + 1]
        self._make_run([(self.east, self.north), (float(point[0]), float(point[1]))], [self.up, run.ups_list[j + 1]],
                       [run.seqs[j]], [run.holds[j]], [NAV_WAYPOINT], [None], 0)

    def _advance_leg(self, j: int) -> None:
        """Waypoint ``j`` of the run is passed: the DO items after it run now (speed change)."""
        self._next_wp = j + 1
        self._leg = j + 1
        if j + 1 < len(self._run.speeds) and self._run.speeds[j + 1] is not None:
            self.cruise = self._run.speeds[j + 1]
        self.index = self._index_of(self._run.seqs[j]) + 1

    def _step_settle(self, dt: float) -> list[int]:
        self.v_east = self.v_north = 0.0
        if self.time < self._stop_reached_at - 1e-9:
            return []
        run = self._run
        j = self._next_wp
        seq = run.seqs[j]
        hold = run.holds[j]
        self._advance_leg(j)
        if self._item_by_seq(seq).command in (NAV_LAND, NAV_RETURN_TO_LAUNCH):  # flew over to land: now descend
            self.index = self._index_of(seq)
            self._run = None
            self.phase = "land"
            return []
        if hold > 0:  # ArduCopter reports the waypoint reached when its hold is over
            self._wait_until = self.time + hold
            self._hold_seq = seq
            self.phase = "hold"
            return []
        self._finish_run()
        return [] if seq in self._early else [seq]

    def _finish_run(self) -> None:
        self._run = None
        self._axis = None
        self.phase = "next"

    def _set_position(self, s: float, v: float) -> None:
        run = self._run
        gs, gxy = run.geom_s_list, run.geom_list
        j = min(max(bisect.bisect_right(gs, s) - 1, 0), len(gxy) - 2)
        length = gs[j + 1] - gs[j]
        f = 0.0 if length <= 0 else min(1.0, max(0.0, (s - gs[j]) / length))
        (x0, y0), (x1, y1) = gxy[j], gxy[j + 1]
        self.east, self.north = x0 + f * (x1 - x0), y0 + f * (y1 - y0)
        sp = run.s_points_list
        k = min(max(bisect.bisect_right(sp, s) - 1, 0), len(sp) - 2)
        span = sp[k + 1] - sp[k]
        g = 0.0 if span <= 0 else min(1.0, max(0.0, (s - sp[k]) / span))
        self.up = run.ups_list[k] + g * (run.ups_list[k + 1] - run.ups_list[k])
        if length > 0:
            self.v_east, self.v_north = v * (x1 - x0) / length, v * (y1 - y0) / length
        else:
            self.v_east = self.v_north = 0.0

def spline_piece(points: np.ndarray, spline_legs, j: int, gain: float, tangent_scale: float) -> np.ndarray:
    """The flown curve of spline leg ``j`` of the run through ``points`` (``spline_legs``: per leg, whether it
    ends at a spline waypoint), from ``points[j]`` to ``points[j + 1]``: a cubic Hermite curve sampled every
    ~2 m (at least 8 pieces).  Its end tangents (du units): from a stop a tenth of the chord; after or before a
    straight leg along it; between spline legs ``gain`` times the vector from the previous to the next waypoint;
    both scaled down together when they add up to more than ``4 chords * tangent_scale``."""
    n = len(points) - 1
    p0, p1 = points[j], points[j + 1]
    chord = float(np.hypot(*(p1 - p0)))
    if j == 0:
        m0 = 0.1 * (p1 - p0)
    elif not spline_legs[j - 1]:
        m0 = points[j] - points[j - 1]
    else:
        m0 = gain * (p1 - points[j - 1])
    if j + 1 >= n:
        m1 = 0.1 * (p1 - p0)
    elif not spline_legs[j + 1]:
        m1 = points[j + 2] - p1
    else:
        m1 = gain * (points[j + 2] - p0)
    total = float(np.hypot(*m0) + np.hypot(*m1))
    limit = tangent_scale * 4.0 * chord
    if total > limit > 0:
        m0, m1 = m0 * (limit / total), m1 * (limit / total)
    u = np.linspace(0.0, 1.0, max(8, int(math.ceil(chord / 2.0))) + 1)[:, None]
    h00, h10, h01, h11 = 2 * u ** 3 - 3 * u ** 2 + 1, u ** 3 - 2 * u ** 2 + u, -2 * u ** 3 + 3 * u ** 2, u ** 3 - u ** 2
    return h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1


def _curvature(xy: np.ndarray, s: np.ndarray, window: float) -> tuple[np.ndarray, np.ndarray]:
    """The curvature [1/m] of a dense polyline at its inner vertices (their along-track positions, the
    curvatures): the turn at the vertex over the mean length of its two edges, or with ``window > 0`` the turn over
    that length of path about the vertex divided by it (bends much shorter than the window are spread out)."""
    ds = np.diff(s)
    d = np.diff(xy, axis=0)
    turn = np.zeros(len(xy))
    ok = (ds[:-1] > 0) & (ds[1:] > 0)
    cos = np.einsum("ij,ij->i", d[:-1], d[1:]) / np.where(ok, ds[:-1] * ds[1:], 1.0)
    turn[1:-1] = np.where(ok, np.arccos(np.clip(cos, -1.0, 1.0)), 0.0)
    inner = s[1:-1]
    if window > 0:
        cum = np.cumsum(turn)
        lo_s, hi_s = inner - 0.5 * window, inner + 0.5 * window
        within = cum[np.searchsorted(s, hi_s, side="right") - 1] - cum[np.searchsorted(s, lo_s, side="right") - 1]
        curvature = within / np.maximum(np.minimum(hi_s, s[-1]) - np.maximum(lo_s, 0.0), 1e-12)
    else:
        curvature = turn[1:-1] / np.maximum(0.5 * (ds[:-1] + ds[1:]), 1e-12)
    return inner, np.where(ok, curvature, 0.0)


def spline_horizon(run: _Run, next_wp: int, leg: int) -> tuple[float | None, float]:
    """What the vehicle brakes for on leg ``leg`` of ``run`` (flying to waypoint ``next_wp``): the stop's
    position, or ``None`` where it is not yet in view, and how far ahead speed caps are in view (besides
    ``Fit.spline_lookahead_m``, which the callers apply).  On a spline leg the vehicle looks ahead only to the end
    of the next leg, and sees a stop that ends a spline leg only on that leg; on a straight leg it sees the whole
    run, and a stop at the end of a straight leg is seen from anywhere."""
    stop_s = run.s_points_list[run.stop_index + 1]
    if not run.spline_legs_list[leg]:
        return stop_s, math.inf
    horizon = run.s_points_list[min(next_wp + 2, len(run.s_points_list) - 1)]
    seen = next_wp >= run.stop_index or not run.spline_legs_list[run.stop_index]
    return (stop_s if seen else None), horizon


def _turn(d0: np.ndarray, d1: np.ndarray) -> float:
    """Turn angle [rad] between two leg directions (0 straight on, pi a reversal)."""
    n0, n1 = float(np.hypot(*d0)), float(np.hypot(*d1))
    if n0 <= 0 or n1 <= 0:
        return 0.0
    c = float(np.dot(d0, d1)) / (n0 * n1)
    return math.acos(max(-1.0, min(1.0, c)))


def _fly_run(nav: Navigator, dt: float, every: int, n: int, emit, reached: dict[int, float],
             max_time_s: float) -> int:
    """Flies ``nav``'s current horizontal run as ``n``-th and later steps of :func:`fly_mission` would, in the
    compiled kernel (:func:`ebtas_mav.vehicle.run_kernel.fly_run`: the same arithmetic in the same order, so the
    track is :meth:`Navigator.step`'s to the last bit).  Returns the step count; hands back to
    :meth:`Navigator.step` where a step would do anything but move along the run (its end, a pending item, the
    time limit)."""
    from .run_kernel import ROW_BUFFER, ROW_FIELDS, fly_run

    from .run_kernel import position

    run, ax, fit = nav._run, nav._axis, nav.fit
    state = np.array([ax.s, ax.v, ax.a, nav.time, nav._next_wp, nav._leg, nav.cruise, n], float)
    buffer = np.empty((ROW_BUFFER, ROW_FIELDS))
    passed = np.empty((len(run.seqs), 2))
    status, n_rows, n_passed = fly_run(state, *run.kernel_arrays(), fit.speed_tau_s, fit.spline_lookahead_m, OVERRUN_MARGIN_M, nav.climb, dt,
                                       every, max_time_s, buffer, passed)
    for j, time in passed[:n_passed].tolist():
        reached.setdefault(run.seqs[int(j)], time)
        nav._advance_leg(int(j))
    if n_rows:
        emit(samples(buffer[:n_rows]))
    s, v, a, time = state[:4].tolist()
    ax.s, ax.v, ax.a, nav.time = s, v, a, time
    steps = int(state[7])
    if status == 1 or steps > n:      # Navigator._set_position, compiled
        k = run.kernel_arrays()
        nav.east, nav.north, nav.up, nav.v_east, nav.v_north = position(
            s, 0.0 if status == 1 else v, k.geom_s, k.geom_x, k.geom_y, k.s_points, k.ups)
    if status == 1:       # stopped at the run's stop: settling
        nav._stop_reached_at = time + fit.stop_settle_s
        nav.phase = "settle"
    return steps


def _fly_vertical(nav: Navigator, dt: float, every: int, n: int, emit, max_time_s: float) -> int:
    """The take-off climb or the landing's descent of ``nav`` by the compiled kernels
    (:func:`~ebtas_mav.vehicle.run_kernel.fly_climb`, :func:`~ebtas_mav.vehicle.run_kernel.fly_descent`: the
    arithmetic of :meth:`Navigator._step_takeoff` and :meth:`Navigator._step_land`) up to the step that ends it,
    which :meth:`Navigator.step` flies.  Returns the step count."""
    from .run_kernel import ROW_BUFFER, ROW_FIELDS, fly_climb, fly_descent

    buffer = np.empty((ROW_BUFFER, ROW_FIELDS))
    if nav.phase == "takeoff":
        ax = nav.vertical
        state = np.array([ax.s, ax.v, ax.a, nav.time, n], float)
        n_rows = fly_climb(state, nav.profile.climb_mps, nav.fit.vertical_accel_mps2, nav.fit.vertical_jerk_mps3,
                           nav._climb_to, dt, every, max_time_s, nav.east, nav.north, nav.v_east, nav.v_north,
                           buffer)
        ax.s, ax.v, ax.a, nav.time, steps = state.tolist()
        nav.up = ax.s
    else:
        state = np.array([nav.up, nav.time, n, nav.climb], float)
        n_rows = fly_descent(state, nav.profile.descent_mps, nav.profile.land_mps, LAND_ALT_LOW_M, dt, every,
                             max_time_s, nav.east, nav.north, buffer)
        up, nav.time, steps, climb = state.tolist()
        if int(steps) > n:
            nav.v_east = nav.v_north = 0.0
            nav.up = up
            nav.vertical = Axis(up, climb, 0.0)
    if n_rows:
        emit(samples(buffer[:n_rows]))
    return int(steps)


def fly_mission(items: Sequence[NavItem], profile: VehicleProfile | None = None,
                start: tuple[float, float, float] = (0.0, 0.0, 0.0), vertical_speed: float = 0.0,
                fit: Fit = DEFAULT_FIT, dt: float = 0.05, sample_s: float = 0.1, max_time_s: float = 36_000.0,
                home: tuple[float, float] = (0.0, 0.0)) -> FlownTrack:
    """Fly ``items`` from ``start`` to the end with the model and return the track (see the module docstring).

    ``items`` start with the first item to fly (for ArduPilot: without item 0, home).
    """
    nav = Navigator(items, profile or VehicleProfile(), start, vertical_speed, fit, home=home)

    def fast_run(nav: Navigator, every: int, n: int, emit, reached: dict) -> int | None:
        if (nav.phase == "run" and nav._run is not None and nav._next_wp < len(nav._run.seqs) and not nav._pending
                and nav._fast_path()):
            steps = _fly_run(nav, dt, every, n, emit, reached, max_time_s)
        elif nav.phase in ("takeoff", "land") and not nav._pending:
            steps = _fly_vertical(nav, dt, every, n, emit, max_time_s)
        else:
            return None
        return steps if steps > n else None     # no step flown (an overrun, the top, touch-down): step flies it

    return record_flight(nav, dt, sample_s, max_time_s, fast_run)
