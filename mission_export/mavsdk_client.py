"""The second, independent client: MAVSDK 4.x (the ctypes binding over ``libcmavsdk``) does the mission upload,
download and start; our code only compares and records.

:class:`MavsdkVehicle` has the same surface as :class:`mission_export.link.VehicleLink` (``wait_heartbeat``,
``upload_mission``, ``verify_mission``, ``start_mission``, ``seconds_since_last_message``), so
:func:`mission_export.flight.fly_vehicle` drives either.  MAVSDK owns its UDP socket, so it talks to a
:class:`~mission_export.telemetry.TlogRelay` that forwards to the vehicle and hands every vehicle frame to the
listeners (tlog recorder, mission monitor) — the tlog is the same whichever client flew.

MAVSDK reports failures as its own ``MissionRawResult``; the relay also sees the vehicle's ``MISSION_REQUEST``
and ``MISSION_ACK`` frames, so a rejection is reported like the pymavlink client does it: the vehicle, the item
(the last one requested) and the ``MAV_MISSION_RESULT`` name.
"""
from __future__ import annotations

from typing import Any, Callable, Iterable, Sequence

from .link import (MissionItemLike, compare_downloaded, MissionUploadError, VehicleCommandError, VehicleIdentity, VehicleLinkError,
                   WireItem, mavlink, result_name)
from .telemetry import TlogRelay


def vehicle_endpoint(address: str) -> tuple[str, int]:
    """``udp://HOST:PORT``, ``udpout:HOST:PORT`` or ``HOST:PORT`` -> ``(HOST, PORT)``: where the vehicle listens."""
    text = address.strip()
    for prefix in ("udp://", "udpout://", "udpout:", "udp:"):
        if text.startswith(prefix):
            text = text[len(prefix):]
            break
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit():
        raise VehicleLinkError(f"vehicle address {address!r}: expected udp://HOST:PORT for --client mavsdk")
    return host, int(port)


class _ProtocolSniffer:
    """Remembers the vehicle's last ``MISSION_REQUEST(_INT)`` seq and ``MISSION_ACK`` result, and its identity."""

    def __init__(self) -> None:
        self.last_requested: int | None = None
        self.last_ack: int | None = None
        self.identity: VehicleIdentity | None = None

    def __call__(self, msg: Any) -> None:
        t = msg.get_type()
        if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self.last_requested = int(msg.seq)
        elif t == "MISSION_ACK":
            self.last_ack = int(msg.type)
        elif t == "HEARTBEAT" and self.identity is None and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID:
            self.identity = VehicleIdentity(msg.get_srcSystem(), msg.get_srcComponent(), msg.autopilot, msg.type)

    def reset(self) -> None:
        self.last_requested = None
        self.last_ack = None


class MavsdkVehicle:
    """One vehicle flown through MAVSDK (ground-station component), behind a recording relay."""

    #: whole-upload attempts when MAVSDK reports a TIMEOUT (its own retries are few: 5 x 0.5 s per step)
    upload_attempts = 3

    def __init__(self, address: str, name: str = "", on_message: Iterable[Callable[[Any], None]] = ()):
        from mavsdk import ComponentType
        from mavsdk.mavsdk import Configuration, Mavsdk

        self.address = address
        self.name = name or address
        self._sniffer = _ProtocolSniffer()
        self._relay = TlogRelay(vehicle_endpoint(address), on_message=[self._sniffer, *on_message], name=self.name)
        self._sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        self._sdk.add_any_connection(self._relay.client_url)
        self._system = None
        self._mission = None
        self._action = None
        self.identity: VehicleIdentity | None = None

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> "MavsdkVehicle":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        self._mission = self._action = self._system = None
        if self._sdk is not None:
            self._sdk.destroy()
            self._sdk = None
        self._relay.close()

    @property
    def messages_received(self) -> int:
        return self._relay.messages_received

    def seconds_since_last_message(self) -> float:
        return self._relay.seconds_since_last_message()

    # ------------------------------------------------------------------ connection
    def wait_heartbeat(self, timeout_s: float = 15.0) -> VehicleIdentity:
        """Wait until MAVSDK has discovered the autopilot; its identity comes from the relayed HEARTBEAT."""
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.mission_raw import MissionRaw

        system = self._sdk.first_autopilot(timeout_s)
        if system is None or self._sniffer.identity is None:
            raise VehicleLinkError(f"vehicle {self.name}: MAVSDK found no autopilot at {self.address} in "
                                   f"{timeout_s:g} s")
        self._system = system
        self._mission = MissionRaw(system)
        self._action = Action(system)
        self.identity = self._sniffer.identity
        return self.identity

    def _require(self) -> None:
        if self._mission is None:
            self.wait_heartbeat()

    # ------------------------------------------------------------------ streams
    def set_message_interval(self, message_id: int, interval_s: float) -> None:
        """``MAV_CMD_SET_MESSAGE_INTERVAL`` sent by the relay as its own component (MAVSDK has no call for every
        stream, e.g. ``NAMED_VALUE_FLOAT``); fire and forget, sent twice against loss."""
        ident = self.identity or self.wait_heartbeat()
        for _ in range(2):
            self._relay.send_to_vehicle("command_long_send", ident.system_id, ident.component_id,
                                        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, message_id, interval_s * 1e6,
                                        0, 0, 0, 0, 0)

    # ------------------------------------------------------------------ mission
    @staticmethod
    def _to_mavsdk(item: MissionItemLike) -> Any:
        from mavsdk.plugins.mission_raw import MissionItem

        w = WireItem.from_item(item)
        return MissionItem(seq=w.seq, frame=w.frame, command=w.command, current=1 if w.seq == 0 else 0,
                           autocontinue=w.autocontinue, param1=w.param1, param2=w.param2, param3=w.param3,
                           param4=w.param4, x=w.x, y=w.y, z=w.z, mission_type=mavlink.MAV_MISSION_TYPE_MISSION)

    def upload_mission(self, items: Sequence[MissionItemLike]) -> bool:
        """Upload through MAVSDK; a failure raises :class:`MissionUploadError` naming the item and result.

        MAVSDK gives up after its own few retries on a lossy link (result ``TIMEOUT``); the vehicle then keeps its
        previous mission (atomic replace), so the whole transfer is tried again, up to :attr:`upload_attempts`
        times.  Any other result is final.
        """
        from mavsdk.plugins.mission_raw import MissionRawError, MissionRawResult

        self._require()
        plan = [self._to_mavsdk(it) for it in items]
        for attempt in range(1, self.upload_attempts + 1):
            self._sniffer.reset()
            try:
                self._mission.upload_mission(plan)
                return True
            except MissionRawError as exc:
                if exc.result == MissionRawResult.TIMEOUT and attempt < self.upload_attempts:
                    continue
                failure = exc
                break
        item = self._sniffer.last_requested
        where = "the item count" if item is None else f"item {item}"
        if item is not None and 0 <= item < len(items):
            where += f" ({result_name('MAV_CMD', int(items[item].command))})"
        vehicle_result = (result_name("MAV_MISSION_RESULT", self._sniffer.last_ack)
                          if self._sniffer.last_ack is not None else "no MISSION_ACK")
        tries = f", {attempt} attempts" if attempt > 1 else ""
        raise MissionUploadError(f"vehicle {self.name}: mission rejected at {where}: {vehicle_result} "
                                 f"(MAVSDK: {getattr(failure.result, 'name', failure.result)}{tries})")

    def download_mission(self) -> list[WireItem]:
        from mavsdk.plugins.mission_raw import MissionRawError

        self._require()
        try:
            got = self._mission.download_mission()
        except MissionRawError as exc:
            raise MissionUploadError(f"vehicle {self.name}: mission download failed "
                                     f"(MAVSDK: {getattr(exc.result, 'name', exc.result)})") from None
        return [WireItem.from_message(m) for m in got]

    def verify_mission(self, items: Sequence[MissionItemLike], skip_home: bool | None = None) -> list[WireItem]:
        """Download and compare field by field (as :meth:`VehicleLink.verify_mission`)."""
        return compare_downloaded(self.name, self.identity, items, self.download_mission(), skip_home)

    def start_mission(self) -> None:
        """Arm (MAVSDK Action) and start the mission (MAVSDK picks the mode commands for the autopilot type)."""
        from mavsdk.plugins.action import ActionError
        from mavsdk.plugins.mission_raw import MissionRawError

        self._require()
        try:
            self._action.arm()
        except ActionError as exc:
            raise VehicleCommandError(f"vehicle {self.name}: arming refused "
                                      f"(MAVSDK: {getattr(exc.result, 'name', exc.result)})") from None
        try:
            self._mission.start_mission()
        except MissionRawError as exc:
            raise VehicleCommandError(f"vehicle {self.name}: mission start refused "
                                      f"(MAVSDK: {getattr(exc.result, 'name', exc.result)})") from None
