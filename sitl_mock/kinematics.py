"""Point-mass flight of the mock vehicle: speed, acceleration and climb limits, fixed simulation step.

Coordinates are local east/north/up in metres: east/north relative to the scenario origin (or home without a
scenario), up relative to the home ground.  Horizontal and vertical motion are separate one-dimensional
profiles, each "accelerate at most ``a``, never faster than the limit, brake so that the speed at the target is
the requested exit speed" (``v <= sqrt(v_exit^2 + 2 a d)``).  Turns are instantaneous: the speed magnitude is
continuous, its direction always points at the current target (a point mass has no turn-rate limit).

The simulation advances in fixed steps of simulated time (:attr:`Limits.dt_s`), so a flight does not depend on the
wall clock or on the speed-up factor.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

#: Below this distance [m] a target counts as reached exactly (ends the geometric creep of the braking curve).
SNAP_DISTANCE_M = 1e-3


@dataclass(frozen=True)
class Limits:
    """Kinematic limits (ArduCopter-like defaults: WPNAV_ACCEL 2.5 m/s^2, PILOT_SPEED_UP 2.5, _DN 1.5)."""

    max_speed_mps: float = 20.0          #: hard cap of any commanded horizontal speed [m/s]
    accel_mps2: float = 2.5              #: horizontal acceleration and braking limit [m/s^2]
    climb_mps: float = 2.5               #: largest climb rate [m/s]
    descent_mps: float = 1.5             #: largest descent rate [m/s]
    vertical_accel_mps2: float = 2.5     #: vertical acceleration limit [m/s^2]
    dt_s: float = 0.05                   #: fixed simulation step [s of simulated time]

    def __post_init__(self) -> None:
        for name in ("max_speed_mps", "accel_mps2", "climb_mps", "descent_mps", "vertical_accel_mps2", "dt_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"kinematic limit {name}: must be > 0, got {getattr(self, name)!r}")


def _profile_step(speed: float, distance: float, v_limit: float, v_exit: float, accel: float,
                  dt: float) -> tuple[float, float, bool]:
    """One step of a 1-D approach: returns ``(new_speed, distance_moved, arrived)``.

    The speed rises by at most ``a dt`` towards ``v_limit`` (and falls by at most ``a dt`` when the limit was
    lowered, e.g. by a DO_CHANGE_SPEED).  Braking: the end-of-step speed ``v'`` is
    the largest that still satisfies the braking curve at the end-of-step position, ``v'^2 = v_exit^2 + 2 a
    (d - (v + v') dt / 2)`` — solved for ``v'`` — so the discrete profile brakes at ``a`` like the continuous
    one.  The distance moved is the trapezoid ``(v + v') / 2 * dt``; reaching the target ends the step there.
    """
    if distance <= SNAP_DISTANCE_M:
        return min(speed, v_exit), distance, True
    c = v_exit * v_exit + 2.0 * accel * distance - accel * dt * speed
    brake = 0.5 * (-accel * dt + math.sqrt(accel * accel * dt * dt + 4.0 * c)) if c > 0 else 0.0
    cruise = max(min(v_limit, speed + accel * dt), speed - accel * dt)  # a lowered limit is reached at ``a``
    new_speed = max(0.0, min(cruise, brake))
    moved = 0.5 * (speed + new_speed) * dt
    if moved >= distance - SNAP_DISTANCE_M:
        return min(new_speed, v_exit), distance, True
    return new_speed, moved, False


class PointMass:
    """The vehicle's state: position ``(e, n, u)`` [m], horizontal speed and heading, vertical speed."""

    def __init__(self, limits: Limits, east: float = 0.0, north: float = 0.0, up: float = 0.0):
        self.limits = limits
        self.east = float(east)
        self.north = float(north)
        self.up = float(up)
        self.h_speed = 0.0        #: horizontal speed magnitude [m/s]
        self.heading = 0.0        #: direction of horizontal motion [rad, clockwise from north]
        self.v_up = 0.0           #: vertical speed, positive up [m/s]

    # --------------------------------------------------------------- derived
    @property
    def v_east(self) -> float:
        return self.h_speed * math.sin(self.heading)

    @property
    def v_north(self) -> float:
        return self.h_speed * math.cos(self.heading)

    def horizontal_distance_to(self, east: float, north: float) -> float:
        return math.hypot(east - self.east, north - self.north)

    # --------------------------------------------------------------- motion
    def step_horizontal(self, east: float, north: float, speed: float, exit_speed: float) -> tuple[bool, float]:
        """Fly one step towards ``(east, north)`` at up to ``speed``, arriving at ``exit_speed``.

        Returns ``(arrived, mean horizontal speed over the step)``.  ``speed`` is capped by the limits.
        """
        lim = self.limits
        dist = self.horizontal_distance_to(east, north)
        v_limit = min(max(speed, 0.0), lim.max_speed_mps)
        exit_speed = min(max(exit_speed, 0.0), v_limit)
        v0 = self.h_speed
        if dist > SNAP_DISTANCE_M:
            self.heading = math.atan2(east - self.east, north - self.north)
        new_speed, moved, arrived = _profile_step(v0, dist, v_limit, exit_speed, lim.accel_mps2, lim.dt_s)
        if arrived:
            self.east, self.north = float(east), float(north)
        else:
            self.east += moved * math.sin(self.heading)
            self.north += moved * math.cos(self.heading)
        self.h_speed = new_speed
        return arrived, moved / lim.dt_s

    def brake_horizontal(self) -> float:
        """Decelerate horizontally at the limit (hold position); returns the mean speed over the step."""
        lim = self.limits
        v0 = self.h_speed
        v1 = max(0.0, v0 - lim.accel_mps2 * lim.dt_s)
        moved = 0.5 * (v0 + v1) * lim.dt_s
        self.east += moved * math.sin(self.heading)
        self.north += moved * math.cos(self.heading)
        self.h_speed = v1
        return moved / lim.dt_s

    def step_vertical(self, target_up: float) -> tuple[bool, float]:
        """Climb or descend one step towards ``target_up``, stopping there; returns ``(arrived, mean v_up)``."""
        lim = self.limits
        dz = target_up - self.up
        direction = 1.0 if dz >= 0 else -1.0
        v_limit = lim.climb_mps if direction > 0 else lim.descent_mps
        speed = self.v_up * direction
        if speed < 0:  # moving the wrong way: stop first (at the vertical acceleration limit)
            v1 = min(0.0, self.v_up + lim.vertical_accel_mps2 * lim.dt_s) if direction > 0 else \
                max(0.0, self.v_up - lim.vertical_accel_mps2 * lim.dt_s)
            mean = 0.5 * (self.v_up + v1)
            self.up += mean * lim.dt_s
            self.v_up = v1
            return False, mean
        new_speed, moved, arrived = _profile_step(speed, abs(dz), v_limit, 0.0, lim.vertical_accel_mps2, lim.dt_s)
        if arrived:
            self.up = float(target_up)
        else:
            self.up += direction * moved
        self.v_up = direction * new_speed
        return arrived, direction * moved / lim.dt_s

    def land_on_ground(self) -> None:
        self.up = 0.0
        self.v_up = 0.0
        self.h_speed = 0.0
