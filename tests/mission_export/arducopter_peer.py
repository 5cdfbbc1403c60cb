"""A small scripted ArduCopter-like vehicle for the client tests: pymavlink over a loopback UDP socket, written
from the measurements in ../shared/ardupilot-sitl/README.md, sharing no code with ``sitl_mock`` or the clients.

* It refuses ``MISSION_COUNT`` with ``MAV_MISSION_NO_SPACE`` for ``refuse_s`` wall seconds after it starts.
* It stores items as ArduCopter 4.5.6 returns them: item 0 is its home, DO_CHANGE_SPEED has frame 0 and no
  position, NAV_WAYPOINT param 2 is 0 and param 1 whole seconds, NAV_LAND param 4 is 1, frame 6 comes back 3,
  altitudes in whole centimetres.  ``tamper(items)`` may change the stored list (a vehicle holding a different
  mission).
* On ``MISSION_START`` it plays its progress as ArduCopter does: ``MISSION_CURRENT`` per nav item, ``STATUSTEXT``
  "Reached command #N" for each reached nav item, and ``MISSION_ITEM_REACHED`` naming the DO item that follows a
  waypoint instead of the waypoint (and nothing for some waypoints).  At the final NAV_LAND it reports
  LANDING, then ON_GROUND, without reporting the land item reached, and stays armed for ``disarm_after_s``.
"""
from __future__ import annotations

import math
import os
import socket
import threading
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

M = mavutil.mavlink
HOME = (47.397742, 8.545594, 488.0)


class _Out:
    def __init__(self, peer: "ArduCopterPeer"):
        self.peer = peer

    def write(self, data: bytes) -> None:
        if self.peer.client is not None:
            try:
                self.peer.sock.sendto(bytes(data), self.peer.client)
            except OSError:
                pass


def stored_like_arducopter(msg) -> tuple:
    """(frame, command, p1..p4, x, y, z) of an uploaded MISSION_ITEM_INT as ArduCopter returns it."""
    p = [msg.param1, msg.param2, msg.param3, msg.param4]
    frame, x, y, z = {6: 3, 5: 0, 11: 10}.get(msg.frame, msg.frame), msg.x, msg.y, math.trunc(msg.z * 100) / 100
    if msg.seq == 0:
        return (0, 16, 0.0, 0.0, 0.0, 0.0, round(HOME[0] * 1e7), round(HOME[1] * 1e7), HOME[2])
    if msg.command == 178:
        return (0, 178, float(int(p[0])), p[1], p[2], 0.0, 0, 0, 0.0)
    if msg.command == 16:
        p = [float(math.trunc(p[0])), 0.0, 0.0, 0.0]
    elif msg.command == 21:
        p = [p[0], 0.0, 0.0, 1.0]
    elif msg.command == 22:
        p = [p[0], 0.0, 0.0, 0.0]
    return (frame, msg.command, *p, x, y, z)


class ArduCopterPeer:
    def __init__(self, refuse_s: float = 0.0, step_s: float = 0.05, disarm_after_s: float = 60.0,
                 system_id: int = 1):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.02)
        self.port = self.sock.getsockname()[1]
        self.address = f"udp:127.0.0.1:{self.port}"
        self.client = None
        self.mav = M.MAVLink(_Out(self), srcSystem=system_id, srcComponent=1)
        self.parser = M.MAVLink(None)
        self.parser.robust_parsing = True
        self.refuse_s, self.step_s, self.disarm_after_s = refuse_s, step_s, disarm_after_s
        self.t0 = time.monotonic()
        self.items: list[tuple] = []
        self._incoming: list[tuple] | None = None
        self._count = 0
        self.refused = 0
        self.armed = False
        self.script: list = []
        self.sent: list[tuple] = []  # (kind, value) of the progress messages sent
        self.tamper = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.sock.close()

    # ------------------------------------------------------------------ loop
    def _loop(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
                self.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, 3,
                                        M.MAV_STATE_ACTIVE)
                next_hb = now + 0.5
            while self.script and self.script[0][0] <= now:
                _, action = self.script.pop(0)
                action()
            try:
                data, addr = self.sock.recvfrom(65535)
            except (socket.timeout, OSError):
                continue
            self.client = addr
            for msg in self.parser.parse_buffer(data) or []:
                self._handle(msg)

    def _handle(self, msg) -> None:
        t = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if t == "MISSION_COUNT":
            if time.monotonic() - self.t0 < self.refuse_s:
                self.refused += 1
                self.mav.mission_ack_send(*src, M.MAV_MISSION_NO_SPACE, 0)
                return
            self._incoming, self._count = [], msg.count
            self.mav.mission_request_int_send(*src, 0, 0)
        elif t == "MISSION_ITEM_INT" and self._incoming is not None:
            if msg.seq == len(self._incoming):
                self._incoming.append(stored_like_arducopter(msg))
            if len(self._incoming) < self._count:
                self.mav.mission_request_int_send(*src, len(self._incoming), 0)
            else:
                self.items, self._incoming = self._incoming, None
                if self.tamper is not None:
                    self.items = self.tamper(self.items)
                self.mav.mission_ack_send(*src, M.MAV_MISSION_ACCEPTED, 0)
        elif t == "MISSION_REQUEST_LIST":
            self.mav.mission_count_send(*src, len(self.items), 0)
        elif t == "MISSION_REQUEST_INT" and 0 <= msg.seq < len(self.items):
            f, c, p1, p2, p3, p4, x, y, z = self.items[msg.seq]
            self.mav.mission_item_int_send(*src, msg.seq, f, c, int(msg.seq == 0), 1, p1, p2, p3, p4, x, y, z, 0)
        elif t in ("COMMAND_LONG", "COMMAND_INT"):
            self.mav.command_ack_send(msg.command, M.MAV_RESULT_ACCEPTED)
            if msg.command == M.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed = msg.param1 == 1
                if not self.armed:
                    self.script.clear()
            elif msg.command == M.MAV_CMD_MISSION_START and not self.script:
                self._play()

    # ------------------------------------------------------------------ progress, as ArduCopter reports it
    def _send(self, kind: str, value) -> None:
        self.sent.append((kind, value))
        if kind == "current":
            self.mav.mission_current_send(value)
        elif kind == "text":
            self.mav.statustext_send(M.MAV_SEVERITY_INFO, f"Reached command #{value}".encode())
        elif kind == "reached":
            self.mav.mission_item_reached_send(value)
        elif kind == "landed":
            self.mav.extended_sys_state_send(0, value)
        elif kind == "disarm":
            self.armed = False

    def _play(self) -> None:
        commands = [it[1] for it in self.items]
        t = time.monotonic()
        steps = [("landed", M.MAV_LANDED_STATE_TAKEOFF)]
        nav = [k for k in range(1, len(commands)) if commands[k] != 178]
        for i, k in enumerate(nav):
            steps.append(("current", k))
            if k == len(commands) - 1:  # the final landing: reported by its states only
                steps += [("landed", M.MAV_LANDED_STATE_LANDING), ("landed", M.MAV_LANDED_STATE_ON_GROUND)]
                break
            steps.append(("text", k))
            follows_do = k + 1 < len(commands) and commands[k + 1] == 178
            if follows_do:
                steps.append(("reached", k + 1))  # the DO item after the waypoint, not the waypoint
            elif i % 2 == 0:
                steps.append(("reached", k))      # some waypoints only by STATUSTEXT
            if i == 0:
                steps.append(("landed", M.MAV_LANDED_STATE_IN_AIR))
        for n, (kind, value) in enumerate(steps):
            self.script.append((t + (n + 1) * self.step_s, lambda k=kind, v=value: self._send(k, v)))
        self.script.append((t + (len(steps) + 1) * self.step_s + self.disarm_after_s,
                            lambda: self._send("disarm", None)))
