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

from mission_export.geodesy import horizontal_to_geodetic  # noqa: E402
from mission_export.telemetry import TlogRecorder, TlogRelay, link_loss, read_flight_log  # noqa: E402
from test_report_plans import ORIGIN  # noqa: E402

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
