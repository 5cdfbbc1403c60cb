"""build_missions / export_plan end to end, with property tests on random plans, the CSV / GeoJSON
track files and the ``ebtas export`` / ``ebtas mission show`` commands."""
import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ebtas_mav.plan import save_plan
from mission_export.export import ExportOptions, build_missions, export_plan
from ebtas_mav.geodesy import geodetic_to_horizontal
from ebtas_mav.vehicle.commands import DO_CHANGE_SPEED, NAV_LAND, NAV_SPLINE_WAYPOINT, NAV_WAYPOINT
from mission_export.qgc_wpl import read_waypoints
from mission_export.timing import mission_timing

from ebtas_mav.handmade import synthetic_plan


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points p (k, 2) to the segment a-b."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-300), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def _mission_polyline(items, origin, start_xy):
    nav = [it for it in items[2:] if it.command in (NAV_WAYPOINT, NAV_SPLINE_WAYPOINT, NAV_LAND)]
    xy = geodetic_to_horizontal([it.x for it in nav], [it.y for it in nav], origin)
    return nav, np.vstack([np.asarray(start_xy, float).reshape(1, 2), xy])


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), points=st.integers(2, 9), uavs=st.integers(1, 3),
       tolerance=st.sampled_from([0.5, 2.0, 5.0]), threshold=st.sampled_from([0.25, 0.5, 1.0]),
       end=st.sampled_from(["land", "rtl"]))
def test_properties_on_random_plans(seed, points, uavs, tolerance, threshold, end):
    uavs = min(uavs, points)
    plan = synthetic_plan(seed, points=points, uavs=uavs)
    options = ExportOptions(tolerance_m=tolerance, speed_threshold_mps=threshold, end_action=end)
    check_mission_properties(plan, build_missions(plan, options), tolerance)


@pytest.mark.slow
def test_properties_on_a_plan_from_the_real_planner():
    from ebtas_mav.generate import random_scenario
    from ebtas_mav.planner import plan_fleet

    plan = plan_fleet(random_scenario(4, 1, 0, map_m=800.0), workers=1)
    for tolerance in (0.5, 2.0):
        check_mission_properties(plan, build_missions(plan, ExportOptions(tolerance_m=tolerance)), tolerance)


def check_mission_properties(plan, missions, tolerance):
    """The properties of an export: cruise points in plan order, speeds in (0, V_max], kinematic time within 2 % of
    the plan (overall and per leg), the mission path within ``tolerance`` of the optimised one."""
    v_max = plan.params.v_max_mps
    for u in plan.uavs:
        m = missions[u.id]
        uav = plan.scenario.uav(u.id)
        nav, poly = _mission_polyline(m.items, plan.origin, uav.start)

        # 1. every cruise point is visited, in plan order, and the mission ends over the end point
        cruise = np.array([plan.scenario.point(p).xy for p in u.points]).reshape(-1, 2)
        hits = [k for k in range(1, len(poly)) if len(cruise) and
                np.min(np.linalg.norm(cruise - poly[k], axis=1)) < 1e-6]
        visited = [u.points[int(np.argmin(np.linalg.norm(cruise - poly[k], axis=1)))] for k in hits]
        assert visited == list(u.points)
        assert np.linalg.norm(poly[-1] - np.asarray(uav.end)) < 1e-6

        # 2. every DO_CHANGE_SPEED is in (0, V_max]
        speeds = [it.param2 for it in m.items if it.command == DO_CHANGE_SPEED]
        assert speeds and all(0 < s <= v_max for s in speeds)

        # 3. kinematic flight time at the commanded speeds within 2 % of the planned time (hover times are whole
        #    seconds here, so the ArduPilot rounding adds nothing)
        timing = mission_timing(m.items)
        assert abs(timing.flight_time_s - u.time_s) <= 0.02 * u.time_s
        #    ... and every leg within 2 % too: arrival over each route node vs the plan's cumulative times
        arrival = {s.seq: s.arrival_s for s in timing.steps}  # arrival over the node, before its hold
        node_seq = [nav[k - 1].seq for k in hits] + [nav[-1].seq]
        node_times = np.array([0.0] + [arrival[s] for s in node_seq])
        planned = np.cumsum([0.0] + [s.hover_s + s.duration_s for s in u.segments])
        legs, plan_legs = np.diff(node_times), np.diff(planned)
        assert np.all(np.abs(legs - plan_legs) <= 0.02 * plan_legs + 1e-6)

        # 4. the simplified path stays within the tolerance of the optimised one
        for seg in u.segments:
            wp = seg.waypoints
            dist = np.min([_point_segment_distance(wp, poly[k], poly[k + 1]) for k in range(len(poly) - 1)], axis=0)
            assert np.max(dist) <= tolerance + 1e-3


def test_fractional_hover_rounds_up_and_says_so_in_time():
    plan = synthetic_plan(7, points=5, uavs=1, whole_second_hover=False)
    (u,) = plan.uavs
    (m,) = build_missions(plan).values()
    extra = sum(math.ceil(s.hover_s) - s.hover_s for s in u.segments)
    assert math.isclose(mission_timing(m.items).flight_time_s, u.time_s + extra, rel_tol=1e-6)
    (exact,) = build_missions(plan, ExportOptions(whole_second_holds=False)).values()
    assert math.isclose(mission_timing(exact.items).flight_time_s, u.time_s, rel_tol=1e-6)


def test_export_plan_writes_every_format_atomically(tmp_path):
    plan = synthetic_plan(3, points=6, uavs=2)
    paths = export_plan(plan, tmp_path / "out", formats=("waypoints", "plan", "geojson", "csv"))
    names = sorted(p.name for p in paths)
    assert names == sorted(f"uav-{u.id}.{ext}" for u in plan.uavs for ext in ("waypoints", "plan", "geojson", "csv"))
    assert not [p for p in (tmp_path / "out").iterdir() if p.name.endswith(".tmp")]
    missions = build_missions(plan)
    for u in plan.uavs:
        m = missions[u.id]
        assert read_waypoints(tmp_path / "out" / f"uav-{u.id}.waypoints") == m.items
        rows = list(csv.DictReader((tmp_path / "out" / f"uav-{u.id}.csv").open()))
        assert len(rows) == len(m.timed_path.xy)
        xy = np.array([[float(r["east_m"]), float(r["north_m"])] for r in rows])
        ll = geodetic_to_horizontal([float(r["lat_deg"]) for r in rows], [float(r["lon_deg"]) for r in rows],
                                    plan.origin)
        assert np.allclose(xy, m.timed_path.xy) and np.allclose(ll, xy, atol=1e-6)
        assert [r["node_id"] for r in rows if r["node_id"]] == list(u.route)
        assert math.isclose(float(rows[-1]["planned_arrival_s"]) + float(rows[-1]["hold_s"]), u.time_s)
        gj = json.loads((tmp_path / "out" / f"uav-{u.id}.geojson").read_text())
        line = gj["features"][0]
        assert gj["type"] == "FeatureCollection" and line["geometry"]["type"] == "LineString"
        coords = np.array(line["geometry"]["coordinates"])
        assert np.allclose(geodetic_to_horizontal(coords[:, 1], coords[:, 0], plan.origin), xy, atol=1e-6)
        assert len(gj["features"]) == 1 + len(rows)


def test_unknown_format_is_a_clear_error(tmp_path):
    from mission_export.errors import ExportError

    with pytest.raises(ExportError, match="unknown export format 'kml'"):
        export_plan(synthetic_plan(1, points=2, uavs=1), tmp_path, formats=("kml",))


def _ebtas(*args):
    return subprocess.run([sys.executable, "-m", "ebtas_mav.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=120)


def test_cli_export_and_mission_show(tmp_path):
    plan = synthetic_plan(9, points=4, uavs=2)
    save_plan(plan, tmp_path / "plan.json")
    proc = _ebtas("export", tmp_path / "plan.json", "--format", "waypoints,plan", "--format", "geojson", "--out",
                  tmp_path / "m")
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in (tmp_path / "m").iterdir()) == sorted(
        f"uav-{u.id}.{e}" for u in plan.uavs for e in ("waypoints", "parm", "plan", "geojson"))
    missions = build_missions(plan)
    u = plan.uavs[0]
    for ext in ("waypoints", "plan"):
        proc = _ebtas("mission", "show", tmp_path / "m" / f"uav-{u.id}.{ext}", "--json")
        assert proc.returncode == 0, proc.stderr
        summary = json.loads(proc.stdout)
        timing = mission_timing(missions[u.id].items)
        assert summary["n_items"] == len(missions[u.id].items)
        assert math.isclose(summary["flight_time_s"], timing.flight_time_s, rel_tol=1e-9)
        assert math.isclose(summary["length_m"], timing.length_m, rel_tol=1e-9)
        assert [s["speed_mps"] for s in summary["speed_profile"]] == [v for _, v in timing.speed_profile]
    proc = _ebtas("mission", "show", tmp_path / "m" / f"uav-{u.id}.waypoints")
    assert proc.returncode == 0 and "flight time at the commanded speeds" in proc.stdout
    assert "speed profile:" in proc.stdout and "TAKEOFF" in proc.stdout and "LAND" in proc.stdout
    proc = _ebtas("export", tmp_path / "missing.json", "--out", tmp_path / "x")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "no such plan file" in proc.stderr
