"""The MAVSDK client puts a PX4 vehicle in MISSION_REQUEST_INT mode before its first upload (a PX4 SITL at 5x
toggles between its legacy and int requests at every MAV_MISSION_UNSUPPORTED MAVSDK answers to a legacy one and
gives the upload up): the relay's MISSION_REQUEST_INT goes out once, before MAVSDK's MISSION_COUNT, to PX4 only,
and the upload still succeeds."""
from __future__ import annotations

import pytest

from ebtas_mav.handmade import small_scenario, straight_plan
from mission_export.export import ExportOptions, build_missions
from mission_export.gcs.flight import mission_for_vehicle
from mission_export.gcs.mavsdk_client import MavsdkVehicle
from sitl_mock.fleet import MockFleet

pytestmark = pytest.mark.timeout(90)


def _upload_twice(autopilot: str):
    """Upload a mission twice through MAVSDK to a mock of ``autopilot``; the relay's own messages to the vehicle
    and the vehicle's-side order of the first MISSION_REQUEST_INT / MISSION_COUNT, as (kind, who) rows."""
    plan = straight_plan(small_scenario(scale=2.0))
    items = list(build_missions(plan, ExportOptions().for_autopilot(autopilot))["a"].items)
    events: list[tuple[str, str]] = []
    with MockFleet(1, base_port=0, scenario=plan.scenario, speedup=50, autopilot=autopilot) as fleet:
        with MavsdkVehicle(fleet.addresses[0], name="a") as v:
            ident = v.wait_heartbeat(8)
            relay = v._relay
            own, forward = relay.send_to_vehicle, relay._to_vehicle

            def send_own(method, *args):
                events.append((method, "relay"))
                return own(method, *args)

            def to_vehicle(data):
                if len(data) > 9 and data[0] == 0xFD and int.from_bytes(data[7:10], "little") == 44:
                    events.append(("MISSION_COUNT", "mavsdk"))
                return forward(data)

            relay.send_to_vehicle, relay._to_vehicle = send_own, to_vehicle
            flown = mission_for_vehicle(items, ident)
            assert v.upload_mission(flown)
            assert v.upload_mission(flown)
            v.verify_mission(flown)
    return events


def test_a_px4_vehicle_is_put_in_int_mode_once_before_the_first_upload():
    events = _upload_twice("px4")
    requests = [k for k, (kind, who) in enumerate(events) if kind == "mission_request_int_send"]
    counts = [k for k, (kind, who) in enumerate(events) if kind == "MISSION_COUNT"]
    assert len(requests) == 2 and len(counts) >= 2          # sent twice against loss, before the first upload only
    assert max(requests) < min(counts)


def test_an_ardupilot_vehicle_gets_no_such_request():
    events = _upload_twice("ardupilot")
    assert not [e for e in events if e[0] == "mission_request_int_send"]
    assert [e for e in events if e[0] == "MISSION_COUNT"]
