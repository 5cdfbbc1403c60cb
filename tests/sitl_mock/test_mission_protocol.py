"""The vehicle side of the mission protocol over loopback, driven by an independent pymavlink client."""
import time

import pytest

from sitl_mock.probe import Gcs, M, item
from sitl_mock import MockVehicle, VehicleConfig

LAT, LON = 473977420, 85455940


def many_items(n, alt=30.0):
    """Home, take-off, then waypoints on a small grid (distinct coordinates and params per item)."""
    items = [item(16, LAT, LON, 488.0, frame=0), item(22, z=alt)]
    for k in range(n - 2):
        items.append(item(16, LAT + 100 * (k % 17) + 7, LON + 130 * (k // 17) + 3, alt + k % 5,
                          p1=float(k % 3), p2=2.0 + k % 4))
    return items


def as_ardupilot_stores(want: dict, k: int) -> dict:
    """What ArduCopter 4.5.6 returns for an uploaded item (measured, ../shared/ardupilot-sitl/README.md): item 0 is
    its home (here the mock's default home), frames by altitude reference (6 -> 3), NAV_WAYPOINT param 2 is 0."""
    if k == 0:
        return item(16, LAT, LON, 488.0, frame=0)
    want = dict(want, frame={5: 0, 6: 3, 11: 10}.get(want["frame"], want["frame"]))
    if want["command"] == 16:
        want["p2"] = 0.0
    return want


def same(downloaded, sent, flavour="ardupilot"):
    assert len(downloaded) == len(sent)
    for k, (got, want) in enumerate(zip(downloaded, sent)):
        assert got.seq == k
        if flavour == "ardupilot":
            want = as_ardupilot_stores(want, k)
        assert (got.frame, got.command, got.x, got.y) == (want["frame"], want["command"], want["x"], want["y"])
        assert got.z == pytest.approx(want["z"], abs=1e-4)          # float32 on the wire
        assert got.param1 == pytest.approx(want.get("p1", 0.0), abs=1e-6)
        assert got.param2 == pytest.approx(want.get("p2", 0.0), abs=1e-6)


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_upload_download_roundtrip_clear_and_count_zero(vehicle_and_gcs, flavour):
    v, g = vehicle_and_gcs(autopilot=flavour)
    items = many_items(40)
    assert g.upload(items) == M.MAV_MISSION_ACCEPTED
    same(g.download(), items, flavour)
    # clear all
    g.conn.mav.mission_clear_all_send(g.target, 1, 0)
    assert g.recv("MISSION_ACK", timeout=2).type == M.MAV_MISSION_ACCEPTED
    assert g.download() == []
    # count 0 also clears
    assert g.upload(items[:5]) == M.MAV_MISSION_ACCEPTED
    assert g.upload([]) == M.MAV_MISSION_ACCEPTED
    assert g.download() == []


def test_300_items_with_20_percent_loss_both_ways(vehicle_and_gcs):
    v, g = vehicle_and_gcs(loss=0.2, seed=3, mission_item_timeout_s=0.05, mission_first_timeout_s=0.2,
                           telemetry_hz=1.0, status_hz=1.0, named_value_hz=1.0)
    items = many_items(300)
    assert g.upload(items, timeout=120, resend_s=0.02) == M.MAV_MISSION_ACCEPTED
    assert v.link.tx_faults.counters.dropped > 20 and v.link.rx_faults.counters.dropped > 20
    same(g.download(timeout=120, retry_s=0.02), items)


def test_abandoned_upload_keeps_previous_mission(vehicle_and_gcs):
    v, g = vehicle_and_gcs(mission_item_timeout_s=0.05, mission_first_timeout_s=0.05, mission_retries=5)
    old = many_items(10)
    assert g.upload(old) == M.MAV_MISSION_ACCEPTED
    new = many_items(30, alt=60.0)
    assert g.upload(new, stop_after=15, resend_s=0.05) is None     # the client goes silent half-way
    ack = g.recv("MISSION_ACK", timeout=3)                           # vehicle re-requests 5 times, then gives up
    assert ack is not None and ack.type == M.MAV_MISSION_OPERATION_CANCELLED
    requests = [m for m in g.messages if m.get_type() == "MISSION_REQUEST_INT" and m.seq == 15]
    assert len(requests) == 1 + 5                                    # first request plus 5 retries
    same(g.download(), old)


def test_error_acks_keep_previous_mission(vehicle_and_gcs):
    v, g = vehicle_and_gcs()
    old = many_items(6)
    assert g.upload(old) == M.MAV_MISSION_ACCEPTED
    bad_frame = many_items(6)
    bad_frame[3] = dict(bad_frame[3], frame=1)                       # MAV_FRAME_LOCAL_NED: not supported
    assert g.upload(bad_frame) == M.MAV_MISSION_UNSUPPORTED_FRAME
    out_of_range = many_items(6)
    out_of_range[2] = dict(out_of_range[2], frame=77)
    assert g.upload(out_of_range) == M.MAV_MISSION_UNSUPPORTED_FRAME
    bad_command = many_items(6)
    bad_command[4] = dict(bad_command[4], command=M.MAV_CMD_DO_JUMP)  # not flown by the mock
    assert g.upload(bad_command) == M.MAV_MISSION_UNSUPPORTED
    no_position = many_items(6)
    no_position[5] = dict(no_position[5], x=0)
    assert g.upload(no_position) == M.MAV_MISSION_INVALID_PARAM5_X
    same(g.download(), old)
    # an item with no upload in progress is a bad sequence
    g._send_item(old, 2)
    assert g.recv("MISSION_ACK", timeout=2).type == M.MAV_MISSION_INVALID_SEQUENCE
    # download of a seq beyond the list
    g.conn.mav.mission_request_int_send(g.target, 1, 99, 0)
    assert g.recv("MISSION_ACK", timeout=2).type == M.MAV_MISSION_INVALID_SEQUENCE


def test_out_of_order_item_is_re_requested(vehicle_and_gcs):
    v, g = vehicle_and_gcs()
    items = many_items(5)
    g.conn.mav.mission_count_send(g.target, 1, len(items), 0)
    assert g.recv("MISSION_REQUEST_INT", timeout=2).seq == 0
    g._send_item(items, 0)
    assert g.recv("MISSION_REQUEST_INT", timeout=2).seq == 1
    g._send_item(items, 3)                                            # skips ahead
    assert g.recv("MISSION_REQUEST_INT", timeout=2).seq == 1
    g._send_item(items, 0)                                            # a stale duplicate
    assert g.recv("MISSION_REQUEST_INT", timeout=2).seq == 1
    for seq in range(1, 5):
        g._send_item(items, seq)
        if seq < 4:
            assert g.recv("MISSION_REQUEST_INT", timeout=2).seq == seq + 1
    assert g.recv("MISSION_ACK", timeout=2).type == M.MAV_MISSION_ACCEPTED
    g._send_item(items, 4)                                            # our ACK "lost": the last item again
    assert g.recv("MISSION_ACK", timeout=2).type == M.MAV_MISSION_ACCEPTED
    same(g.download(), items)


def test_legacy_mission_item_float_messages(vehicle_and_gcs):
    """MISSION_REQUEST / MISSION_ITEM (float degrees) work too, as older GCSs use them."""
    v, g = vehicle_and_gcs()
    items = many_items(4)
    g.conn.mav.mission_count_send(g.target, 1, 4, 0)
    for seq in range(4):
        req = g.recv("MISSION_REQUEST_INT", timeout=2)
        it = items[req.seq]
        g.conn.mav.mission_item_send(g.target, 1, req.seq, it["frame"], it["command"], 0, 1, it.get("p1", 0.0),
                                     it.get("p2", 0.0), 0, 0, it["x"] / 1e7, it["y"] / 1e7, it["z"], 0)
    assert g.recv("MISSION_ACK", timeout=2).type == M.MAV_MISSION_ACCEPTED
    g.conn.mav.mission_request_send(g.target, 1, 3, 0)
    msg = g.recv("MISSION_ITEM", timeout=2)
    assert msg.x == pytest.approx(items[3]["x"] / 1e7, abs=4e-6) and msg.y == pytest.approx(items[3]["y"] / 1e7,
                                                                                             abs=4e-6)  # float32


def test_set_current_and_progress_during_flight(vehicle_and_gcs):
    v, g = vehicle_and_gcs(speedup=100.0)
    items = [item(16, LAT, LON, 488.0, frame=0), item(22, z=10.0),
             item(16, LAT + 500, LON, 10.0), item(16, LAT + 500, LON + 700, 10.0), item(21)]
    assert g.upload(items) == M.MAV_MISSION_ACCEPTED
    g.conn.mav.mission_set_current_send(g.target, 1, 3)
    assert g.recv("MISSION_CURRENT", timeout=2, cond=lambda m: m.seq == 3) is not None
    assert g.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 1) == M.MAV_RESULT_ACCEPTED
    assert g.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 42) == M.MAV_RESULT_DENIED
    assert g.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_DENIED            # not armed
    assert g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert g.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_ACCEPTED
    reached = []
    end = time.monotonic() + 30
    while 4 not in reached and time.monotonic() < end:
        msg = g.recv("MISSION_ITEM_REACHED", timeout=1)
        if msg is not None:
            reached.append(msg.seq)
    assert reached == [1, 2, 3, 4]
    currents = {m.seq for m in g.messages if m.get_type() == "MISSION_CURRENT"}
    assert {1, 2, 3, 4} <= currents
    hb = g.recv("HEARTBEAT", timeout=2)
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED                        # disarmed after landing


def test_duplicated_packets_both_ways_do_not_corrupt_the_mission(vehicle_and_gcs):
    v, g = vehicle_and_gcs(duplicate=0.3, seed=5)
    items = many_items(60)
    assert g.upload(items) == M.MAV_MISSION_ACCEPTED
    assert v.link.tx_faults.counters.duplicated > 5 and v.link.rx_faults.counters.duplicated > 5
    same(g.download(), items)


def test_link_cut_window_silences_the_vehicle():
    with MockVehicle(VehicleConfig(port=0, link_cut=(0.0, 1.5))) as v:
        g = Gcs(v.address)
        try:
            assert g.wait_heartbeat(timeout=1.0) is None                      # inside the cut (simulated s)
            assert g.wait_heartbeat(timeout=3.0) is not None                  # after it
            assert v.link.tx_faults.counters.cut > 0 and v.link.rx_faults.counters.cut > 0
        finally:
            g.close()
