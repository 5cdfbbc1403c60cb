"""The navigation model's horizontal run, compiled: :func:`fly_run` flies :class:`~.navigation.Navigator`'s
current run as :meth:`Navigator.step <ebtas_mav.vehicle.navigation.MissionStepper.step>` would, step for step
and to the last bit (the same arithmetic in the same order), some 50 times faster.

:func:`ebtas_mav.vehicle.navigation.fly_mission` (the flyable figures, the flight prediction) flies every run
through here; the mock vehicle, which steps one tick at a time, keeps :meth:`Navigator.step`.  The kernel is
written once, in the model's own terms: :func:`~.navigation.braking_distance` and
:func:`~.navigation.jerk_dt` are the navigation module's own functions, compiled by numba; the caps, the stop
and the bisection for a feasible acceleration are those of :meth:`Axis.step <.navigation.Axis.step>` /
:meth:`Navigator._step_run <.navigation.Navigator._step_run>`, with the caps as arrays instead of tuples, and
the bisection looking only at the caps that could fail it (``_suspects``: the braking distance grows with the
speed and the acceleration, so a cap that passes with room to spare passes at any smaller acceleration).

Compiled code is cached beside the module (numba ``cache=True``): the first flight on a fresh install compiles
it (a few seconds, once per machine); ``NUMBA_DISABLE_JIT=1`` runs the same code as plain Python.

``max(x, y)`` is written ``y if y > x else x`` and ``min(x, y)`` ``y if y < x else x``: the same values as the
builtins in :meth:`Axis.step`, which keep the first of equals.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .navigation import ARRIVE_M, OVERRUN_MARGIN_M, _ROOM_M, braking_distance, jerk_dt

_brake = njit(cache=True)(braking_distance)
_jerk_dt = njit(cache=True)(jerk_dt)

#: Sample rows a call fills before it hands back (and is called again).
ROW_BUFFER = 4096
#: What a row holds: time, east, north, up, v_east, v_north.
ROW_FIELDS = 6


@njit(cache=True)
def _bisect_left(a, x, lo, hi):
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True)
def _bisect_right(a, x, lo, hi):
    while lo < hi:
        mid = (lo + hi) // 2
        if x < a[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(cache=True)
def _caps_pass(v1, s1, a_next, reach, caps_s, caps_v, ids, m, accel, jerk):
    """Every cap ``ids[:m]`` (in order of position) within ``reach`` of ``s1`` can still be met."""
    for k in range(m):
        i = ids[k]
        gap = caps_s[i] - s1
        if gap > reach:
            break
        if v1 > caps_v[i] and _brake(v1, a_next, caps_v[i], accel, jerk) > (0.0 if 0.0 > gap else gap) + 1e-6:
            return False
    return True


@njit(cache=True)
def _check(v, a, s, x, dt, stop_tol, caps_s, caps_v, ids, m, accel, jerk):
    """Whether the step's acceleration ``x`` from ``(s, v, a)`` keeps the stop (``stop_tol``, its tolerance
    included) and every cap ``ids[:m]`` reachable; with the step's end speed, position and full-stop braking
    distance (zeros where the step would stop)."""
    v1 = v + 0.5 * (a + x) * dt
    if v1 < 0.0:
        return True, 0.0, 0.0, 0.0
    s1 = s + 0.5 * (v + v1) * dt
    r1 = _brake(v1, x, 0.0, accel, jerk)
    ok = s1 + r1 <= stop_tol and (m == 0 or _caps_pass(v1, s1, x, r1, caps_s, caps_v, ids, m, accel, jerk))
    return ok, v1, s1, r1


@njit(cache=True)
def position(s, v, geom_s, geom_x, geom_y, s_points, ups):
    """``Navigator._set_position``: east, north, up and the velocity at along-track position ``s``."""
    n_g = geom_s.shape[0]
    j = _bisect_right(geom_s, s, 0, n_g) - 1
    j = 0 if j < 0 else j
    j = n_g - 2 if j > n_g - 2 else j
    length = geom_s[j + 1] - geom_s[j]
    if length <= 0:
        f = 0.0
    else:
        f = (s - geom_s[j]) / length
        f = 0.0 if 0.0 > f else f
        f = 1.0 if 1.0 < f else f
    x0, y0, x1, y1 = geom_x[j], geom_y[j], geom_x[j + 1], geom_y[j + 1]
    east, north = x0 + f * (x1 - x0), y0 + f * (y1 - y0)
    n_p = s_points.shape[0]
    k = _bisect_right(s_points, s, 0, n_p) - 1
    k = 0 if k < 0 else k
    k = n_p - 2 if k > n_p - 2 else k
    span = s_points[k + 1] - s_points[k]
    if span <= 0:
        g = 0.0
    else:
        g = (s - s_points[k]) / span
        g = 0.0 if 0.0 > g else g
        g = 1.0 if 1.0 < g else g
    up = ups[k] + g * (ups[k + 1] - ups[k])
    if length > 0:
        return east, north, up, v * (x1 - x0) / length, v * (y1 - y0) / length
    return east, north, up, 0.0, 0.0


@njit(cache=True)
def fly_run(state, s_points, holds, leg_caps, spline_legs, speeds, stop_index, caps_s, caps_v,
            geom_s, geom_x, geom_y, ups, limits, tau, lookahead, dt, every, max_time_s, rows, passed):
    """Fly the run from ``state`` = ``[s, v, a, time, next_wp, leg, cruise, n]`` (updated in place) until it
    hands back: at the run's stop (returns 1: settled there), where an overrun of a spline run's stop begins
    (only :meth:`Navigator._step_run` flies it), at ``max_time_s``, or with ``rows`` full (0).

    ``speeds``: per waypoint, the DO_CHANGE_SPEED run on passing the one before (NaN: none); ``limits``: per
    leg kind (straight, spline) the acceleration, braking and jerk limits.  Fills ``rows[:r]`` with a sample every
    ``every`` steps (time, east, north, up, v_east, v_north) and ``passed[:p]`` with (waypoint index, time) of
    each pass-through waypoint passed; returns ``(status, r, p)``."""
    s, v, a, time = state[0], state[1], state[2], state[3]
    next_wp, leg, cruise, n = int(state[4]), int(state[5]), state[6], int(state[7])
    n_seq = holds.shape[0]
    last_leg = leg_caps.shape[0] - 1
    n_caps = caps_s.shape[0]
    stop_s = s_points[stop_index + 1]
    stop_tol = stop_s + 1e-6
    half_dt, quarter_dt2 = -0.5 * dt, 0.25 * dt * dt
    ids = np.empty(n_caps + 1, np.int64)
    suspects = np.empty(n_caps + 1, np.int64)
    n_rows, n_passed, status = 0, 0, 0

    def leg_state(next_wp, leg, cruise):
        lg = leg if leg < last_leg else last_leg
        cap = leg_caps[lg]
        spline = spline_legs[lg]
        kind = 1 if spline else 0
        accel, decel, jerk = limits[kind, 0], limits[kind, 1], limits[kind, 2]
        if not spline:   # spline_horizon: a straight leg sees the whole run and its stop
            stop_seen, horizon = True, math.inf
        else:
            top = next_wp + 2
            horizon = s_points[top if top < s_points.shape[0] - 1 else s_points.shape[0] - 1]
            stop_seen = next_wp >= stop_index or not spline_legs[stop_index]
        return ((cap if cap < cruise else cruise), accel, decel, jerk, _jerk_dt(jerk, dt), jerk * dt, stop_seen,
                (stop_tol if stop_seen else math.inf), horizon, (lookahead if spline else math.inf))

    v_cruise, accel, decel, jerk, grow, jdt, stop_seen, stop_lim, horizon, look = leg_state(next_wp, leg, cruise)
    next_s = s_points[next_wp + 1] - ARRIVE_M if next_wp < n_seq else math.inf
    while next_wp < n_seq and time < max_time_s and n_rows < rows.shape[0]:
        if stop_seen and spline_legs[leg if leg < last_leg else last_leg] and _brake(
                v, a, 0.0, decel, jerk) > stop_s - s + OVERRUN_MARGIN_M:
            break   # too fast to stop at the spline run's stop: Navigator._step_run flies the overrun
        time += dt
        # Navigator._step_run: the caps within reach of this step and a full stop
        av = abs(a)
        reach = s + (v + av * dt) * dt + _brake(v + av * dt + grow, (0.0 if 0.0 > a else a), 0.0, decel, jerk) + 1.0
        seen = horizon if horizon < reach else reach
        ahead = s + look
        i0 = _bisect_left(caps_s, s - 1e-9, 0, n_caps)
        i1 = _bisect_right(caps_s, (ahead if ahead < seen else seen), 0, n_caps)
        m = 0
        for i in range(i0, i1):
            ids[m] = i
            m += 1
        # Axis.step
        lo = a - jdt
        if lo < -decel:
            lo = -decel
        hi = a + jdt
        if hi > accel:
            hi = accel
        sign = 1.0 if v_cruise >= v else -1.0
        gap = sign * (v_cruise - v) - 0.5 * sign * a * dt
        disc = quarter_dt2 + 2.0 * gap / jerk
        want = sign * jerk * (half_dt + math.sqrt(disc)) if disc > 0 else -sign * jerk * dt
        if tau > 0.0 and sign * want > 0:
            lag = abs(v_cruise - v) / tau
            want = sign * (lag if lag < sign * want else sign * want)
        a_next = lo if lo > want else want
        if hi < a_next:
            a_next = hi
        ok, v1, s1, r1 = _check(v, a, s, a_next, dt, stop_lim, caps_s, caps_v, ids, m, decel, jerk)
        if not ok:
            stop_room = s1 + r1 <= stop_lim - _ROOM_M
            n_sus = 0      # the caps whose check does not pass with room to spare
            for k in range(m):
                i = ids[k]
                gap_c = caps_s[i] - s1
                if gap_c > r1 + _ROOM_M:
                    break
                if v1 > caps_v[i] and _brake(v1, a_next, caps_v[i], decel, jerk) > (
                        (0.0 if 0.0 > gap_c else gap_c) + 1e-6 - _ROOM_M):
                    suspects[n_sus] = i
                    n_sus += 1
            good, bad = lo, a_next
            x = lo
            for k in range(11):             # lo, then ten halvings of [good, bad]
                if k:
                    x = 0.5 * (good + bad)
                ok = (stop_room and n_sus == 0) or _check(v, a, s, x, dt, stop_lim, caps_s, caps_v, suspects,
                                                          n_sus, decel, jerk)[0]
                if not k:
                    if not ok:
                        break
                elif ok:
                    good = x
                else:
                    bad = x
            a_next = good
        v_next = v + 0.5 * (a + a_next) * dt
        if v_next < 0.0:
            v_next, a_next = 0.0, 0.0
        s += 0.5 * (v + v_next) * dt
        v, a = v_next, a_next
        if stop_seen and (s >= stop_s - ARRIVE_M or (v < 0.05 and stop_s - s < 0.05)):
            s, v, a = stop_s, 0.0, 0.0
        n += 1
        settled = False
        if s >= next_s:  # passed waypoints
            while next_wp < n_seq and s >= s_points[next_wp + 1] - ARRIVE_M:
                j = next_wp
                if holds[j] >= 0:  # the stop
                    settled = v <= 0.0
                    break
                passed[n_passed, 0] = j
                passed[n_passed, 1] = time
                n_passed += 1
                next_wp = j + 1              # Navigator._advance_leg
                leg = j + 1
                if j + 1 < speeds.shape[0] and not math.isnan(speeds[j + 1]):
                    cruise = speeds[j + 1]
                (v_cruise, accel, decel, jerk, grow, jdt, stop_seen, stop_lim, horizon,
                 look) = leg_state(next_wp, leg, cruise)
            next_s = s_points[next_wp + 1] - ARRIVE_M if next_wp < n_seq else math.inf
        if n % every == 0:
            east, north, up, ve, vn = position(s, 0.0 if settled else v, geom_s, geom_x, geom_y, s_points, ups)
            rows[n_rows, 0] = time
            rows[n_rows, 1] = east
            rows[n_rows, 2] = north
            rows[n_rows, 3] = up
            rows[n_rows, 4] = ve
            rows[n_rows, 5] = vn
            n_rows += 1
        if settled:
            status = 1
            break
    state[0], state[1], state[2], state[3] = s, v, a, time
    state[4], state[5], state[6], state[7] = next_wp, leg, cruise, n
    return status, n_rows, n_passed
