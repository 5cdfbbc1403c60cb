"""The ground-station side of a MAVLink link, written on pymavlink: the mission protocol, commands, streaming.

One :class:`VehicleLink` per vehicle.  A reader thread receives every message, hands each one to the
``on_message`` listeners (the tlog recorder of :mod:`mission_export.telemetry`, progress tracking) and puts the
protocol messages (``MISSION_*``, ``COMMAND_ACK``) in a mailbox that the protocol calls wait on.  A second thread
sends the GCS heartbeat at 1 Hz, which also tells a vehicle that answers "whoever last sent to it" where we are.

The mission protocol follows the MAVLink guide (MAVLINK.md, "Mission protocol"): ``MISSION_COUNT`` ->
``MISSION_REQUEST_INT(seq)`` -> ``MISSION_ITEM_INT(seq)`` ... -> ``MISSION_ACK``.  Every exchange (mission, fence,
commands; parameters in :mod:`mission_export.vehicle_params`) waits and resends by the link's
:class:`~mission_export.patience.Patience`: the last message is resent when its answer is late (1500 ms for the
first answer, 250 ms between items, doubling up to 1500 ms), and the exchange fails only after 8 s without an
answer and at least 5 resends — a vehicle the machine leaves unscheduled for a few seconds is waited for, and
some vehicles (MAVSDK's mission server) ignore a repeated item and only re-request on their own, slower timer.
A timeout is not an error until then, an error ``MISSION_ACK`` is final and raises
:class:`MissionUploadError` naming the vehicle, the item and the ``MAV_MISSION_RESULT`` — except a
*transient* reject of the item count (``NO_SPACE`` / ``DENIED`` / ``ERROR``: ArduCopter refuses uploads for some
seconds after boot), which is retried every :data:`STARTUP_RETRY_INTERVAL_S` for ``startup_retry_s`` wall
seconds (:data:`STARTUP_RETRY_S`) before it becomes that error.  After an upload,
:meth:`VehicleLink.verify_mission` downloads the mission and compares what the autopilot stores
(:func:`stored_differences`, one table shared with the MAVSDK client): on ArduPilot only the fields each command
keeps, at its precision (:data:`ARDUPILOT_STORED`); on other autopilots every field, bit for bit.

Addresses (:func:`parse_address`, shared with the MAVSDK client): ``udp:HOST:PORT`` / ``udp://`` / ``udpout:`` /
``HOST:PORT`` (the vehicle listens there), ``udpin:HOST:PORT`` (we listen, the vehicle sends to us),
``tcp:HOST:PORT`` / ``tcp://`` / ``tcpout://`` (the vehicle's TCP server, e.g. ArduPilot SITL on 5760 +
10 * instance), and for pymavlink also ``tcpin:`` and serial devices.  Anything else is refused at once with
:class:`AddressError` (exit 2), naming the address and the kinds the client takes.

The geofence (no-fly zones, issue 18) goes over the same protocol with ``mission_type`` = ``MAV_MISSION_TYPE_FENCE``
(1): one ``MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION`` (5002) item per vertex, param1 the polygon's vertex count,
lat/lon in x/y (:func:`fence_items`); :meth:`VehicleLink.upload_fence` uploads it and
:meth:`VehicleLink.verify_fence` reads it back and compares every field.

Starting a mission follows what MAVSDK does (MAVLINK.md, "Commands and telemetry"): for an ArduPilot-typed vehicle
``DO_SET_MODE(1, 3)`` (AUTO) then ``MISSION_START``; for a PX4-typed one ``DO_SET_MODE(1, 4, 4)`` (AUTO/MISSION);
both after ``ARM``.
"""
from __future__ import annotations

import os
import queue
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Protocol, Sequence

os.environ.setdefault("MAVLINK20", "1")  # MAVLink 2 (mission_type) must be chosen before mavutil is imported

from pymavlink import mavutil  # noqa: E402

from ebtas_mav.errors import EbtasError  # noqa: E402

from .patience import PATIENCE, Patience, Silence  # noqa: E402

mavlink = mavutil.mavlink

HEARTBEAT_WAIT_S = 10.0
#: Wall seconds during which a transient reject of the item count is retried (ArduCopter: some seconds after boot).
STARTUP_RETRY_S = 10.0
#: Wall seconds between two attempts after a transient reject.
STARTUP_RETRY_INTERVAL_S = 0.5
#: Results of MISSION_COUNT that a vehicle still starting up gives (retried within ``startup_retry_s``).
TRANSIENT_COUNT_RESULTS = frozenset({mavlink.MAV_MISSION_NO_SPACE, mavlink.MAV_MISSION_DENIED,
                                     mavlink.MAV_MISSION_ERROR})
GCS_SYSTEM_ID = 255
#: receive buffer asked for a UDP link (bytes; see VehicleLink)
UDP_RECEIVE_BUFFER = 1 << 20
GCS_COMPONENT_ID = mavlink.MAV_COMP_ID_MISSIONPLANNER

#: Frames whose x/y are latitude/longitude (degrees * 1e7 in MISSION_ITEM_INT).
GLOBAL_FRAMES = frozenset({
    mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_INT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})
#: Frames whose x/y are local metres (metres * 1e4 in MISSION_ITEM_INT).
LOCAL_FRAMES = frozenset({mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_ENU,
                          mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_NED,
                          mavlink.MAV_FRAME_BODY_OFFSET_NED})

PROTOCOL_MESSAGES = frozenset({"MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_COUNT",
                               "MISSION_ITEM_INT", "MISSION_ITEM", "COMMAND_ACK"})

#: ArduCopter custom mode numbers and PX4 main/sub modes used here.
ARDUCOPTER_MODE_AUTO = 3
PX4_MAIN_MODE_AUTO = 4
PX4_SUB_MODE_AUTO_MISSION = 4


class MissionUploadError(EbtasError):
    """A vehicle rejected a mission, an upload or download timed out, or the vehicle holds a different mission.

    The message names the vehicle, the item (seq) and the ``MAV_MISSION_RESULT`` (or what differed)."""

    exit_code = 4


class VehicleCommandError(EbtasError):
    """A command was refused (``COMMAND_ACK`` not accepted) or never acknowledged; names vehicle, command, result."""

    exit_code = 4


def compare_downloaded(name: str, identity, items: Sequence[MissionItemLike], theirs: list,
                       skip_home: bool | None = None, strict: bool | None = None) -> list:
    """Compare a downloaded mission with the uploaded ``items``; raise :class:`MissionUploadError` on a real
    difference, naming the vehicle, the item, its command and the field(s).

    What counts as the same depends on the autopilot (``identity`` from its heartbeat, see
    :func:`stored_differences`): ArduPilot keeps only some fields of each command, at its precision
    (:data:`ARDUPILOT_STORED`), and returns its home as item 0 (``skip_home``, default for ArduPilot, leaves item
    0 out); any other autopilot (``strict``, the default for them) must return every field bit for bit.  Shared
    by the pymavlink and the MAVSDK client.
    """
    ours = [WireItem.from_item(it) for it in items]
    if len(theirs) != len(ours):
        raise MissionUploadError(f"vehicle {name}: holds {len(theirs)} mission items, uploaded {len(ours)}")
    ardupilot = identity is not None and identity.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    if skip_home is None:
        skip_home = ardupilot
    if strict is None:
        strict = not ardupilot
    for a, b in zip(ours, theirs):
        if skip_home and a.seq == 0:
            continue
        diff = stored_differences(a, b, strict)
        if diff:
            raise MissionUploadError(f"vehicle {name}: item {a.seq} ({result_name('MAV_CMD', a.command)}) "
                                     f"differs after upload: {'; '.join(diff)}")
    return theirs


@dataclass(frozen=True)
class StoredFields:
    """What an autopilot keeps of one command: the params compared (1-based), those kept as whole seconds
    (truncated 16-bit integers) and whether the item's position (x, y, z and the frame's altitude reference) is
    stored.  Fields not listed come back as the autopilot likes (0, 1, its own frame) and are not compared."""

    params: tuple[int, ...] = (1, 2, 3, 4)
    whole_seconds: tuple[int, ...] = ()
    position: bool = True


#: ArduPilot (ArduCopter 4.5.6, measured on its SITL: ../shared/ardupilot-sitl/README.md) per command.
#: NAV_WAYPOINT: param 1 hold (whole s); param 2 (acceptance radius) comes back 0 - the vehicle uses WPNAV_RADIUS.
#: NAV_LOITER_TIME: param 1 time (whole s).  NAV_LAND: param 1 (abort altitude); param 4 comes back 1.
#: NAV_TAKEOFF: param 1 (pitch).  RTL: nothing.  NAV_DELAY: params 1-4 (seconds or hour/min/s).
#: DO_CHANGE_SPEED: params 1-3 (speed type, m/s, throttle), no position, frame comes back 0.
#: NAV_SPLINE_WAYPOINT: param 1 hold (whole s).  Commands not listed are compared field by field.
ARDUPILOT_STORED: dict[int, StoredFields] = {
    mavlink.MAV_CMD_NAV_WAYPOINT: StoredFields(params=(1,), whole_seconds=(1,)),
    mavlink.MAV_CMD_NAV_LOITER_TIME: StoredFields(params=(1,), whole_seconds=(1,)),
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: StoredFields(params=(), position=False),
    mavlink.MAV_CMD_NAV_LAND: StoredFields(params=(1,)),
    mavlink.MAV_CMD_NAV_TAKEOFF: StoredFields(params=(1,)),
    mavlink.MAV_CMD_NAV_SPLINE_WAYPOINT: StoredFields(params=(1,), whole_seconds=(1,)),
    mavlink.MAV_CMD_NAV_DELAY: StoredFields(position=False),
    mavlink.MAV_CMD_DO_CHANGE_SPEED: StoredFields(params=(1, 2, 3), position=False),
}
#: Latitude / longitude tolerance on ArduPilot [degrees * 1e7]: one unit of MISSION_ITEM_INT.
LATLON_TOLERANCE = 1
#: Altitude tolerance on ArduPilot [m]: it keeps whole centimetres (plus float32 rounding at a few km).
ALT_TOLERANCE_M = 0.01 + 1e-3
#: Relative tolerance of a float32 param (what travels in MISSION_ITEM_INT).
PARAM_REL_TOLERANCE = 1e-6
#: Altitude reference of a global frame (ArduPilot returns the non-_INT frame of the same reference).
_ALT_REFERENCE = {0: "AMSL", 5: "AMSL", 3: "relative", 6: "relative", 10: "terrain", 11: "terrain"}


def _same_param(a: float, b: float) -> bool:
    if a != a or b != b:
        return a != a and b != b
    return abs(a - b) <= PARAM_REL_TOLERANCE * max(abs(a), abs(b), 1e-30)


def stored_differences(ours: "WireItem", theirs: "WireItem", strict: bool = False) -> list[str]:
    """Real differences between an uploaded item and the one downloaded, as ``"field: ours != theirs"``.

    ``strict``: every field must come back bit for bit (NaN params equal to NaN) - a vehicle that stores what it
    is sent (PX4-style, MAVSDK's mission server, the PX4 mock).  Otherwise ArduPilot's storage
    (:data:`ARDUPILOT_STORED`): the command always, the params it keeps (float32, or whole seconds: the stored
    value is ours truncated), and for commands with a position the altitude reference of the frame, lat/lon
    within :data:`LATLON_TOLERANCE` and the altitude within :data:`ALT_TOLERANCE_M`.
    """
    if strict:
        return ours.differences(theirs)
    out = []
    if ours.command != theirs.command:
        return [f"command: {result_name('MAV_CMD', ours.command)} != {result_name('MAV_CMD', theirs.command)}"]
    kept = ARDUPILOT_STORED.get(ours.command)
    if kept is None:  # a command we know nothing about: compare it all, at the autopilot's precision
        kept = StoredFields()
    for i in kept.params:
        name = f"param{i}"
        a, b = getattr(ours, name), getattr(theirs, name)
        if i in kept.whole_seconds:
            same = a == a and b == b and 0.0 <= a - b < 1.0
        else:
            same = _same_param(a, b)
        if not same:
            out.append(f"{name}: {a!r} != {b!r}")
    if kept.position:
        ref_a, ref_b = _ALT_REFERENCE.get(ours.frame, ours.frame), _ALT_REFERENCE.get(theirs.frame, theirs.frame)
        if ref_a != ref_b:
            out.append(f"frame: {ours.frame} != {theirs.frame}")
        tol = LATLON_TOLERANCE if ours.frame in GLOBAL_FRAMES else 0
        for name in ("x", "y"):
            a, b = getattr(ours, name), getattr(theirs, name)
            if abs(a - b) > tol:
                out.append(f"{name}: {a!r} != {b!r}")
        if not abs(ours.z - theirs.z) <= ALT_TOLERANCE_M:
            out.append(f"z: {ours.z!r} != {theirs.z!r}")
    return out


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


class MissionItemLike(Protocol):
    """What an uploadable item provides (``mission_export.export.MissionItem`` does): x/y in degrees for global
    frames, z in metres."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: float
    y: float
    z: float


def result_name(enum: str, value: int) -> str:
    """``MAV_MISSION_RESULT`` / ``MAV_RESULT`` value as its MAVLink name (``"MAV_MISSION_INVALID_PARAM1"``)."""
    entry = mavlink.enums.get(enum, {}).get(int(value))
    return entry.name if entry is not None else f"{enum}({int(value)})"


def encode_xy(frame: int, value: float) -> int:
    """x or y of a ``MISSION_ITEM_INT``: degrees * 1e7 for global frames, metres * 1e4 for local ones, else the
    value itself (e.g. ``MAV_FRAME_MISSION`` params 5/6).  NaN (an unused x/y in QGC files) travels as 0."""
    if value != value:
        return 0
    if frame in GLOBAL_FRAMES:
        return int(round(float(value) * 1e7))
    if frame in LOCAL_FRAMES:
        return int(round(float(value) * 1e4))
    return int(round(float(value)))


def decode_xy(frame: int, value: int) -> float:
    """Inverse of :func:`encode_xy`."""
    if frame in GLOBAL_FRAMES:
        return int(value) / 1e7
    if frame in LOCAL_FRAMES:
        return int(value) / 1e4
    return float(value)


@dataclass(frozen=True)
class WireItem:
    """A mission item as it travels in ``MISSION_ITEM_INT`` (params float32, x/y int32): what verification compares."""

    seq: int
    frame: int
    command: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float

    @classmethod
    def from_item(cls, item: MissionItemLike) -> "WireItem":
        import numpy as np

        f32 = lambda v: float(np.float32(v))  # noqa: E731 - what the wire keeps of a float
        return cls(int(item.seq), int(item.frame), int(item.command), int(item.autocontinue),
                   f32(item.param1), f32(item.param2), f32(item.param3), f32(item.param4),
                   encode_xy(int(item.frame), item.x), encode_xy(int(item.frame), item.y), f32(item.z))

    @classmethod
    def from_message(cls, msg: Any) -> "WireItem":
        return cls(int(msg.seq), int(msg.frame), int(msg.command), int(msg.autocontinue), float(msg.param1),
                   float(msg.param2), float(msg.param3), float(msg.param4), int(msg.x), int(msg.y), float(msg.z))

    def differences(self, other: "WireItem") -> list[str]:
        """Fields that differ, as ``"name: ours != theirs"``; NaN params count as equal to NaN."""
        out = []
        for name in ("frame", "command", "autocontinue", "param1", "param2", "param3", "param4", "x", "y", "z"):
            a, b = getattr(self, name), getattr(other, name)
            if a != b and not (isinstance(a, float) and a != a and b != b):
                out.append(f"{name}: {a!r} != {b!r}")
        return out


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


class VehicleLink:
    """One GCS link to one vehicle: reader and heartbeat threads, listeners, mission protocol and commands.

    Use as a context manager::

        with VehicleLink("udp://127.0.0.1:14540", name="a", on_message=[recorder.write]) as link:
            link.wait_heartbeat()
            link.upload_mission(items)
            link.verify_mission(items)
            link.start_mission()
    """

    def __init__(self, address: str, name: str = "", on_message: Iterable[Callable[[Any], None]] = (),
                 source_system: int = GCS_SYSTEM_ID, source_component: int = GCS_COMPONENT_ID,
                 startup_retry_s: float = STARTUP_RETRY_S, patience: Patience = PATIENCE):
        self.address = address
        self.name = name or address
        self.startup_retry_s = startup_retry_s  #: wall seconds a transient reject of the count is retried
        self.patience = patience  #: how every exchange on this link waits and resends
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
        self._mailbox: "queue.Queue[Any]" = queue.Queue()
        self._stop = threading.Event()
        self._heartbeat_seen = threading.Event()
        self.identity: VehicleIdentity | None = None
        self.last_message_time: float | None = None  # monotonic time of the last message from the vehicle
        self.messages_received = 0
        self._reader = threading.Thread(target=self._read_loop, name=f"mav-read-{self.name}", daemon=True)
        self._beater = threading.Thread(target=self._heartbeat_loop, name=f"mav-hb-{self.name}", daemon=True)
        self._reader.start()
        self._beater.start()

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> "VehicleLink":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        """Stop the threads and close the socket (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._beater.join(timeout=2.0)
        self._reader.join(timeout=2.0)
        try:
            self._conn.close()
        except OSError:
            pass

    # ------------------------------------------------------------------ threads
    def _read_loop(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self._conn.recv_match(blocking=True, timeout=0.1)
            except (OSError, ValueError):  # socket closed under us or a vehicle not there yet (ECONNREFUSED)
                if self._stop.wait(0.05):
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
        while not self._stop.is_set():
            try:
                self.send("heartbeat_send", mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                          mavlink.MAV_STATE_ACTIVE)
            except OSError:
                pass
            self._stop.wait(1.0)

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

    def _target(self) -> tuple[int, int]:
        ident = self.identity or self.wait_heartbeat()
        return ident.system_id, ident.component_id

    def _drain_mailbox(self) -> None:
        while True:
            try:
                self._mailbox.get_nowait()
            except queue.Empty:
                return

    def _await(self, accept: Callable[[Any], bool], timeout_s: float) -> Any | None:
        """The next mailbox message for which ``accept`` is true, or None after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            try:
                msg = self._mailbox.get(timeout=left)
            except queue.Empty:
                return None
            if accept(msg):
                return msg

    # ------------------------------------------------------------------ mission protocol
    def upload_mission(self, items: Sequence[MissionItemLike], mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION,
                       startup_retry_s: float | None = None) -> bool:
        """Upload ``items`` (seq 0..n-1 in order) by the MAVLink mission protocol, waiting and resending by the
        link's :attr:`patience`.

        Returns True when the vehicle ACCEPTED, False when every item went out but the final ``MISSION_ACK``
        never arrived (lost on a lossy link: :meth:`verify_mission` then decides).  Raises
        :class:`MissionUploadError` on an error ACK (final), an out-of-range request, or when the vehicle left
        the transfer unanswered for longer than the patience before all items were requested.  A transient
        reject of the count (:data:`TRANSIENT_COUNT_RESULTS`: a vehicle still starting up) is retried every
        :data:`STARTUP_RETRY_INTERVAL_S` for ``startup_retry_s`` wall seconds (default: the link's) first.
        """
        window = self.startup_retry_s if startup_retry_s is None else startup_retry_s
        wire = [WireItem.from_item(it) for it in items]
        for i, w in enumerate(wire):
            if w.seq != i:
                raise MissionUploadError(f"vehicle {self.name}: item {i} has seq {w.seq}; items must be numbered "
                                         f"0..{len(wire) - 1} in order")
        ts, tc = self._target()
        self._drain_mailbox()

        def send_count() -> None:
            self.send("mission_count_send", ts, tc, len(wire), mission_type)

        def send_item(seq: int) -> None:
            w = wire[seq]
            self.send("mission_item_int_send", ts, tc, seq, w.frame, w.command, 1 if seq == 0 else 0,
                      w.autocontinue, w.param1, w.param2, w.param3, w.param4, w.x, w.y, w.z, mission_type)

        def answer(msg: Any) -> bool:
            t = msg.get_type()
            if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                return getattr(msg, "mission_type", 0) == mission_type
            return t == "MISSION_ACK" and getattr(msg, "mission_type", 0) == mission_type

        resend: Callable[[], None] = send_count
        resend()
        silence = self.patience.silence()
        last_sent: int | None = None  # the seq of the last item we sent (None: only the count so far)
        sent_any = set()
        first_refusal: float | None = None  # when the count was first refused (transiently)
        refusals = 0
        while True:
            msg = self._await(answer, silence.wait_s)
            if msg is None:
                if silence.expired():
                    if len(sent_any) == len(wire):
                        return False
                    what = "MISSION_COUNT" if last_sent is None else f"item {last_sent}"
                    raise MissionUploadError(
                        f"vehicle {self.name}: upload of {len(wire)} items timed out after {what} "
                        f"({silence.resends} resends in {silence.silent_s:.1f} s, no answer from "
                        f"{self.address})")
                resend()
                continue
            silence.answered()
            if msg.get_type() == "MISSION_ACK":
                if msg.type != mavlink.MAV_MISSION_ACCEPTED and last_sent is None \
                        and msg.type in TRANSIENT_COUNT_RESULTS:
                    now = time.monotonic()
                    first_refusal = now if first_refusal is None else first_refusal
                    refusals += 1
                    if now - first_refusal < window:
                        if self._stop.wait(STARTUP_RETRY_INTERVAL_S):
                            raise MissionUploadError(f"vehicle {self.name}: link closed during the upload")
                        self._drain_mailbox()  # a late answer to the refused count must not count now
                        resend = send_count
                        resend()
                        silence = self.patience.silence()
                        continue
                    raise MissionUploadError(
                        f"vehicle {self.name}: mission rejected at the item count: "
                        f"{result_name('MAV_MISSION_RESULT', msg.type)} ({refusals} attempt(s) in "
                        f"{now - first_refusal:.1f} s; still "
                        f"refused after the {window:g} s start-up window)")
                if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                    item = "the item count" if last_sent is None else f"item {last_sent}"
                    detail = ""
                    if last_sent is not None:
                        w = wire[last_sent]
                        detail = (f" ({result_name('MAV_CMD', w.command)}, frame {w.frame}, params "
                                  f"{[w.param1, w.param2, w.param3, w.param4]}, x {w.x}, y {w.y}, z {w.z:g})")
                    raise MissionUploadError(f"vehicle {self.name}: mission rejected at {item}{detail}: "
                                             f"{result_name('MAV_MISSION_RESULT', msg.type)}")
                if len(sent_any) < len(wire):
                    missing = sorted(set(range(len(wire))) - sent_any)
                    raise MissionUploadError(f"vehicle {self.name}: accepted the mission before requesting items "
                                             f"{missing[:5]}{'...' if len(missing) > 5 else ''}")
                return True
            seq = int(msg.seq)
            if not 0 <= seq < len(wire):
                raise MissionUploadError(f"vehicle {self.name}: requested item {seq} of a {len(wire)}-item mission "
                                         f"({result_name('MAV_MISSION_RESULT', mavlink.MAV_MISSION_INVALID_SEQUENCE)})")
            send_item(seq)
            sent_any.add(seq)
            last_sent = seq
            resend = (lambda s=seq: send_item(s))  # the next request, or the ACK after the last item (a repeat
            #                                         re-ACKs), is then awaited for the patience's next_s

    def download_mission(self, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> list[WireItem]:
        """Download the vehicle's mission (``MISSION_REQUEST_LIST`` -> count -> each item -> ``MISSION_ACK``),
        each request resent by the link's :attr:`patience`."""
        ts, tc = self._target()
        self._drain_mailbox()

        def request_list() -> None:
            self.send("mission_request_list_send", ts, tc, mission_type)

        count_msg = self._exchange(request_list, lambda m: m.get_type() == "MISSION_COUNT"
                                   and getattr(m, "mission_type", 0) == mission_type,
                                   self.patience.silence(), "the mission count")
        count = int(count_msg.count)
        items: list[WireItem] = []
        for seq in range(count):
            def request_item(s: int = seq) -> None:
                self.send("mission_request_int_send", ts, tc, s, mission_type)

            msg = self._exchange(request_item, lambda m, s=seq: m.get_type() in ("MISSION_ITEM_INT", "MISSION_ITEM")
                                 and int(m.seq) == s and getattr(m, "mission_type", 0) == mission_type,
                                 self.patience.silence(first=False), f"item {seq}")
            if msg.get_type() == "MISSION_ITEM":  # a vehicle that answers the float form: convert
                frame = int(msg.frame)
                msg = _FloatItem(msg, encode_xy(frame, msg.x), encode_xy(frame, msg.y))
            items.append(WireItem.from_message(msg))
        self.send("mission_ack_send", ts, tc, mavlink.MAV_MISSION_ACCEPTED, mission_type)
        return items

    def _exchange(self, send: Callable[[], None], accept: Callable[[Any], bool], silence: Silence,
                  what: str) -> Any:
        """Send, and resend by ``silence`` until a message ``accept`` takes arrives; an error ``MISSION_ACK``
        instead is final (:class:`MissionUploadError`), a late ``ACCEPTED`` of an earlier transaction is ignored."""
        send()
        while True:
            msg = self._await(lambda m: accept(m) or m.get_type() == "MISSION_ACK", silence.wait_s)
            if msg is None:
                if silence.expired():
                    raise MissionUploadError(f"vehicle {self.name}: download timed out waiting for {what} "
                                             f"({silence.resends} resends in {silence.silent_s:.1f} s, no answer "
                                             f"from {self.address})")
                send()
                continue
            if msg.get_type() == "MISSION_ACK" and not accept(msg):
                if msg.type == mavlink.MAV_MISSION_ACCEPTED:
                    continue  # a late ACK of an earlier transaction
                raise MissionUploadError(f"vehicle {self.name}: download refused at {what}: "
                                         f"{result_name('MAV_MISSION_RESULT', msg.type)}")
            return msg

    def verify_mission(self, items: Sequence[MissionItemLike], skip_home: bool | None = None) -> list[WireItem]:
        """Download the mission and compare it item by item with ``items``; raise on any difference.

        ``skip_home`` (default: for ArduPilot-typed vehicles, which overwrite item 0 with their real home) leaves
        item 0 out of the comparison.
        """
        return compare_downloaded(self.name, self.identity, items, self.download_mission(), skip_home)

    # ------------------------------------------------------------------ geofence (same protocol, mission_type 1)
    def upload_fence(self, exclusion_polygons: Sequence[Sequence[tuple[float, float]]], **kwargs: Any) -> bool:
        """Upload exclusion polygons ``[[(lat, lon), ...], ...]`` as the vehicle's fence list (:func:`fence_items`,
        ``MAV_MISSION_TYPE_FENCE``); arguments and result as :meth:`upload_mission`.  No polygon clears it."""
        return self.upload_mission(fence_items(exclusion_polygons), mission_type=mavlink.MAV_MISSION_TYPE_FENCE,
                                   **kwargs)

    def download_fence(self, **kwargs: Any) -> list[WireItem]:
        """The vehicle's fence list (:meth:`download_mission` with ``MAV_MISSION_TYPE_FENCE``)."""
        return self.download_mission(mission_type=mavlink.MAV_MISSION_TYPE_FENCE, **kwargs)

    def verify_fence(self, exclusion_polygons: Sequence[Sequence[tuple[float, float]]]) -> list[WireItem]:
        """Download the fence and compare every field of every item with what :func:`fence_items` sends; raise
        :class:`MissionUploadError` naming the vehicle, the item and the fields on any difference."""
        ours = [WireItem.from_item(it) for it in fence_items(exclusion_polygons)]
        theirs = self.download_fence()
        if len(theirs) != len(ours):
            raise MissionUploadError(f"vehicle {self.name}: holds {len(theirs)} fence items, uploaded {len(ours)}")
        for a, b in zip(ours, theirs):
            diff = a.differences(b)
            if diff:
                raise MissionUploadError(f"vehicle {self.name}: fence item {a.seq} "
                                         f"({result_name('MAV_CMD', a.command)}) differs after upload: "
                                         f"{'; '.join(diff)}")
        return theirs

    def clear_mission(self, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> None:
        ts, tc = self._target()
        self._drain_mailbox()
        msg = self._exchange(lambda: self.send("mission_clear_all_send", ts, tc, mission_type),
                             lambda m: m.get_type() == "MISSION_ACK", self.patience.silence(),
                             "the clear-all acknowledgement")
        if msg.type != mavlink.MAV_MISSION_ACCEPTED:
            raise MissionUploadError(f"vehicle {self.name}: clear-all refused: "
                                     f"{result_name('MAV_MISSION_RESULT', msg.type)}")

    # ------------------------------------------------------------------ commands
    def command(self, command: int, *params: float) -> int:
        """``COMMAND_LONG`` with up to 7 params, resent with an increasing ``confirmation`` by the link's
        :attr:`patience` until a ``COMMAND_ACK`` arrives.

        Returns the ``MAV_RESULT`` (ACCEPTED or IN_PROGRESS); anything else raises :class:`VehicleCommandError`.
        """
        p = list(params) + [0.0] * (7 - len(params))
        ts, tc = self._target()
        name = result_name("MAV_CMD", command)
        silence = self.patience.silence()
        confirmation = 0
        while True:
            self.send("command_long_send", ts, tc, command, min(confirmation, 255), *p)
            ack = self._await(lambda m: m.get_type() == "COMMAND_ACK" and int(m.command) == command,
                              silence.wait_s)
            if ack is not None:
                break
            if silence.expired():
                raise VehicleCommandError(f"vehicle {self.name}: {name} not acknowledged ({silence.resends} resends "
                                          f"in {silence.silent_s:.1f} s)")
            confirmation += 1
        if ack.result in (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS):
            return int(ack.result)
        raise VehicleCommandError(f"vehicle {self.name}: {name} refused: {result_name('MAV_RESULT', ack.result)}")

    def set_message_interval(self, message_id: int, interval_s: float) -> None:
        """``MAV_CMD_SET_MESSAGE_INTERVAL`` (511): stream ``message_id`` every ``interval_s`` wall seconds."""
        self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, interval_s * 1e6)

    def arm(self) -> None:
        self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def set_mission_mode(self) -> None:
        """AUTO (ArduPilot) or AUTO/MISSION (PX4) by ``DO_SET_MODE``."""
        ident = self.identity or self.wait_heartbeat()
        custom = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if ident.is_px4:
            self.command(mavlink.MAV_CMD_DO_SET_MODE, custom, PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_MISSION)
        else:
            self.command(mavlink.MAV_CMD_DO_SET_MODE, custom, ARDUCOPTER_MODE_AUTO)

    def start_mission(self) -> None:
        """Arm, switch to the mission mode and (ArduPilot-like) send ``MISSION_START`` from item 0."""
        ident = self.identity or self.wait_heartbeat()
        self.arm()
        self.set_mission_mode()
        if not ident.is_px4:
            self.command(mavlink.MAV_CMD_MISSION_START, 0, 0)


#: MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: a vertex of an exclusion polygon (param1 = vertex count).
FENCE_POLYGON_VERTEX_EXCLUSION = 5002


@dataclass(frozen=True)
class FenceItem:
    """One fence-list item (:data:`MissionItemLike`): a vertex of an exclusion polygon, lat/lon in degrees."""

    seq: int
    param1: float            #: the polygon's vertex count
    x: float                 #: latitude [deg]
    y: float                 #: longitude [deg]
    command: int = FENCE_POLYGON_VERTEX_EXCLUSION
    frame: int = mavlink.MAV_FRAME_GLOBAL
    current: int = 0
    autocontinue: int = 1
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    z: float = 0.0


def fence_items(exclusion_polygons: Sequence[Sequence[tuple[float, float]]]) -> list[FenceItem]:
    """The fence list for exclusion polygons ``[[(lat, lon), ...], ...]`` (e.g.
    :func:`mission_export.qgc_plan.no_fly_fence_polygons`): every vertex in order, param1 = its polygon's count."""
    items: list[FenceItem] = []
    for k, poly in enumerate(exclusion_polygons):
        pts = list(poly)
        if len(pts) >= 2 and tuple(pts[0]) == tuple(pts[-1]):
            pts = pts[:-1]
        if len(pts) < 3:
            raise ValueError(f"fence polygon {k} has {len(pts)} vertices; at least 3 are needed")
        for lat, lon in pts:
            items.append(FenceItem(len(items), float(len(pts)), float(lat), float(lon)))
    return items


def fence_polygons_from_items(items: Sequence[WireItem]) -> list[list[tuple[float, float]]]:
    """Exclusion polygons ``[[(lat, lon), ...], ...]`` from a downloaded fence list (the inverse of
    :func:`fence_items`, at the wire's 1e-7 degree resolution); other fence items are skipped."""
    polygons: list[list[tuple[float, float]]] = []
    left = 0
    for it in items:
        if it.command != FENCE_POLYGON_VERTEX_EXCLUSION:
            continue
        if left == 0:
            polygons.append([])
            left = int(it.param1)
        polygons[-1].append((decode_xy(it.frame, it.x), decode_xy(it.frame, it.y)))
        left -= 1
    return polygons


class _FloatItem:
    """A ``MISSION_ITEM`` (float x/y) seen through the ``MISSION_ITEM_INT`` field names."""

    def __init__(self, msg: Any, x: int, y: int):
        self._msg, self.x, self.y = msg, x, y

    def __getattr__(self, name: str) -> Any:
        return getattr(self._msg, name)
