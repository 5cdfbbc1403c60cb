"""A plan for a PX4 vehicle, exported, uploaded and flown as PX4 takes it, against the mock's PX4 flavour (which
behaves as PX4 1.15.4 SITL does, ../shared/px4-sitl/README.md): no spline items, seq 0 a real mission item (the
home row of the .waypoints is not sent), the parameters in PX4's own names, QGroundControl's parameter file."""
from __future__ import annotations

import dataclasses
import json

import pytest

from ebtas_mav.handmade import small_scenario, straight_plan
from ebtas_mav.vehicle import VehicleProfile
from ebtas_mav.vehicle.commands import (DO_CHANGE_SPEED, FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_SPLINE_WAYPOINT, NAV_TAKEOFF,
                                        NAV_WAYPOINT)
from mission_export.errors import ExportError
from mission_export.export import ExportOptions, build_missions, export_plan
from mission_export.gcs.flight import FlightOptions, fly_fleet
from mission_export.gcs.mission import MissionUploadError
from mission_export.gcs.params import prepare_vehicle
from mission_export.gcs.vehicle import VehicleLink
from mission_export.param_file import read_param_file
from mission_export.qgc_wpl import read_waypoints
from mission_export.report import build_report
from sitl_mock import MockFleet
from sitl_mock.fleet import MockFleetProcess
from sitl_mock.param_vehicle import ParamOnlyVehicle

pytestmark = pytest.mark.timeout(120)
SPEEDUP = 100.0


@pytest.fixture(scope="module")
def px4_plan():
    scenario = small_scenario(scale=8.0)
    return straight_plan(dataclasses.replace(scenario, vehicle=VehicleProfile(autopilot="px4")))


@pytest.fixture(scope="module")
def ardupilot_plan():
    return straight_plan(small_scenario(scale=8.0))


def test_a_px4_plan_is_written_in_items_and_files_px4_takes(px4_plan, tmp_path):
    written = {p.name for p in export_plan(px4_plan, tmp_path)}
    assert written == {f"uav-{u}.{ext}" for u in ("a", "b") for ext in ("waypoints", "params", "plan")}
    for u in ("a", "b"):
        items = read_waypoints(tmp_path / f"uav-{u}.waypoints")
        assert NAV_SPLINE_WAYPOINT not in {it.command for it in items} and NAV_WAYPOINT in {it.command for it in items}
        params = read_param_file(tmp_path / f"uav-{u}.params")
        assert set(params) == set(VehicleProfile(autopilot="px4").parameters())     # PX4's names only
        lines = [l for l in (tmp_path / f"uav-{u}.params").read_text().splitlines() if not l.startswith("#")]
        assert all(len(l.split("\t")) == 5 and l.split("\t")[4] == "9" for l in lines)   # QGC: id, comp, name, value, REAL32
        assert json.loads((tmp_path / f"uav-{u}.plan").read_text())["mission"]["firmwareType"] == 12
    with pytest.raises(ExportError, match="PX4.*no spline"):
        ExportOptions(firmware="px4", waypoint_kind="spline")
    with pytest.raises(ExportError, match=r"\.parm file is Mission Planner's"):
        export_plan(px4_plan, tmp_path / "parm", formats=("waypoints", "parm"))


def test_the_px4_mock_refuses_spline_items_and_keeps_its_mission(px4_plan, ardupilot_plan):
    plain = build_missions(px4_plan)["a"].items
    spline = build_missions(ardupilot_plan)["a"].items
    first_spline = next(it.seq for it in spline if it.command == NAV_SPLINE_WAYPOINT)
    with MockFleet(1, base_port=0, speedup=SPEEDUP, autopilot="px4") as fleet, \
            VehicleLink(fleet.addresses[0], name="a") as link:
        ident = link.wait_heartbeat(5)
        from mission_export.gcs.mission import mission_for_vehicle
        kept = mission_for_vehicle(plain, ident)
        link.upload_mission(kept)
        with pytest.raises(MissionUploadError, match=rf"item {first_spline - 1}\b.*UNSUPPORTED"):
            link.upload_mission(mission_for_vehicle(spline, ident))
        assert [w.command for w in link.download_mission()] == [it.command for it in kept]
        # a DO_CHANGE_SPEED PX4 takes only in MAV_FRAME_MISSION (2); in frame 6 it refuses the mission
        speed = next(k for k, it in enumerate(kept) if it.command == DO_CHANGE_SPEED)
        framed = list(kept)
        framed[speed] = dataclasses.replace(kept[speed], frame=FRAME_GLOBAL_RELATIVE_ALT_INT)
        with pytest.raises(MissionUploadError, match=rf"item {speed}\b.*UNSUPPORTED"):
            link.upload_mission(framed)
        assert [w.frame for w in link.download_mission()] == [it.frame for it in kept]


@pytest.mark.parametrize("client", ["pymavlink", "mavsdk"])
def test_both_clients_fly_a_px4_plan_as_px4_numbers_it(px4_plan, tmp_path, client):
    missions = {k: m.items for k, m in build_missions(px4_plan).items()}
    # the vehicles in a process of their own, as ebtas fly runs them (MAVSDK's threads and in-process mocks
    # compete for one interpreter)
    with MockFleetProcess(len(px4_plan.uavs), scenario=px4_plan.scenario, speedup=SPEEDUP, autopilot="px4",
                          nav_model="point-mass") as fleet:
        addresses = dict(zip([u.id for u in px4_plan.scenario.uavs], fleet.addresses))
        outcomes = fly_fleet(missions, addresses, tmp_path, FlightOptions(client=client, speedup=SPEEDUP),
                             {u.id: u.time_s + 200 for u in px4_plan.uavs})
        assert [o.status for o in outcomes] == ["completed", "completed"], [o.error for o in outcomes]
        for uav_id, items in missions.items():
            with VehicleLink(addresses[uav_id], name=uav_id) as link:
                link.wait_heartbeat(5)
                stored = link.download_mission()
            assert len(stored) == len(items) - 1                       # the home row was not sent
            assert stored[0].command == NAV_TAKEOFF and [s.seq for s in stored] == list(range(len(stored)))
            assert all(s.frame == FRAME_GLOBAL_RELATIVE_ALT_INT for s in stored if s.command == NAV_WAYPOINT)
    assert all(o.items_total == len(missions[o.uav_id]) - 1 for o in outcomes)
    assert build_report(px4_plan, tmp_path, outcomes)[0].ok


def test_set_params_sends_a_px4_vehicle_px4_names_even_beside_an_ardupilot_file(ardupilot_plan, tmp_path):
    export_plan(ardupilot_plan, tmp_path)                              # uav-a.parm: WPNAV_SPEED, ANGLE_MAX, ...
    assert "WPNAV_SPEED" in read_param_file(tmp_path / "uav-a.parm")
    vehicle = ParamOnlyVehicle(VehicleProfile(autopilot="px4", angle_max_cdeg=3000))
    try:
        plan_profile = ardupilot_plan.scenario.vehicle
        result = prepare_vehicle("a", vehicle.address, plan_profile, build_missions(ardupilot_plan)["a"].items,
                                 plandir=tmp_path, set_params=True)
        assert set(result.set_values) == set(VehicleProfile(autopilot="px4").parameters())
        assert vehicle.service.values["MPC_TILTMAX_AIR"] == pytest.approx(plan_profile.angle_max_cdeg / 100)
        assert "WPNAV_SPEED" not in vehicle.service.values
    finally:
        vehicle.close()


def test_plan_for_px4_from_the_command_line(tmp_path):
    """``scenario new --autopilot px4`` writes PX4's default vehicle; ``ebtas plan --autopilot px4`` plans an
    ArduPilot scenario for it: the planner keeps to what that vehicle holds, the flyable figures are the PX4
    model's, the files are PX4's."""
    from ebtas_mav.cli import main
    from ebtas_mav.plan import load_plan
    from ebtas_mav.scenario import load_scenario

    scenario_file = tmp_path / "s.toml"
    assert main(["scenario", "new", "--preset", "random", "--points", "4", "--uavs", "1", "--map-m", "800",
                 "--autopilot", "px4", "-o", str(scenario_file)]) == 0
    written = load_scenario(scenario_file)
    assert written.vehicle == VehicleProfile.for_autopilot("px4", battery_wh=written.vehicle.battery_wh)
    assert written.params.v_max_mps == pytest.approx(written.vehicle.hold_speed_mps) and \
        written.params.v_max_mps < 10.0                             # 45 deg tilt: PX4's SIH quad holds 9.65 m/s
    ardupilot_file = tmp_path / "a.toml"
    assert main(["scenario", "new", "--preset", "random", "--points", "4", "--uavs", "1", "--map-m", "800",
                 "-o", str(ardupilot_file)]) == 0
    out = tmp_path / "plan"
    assert main(["plan", str(ardupilot_file), "--autopilot", "px4", "--out", str(out), "--workers", "1",
                 "--no-plots"]) == 0
    plan = load_plan(out)
    assert plan.scenario.vehicle.autopilot == "px4" and plan.params.v_max_mps < 10.0
    assert plan.flyable.model.startswith("ebtas_mav.vehicle.px4") and plan.flyable.waypoints == "waypoint"
    assert (out / "uav-a.params").exists() and not (out / "uav-a.parm").exists()
    speeds = [it.param2 for it in read_waypoints(out / "uav-a.waypoints") if it.command == 178]
    assert 0 < min(speeds) and max(speeds) <= plan.params.v_max_mps + 1e-9       # capped at what PX4 holds


def test_px4_parameters_set_the_climb_and_descent_speeds_px4_flies_a_mission_at_cap_first():
    """PX4 climbs and descends in a mission at MPC_Z_V_AUTO_UP / _DN (MPC_TKO_SPEED near the ground), and
    MPC_Z_VEL_MAX_UP / _DN only cap them; it lowers an auto speed above a new cap to it and saves that, so each
    cap is set before the speeds it caps, and reading a vehicle back takes the auto speed."""
    params = VehicleProfile(autopilot="px4", wpnav_speed_up_cms=500.0, wpnav_speed_dn_cms=200.0).parameters()
    assert (params["MPC_Z_V_AUTO_UP"], params["MPC_TKO_SPEED"], params["MPC_Z_V_AUTO_DN"]) == (5.0, 5.0, 2.0)
    names = list(params)
    assert names.index("MPC_Z_VEL_MAX_UP") < min(names.index("MPC_TKO_SPEED"), names.index("MPC_Z_V_AUTO_UP"))
    assert names.index("MPC_Z_VEL_MAX_DN") < names.index("MPC_Z_V_AUTO_DN")
    assert names.index("MPC_XY_VEL_MAX") < names.index("MPC_XY_CRUISE")
    flown = VehicleProfile.from_parameters({**params, "MPC_Z_VEL_MAX_UP": 8.0, "MPC_Z_VEL_MAX_DN": 4.0},
                                           autopilot="px4")
    assert (flown.wpnav_speed_up_cms, flown.wpnav_speed_dn_cms) == (500.0, 200.0)


def test_a_vehicle_that_refuses_the_mission_still_counts_the_messages_it_sent(ardupilot_plan, tmp_path):
    """A failed vehicle's outcome says how much it was heard (the spline mission PX4 refuses: 'failed', yet a
    vehicle that answered), not 0 messages."""
    missions = {k: m.items for k, m in build_missions(ardupilot_plan).items() if k == "a"}
    with MockFleet(1, base_port=0, speedup=SPEEDUP, autopilot="px4") as fleet:
        (outcome,) = fly_fleet(missions, {"a": fleet.addresses[0]}, tmp_path, FlightOptions(speedup=SPEEDUP),
                               {"a": 100.0})
    assert outcome.status == "failed" and "UNSUPPORTED" in outcome.error
    assert outcome.messages > 0
