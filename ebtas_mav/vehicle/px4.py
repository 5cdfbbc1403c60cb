"""How PX4 1.15.4 flies a mission of plain waypoints: the track and its timing (the PX4 counterpart of
:mod:`ebtas_mav.vehicle.navigation`, with the same interface: :class:`Px4Navigator` steps it, :func:`fly_mission`
runs it to the end and returns the same :class:`~ebtas_mav.vehicle.navigation.FlownTrack`).

Written from the flights recorded on PX4 v1.15.4 SITL (SIH quadcopter, ``px4-sitl/``: 21 missions, each with PX4's
defaults and with a faster vehicle), not from the autopilot's code; ``benchmarks/px4_navigation.py`` prints its fit
against every one of them.  The vehicle's parameters are PX4's own (:class:`Px4Parameters`); the constants that
turn them into what the vehicle does are fitted (:class:`Px4Fit`).

What the recordings show, and how the model reproduces it:

* **Take-off from the ground is part of the mission**: NAV_TAKEOFF spools up for ~4 s, climbs at
  ``MPC_TKO_SPEED`` (1.5 m/s) to ~10 m, then at up to ``MPC_Z_V_AUTO_UP`` (3 m/s, with random sags to 2 m/s),
  and slows down over the last ~7 m in proportion to the height left; it is done ~0.75 m below the altitude.
  0 to 100 m takes 44.7-50.0 s (the sags: the same mission differs by 5 s).  The model climbs the same phases
  (rate-limited vertical speed at the fitted mean climb rate) and ends in the middle of that range (47.3 s).
  The height still left is not flown along the first leg: the vehicle closes it while it sets off (0.5 m below
  the altitude 0.81 s after the take-off's end on average, 0.06-2.1 s; within 0.2 m ~2.4 s after), as the model
  does (``Px4Fit.level_gain``): the top of the climb (:func:`ebtas_mav.vehicle.track.node_times`) is there.
* **Top speed** of a leg: the last DO_CHANGE_SPEED (param 2) executed before it, else ``MPC_XY_CRUISE``, capped
  by ``MPC_XY_VEL_MAX``, is the speed setpoint; the vehicle holds ``Px4Fit.speed_factor`` (97 %) of it, and
  never more than what the airframe holds at its tilt limit ``MPC_TILTMAX_AIR`` (:func:`tilt_speed`: 9.65 m/s at
  45 deg whatever the mission commands, 16.4 m/s at 60 deg; the recorded peaks are ~0.5 m/s higher).  A
  DO_CHANGE_SPEED after a waypoint takes effect when that waypoint is reached (the vehicle passes it at the old
  speed; 18 -> 8 m/s starts braking there).
* **Speeding up has two parts**: a fast jerk- and acceleration-limited rise over about three quarters of the
  change, then a slow creep over the rest (0 -> 14 m/s: 10.6 m/s after 6 s, 13.6 m/s after 25 s).  The model
  accelerates towards ``V - c (V - z)``, ``V`` the setpoint, ``z`` the speed it has settled at (it follows the
  speed up with a time constant of seconds and drops with it at once): a part ``c`` of the change is left to the
  creep.  A vehicle at its tilt limit gets there fast (its setpoint is above it).  Braking is not lagged.
* **Corners**: PX4 slows down at every waypoint where the track turns, to a minimum speed that falls with the
  turn angle (7 deg 7.2 m/s, 14 deg 5.4, 20 deg 4.2, 30 deg 3.7, 45 deg 2.6, 90 deg 1.8, 135 deg 0.9: the
  medians of the recorded minima), and passes within 1 m of the point (a plain waypoint is not cut).  The model
  brakes (planned at ``Px4Fit.decel_factor`` of ``MPC_ACC_HOR``, gentler than it speeds up) to that speed at the
  point (:func:`corner_speed`),
  flies through it and keeps that speed through the turn for a fitted time (:func:`corner_dwell`) that grows
  with the speed it arrived at: from 15 m/s the vehicle overshoots a 90 deg corner and crawls for ~5 s.  So arcs
  of many short segments are flown slowly (they speed up and slow down at every waypoint), as is a zig-zag, and
  a short leg is never flown faster than its own rest-to-rest curve
  (:func:`~ebtas_mav.vehicle.navigation.leg_peak_speed`).
* **Reached**: a pass-through waypoint once the vehicle is within ``NAV_ACC_RAD`` of it (~0.3 s before it passes
  it); the last waypoint before a landing while the vehicle is still braking for it (gentler than for a
  corner), ``Px4Fit.stop_reach_m`` before the point; a waypoint with a hold time (param 1, seconds) is a stop:
  the vehicle holds that long from its arrival within ``NAV_ACC_RAD`` and is reported reached when the hold is
  over.  The vehicle starts off ``Px4Fit.start_delay_s`` after a take-off or a stop (it turns first).
* **Landing** (NAV_LAND; not in the recordings, they end at the last waypoint): fly there, descend at
  ``MPC_Z_V_AUTO_DN`` and below ``Px4Fit.land_slow_alt_m`` at ``MPC_LAND_SPEED``.  RTL flies home and lands;
  NAV_LOITER_TIME holds param 1 seconds at its waypoint, NAV_DELAY where the vehicle is.  Altitude changes
  between waypoints are interpolated along the leg (the recordings fly level).
* PX4 refuses NAV_SPLINE_WAYPOINT (the whole upload is dropped): the model refuses a mission with one too
  (:class:`Px4MissionError`).
"""
from __future__ import annotations

import bisect
import math
from dataclasses import asdict, dataclass, fields
from typing import Mapping, Sequence

import numpy as np

from .commands import (DO_CHANGE_SPEED, NAV_DELAY, NAV_LAND, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH,
                       NAV_SPLINE_WAYPOINT, NAV_TAKEOFF, NAV_WAYPOINT)
from .items import NavItem
from .kinematics import ARRIVE_M, braking_distance, jerk_dt
from .navigation import Axis, FlownTrack, MissionStepper, leg_peak_speed, record_flight, samples
from .profile import PX4_TILT_SPEED_EXPONENT, PX4_TILT_SPEED_MPS, VehicleProfile


class Px4MissionError(ValueError):
    """A mission PX4 would not accept (the model does not fly it either)."""


@dataclass(frozen=True)
class Px4Parameters:
    """PX4's own parameters that decide how a mission is flown, in PX4's units, with PX4 1.15.4's defaults for the
    SIH quadcopter (``sihsim_quadx``) as recorded.  Field names are the parameter names in lower case."""

    mpc_xy_vel_max: float = 12.0    #: horizontal speed limit [m/s]
    mpc_xy_cruise: float = 5.0      #: mission speed until the first DO_CHANGE_SPEED [m/s]
    mpc_acc_hor: float = 3.0        #: horizontal acceleration in missions [m/s^2]
    mpc_acc_hor_max: float = 5.0    #: horizontal acceleration limit [m/s^2]
    mpc_jerk_auto: float = 4.0      #: jerk in missions [m/s^3]
    mpc_tiltmax_air: float = 45.0   #: tilt limit in flight [deg]
    nav_acc_rad: float = 2.0        #: waypoint acceptance radius [m]
    mpc_xy_traj_p: float = 0.5      #: proportional gain of the trajectory towards the waypoints
    mpc_xy_err_max: float = 2.0     #: largest distance of the trajectory setpoint from the vehicle [m]
    mpc_z_v_auto_up: float = 3.0    #: climb rate in missions [m/s]
    mpc_z_v_auto_dn: float = 1.5    #: descent rate in missions [m/s]
    mpc_yaw_mode: int = 0           #: 0: the nose points at the next waypoint
    mpc_yawrauto_max: float = 45.0  #: yaw rate limit in missions [deg/s]
    mis_takeoff_alt: float = 2.5    #: take-off altitude of a NAV_TAKEOFF without one [m]
    mpc_tko_speed: float = 1.5      #: climb rate of the first part of a take-off [m/s]
    mpc_xy_vel_p_acc: float = 1.8   #: horizontal velocity loop gain
    mpc_land_speed: float = 0.7     #: final descent rate of a landing [m/s]

    @classmethod
    def from_params(cls, params: Mapping[str, float]) -> "Px4Parameters":
        """From PX4 parameter values by name (``{"MPC_XY_VEL_MAX": 20.0, ...}``, e.g. a recording's ``params``);
        names this model does not use are ignored, the missing ones keep their defaults."""
        known = {f.name: f.type for f in fields(cls)}
        kw = {}
        for name, value in params.items():
            key = name.lower()
            if key in known:
                kw[key] = int(value) if key == "mpc_yaw_mode" else float(value)
        return cls(**kw)

    @classmethod
    def from_profile(cls, profile: VehicleProfile) -> "Px4Parameters":
        """From a :class:`~ebtas_mav.vehicle.profile.VehicleProfile` through its PX4 names
        (:meth:`VehicleProfile.parameters`): speed, acceleration, jerk, tilt, acceptance radius, landing speed; its
        vertical speed limits stand for the mission climb and descent rates.  The rest keep PX4's defaults."""
        values = dict(profile.parameters("px4"))
        values["MPC_Z_V_AUTO_UP"] = values.pop("MPC_Z_VEL_MAX_UP")
        values["MPC_Z_V_AUTO_DN"] = values.pop("MPC_Z_VEL_MAX_DN")
        return cls.from_params(values)

    def to_params(self) -> dict[str, float]:
        """The parameters by their PX4 names."""
        return {k.upper(): v for k, v in asdict(self).items()}


#: The recorded defaults and the recorded faster vehicle (``px4-sitl/``, ``profile`` "default" / "capable").
PX4_DEFAULT = Px4Parameters()
PX4_CAPABLE = Px4Parameters(mpc_xy_vel_max=20.0, mpc_tiltmax_air=60.0)


@dataclass(frozen=True)
class Px4Fit:
    """The constants that turn PX4's parameters into what the simulated vehicle does, from the PX4 1.15.4 SITL
    recordings (``benchmarks/px4_navigation.py --fit``); none is a PX4 parameter.  The corner speeds are the
    recorded minimum speeds (measured: ``corner_minima``); the take-off constants are fitted to the recorded mean
    climb; the rest are fitted by least squares to the relative reach-time errors of every recorded waypoint,
    but ``jerk_factor``, the dwell reference speeds and ``land_slow_alt_m`` (set, not fitted).
    """

    accel_factor: float = 0.858         #: effective horizontal acceleration = factor * MPC_ACC_HOR
    decel_factor: float = 0.462         #: braking for corners and holds is planned at factor * MPC_ACC_HOR
    land_decel_factor: float = 0.519    #: ... for the last waypoint before a landing at factor * MPC_ACC_HOR
    jerk_factor: float = 1.0            #: effective horizontal jerk = factor * MPC_JERK_AUTO
    #: the airframe holds drag_speed * tan(MPC_TILTMAX_AIR) ** drag_exponent [m/s] (9.65 m/s at 45 deg, 16.4 at
    #: 60; the vehicle profile's hold speed for PX4 is the same formula)
    drag_speed_mps: float = PX4_TILT_SPEED_MPS
    drag_exponent: float = PX4_TILT_SPEED_EXPONENT
    speed_factor: float = 0.971         #: a commanded speed is held at factor * speed (the tracking deficit)
    creep_fraction: float = 0.288       #: c: the part of a speed-up left to the slow creep
    creep_tau_s: float = 4.99           #: time constant of the settled speed z following the speed up [s]
    corner_knots_deg: tuple[float, ...] = (0.0, 7.2, 13.8, 20.0, 30.0, 45.0, 90.0, 135.0, 180.0)
    #: the speed [m/s] a corner of each knot's turn angle is flown at (interpolated; inf straight on): the
    #: recorded minima of the vehicles arriving at up to 10 m/s
    corner_speed_mps: tuple[float, ...] = (math.inf, 7.15, 5.36, 4.2, 3.71, 2.64, 1.76, 0.93, 0.0)
    #: how long [s] the vehicle stays at a corner's speed after the point (the turn itself), for each knot
    #: (interpolated like the speeds), arriving at ``dwell_slow_mps`` or slower ...
    corner_dwell_s: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.46, 0.89, 1.0, 1.88, 2.0)
    #: ... and arriving at ``dwell_fast_mps`` or faster (linear in between): it overshoots the turn
    corner_dwell_fast_s: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.37, 0.89, 7.11, 2.93, 2.0)
    dwell_slow_mps: float = 10.0
    dwell_fast_mps: float = 15.0
    leg_jerk_factor: float = 2.21       #: jerk of the rest-to-rest curve that caps a short leg = factor * jerk
    stop_reach_m: float = 4.23          #: the last waypoint before a landing is reached this far before it [m]
    start_delay_s: float = 0.66         #: horizontal motion begins this long after a take-off or a stop [s]
    spool_s: float = 4.09               #: take-off: time from the mission start to lift-off [s]
    tko_alt_m: float = 10.46            #: take-off: climbs at MPC_TKO_SPEED up to this height [m]
    climb_factor: float = 0.910         #: take-off: mean climb rate above it = factor * MPC_Z_V_AUTO_UP
    climb_accel_mps2: float = 0.841     #: take-off: vertical acceleration limit [m/s^2]
    climb_gain: float = 0.437           #: take-off: the climb rate near the altitude = gain * height left [1/s]
    takeoff_accept_m: float = 0.81      #: take-off: done this far below the altitude [m]
    #: after the take-off: the height still left to its altitude closes at gain * height left [1/s] (fitted to
    #: the recorded mean time from the take-off's end to 0.5 m below the altitude, 0.81 s)
    level_gain: float = 0.595
    land_slow_alt_m: float = 10.0       #: landing: below this height at MPC_LAND_SPEED [m] (not recorded)


DEFAULT_PX4_FIT = Px4Fit()


def corner_speed(turn_rad: float, fit: Px4Fit = DEFAULT_PX4_FIT) -> float:
    """The speed [m/s] PX4 flies a waypoint at where the track turns by ``turn_rad`` (``inf``: straight on)."""
    deg = math.degrees(turn_rad)
    if deg <= 1e-3:
        return math.inf
    knots, speeds = fit.corner_knots_deg, fit.corner_speed_mps
    if deg < knots[1]:  # between straight on and the first knot: as the first knot, scaled like 1/angle
        return speeds[1] * knots[1] / deg
    return float(np.interp(deg, knots[1:], speeds[1:]))


def corner_dwell(turn_rad: float, arrival_mps: float, fit: Px4Fit = DEFAULT_PX4_FIT) -> float:
    """How long [s] the vehicle stays at a corner's speed after a turn of ``turn_rad`` (the turn itself), when the
    leg before it was flown at ``arrival_mps``."""
    deg = math.degrees(turn_rad)
    slow = float(np.interp(deg, fit.corner_knots_deg, fit.corner_dwell_s))
    fast = float(np.interp(deg, fit.corner_knots_deg, fit.corner_dwell_fast_s))
    f = (arrival_mps - fit.dwell_slow_mps) / (fit.dwell_fast_mps - fit.dwell_slow_mps)
    return slow + min(1.0, max(0.0, f)) * (fast - slow)


def tilt_speed(params: Px4Parameters, fit: Px4Fit = DEFAULT_PX4_FIT) -> float:
    """The speed [m/s] the airframe holds at its tilt limit ``MPC_TILTMAX_AIR``."""
    return fit.drag_speed_mps * math.tan(math.radians(params.mpc_tiltmax_air)) ** fit.drag_exponent


def top_speed(params: Px4Parameters, fit: Px4Fit = DEFAULT_PX4_FIT) -> float:
    """The highest horizontal speed [m/s] the vehicle flies: ``MPC_XY_VEL_MAX`` or its tilt limit's."""
    return min(params.mpc_xy_vel_max, tilt_speed(params, fit))


def turn_angle(d0: Sequence[float], d1: Sequence[float]) -> float:
    """Turn angle [rad] between two leg directions (0 straight on, pi a reversal)."""
    n0, n1 = math.hypot(*d0), math.hypot(*d1)
    if n0 <= 0 or n1 <= 0:
        return 0.0
    c = (d0[0] * d1[0] + d0[1] * d1[1]) / (n0 * n1)
    return math.acos(max(-1.0, min(1.0, c)))


@dataclass
class _Run:
    """Horizontal flight from the vehicle's position through waypoints to a stop."""

    points: list[tuple[float, float]]   #: the start, then each waypoint
    ups: list[float]                    #: altitude at each point
    seqs: list[int]                     #: seq of each waypoint (points[1:])
    s_points: list[float]               #: along-track position of each point
    caps: list[tuple[float, float]]     #: (s, v_max) at the pass-through waypoints and short legs
    zones: list[tuple[float, float, float]]  #: (s0, s1, v_max): the turns after the corners
    speeds: list[float | None]          #: per waypoint: DO_CHANGE_SPEED run on reaching it (None: keep)
    hold: float                         #: hold time at the stop [s]; < 0: a stop that is not a hold
    stop_reach: float                   #: the stop counts as reached this far before it [m]
    before_land: bool                   #: the stop is the last waypoint before a landing

    def __post_init__(self) -> None:
        self.caps_s = [c[0] for c in self.caps]
        self._kernel_arrays: tuple | None = None

    def kernel_arrays(self) -> tuple:
        """The run as :func:`ebtas_mav.vehicle.run_kernel.fly_px4_run` takes it, from ``s_points`` to
        ``before_land``."""
        if self._kernel_arrays is None:
            pts = np.asarray(self.points, float).reshape(-1, 2)
            caps = np.asarray(self.caps, float).reshape(-1, 2)
            self._kernel_arrays = (
                np.asarray(self.s_points, float), np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]),
                np.asarray(self.ups, float), np.array([math.nan if v is None else v for v in self.speeds], float),
                np.ascontiguousarray(caps[:, 0]), np.ascontiguousarray(caps[:, 1]),
                np.asarray(self.zones, float).reshape(-1, 3), float(self.stop_reach), bool(self.before_land))
        return self._kernel_arrays


class Px4Navigator(MissionStepper):
    """Flies a mission item list step by step as PX4 would (the interface of
    :class:`~ebtas_mav.vehicle.navigation.Navigator`).

    ``items``: the mission as PX4 stores it (seq 0 is the first item to fly; no home item).  ``start``: the
    vehicle's ``(east, north, up)`` when the mission starts, on the ground for a mission that takes off.
    ``step(dt)`` returns the seqs reached in that step (nav items, in order); :attr:`done` once the mission is
    over (landed, or after its last item).
    """

    def __init__(self, items: Sequence[NavItem], params: Px4Parameters | VehicleProfile | None = None,
                 start: tuple[float, float, float] = (0.0, 0.0, 0.0), vertical_speed: float = 0.0,
                 fit: Px4Fit = DEFAULT_PX4_FIT, home: tuple[float, float] = (0.0, 0.0)):
        bad = [it.seq for it in items if it.command == NAV_SPLINE_WAYPOINT]
        if bad:
            raise Px4MissionError(f"PX4 does not accept NAV_SPLINE_WAYPOINT (items {bad})")
        self.items = list(items)
        if isinstance(params, VehicleProfile):
            params = Px4Parameters.from_profile(params)
        self.params = params or PX4_DEFAULT
        self.fit = fit
        self.accel = fit.accel_factor * self.params.mpc_acc_hor
        self.decel = fit.decel_factor * self.params.mpc_acc_hor
        self.jerk = fit.jerk_factor * self.params.mpc_jerk_auto
        self.decel_land = fit.land_decel_factor * self.params.mpc_acc_hor
        self.vmax = self.params.mpc_xy_vel_max      # the speed setpoint's limit
        self.tilt_speed = tilt_speed(self.params, fit)  # the vehicle's own
        self.home = home
        self.east, self.north, self.up = map(float, start)
        self.v_east = self.v_north = 0.0
        self.climb = float(vertical_speed)
        self.cruise = min(fit.speed_factor * self.params.mpc_xy_cruise, self.vmax)
        self.settled = 0.0          # z: the speed the vehicle has settled at
        self.index = 0
        self.time = 0.0
        self.done = False
        self.landed = False
        self.phase = "next"
        self._run: _Run | None = None
        self._axis: Axis | None = None
        self._next_wp = 0
        self._wait_until = 0.0
        self._reached_stop = False
        self._depart_at = 0.0       # horizontal motion may begin (after a take-off or a stop)
        self._level_left = 0.0      # after a take-off: the height still left to its altitude [m] (_level)

    # ------------------------------------------------------------------ state
    @property
    def current_seq(self) -> int | None:
        """The nav item being flown (MISSION_CURRENT)."""
        if self._run is not None and self._next_wp < len(self._run.seqs):
            return self._run.seqs[self._next_wp]
        if self.index < len(self.items):
            return self.items[self.index].seq
        return None

    # ------------------------------------------------------------------ stepping (MissionStepper.step)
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
            target = it.up if it.up is not None and it.up > 0 else self.params.mis_takeoff_alt
            self._climb_to = max(target, self.up)
            self._wait_until = self.time + (self.fit.spool_s if self.up < 0.5 else 0.0) - 1e-9
            self.phase = "takeoff"
            return []
        if it.command in (NAV_WAYPOINT, NAV_LOITER_TIME):
            if it.east is None or it.north is None:  # a waypoint without a position: skip it
                self.index += 1
                return [it.seq]
            self._start_run()
            return []
        if it.command == NAV_DELAY:
            self._wait_until = self.time + max(0.0, it.param1) - 1e-9
            self.phase = "delay"
            return []
        if it.command in (NAV_LAND, NAV_RETURN_TO_LAUNCH):
            xy = (it.east, it.north) if it.command == NAV_LAND else self.home
            if xy[0] is not None and xy[1] is not None and math.hypot(xy[0] - self.east, xy[1] - self.north) > 0.5:
                self._start_run(target=(float(xy[0]), float(xy[1])))
            else:
                self.phase = "land"
            return []
        # an item this model does not fly: skip it
        self.index += 1
        return [it.seq]

    def _speed_of(self, it: NavItem) -> float | None:
        """The cruise speed a DO_CHANGE_SPEED sets (None: it sets none)."""
        if it.param2 > 0:
            return min(self.fit.speed_factor * float(it.param2), self.vmax)
        return None

    def _apply_speed(self, it: NavItem) -> None:
        v = self._speed_of(it)
        if v is not None:
            self.cruise = v

    # ------------------------------------------------------------------ take-off, delay, land
    def _step_takeoff(self, dt: float) -> list[int]:
        if self.time < self._wait_until:  # spooling up on the ground
            return []
        fit, p = self.fit, self.params
        left = self._climb_to - self.up
        want = p.mpc_tko_speed if self.up < fit.tko_alt_m else fit.climb_factor * p.mpc_z_v_auto_up
        want = min(want, fit.climb_gain * left)
        step = fit.climb_accel_mps2 * dt
        new = min(max(want, self.climb - step), self.climb + step)
        self.up += 0.5 * (self.climb + new) * dt
        self.climb = new
        if self._climb_to - self.up <= fit.takeoff_accept_m:
            self._level_left = self._climb_to - self.up     # closed while the vehicle sets off (_level)
            self.climb = fit.level_gain * self._level_left
            seq = self._item().seq
            self.index += 1
            self.phase = "next"
            self._depart_at = self.time + fit.start_delay_s
            return [seq]
        return []

    def _level(self, dt: float) -> float:
        """After a take-off: close part of the height still left to its altitude (``_level_left``) in ``dt``, at
        ``Px4Fit.level_gain`` times what is left; returns the height closed [m] and sets the climb rate."""
        left = self._level_left
        if left == 0.0:
            return 0.0
        new = left * math.exp(-self.fit.level_gain * dt)
        if abs(new) < 1e-3:
            new = 0.0
        self._level_left = new
        self.climb = self.fit.level_gain * new
        return left - new

    def _step_delay(self, dt: float) -> list[int]:
        self.v_east = self.v_north = 0.0
        self.up += self._level(dt)
        if self.time >= self._wait_until:
            seq = self._item().seq
            self.index += 1
            self.phase = "next"
            return [seq]
        return []

    def _step_land(self, dt: float) -> list[int]:
        self.v_east = self.v_north = 0.0
        it = self._item()
        self._level_left = 0.0
        rate = self.params.mpc_z_v_auto_dn if self.up > self.fit.land_slow_alt_m else self.params.mpc_land_speed
        self.up = max(0.0, self.up - rate * dt)
        self.climb = -rate
        if self.up <= 0.0:
            self.up, self.climb = 0.0, 0.0
            self.landed = self.done = True
            self.index += 1
            return [it.seq]
        return []

    # ------------------------------------------------------------------ horizontal runs
    def _start_run(self, target: tuple[float, float] | None = None) -> None:
        """Collect the waypoints from ``index`` up to the next stop into a :class:`_Run`."""
        fit = self.fit
        pts = [(self.east, self.north)]
        ups = [self.up + self._level_left]  # after a take-off the track starts at its altitude
        seqs: list[int] = []
        speeds: list[float | None] = []
        hold = -1.0
        if target is not None:  # a landing or RTL elsewhere: fly there first
            pts.append(target)
            ups.append(self.up)
            seqs.append(self._item().seq)
            speeds.append(None)
            k = self.index + 1
        else:
            k = self.index
            while k < len(self.items):
                it = self.items[k]
                if it.command not in (NAV_WAYPOINT, NAV_LOITER_TIME) or it.east is None or it.north is None:
                    break
                pts.append((float(it.east), float(it.north)))
                ups.append(float(it.up) if it.up is not None else ups[-1])
                seqs.append(it.seq)
                k += 1
                # the DO items after it run when it is reached
                new_speed = None
                while k < len(self.items) and self.items[k].command == DO_CHANGE_SPEED:
                    new_speed = self._speed_of(self.items[k]) or new_speed
                    k += 1
                speeds.append(new_speed)
                if it.command == NAV_LOITER_TIME or it.param1 > 0:
                    hold = max(0.0, float(it.param1))
                    break
        last = self.items[k] if k < len(self.items) else None
        before_land = hold < 0 and target is None and last is not None and last.command == NAV_LAND
        if hold >= 0:  # a hold counts from the arrival within the acceptance radius
            stop_reach = self.params.nav_acc_rad
        elif before_land:
            stop_reach = fit.stop_reach_m
        else:
            stop_reach = ARRIVE_M
        # the along-track positions and the corner caps
        s_points = [0.0]
        for (x0, y0), (x1, y1) in zip(pts[:-1], pts[1:]):
            s_points.append(s_points[-1] + math.hypot(x1 - x0, y1 - y0))
        # the cruise speed of each leg (a DO_CHANGE_SPEED after a waypoint changes it for the next leg)
        cruise = [min(self.cruise, self.tilt_speed)]
        for v in speeds[:-1]:
            cruise.append(cruise[-1] if v is None else min(v, self.tilt_speed))
        caps, zones = [], []
        for j in range(1, len(pts) - 1):
            d0 = (pts[j][0] - pts[j - 1][0], pts[j][1] - pts[j - 1][1])
            d1 = (pts[j + 1][0] - pts[j][0], pts[j + 1][1] - pts[j][1])
            turn = turn_angle(d0, d1)
            v = corner_speed(turn, fit)
            # a short leg is never flown faster than its own rest-to-rest curve
            for length in (s_points[j] - s_points[j - 1], s_points[j + 1] - s_points[j]):
                v = min(v, leg_peak_speed(length, self.accel, fit.leg_jerk_factor * self.jerk))
            if v < math.inf:
                caps.append((s_points[j], v))
                # the turn itself: the vehicle stays at the corner's speed a while after the point
                arrival = min(cruise[j - 1], leg_peak_speed(s_points[j] - s_points[j - 1], self.accel,
                                                              fit.leg_jerk_factor * self.jerk))
                dwell = corner_dwell(turn, arrival, fit) * v
                if dwell > 0:
                    zones.append((s_points[j], min(s_points[j] + dwell, s_points[j + 1]), v))
        self._run = _Run(pts, ups, seqs, s_points, caps, zones, speeds, hold, stop_reach, before_land)
        self._axis = Axis(0.0, self.speed, 0.0)
        self._next_wp = 0
        self._reached_stop = False
        self.phase = "run"

    def _step_run(self, dt: float) -> list[int]:
        run, ax = self._run, self._axis
        reached: list[int] = []
        if self.time < self._depart_at:  # turning towards the waypoint
            self.v_east = self.v_north = 0.0
            self.up += self._level(dt)
            return reached
        self._level(dt)
        stop_s = run.s_points[-1]
        # the cruise target: the part c of a speed-up above the settled speed is left to the creep
        c = self.fit.creep_fraction
        target = self.cruise - c * (self.cruise - self.settled) if self.cruise > self.settled else self.cruise
        target = min(target, self.tilt_speed)
        for s0, s1, v in run.zones:  # in a turn
            if s0 - 1e-9 <= ax.s <= s1:
                target = min(target, v)
        # on the last leg before a landing the braking is gentler
        decel = self.decel_land if run.before_land and self._next_wp == len(run.seqs) - 1 else self.decel
        reach = ax.s + (ax.v + abs(ax.a) * dt) * dt + braking_distance(
            ax.v + abs(ax.a) * dt + jerk_dt(self.jerk, dt), max(ax.a, 0.0), 0.0, decel, self.jerk) + 1.0
        caps = run.caps[bisect.bisect_left(run.caps_s, ax.s - 1e-9):bisect.bisect_right(run.caps_s, reach)]
        ax.step(dt, target, caps, self.accel, self.jerk, stop_s, plan_decel=decel)
        if ax.v < self.settled:
            self.settled = ax.v
        else:
            self.settled += (ax.v - self.settled) * min(1.0, dt / self.fit.creep_tau_s)
        # passed waypoints: pass-through ones at NAV_ACC_RAD, the stop at its own distance
        n = len(run.seqs)
        while self._next_wp < n - 1 and ax.s >= run.s_points[self._next_wp + 1] - self.params.nav_acc_rad:
            j = self._next_wp
            reached.append(run.seqs[j])
            self._pass(j)
        j = self._next_wp
        if j == n - 1:
            if not self._reached_stop and ax.s >= stop_s - run.stop_reach:
                self._reached_stop = True
                self._wait_until = self.time + max(run.hold, 0.0) - 1e-9
                if run.hold < 0 and self._item_by_seq(run.seqs[j]).command not in (NAV_LAND, NAV_RETURN_TO_LAUNCH):
                    reached.append(run.seqs[j])
            if ax.s >= stop_s and ax.v <= 0.0 and self._reached_stop and self.time >= self._wait_until:
                if run.hold >= 0:  # a waypoint with a hold is reported reached when the hold is over
                    reached.append(run.seqs[j])
                self._set_position(ax.s, 0.0)
                self._finish_run(j)
                return reached
        self._set_position(ax.s, ax.v)
        return reached

    def _pass(self, j: int) -> None:
        """Waypoint ``j`` of the run is reached: the DO items after it run now (speed change)."""
        self._next_wp = j + 1
        if self._run.speeds[j] is not None:
            self.cruise = self._run.speeds[j]

    def _finish_run(self, j: int) -> None:
        run = self._run
        seq = run.seqs[j]
        it = self._item_by_seq(seq)
        if run.speeds[j] is not None:
            self.cruise = run.speeds[j]
        self.index = self._index_of(seq)
        self._run = None
        self._axis = None
        self.settled = 0.0
        self.v_east = self.v_north = 0.0
        self._depart_at = self.time + self.fit.start_delay_s
        if it.command in (NAV_LAND, NAV_RETURN_TO_LAUNCH):  # flew over to land: now descend
            self.phase = "land"
            return
        # past the stop and the DO items after it
        self.index += 1
        while self.index < len(self.items) and self.items[self.index].command == DO_CHANGE_SPEED:
            self.index += 1
        self.phase = "next"

    def _set_position(self, s: float, v: float) -> None:
        run = self._run
        sp = run.s_points
        k = min(max(bisect.bisect_right(sp, s) - 1, 0), len(sp) - 2)
        span = sp[k + 1] - sp[k]
        f = 0.0 if span <= 0 else min(1.0, max(0.0, (s - sp[k]) / span))
        (x0, y0), (x1, y1) = run.points[k], run.points[k + 1]
        self.east, self.north = x0 + f * (x1 - x0), y0 + f * (y1 - y0)
        self.up = run.ups[k] + f * (run.ups[k + 1] - run.ups[k]) - self._level_left
        self.climb = self.fit.level_gain * self._level_left
        if span > 0:
            self.v_east, self.v_north = v * (x1 - x0) / span, v * (y1 - y0) / span
        else:
            self.v_east = self.v_north = 0.0



def fly_mission(items: Sequence[NavItem], profile: Px4Parameters | VehicleProfile | None = None,
                start: tuple[float, float, float] = (0.0, 0.0, 0.0), vertical_speed: float = 0.0,
                fit: Px4Fit = DEFAULT_PX4_FIT, dt: float = 0.05, sample_s: float = 0.1,
                max_time_s: float = 36_000.0, home: tuple[float, float] = (0.0, 0.0)) -> FlownTrack:
    """Fly ``items`` (PX4's numbering: seq 0 is the first item, no home item) from ``start`` to the end with the
    model and return the track (see the module docstring).  ``profile``: the vehicle's PX4 parameters (a
    :class:`~ebtas_mav.vehicle.profile.VehicleProfile` is read through :meth:`Px4Parameters.from_profile`;
    ``None``: PX4's defaults)."""
    return record_flight(Px4Navigator(items, profile, start, vertical_speed, fit, home=home), dt, sample_s,
                         max_time_s, lambda nav, every, n, emit, reached: _fly_run(nav, dt, every, n, emit, reached,
                                                                                  max_time_s))


def _fly_run(nav: Px4Navigator, dt: float, every: int, n: int, emit, reached: dict[int, float],
             max_time_s: float) -> int | None:
    """``record_flight``'s fast path: the current run flown by the compiled kernel
    (:func:`ebtas_mav.vehicle.run_kernel.fly_px4_run`: :meth:`Px4Navigator._step_run`'s arithmetic in the same
    order, so the track is the per-tick one to the last bit) up to the stop, which :meth:`Px4Navigator.step`
    flies.  Returns the new step count, or None where it flies no step (not in a run, turning before it, at the
    stop)."""
    run = nav._run
    if nav.phase != "run" or run is None or nav._reached_stop or nav.time < nav._depart_at:
        return None
    from .run_kernel import ROW_BUFFER, ROW_FIELDS, fly_px4_run

    ax, fit = nav._axis, nav.fit
    state = np.array([ax.s, ax.v, ax.a, nav.time, nav._next_wp, nav.cruise, nav.settled, n, nav._level_left], float)
    buffer = np.empty((ROW_BUFFER, ROW_FIELDS))
    passed = np.empty((len(run.seqs), 2))
    n_rows, n_passed = fly_px4_run(state, *run.kernel_arrays(), nav.params.nav_acc_rad, nav.accel, nav.decel, nav.decel_land,
                                   nav.jerk, fit.creep_fraction, fit.creep_tau_s, nav.tilt_speed, fit.level_gain,
                                   dt, every, max_time_s, buffer, passed)
    steps = int(state[7])
    if steps == n:
        return None
    for j, time in passed[:n_passed].tolist():
        reached.setdefault(run.seqs[int(j)], time)
    if n_rows:
        emit(samples(buffer[:n_rows]))
    s, v, a, time, next_wp, cruise, settled, _, level_left = state.tolist()
    ax.s, ax.v, ax.a, nav.time, nav._next_wp, nav.cruise, nav.settled = s, v, a, time, int(next_wp), cruise, settled
    nav._level_left = level_left
    nav._set_position(s, v)
    return steps
