"""The mission microservice, vehicle side (MAVLINK.md, "Mission protocol"; mavlink.io mission protocol).

* Upload: ``MISSION_COUNT`` -> ``MISSION_REQUEST_INT(0)`` -> ``MISSION_ITEM_INT(0)`` -> ... -> ``MISSION_ACK``.  An
  item that is not the expected one (duplicate, out of order) triggers an immediate re-request of the expected
  seq.  Silence re-requests after ``item_timeout_s`` (250 ms per item, 1500 ms for the first request, as the spec
  says); after ``retries`` consecutive silent timeouts (the vehicle's default 32: 8 s, ArduCopter's upload timeout)
  the upload is abandoned with
  ``MAV_MISSION_OPERATION_CANCELLED``.  The new mission replaces the old one only once every item has arrived
  (atomic replace): a failed, cancelled or abandoned upload leaves the previous mission in place.  A repeated last
  item after completion (the GCS missed our ACK) is answered with the ACK again.
* Items are checked on arrival: an unsupported command gets ``MAV_MISSION_UNSUPPORTED`` (in the PX4 flavour also
  a spline waypoint, which PX4 has no implementation of), a frame outside
  :data:`GLOBAL_FRAMES` / :data:`NON_POSITION_FRAMES` ``MAV_MISSION_UNSUPPORTED_FRAME``, a missing position on a
  navigation item ``MAV_MISSION_INVALID_PARAM5_X`` / ``..._Y``; the error ACK ends the upload.
* Download: ``MISSION_REQUEST_LIST`` -> ``MISSION_COUNT``; each ``MISSION_REQUEST_INT`` (or legacy
  ``MISSION_REQUEST``) is answered with ``MISSION_ITEM_INT`` (or ``MISSION_ITEM``).  Items are stored exactly as
  uploaded, so a download returns them bit for bit.
* ``MISSION_CLEAR_ALL`` empties the list (``MAV_MISSION_TYPE_ALL`` clears all three lists) and ACKs.
* ``MISSION_SET_CURRENT`` is forwarded to the vehicle (it answers with ``MISSION_CURRENT``).
Mission, fence and rally lists are stored alike; only the mission list is flown.  The fence list takes only the
fence commands (``MAV_CMD_NAV_FENCE_*``, 5000-5004; polygon vertices with param1 = the vertex count >= 3).

ArduPilot flavour (``flavour="ardupilot"``): the real-autopilot behaviours of ArduCopter 4.5.6 measured on its SITL
(``../shared/ardupilot-sitl/README.md``, MAVLINK.md "What a real autopilot does"):

* ``MISSION_COUNT`` is answered ``MAV_MISSION_NO_SPACE`` while ``clock()`` (simulated seconds since boot) is below
  ``refuse_until_s``; the same upload is accepted afterwards (``refuse_until_s=0``: never refused).
* The mission list is stored as ArduCopter stores it (:func:`ardupilot_stored`), so a download returns:
  item 0 = the vehicle's home (``NAV_WAYPOINT``, frame 0, lat/lon/alt AMSL of ``home()``, params 0) whatever was
  uploaded there; ``DO_CHANGE_SPEED`` with frame 0, params 1-3 kept (speed type as an integer) and no position;
  ``NAV_WAYPOINT`` / ``NAV_LOITER_TIME`` with param 1 (hold) in whole seconds (truncated, as a 16-bit integer)
  and params 2-4 returned 0 (the acceptance radius is ArduCopter's WPNAV_RADIUS, not the item's); ``NAV_LAND``
  param 4 returned 1; ``NAV_TAKEOFF`` keeps param 1 only; ``NAV_DELAY`` keeps params 1-4; ``RTL`` nothing.
  Positions: lat/lon as int32 degrees * 1e7 (as sent in ``MISSION_ITEM_INT``), altitude as whole centimetres
  (truncated), the frame by its altitude reference (5 -> 0, 6 -> 3, 11 -> 10).  Params travel as float32.
  What the vehicle flies (positions, whole-second holds, speeds) is kept; the fields dropped are those the
  mock's flight never reads except the waypoint acceptance radius, which becomes the vehicle's own
  (the vehicle profile's WPNAV_RADIUS).  Fence and rally lists are kept as sent.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from ebtas_mav.vehicle.commands import (DO_CHANGE_SPEED, FRAME_GLOBAL, FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT,
                                       FRAME_GLOBAL_RELATIVE_ALT_INT, FRAME_GLOBAL_TERRAIN_ALT,
                                       FRAME_GLOBAL_TERRAIN_ALT_INT, FRAME_MISSION, GLOBAL_FRAMES, NAV_DELAY,
                                       NAV_LAND, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_SPLINE_WAYPOINT,
                                       NAV_TAKEOFF, NAV_WAYPOINT)

from ebtas_mav.vehicle.items import MissionFields

from ._mavlink import mavlink

#: Commands the vehicle can fly.
SUPPORTED_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF,
                                NAV_SPLINE_WAYPOINT, NAV_DELAY, DO_CHANGE_SPEED})
#: Commands that need a position (x = lat, y = lon); LAND may leave it 0 (land where it is).
POSITION_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_TIME, NAV_SPLINE_WAYPOINT})
#: Frames accepted for items without a position (DO_CHANGE_SPEED, NAV_DELAY, RTL): MAV_FRAME_MISSION too.
NON_POSITION_FRAMES = GLOBAL_FRAMES | {FRAME_MISSION}
MISSION_TYPES = (0, 1, 2)  # MISSION, FENCE, RALLY
#: Fence-list commands: NAV_FENCE_RETURN_POINT, POLYGON_VERTEX_INCLUSION / _EXCLUSION, CIRCLE_INCLUSION / _EXCLUSION.
FENCE_COMMANDS = frozenset({5000, 5001, 5002, 5003, 5004})
#: Fence polygon vertices (param1 = the polygon's vertex count, at least 3).
FENCE_VERTEX_COMMANDS = frozenset({5001, 5002})
MISSION_TYPE_ALL = 255
#: Largest list the vehicle stores (MAV_MISSION_NO_SPACE beyond).
MAX_ITEMS = 10_000


@dataclass(frozen=True)
class StoredItem(MissionFields):
    """One stored item: the fields of ``MISSION_ITEM_INT`` (:class:`~ebtas_mav.vehicle.items.MissionFields`; x, y
    are the int32 degrees * 1e7 of global frames) and the list it belongs to."""

    mission_type: int = 0

    @property
    def lat_deg(self) -> float:
        return self.x / 1e7

    @property
    def lon_deg(self) -> float:
        return self.y / 1e7

    @classmethod
    def from_message(cls, msg) -> "StoredItem":
        """From ``MISSION_ITEM_INT`` (exact) or legacy ``MISSION_ITEM`` (float degrees, scaled to 1e-7)."""
        if msg.get_type() == "MISSION_ITEM_INT":
            x, y = int(msg.x), int(msg.y)
        elif msg.frame in GLOBAL_FRAMES:
            x, y = int(round(msg.x * 1e7)), int(round(msg.y * 1e7))
        else:
            x, y = int(round(msg.x)), int(round(msg.y))
        return cls(seq=msg.seq, frame=msg.frame, command=msg.command, current=msg.current,
                   autocontinue=msg.autocontinue, param1=msg.param1, param2=msg.param2, param3=msg.param3,
                   param4=msg.param4, x=x, y=y, z=msg.z, mission_type=getattr(msg, "mission_type", 0))

    def to_int_message(self, target_system: int, target_component: int):
        return mavlink.MAVLink_mission_item_int_message(
            target_system, target_component, self.seq, self.frame, self.command, self.current,
            self.autocontinue, self.param1, self.param2, self.param3, self.param4, self.x, self.y, self.z,
            self.mission_type)

    def to_float_message(self, target_system: int, target_component: int):
        scale = 1e7 if self.frame in GLOBAL_FRAMES else 1.0
        return mavlink.MAVLink_mission_item_message(
            target_system, target_component, self.seq, self.frame, self.command, self.current,
            self.autocontinue, self.param1, self.param2, self.param3, self.param4, self.x / scale, self.y / scale,
            self.z, self.mission_type)


#: Mission commands PX4 1.15 has no implementation for: it refuses the item (and so the whole upload).  It also
#: refuses a DO_CHANGE_SPEED in any frame but MAV_FRAME_MISSION (2), with the same result (PX4 1.15.4 SITL).
PX4_UNSUPPORTED_COMMANDS = frozenset({NAV_SPLINE_WAYPOINT})


def check_item(item: StoredItem, flavour: str = "ardupilot") -> int:
    """``MAV_MISSION_RESULT`` for one item: 0 if the vehicle can store and fly it, else the error code.  The PX4
    flavour refuses what PX4 has no implementation of (:data:`PX4_UNSUPPORTED_COMMANDS`: spline waypoints) and a
    DO_CHANGE_SPEED outside ``MAV_FRAME_MISSION`` with ``MAV_MISSION_UNSUPPORTED``, as PX4 does."""
    if flavour == "px4" and item.mission_type == 0 and (
            item.command in PX4_UNSUPPORTED_COMMANDS or (item.command == DO_CHANGE_SPEED and item.frame != FRAME_MISSION)):
        return mavlink.MAV_MISSION_UNSUPPORTED
    if item.mission_type == 1:           # the fence list: fence commands with a position (stored, not flown)
        if item.command not in FENCE_COMMANDS:
            return mavlink.MAV_MISSION_UNSUPPORTED
        if item.command in FENCE_VERTEX_COMMANDS and not (item.param1 >= 3 and float(item.param1).is_integer()):
            return mavlink.MAV_MISSION_INVALID_PARAM1
        if not -90e7 <= item.x <= 90e7:
            return mavlink.MAV_MISSION_INVALID_PARAM5_X
        if not -180e7 <= item.y <= 180e7:
            return mavlink.MAV_MISSION_INVALID_PARAM6_Y
        return mavlink.MAV_MISSION_ACCEPTED
    if item.mission_type != 0:
        return mavlink.MAV_MISSION_ACCEPTED  # rally items are stored, not interpreted
    if item.command not in SUPPORTED_COMMANDS:
        return mavlink.MAV_MISSION_UNSUPPORTED
    frames = GLOBAL_FRAMES if item.command in POSITION_COMMANDS | {NAV_LAND, NAV_TAKEOFF} else NON_POSITION_FRAMES
    if item.frame not in frames:
        return mavlink.MAV_MISSION_UNSUPPORTED_FRAME
    if item.command in POSITION_COMMANDS:
        if item.x == 0 or not -90e7 <= item.x <= 90e7:
            return mavlink.MAV_MISSION_INVALID_PARAM5_X
        if not -180e7 <= item.y <= 180e7:
            return mavlink.MAV_MISSION_INVALID_PARAM6_Y
    if item.command == DO_CHANGE_SPEED and item.param2 < 0 and item.param2 != -1:
        return mavlink.MAV_MISSION_INVALID_PARAM2
    return mavlink.MAV_MISSION_ACCEPTED


#: ArduPilot: which params (1-based) each command keeps; the others come back 0 (NAV_LAND's param 4 comes back 1).
ARDUPILOT_PARAMS_KEPT = {NAV_WAYPOINT: (1,), NAV_LOITER_TIME: (1,), NAV_RETURN_TO_LAUNCH: (), NAV_LAND: (1,),
                         NAV_TAKEOFF: (1,), NAV_SPLINE_WAYPOINT: (1,), NAV_DELAY: (1, 2, 3, 4),
                         DO_CHANGE_SPEED: (1, 2, 3)}
#: ArduPilot: params stored as 16-bit whole seconds (truncated).
ARDUPILOT_WHOLE_SECONDS = {NAV_WAYPOINT: (1,), NAV_LOITER_TIME: (1,), NAV_SPLINE_WAYPOINT: (1,)}
#: ArduPilot: params stored as 8-bit integers (DO_CHANGE_SPEED speed type).
ARDUPILOT_INTEGER_PARAMS = {DO_CHANGE_SPEED: (1,)}
#: ArduPilot: commands whose x/y/z are a location (the rest return 0, 0, 0 in frame 0).
ARDUPILOT_LOCATION_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF, NAV_SPLINE_WAYPOINT})
#: The altitude reference of a frame as ArduPilot returns it (the _INT frames are the same references).
ARDUPILOT_FRAME = {FRAME_GLOBAL: FRAME_GLOBAL, FRAME_GLOBAL_INT: FRAME_GLOBAL,
                   FRAME_GLOBAL_RELATIVE_ALT: FRAME_GLOBAL_RELATIVE_ALT,
                   FRAME_GLOBAL_RELATIVE_ALT_INT: FRAME_GLOBAL_RELATIVE_ALT,
                   FRAME_GLOBAL_TERRAIN_ALT: FRAME_GLOBAL_TERRAIN_ALT,
                   FRAME_GLOBAL_TERRAIN_ALT_INT: FRAME_GLOBAL_TERRAIN_ALT}


def _f32(value: float) -> float:
    return float(np.float32(value))


def _cm(z: float) -> float:
    """An altitude as ArduPilot keeps it: float32 metres -> whole centimetres (truncated toward zero)."""
    return math.trunc(float(np.float32(z) * np.float32(100.0))) / 100.0


def ardupilot_stored(item: StoredItem, home: tuple[float, float, float] | None) -> StoredItem:
    """``item`` as ArduCopter 4.5.6 stores it and returns it on download (see the module docstring)."""
    if item.mission_type != 0:
        return item
    if item.seq == 0 and home is not None:
        lat, lon, alt = home
        return StoredItem(0, FRAME_GLOBAL, NAV_WAYPOINT, item.current, 1, 0.0, 0.0, 0.0, 0.0, int(round(lat * 1e7)),
                           int(round(lon * 1e7)), _cm(alt))
    cmd = item.command
    kept = ARDUPILOT_PARAMS_KEPT.get(cmd)
    params = [item.param1, item.param2, item.param3, item.param4]
    if kept is not None:
        params = [_f32(p) if i + 1 in kept else 0.0 for i, p in enumerate(params)]
    for i in ARDUPILOT_WHOLE_SECONDS.get(cmd, ()):
        params[i - 1] = float(min(max(math.trunc(params[i - 1]), 0), 65535)) if params[i - 1] == params[i - 1] \
            else 0.0
    for i in ARDUPILOT_INTEGER_PARAMS.get(cmd, ()):
        params[i - 1] = float(min(max(math.trunc(params[i - 1]), 0), 255)) if params[i - 1] == params[i - 1] \
            else 0.0
    if cmd == NAV_LAND:
        params[3] = 1.0
    if cmd in ARDUPILOT_LOCATION_COMMANDS or kept is None:
        frame = ARDUPILOT_FRAME.get(item.frame, item.frame)
        x, y, z = item.x, item.y, _cm(item.z)
    else:
        frame, x, y, z = 0, 0, 0, 0.0
    return replace(item, frame=frame, param1=params[0], param2=params[1], param3=params[2], param4=params[3],
                   x=x, y=y, z=z)


@dataclass
class _Upload:
    mission_type: int
    count: int
    items: list
    peer: tuple[int, int]
    last_activity: float
    retries: int = 0


@dataclass(frozen=True)
class ProtocolTimeouts:
    """Protocol timeouts (the spec's defaults) and the retry limit (silent re-requests before an upload is
    abandoned: 32 x 0.25 s is ArduCopter's 8 s upload timeout)."""

    first_timeout_s: float = 1.5
    item_timeout_s: float = 0.25
    retries: int = 32


class MissionService:
    """Stores the lists and runs the upload / download state machines.

    ``send(msg)`` transmits; ``on_change(mission_type)`` is called after a list was replaced or cleared;
    ``on_set_current(seq)`` after a valid ``MISSION_SET_CURRENT``.
    """

    HANDLED = frozenset({"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                         "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_CLEAR_ALL", "MISSION_ACK",
                         "MISSION_SET_CURRENT"})

    def __init__(self, send: Callable, timing: ProtocolTimeouts = ProtocolTimeouts(),
                 on_change: Callable[[int], None] | None = None,
                 on_set_current: Callable[[int], bool] | None = None,
                 flavour: str = "px4", refuse_until_s: float = 0.0,
                 home: Callable[[], tuple[float, float, float]] | None = None,
                 clock: Callable[[], float] | None = None):
        # flavour "ardupilot": store and return items as ArduCopter 4.5.6 does; refuse_until_s: MISSION_COUNT is
        # answered MAV_MISSION_NO_SPACE until clock() (simulated s since boot) reaches it; home(): (lat, lon,
        # alt AMSL) of the vehicle's home, returned as item 0 on download (ArduPilot).  See the module docstring.
        self.flavour = flavour
        self.refuse_until_s = refuse_until_s
        self.home = home
        self.clock = clock or (lambda: 0.0)
        self._send = send
        self.timing = timing
        self.on_change = on_change or (lambda _t: None)
        self.on_set_current = on_set_current or (lambda _s: False)
        self.lists: dict[int, tuple[StoredItem, ...]] = {t: () for t in MISSION_TYPES}
        self._upload: _Upload | None = None
        self._completed: tuple[int, int, tuple[int, int]] | None = None  # (type, last seq, peer) of last upload
        self.stats = {"uploads_accepted": 0, "uploads_failed": 0, "uploads_abandoned": 0, "re_requests": 0,
                      "items_sent": 0, "uploads_refused": 0}

    @property
    def mission(self) -> tuple[StoredItem, ...]:
        return self.lists[0]

    @property
    def upload_in_progress(self) -> bool:
        return self._upload is not None

    # --------------------------------------------------------------- dispatch
    def handle(self, msg, now: float) -> None:
        kind = msg.get_type()
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "MISSION_COUNT":
            self._on_count(msg, peer, now)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._on_item(msg, peer, now)
        elif kind == "MISSION_REQUEST_LIST":
            mtype = getattr(msg, "mission_type", 0)
            if mtype not in MISSION_TYPES:
                self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, mtype)
                return
            self._send(mavlink.MAVLink_mission_count_message(peer[0], peer[1], len(self.lists[mtype]), mtype))
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._on_request(msg, peer, as_int=kind == "MISSION_REQUEST_INT")
        elif kind == "MISSION_CLEAR_ALL":
            mtype = getattr(msg, "mission_type", 0)
            types = MISSION_TYPES if mtype == MISSION_TYPE_ALL else (mtype,)
            if any(t not in MISSION_TYPES for t in types):
                self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, mtype)
                return
            for t in types:
                self.lists[t] = ()
                self.on_change(t)
            self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mtype)
        elif kind == "MISSION_SET_CURRENT":
            self.on_set_current(msg.seq)
        # MISSION_ACK from the GCS ends a download: nothing to do.

    # --------------------------------------------------------------- upload
    def _on_count(self, msg, peer, now: float) -> None:
        mtype = getattr(msg, "mission_type", 0)
        if mtype not in MISSION_TYPES:
            self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if msg.count > MAX_ITEMS:
            self._ack(peer, mavlink.MAV_MISSION_NO_SPACE, mtype)
            return
        if self.flavour == "ardupilot" and self.clock() < self.refuse_until_s:
            self.stats["uploads_refused"] += 1  # ArduCopter shortly after boot: "no space" at the item count
            self._ack(peer, mavlink.MAV_MISSION_NO_SPACE, mtype)
            return
        if msg.count == 0:
            self._upload = None
            self.lists[mtype] = ()
            self.on_change(mtype)
            self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mtype)
            return
        up = self._upload
        if up is not None and up.mission_type == mtype and up.count == msg.count and up.peer == peer \
                and not up.items:
            self._request(up, now)  # the GCS resent the count: our first request was lost
            return
        self._upload = _Upload(mtype, msg.count, [], peer, now)
        self._completed = None
        self._request(self._upload, now)

    def _request(self, up: _Upload, now: float) -> None:
        up.last_activity = now
        self._send(mavlink.MAVLink_mission_request_int_message(up.peer[0], up.peer[1], len(up.items),
                                                               up.mission_type))

    def _on_item(self, msg, peer, now: float) -> None:
        mtype = getattr(msg, "mission_type", 0)
        up = self._upload
        if up is None or up.mission_type != mtype or up.peer != peer:
            done = self._completed
            if done is not None and done[0] == mtype and done[2] == peer and msg.seq == done[1]:
                self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mtype)  # our ACK was lost; say it again
            elif up is None:
                self._ack(peer, mavlink.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        if msg.seq != len(up.items):
            self.stats["re_requests"] += 1
            self._request(up, now)
            return
        item = StoredItem.from_message(msg)
        result = check_item(item, self.flavour)
        if result != mavlink.MAV_MISSION_ACCEPTED:
            self._upload = None
            self.stats["uploads_failed"] += 1
            self._ack(peer, result, mtype)
            return
        up.items.append(item)
        up.retries = 0
        if len(up.items) < up.count:
            self._request(up, now)
            return
        self.lists[mtype] = self._stored(up.items)
        self._upload = None
        self._completed = (mtype, up.count - 1, peer)
        self.stats["uploads_accepted"] += 1
        self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mtype)
        self.on_change(mtype)

    def tick(self, now: float) -> None:
        """Re-request on timeout; abandon after the retry limit (the old list stays)."""
        up = self._upload
        if up is None:
            return
        timeout = self.timing.first_timeout_s if not up.items else self.timing.item_timeout_s
        if now - up.last_activity < timeout:
            return
        if up.retries >= self.timing.retries:
            self._upload = None
            self.stats["uploads_abandoned"] += 1
            self._ack(up.peer, mavlink.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
            return
        up.retries += 1
        self.stats["re_requests"] += 1
        self._request(up, now)

    def _stored(self, items: list) -> tuple[StoredItem, ...]:
        """The list as the vehicle keeps it: as sent (PX4), or as ArduCopter stores it."""
        if self.flavour != "ardupilot":
            return tuple(items)
        home = self.home() if self.home is not None else None
        return tuple(ardupilot_stored(it, home) for it in items)

    # --------------------------------------------------------------- download
    def _on_request(self, msg, peer, as_int: bool) -> None:
        mtype = getattr(msg, "mission_type", 0)
        items = self.lists.get(mtype)
        if items is None:
            self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if not 0 <= msg.seq < len(items):
            self._ack(peer, mavlink.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        item = items[msg.seq]
        self.stats["items_sent"] += 1
        self._send(item.to_int_message(*peer) if as_int else item.to_float_message(*peer))

    def _ack(self, peer, result: int, mtype: int) -> None:
        self._send(mavlink.MAVLink_mission_ack_message(peer[0], peer[1], result, mtype))
