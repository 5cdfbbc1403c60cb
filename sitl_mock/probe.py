"""A small pymavlink ground station that probes a vehicle: the raw mission protocol and commands, written from
the MAVLink specification, independent of the mock vehicle's code (it imports no other ``sitl_mock`` module,
which ``tests/test_layering.py`` holds) and of the project's own client (``mission_export.gcs``).  The mock's
tests and ``benchmarks/mock.py`` exercise the vehicle with it."""
from __future__ import annotations

import os
import random
import socket
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

M = mavutil.mavlink


class Gcs:
    def __init__(self, address: str, system_id: int = 255, signing_key: bytes | None = None):
        transport, host, port = address.split(":")
        url = f"udpout:{host}:{port}" if transport == "udp" else f"tcp:{host}:{port}"
        self.conn = mavutil.mavlink_connection(url, source_system=system_id, source_component=190)
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True)
        self.target = None
        self.messages: list = []

    def close(self) -> None:
        self.conn.close()

    def heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def wait_heartbeat(self, timeout: float = 5.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.heartbeat()
            msg = self.recv("HEARTBEAT", timeout=0.5)
            if msg is not None:
                self.target = msg.get_srcSystem()
                return msg
        return None

    def recv(self, kinds, timeout: float = 2.0, cond=None):
        if isinstance(kinds, str):
            kinds = {kinds}
        end = time.monotonic() + timeout
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return None
            msg = self.conn.recv_match(blocking=True, timeout=min(left, 0.2))
            if msg is None:
                continue
            self.messages.append(msg)
            if msg.get_type() in kinds and (cond is None or cond(msg)):
                return msg

    # ------------------------------------------------------------------ mission protocol (client side)
    def upload(self, items: list[dict], timeout: float = 60.0, resend_s: float = 0.1, stop_after: int | None = None):
        """Upload; returns the MISSION_ACK type (or None on timeout).  Resends the last answer when nothing new
        comes within ``resend_s`` (a robust client, like MAVSDK/QGC).  ``stop_after``: go silent after sending
        that many distinct items (an abandoned upload)."""
        mav = self.conn.mav
        n = len(items)
        mav.mission_count_send(self.target, 1, n, 0)
        end = time.monotonic() + timeout
        last_sent = None
        sent = set()
        while time.monotonic() < end:
            msg = self.recv({"MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"}, timeout=resend_s)
            if msg is None:
                if stop_after is not None and len(sent) >= stop_after:
                    return None
                if last_sent is None:
                    mav.mission_count_send(self.target, 1, n, 0)
                else:
                    self._send_item(items, last_sent)
                continue
            if msg.get_type() == "MISSION_ACK":
                return msg.type
            seq = msg.seq
            if stop_after is not None and len(sent) >= stop_after and seq not in sent:
                return None
            self._send_item(items, seq)
            sent.add(seq)
            last_sent = seq
        return None

    def _send_item(self, items, seq: int) -> None:
        it = items[seq]
        self.conn.mav.mission_item_int_send(self.target, 1, seq, it["frame"], it["command"], it.get("current", 0),
                                            it.get("autocontinue", 1), it.get("p1", 0.0), it.get("p2", 0.0),
                                            it.get("p3", 0.0), it.get("p4", 0.0), it.get("x", 0), it.get("y", 0),
                                            it.get("z", 0.0), 0)

    def download(self, timeout: float = 60.0, retry_s: float = 0.1) -> list | None:
        mav = self.conn.mav
        end = time.monotonic() + timeout
        count = None
        while count is None and time.monotonic() < end:
            mav.mission_request_list_send(self.target, 1, 0)
            msg = self.recv("MISSION_COUNT", timeout=retry_s * 3)
            if msg is not None:
                count = msg.count
        if count is None:
            return None
        out = []
        while len(out) < count and time.monotonic() < end:
            mav.mission_request_int_send(self.target, 1, len(out), 0)
            msg = self.recv("MISSION_ITEM_INT", timeout=retry_s, cond=lambda m, s=len(out): m.seq == s)
            if msg is not None:
                out.append(msg)
        mav.mission_ack_send(self.target, 1, M.MAV_MISSION_ACCEPTED, 0)
        return out if len(out) == count else None

    # ------------------------------------------------------------------ commands
    def command(self, command: int, *params: float, timeout: float = 3.0, retries: int = 5):
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(retries):
            self.conn.mav.command_long_send(self.target, 1, command, attempt, *p)
            ack = self.recv("COMMAND_ACK", timeout=timeout / retries, cond=lambda m: m.command == command)
            if ack is not None:
                return ack.result
        return None


def item(command: int, x: int = 0, y: int = 0, z: float = 0.0, frame: int = 6, **params) -> dict:
    return {"command": command, "frame": frame, "x": x, "y": y, "z": z, **params}


def free_port_block(n: int) -> int:
    """A base port with ``n`` consecutive free UDP ports on 127.0.0.1 (for vehicles started as processes)."""
    for _ in range(100):
        base = random.randint(20000, 60000)
        socks = []
        try:
            for k in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free block of UDP ports")
