"""The mock's parameter service (sitl_mock.param_service): the protocol handled message by message, then over a
real loopback socket (the mock's own Link, and the whole MockVehicle) against pymavlink's own parameter client
(``mavutil`` param_fetch_all / param_fetch_one / ``mavparm.MAVParmDict.mavset``), which shares no code with it."""
from __future__ import annotations

import contextlib
import io
import math
import time

import pytest
from pymavlink import mavparm, mavutil

from ebtas_mav.vehicle import STOCK_ARDUCOPTER, VehicleProfile

from sitl_mock._mavlink import mavlink as M
from sitl_mock.param_service import ParamService
from sitl_mock.param_vehicle import ParamOnlyVehicle

NAMES = list(VehicleProfile().parameters())


class Sent(list):
    def __call__(self, msg):
        self.append(msg)

    def values(self):
        return [m for m in self if m.get_type() == "PARAM_VALUE"]


def _roundtrip(msg):
    """``msg`` packed and parsed again: what arrives on the vehicle (param_id decoded as pymavlink does)."""
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    return mav.parse_buffer(msg.pack(mav))[0]


def request_list():
    return _roundtrip(M.MAVLink_param_request_list_message(1, 1))


def request_read(name="", index=-1, component=1):
    return _roundtrip(M.MAVLink_param_request_read_message(1, component, name.encode(), index))


def param_set(name, value):
    return _roundtrip(M.MAVLink_param_set_message(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32))


def test_values_start_from_the_profile_and_list_everything():
    sent = Sent()
    svc = ParamService(sent, STOCK_ARDUCOPTER)
    assert svc.values == STOCK_ARDUCOPTER.parameters() and list(svc.values) == NAMES
    assert svc.profile() == STOCK_ARDUCOPTER
    assert svc.handle(request_list()) is True
    got = [_roundtrip(m) for m in sent.values()]
    assert [m.param_id for m in got] == NAMES
    assert [m.param_index for m in got] == list(range(len(NAMES)))
    assert {m.param_count for m in got} == {len(NAMES)} and {m.param_type for m in got} == {M.MAV_PARAM_TYPE_REAL32}
    assert {m.param_id: m.param_value for m in got} == STOCK_ARDUCOPTER.parameters()
    assert ParamService(Sent(), None).values == VehicleProfile().parameters()


def test_read_by_name_and_index_unknown_gets_no_answer():
    sent = Sent()
    svc = ParamService(sent, VehicleProfile(), extra={"SYSID_THISMAV": 3})
    svc.handle(request_read("ANGLE_MAX"))
    svc.handle(request_read(index=NAMES.index("WPNAV_ACCEL")))
    svc.handle(request_read(index=len(NAMES)))            # the extra parameter comes last
    svc.handle(request_read("NO_SUCH_PARAM"))
    svc.handle(request_read(index=99))
    svc.handle(request_read("ANGLE_MAX", component=42))  # another component: not ours to answer
    got = [(m.param_id, m.param_value, m.param_index) for m in map(_roundtrip, sent.values())]
    assert got == [("ANGLE_MAX", 6000.0, NAMES.index("ANGLE_MAX")), ("WPNAV_ACCEL", 250.0, NAMES.index("WPNAV_ACCEL")),
                   ("SYSID_THISMAV", 3.0, len(NAMES))]
    assert svc.handle(_roundtrip(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))) is False


def test_set_changes_the_profile_and_answers_the_value():
    sent, changes = Sent(), []
    svc = ParamService(sent, VehicleProfile(), on_change=lambda n, v: changes.append((n, v)))
    svc.handle(param_set("ANGLE_MAX", 3000))
    svc.handle(param_set("wpnav_accel", 100))  # names are matched upper-case, as the autopilots do
    (a, b) = map(_roundtrip, sent.values())
    assert (a.param_id, a.param_value, b.param_id, b.param_value) == ("ANGLE_MAX", 3000.0, "WPNAV_ACCEL", 100.0)
    prof = svc.profile()
    assert prof.angle_max_cdeg == 3000 and prof.wpnav_accel_cmss == 100
    assert math.isclose(prof.hold_speed_mps, 10.3) and changes == [("ANGLE_MAX", 3000.0), ("WPNAV_ACCEL", 100.0)]
    svc.handle(param_set("WPNAV_JERK", 0.1 + 0.2))  # stored as the float32 the wire carries
    assert svc.values["WPNAV_JERK"] == _roundtrip(sent.values()[-1]).param_value


def test_refused_set_keeps_the_value_and_says_why():
    sent = Sent()
    svc = ParamService(sent, VehicleProfile())
    svc.handle(param_set("ANGLE_MAX", 9000))           # above ArduPilot's 8000
    svc.handle(param_set("WPNAV_SPEED", float("nan")))
    svc.handle(param_set("NO_SUCH_PARAM", 1))            # unknown: ignored, no answer
    values = [_roundtrip(m) for m in sent.values()]
    assert [(m.param_id, m.param_value) for m in values] == [("ANGLE_MAX", 6000.0), ("WPNAV_SPEED", 2000.0)]
    texts = [m.text for m in map(_roundtrip, sent) if m.get_type() == "STATUSTEXT"]
    assert texts[0].startswith("Param ANGLE_MAX 9000 refused: out of range") and "not a number" in texts[1]
    assert svc.profile() == VehicleProfile()
    assert svc.sets == [("ANGLE_MAX", 9000.0, False), ("WPNAV_SPEED", svc.sets[1][1], False),
                        ("NO_SUCH_PARAM", 1.0, False)]


def test_px4_profile_serves_px4_names():
    svc = ParamService(Sent(), VehicleProfile(autopilot="px4"))
    assert svc.values["MPC_TILTMAX_AIR"] == 60.0 and "ANGLE_MAX" not in svc.values
    svc.set("MPC_TILTMAX_AIR", 45)
    assert svc.profile().angle_max_cdeg == 4500


# ------------------------------------------------------------------------------------------- over loopback
def _gcs(address: str):
    _, host, port = address.split(":")
    conn = mavutil.mavlink_connection(f"udpout:{host}:{port}", source_system=255, source_component=190)
    end = time.monotonic() + 5
    while time.monotonic() < end:
        conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.3)
        if hb is not None:
            conn.target_system, conn.target_component = hb.get_srcSystem(), hb.get_srcComponent()
            return conn
    raise AssertionError(f"no heartbeat from {address}")


def _fetch_all(conn, expected: int, timeout: float = 5.0) -> dict[str, float]:
    conn.param_fetch_all()
    values: dict[str, float] = {}
    end = time.monotonic() + timeout
    while len(values) < expected and time.monotonic() < end:
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.3)
        if m is not None:
            values[m.param_id] = m.param_value
    return values


@pytest.fixture
def param_vehicle():
    made = []

    def make(profile=VehicleProfile(), system_id=7):
        v = ParamOnlyVehicle(profile, system_id)
        made.append(v)
        return v, _gcs(f"udp:127.0.0.1:{v.link.port}")

    yield make
    for v in made:
        v.close()


def test_pymavlink_client_lists_reads_and_sets_over_loopback(param_vehicle):
    v, conn = param_vehicle(STOCK_ARDUCOPTER)
    values = _fetch_all(conn, len(NAMES) + 1)
    assert values == {**STOCK_ARDUCOPTER.parameters(), "SYSID_THISMAV": 7.0}
    conn.param_fetch_one("WPNAV_SPEED")
    m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=2)
    assert (m.param_id, m.param_value) == ("WPNAV_SPEED", 1000.0)
    conn.mav.param_request_read_send(conn.target_system, conn.target_component, b"", NAMES.index("LAND_SPEED"))
    m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=2)
    assert (m.param_id, m.param_index) == ("LAND_SPEED", NAMES.index("LAND_SPEED"))
    d = mavparm.MAVParmDict()  # pymavlink's own set-with-acknowledgement
    with contextlib.redirect_stdout(io.StringIO()):
        assert d.mavset(conn, "ANGLE_MAX", 4500)
    assert v.service.values["ANGLE_MAX"] == 4500 and math.isclose(v.service.profile().hold_speed_mps, 15.2)
    conn.close()


def test_mock_vehicle_serves_its_profile_parameters(vehicle_and_gcs):
    v, g = vehicle_and_gcs(speedup=20, profile=STOCK_ARDUCOPTER)
    g.conn.mav.param_request_list_send(g.target, 1)
    values = {}
    end = time.monotonic() + 5
    while len(values) < len(NAMES) and time.monotonic() < end:
        m = g.recv("PARAM_VALUE", timeout=0.5)
        if m is not None:
            values[m.param_id] = m.param_value
    assert {k: values[k] for k in NAMES} == STOCK_ARDUCOPTER.parameters()
    g.conn.mav.param_set_send(g.target, 1, b"ANGLE_MAX", 6000.0, M.MAV_PARAM_TYPE_REAL32)
    m = g.recv("PARAM_VALUE", timeout=2, cond=lambda m: m.param_id == "ANGLE_MAX")
    assert m is not None and m.param_value == 6000.0
    end = time.monotonic() + 2
    while v.params_service.values["ANGLE_MAX"] != 6000.0 and time.monotonic() < end:
        time.sleep(0.01)
    assert math.isclose(v.profile.hold_speed_mps, 18.1)  # the vehicle flies with what the GCS set
