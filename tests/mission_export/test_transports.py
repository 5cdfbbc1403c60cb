"""Vehicle addresses: both clients reach a vehicle over UDP (it listens, or it sends to us) and TCP (its
server, as ArduPilot SITL on 5760 + 10 * instance), with the tlog recorded; a kind a client cannot use is refused
at once in one line naming the address and the kinds it takes (exit 2 on the command line)."""
from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ebtas_mav.plan import save_plan
from mission_export.export import build_missions
from mission_export.gcs.flight import FlightOptions, fly_fleet
from mission_export.gcs.connection import AddressError, VehicleLinkError, parse_address, pymavlink_url
from mission_export.gcs.vehicle import VehicleLink
from mission_export.gcs.mavsdk_client import MavsdkVehicle
from mission_export.telemetry import link_loss
from sitl_mock import MockVehicle, VehicleConfig
from ebtas_mav.handmade import small_scenario, straight_plan

pytestmark = pytest.mark.timeout(120)
ROOT = Path(__file__).resolve().parents[2]
EBTAS = [sys.executable, "-m", "ebtas_mav.cli"]
CLIENTS = ["pymavlink", "mavsdk"]


@pytest.fixture(scope="module")
def plan():
    return straight_plan(small_scenario(scale=1.0))


def free_port(kind=socket.SOCK_DGRAM) -> int:
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_address_forms_per_client():
    assert parse_address("tcp:127.0.0.1:5760", "mavsdk").kind == "tcp"
    assert parse_address("tcpout://127.0.0.1:5760", "mavsdk").pymavlink == "tcp:127.0.0.1:5760"
    assert parse_address("udpin:0.0.0.0:14550", "mavsdk").kind == "udpin"
    assert parse_address("127.0.0.1:14550", "mavsdk").pymavlink == "udpout:127.0.0.1:14550"
    assert pymavlink_url("udp://127.0.0.1:14540") == "udpout:127.0.0.1:14540"
    assert pymavlink_url("tcpin:0.0.0.0:5760") == "tcpin:0.0.0.0:5760"
    assert pymavlink_url("/dev/ttyUSB0,57600") == "/dev/ttyUSB0,57600"


@pytest.mark.parametrize("client, address", [("mavsdk", "tcpin:127.0.0.1:5760"), ("mavsdk", "/dev/ttyUSB0"),
                                             ("mavsdk", "serial:///dev/ttyACM0"), ("pymavlink", "http://x:80"),
                                             ("pymavlink", "tcp:127.0.0.1"), ("mavsdk", "udp:127.0.0.1:99999")])
def test_a_kind_the_client_cannot_use_is_one_line_at_once(client, address):
    started = time.monotonic()
    with pytest.raises(AddressError) as err:
        (MavsdkVehicle if client == "mavsdk" else VehicleLink)(address, name="a")
    assert time.monotonic() - started < 0.5
    message = str(err.value)
    assert "\n" not in message and message.startswith(f"vehicle address {address!r}: ")
    assert f"for --client {client}; it takes udp:HOST:PORT" in message and "tcp:HOST:PORT" in message
    assert err.value.exit_code == 2
    with pytest.raises(AddressError):  # fly_fleet checks every address before anything flies
        fly_fleet({"a": []}, {"a": address}, Path("/nonexistent"), FlightOptions(client=client), {"a": 1.0})


def test_cli_refuses_a_bad_address_kind_with_exit_2(plan, tmp_path):
    save_plan(plan, tmp_path / "plan.json")
    started = time.monotonic()
    proc = subprocess.run(EBTAS + ["fly", str(tmp_path), "--connect", "tcpin:127.0.0.1:5810", "tcp:127.0.0.1:5820",
                                   "--client", "mavsdk"], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ebtas: error: vehicle address 'tcpin:127.0.0.1:5810': ")
    assert time.monotonic() - started < 15


def test_a_tcp_vehicle_that_is_not_there_is_a_clear_error_at_once():
    port = free_port(socket.SOCK_STREAM)
    started = time.monotonic()
    with pytest.raises(VehicleLinkError, match=rf"vehicle a: cannot connect to tcp:127.0.0.1:{port}: "):
        MavsdkVehicle(f"tcp:127.0.0.1:{port}", name="a")
    assert time.monotonic() - started < 4


@pytest.mark.parametrize("kind", ["tcp", "udpin"])
def test_mavsdk_uploads_over_tcp_and_udpin_and_records(plan, kind):
    items = list(build_missions(plan)["a"].items)
    if kind == "tcp":
        cfg = VehicleConfig(port=0, transport="tcp", speedup=20)
        address = None
    else:  # the vehicle pushes its stream to us; we listen there
        listen = free_port()
        cfg = VehicleConfig(port=0, speedup=20, gcs=("127.0.0.1", listen))
        address = f"udpin:127.0.0.1:{listen}"
    seen = []
    with MockVehicle(cfg) as v:
        address = address or v.address
        with MavsdkVehicle(address, name="a", on_message=[seen.append]) as s:
            assert s.wait_heartbeat(8).system_id == 1
            s.upload_mission(items)
            s.verify_mission(items)
            assert s.messages_received == len(seen) > 0
    assert {"HEARTBEAT", "MISSION_REQUEST_INT", "MISSION_ACK", "MISSION_ITEM_INT"} <= {m.get_type() for m in seen}


@pytest.mark.e2e
@pytest.mark.parametrize("client", CLIENTS)
def test_both_clients_fly_ebtas_mock_over_tcp(plan, client, tmp_path):
    """`ebtas mock --tcp` (refusing uploads at boot by default) and `ebtas fly --connect tcp:...` as a user runs
    them; every message the client received is in the tlog."""
    save_plan(plan, tmp_path / "plan.json")
    base = free_port(socket.SOCK_STREAM)
    mock = subprocess.Popen(EBTAS + ["mock", "--tcp", "--vehicles", "2", "--base-port", str(base), "--speedup", "50"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        lines = [mock.stdout.readline() for _ in range(2)]
        assert lines[0].startswith(f"vehicle 1: tcp:127.0.0.1:{base} "), lines
        started = time.monotonic()
        proc = subprocess.run(EBTAS + ["fly", str(tmp_path), "--connect", f"tcp:127.0.0.1:{base}",
                                       f"tcp:127.0.0.1:{base + 1}", "--client", client, "--speedup", "50",
                                       "--no-plot"], capture_output=True, text=True, timeout=100, cwd=ROOT)
        wall = time.monotonic() - started
    finally:
        mock.terminate()
        _, err = mock.communicate(timeout=10)
    assert "uploads refused (MAV_MISSION_NO_SPACE) for the first 50 simulated s" in err
    outcomes = json.loads((tmp_path / "flight" / "outcomes.json").read_text())
    assert [o["status"] for o in outcomes] == ["completed", "completed"], (proc.stdout, proc.stderr)
    for o in outcomes:
        assert o["last_item_reached"] == o["items_total"] - 1
        assert link_loss(o["tlog"])[(o["system_id"], 1)][0] == o["messages"] > 100
    assert wall < 60
