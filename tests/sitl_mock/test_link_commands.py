"""Link modes, commands and telemetry control over loopback."""
import socket
import time


from sitl_mock.probe import Gcs, M, item
from sitl_mock import DEFAULT_HOME, MockFleet, MockVehicle, VehicleConfig


def count(g, kind, seconds):
    end = time.monotonic() + seconds
    n = 0
    while time.monotonic() < end:
        if g.recv(kind, timeout=max(0.01, end - time.monotonic())) is not None:
            n += 1
    return n


def test_heartbeat_identity_version_and_home(vehicle_and_gcs):
    v, g = vehicle_and_gcs(system_id=7)
    hb = g.recv("HEARTBEAT", timeout=3)
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (7, 1)
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert g.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
    ver = next(m for m in g.messages if m.get_type() == "AUTOPILOT_VERSION")
    for bit in (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT, M.MAV_PROTOCOL_CAPABILITY_MAVLINK2):
        assert ver.capabilities & bit
    assert g.command(M.MAV_CMD_GET_HOME_POSITION) == M.MAV_RESULT_ACCEPTED
    home = g.recv("HOME_POSITION", timeout=2)
    assert (home.latitude, home.longitude) == (round(DEFAULT_HOME[0] * 1e7), round(DEFAULT_HOME[1] * 1e7))
    assert home.altitude == round(DEFAULT_HOME[2] * 1000)
    assert g.command(12345) == M.MAV_RESULT_UNSUPPORTED


def test_set_message_interval_is_honoured(vehicle_and_gcs):
    v, g = vehicle_and_gcs(telemetry_hz=4.0)
    assert g.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 40_000) == 0
    assert 18 <= count(g, "GLOBAL_POSITION_INT", 1.0) <= 30                # 25 Hz
    assert g.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, -1) == 0
    time.sleep(0.1)
    assert count(g, "GLOBAL_POSITION_INT", 0.6) == 0                      # disabled
    assert g.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 0) == 0
    assert 2 <= count(g, "GLOBAL_POSITION_INT", 1.0) <= 6                  # back to the default 4 Hz
    assert g.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000) == M.MAV_RESULT_UNSUPPORTED


def test_modes_takeoff_land_and_arming_rules(vehicle_and_gcs):
    v, g = vehicle_and_gcs(speedup=100.0)
    assert g.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 15) == M.MAV_RESULT_DENIED     # not armed
    assert g.command(M.MAV_CMD_DO_SET_MODE, 1, 4) == M.MAV_RESULT_ACCEPTED                  # GUIDED
    assert g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert g.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 15) == M.MAV_RESULT_ACCEPTED
    pos = g.recv("GLOBAL_POSITION_INT", timeout=10, cond=lambda m: m.relative_alt >= 14_900)
    assert pos is not None
    assert g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_DENIED               # in the air
    hb = g.recv("HEARTBEAT", timeout=2)
    assert hb.custom_mode == 4 and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    g.conn.mav.set_mode_send(g.target, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9)             # LAND via SET_MODE
    state = g.recv("EXTENDED_SYS_STATE", timeout=10, cond=lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND)
    assert state is not None and not v.armed
    assert g.command(M.MAV_CMD_DO_SET_MODE, 1, 99) == M.MAV_RESULT_FAILED                    # no such mode


def test_px4_mode_encoding(vehicle_and_gcs):
    v, g = vehicle_and_gcs(autopilot="px4")
    assert g.recv("HEARTBEAT", timeout=2).autopilot == M.MAV_AUTOPILOT_PX4
    assert g.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 6) == M.MAV_RESULT_ACCEPTED                # AUTO.LAND
    hb = g.recv("HEARTBEAT", timeout=2, cond=lambda m: m.custom_mode != 0)
    assert hb.custom_mode == (4 << 16 | 6 << 24) and v.mode == "LAND"


def test_tcp_transport_and_gcs_push():
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.settimeout(3)
    with MockVehicle(VehicleConfig(port=0, transport="tcp", gcs=sink.getsockname(), system_id=3)) as v:
        assert v.address.startswith("tcp:127.0.0.1:")
        g = Gcs(v.address)
        try:
            assert g.wait_heartbeat().get_srcSystem() == 3
            items = [item(16, 473977420, 85455940, 488.0, frame=0), item(22, z=5.0), item(21)]
            assert g.upload(items) == M.MAV_MISSION_ACCEPTED
            assert [m.command for m in g.download()] == [16, 22, 21]
        finally:
            g.close()
    data, _ = sink.recvfrom(4096)
    assert data[0] == 0xFD                                                  # MAVLink 2 frames pushed to --gcs
    sink.close()


def test_latency_delays_the_round_trip(vehicle_and_gcs):
    v, g = vehicle_and_gcs(latency_s=0.15)
    t0 = time.monotonic()
    assert g.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION, timeout=5, retries=1) == 0
    assert time.monotonic() - t0 >= 0.3                                     # 0.15 s each way


def test_fleet_addresses_ids_and_stopping_one():
    with MockFleet(n=3, base_port=0, speedup=10.0) as fleet:
        assert len(fleet.addresses) == 3
        gcs = [Gcs(a) for a in fleet.addresses]
        try:
            assert [g.wait_heartbeat().get_srcSystem() for g in gcs] == [1, 2, 3]
            fleet.vehicles[1].stop()
            time.sleep(0.1)
            gcs[1].conn.recv_match(blocking=False)
            assert gcs[1].wait_heartbeat(timeout=1.5) is None                  # stopped: silent
            assert gcs[2].wait_heartbeat(timeout=2) is not None                # the others carry on
        finally:
            for g in gcs:
                g.close()
