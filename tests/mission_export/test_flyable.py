"""Flyable plans: the plan's figures are those of the exported mission as the vehicle flies it.

Each figure is checked against an independent computation: the exported .waypoints read back from disk and
flown by the navigation model (``mission_export.flown.predict_flight``), the flight power integrated here.
"""
from __future__ import annotations

import dataclasses
import io

import numpy as np
import pytest

from ebtas_mav.physics.propulsion import flight_power
from ebtas_mav.plan import load_plan, save_plan
from mission_export.export import ExportOptions, build_missions, export_plan
from mission_export.flown import predict_flight
from mission_export.flyable import SPEED_ITERATIONS, attach_flyable
from ebtas_mav.vehicle.commands import NAV_SPLINE_WAYPOINT, NAV_WAYPOINT
from mission_export.qgc_wpl import read_waypoints

from ebtas_mav.handmade import synthetic_plan


@pytest.fixture(scope="module")
def plan():
    return synthetic_plan(11, points=5, uavs=2, waits=False)


@pytest.fixture(scope="module")
def flyable(plan):
    return attach_flyable(plan)


def test_flyable_figures_are_the_exported_mission_flown(flyable, tmp_path):
    export_plan(flyable, tmp_path, formats=("waypoints",))
    for u in flyable.uavs:
        items = read_waypoints(tmp_path / f"uav-{u.id}.waypoints")
        # the path is written as splines; the stop before the landing (and sharp corners) as plain waypoints
        nav = [it.command for it in items[2:-1] if it.command in (NAV_WAYPOINT, NAV_SPLINE_WAYPOINT)]
        assert nav[-1] == NAV_WAYPOINT and nav.count(NAV_SPLINE_WAYPOINT) > 0.8 * len(nav)
        track = predict_flight(items, flyable.scenario.vehicle)
        fu = flyable.flyable.uav(u.id)
        # the mission's time from the top of the climb to the end point, and its propulsion energy
        top = flyable.params.h_uav_m - 0.5
        t0 = track.t[np.argmax(track.up >= top)]
        # the end: the first pass within 5 m of the end point, until it closes slower than 0.2 m/s (the report's
        # definition of arriving over a point)
        uav = flyable.scenario.uav(u.id)
        d = np.hypot(track.east + uav.start[0] - uav.end[0], track.north + uav.start[1] - uav.end[1])
        k = int(np.argmax((d <= 5.0) & (track.t > t0 + 1.0)))
        while k + 1 < len(d) and d[k + 1] < d[k] - 0.2 * (track.t[k + 1] - track.t[k]):
            k += 1
        t1 = track.t[k]
        assert fu.time_s == pytest.approx(t1 - t0, abs=0.15)
        sel = (track.t >= t0) & (track.t <= t1)
        power = flight_power(track.speed[sel], track.climb[sel], flyable.params)
        e_flight = float(np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(track.t[sel])))
        # transmission and computing, as planned (a synthetic leg without a breakdown is all flight)
        other = sum(s.energy_j - s.energy_breakdown_j.get("flight", s.energy_j) - s.energy_breakdown_j.get("hover", 0)
                    for s in u.segments)
        assert fu.energy_j == pytest.approx(e_flight + other, rel=5e-3)
        assert sum(leg.duration_s for leg in fu.legs) == pytest.approx(fu.time_s, abs=1e-6)


def test_plan_json_keeps_both_figures(flyable, tmp_path):
    back = load_plan(save_plan(flyable, tmp_path / "plan.json"))
    assert back.figures() == flyable.figures() and back.flyable == flyable.flyable
    ideal = back.figures("ideal")
    for u in back.uavs:
        assert ideal[u.id] == (u.time_s, u.energy_j)
        assert back.figures()[u.id][0] > u.time_s          # a real vehicle is slower than the point mass
    assert back.objective_of("ideal") == back.objective < back.objective_of("flyable")


def test_a_leg_the_flown_track_cannot_carry_is_not_ok(plan):
    """Raise one leg's Q far beyond what any schedule along the (unchanged) flown track can process."""
    u = plan.uavs[0]
    k = next(i for i, s in enumerate(u.segments) if s.q_bits > 0)
    seg = dataclasses.replace(u.segments[k], q_bits=u.segments[k].q_bits * 50)
    heavy = dataclasses.replace(plan, uavs=(dataclasses.replace(u, segments=u.segments[:k] + (seg,)
                                                                 + u.segments[k + 1:]),) + plan.uavs[1:])
    f = attach_flyable(heavy, iterations=0).flyable
    legs = f.uavs[0].legs
    assert not legs[k].ok and legs[k].processable_bits < seg.q_bits
    assert not f.legs_ok
    assert all(leg.ok for i, leg in enumerate(legs) if i != k and leg.q_bits > 0)


def leg_times_of_exported(plan, tmp_path) -> dict[str, np.ndarray]:
    """Per UAV: the flight time of each leg (hover excluded) of the plan's exported .waypoints read back from disk
    and flown again by the navigation model, between node times found here (first pass within 5 m)."""
    export_plan(plan, tmp_path, formats=("waypoints",))
    out = {}
    for u in plan.uavs:
        track = predict_flight(read_waypoints(tmp_path / f"uav-{u.id}.waypoints"), plan.scenario.vehicle)
        start = np.asarray(plan.scenario.uav(u.id).start, float)
        xy = np.column_stack([track.east, track.north]) + start
        t = [float(track.t[np.argmax(track.up >= plan.params.h_uav_m - 0.5)])]
        for seg in u.segments:
            end = np.asarray(seg.waypoints[-1], float)
            near = (np.hypot(*(xy - end).T) <= 5.0) & (track.t > t[-1])
            k = int(np.argmax(near))
            d = np.hypot(*(xy - end).T)
            while k + 1 < len(d) and d[k + 1] < d[k] - 0.2 * (track.t[k + 1] - track.t[k]):
                k += 1
            t.append(float(track.t[k]))
        out[u.id] = np.diff(t) - np.array([s.hover_s for s in u.segments])
    return out


def test_speed_iteration_runs_until_the_flight_stops_changing(plan, flyable, tmp_path):
    """Checked on an independent re-flight of the written missions: one more round of the rule would change no
    leg's speeds — each leg is flown within the match tolerance of its planned time, or says why not, truly."""
    from mission_export.flyable import SPEED_MATCH_TOLERANCE

    f = flyable.flyable
    assert f.converged and 1 <= f.speed_iterations < SPEED_ITERATIONS
    flown = leg_times_of_exported(flyable, tmp_path)
    v_top = min(flyable.params.v_max_mps, flyable.scenario.vehicle.hold_speed_mps if flyable.scenario.vehicle
                else flyable.params.v_max_mps)
    scaled = build_missions(flyable)
    for u, fu in zip(flyable.uavs, f.uavs):
        planned = np.array([s.duration_s for s in u.segments])
        ratio = flown[u.id] / planned
        stated = np.array([l.duration_s - s.hover_s for l, s in zip(fu.legs, u.segments)])
        assert flown[u.id] == pytest.approx(stated, abs=0.2)           # the stated figures are this flight
        path = scaled[u.id].timed_path
        for j, leg in enumerate(fu.legs):
            if leg.not_raised == "v_max":
                assert ratio[j] > 1 + SPEED_MATCH_TOLERANCE
                assert np.all(path.speed_mps[path.leg_index == j] >= v_top - 1e-6)
            elif leg.not_raised == "":
                assert abs(ratio[j] - 1) <= SPEED_MATCH_TOLERANCE + 0.005, (u.id, j, ratio[j])
    # and the written missions command the kept speeds: raised where the legs were slow
    unscaled = build_missions(plan)
    for uid in scaled:
        a = [it.param2 for it in scaled[uid].items if it.command == 178]
        b = [it.param2 for it in unscaled[uid].items if it.command == 178]
        assert max(a) >= max(b) - 1e-9


def test_legs_planned_at_v_max_are_recorded_as_not_raisable(plan, tmp_path):
    """Every leg planned at V_max: none can be raised; each leg slower than planned says so, the iteration
    ends at once (the flight cannot change), and summary.txt names them."""
    from ebtas_mav.cli.plan import write_summary

    v = plan.params.v_max_mps
    uavs = []
    for u in plan.uavs:
        segs = tuple(dataclasses.replace(s, durations=np.asarray(s.lengths) / v,
                                         duration_s=float(np.sum(np.asarray(s.lengths) / v))) for s in u.segments)
        uavs.append(dataclasses.replace(u, segments=segs))
    fast = dataclasses.replace(plan, uavs=tuple(uavs))
    f = attach_flyable(fast).flyable
    # one round may still lift the speeds the whole-second holds left a little below V_max up to it
    assert f.converged and f.speed_iterations <= 2
    slow = [(fu.id, l) for fu, u in zip(f.uavs, fast.uavs) for l, s in zip(fu.legs, u.segments)
            if l.duration_s - s.hover_s > 1.02 * s.duration_s]
    assert slow and all(l.not_raised == "v_max" for _, l in slow)
    for m in build_missions(dataclasses.replace(fast, flyable=f)).values():
        assert np.all(m.timed_path.speed_mps >= v - 1e-6)       # every piece commanded at V_max
    back = load_plan(save_plan(dataclasses.replace(fast, flyable=f), tmp_path / "plan.json"))
    assert back.flyable == f
    write_summary(back, tmp_path / "summary.txt", stream=io.StringIO())
    text = (tmp_path / "summary.txt").read_text()
    assert "commanded at V_max already" in text and f"{slow[0][0]} {slow[0][1].from_id}->{slow[0][1].to_id}" in text
    assert "converged" in text and "from the planned path (corridor 10 m)" in text


def test_splines_fly_the_wavy_plan_faster_than_plain_waypoints(plan):
    spline = attach_flyable(plan, ExportOptions(waypoint_kind="spline"), iterations=0)
    plain = attach_flyable(plan, ExportOptions(waypoint_kind="waypoint"), iterations=0)
    assert spline.flyable.avg_time_s < plain.flyable.avg_time_s
    assert plain.flyable.waypoints == "waypoint"
    with pytest.raises(Exception, match="waypoint_kind"):
        ExportOptions(waypoint_kind="bezier")


@pytest.mark.slow
def test_raised_speeds_never_cost_a_leg_the_data_it_had_to_spare():
    """The speed-up round keeps a leg's raised speeds only while its flown track still processes
    (1 + FLOWN_DATA_SPARE) Q, or what it could at the commanded speeds (the demo failed a leg without this)."""
    from ebtas_mav.planner import PlannerOptions, plan_fleet
    from ebtas_mav.scenario import load_scenario
    from mission_export.flyable import DATA_TOLERANCE, FLOWN_DATA_SPARE
    from pathlib import Path

    scenario = load_scenario(Path(__file__).parents[2] / "examples" / "paper-2uav-fig7.toml")
    plan = plan_fleet(scenario, "ebtas", workers=1, options=PlannerOptions(outer_loop=False))
    raised, unraised = attach_flyable(plan), attach_flyable(plan, iterations=0)
    assert any(s > 1.0 for v in raised.flyable.speed_scales.values() for s in v)
    for fu, f0 in zip(raised.flyable.uavs, unraised.flyable.uavs):
        for leg, leg0, scale in zip(fu.legs, f0.legs, raised.flyable.speed_scales[fu.id]):
            assert leg.ok
            if scale > 1.0:
                need = min(leg0.spare_bits, FLOWN_DATA_SPARE * leg.q_bits) - DATA_TOLERANCE * leg.q_bits
                assert leg.spare_bits >= need, (fu.id, leg.from_id, leg.spare_bits, need)


def test_flying_the_uavs_on_a_process_pool_gives_the_same_figures(plan, flyable):
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(2) as pool:
        pooled = attach_flyable(plan, executor=pool)
    assert pooled.flyable == flyable.flyable
