"""The navigation model (ebtas_mav.vehicle.navigation): its kinematics against independent computations, its
mission semantics, and its fit to every flight recorded on ArduCopter 4.5.6 SITL (reach times and tracks)."""
from pathlib import Path

import numpy as np
import pytest

from ebtas_mav.vehicle import STOCK_ARDUCOPTER, VehicleProfile
from ebtas_mav.vehicle.commands import DO_CHANGE_SPEED, NAV_LAND, NAV_SPLINE_WAYPOINT, NAV_TAKEOFF, NAV_WAYPOINT
from ebtas_mav.vehicle.items import NavItem
from ebtas_mav.vehicle.navigation import Axis, Navigator, braking_distance, fly_mission, leg_peak_speed

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared" / "ardupilot-sitl"


def _brake_by_simulation(v, a, v_target, accel, jerk, dt=1e-4):
    """Brute force: the distance of the best bang-bang jerk braking from (v, a) down to v_target with zero
    acceleration at the end (jerk -J until a switch time, then +J until a = 0, integrated in small steps); the
    earliest switch that ends at or below v_target is the shortest, found by bisection on the switch time (a
    later switch always ends slower)."""
    def run(switch):
        s, vv, aa, t = 0.0, v, a, 0.0
        while True:
            j = -jerk if t < switch else jerk
            aa_new = max(-accel, aa + j * dt)
            if t >= switch and aa_new >= 0.0:
                return s, vv
            vv_new = vv + 0.5 * (aa + aa_new) * dt
            s += 0.5 * (vv + vv_new) * dt
            vv, aa, t = vv_new, aa_new, t + dt

    lo, hi = 0.0, 30.0
    if run(lo)[1] <= v_target + 1e-3:
        return run(lo)[0]
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if run(mid)[1] <= v_target + 1e-3:
            hi = mid
        else:
            lo = mid
    return run(hi)[0]


@pytest.mark.parametrize("v,a,vt", [(15.0, 0.0, 0.0), (15.0, 1.5, 3.0), (10.0, -1.0, 2.0), (6.0, 0.0, 5.0)])
def test_braking_distance_matches_a_brute_force_search(v, a, vt):
    accel, jerk = 2.4, 0.7
    assert braking_distance(v, a, vt, accel, jerk) == pytest.approx(_brake_by_simulation(v, a, vt, accel, jerk),
                                                                     rel=0.02, abs=0.05)


@pytest.mark.parametrize("length", [10.0, 25.0, 50.0, 100.0, 400.0])
def test_leg_peak_speed_is_the_peak_of_a_rest_to_rest_s_curve(length):
    accel, jerk = 2.4, 0.88
    v = leg_peak_speed(length, accel, jerk)
    # independent: an Axis flying to a stop at `length` from rest, with no speed limit, peaks at v
    ax, peak = Axis(), 0.0
    while ax.s < length - 1e-3 and ax.v >= 0:
        ax.step(0.001, 1e9, (), accel, jerk, length)
        peak = max(peak, ax.v)
        if ax.v == 0.0 and ax.s >= length - 1e-3:
            break
    assert peak == pytest.approx(v, rel=0.01)


def _line(points, speed=None, hold=None, up=50.0):
    items = [NavItem(1, NAV_TAKEOFF, up=up)]
    seq = 2
    if speed is not None:
        items.append(NavItem(seq, DO_CHANGE_SPEED, 1, speed, -1))
        seq += 1
    for k, (e, n) in enumerate(points):
        items.append(NavItem(seq, NAV_WAYPOINT, (hold or {}).get(k, 0.0), 0, 0, 0, e, n, up))
        seq += 1
    return items


def test_straight_top_speed_is_the_commanded_speed_capped_by_the_lean_limit():
    track = fly_mission(_line([(2000.0, 0.0)], speed=18.4), STOCK_ARDUCOPTER, start=(0, 0, 50.0))
    assert track.speed.max() == pytest.approx(STOCK_ARDUCOPTER.hold_speed_mps, abs=0.05)  # 10.3 m/s at 30 deg
    track = fly_mission(_line([(2000.0, 0.0)], speed=12.0), VehicleProfile(), start=(0, 0, 50.0))
    assert track.speed.max() == pytest.approx(12.0, abs=0.05)


def test_a_speed_change_takes_effect_after_the_waypoint_it_follows():
    items = _line([(600.0, 0.0)], speed=15.0) + [NavItem(4, DO_CHANGE_SPEED, 1, 5.0, -1),
                                                 NavItem(5, NAV_WAYPOINT, 0, 0, 0, 0, 900.0, 0.0, 50.0)]
    track = fly_mission(items, VehicleProfile(), start=(0, 0, 50.0))
    at_wp = np.interp(track.reached[3], track.t, track.speed)
    assert at_wp > 14.0                                  # passed at the old speed
    late = track.speed[(track.east > 700) & (track.east < 850)]
    assert late.max() == pytest.approx(5.0, abs=0.05)    # the new one after it


def test_short_legs_are_never_flown_faster_than_their_own_s_curve():
    pts = [(25.0 * k, 0.3 * k * k) for k in range(1, 30)]   # a gentle curve of ~25 m legs
    track = fly_mission(_line(pts, speed=14.0), VehicleProfile(), start=(0, 0, 50.0))
    from ebtas_mav.vehicle.navigation import DEFAULT_FIT
    p = VehicleProfile()
    cap = leg_peak_speed(25.0, DEFAULT_FIT.accel_factor * p.accel_mps2, DEFAULT_FIT.leg_jerk_factor * p.jerk_mps3)
    assert track.speed.max() <= max(cap, leg_peak_speed(np.hypot(25, 0.3 * 29 * 29 - 0.3 * 28 * 28), 10, 10)) + 0.05
    assert track.speed.max() < 8.0


def test_hold_is_reported_after_the_hold_and_landing_descends_at_the_profile_rates():
    items = _line([(200.0, 0.0), (400.0, 0.0)], speed=10.0, hold={0: 5.0}) + [NavItem(5, NAV_LAND, east=400.0,
                                                                                        north=0.0, up=0.0)]
    track = fly_mission(items, VehicleProfile(), start=(0, 0, 50.0))
    stopped = track.t[(np.abs(track.east - 200.0) < 0.01)]
    from ebtas_mav.vehicle.navigation import DEFAULT_FIT
    assert track.reached[3] - stopped.min() == pytest.approx(DEFAULT_FIT.stop_settle_s + 5.0, abs=0.1)
    p = VehicleProfile()
    descent = (50.0 - 10.0) / p.descent_mps + 10.0 / p.land_mps
    assert track.landed_s - track.reached[4] == pytest.approx(descent, rel=0.02)




def _spline_line(n, step, speed, hold=None, up=50.0):
    items = [NavItem(1, NAV_TAKEOFF, up=up), NavItem(2, DO_CHANGE_SPEED, 1, speed, -1)]
    for k in range(1, n + 1):
        items.append(NavItem(2 + k, NAV_SPLINE_WAYPOINT, (hold or {}).get(k, 0.0), 0, 0, 0, step * k, 0.0, up))
    return items + [NavItem(3 + n, NAV_LAND, east=step * n, north=0.0, up=0.0)]


def test_a_spline_stop_too_close_to_brake_for_is_passed_and_flown_back_to():
    """At 16 m/s with 40 m legs the last waypoint comes into view one leg before it: the vehicle passes it
    braking (reached then, as the SITL reports it), halts beyond it and comes back to land on it; with a hold
    there it is reported when the hold after the return is over."""
    from ebtas_mav.vehicle.navigation import DEFAULT_FIT

    items = _spline_line(10, 40.0, 16.0)
    track = fly_mission(items, VehicleProfile(), start=(0, 0, 50.0))
    at_reach = np.interp(track.reached[12], track.t, track.speed)
    assert 10.0 < at_reach < 15.0
    assert track.east.max() > 440.0                    # halted well past it
    assert track.east[-1] == pytest.approx(400.0, abs=0.01) and track.north[-1] == pytest.approx(0.0, abs=0.01)
    assert track.landed_s is not None
    _assert_same_flight(track, _fly_by_steps(items, VehicleProfile(), start=(0, 0, 50.0)))

    held = fly_mission(_spline_line(10, 40.0, 16.0, hold={10: 5.0}), VehicleProfile(), start=(0, 0, 50.0))
    back = held.t[(np.abs(held.east - 400.0) < 0.01) & (held.speed < 0.01)].min()
    assert held.reached[12] == pytest.approx(back + DEFAULT_FIT.stop_settle_s + 5.0, abs=0.1)
    # slow enough to stop in the last leg: no overrun
    slow = fly_mission(_spline_line(10, 40.0, 8.0), VehicleProfile(), start=(0, 0, 50.0))
    assert slow.east.max() <= 400.0 + 1e-6


@pytest.mark.skipif(not SHARED.is_dir(), reason=f"no calibration flights at {SHARED}")
def test_model_reach_times_match_every_calibration_flight_within_3_percent():
    from mission_export.recorded_flights import compare, load_flights, model_flight

    rows = [compare(f, model_flight(f).reached) for f in load_flights(SHARED)]
    # 23 flights of waypoint and arc missions (2 of them with spline waypoints) and the 13 spline-* flights
    assert len(rows) == 36 and sum(r["flight"].startswith("spline-") for r in rows) == 13
    assert sum("spline" in r["flight"] for r in rows) == 15
    bad = [(r["flight"], round(r["worst_pct"], 2)) for r in rows if not abs(r["worst_pct"]) <= 3.0]
    assert not bad


@pytest.mark.skipif(not SHARED.is_dir(), reason=f"no calibration flights at {SHARED}")
def test_model_path_matches_every_recorded_track():
    """Every recorded position lies near the model's path: within 5 m on the calibration flights (3.9 m at the
    worst, a 150 deg spline corner at 16 m/s), within 20 m on the plan flown on the SITL, whose swings of 40-150 m
    off the plan's path the model's path follows (16.6 m at the worst)."""
    from mission_export.recorded_flights import load_flights, load_plan_flights, model_flight, track_deviation

    calibration = [track_deviation(f, model_flight(f)) for f in load_flights(SHARED)]
    assert len(calibration) == 36
    assert not [(d["flight"], round(d["rec_max_m"], 1)) for d in calibration if not d["rec_max_m"] <= 5.0]
    plan_flights = load_plan_flights(SHARED / "plan-random-k16")
    plan = [track_deviation(pf.flight, model_flight(pf.flight)) for pf in plan_flights]
    assert len(plan) == 2
    assert not [(d["flight"], round(d["rec_max_m"], 1)) for d in plan if not d["rec_max_m"] <= 20.0]
    # per route leg: where the vehicle leaves the plan's path by more than 30 m (8 legs, 35-151 m), the model
    # leaves it by at least 3/4 as much (0.85 at the worst: 95 m of 112 m past s9), and flies a path as long
    # within 5 % (4.0 % at the worst)
    from mission_export.recorded_flights import leg_shapes

    wide = 0
    for pf in plan_flights:
        for k, sh in enumerate(leg_shapes(pf, model_flight(pf.flight))):
            assert abs(sh["model_len_m"] / sh["rec_len_m"] - 1.0) <= 0.05, (pf.flight.name, k, sh)
            if sh["rec_off_m"] > 30.0:
                wide += 1
                assert sh["model_off_m"] >= 0.75 * sh["rec_off_m"], (pf.flight.name, k, sh)
    assert wide == 8


@pytest.mark.skipif(not SHARED.is_dir(), reason=f"no calibration flights at {SHARED}")
def test_model_flies_the_plan_flown_on_the_sitl_within_4_percent():
    """The plan flown on the SITL (plan-random-k16): each UAV's whole flight within 4 % (2.0 and 2.3 %) and every
    route leg within 15 % (0.91-1.09 of the flown time; the planned figures were 0.71-1.35)."""
    from mission_export.recorded_flights import compare, load_plan_flights, model_flight, model_legs

    for pf in load_plan_flights(SHARED / "plan-random-k16"):
        track = model_flight(pf.flight)
        assert abs(compare(pf.flight, track.reached)["last_pct"]) <= 4.0
        ratios = [m / f for m, f in zip(model_legs(pf, track.reached), pf.flown_leg_s)]
        assert len(ratios) == len(pf.flown_leg_s) and all(0.85 <= r <= 1.15 for r in ratios), ratios


def _fly_by_steps(items, profile, start=(0.0, 0.0, 0.0), vertical_speed=0.0, dt=0.05, every=2):
    """The reference: :func:`fly_mission`'s loop written with nothing but :meth:`Navigator.step` (the mock
    vehicle's per-tick path), sampled the same way."""
    nav = Navigator(items, profile, start, vertical_speed)
    rows, reached, n = [], {}, 0
    while not nav.done and nav.time < 36_000.0:
        for seq in nav.step(dt):
            reached.setdefault(seq, nav.time)
        n += 1
        if n % every == 0 or nav.done:
            rows.append((nav.time, nav.east, nav.north, nav.up, nav.speed, nav.climb))
    return np.array(rows), reached, (nav.time if nav.landed else None)


def _assert_same_flight(track, reference):
    rows, reached, landed = reference
    flown = np.column_stack([track.t, track.east, track.north, track.up, track.speed, track.climb])
    assert flown.shape == rows.shape
    assert np.array_equal(flown, rows)          # to the last bit
    assert track.reached == reached and track.landed_s == landed


@pytest.mark.skipif(not SHARED.is_dir(), reason=f"no calibration flights at {SHARED}")
def test_fly_mission_flies_every_calibration_mission_exactly_as_the_per_tick_navigator():
    from ebtas_mav.vehicle import CALIBRATION_VEHICLE as CALIBRATION_PROFILE
    from mission_export.recorded_flights import load_flights
    from mission_export.flown import nav_items

    for flight in load_flights(SHARED):
        nav, _ = nav_items(flight.items)
        start = (0.0, 0.0, 30.0)
        _assert_same_flight(fly_mission(nav, CALIBRATION_PROFILE, start=start),
                            _fly_by_steps(nav, CALIBRATION_PROFILE, start=start))


@pytest.mark.parametrize("kind", ["spline", "waypoint"])
def test_fly_mission_flies_exported_plans_exactly_as_the_per_tick_navigator(kind):
    from ebtas_mav.handmade import synthetic_plan

    from mission_export.export import ExportOptions, build_missions
    from mission_export.flown import nav_items, predict_flight

    plan = synthetic_plan(5, points=6, uavs=2, waits=False)
    for mission in build_missions(plan, ExportOptions(waypoint_kind=kind)).values():
        nav, _ = nav_items(mission.items)
        _assert_same_flight(predict_flight(mission.items, plan.scenario.vehicle),
                            _fly_by_steps(nav, plan.scenario.vehicle))
