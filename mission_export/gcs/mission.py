"""The mission microservice, ground-station side (MAVLINK.md, "Mission protocol"): upload, download, verify and
clear a vehicle's mission (or fence, or rally) list over a :class:`~mission_export.gcs.connection.Connection`.

``MISSION_COUNT`` -> ``MISSION_REQUEST_INT(seq)`` -> ``MISSION_ITEM_INT(seq)`` ... -> ``MISSION_ACK``.  Every
exchange waits and resends by the connection's :class:`~mission_export.gcs.patience.Patience`: the last message
is resent when its answer is late (1500 ms for the first answer, 250 ms between items, doubling up to 1500 ms),
and the exchange fails only after 8 s without an answer and at least 5 resends — a vehicle the machine leaves
unscheduled for a few seconds is waited for, and some vehicles (MAVSDK's mission server) ignore a repeated item
and only re-request on their own, slower timer.  A timeout is not an error until then; an error ``MISSION_ACK``
is final and raises :class:`MissionUploadError` naming the vehicle, the item and the ``MAV_MISSION_RESULT`` —
except a *transient* reject of the item count (``NO_SPACE`` / ``DENIED`` / ``ERROR``: ArduCopter refuses uploads
for some seconds after boot), which is retried every :data:`STARTUP_RETRY_INTERVAL_S` for the connection's
``startup_retry_s`` wall seconds (:data:`~mission_export.gcs.connection.STARTUP_RETRY_S`) before it becomes that error.

:meth:`MissionClient.verify` downloads the mission and compares what the autopilot stores
(:func:`stored_differences`, one table shared with the MAVSDK client): on ArduPilot only the fields each command
keeps, at its precision (:data:`ARDUPILOT_STORED`); on other autopilots every field, bit for bit.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from ebtas_mav.errors import EbtasError
from ebtas_mav.vehicle.commands import (FRAME_GLOBAL, FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT,
                                        FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_GLOBAL_TERRAIN_ALT,
                                        FRAME_GLOBAL_TERRAIN_ALT_INT, GLOBAL_FRAMES)
from ebtas_mav.vehicle.items import MissionFields

from .connection import Connection, mavlink, result_name
from .patience import Silence

#: Wall seconds between two attempts after a transient reject.
STARTUP_RETRY_INTERVAL_S = 0.5
#: Results of MISSION_COUNT that a vehicle still starting up gives (retried within ``startup_retry_s``).
TRANSIENT_COUNT_RESULTS = frozenset({mavlink.MAV_MISSION_NO_SPACE, mavlink.MAV_MISSION_DENIED,
                                     mavlink.MAV_MISSION_ERROR})
#: A global frame -> its MISSION_ITEM_INT variant (the frame PX4 stores and a ground station sends it as).
INT_FRAMES = {FRAME_GLOBAL: FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT: FRAME_GLOBAL_RELATIVE_ALT_INT,
              FRAME_GLOBAL_TERRAIN_ALT: FRAME_GLOBAL_TERRAIN_ALT_INT}
#: Frames whose x/y are local metres (metres * 1e4 in MISSION_ITEM_INT).
LOCAL_FRAMES = frozenset({mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_ENU,
                          mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_NED,
                          mavlink.MAV_FRAME_BODY_OFFSET_NED})


class MissionUploadError(EbtasError):
    """A vehicle rejected a mission, an upload or download timed out, or the vehicle holds a different mission.

    The message names the vehicle, the item (seq) and the ``MAV_MISSION_RESULT`` (or what differed)."""

    exit_code = 4


#: What an uploadable item provides: the MAVLink fields, x/y in degrees for global frames, z in metres
#: (``mission_export.items.MissionItem``).
MissionItemLike = MissionFields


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


def mission_for_vehicle(items: Sequence[MissionItemLike], identity) -> list[MissionFields]:
    """The mission as the vehicle numbers it (``identity`` from its heartbeat).

    Our missions are written as the ``.waypoints`` file has them: item 0 is home.  ArduPilot takes them so (it
    overwrites item 0 with its own home).  For PX4, seq 0 is a real mission item, so — as QGroundControl does —
    the home row is dropped, the rest renumbered from 0, and global frames sent as their MISSION_ITEM_INT variants
    (:data:`INT_FRAMES`), which is how PX4 stores them.  Anything but PX4 gets the items as they are.
    """
    if identity is None or not identity.is_px4:
        return list(items)
    return [MissionFields(seq=k, frame=INT_FRAMES.get(int(it.frame), int(it.frame)), command=int(it.command),
                          current=1 if k == 0 else 0, autocontinue=int(it.autocontinue), param1=it.param1,
                          param2=it.param2, param3=it.param3, param4=it.param4, x=it.x, y=it.y, z=it.z)
            for k, it in enumerate(items[1:])]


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


class _StartupRefusals:
    """Transient rejects of the item count within the start-up window: :meth:`refused` counts one and raises
    :class:`MissionUploadError` once the window since the first has passed."""

    def __init__(self, name: str, window_s: float):
        self.name, self.window_s = name, window_s
        self.first: float | None = None
        self.count = 0

    def refused(self, result: int) -> None:
        now = time.monotonic()
        self.first = now if self.first is None else self.first
        self.count += 1
        if now - self.first >= self.window_s:
            raise MissionUploadError(
                f"vehicle {self.name}: mission rejected at the item count: {result_name('MAV_MISSION_RESULT', result)}"
                f" ({self.count} attempt(s) in {now - self.first:.1f} s; still refused after the {self.window_s:g} s "
                f"start-up window)")


class MissionClient:
    """The mission protocol over one connection (MAVSDK's MissionRaw)."""

    def __init__(self, conn: Connection):
        self.conn = conn

    def upload(self, items: Sequence[MissionItemLike], mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION,
               startup_retry_s: float | None = None) -> bool:
        """Upload ``items`` (seq 0..n-1 in order) by the MAVLink mission protocol, waiting and resending by the
        connection's patience.

        Returns True when the vehicle ACCEPTED, False when every item went out but the final ``MISSION_ACK``
        never arrived (lost on a lossy link: :meth:`verify` then decides).  Raises :class:`MissionUploadError` on
        an error ACK (final), an out-of-range request, or when the vehicle left the transfer unanswered for
        longer than the patience before all items were requested.  A transient reject of the count
        (:data:`TRANSIENT_COUNT_RESULTS`: a vehicle still starting up) is retried every
        :data:`STARTUP_RETRY_INTERVAL_S` for ``startup_retry_s`` wall seconds (default: the connection's) first.
        """
        conn = self.conn
        refusals = _StartupRefusals(conn.name, conn.startup_retry_s if startup_retry_s is None else startup_retry_s)
        wire = [WireItem.from_item(it) for it in items]
        for i, w in enumerate(wire):
            if w.seq != i:
                raise MissionUploadError(f"vehicle {conn.name}: item {i} has seq {w.seq}; items must be numbered "
                                         f"0..{len(wire) - 1} in order")
        ts, tc = conn.target()
        conn.drain_mailbox()

        def send_count() -> None:
            conn.send("mission_count_send", ts, tc, len(wire), mission_type)

        def send_item(seq: int) -> None:
            w = wire[seq]
            conn.send("mission_item_int_send", ts, tc, seq, w.frame, w.command, 1 if seq == 0 else 0,
                      w.autocontinue, w.param1, w.param2, w.param3, w.param4, w.x, w.y, w.z, mission_type)

        def answer(msg: Any) -> bool:
            t = msg.get_type()
            if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"):
                return getattr(msg, "mission_type", 0) == mission_type
            return False

        resend: Callable[[], None] = send_count
        resend()
        silence = conn.patience.silence()
        last_sent: int | None = None  # the seq of the last item we sent (None: only the count so far)
        sent_any: set[int] = set()
        while True:
            msg = conn.await_message(answer, silence.wait_s)
            if msg is None:
                if not silence.expired():
                    resend()
                    continue
                if len(sent_any) == len(wire):
                    return False
                what = "MISSION_COUNT" if last_sent is None else f"item {last_sent}"
                raise MissionUploadError(f"vehicle {conn.name}: upload of {len(wire)} items timed out after {what} "
                                         f"({silence.resends} resends in {silence.silent_s:.1f} s, no answer from "
                                         f"{conn.address})")
            silence.answered()
            if msg.get_type() == "MISSION_ACK":
                if last_sent is None and msg.type in TRANSIENT_COUNT_RESULTS:
                    refusals.refused(msg.type)  # raises once the start-up window is over
                    if conn.closing.wait(STARTUP_RETRY_INTERVAL_S):
                        raise MissionUploadError(f"vehicle {conn.name}: link closed during the upload")
                    conn.drain_mailbox()  # a late answer to the refused count must not count now
                    resend = send_count
                    resend()
                    silence = conn.patience.silence()
                    continue
                self._check_final_ack(msg, wire, last_sent, sent_any)
                return True
            seq = int(msg.seq)
            if not 0 <= seq < len(wire):
                raise MissionUploadError(f"vehicle {conn.name}: requested item {seq} of a {len(wire)}-item mission "
                                         f"({result_name('MAV_MISSION_RESULT', mavlink.MAV_MISSION_INVALID_SEQUENCE)})")
            send_item(seq)
            sent_any.add(seq)
            last_sent = seq
            resend = (lambda s=seq: send_item(s))  # the next request, or the ACK after the last item (a repeat
            #                                         re-ACKs), is then awaited for the patience's next_s

    def _check_final_ack(self, msg: Any, wire: list[WireItem], last_sent: int | None, sent_any: set[int]) -> None:
        """The ACK that ends an upload: an error names the item last sent with its fields; an ACCEPTED before
        every item was requested is an error too."""
        if msg.type != mavlink.MAV_MISSION_ACCEPTED:
            item = "the item count" if last_sent is None else f"item {last_sent}"
            detail = ""
            if last_sent is not None:
                w = wire[last_sent]
                detail = (f" ({result_name('MAV_CMD', w.command)}, frame {w.frame}, params "
                          f"{[w.param1, w.param2, w.param3, w.param4]}, x {w.x}, y {w.y}, z {w.z:g})")
            raise MissionUploadError(f"vehicle {self.conn.name}: mission rejected at {item}{detail}: "
                                     f"{result_name('MAV_MISSION_RESULT', msg.type)}")
        if len(sent_any) < len(wire):
            missing = sorted(set(range(len(wire))) - sent_any)
            raise MissionUploadError(f"vehicle {self.conn.name}: accepted the mission before requesting items "
                                     f"{missing[:5]}{'...' if len(missing) > 5 else ''}")

    def download(self, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> list[WireItem]:
        """Download the vehicle's mission (``MISSION_REQUEST_LIST`` -> count -> each item -> ``MISSION_ACK``),
        each request resent by the link's :attr:`patience`."""
        ts, tc = self.conn.target()
        self.conn.drain_mailbox()

        def request_list() -> None:
            self.conn.send("mission_request_list_send", ts, tc, mission_type)

        count_msg = self._exchange(request_list, lambda m: m.get_type() == "MISSION_COUNT"
                                   and getattr(m, "mission_type", 0) == mission_type,
                                   self.conn.patience.silence(), "the mission count")
        count = int(count_msg.count)
        items: list[WireItem] = []
        for seq in range(count):
            def request_item(s: int = seq) -> None:
                self.conn.send("mission_request_int_send", ts, tc, s, mission_type)

            msg = self._exchange(request_item, lambda m, s=seq: m.get_type() in ("MISSION_ITEM_INT", "MISSION_ITEM")
                                 and int(m.seq) == s and getattr(m, "mission_type", 0) == mission_type,
                                 self.conn.patience.silence(first=False), f"item {seq}")
            if msg.get_type() == "MISSION_ITEM":  # a vehicle that answers the float form: convert
                frame = int(msg.frame)
                msg = _FloatItem(msg, encode_xy(frame, msg.x), encode_xy(frame, msg.y))
            items.append(WireItem.from_message(msg))
        self.conn.send("mission_ack_send", ts, tc, mavlink.MAV_MISSION_ACCEPTED, mission_type)
        return items

    def _exchange(self, send: Callable[[], None], accept: Callable[[Any], bool], silence: Silence,
                  what: str) -> Any:
        """Send, and resend by ``silence`` until a message ``accept`` takes arrives; an error ``MISSION_ACK``
        instead is final (:class:`MissionUploadError`), a late ``ACCEPTED`` of an earlier transaction is ignored."""
        send()
        while True:
            msg = self.conn.await_message(lambda m: accept(m) or m.get_type() == "MISSION_ACK", silence.wait_s)
            if msg is None:
                if silence.expired():
                    raise MissionUploadError(f"vehicle {self.conn.name}: download timed out waiting for {what} "
                                             f"({silence.resends} resends in {silence.silent_s:.1f} s, no answer "
                                             f"from {self.conn.address})")
                send()
                continue
            if msg.get_type() == "MISSION_ACK" and not accept(msg):
                if msg.type == mavlink.MAV_MISSION_ACCEPTED:
                    continue  # a late ACK of an earlier transaction
                raise MissionUploadError(f"vehicle {self.conn.name}: download refused at {what}: "
                                         f"{result_name('MAV_MISSION_RESULT', msg.type)}")
            return msg

    def verify(self, items: Sequence[MissionItemLike], skip_home: bool | None = None) -> list[WireItem]:
        """Download the mission and compare it item by item with ``items``; raise on any difference.

        ``skip_home`` (default: for ArduPilot-typed vehicles, which overwrite item 0 with their real home) leaves
        item 0 out of the comparison.
        """
        return compare_downloaded(self.conn.name, self.conn.identity, items, self.download(), skip_home)

    # ------------------------------------------------------------------ geofence (same protocol, mission_type 1)
    def clear(self, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> None:
        ts, tc = self.conn.target()
        self.conn.drain_mailbox()
        msg = self._exchange(lambda: self.conn.send("mission_clear_all_send", ts, tc, mission_type),
                             lambda m: m.get_type() == "MISSION_ACK", self.conn.patience.silence(),
                             "the clear-all acknowledgement")
        if msg.type != mavlink.MAV_MISSION_ACCEPTED:
            raise MissionUploadError(f"vehicle {self.conn.name}: clear-all refused: "
                                     f"{result_name('MAV_MISSION_RESULT', msg.type)}")



class _FloatItem:
    """A ``MISSION_ITEM`` (float x/y) seen through the ``MISSION_ITEM_INT`` field names."""

    def __init__(self, msg: Any, x: int, y: int):
        self._msg, self.x, self.y = msg, x, y

    def __getattr__(self, name: str) -> Any:
        return getattr(self._msg, name)
