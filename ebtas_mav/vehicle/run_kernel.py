"""The navigation models' horizontal runs, compiled: :func:`fly_run` flies :class:`~.navigation.Navigator`'s
current run and :func:`fly_px4_run` :class:`~.px4.Px4Navigator`'s as their ``step`` would, step for step and to
the last bit (the same arithmetic in the same order), 10-50 times faster.

Both models' ``fly_mission`` (the flyable figures, the flight prediction) fly every run through here; the mock
vehicle, which steps one tick at a time, keeps the navigators' ``step``.  The kernels are written in the models'
own terms: :func:`~.navigation.braking_distance` and :func:`~.navigation.jerk_dt` are the navigation module's
own functions, compiled by numba; :func:`_axis_step` is :meth:`Axis.step <.navigation.Axis.step>` (both models'
along-track mover), with the caps as arrays instead of tuples and the bisection for a feasible acceleration
looking only at the caps that could fail it (the braking distance grows with the speed and the acceleration,
so a cap that passes with room to spare passes at any smaller acceleration); what is left in each kernel is its
navigator's ``_step_run``.  ``tests/ebtas_mav/test_navigation.py`` and ``test_px4_navigation.py`` hold every
flight to the per-tick one, bit for bit.

Compiled code is cached beside the module (numba ``cache=True``): the first flight on a fresh install compiles
it (a few seconds, once per machine); ``NUMBA_DISABLE_JIT=1`` runs the same code as plain Python.

``max(x, y)`` is written ``y if y > x else x`` and ``min(x, y)`` ``y if y < x else x``: the same values as the
builtins in :meth:`Axis.step`, which keep the first of equals.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .kinematics import ARRIVE_M, ROOM_M, braking_distance, jerk_dt

_brake = njit(cache=True)(braking_distance)
_jerk_dt = njit(cache=True)(jerk_dt)

#: Sample rows a call fills before it hands back (and is called again).
ROW_BUFFER = 4096
#: What a row holds: time, east, north, up, v_east, v_north, climb.
ROW_FIELDS = 7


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
def _locate(knots, s):
    """The piece ``j`` of the increasing ``knots`` that holds ``s`` (the first or last beyond them) and the
    fraction of it at ``s``, clipped to [0, 1] (0 on a piece of no length)."""
    n = knots.shape[0]
    j = _bisect_right(knots, s, 0, n) - 1
    j = 0 if j < 0 else j
    j = n - 2 if j > n - 2 else j
    span = knots[j + 1] - knots[j]
    if span <= 0:
        return j, 0.0, span
    f = (s - knots[j]) / span
    f = 0.0 if 0.0 > f else f
    return j, (1.0 if 1.0 < f else f), span


@njit(cache=True)
def position(s, v, geom_s, geom_x, geom_y, s_points, ups):
    """``Navigator._set_position``: east, north, up and the velocity at along-track position ``s``."""
    j, f, length = _locate(geom_s, s)
    x0, y0, x1, y1 = geom_x[j], geom_y[j], geom_x[j + 1], geom_y[j + 1]
    east, north = x0 + f * (x1 - x0), y0 + f * (y1 - y0)
    k, g, _ = _locate(s_points, s)
    up = ups[k] + g * (ups[k + 1] - ups[k])
    if length > 0:
        return east, north, up, v * (x1 - x0) / length, v * (y1 - y0) / length
    return east, north, up, 0.0, 0.0


@njit(cache=True)
def _sample(rows, i, time, at, below, climb):
    """Row ``i`` of ``rows``: the time, :func:`position`'s east, north, up (less ``below``), v_east, v_north, and
    the climb rate."""
    rows[i, 0] = time
    rows[i, 1] = at[0]
    rows[i, 2] = at[1]
    rows[i, 3] = at[2] - below
    rows[i, 4] = at[3]
    rows[i, 5] = at[4]
    rows[i, 6] = climb


@njit(cache=True)
def _axis_step(s, v, a, v_cruise, dt, accel, decel, brake, jerk, tau, stop_lim, caps_s, caps_v, ids, m, suspects):
    """:meth:`Axis.step <.navigation.Axis.step>` without its stop snap: the new ``(s, v, a)``.  ``decel`` bounds
    the acceleration from below, ``brake`` is what the braking for the stop (at ``stop_lim``, its tolerance
    included) and for the caps ``ids[:m]`` is planned with; ``suspects``: room for the caps' indices."""
    jdt = jerk * dt
    lo = a - jdt
    if lo < -decel:
        lo = -decel
    hi = a + jdt
    if hi > accel:
        hi = accel
    sign = 1.0 if v_cruise >= v else -1.0
    gap = sign * (v_cruise - v) - 0.5 * sign * a * dt
    disc = 0.25 * dt * dt + 2.0 * gap / jerk
    want = sign * jerk * (-0.5 * dt + math.sqrt(disc)) if disc > 0 else -sign * jerk * dt
    if tau > 0.0 and sign * want > 0:
        lag = abs(v_cruise - v) / tau
        want = sign * (lag if lag < sign * want else sign * want)
    a_next = lo if lo > want else want
    if hi < a_next:
        a_next = hi
    ok, v1, s1, r1 = _check(v, a, s, a_next, dt, stop_lim, caps_s, caps_v, ids, m, brake, jerk)
    if not ok:
        stop_room = s1 + r1 <= stop_lim - ROOM_M
        n_sus = 0      # the caps whose check does not pass with room to spare
        for k in range(m):
            i = ids[k]
            gap_c = caps_s[i] - s1
            if gap_c > r1 + ROOM_M:
                break
            if v1 > caps_v[i] and _brake(v1, a_next, caps_v[i], brake, jerk) > (
                    (0.0 if 0.0 > gap_c else gap_c) + 1e-6 - ROOM_M):
                suspects[n_sus] = i
                n_sus += 1
        good, bad = lo, a_next
        x = lo
        for k in range(11):             # lo, then ten halvings of [good, bad]
            if k:
                x = 0.5 * (good + bad)
            ok = (stop_room and n_sus == 0) or _check(v, a, s, x, dt, stop_lim, caps_s, caps_v, suspects, n_sus,
                                                      brake, jerk)[0]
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
    return s + 0.5 * (v + v_next) * dt, v_next, a_next


@njit(cache=True)
def fly_run(state, s_points, holds, leg_caps, spline_legs, speeds, stop_index, caps_s, caps_v,
            geom_s, geom_x, geom_y, ups, limits, tau, lookahead, overrun_margin, climb, dt, every, max_time_s, rows, passed):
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
        return ((cap if cap < cruise else cruise), accel, decel, jerk, _jerk_dt(jerk, dt), stop_seen,
                (stop_tol if stop_seen else math.inf), horizon, (lookahead if spline else math.inf))

    v_cruise, accel, decel, jerk, grow, stop_seen, stop_lim, horizon, look = leg_state(next_wp, leg, cruise)
    next_s = s_points[next_wp + 1] - ARRIVE_M if next_wp < n_seq else math.inf
    while next_wp < n_seq and time < max_time_s and n_rows < rows.shape[0]:
        if stop_seen and spline_legs[leg if leg < last_leg else last_leg] and _brake(
                v, a, 0.0, decel, jerk) > stop_s - s + overrun_margin:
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
        s, v, a = _axis_step(s, v, a, v_cruise, dt, accel, decel, decel, jerk, tau, stop_lim, caps_s, caps_v,
                             ids, m, suspects)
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
                (v_cruise, accel, decel, jerk, grow, stop_seen, stop_lim, horizon,
                 look) = leg_state(next_wp, leg, cruise)
            next_s = s_points[next_wp + 1] - ARRIVE_M if next_wp < n_seq else math.inf
        if n % every == 0:
            _sample(rows, n_rows, time, position(s, 0.0 if settled else v, geom_s, geom_x, geom_y, s_points, ups),
                    0.0, climb)
            n_rows += 1
        if settled:
            status = 1
            break
    state[0], state[1], state[2], state[3] = s, v, a, time
    state[4], state[5], state[6], state[7] = next_wp, leg, cruise, n
    return status, n_rows, n_passed


@njit(cache=True)
def fly_px4_run(state, s_points, points_x, points_y, ups, speeds, caps_s, caps_v, zones, stop_reach, before_land,
                nav_acc_rad, accel, decel, decel_land, jerk, creep_fraction, creep_tau_s, tilt_speed, level_gain, dt,
                every, max_time_s, rows, passed):
    """:meth:`Px4Navigator._step_run <.px4.Px4Navigator._step_run>`, step for step, from ``state`` = ``[s, v, a,
    time, next_wp, cruise, settled, n, level_left]`` (updated in place) until the vehicle would come within ``stop_reach`` of
    the run's stop (that step is not flown: :meth:`Px4Navigator.step` flies it and the rest of the stop), at
    ``max_time_s`` or with ``rows`` full.  ``speeds``: per waypoint, the DO_CHANGE_SPEED run on reaching it (NaN:
    none); ``zones``: ``(s0, s1, v)`` rows, the turns after the corners.  Fills ``rows`` and ``passed`` as
    :func:`fly_run` does; returns ``(r, p)``."""
    s, v, a, time = state[0], state[1], state[2], state[3]
    next_wp, cruise, settled, n, level_left = int(state[4]), state[5], state[6], int(state[7]), state[8]
    n_wp = s_points.shape[0] - 1
    n_caps = caps_s.shape[0]
    stop_s = s_points[n_wp]
    ids = np.empty(n_caps + 1, np.int64)
    suspects = np.empty(n_caps + 1, np.int64)
    grow = _jerk_dt(jerk, dt)
    creep = dt / creep_tau_s
    creep = creep if creep < 1.0 else 1.0
    n_rows, n_passed = 0, 0
    while time < max_time_s and n_rows < rows.shape[0]:
        before = (s, v, a, time, next_wp, cruise, settled, n_passed, level_left)
        time += dt
        if level_left != 0.0:   # Px4Navigator._level: the height left after a take-off closes
            left = level_left * math.exp(-level_gain * dt)
            level_left = 0.0 if abs(left) < 1e-3 else left
        # the cruise target: the part c of a speed-up above the settled speed is left to the creep
        target = cruise - creep_fraction * (cruise - settled) if cruise > settled else cruise
        target = tilt_speed if tilt_speed < target else target
        for z in range(zones.shape[0]):   # in a turn
            if zones[z, 0] - 1e-9 <= s <= zones[z, 1]:
                target = zones[z, 2] if zones[z, 2] < target else target
        brake = decel_land if before_land and next_wp == n_wp - 1 else decel
        av = abs(a)
        reach = s + (v + av * dt) * dt + _brake(v + av * dt + grow, (0.0 if 0.0 > a else a), 0.0, brake, jerk) + 1.0
        i0 = _bisect_left(caps_s, s - 1e-9, 0, n_caps)
        i1 = _bisect_right(caps_s, reach, 0, n_caps)
        m = 0
        for i in range(i0, i1):
            ids[m] = i
            m += 1
        s, v, a = _axis_step(s, v, a, target, dt, accel, accel, brake, jerk, 0.0, stop_s + 1e-6, caps_s, caps_v,
                             ids, m, suspects)
        if s >= stop_s - ARRIVE_M or (v < 0.05 and stop_s - s < 0.05):
            s, v, a = stop_s, 0.0, 0.0
        if v < settled:
            settled = v
        else:
            settled += (v - settled) * creep
        # passed waypoints: pass-through ones at NAV_ACC_RAD
        while next_wp < n_wp - 1 and s >= s_points[next_wp + 1] - nav_acc_rad:
            passed[n_passed, 0] = next_wp
            passed[n_passed, 1] = time
            n_passed += 1
            if not math.isnan(speeds[next_wp]):      # Px4Navigator._pass
                cruise = speeds[next_wp]
            next_wp += 1
        if next_wp == n_wp - 1 and s >= stop_s - stop_reach:   # the stop: not in here
            s, v, a, time, next_wp, cruise, settled, n_passed, level_left = before
            break
        n += 1
        if n % every == 0:
            _sample(rows, n_rows, time, position(s, v, s_points, points_x, points_y, s_points, ups), level_left,
                    level_gain * level_left)
            n_rows += 1
    state[0], state[1], state[2], state[3] = s, v, a, time
    state[4], state[5], state[6], state[7], state[8] = next_wp, cruise, settled, n, level_left
    return n_rows, n_passed


@njit(cache=True)
def fly_climb(state, v_target, accel, jerk, climb_to, dt, every, max_time_s, east, north, v_east, v_north, rows):
    """:meth:`Navigator._step_takeoff <.navigation.Navigator._step_takeoff>`, step for step, from ``state`` =
    ``[s, v, a, time, n]`` (the vertical axis; updated in place) until the step that reaches ``climb_to`` (not
    flown here: the navigator's ``step`` ends the take-off), ``max_time_s`` or ``rows`` full; returns the rows."""
    s, v, a, time, n = state[0], state[1], state[2], state[3], int(state[4])
    none = np.empty(0)
    ids = np.empty(1, np.int64)
    n_rows = 0
    while time < max_time_s and n_rows < rows.shape[0]:
        before = (s, v, a, time)
        time += dt
        s, v, a = _axis_step(s, v, a, v_target, dt, accel, accel, accel, jerk, 0.0, climb_to + 1e-6, none, none,
                             ids, 0, ids)
        if s >= climb_to - ARRIVE_M or (v < 0.05 and climb_to - s < 0.05):
            s, v, a = climb_to, 0.0, 0.0
        if s >= climb_to - ARRIVE_M:
            s, v, a, time = before
            break
        n += 1
        if n % every == 0:
            _sample(rows, n_rows, time, (east, north, s, v_east, v_north), 0.0, v)
            n_rows += 1
    state[0], state[1], state[2], state[3], state[4] = s, v, a, time, n
    return n_rows


@njit(cache=True)
def fly_descent(state, descent, land, low_alt, dt, every, max_time_s, east, north, rows):
    """:meth:`Navigator._step_land <.navigation.Navigator._step_land>`, step for step, from ``state`` = ``[up,
    time, n, climb]`` (updated in place) until the step that touches down (not flown here), ``max_time_s`` or
    ``rows`` full; returns the rows."""
    up, time, n, climb = state[0], state[1], int(state[2]), state[3]
    n_rows = 0
    while time < max_time_s and n_rows < rows.shape[0]:
        speed = descent if up > low_alt else land
        new = up - speed * dt
        new = new if new > 0.0 else 0.0
        if new <= 0.0:
            break
        time += dt
        up, climb = new, -speed
        n += 1
        if n % every == 0:
            _sample(rows, n_rows, time, (east, north, up, 0.0, 0.0), 0.0, climb)
            n_rows += 1
    state[0], state[1], state[2], state[3] = up, time, n, climb
    return n_rows

