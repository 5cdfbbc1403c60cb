"""The MAVSDK client (MAVSDK 4.x behind our recording relay): uploads reach an independent peer, rejections name
the vehicle, the item and the MAV_MISSION_RESULT, and the relay records the vehicle's frames."""
from __future__ import annotations

from dataclasses import replace

import pytest

from mission_export.export import build_missions
from mission_export.gcs.connection import AddressError, VehicleLinkError
from mission_export.gcs.mission import MissionUploadError, WireItem
from mission_export.gcs.mavsdk_client import MavsdkVehicle, vehicle_endpoint
from sitl_mock.fleet import MockFleet
from test_link import MavsdkAutopilot, free_udp_port, mission, received_items, wait_for
from ebtas_mav.handmade import small_scenario, straight_plan

pytestmark = pytest.mark.timeout(60)


def test_upload_reaches_mavsdk_vehicle_and_verifies():
    ap = MavsdkAutopilot(system_id=11)
    seen = []
    try:
        items = mission(9, seed=4)
        with MavsdkVehicle(f"udp://127.0.0.1:{ap.port}", name="m", on_message=[seen.append]) as v:
            assert v.wait_heartbeat(8).system_id == 11
            v.upload_mission(items)
            assert wait_for(lambda: ap.received)
            assert received_items(ap) == [WireItem.from_item(it) for it in items]
            assert v.verify_mission(items) == [WireItem.from_item(it) for it in items]
            assert v.messages_received == len(seen) > 0
    finally:
        ap.close()
    assert {"HEARTBEAT", "MISSION_REQUEST_INT", "MISSION_ACK"} <= {m.get_type() for m in seen}


def test_rejection_by_the_mock_names_item_and_result():
    plan = straight_plan(small_scenario(scale=2.0))
    items = list(build_missions(plan)["a"].items)
    items[3] = replace(items[3], frame=1)  # MAV_FRAME_LOCAL_NED: the mock takes global frames only
    with MockFleet(1, base_port=0, scenario=plan.scenario, speedup=50) as fleet:
        with MavsdkVehicle(fleet.addresses[0], name="a") as v:
            v.wait_heartbeat(8)
            with pytest.raises(MissionUploadError, match=r"vehicle a: mission rejected at item 3 .*"
                                                         r"MAV_MISSION_UNSUPPORTED_FRAME"):
                v.upload_mission(items)


def test_no_autopilot_is_a_clear_error():
    port = free_udp_port()
    with MavsdkVehicle(f"udp:127.0.0.1:{port}", name="ghost") as v:
        with pytest.raises(VehicleLinkError, match="vehicle ghost: MAVSDK found no autopilot"):
            v.wait_heartbeat(0.5)


def test_vehicle_endpoint_parsing():
    assert vehicle_endpoint("udp:127.0.0.1:14550") == ("127.0.0.1", 14550)
    assert vehicle_endpoint("udp://127.0.0.1:14551") == ("127.0.0.1", 14551)
    assert vehicle_endpoint("127.0.0.1:14552") == ("127.0.0.1", 14552)
    with pytest.raises(AddressError, match="'/dev/ttyUSB0': a serial device is not usable for --client mavsdk"):
        vehicle_endpoint("/dev/ttyUSB0")
