"""One-dimensional jerk-limited kinematics, shared by both autopilots' navigation models
(:mod:`.navigation`, :mod:`.px4`) and compiled as they are by :mod:`.run_kernel`."""
from __future__ import annotations

import math

#: Along-track distance [m] below which a stop target counts as arrived.
ARRIVE_M = 1e-3
#: Room [m] far above the rounding of a braking distance: a check passed with it still passes at a smaller
#: acceleration, whatever the rounding (``run_kernel``'s bisection).
ROOM_M = 1e-9


def braking_distance(v: float, a: float, v_target: float, accel: float, jerk: float) -> float:
    """Shortest distance [m] in which a vehicle at speed ``v`` and acceleration ``a`` can slow to ``v_target``
    with ``|da/dt| <= jerk`` and ``|a| <= accel`` (0 if it is already slower).

    With ``a > 0`` the acceleration is first taken back to zero.  From ``a <= 0`` the fastest way down is: jerk
    ``-J`` to a peak deceleration ``a_p`` (``<= A``, held as long as needed), then ``+J`` back to zero, with
    ``a_p`` such that the speed ends at ``v_target``; if even an immediate ramp back to zero ends below the target
    (it is braking harder than needed), the distance is where that ramp crosses ``v_target``.
    """
    if v <= v_target:
        return 0.0
    d0 = 0.0
    if a > 0.0:
        t0 = a / jerk
        d0 = v * t0 + 0.5 * a * t0 * t0 - jerk * (t0 * t0 * t0) / 6.0
        v = v + 0.5 * a * a / jerk
        a = 0.0
    b = -a  # current deceleration, >= 0
    drop = v - v_target
    if b * b / (2.0 * jerk) >= drop:  # ramping back to zero at once already gets there
        disc = b * b - 2.0 * jerk * drop
        tau = (b - math.sqrt(0.0 if 0.0 > disc else disc)) / jerk  # max(disc, 0.0), without the call
        return d0 + v * tau - 0.5 * b * tau * tau + jerk * (tau * tau * tau) / 6.0
    a_p = math.sqrt(0.5 * (2.0 * jerk * drop + b * b))
    t2 = 0.0
    if a_p > accel:
        a_p = b if b > accel else accel                                   # max(accel, b)
        t2 = (drop - (2.0 * a_p * a_p - b * b) / (2.0 * jerk)) / a_p
        t2 = t2 if t2 > 0.0 else 0.0                                      # max(0.0, t2)
    t1 = (a_p - b) / jerk
    d1 = v * t1 - 0.5 * b * t1 * t1 - jerk * (t1 * t1 * t1) / 6.0
    v1 = v - (a_p * a_p - b * b) / (2.0 * jerk)
    d2 = v1 * t2 - 0.5 * a_p * t2 * t2
    v2 = v1 - a_p * t2
    t3 = a_p / jerk
    d3 = v2 * t3 - 0.5 * a_p * t3 * t3 + jerk * (t3 * t3 * t3) / 6.0
    return d0 + d1 + d2 + d3


def jerk_dt(jerk: float, dt: float) -> float:
    """The most a speed can grow in one step from the acceleration's own growth (``J dt^2 / 2``)."""
    return 0.5 * jerk * dt * dt
