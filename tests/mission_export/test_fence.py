"""No-fly zones on the mission side: the .plan geofence, the MAVLink fence upload to the mock and the
report's breach check."""
from __future__ import annotations

import json

import numpy as np
import pymap3d
import pytest

from ebtas_mav.scenario import scenario_from_dict
from mission_export.gcs.fence import FENCE_POLYGON_VERTEX_EXCLUSION, fence_items, fence_polygons_from_items
from mission_export.gcs.mission import MissionUploadError
from mission_export.gcs.vehicle import VehicleLink
from mission_export.qgc_plan import no_fly_fence_polygons, read_plan_document, write_plan_file
from mission_export.report import no_fly_check
from mission_export.telemetry import FlightLog, Series
from sitl_mock import MockVehicle, VehicleConfig

ORIGIN = {"lat": 47.397742, "lon": 8.545594, "alt_m": 488.0}


def zone_scenario():
    return scenario_from_dict({
        "name": "fence", "origin": ORIGIN,
        "cruise_points": [{"id": "p1", "east_m": 100.0, "north_m": 500.0, "q_mbit": 50.0},
                          {"id": "p2", "east_m": 900.0, "north_m": 500.0, "q_mbit": 50.0}],
        "gbs": [{"id": "g1", "east_m": 500.0, "north_m": 900.0}],
        "uavs": [{"id": "a", "start": [0.0, 0.0], "end": [1000.0, 0.0]}],
        "no_fly": [{"id": "tower", "polygon": [[400, 400], [600, 400], [600, 600], [400, 600]], "margin_m": 20},
                   {"id": "wedge", "polygon": [[700, 100], [800, 100], [750, 200]]}]})


def test_fence_polygons_are_the_zones_in_wgs84():
    s = zone_scenario()
    polys = no_fly_fence_polygons(s)
    assert [len(p) for p in polys] == [4, 3]
    for zone, poly in zip(s.no_fly, polys):
        lat, lon = np.array(poly).T
        e, n, _ = pymap3d.geodetic2enu(lat, lon, np.full(len(lat), 488.0), ORIGIN["lat"], ORIGIN["lon"], 488.0)
        # on the tangent plane up to the earth's curvature (< 1 cm over 1 km)
        assert np.allclose(np.column_stack([e, n]), np.array(zone.polygon), atol=0.05)


def test_plan_file_writes_exclusion_polygons_as_qgc_does(tmp_path):
    from mission_export.items import MissionItem

    home = MissionItem(0, 0, 16, 1, 1, 0.0, 0.0, 0.0, 0.0, 47.397742, 8.545594, 488.0)
    take = MissionItem(1, 3, 22, 0, 1, 0.0, 0.0, 0.0, 0.0, 47.397742, 8.545594, 100.0)
    polys = no_fly_fence_polygons(zone_scenario())
    inclusion = [(47.39, 8.54), (47.39, 8.56), (47.41, 8.56), (47.41, 8.54)]
    path = write_plan_file([home, take], tmp_path / "a.plan", fence_polygons=[inclusion], exclusion_polygons=polys)
    raw = json.loads(path.read_text())
    fence = raw["geoFence"]
    assert fence["version"] == 2 and fence["circles"] == []
    assert [p["inclusion"] for p in fence["polygons"]] == [True, False, False]
    assert all(p["version"] == 1 for p in fence["polygons"])
    assert fence["polygons"][1]["polygon"] == [list(v) for v in polys[0]]
    doc = read_plan_document(path)
    assert doc.fence_polygons == [inclusion]
    assert doc.fence_exclusions == polys


def test_fence_items_follow_the_mavlink_fence_protocol():
    polys = no_fly_fence_polygons(zone_scenario())
    items = fence_items(polys)
    assert [it.seq for it in items] == list(range(7))
    assert {it.command for it in items} == {FENCE_POLYGON_VERTEX_EXCLUSION} == {5002}
    assert [it.param1 for it in items] == [4.0] * 4 + [3.0] * 3
    with pytest.raises(ValueError, match="at least 3"):
        fence_items([[(47.0, 8.0), (47.1, 8.0)]])


@pytest.mark.timeout(60)
def test_fence_read_back_from_the_mock_equals_the_uploaded_one():
    polys = no_fly_fence_polygons(zone_scenario())
    with MockVehicle(VehicleConfig(port=0)) as vehicle, VehicleLink(vehicle.address, name="a") as link:
        link.wait_heartbeat()
        assert link.upload_fence(polys) is True
        stored = vehicle.missions.lists[1]
        assert [it.command for it in stored] == [5002] * 7 and vehicle.missions.mission == ()
        back = link.verify_fence(polys)
        got = fence_polygons_from_items(back)
        assert [len(p) for p in got] == [4, 3]
        # equal at the wire's resolution (1e-7 degrees as int32: about 1 cm)
        assert np.array_equal(np.round(np.array(got[0]) * 1e7), np.round(np.array(polys[0]) * 1e7))
        assert np.array_equal(np.round(np.array(got[1]) * 1e7), np.round(np.array(polys[1]) * 1e7))
        # the fence list refuses a mission command
        from mission_export.gcs.mission import WireItem  # noqa: F401

        class Waypoint:
            seq, frame, command, current, autocontinue = 0, 0, 16, 0, 1
            param1 = param2 = param3 = param4 = 0.0
            x, y, z = 47.4, 8.5, 100.0

        with pytest.raises(MissionUploadError, match="UNSUPPORTED"):
            link.upload_mission([Waypoint()], mission_type=1)
        assert len(vehicle.missions.lists[1]) == 7          # the failed upload left the fence in place
        # a different fence on the vehicle fails verification, naming the item
        other = [list(polys[0]), [(lat + 1e-5, lon) for lat, lon in polys[1]]]
        with pytest.raises(MissionUploadError, match="fence item 4"):
            link.verify_fence(other)


def track_log(xy: np.ndarray, dt: float = 0.5) -> FlightLog:
    t = np.arange(len(xy)) * dt
    return FlightLog(path=None, system_id=1, t_s=t, east_m=xy[:, 0], north_m=xy[:, 1], up_m=np.full(len(t), 100.0),
                     speed_mps=np.full(len(t), 10.0), energy=Series(t, np.zeros(len(t))), named={},
                     items_reached=[], armed=Series(t[:1], np.ones(1)), landed_state=Series(t[:1], np.ones(1)),
                     message_count=len(t))


def test_report_flags_a_track_through_a_zone():
    s = zone_scenario()
    x = np.linspace(0, 1000, 201)
    through = track_log(np.column_stack([x, np.full_like(x, 500.0)]))    # straight across "tower"
    check = no_fly_check(s, through, "a", window_s=(10.0, 90.0))
    assert not check.ok and check.name == "no-fly zones kept out"
    assert "UAV a" in check.detail and "'tower'" in check.detail and "'wedge'" not in check.detail
    first = int(np.argmax((x > 400) & (x < 600)))
    assert f"t = {through.t_s[first]:.1f} s" in check.detail and "up to 100.0 m deep" in check.detail
    around = track_log(np.column_stack([x, np.full_like(x, 640.0)]))      # 40 m north of it: clear
    ok = no_fly_check(s, around, "a")
    assert ok.ok and "closest 40.0 m from zone 'tower'" in ok.detail
    # inside the margin only is not a breach: the fence holds the polygon itself
    assert no_fly_check(s, track_log(np.column_stack([x, np.full_like(x, 610.0)])), "a").ok


def test_uav_report_carries_the_breach_check():
    from mission_export.report import Tolerances, uav_report
    from ebtas_mav.plan import FleetPlan, SegmentPlan, UavPlan

    s = zone_scenario()
    wp = np.array([[0.0, 0.0], [100.0, 500.0], [900.0, 500.0], [1000.0, 0.0]])
    segs = []
    for k, (a, b) in enumerate([("sI", "p1"), ("p1", "p2"), ("p2", "sF")]):
        w = wp[k:k + 2]
        d = np.array([np.linalg.norm(w[1] - w[0]) / 10.0])
        segs.append(SegmentPlan(from_id=a, to_id=b, q_bits=0.0, processed_bits=0.0, hover_s=0.0,
                                duration_s=float(d.sum()), energy_j=1.0, energy_breakdown_j={"flight": 1.0},
                                waypoints=w, durations=d, bits_onboard=np.zeros(1), bits_offloaded=np.zeros(1),
                                airtime_s=np.zeros((1, 0)), gbs_ids=()))
    up = UavPlan(id="a", route=("sI", "p1", "p2", "sF"), segments=tuple(segs), time_s=sum(x.duration_s for x in segs),
                 energy_j=3.0, energy_breakdown_j={"flight": 3.0}, distance_m=0.0, straight_distance_m=0.0,
                 bits_onboard=0.0, bits_offloaded=0.0)
    plan = FleetPlan(strategy="test", seed=0, scenario=s, uavs=(up,), objective=0.0, info={})
    t = np.arange(0, 200, 0.5)
    dense = np.vstack([np.linspace(wp[k], wp[k + 1], 100, endpoint=False) for k in range(3)])
    log = track_log(dense[np.linspace(0, len(dense) - 1, len(t)).astype(int)])
    rep = uav_report(plan, up, log, Tolerances(), status="completed")
    names = {c.name: c for c in rep.checks}
    assert "no-fly zones kept out" in names and not names["no-fly zones kept out"].ok
    assert "'tower'" in names["no-fly zones kept out"].detail


@pytest.mark.timeout(180)
def test_a_zoned_plan_flown_on_the_mock_stays_out_and_keeps_its_fence(tmp_path):
    """Plan around a zone, export, upload the fence, fly on the mock (ArduPilot navigation model): the report's
    check passes, an independent shapely check of every flown sample agrees, and the fence read back after the
    flight is the one uploaded."""
    import shapely
    from shapely.geometry import Polygon

    from ebtas_mav.planner import PlannerOptions, plan_fleet
    from mission_export.export import build_missions
    from mission_export.gcs.flight import FlightOptions, fly_fleet
    from mission_export.report import build_report
    from mission_export.telemetry import read_flight_log
    from sitl_mock.fleet import MockFleet

    s = zone_scenario()
    plan = plan_fleet(s, "ebtas", workers=1, options=PlannerOptions(outer_loop=False))
    missions = {k: m.items for k, m in build_missions(plan).items()}
    fence = no_fly_fence_polygons(s)
    speedup = 100.0
    with MockFleet(1, base_port=0, scenario=s, speedup=speedup) as fleet:
        with VehicleLink(fleet.addresses[0], name="a") as link:
            link.wait_heartbeat()
            assert link.fence.download() == []
        # fly_fleet uploads the fence with the mission and reads it back (as ebtas fly does for a zoned plan)
        outcomes = fly_fleet(missions, {"a": fleet.addresses[0]}, tmp_path, FlightOptions(speedup=speedup),
                             {u.id: u.time_s + 200 for u in plan.uavs}, fences={"a": fence})
        assert [o.status for o in outcomes] == ["completed"], [o.error for o in outcomes]
        with VehicleLink(fleet.addresses[0], name="a") as link:
            link.wait_heartbeat()
            assert fence_polygons_from_items(link.verify_fence(fence)) == [
                [(round(a * 1e7) / 1e7, round(b * 1e7) / 1e7) for a, b in p] for p in fence]
    # the exported .plan carries the zones as exclusion polygons (QGC's geoFence), beside the inclusion fence
    import json

    from mission_export.export import export_plan
    export_plan(plan, tmp_path / "export", formats=("plan",))
    polygons = json.loads((tmp_path / "export" / "uav-a.plan").read_text())["geoFence"]["polygons"]
    excluded = [p["polygon"] for p in polygons if not p["inclusion"]]
    assert [[tuple(v) for v in p] for p in excluded] == [[tuple(v) for v in p] for p in fence]
    report, logs = build_report(plan, tmp_path, outcomes)
    check = next(c for c in report.uav("a").checks if c.name == "no-fly zones kept out")
    assert check.ok, check.detail
    log = read_flight_log(tmp_path / "uav-a.tlog", plan.origin)
    assert len(log.t_s) > 100
    pts = shapely.points(log.xy)
    for zone in s.no_fly:
        assert not np.any(shapely.contains(Polygon(zone.polygon), pts)), zone.id
    # the flown track passes the tower, not through it (it was on the straight line p1 -> p2)
    tower = Polygon(s.no_fly[0].polygon)
    assert float(np.min(shapely.distance(tower, pts))) > 0.0
