"""The telemetry log, recording side: every message of a vehicle to a ``.tlog`` as it arrives.

A ``.tlog`` is pymavlink's (and MAVProxy's) telemetry log: for every message an 8-byte big-endian microsecond
UNIX timestamp followed by the raw MAVLink frame exactly as received (MAVLINK.md, "Independent tools").  Frames
keep their sequence numbers, so ``mavloss.py`` measures the link loss from the file.  :class:`TlogRecorder`
writes one message at a time and flushes, so a log cut off by a vehicle that stops answering is still complete up
to its last message.  :class:`TlogRelay` is a recording UDP relay for clients that own their socket (MAVSDK):
the client talks to the relay, the relay to the vehicle, and every frame the vehicle sends goes into the log.
Reading a log back is :mod:`mission_export.telemetry`'s.
"""
from __future__ import annotations

import os
import select
import socket
import struct
import threading
import time
from pathlib import Path
from typing import Any, Callable

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from .connection import UDP_RECEIVE_BUFFER  # noqa: E402

mavlink = mavutil.mavlink


def tlog_frame(msg: Any, unix_time_s: float | None = None) -> bytes:
    """One tlog record: ``>Q`` microseconds since the UNIX epoch, then the raw frame."""
    t = time.time() if unix_time_s is None else unix_time_s
    return struct.pack(">Q", int(t * 1e6)) + bytes(msg.get_msgbuf())


class TlogRecorder:
    """Append messages to a ``.tlog`` file, flushing each one (thread-safe; usable as a listener callable)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")
        self._lock = threading.Lock()
        self.count = 0

    def __call__(self, msg: Any) -> None:
        self.write(msg)

    def write(self, msg: Any, unix_time_s: float | None = None) -> None:
        record = tlog_frame(msg, unix_time_s)
        with self._lock:
            if self._file.closed:
                return
            self._file.write(record)
            self._file.flush()
            self.count += 1

    def close(self) -> None:
        with self._lock:
            if not self._file.closed:
                self._file.close()

    def __enter__(self) -> "TlogRecorder":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def udp_socket() -> socket.socket:
    """A UDP socket with room for a second or two of a fast vehicle's telemetry while this process is busy (the
    ~200 KB default dropped frames of a mock at 100x beside MAVSDK's threads); the kernel caps it at
    net.core.rmem_max."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RECEIVE_BUFFER)
    return sock


RELAY_SYSTEM_ID = 255
RELAY_COMPONENT_ID = mavlink.MAV_COMP_ID_USER1


class _Sink:
    """File-like buffer for a pymavlink encoder."""

    def __init__(self) -> None:
        self.buf = b""

    def write(self, data: bytes) -> None:
        self.buf += bytes(data)

    def take(self) -> bytes:
        data, self.buf = self.buf, b""
        return data


class RecordingRelay:
    """The client side of a recording relay (shared by :class:`TlogRelay` and the MAVSDK client's TCP / udpin
    relay): a UDP socket on 127.0.0.1 the client sends to (:attr:`client_url`), a pymavlink parser that hands
    every frame from the vehicle to the listeners, the relay's own messages to the vehicle, and the thread.
    Subclasses open the vehicle side, then call :meth:`_start`, and define ``_vehicle_sockets``,
    ``_from_vehicle_socket`` and ``_to_vehicle``."""

    def _start(self, on_message: list[Callable[[Any], None]] | None) -> None:
        self.listeners = list(on_message or [])
        self._client_sock = udp_socket()
        self._client_sock.bind(("127.0.0.1", 0))
        self.port = self._client_sock.getsockname()[1]
        self._client_addr: tuple[str, int] | None = None
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._own: Any = None
        self.last_message_time: float | None = None
        self.messages_received = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name=f"relay-{self.name}", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        """Client datagrams go to the vehicle, whatever the vehicle side yields goes to the listeners and on."""
        while not self._stop.is_set():
            socks = [self._client_sock, *self._vehicle_sockets()]
            try:
                ready, _, _ = select.select(socks, [], [], 0.1)
            except (OSError, ValueError):
                return
            for s in ready:
                if s is self._client_sock:
                    try:
                        data, self._client_addr = s.recvfrom(65535)
                    except OSError:
                        continue
                    self._to_vehicle(data)
                    continue
                data = self._from_vehicle_socket(s)
                if data:
                    self._from_vehicle(data)

    def _vehicle_sockets(self) -> list[socket.socket]:  # pragma: no cover - defined by every subclass
        raise NotImplementedError

    def _from_vehicle_socket(self, sock: socket.socket) -> bytes | None:  # pragma: no cover - every subclass
        """Read what the vehicle sent on ``sock`` (None: nothing usable now)."""
        raise NotImplementedError

    def _to_vehicle(self, data: bytes) -> None:  # pragma: no cover - defined by every subclass
        raise NotImplementedError

    def send_to_vehicle(self, method: str, *args: Any) -> None:
        """Send a message of the relay's own (system 255, component USER1) to the vehicle, e.g. a stream rate."""
        if self._own is None:
            self._own = mavlink.MAVLink(_Sink(), srcSystem=RELAY_SYSTEM_ID, srcComponent=RELAY_COMPONENT_ID)
        getattr(self._own, method)(*args)
        self._to_vehicle(self._own.file.take())

    @property
    def client_url(self) -> str:
        """Where the client should send (MAVSDK connection string)."""
        return f"udpout://127.0.0.1:{self.port}"

    def _from_vehicle(self, data: bytes) -> None:
        """A datagram from the vehicle: hand its messages to the listeners, then pass it on to the client."""
        self._record(data)
        if self._client_addr is not None:
            try:
                self._client_sock.sendto(data, self._client_addr)
            except OSError:
                pass

    def _record(self, data: bytes) -> None:
        try:
            messages = self._parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a corrupt datagram is skipped, like any GCS does
            return
        for msg in messages:
            if msg.get_type() == "BAD_DATA":
                continue
            self.last_message_time = time.monotonic()
            self.messages_received += 1
            for listener in self.listeners:
                listener(msg)

    def seconds_since_last_message(self) -> float:
        if self.last_message_time is None:
            return float("inf")
        return time.monotonic() - self.last_message_time

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._client_sock.close()
        self._vehicle_sock.close()


class TlogRelay(RecordingRelay):
    """A recording UDP relay between a client that owns its own socket (MAVSDK) and one vehicle.

    The client sends to ``127.0.0.1:self.port``; datagrams are forwarded to ``vehicle`` (host, port); every
    datagram from the vehicle is parsed with pymavlink, each frame of ``vehicle``'s messages is handed to
    ``on_message`` (a :class:`TlogRecorder`, progress) and the datagram goes on to the client unchanged.
    """

    def __init__(self, vehicle: tuple[str, int], on_message: list[Callable[[Any], None]] | None = None,
                 name: str = ""):
        self.vehicle = vehicle
        self.name = name or f"{vehicle[0]}:{vehicle[1]}"
        self._vehicle_sock = udp_socket()
        self._vehicle_sock.bind(("127.0.0.1", 0))
        self._start(on_message)

    def _to_vehicle(self, data: bytes) -> None:
        try:
            self._vehicle_sock.sendto(data, self.vehicle)
        except OSError:
            pass

    def _vehicle_sockets(self) -> list[socket.socket]:
        return [self._vehicle_sock]

    def _from_vehicle_socket(self, sock: socket.socket) -> bytes | None:
        try:
            return sock.recvfrom(65535)[0]
        except OSError:  # ECONNREFUSED from a vehicle that went away, or closed
            return None
