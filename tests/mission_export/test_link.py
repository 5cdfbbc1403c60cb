"""The pymavlink GCS mission client against independent MAVLink peers on loopback.

The vehicle side is MAVSDK's own autopilot-side mission server (``MissionRawServer``, C++), not our code, and the
project's mock vehicle for rejections.  A seeded lossy UDP relay between the two exercises the retries.
"""
from __future__ import annotations

import random
import select
import socket
import threading
import time
from dataclasses import replace

import numpy as np
import pytest

from mission_export.items import MissionItem
from mission_export.gcs.mission import MissionUploadError, WireItem, decode_xy, encode_xy
from mission_export.gcs.vehicle import VehicleLink
from mission_export.gcs.connection import VehicleLinkError, pymavlink_url, result_name

pytestmark = pytest.mark.timeout(60)


#: A waypoint at home's position, 100 m up: what Item() changes from.
WAYPOINT = dict(frame=3, command=16, current=0, autocontinue=1, param1=0.0, param2=2.0, param3=0.0, param4=0.0,
                x=47.397742, y=8.545594, z=100.0)


def Item(seq: int, **fields) -> MissionItem:  # noqa: N802 - reads as the record it makes
    return MissionItem(seq=seq, **{**WAYPOINT, **fields})


def mission(n: int, seed: int = 0) -> list[Item]:
    rng = np.random.default_rng(seed)
    items = [Item(0, frame=0, z=488.0)]
    for i in range(1, n):
        items.append(Item(i, param1=float(rng.integers(0, 5)), x=47.397742 + rng.uniform(-0.01, 0.01),
                          y=8.545594 + rng.uniform(-0.01, 0.01), z=float(rng.uniform(50, 120))))
    items.insert(1, Item(1, command=178, frame=2, param1=1.0, param2=18.4, x=0.0, y=0.0, z=0.0))
    return [replace(it, seq=i) for i, it in enumerate(items)]


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class MavsdkAutopilot:
    """MAVSDK acting as a vehicle: its mission server receives uploads and answers downloads."""

    def __init__(self, system_id: int = 7):
        from mavsdk import ComponentType
        from mavsdk.mavsdk import Configuration, Mavsdk
        from mavsdk.plugins.mission_raw_server import MissionRawServer

        cfg = Configuration.create_with_component_type(ComponentType.AUTOPILOT)
        cfg.system_id = system_id
        self.port = free_udp_port()
        self.sdk = Mavsdk(cfg)
        self.sdk.add_any_connection(f"udpin://127.0.0.1:{self.port}")
        self.server = MissionRawServer(self.sdk.server_component(0))
        self.received: list = []
        self.server.subscribe_incoming_mission(lambda result, plan, *_: self.received.append((result, plan)))

    def close(self) -> None:
        self.sdk.destroy()


@pytest.fixture
def autopilot():
    ap = MavsdkAutopilot()
    yield ap
    ap.close()


class LossyRelay:
    """UDP relay dropping each datagram with probability ``loss`` (seeded), both directions."""

    def __init__(self, target_port: int, loss: float, seed: int = 1):
        self.rng = random.Random(seed)
        self.loss = loss
        self.target = ("127.0.0.1", target_port)
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.client = None
        self.dropped = self.passed = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self) -> None:
        while not self.stop.is_set():
            ready, _, _ = select.select([self.front, self.back], [], [], 0.05)
            for s in ready:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                if s is self.front:
                    self.client = addr
                dest = self.target if s is self.front else self.client
                if dest is None:
                    continue
                if self.rng.random() < self.loss:
                    self.dropped += 1
                    continue
                self.passed += 1
                (self.back if s is self.front else self.front).sendto(data, dest)

    def close(self) -> None:
        self.stop.set()
        self.thread.join()
        self.front.close()
        self.back.close()


def received_items(autopilot: MavsdkAutopilot) -> list[WireItem]:
    result, plan = autopilot.received[-1]
    return [WireItem.from_message(m) for m in plan.mission_items]


def wait_for(predicate, timeout_s: float = 3.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


def test_upload_arrives_at_mavsdk_vehicle_field_by_field_and_verifies(autopilot):
    items = mission(12)
    with VehicleLink(f"udp://127.0.0.1:{autopilot.port}", name="a") as link:
        ident = link.wait_heartbeat(5)
        assert ident.system_id == 7 and ident.component_id == 1
        assert link.upload_mission(items) is True
        assert wait_for(lambda: autopilot.received)
        # what the independent peer stored equals what we meant to send, item by item
        assert received_items(autopilot) == [WireItem.from_item(it) for it in items]
        downloaded = link.verify_mission(items)
        assert downloaded == [WireItem.from_item(it) for it in items]


def test_verify_names_the_item_that_differs(autopilot):
    items = mission(6)
    with VehicleLink(f"udp://127.0.0.1:{autopilot.port}", name="b") as link:
        link.wait_heartbeat(5)
        link.upload_mission(items)
        changed = list(items)
        changed[4] = replace(items[4], z=items[4].z + 1.0)
        with pytest.raises(MissionUploadError, match=r"vehicle b: item 4 .*differs.*z: "):
            link.verify_mission(changed)


def test_upload_survives_ten_percent_loss_both_ways(autopilot):
    relay = LossyRelay(autopilot.port, loss=0.10, seed=3)
    items = mission(25, seed=2)
    try:
        with VehicleLink(f"udp://127.0.0.1:{relay.port}", name="lossy") as link:
            link.wait_heartbeat(10)
            link.upload_mission(items)
            assert wait_for(lambda: autopilot.received)
            assert received_items(autopilot) == [WireItem.from_item(it) for it in items]
            for attempt in range(3):  # a download may run out of retries on a lossy link; the data never differs
                try:
                    assert link.verify_mission(items) == [WireItem.from_item(it) for it in items]
                    break
                except MissionUploadError as exc:
                    assert "timed out" in str(exc)
            else:
                pytest.fail("three downloads in a row timed out")
    finally:
        relay.close()
    assert relay.dropped > 5  # the loss really happened


def test_no_vehicle_is_a_clear_error_naming_it():
    port = free_udp_port()
    with VehicleLink(f"udp://127.0.0.1:{port}", name="ghost") as link:
        with pytest.raises(VehicleLinkError, match=rf"vehicle ghost: no heartbeat from udp://127.0.0.1:{port}"):
            link.wait_heartbeat(0.5)


def test_wire_encoding_round_trips_and_names_results():
    assert encode_xy(3, 47.3977421) == 473977421
    assert decode_xy(3, encode_xy(3, 47.3977421)) == pytest.approx(47.3977421, abs=1e-7)
    assert encode_xy(1, 12.34567) == 123457  # local frames: metres * 1e4
    assert encode_xy(2, 7.0) == 7 and encode_xy(3, float("nan")) == 0
    assert result_name("MAV_MISSION_RESULT", 6) == "MAV_MISSION_INVALID_PARAM1"
    assert result_name("MAV_MISSION_RESULT", 200) == "MAV_MISSION_RESULT(200)"
    assert pymavlink_url("udp://127.0.0.1:14540") == "udpout:127.0.0.1:14540"
    assert pymavlink_url("127.0.0.1:14540") == "udpout:127.0.0.1:14540"
    assert pymavlink_url("udpin:0.0.0.0:14550") == "udpin:0.0.0.0:14550"


def test_a_udp_link_asks_for_a_receive_buffer_that_holds_a_burst_of_telemetry():
    """The default ~200 KB dropped 0.4 % of a fast mock's stream on a loaded machine (a tlog test saw it)."""
    import socket

    from mission_export.gcs.connection import UDP_RECEIVE_BUFFER
    from mission_export.gcs.vehicle import VehicleLink

    with open("/proc/sys/net/core/rmem_max") as f:
        cap = int(f.read())
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    link = VehicleLink(f"udpin:127.0.0.1:{port}", name="buffer")
    try:
        got = link._conn.port.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    finally:
        link.close()
    assert got >= min(UDP_RECEIVE_BUFFER, cap)      # Linux reports twice what it grants
