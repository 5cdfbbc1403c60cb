"""Fly a fleet at once: per vehicle upload, verify, start, watch until landed, record a tlog; progress per UAV.

One thread per vehicle runs :func:`fly_vehicle`: connect (wait for the autopilot heartbeat), upload the mission
and download it again to compare (:mod:`mission_export.gcs.vehicle`, or MAVSDK with ``client="mavsdk"``), arm and start
it, then watch the telemetry until the vehicle has landed and disarmed.  Every message of the vehicle goes to
``<out_dir>/uav-<id>.tlog`` as it arrives.  A vehicle that stops answering for ``link_timeout_s`` ends its own
thread with status ``"lost"`` (the others fly on); a rejected mission ends it with ``"failed"`` and the error's
message.  :func:`fly_fleet` returns one :class:`VehicleOutcome` per UAV and never hangs: a mission that has not
finished when the *vehicle's* clock (``time_boot_ms``) has run :meth:`FlightOptions.deadline_s` past its start
times out — a mock that runs slower than its asked speed-up under load is not cut short — and a wall-clock
backstop (:meth:`FlightOptions.wall_deadline_s`) ends the wait for a vehicle whose clock does not move.  Every address is checked for the chosen
client before anything flies (:func:`mission_export.gcs.connection.parse_address`: an address kind the client cannot use is
an :class:`~mission_export.gcs.connection.AddressError` at once, not a timeout).

Progress (:class:`MissionMonitor`) does not assume that a vehicle names every item it reaches: ArduCopter's
``MISSION_ITEM_REACHED`` may name the DO item after the waypoint it reached, and its ``STATUSTEXT``
"Reached command #N" and ``MISSION_CURRENT`` are the reliable signals.  Any of them counts, and reaching item N
(or being at item N) means every item before it is done.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from ebtas_mav.errors import EbtasError

from .connection import STARTUP_RETRY_S, mavlink, parse_address
from .mission import MissionItemLike, mission_for_vehicle
from .commands import VehicleCommandError
from .vehicle import VehicleLink
from mission_export.telemetry import REACHED_TEXT
from .tlog import TlogRecorder

CLIENTS = ("pymavlink", "mavsdk")
#: Status of a vehicle's flight, in the order of severity.
STATUS_COMPLETED, STATUS_LOST, STATUS_TIMEOUT, STATUS_FAILED = "completed", "lost", "timeout", "failed"


#: Telemetry sample spacing wanted on the vehicle's clock [s] (a mock at a speedup streams per wall second, so the
#: wall interval asked for is spacing / speedup, never faster than MAX_STREAM_HZ).
STREAM_SPACING_S: dict[int, float] = {
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.25,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 1.0,
}
MAX_STREAM_HZ = 200.0


def stream_intervals(speedup: float) -> dict[int, float]:
    """Wall-clock interval [s] to request per message id so the log has the :data:`STREAM_SPACING_S` spacing."""
    return {mid: max(1.0 / MAX_STREAM_HZ, spacing / speedup) for mid, spacing in STREAM_SPACING_S.items()}


#: The wall-clock backstop allows this many times the vehicle-clock deadline at the asked speed-up.
WALL_BACKSTOP_FACTOR = 10.0


@dataclass
class FlightOptions:
    """How to fly: which client, the mock's speedup (telemetry rates, the wall backstop), and when to give up."""

    client: str = "pymavlink"
    speedup: float = 1.0
    link_timeout_s: float = 5.0        #: wall seconds without any message before a vehicle counts as lost
    heartbeat_timeout_s: float = 15.0  #: wall seconds to wait for the first heartbeat
    deadline_factor: float = 3.0       #: deadline = factor * expected mission seconds + margin, vehicle clock
    deadline_margin_s: float = 60.0
    tail_s: float = 1.0                #: wall seconds of telemetry still recorded after touch-down
    startup_retry_s: float = STARTUP_RETRY_S  #: wall seconds a transient reject of the item count is retried

    def __post_init__(self) -> None:
        if self.client not in CLIENTS:
            raise EbtasError(f"--client: choose {' or '.join(CLIENTS)}, got {self.client!r}")
        if not self.speedup > 0:
            raise EbtasError(f"--speedup: must be > 0, got {self.speedup!r}")
        if not self.startup_retry_s >= 0:
            raise EbtasError(f"--upload-retry: must be >= 0 s, got {self.startup_retry_s!r}")

    def deadline_s(self, expected_mission_s: float) -> float:
        """Vehicle seconds from the mission start after which an unfinished mission times out."""
        return self.deadline_factor * expected_mission_s + self.deadline_margin_s

    def wall_deadline_s(self, expected_mission_s: float) -> float:
        """Wall seconds after which the wait ends whatever the vehicle's clock says (it may not move at all)."""
        return WALL_BACKSTOP_FACTOR * self.deadline_factor * expected_mission_s / self.speedup + self.deadline_margin_s


@dataclass
class VehicleOutcome:
    """How one vehicle's flight ended."""

    uav_id: str
    address: str
    tlog: Path
    status: str = STATUS_FAILED
    error: str | None = None
    items_total: int = 0
    last_item_reached: int = -1
    system_id: int | None = None
    wall_s: float = 0.0
    messages: int = 0
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.status == STATUS_COMPLETED

    def to_dict(self) -> dict[str, Any]:
        return {"uav": self.uav_id, "address": self.address, "tlog": str(self.tlog), "status": self.status,
                "error": self.error, "items_total": self.items_total, "last_item_reached": self.last_item_reached,
                "system_id": self.system_id, "wall_s": self.wall_s, "messages": self.messages, "notes": self.notes}


class MissionMonitor:
    """Follows a vehicle's mission from its messages (a listener): items reached, armed and landed states.

    Progress comes from every signal a vehicle gives, none assumed exact: ``MISSION_ITEM_REACHED(seq)``,
    ``STATUSTEXT`` "Reached command #N" (ArduPilot) and ``MISSION_CURRENT(seq)`` (items before the current one are
    done).  Missions run in order, so :attr:`last_reached` is the highest item known done — a reached DO item
    after a waypoint (ArduCopter's ``MISSION_ITEM_REACHED``) implies the waypoint.

    The mission is over when the vehicle, having been armed, is disarmed again, or reports
    ``MAV_LANDED_STATE_ON_GROUND`` after having been in the air while the last item was reached or current (the
    final landing: a vehicle need not report reaching it).
    """

    def __init__(self, items_total: int, on_change: Callable[["MissionMonitor"], None] | None = None):
        self.items_total = items_total
        self.on_change = on_change
        self.reached: set[int] = set()       #: seqs named by MISSION_ITEM_REACHED or "Reached command #N"
        self.current_seq = -1
        self.armed = False
        self.was_armed = False
        self.in_air_seen = False
        self.landed_state = mavlink.MAV_LANDED_STATE_UNDEFINED
        self.clock_s: float | None = None    #: the vehicle's clock: the latest time_boot_ms seen [s]
        self.finished = threading.Event()

    def mission_started(self) -> None:
        """The mission has just been started: forget the arming history before it.  While a start is retried, an
        ArduCopter armed on the ground disarms itself (DISARM_DELAY, 10 s of its clock) and is armed again; that
        disarm is not the end of a flight."""
        self.was_armed = self.armed
        self.finished.clear()

    @property
    def last_reached(self) -> int:
        """The highest item known to be done (-1: none)."""
        named = max(self.reached) if self.reached else -1
        return max(named, min(self.current_seq, self.items_total) - 1)

    def _reach(self, seq: int) -> bool:
        if not 0 <= seq < max(self.items_total, 1) or seq in self.reached:
            return False
        before = self.last_reached
        self.reached.add(seq)
        return self.last_reached != before

    def __call__(self, msg: Any) -> None:
        mtype = msg.get_type()
        changed = False
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is not None and mtype != "BATTERY_STATUS":
            self.clock_s = boot_ms / 1000.0
        if mtype == "MISSION_ITEM_REACHED":
            changed = self._reach(int(msg.seq))
        elif mtype == "STATUSTEXT":
            text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else str(msg.text)
            match = REACHED_TEXT.search(text)
            if match:
                changed = self._reach(int(match.group(1)))
        elif mtype == "MISSION_CURRENT":
            if msg.seq != self.current_seq:
                self.current_seq = int(msg.seq)
                changed = True
        elif mtype == "HEARTBEAT" and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID:
            armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if armed != self.armed:
                self.armed = armed
                self.was_armed |= armed
                changed = True
        elif mtype == "EXTENDED_SYS_STATE":
            state = int(msg.landed_state)
            if state != self.landed_state:
                self.landed_state = state
                self.in_air_seen |= state in (mavlink.MAV_LANDED_STATE_IN_AIR, mavlink.MAV_LANDED_STATE_TAKEOFF,
                                              mavlink.MAV_LANDED_STATE_LANDING)
                changed = True
        if self.was_armed and not self.finished.is_set():
            disarmed_after_flight = not self.armed
            at_last_item = self.last_reached >= self.items_total - 1 or self.current_seq >= self.items_total - 1
            landed_at_end = (self.in_air_seen and self.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
                             and at_last_item)
            if disarmed_after_flight or landed_at_end:
                if landed_at_end:  # the landing completed the final item, named or not
                    self.reached.add(self.items_total - 1)
                self.finished.set()
                changed = True
        if changed and self.on_change is not None:
            self.on_change(self)


class FleetProgress:
    """Progress per UAV: one tqdm bar each on a terminal (items reached / items), silent otherwise."""

    def __init__(self, uav_ids: Sequence[str], enabled: bool):
        self.enabled = enabled
        self._bars: dict[str, Any] = {}
        self._lock = threading.Lock()
        if enabled:
            from tqdm import tqdm

            width = max(len(u) for u in uav_ids) if uav_ids else 1
            for i, uav in enumerate(uav_ids):
                self._bars[uav] = tqdm(total=1, desc=f"UAV {uav:<{width}}", position=i, leave=True,
                                       unit="item", dynamic_ncols=True)

    def update(self, uav: str, phase: str, done: int | None = None, total: int | None = None) -> None:
        bar = self._bars.get(uav)
        if bar is None:
            return
        with self._lock:
            if total is not None and bar.total != total:
                bar.total = total
            if done is not None:
                bar.n = max(0, done)
            bar.set_postfix_str(phase, refresh=False)
            bar.refresh()

    def close(self) -> None:
        for bar in self._bars.values():
            bar.close()


def fly_vehicle(uav_id: str, address: str, items: Sequence[MissionItemLike], tlog: Path,
                options: FlightOptions, expected_mission_s: float,
                progress: FleetProgress | None = None, fence: Sequence = ()) -> VehicleOutcome:
    """Fly one vehicle end to end; never raises for vehicle-side problems (they become the outcome's status).

    ``fence``: exclusion polygons ``[[(lat, lon), ...], ...]`` (the scenario's no-fly zones), uploaded as the
    vehicle's fence list and read back after the mission (pymavlink client; MAVSDK 4's mission_raw has no fence
    upload, so it flies without and the outcome says so)."""
    outcome = VehicleOutcome(uav_id=uav_id, address=address, tlog=Path(tlog), items_total=len(items))
    report = (lambda phase, done=None: progress.update(uav_id, phase, done, outcome.items_total)) if progress else \
        (lambda phase, done=None: None)
    monitor = MissionMonitor(len(items), on_change=lambda m: report("flying", m.last_reached + 1))
    recorder = TlogRecorder(tlog)
    started = time.monotonic()
    session = None
    try:
        if options.client == "mavsdk":
            from .mavsdk_client import MavsdkVehicle

            session = MavsdkVehicle(address, name=uav_id, on_message=[recorder, monitor],
                                    startup_retry_s=options.startup_retry_s)
        else:
            session = VehicleLink(address, name=uav_id, on_message=[recorder, monitor],
                                  startup_retry_s=options.startup_retry_s)
        with session:
            report("connecting")
            ident = session.wait_heartbeat(options.heartbeat_timeout_s)
            outcome.system_id = ident.system_id
            for message_id, interval in stream_intervals(options.speedup).items():
                try:
                    session.set_message_interval(message_id, interval)
                except VehicleCommandError:  # a vehicle that cannot stream faster: fly with its own rates
                    pass
            flown = mission_for_vehicle(items, ident)   # PX4: seq 0 is a real item, home is not sent
            monitor.items_total = outcome.items_total = len(flown)
            report("uploading")
            session.upload_mission(flown)
            session.verify_mission(flown)
            if fence:
                if hasattr(session, "upload_fence"):
                    session.upload_fence(fence)
                    session.verify_fence(fence)
                else:
                    outcome.notes.append(f"vehicle {uav_id}: the {options.client} client uploads no geofence; "
                                         f"flown without the {len(fence)} no-fly polygon(s)")
            report("starting")
            session.start_mission()
            monitor.mission_started()
            report("flying", 0)
            outcome.status = _watch(session, monitor, options, expected_mission_s)
            if outcome.status == STATUS_LOST:
                outcome.error = (f"vehicle {uav_id}: no message for {options.link_timeout_s:g} s after item "
                                 f"{monitor.last_reached} of {outcome.items_total - 1}")
            elif outcome.status == STATUS_TIMEOUT:
                outcome.error = (f"vehicle {uav_id}: mission not finished within "
                                 f"{options.deadline_s(expected_mission_s):.0f} s of the vehicle's clock "
                                 f"(item {monitor.last_reached} of {outcome.items_total - 1})")
    except EbtasError as exc:
        outcome.status = STATUS_FAILED
        outcome.error = str(exc)
    finally:
        if session is not None:  # also after a failure; after close: the reader thread has stopped
            outcome.messages = session.messages_received
        recorder.close()
        outcome.last_item_reached = monitor.last_reached
        outcome.wall_s = time.monotonic() - started
        report(outcome.status, monitor.last_reached + 1)
    return outcome


def _watch(session: Any, monitor: MissionMonitor, options: FlightOptions, expected_mission_s: float) -> str:
    """Wait for the mission's end; lost after ``link_timeout_s`` wall seconds of silence, timed out when the
    vehicle's clock has run the deadline past the start (or the wall backstop passed)."""
    wall_deadline = time.monotonic() + options.wall_deadline_s(expected_mission_s)
    clock_deadline = None
    while True:
        if monitor.finished.wait(0.1):
            time.sleep(options.tail_s)  # a few samples on the ground: the final energy, the landed state
            return STATUS_COMPLETED
        if session.seconds_since_last_message() > options.link_timeout_s:
            return STATUS_LOST
        if clock_deadline is None and monitor.clock_s is not None:
            clock_deadline = monitor.clock_s + options.deadline_s(expected_mission_s)
        if (clock_deadline is not None and monitor.clock_s > clock_deadline) or time.monotonic() > wall_deadline:
            return STATUS_TIMEOUT


def fly_fleet(missions: Mapping[str, Sequence[MissionItemLike]], addresses: Mapping[str, str], out_dir: str | Path,
              options: FlightOptions, expected_mission_s: Mapping[str, float],
              show_progress: bool = False, fences: Mapping[str, Sequence] | None = None) -> list[VehicleOutcome]:
    """Fly every UAV of ``missions`` at once (one thread each); tlogs go to ``out_dir/uav-<id>.tlog``.

    ``addresses`` maps UAV id -> vehicle address; ``expected_mission_s`` maps UAV id -> the planned flight
    duration in vehicle seconds (sets the wall-clock deadline with the speedup); ``fences`` maps UAV id -> its
    exclusion polygons (see :func:`fly_vehicle`).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    missing = [u for u in missions if u not in addresses]
    if missing:
        raise EbtasError(f"no vehicle address for UAV(s) {', '.join(missing)}")
    for uav in missions:  # a kind the client cannot use: one line at once (AddressError, exit 2), not a timeout
        parse_address(addresses[uav], options.client)
    uav_ids = list(missions)
    progress = FleetProgress(uav_ids, enabled=show_progress)
    outcomes: dict[str, VehicleOutcome] = {}

    def run(uav: str) -> None:
        outcomes[uav] = fly_vehicle(uav, addresses[uav], missions[uav], tlog_path(out_dir, uav), options,
                                    expected_mission_s.get(uav, 0.0), progress, (fences or {}).get(uav, ()))

    threads = [threading.Thread(target=run, args=(u,), name=f"fly-{u}", daemon=True) for u in uav_ids]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    progress.close()
    return [outcomes[u] for u in uav_ids]


def tlog_path(out_dir: str | Path, uav_id: str) -> Path:
    return Path(out_dir) / f"uav-{uav_id}.tlog"
