"""The flight report against synthetic flights whose right answers are known by construction.

A synthetic log flies the plan's own waypoints at a chosen speed factor and samples it every ``dt`` seconds;
energy follows eq. 7 along it, and the data stream processes each point's Q at a chosen fraction.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from ebtas_mav.physics.channel import best_gbs_rate
from ebtas_mav.physics.propulsion import propulsion_power
from ebtas_mav.vehicle.track import altitude_time, arrival_time, processing_capacity_bits
from mission_export.report import FlightReport, Tolerances, format_report, uav_report, write_report
from mission_export.telemetry import FlightLog, Series
from ebtas_mav.handmade import small_scenario, straight_plan

H = 100.0


def synthetic_log(plan, uav_id: str, dt: float = 0.25, slow: float = 1.0, processed_fraction: float = 1.0,
                  skip_point: str | None = None, climb_s: float = 40.0) -> FlightLog:
    """Climb over the start, fly every leg at planned speed / ``slow``, descend at the end."""
    up_plan = plan.uav(uav_id)
    p = plan.params
    xs, ts = [np.array(up_plan.segments[0].waypoints[0])], [climb_s]
    for seg in up_plan.segments:
        wp, du = seg.waypoints, seg.durations * slow
        if skip_point is not None and seg.to_id == skip_point:
            continue  # cut the corner: fly from the previous point straight to the one after
        for k in range(len(du)):
            xs.append(np.array(wp[k + 1]))
            ts.append(ts[-1] + du[k])
    t_end = ts[-1]
    t = np.arange(0.0, t_end + climb_s + dt, dt)
    path_t = np.array(ts)
    path = np.array(xs)
    east = np.interp(t, path_t, path[:, 0])
    north = np.interp(t, path_t, path[:, 1])
    up = np.clip(np.minimum(t / climb_s, (t_end + climb_s - t) / climb_s), 0, 1) * H
    speed = np.hypot(np.gradient(east, t), np.gradient(north, t))
    power = np.where(up > 0, propulsion_power(speed, p), 0.0)
    energy = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(t))])
    # data: each point's Q processed linearly over the first 90 % of its leg, up to processed_fraction of it
    arrivals = {up_plan.route[0]: climb_s}
    acc = climb_s
    for seg in up_plan.segments:
        acc += seg.duration_s * slow
        arrivals[seg.to_id] = acc
    proc = np.zeros_like(t)
    done_before = 0.0
    for seg in up_plan.segments[1:]:
        t0, t1 = arrivals[seg.from_id], arrivals[seg.to_id]
        share = np.clip((t - t0) / (0.9 * (t1 - t0)), 0, 1) * seg.q_bits * processed_fraction
        proc += share
        done_before += seg.q_bits
    return FlightLog(path=None, system_id=1, t_s=t, east_m=east, north_m=north, up_m=up, speed_mps=speed,
                     energy=Series(t, energy), named={"proc_mbit": Series(t, proc / 1e6)}, items_reached=[],
                     armed=Series(np.array([0.0, t[-1]]), np.array([1.0, 0.0])),
                     landed_state=Series(np.array([t[-1]]), np.array([1.0])), message_count=len(t))


@pytest.fixture(scope="module")
def plan():
    return straight_plan(small_scenario(scale=8.0))


def test_a_flight_exactly_as_planned_passes_every_check(plan):
    log = synthetic_log(plan, "a")
    rep = uav_report(plan, plan.uav("a"), log, Tolerances(), status="completed")
    assert rep.ok, [c.to_dict() for c in rep.failed_checks]
    assert rep.points_reached == 3
    # 0.2 s: "at altitude" is 0.5 m below H on a 2.5 m/s climb; up to one sample (0.25 s) for the stop at the end
    assert rep.flown_time_s == pytest.approx(plan.uav("a").time_s, abs=0.2 + 0.25)
    assert rep.flown_energy_j == pytest.approx(plan.uav("a").energy_j, rel=0.005)
    for leg, seg in zip(rep.legs, plan.uav("a").segments):
        assert leg.flown_time_s == pytest.approx(seg.duration_s, abs=0.2 + 0.25)
        assert leg.processed_bits == pytest.approx(seg.q_bits, rel=1e-9)
    assert rep.takeoff["time_s"] == pytest.approx(40.0 * (H - 0.5) / H, abs=0.3)


def test_ten_percent_slower_fails_time_but_not_points(plan):
    rep = uav_report(plan, plan.uav("a"), synthetic_log(plan, "a", slow=1.10), Tolerances(), status="completed")
    names = {c.name for c in rep.failed_checks}
    assert "mission time within tolerance" in names
    assert "cruise points reached" not in names
    assert rep.flown_time_s == pytest.approx(1.10 * plan.uav("a").time_s, rel=1e-3)


def test_data_short_by_one_percent_is_late(plan):
    rep = uav_report(plan, plan.uav("a"), synthetic_log(plan, "a", processed_fraction=0.99), Tolerances(),
                     status="completed")
    late = [f"{l.from_id}->{l.to_id}" for l in rep.legs if l.status.startswith("data late")]
    assert late == ["p1->p2", "p2->p3", "p3->sF"]
    assert not rep.ok


def test_a_skipped_point_marks_the_rest_not_flown(plan):
    rep = uav_report(plan, plan.uav("a"), synthetic_log(plan, "a", skip_point="p2"), Tolerances(),
                     status="completed")
    assert rep.points_reached == 1
    assert [l.status for l in rep.legs] == ["ok", "not flown", "not flown", "not flown"]
    assert "cruise points reached" in {c.name for c in rep.failed_checks}


def test_arrival_time_matches_brute_force_on_a_fine_grid(plan):
    log = synthetic_log(plan, "b", dt=0.5)
    fine = synthetic_log(plan, "b", dt=0.01)
    uav = plan.scenario.uav("b")
    after = 0.0
    for node in plan.uav("b").route[1:]:
        target = plan.scenario.node_xy(uav, node)
        t = arrival_time(log, target, after, 5.0)
        d = np.linalg.norm(fine.xy - target, axis=1)
        sel = np.nonzero(fine.t_s >= after)[0]
        brute = fine.t_s[sel[np.argmin(d[sel])]]
        # a pass is interpolated to 0.05 s; the stop over the end point only to the sample spacing
        assert t == pytest.approx(brute, abs=0.05 if node in plan.scenario.point_ids else 0.5), node
        after = t


def test_a_corner_hidden_between_samples_still_counts(plan):
    """Two lost position samples around a cruise point: the chord misses it by metres, the kinematic test not."""
    log = synthetic_log(plan, "a", dt=0.25)
    p1 = plan.scenario.point("p1").xy
    t_true = arrival_time(log, p1, 0.0, 5.0)
    keep = np.abs(log.t_s - t_true) > 0.8  # drop the samples within 0.8 s of the corner
    gappy = FlightLog(None, 1, log.t_s[keep], log.east_m[keep], log.north_m[keep], log.up_m[keep],
                      log.speed_mps[keep], log.energy, log.named, [], log.armed, log.landed_state, int(keep.sum()))
    t = arrival_time(gappy, p1, 0.0, 1.0)
    assert t is not None and t == pytest.approx(t_true, abs=0.3)


def test_altitude_time_interpolates_between_samples():
    t = np.array([0.0, 10.0, 20.0])
    log = FlightLog(None, 1, t, np.zeros(3), np.zeros(3), np.array([0.0, 50.0, 100.0]), np.zeros(3),
                    Series(t, t), {}, [], Series(t, t), Series(t, t), 3)
    assert altitude_time(log, 75.0) == pytest.approx(15.0)
    assert altitude_time(log, 101.0) is None


def test_capacity_is_the_integral_of_onboard_plus_best_rate(plan):
    log = synthetic_log(plan, "a")
    t0, t1 = 60.0, 90.0
    ts = np.arange(t0, t1, 0.001)
    r, _ = best_gbs_rate(log.position_at(ts), plan.scenario.gbs_xy, plan.params)
    expected = np.sum(plan.params.uav_bits_per_s_max + r) * 0.001  # a second, much finer Riemann sum
    assert processing_capacity_bits(plan, log, t0, t1) == pytest.approx(expected, rel=1e-3)


def test_report_json_has_its_documented_keys_and_the_table_prints(plan, tmp_path):
    reps = [uav_report(plan, plan.uav(u), synthetic_log(plan, u), Tolerances(), status="completed")
            for u in ("a", "b")]
    report = FlightReport("hand-made", reps, Tolerances())
    data = json.loads(write_report(report, tmp_path).read_text())
    assert data["ok"] is True
    for u in data["uavs"]:
        assert {"id", "planned_time_s", "flown_time_s", "planned_energy_j", "flown_energy_j", "points_reached",
                "points_planned", "legs"} <= set(u)
        for leg in u["legs"]:
            assert {"from", "to", "q_bits", "processed_bits", "ok"} <= set(leg)
    text = format_report(report)
    assert "result: PASS (2/2 UAVs" in text and "p1->p2" in text


def test_no_telemetry_is_reported_not_raised(plan):
    rep = uav_report(plan, plan.uav("a"), None, Tolerances(), status="failed", error="vehicle a: boom")
    assert not rep.ok and all(l.status == "not flown" for l in rep.legs)
    assert rep.checks[0].detail == "vehicle a: boom"


def hovering_log(xy, seconds: float) -> FlightLog:
    t = np.linspace(0.0, seconds, 11)
    return FlightLog(None, 1, t, np.full(11, xy[0]), np.full(11, xy[1]), np.full(11, H), np.zeros(11),
                     Series(t, t), {}, [], Series(t, t), Series(t, t), 11)


@pytest.mark.parametrize("offset_m", [0.0, 400.0])
def test_achievable_bits_of_a_hover_match_the_closed_form(plan, offset_m):
    """Hovering for T s: on board f_U/C_U all the time, the GBS min(R, f_g/C_U) (it processes what it receives,
    never more, eq. 4), so ``0.8 T + min(R, 8) T`` Mbit."""
    from ebtas_mav.physics.channel import rate_per_gbs
    from ebtas_mav.vehicle.track import achievable_bits

    p = plan.params
    g = plan.scenario.gbs_xy[0]
    xy = g + np.array([offset_m, 0.0])
    T, slot = 20.0, 0.25
    r = float(rate_per_gbs(xy[None, :], plan.scenario.gbs_xy, p)[0].max())
    expected = p.uav_bits_per_s_max * T + min(r, p.gbs_bits_per_s_max) * T
    got = achievable_bits(plan, hovering_log(xy, T), 0.0, T, q_bits=1e12, slot_s=slot, nearest_gbs=1)
    assert got == pytest.approx(expected, rel=1e-6)
    # and never more than the data there is
    assert achievable_bits(plan, hovering_log(xy, T), 0.0, T, q_bits=5e6, slot_s=slot) == pytest.approx(5e6)


# ------------------------------------------------------------------------------------------- any vehicle
def as_real_vehicle(log: FlightLog, battery_factor: float = 4.0) -> FlightLog:
    """The same flight as a real autopilot reports it: none of the mock's NAMED_VALUE_FLOAT streams, and a battery
    from the vehicle's own model (here ``battery_factor`` times ours, as ArduCopter SITL's is about 4x)."""
    from dataclasses import replace

    return replace(log, named={}, energy=Series(log.energy.t_s, battery_factor * log.energy.value))


def test_a_real_vehicle_energy_is_the_propulsion_model_and_its_battery_is_shown_apart(plan):
    mock = synthetic_log(plan, "a")
    log = as_real_vehicle(mock)
    rep = uav_report(plan, plan.uav("a"), log, Tolerances(), status="completed")
    p = plan.params
    t0, t1 = rep.window_s
    # independently: speed from finite differences of the flown positions on a 100x finer grid, eq. 7 along it
    ts = np.linspace(t0, t1, 200_001)
    xy = log.position_at(ts)
    v = np.linalg.norm(np.diff(xy, axis=0), axis=1) / np.diff(ts)
    expected = float(np.sum(propulsion_power(v, p) * np.diff(ts)))
    assert rep.flown_energy_j == pytest.approx(expected, rel=2e-3)
    assert rep.model_energy_j == rep.flown_energy_j
    # compared with the plan's flight energy, which it matches: flown as planned
    assert rep.energy_compared_j == pytest.approx(plan.uav("a").energy_breakdown_j["flight"])
    assert "mission energy within tolerance" not in {c.name for c in rep.failed_checks}
    # the vehicle's own battery (4x ours): reported, labelled, never compared
    battery = 4.0 * float(mock.energy.at(t1) - mock.energy.at(t0))
    assert rep.vehicle_battery_j == pytest.approx(battery, rel=1e-9)
    assert rep.flown_energy_j == pytest.approx(battery / 4.0, rel=5e-3)
    assert rep.sources["energy"].startswith("propulsion model on flown track")
    assert rep.sources["battery"].startswith("vehicle battery (its own model)")
    assert rep.sources["data"].startswith("best schedule along flown track")
    # take-off: hovering while climbing 100 m in 40 s: P(0) + W * 2.5 m/s from lift-off to the window
    climb = H / 40.0
    t_lift = t0 - rep.takeoff["time_s"]
    want = (float(propulsion_power(0.0, p)) + p.uav_weight_newtons * climb) * (t0 - t_lift)
    assert rep.takeoff["energy_j"] == pytest.approx(want, rel=0.01)


def test_a_mock_flight_keeps_the_meter_and_labels_its_sources(plan):
    log = synthetic_log(plan, "a")
    rep = uav_report(plan, plan.uav("a"), log, Tolerances(), status="completed")
    t0, t1 = rep.window_s
    assert rep.flown_energy_j == pytest.approx(float(log.energy.at(t1) - log.energy.at(t0)), rel=1e-12)
    assert rep.energy_compared_j == plan.uav("a").energy_j
    assert rep.sources["energy"].startswith("mock meter") and rep.sources["data"].startswith("mock stream")
    assert {leg.data_source for leg in rep.legs if leg.q_bits > 0} == {"proc_mbit"}
    # the model is a cross-check of the meter (the synthetic meter is eq. 7 too)
    assert rep.model_energy_j == pytest.approx(rep.flown_energy_j, rel=5e-3)


def leg_bounds(plan, log: FlightLog, t0: float, t1: float, dt: float = 0.01) -> tuple[float, float]:
    """(lower, upper) bound of the bits any schedule processes between t0 and t1 on this track: on board
    f_U/C_U all the time plus, for the lower one, transmitting to the best GBS all the time while it processes
    min(R, f_g/C_U) (a feasible schedule); for the upper one, everything the channel carries."""
    p = plan.params
    ts = np.arange(t0, t1, dt) + dt / 2
    r, _ = best_gbs_rate(log.position_at(ts), plan.scenario.gbs_xy, p)
    lower = float(np.sum(p.uav_bits_per_s_max + np.minimum(r, p.gbs_bits_per_s_max)) * dt)
    upper = float(np.sum(p.uav_bits_per_s_max + r) * dt)
    return lower, upper


def test_a_real_vehicle_leg_is_late_only_where_the_flown_track_cannot_carry_its_data(plan):
    from dataclasses import replace

    log = as_real_vehicle(synthetic_log(plan, "a"))
    first = uav_report(plan, plan.uav("a"), log, Tolerances(), status="completed")
    legs = {f"{l.from_id}->{l.to_id}": l for l in first.legs}
    bounds = {k: leg_bounds(plan, log, *l.time_s) for k, l in legs.items() if l.q_bits > 0}
    # p1 and p3: half what even a simple schedule processes on their legs; p2: twice what the channel carries
    q = {"p1": 0.5 * bounds["p1->p2"][0], "p2": 2.0 * bounds["p2->p3"][1], "p3": 0.5 * bounds["p3->sF"][0]}
    sc = plan.scenario
    scenario = replace(sc, cruise_points=tuple(replace(c, q_mbit=q[c.id] / 1e6) if c.id in q else c
                                               for c in sc.cruise_points))
    heavy = straight_plan(scenario)
    rep = uav_report(heavy, heavy.uav("a"), log, Tolerances(), status="completed")
    status = {f"{l.from_id}->{l.to_id}": l for l in rep.legs}
    assert [l.status for l in rep.legs] == ["ok", "ok", "data late: track", "ok"]
    assert all(l.data_source == "best schedule" for l in rep.legs if l.q_bits > 0)
    late = status["p2->p3"]
    lo, hi = bounds["p2->p3"]
    assert lo * 0.995 <= late.processed_bits <= hi * 1.005   # the best schedule lies between the two bounds
    assert status["p1->p2"].processed_bits == pytest.approx(q["p1"])
    assert "data processed before the next point" in {c.name for c in rep.failed_checks}
    text = format_report(FlightReport("hand-made", [rep], Tolerances()))
    assert "data late: scheduling" not in text
    assert "vehicle battery (its own model)" in text and "propulsion model on flown track" in text
    assert "best schedule along flown track" in text


def test_library_code_never_imports_the_command_line():
    """DESIGN.md: only ebtas_mav/cli imports ebtas_mav.cli (absolute or relative imports, anywhere in a file)."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    offenders = []
    for pkg in ("ebtas_mav", "mission_export", "sitl_mock"):
        for f in (root / pkg).rglob("*.py"):
            if f.is_relative_to(root / "ebtas_mav" / "cli"):
                continue
            for node in ast.walk(ast.parse(f.read_text())):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom):
                    mod = node.module or ""
                    if node.level:  # resolve a relative import against the file's package
                        base = f.relative_to(root).parent.parts[: len(f.relative_to(root).parent.parts)
                                                                 - (node.level - 1)]
                        mod = ".".join([*base, mod] if mod else base)
                    names = [mod] + [f"{mod}.{a.name}" for a in node.names]
                if any(n == "ebtas_mav.cli" or n.startswith("ebtas_mav.cli.") for n in names):
                    offenders.append(f"{f.relative_to(root)}:{node.lineno}")
    assert not offenders
