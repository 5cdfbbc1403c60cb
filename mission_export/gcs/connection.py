"""The connection to one vehicle (MAVSDK's ``Mavsdk`` + ``System``): its address, the socket, a reader thread that
hands every message to the listeners and the protocol messages to a mailbox, the 1 Hz GCS heartbeat, and the
vehicle's identity from its heartbeat.  The microservices (:mod:`.mission`, :mod:`.fence`, :mod:`.commands`,
:mod:`.params`) run their exchanges over it; :class:`~mission_export.gcs.vehicle.VehicleLink` composes them.

Addresses (:func:`parse_address`, shared with the MAVSDK client): ``udp:HOST:PORT`` / ``udp://`` / ``udpout:`` /
``HOST:PORT`` (the vehicle listens there), ``udpin:HOST:PORT`` (we listen, the vehicle sends to us),
``tcp:HOST:PORT`` / ``tcp://`` / ``tcpout://`` (the vehicle's TCP server, e.g. ArduPilot SITL on 5760 +
10 * instance), and for pymavlink also ``tcpin:`` and serial devices.  Anything else is refused at once with
:class:`AddressError` (exit 2), naming the address and the kinds the client takes.
"""
from __future__ import annotations

import os
import queue
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterable

os.environ.setdefault("MAVLINK20", "1")  # MAVLink 2 (mission_type) must be chosen before mavutil is imported

from pymavlink import mavutil  # noqa: E402

from ebtas_mav.errors import EbtasError  # noqa: E402

from .patience import PATIENCE, Patience  # noqa: E402

mavlink = mavutil.mavlink

#: Wall seconds to wait for a vehicle's first heartbeat.
HEARTBEAT_WAIT_S = 10.0
#: Wall seconds during which a transient reject of the item count is retried (ArduCopter: some seconds after boot).
STARTUP_RETRY_S = 10.0
GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = mavlink.MAV_COMP_ID_MISSIONPLANNER
#: receive buffer asked for a UDP link (bytes; see Connection)
UDP_RECEIVE_BUFFER = 1 << 20
#: The messages protocol calls wait for (they go to the connection's mailbox as well as to the listeners).
PROTOCOL_MESSAGES = frozenset({"MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_COUNT",
                               "MISSION_ITEM_INT", "MISSION_ITEM", "COMMAND_ACK"})


class AddressError(EbtasError, ValueError):
    """A vehicle address of a kind the chosen client cannot use; names the address and the kinds it takes."""

    exit_code = 2


#: Address kinds and how a user writes them.
ADDRESS_FORMS = {
    "udpout": "udp:HOST:PORT (the vehicle listens; also udp://, udpout:, HOST:PORT)",
    "udpin": "udpin:HOST:PORT (the vehicle sends to us)",
    "tcp": "tcp:HOST:PORT (the vehicle's TCP server; also tcp://, tcpout://)",
    "tcpin": "tcpin:HOST:PORT (we are the TCP server)",
    "serial": "a serial device (/dev/..., COMn[,BAUD])",
}
#: The kinds each client takes.
CLIENT_ADDRESS_KINDS = {"pymavlink": ("udpout", "udpin", "tcp", "tcpin", "serial"),
                        "mavsdk": ("udpout", "udpin", "tcp")}
_PREFIXES = (("udpout://", "udpout"), ("udpout:", "udpout"), ("udp://", "udpout"), ("udp:", "udpout"),
             ("udpin://", "udpin"), ("udpin:", "udpin"), ("tcpout://", "tcp"), ("tcp://", "tcp"),
             ("tcp:", "tcp"), ("tcpin://", "tcpin"), ("tcpin:", "tcpin"))


class Mailbox:
    """What the reader thread hands to a protocol client: a queue that the client drains when an exchange begins
    and takes the next wanted entry from, waiting at most so long."""

    def __init__(self):
        self._queue: "queue.Queue[Any]" = queue.Queue()

    def put(self, entry: Any) -> None:
        self._queue.put(entry)

    def drain(self) -> None:
        while True:
            try:
                self._queue.get_nowait()
            except queue.Empty:
                return

    def take(self, accept: Callable[[Any], bool], timeout_s: float) -> Any | None:
        """The next entry for which ``accept`` is true (the others are dropped), or None after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            try:
                entry = self._queue.get(timeout=left)
            except queue.Empty:
                return None
            if accept(entry):
                return entry


@dataclass(frozen=True)
class VehicleAddress:
    """A parsed vehicle address: ``kind`` (a key of :data:`ADDRESS_FORMS`), host and port (or the device)."""

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""

    @property
    def pymavlink(self) -> str:
        """The pymavlink connection string."""
        if self.kind == "serial":
            return self.device
        return f"{self.kind}:{self.host}:{self.port}"


def parse_address(address: str, client: str = "pymavlink") -> VehicleAddress:
    """Parse a vehicle address for ``client`` (``"pymavlink"`` or ``"mavsdk"``); :class:`AddressError` at once,
    naming the address and the kinds the client takes, for anything it cannot use."""
    text = address.strip()
    kinds = CLIENT_ADDRESS_KINDS.get(client, CLIENT_ADDRESS_KINDS["pymavlink"])

    def refuse(why: str = "") -> AddressError:
        return AddressError(f"vehicle address {address!r}: {why or 'not an address'} for --client {client}; it "
                            f"takes {'; '.join(ADDRESS_FORMS[k] for k in kinds)}")

    kind, rest = None, text
    for prefix, k in _PREFIXES:
        if text.startswith(prefix):
            kind, rest = k, text[len(prefix):]
            break
    if kind is None:
        if text.startswith("/") or (text.upper().startswith("COM") and text[3:4].isdigit()):
            if "serial" not in kinds:
                raise refuse("a serial device is not usable")
            return VehicleAddress("serial", device=text)
        if "://" in text or text.count(":") != 1:
            raise refuse()
        kind = "udpout"
    if kind not in kinds:
        raise refuse(f"{kind} is not usable")
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise refuse("expected HOST:PORT after the kind")
    return VehicleAddress(kind, host, int(port))


class VehicleLinkError(EbtasError):
    """No heartbeat from a vehicle, or a vehicle that stopped answering; names the vehicle and the address."""

    exit_code = 5


def result_name(enum: str, value: int) -> str:
    """``MAV_MISSION_RESULT`` / ``MAV_RESULT`` value as its MAVLink name (``"MAV_MISSION_INVALID_PARAM1"``)."""
    entry = mavlink.enums.get(enum, {}).get(int(value))
    return entry.name if entry is not None else f"{enum}({int(value)})"


@dataclass(frozen=True)
class VehicleIdentity:
    """From the first autopilot HEARTBEAT: ids and types."""

    system_id: int
    component_id: int
    autopilot: int
    vehicle_type: int

    @property
    def is_px4(self) -> bool:
        return self.autopilot == mavlink.MAV_AUTOPILOT_PX4

    @property
    def autopilot_name(self) -> str:
        return result_name("MAV_AUTOPILOT", self.autopilot)


def pymavlink_url(address: str) -> str:
    """Turn a vehicle address into a pymavlink connection string (:func:`parse_address`).

    ``udp:HOST:PORT`` (how the mock names itself), ``udp://HOST:PORT``, ``udpout:HOST:PORT`` or ``HOST:PORT``
    mean "the vehicle listens on HOST:PORT" and become ``udpout:HOST:PORT``; ``udpin:`` (we listen), ``tcp:``
    (also ``tcp://``, ``tcpout://``), ``tcpin:`` and serial devices are pymavlink's own forms.
    """
    return parse_address(address, "pymavlink").pymavlink


class Connection:
    """One GCS connection to one vehicle: reader and heartbeat threads, listeners, the protocol mailbox.

    ``on_message`` listeners get every message of the vehicle (from the reader thread); ``patience`` is how the
    exchanges over this connection wait and resend (:mod:`.patience`).  A context manager: closing stops the
    threads and the socket.
    """

    def __init__(self, address: str, name: str = "", on_message: Iterable[Callable[[Any], None]] = (),
                 source_system: int = GCS_SYSTEM_ID, source_component: int = GCS_COMPONENT_ID,
                 startup_retry_s: float = STARTUP_RETRY_S, patience: Patience = PATIENCE):
        self.address = address
        self.name = name or address
        self.startup_retry_s = startup_retry_s  #: wall seconds a transient reject of the count is retried
        self.patience = patience  #: how every exchange on this connection waits and resends
        self.listeners: list[Callable[[Any], None]] = list(on_message)
        url = pymavlink_url(address)  # AddressError at once for a kind pymavlink cannot use
        try:
            self._conn = mavutil.mavlink_connection(url, source_system=source_system,
                                                    source_component=source_component, autoreconnect=True)
        except OSError as exc:
            raise VehicleLinkError(f"vehicle {self.name}: cannot open {address}: "
                                   f"{exc.strerror or exc}") from None
        if isinstance(self._conn, mavutil.mavudp):
            # room for a second or two of telemetry while this process is busy (the default ~200 KB dropped
            # 0.4 % of a fast mock's stream on a loaded machine); the kernel caps it at net.core.rmem_max
            self._conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RECEIVE_BUFFER)
        self._send_lock = threading.Lock()
        self._mailbox = Mailbox()
        self.closing = threading.Event()  #: set when the connection closes (waits end early)
        self._heartbeat_seen = threading.Event()
        self.identity: VehicleIdentity | None = None
        self.last_message_time: float | None = None  # monotonic time of the last message from the vehicle
        self.messages_received = 0
        self._reader = threading.Thread(target=self._read_loop, name=f"mav-read-{self.name}", daemon=True)
        self._beater = threading.Thread(target=self._heartbeat_loop, name=f"mav-hb-{self.name}", daemon=True)
        self._reader.start()
        self._beater.start()

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> "Connection":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        """Stop the threads and close the socket (idempotent)."""
        if self.closing.is_set():
            return
        self.closing.set()
        self._beater.join(timeout=2.0)
        self._reader.join(timeout=2.0)
        try:
            self._conn.close()
        except OSError:
            pass

    # ------------------------------------------------------------------ threads
    def _read_loop(self) -> None:
        while not self.closing.is_set():
            try:
                msg = self._conn.recv_match(blocking=True, timeout=0.1)
            except (OSError, ValueError):  # socket closed under us or a vehicle not there yet (ECONNREFUSED)
                if self.closing.wait(0.05):
                    return
                continue
            if msg is None:
                continue
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                continue
            if self.identity is not None and msg.get_srcSystem() != self.identity.system_id:
                continue  # another system on the same link: not ours to record
            if self.identity is None and mtype == "HEARTBEAT" and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID:
                self.identity = VehicleIdentity(msg.get_srcSystem(), msg.get_srcComponent(), msg.autopilot,
                                                msg.type)
                self._heartbeat_seen.set()
            if self.identity is None:
                continue
            self.last_message_time = time.monotonic()
            self.messages_received += 1
            for listener in self.listeners:
                listener(msg)
            if mtype in PROTOCOL_MESSAGES:
                self._mailbox.put(msg)

    def _heartbeat_loop(self) -> None:
        while not self.closing.is_set():
            try:
                self.send("heartbeat_send", mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                          mavlink.MAV_STATE_ACTIVE)
            except OSError:
                pass
            self.closing.wait(1.0)

    # ------------------------------------------------------------------ primitives
    def send(self, method: str, *args: Any) -> None:
        """Send a message by its pymavlink ``*_send`` method name (thread-safe)."""
        with self._send_lock:
            getattr(self._conn.mav, method)(*args)

    def wait_heartbeat(self, timeout_s: float = HEARTBEAT_WAIT_S) -> VehicleIdentity:
        """Wait for the first autopilot heartbeat; :class:`VehicleLinkError` if none comes."""
        if not self._heartbeat_seen.wait(timeout_s):
            raise VehicleLinkError(f"vehicle {self.name}: no heartbeat from {self.address} in {timeout_s:g} s")
        assert self.identity is not None
        return self.identity

    def seconds_since_last_message(self) -> float:
        if self.last_message_time is None:
            return float("inf")
        return time.monotonic() - self.last_message_time

    def target(self) -> tuple[int, int]:
        """(system id, component id) of the vehicle (waits for its heartbeat if none came yet)."""
        ident = self.identity or self.wait_heartbeat()
        return ident.system_id, ident.component_id

    def drain_mailbox(self) -> None:
        """Forget the protocol messages that arrived so far (a new exchange begins)."""
        self._mailbox.drain()

    def await_message(self, accept: Callable[[Any], bool], timeout_s: float) -> Any | None:
        """The next mailbox message for which ``accept`` is true, or None after ``timeout_s``."""
        return self._mailbox.take(accept, timeout_s)

