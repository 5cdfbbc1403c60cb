"""Both clients against what a real ArduCopter 4.5.6 does (../shared/ardupilot-sitl/README.md): uploads
refused with NO_SPACE right after boot, items stored in its own way and precision, progress reported with odd seqs.

Vehicles: the project's mock in its ArduPilot flavour (real loopback MAVLink) and an independent scripted
ArduCopter-like peer (:mod:`arducopter_peer`, pymavlink only).  Each behaviour fails against a client that
treats the first NO_SPACE as final, compares downloads field by field or counts only MISSION_ITEM_REACHED.
"""
from __future__ import annotations

import time
from dataclasses import replace

import pytest

from arducopter_peer import ArduCopterPeer
from mission_export.export import ExportOptions, build_missions
from mission_export.gcs.flight import FlightOptions, MissionMonitor, fly_vehicle
from mission_export.gcs.mission import MissionUploadError, WireItem, compare_downloaded, stored_differences
from mission_export.gcs.connection import VehicleIdentity, mavlink
from mission_export.gcs.vehicle import VehicleLink
from mission_export.gcs.mavsdk_client import MavsdkVehicle
from sitl_mock import MockVehicle, VehicleConfig
from ebtas_mav.handmade import small_scenario, straight_plan

pytestmark = pytest.mark.timeout(60)
CLIENTS = ["pymavlink", "mavsdk"]
ARDUPILOT = VehicleIdentity(1, 1, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mavlink.MAV_TYPE_QUADROTOR)
PX4 = VehicleIdentity(1, 1, mavlink.MAV_AUTOPILOT_PX4, mavlink.MAV_TYPE_QUADROTOR)


@pytest.fixture(scope="module")
def plan():
    return straight_plan(small_scenario(scale=2.0))


@pytest.fixture(scope="module")
def items(plan):
    return list(build_missions(plan, ExportOptions(waypoint_kind="waypoint"))["a"].items)  # plain NAV_WAYPOINTs


def session(client: str, address: str, name: str = "a", **kw):
    cls = MavsdkVehicle if client == "mavsdk" else VehicleLink
    return cls(address, name=name, **kw)


def mock(plan, **config) -> MockVehicle:
    config.setdefault("speedup", 20.0)
    return MockVehicle(VehicleConfig(port=0, scenario=plan.scenario, uav_id="a", **config)).start()


def seq_of(items, command: int) -> int:
    return next(it.seq for it in items if it.command == command and it.seq > 0)


# ------------------------------------------------------------------------------------------- NO_SPACE at boot
@pytest.mark.parametrize("client", CLIENTS)
def test_no_space_at_boot_is_retried_until_accepted(plan, items, client):
    v = mock(plan, speedup=10.0, mission_refuse_until_s=8.0)  # refused for ~0.8 s of wall time
    try:
        with session(client, v.address) as s:
            s.wait_heartbeat(8)
            s.upload_mission(items)
            s.verify_mission(items)
        assert v.missions.stats["uploads_refused"] >= 1 and v.missions.stats["uploads_accepted"] == 1
        assert v.sim_time >= 8.0
    finally:
        v.stop()


@pytest.mark.parametrize("client", CLIENTS)
def test_persistent_no_space_is_one_clear_line_in_bounded_time(plan, items, client):
    v = mock(plan, mission_refuse_until_s=1e9)
    try:
        with session(client, v.address, startup_retry_s=1.0) as s:
            s.wait_heartbeat(8)
            started = time.monotonic()
            with pytest.raises(MissionUploadError) as err:
                s.upload_mission(items)
            elapsed = time.monotonic() - started
    finally:
        v.stop()
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith("vehicle a: mission rejected at the item count: MAV_MISSION_NO_SPACE (")
    assert "still refused after the 1 s start-up window" in message
    assert 0.5 <= elapsed < 4.0
    assert v.missions.stats["uploads_refused"] >= 2


# ------------------------------------------------------------------------------------------- ARM refused at boot
def test_arm_refused_while_prearm_checks_fail_is_retried_until_accepted(plan, items):
    # ArduCopter 4.5.6 SITL, flown at once after boot: ARM at 7.7 s of its clock -> MAV_RESULT_FAILED,
    # "Arm: Accels inconsistent" (benchmarks/ardupilot_sitl.py --no-wait); the pre-arm checks pass at ~24 s
    v = mock(plan, speedup=10.0, arm_refuse_until_s=15.0)  # refused for ~1.5 s of wall time
    try:
        with VehicleLink(v.address, name="a") as s:
            s.wait_heartbeat(8)
            s.upload_mission(items)
            s.start_mission()
            assert s.commands.last_arm_text == "Arm: Accels inconsistent"
        assert v.armed and v.sim_time >= 15.0
        assert [t for _, t in v.status_log].count("Arm: Accels inconsistent") >= 1
    finally:
        v.stop()


def test_auto_refused_until_the_vehicle_has_a_position_is_retried(plan, items):
    # the same SITL, armed at 27.0 s of its clock, then: DO_SET_MODE AUTO -> MAV_RESULT_FAILED, "Mode change to
    # AUTO failed: requires position" (EKF origin set at 19.8 s)
    v = mock(plan, speedup=10.0, arm_refuse_until_s=5.0, auto_refuse_until_s=20.0)
    try:
        with VehicleLink(v.address, name="a") as s:
            s.wait_heartbeat(8)
            s.upload_mission(items)
            s.start_mission()
            assert s.commands.last_arm_text == "Mode change to AUTO failed: requires position"
        assert v.armed and v.mode == "AUTO" and v.sim_time >= 20.0
    finally:
        v.stop()


def test_persistent_arm_refusal_is_one_line_naming_the_vehicles_reason(plan, items):
    from mission_export.gcs.commands import VehicleCommandError

    v = mock(plan, arm_refuse_until_s=1e9)
    try:
        with VehicleLink(v.address, name="a") as s:
            s.wait_heartbeat(8)
            s.commands.arm_retry_s = 1.5
            started = time.monotonic()
            with pytest.raises(VehicleCommandError) as err:
                s.start_mission()
            elapsed = time.monotonic() - started
        assert not v.armed
    finally:
        v.stop()
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith("vehicle a: arming refused: MAV_RESULT_FAILED (")
    assert "the vehicle says 'Arm: Accels inconsistent'" in message
    assert 1.0 <= elapsed < 6.0 and err.value.result == mavlink.MAV_RESULT_FAILED


# ------------------------------------------------------------------------------------------- stored fields
@pytest.mark.parametrize("client", CLIENTS)
def test_arducopter_stored_mission_verifies_and_real_differences_fail(plan, items, client):
    speed, wp = seq_of(items, 178), seq_of(items, 16)
    v = mock(plan)
    try:
        with session(client, v.address) as s:
            s.wait_heartbeat(8)
            s.upload_mission(items)
            got = s.verify_mission(items)
            # what the vehicle holds is not what was sent: ArduCopter's storage
            assert got[speed].frame == 0 and items[speed].frame == 2
            assert got[wp].param2 == 0 and items[wp].param2 > 0
            assert got[-1].command == 21 and got[-1].param4 == 1
            assert got[0].frame == 0 and (got[0].x, got[0].y) == tuple(round(c * 1e7) for c in v.home[:2])
            # but a real difference still fails, naming the item, the command and the field
            moved = list(items)
            moved[wp] = replace(items[wp], x=items[wp].x + 2e-5)
            with pytest.raises(MissionUploadError, match=rf"^vehicle a: item {wp} \(MAV_CMD_NAV_WAYPOINT\) differs "
                                                         r"after upload: x: \d+ != \d+$"):
                s.verify_mission(moved)
            faster = list(items)
            faster[speed] = replace(items[speed], param2=items[speed].param2 + 0.5)
            with pytest.raises(MissionUploadError, match=rf"^vehicle a: item {speed} \(MAV_CMD_DO_CHANGE_SPEED\) "
                                                         r"differs after upload: param2: "):
                s.verify_mission(faster)
    finally:
        v.stop()
    # the vehicle flies what it needs: positions and speeds as sent
    stored = v.missions.mission
    assert stored[speed].param2 == pytest.approx(items[speed].param2, rel=1e-6)
    assert stored[wp].x == round(items[wp].x * 1e7) and stored[wp].z == pytest.approx(items[wp].z, abs=0.01)


def test_more_real_differences_on_ardupilot_name_item_command_and_field(plan, items):
    wp, speed = seq_of(items, 16), seq_of(items, 178)
    v = mock(plan)
    try:
        with VehicleLink(v.address, name="a") as link:
            link.wait_heartbeat(5)
            link.upload_mission(items)
            theirs = link.download_mission()
    finally:
        v.stop()
    assert compare_downloaded("a", link.identity, items, theirs) is theirs
    cases = {
        "hold": (wp, dict(param1=items[wp].param1 + 1.0), "param1: "),
        "altitude": (wp, dict(z=items[wp].z + 0.05), "z: "),
        "command": (wp, dict(command=82), "command: MAV_CMD_NAV_SPLINE_WAYPOINT != MAV_CMD_NAV_WAYPOINT"),
        "speed type": (speed, dict(param1=0.0), "param1: "),
        "altitude reference": (wp, dict(frame=0), "frame: 0 != 3"),
    }
    for name, (seq, change, field) in cases.items():
        changed = list(items)
        changed[seq] = replace(items[seq], **change)
        with pytest.raises(MissionUploadError, match=rf"vehicle a: item {seq} \(MAV_CMD_\w+\) differs after "
                                                     rf"upload: {field}"):
            compare_downloaded("a", link.identity, changed, theirs)
    with pytest.raises(MissionUploadError, match=rf"vehicle a: holds {len(items)} mission items, uploaded "
                                                 rf"{len(items) + 1}$"):
        compare_downloaded("a", link.identity, items + [replace(items[-1], seq=len(items))], theirs)


def test_px4_mock_is_still_compared_bit_for_bit(plan, items):
    wp = seq_of(items, 16)
    v = mock(plan, autopilot="px4")
    try:
        with VehicleLink(v.address, name="p") as link:
            link.wait_heartbeat(5)
            link.upload_mission(items)
            assert link.verify_mission(items) == [WireItem.from_item(it) for it in items]
            radius = list(items)
            radius[wp] = replace(items[wp], param2=items[wp].param2 + 1.0)  # ignored by ArduPilot, not here
            with pytest.raises(MissionUploadError, match=rf"vehicle p: item {wp} .*differs after upload: param2: "):
                link.verify_mission(radius)
    finally:
        v.stop()


def w(seq=3, frame=3, command=16, p=(0.0, 0.0, 0.0, 0.0), x=473977420, y=85455940, z=100.0) -> WireItem:
    return WireItem(seq, frame, command, 1, *map(float, p), x, y, float(z))


def test_the_stored_field_table_tolerances():
    same = lambda a, b: stored_differences(a, b) == []  # noqa: E731 - ArduPilot rules
    assert same(w(p=(2.6, 5, 0, 0)), w(p=(2, 0, 0, 0)))           # whole-second hold (truncated), radius dropped
    assert not same(w(p=(3, 0, 0, 0)), w(p=(2, 0, 0, 0)))          # a hold one second short
    assert not same(w(p=(2, 0, 0, 0)), w(p=(3, 0, 0, 0)))
    assert same(w(z=100.009), w(z=100.0)) and not same(w(z=100.02), w(z=100.0))  # centimetres
    assert same(w(x=473977421), w(x=473977420)) and not same(w(x=473977422), w(x=473977420))  # 1e-7 deg
    assert same(w(frame=6), w(frame=3)) and not same(w(frame=0), w(frame=3))
    speed = dict(command=178, x=0, y=0, z=0)
    assert same(w(frame=2, p=(1, 18.4, -1, 0), **speed), w(frame=0, p=(1, 18.4, -1, 0), **speed))
    assert not same(w(frame=2, p=(1, 18.4, -1, 0), **speed), w(frame=0, p=(1, 18.5, -1, 0), **speed))
    assert same(w(command=21, p=(0, 0, 0, 0)), w(command=21, p=(0, 0, 0, 1)))  # NAV_LAND param 4 comes back 1
    # strict (PX4 / any other autopilot): every field
    assert stored_differences(w(p=(2, 5, 0, 0)), w(p=(2, 0, 0, 0)), strict=True) == ["param2: 5.0 != 0.0"]
    # item 0 is the ArduPilot vehicle's home: not compared there, compared on PX4
    ours, home = [w(seq=0, frame=0, z=488.0)], [w(seq=0, frame=0, x=473000000, z=500.0)]
    compare_downloaded("a", ARDUPILOT, ours, home)
    with pytest.raises(MissionUploadError, match="vehicle a: item 0 "):
        compare_downloaded("a", PX4, ours, home)


# ------------------------------------------------------------------------------------------- progress quirks
def msg(kind: str, *args):
    return getattr(mavlink, f"MAVLink_{kind}_message")(*args)


def test_monitor_counts_every_progress_signal_and_does_not_end_early():
    m = MissionMonitor(8)
    m(msg("heartbeat", 2, 3, mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 3, 4, 3))
    m(msg("extended_sys_state", 0, mavlink.MAV_LANDED_STATE_IN_AIR))
    m(msg("mission_item_reached", 2))          # ArduCopter: the DO item after the take-off / waypoint
    assert m.last_reached == 2
    m(msg("statustext", 6, b"Reached command #5"))
    assert m.last_reached == 5
    m(msg("mission_current", 7))
    assert m.last_reached == 6 and not m.finished.is_set()
    m(msg("extended_sys_state", 0, mavlink.MAV_LANDED_STATE_ON_GROUND))  # landed on the final item: the end
    assert m.finished.is_set() and m.last_reached == 7
    early = MissionMonitor(8)
    early(msg("heartbeat", 2, 3, mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 3, 4, 3))
    early(msg("extended_sys_state", 0, mavlink.MAV_LANDED_STATE_IN_AIR))
    early(msg("mission_current", 4))
    early(msg("extended_sys_state", 0, mavlink.MAV_LANDED_STATE_ON_GROUND))  # a touch-down before the end
    assert not early.finished.is_set() and early.last_reached == 3


def test_a_disarm_before_the_mission_start_is_not_the_end_of_the_flight():
    # ArduCopter SITL flown at once after boot: armed at 28.9 s, AUTO refused ("requires position"), disarmed by
    # itself at 38.9 s (DISARM_DELAY), armed again and started at 46.5 s; the flight counted as completed at once
    armed, disarmed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 0
    m = MissionMonitor(8)
    m(msg("heartbeat", 2, 3, armed, 0, 4, 3))
    m(msg("heartbeat", 2, 3, disarmed, 0, 4, 3))
    assert m.finished.is_set()  # without knowing when the mission started, a disarm after arming is the end
    m(msg("heartbeat", 2, 3, armed, 3, 4, 3))
    m.mission_started()
    assert not m.finished.is_set()
    m(msg("extended_sys_state", 0, mavlink.MAV_LANDED_STATE_IN_AIR))
    m(msg("mission_current", 5))
    assert not m.finished.is_set()
    m(msg("heartbeat", 2, 3, disarmed, 3, 4, 3))  # disarmed after the mission started: the end
    assert m.finished.is_set()


@pytest.mark.parametrize("client", CLIENTS)
def test_flight_on_arducopter_like_peer_completes_despite_the_quirks(items, client, tmp_path):
    peer = ArduCopterPeer(refuse_s=0.6, disarm_after_s=60.0)  # stays armed on the ground: the end must be seen
    try:
        options = FlightOptions(client=client, speedup=1.0, deadline_factor=0.0, deadline_margin_s=12.0,
                                tail_s=0.1, startup_retry_s=5.0)
        outcome = fly_vehicle("a", peer.address, items, tmp_path / "a.tlog", options, expected_mission_s=1.0)
    finally:
        peer.close()
    assert outcome.status == "completed", outcome.error
    assert outcome.last_item_reached == len(items) - 1
    assert outcome.wall_s < 10.0
    assert peer.refused >= 1
    reached = [v for k, v in peer.sent if k == "reached"]
    assert any(items[s].command == 178 for s in reached)                # the DO-item quirk was played
    assert len(items) - 1 not in reached                                # and the landing never named
