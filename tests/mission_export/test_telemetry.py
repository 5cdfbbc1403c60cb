"""tlog writing and reading: pymavlink's own reader and tools read what we write; the extraction recovers known
positions, energies and streams; a cut-off log is readable up to its last whole frame."""
from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from ebtas_mav.geodesy import horizontal_to_geodetic  # noqa: E402
from mission_export.gcs.tlog import TlogRecorder, TlogRelay  # noqa: E402
from mission_export.telemetry import link_loss, read_flight_log  # noqa: E402
from ebtas_mav.handmade import ORIGIN  # noqa: E402

mavlink = mavutil.mavlink
MAVLOGDUMP = Path(sys.executable).with_name("mavlogdump.py")


class Frames:
    """Encode messages as a vehicle (system 3, component 1) would, keeping the parsed message objects."""

    def __init__(self, system_id: int = 3):
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self.parser = mavlink.MAVLink(None)

    def make(self, msg):
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return self.parser.parse_char(buf)


def fake_flight(path: Path, n: int = 50, drop: set[int] = frozenset()) -> dict:
    """A straight flight east at 10 m/s, 1 sample/s, with battery, a NAMED_VALUE_FLOAT and heartbeats."""
    enc = Frames()
    east = np.arange(n) * 10.0
    north = np.full(n, 25.0)
    lat, lon = horizontal_to_geodetic(np.column_stack([east, north]), ORIGIN)
    written = 0
    with TlogRecorder(path) as rec:
        k = 0
        for i in range(n):
            msgs = [mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                      mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 3, 4, 3),
                    mavlink.MAVLink_global_position_int_message(i * 1000, int(round(lat[i] * 1e7)),
                                                                int(round(lon[i] * 1e7)), 588000, 100000, 0, 1000, 0,
                                                                9000),
                    mavlink.MAVLink_battery_status_message(0, 0, 1, 32767, [22200] + [65535] * 9, 100, 10,
                                                           i * 17, 90, 0, 1),
                    mavlink.MAVLink_named_value_float_message(i * 1000, b"E_total", 1700.0 * i)]
            for m in msgs:
                parsed = enc.make(m)
                if k not in drop:
                    rec.write(parsed, unix_time_s=1.7e9 + i)
                    written += 1
                k += 1
    return {"east": east, "north": north, "written": written, "sent": k}


def test_pymavlink_reads_back_every_record_with_its_timestamp(tmp_path):
    path = tmp_path / "f.tlog"
    info = fake_flight(path)
    mlog = mavutil.mavlink_connection(str(path))
    got = []
    while (m := mlog.recv_match()) is not None:
        got.append((m.get_type(), m._timestamp))
    assert len(got) == info["written"] == 200
    assert got[4] == ("HEARTBEAT", pytest.approx(1.7e9 + 1))
    out = subprocess.run([sys.executable, str(MAVLOGDUMP), "--types", "BATTERY_STATUS", str(path)],
                         capture_output=True, text=True, check=True).stdout
    assert out.count("BATTERY_STATUS") == 50


def test_extraction_recovers_positions_energy_and_streams(tmp_path):
    path = tmp_path / "f.tlog"
    info = fake_flight(path)
    log = read_flight_log(path, ORIGIN)
    assert log.system_id == 3
    np.testing.assert_allclose(log.t_s, np.arange(50.0))
    np.testing.assert_allclose(log.east_m, info["east"], atol=0.02)   # 1e-7 deg ~ 1 cm
    np.testing.assert_allclose(log.north_m, info["north"], atol=0.02)
    np.testing.assert_allclose(log.up_m, 100.0)
    np.testing.assert_allclose(log.speed_mps, 10.0)
    np.testing.assert_allclose(log.energy.value, np.arange(50) * 17 * 100.0)  # hJ -> J
    np.testing.assert_allclose(log.named["E_total"].value, 1700.0 * np.arange(50))
    assert log.armed.value.min() == 1.0


def test_loss_is_counted_from_sequence_numbers_like_mavloss(tmp_path):
    path = tmp_path / "f.tlog"
    drop = {5, 6, 7, 101, 150}
    info = fake_flight(path, drop=drop)
    assert link_loss(path)[(3, 1)] == (info["written"], len(drop))
    out = subprocess.run([sys.executable, str(MAVLOGDUMP.with_name("mavloss.py")), str(path)], capture_output=True,
                         text=True, check=True).stdout
    assert f"{info['written']} packets, {len(drop)} lost" in out


def test_a_log_cut_mid_frame_reads_to_its_last_whole_frame(tmp_path):
    path = tmp_path / "f.tlog"
    info = fake_flight(path)
    data = path.read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[: len(data) - 7])  # a vehicle gone mid-write: the last record is torn
    log = read_flight_log(cut, ORIGIN)
    assert log.message_count == info["written"] - 1


def test_relay_forwards_both_ways_and_records_the_vehicle(tmp_path):
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(2)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.settimeout(2)
    seen = []
    relay = TlogRelay(vehicle.getsockname(), on_message=[seen.append])
    try:
        client.sendto(b"hello vehicle", ("127.0.0.1", relay.port))
        data, relay_addr = vehicle.recvfrom(100)
        assert data == b"hello vehicle"
        frame = mavlink.MAVLink_heartbeat_message(2, 3, 0, 0, 3, 3).pack(mavlink.MAVLink(None, srcSystem=9))
        vehicle.sendto(frame, relay_addr)
        assert client.recvfrom(300)[0] == frame  # unchanged
        assert [m.get_type() for m in seen] == ["HEARTBEAT"] and seen[0].get_srcSystem() == 9
        relay.send_to_vehicle("command_long_send", 9, 1, 511, 0, 33, 1000.0, 0, 0, 0, 0, 0)
        raw, _ = vehicle.recvfrom(300)
        msg = mavlink.MAVLink(None).parse_char(raw)
        assert msg.get_type() == "COMMAND_LONG" and msg.command == 511 and msg.param1 == 33
    finally:
        relay.close()
        vehicle.close()
        client.close()


def local_flight(path: Path, gps_origin=None, home=None, n: int = 20) -> dict:
    """A flight reported only by LOCAL_POSITION_NED (north x, east y, down z about the EKF origin), 1 Hz, with a
    BATTERY_STATUS of known current and voltage (no energy_consumed) and ArduPilot's reached texts."""
    enc = Frames()
    x = 5.0 + np.arange(n) * 3.0       # north, 3 m/s
    y = -7.0 + np.arange(n) * 4.0      # east, 4 m/s
    z = np.full(n, -60.0)              # 60 m above the EKF origin
    with TlogRecorder(path) as rec:
        def put(m, i):
            rec.write(enc.make(m), unix_time_s=1.7e9 + i)

        put(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                              mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 3, 4, 3), 0)
        if gps_origin is not None:
            put(mavlink.MAVLink_gps_global_origin_message(int(round(gps_origin[0] * 1e7)),
                                                          int(round(gps_origin[1] * 1e7)), int(gps_origin[2] * 1e3)), 0)
        if home is not None:
            lat, lon, alt, hx, hy, hz = home
            put(mavlink.MAVLink_home_position_message(int(round(lat * 1e7)), int(round(lon * 1e7)), int(alt * 1e3),
                                                      hx, hy, hz, [1, 0, 0, 0], 0, 0, 0), 0)
        for i in range(n):
            put(mavlink.MAVLink_local_position_ned_message(i * 1000, x[i], y[i], z[i], 3.0, 4.0, -0.5), i)
            put(mavlink.MAVLink_battery_status_message(0, 0, 1, 32767, [11000, 1600] + [65535] * 8, 2500, -1, -1,
                                                       90, 0, 1), i)
            if i in (4, 9):
                put(mavlink.MAVLink_statustext_message(6, f"Reached command #{i}".encode()), i)
    return {"north": x, "east": y, "up": -z}


@pytest.mark.parametrize("frame", ["gps_origin", "home", "assumed"])
def test_local_position_ned_is_used_when_there_is_no_global_position(tmp_path, frame):
    from ebtas_mav.geodesy import enu_to_geodetic

    off_e, off_n = 30.0, -20.0  # the EKF origin, in the scenario frame [m]
    lat0, lon0, _ = enu_to_geodetic(off_e, off_n, 0.0, ORIGIN)
    gps = (float(lat0), float(lon0), ORIGIN.alt_m) if frame == "gps_origin" else None
    # home 2 m north, 1 m east and 0.5 m below the EKF origin (NED z = +0.5)
    h_lat, h_lon, _ = enu_to_geodetic(off_e + 1.0, off_n + 2.0, 0.0, ORIGIN)
    home = (float(h_lat), float(h_lon), ORIGIN.alt_m - 0.5, 2.0, 1.0, 0.5) if frame != "assumed" else None
    info = local_flight(tmp_path / "l.tlog", gps, home)
    log = read_flight_log(tmp_path / "l.tlog", ORIGIN)
    assert log.position_source.startswith("LOCAL_POSITION_NED")
    e0, n0 = (0.0, 0.0) if frame == "assumed" else (off_e, off_n)
    np.testing.assert_allclose(log.east_m, e0 + info["east"], atol=0.05)
    np.testing.assert_allclose(log.north_m, n0 + info["north"], atol=0.05)
    np.testing.assert_allclose(log.up_m, info["up"] + (0.5 if home else 0.0), atol=1e-4)  # above home
    np.testing.assert_allclose(log.speed_mps, 5.0, rtol=1e-6)
    np.testing.assert_allclose(log.vertical_speed_mps, 0.5, rtol=1e-6)
    # battery: no energy_consumed, power = (11.0 + 1.6) V x 25 A; ArduPilot's reached texts by number
    assert len(log.energy) == 0
    np.testing.assert_allclose(log.battery_power.value, 12.6 * 25.0)
    assert log.commands_reached == [(4.0, 4), (9.0, 9)]


def test_global_position_climb_rate_is_read(tmp_path):
    fake_flight(tmp_path / "f.tlog")
    log = read_flight_log(tmp_path / "f.tlog", ORIGIN)
    np.testing.assert_allclose(log.vertical_speed_mps, 0.0)   # vz = 0 in fake_flight
    assert log.position_source == "GLOBAL_POSITION_INT"
    np.testing.assert_allclose(log.battery_power.value, 22.2 * 1.0)   # 22.2 V, 100 cA
