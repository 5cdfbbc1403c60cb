"""The second, independent client: MAVSDK 4.x (the ctypes binding over ``libcmavsdk``) does the mission upload,
download and start; our code only compares and records.

:class:`MavsdkVehicle` has the same surface as :class:`mission_export.gcs.vehicle.VehicleLink` (``wait_heartbeat``,
``upload_mission``, ``verify_mission``, ``start_mission``, ``seconds_since_last_message``), so
:func:`mission_export.gcs.flight.fly_vehicle` drives either.  MAVSDK owns its UDP socket, so it talks to a
:class:`~mission_export.gcs.tlog.TlogRelay` that forwards to the vehicle and hands every vehicle frame to the
listeners (tlog recorder, mission monitor) — the tlog is the same whichever client flew.

MAVSDK waits by the same :class:`~mission_export.gcs.patience.Patience` as the pymavlink client as far as it can be
told to: its timeout (every command and mission-transfer step, resent up to its own 5 times) is set to the
patience's first wait, so that it too waits out a vehicle that is silent for some seconds (5 resends of 1.5 s),
and a transfer it still reports as ``TIMEOUT`` is started again, up to :attr:`MavsdkVehicle.upload_attempts`
times.  MAVSDK's own heartbeat time-out (3 s) cannot be changed; the mock keeps its heartbeat on the wall clock.

MAVSDK reports failures as its own ``MissionRawResult``; the relay also sees the vehicle's ``MISSION_REQUEST``
and ``MISSION_ACK`` frames, so a rejection is reported like the pymavlink client does it: the vehicle, the item
(the last one requested) and the ``MAV_MISSION_RESULT`` name.  A transient reject of the item count (a vehicle
starting up: ``NO_SPACE`` / ``DENIED`` / ``ERROR``) is retried for ``startup_retry_s`` wall seconds, as by the
pymavlink client.

A PX4 vehicle asks for the items of its first upload after boot with the legacy ``MISSION_REQUEST``; MAVSDK answers
each of those with ``MAV_MISSION_UNSUPPORTED`` to make it switch to ``MISSION_REQUEST_INT``, and PX4 toggles its
mode at every such answer.  PX4 resends a request after 250 ms of *its* clock (50 ms of wall time in a SITL at 5x),
so several of them are answered, the mode flips back and forth, no item is taken in and PX4 gives the transfer up
("Operation timeout", 5 s of its clock): MAVSDK's first upload to a PX4 SITL at 5x failed so every time (at 1x it
works).  PX4 takes ``MISSION_REQUEST_INT`` mode on any ``MISSION_REQUEST_INT`` it receives, so before the first
upload to a PX4 vehicle the relay sends it one of its own (:data:`PX4_INT_MODE_WAIT_S`; PX4 ignores it as a request
outside a transfer, with a STATUSTEXT): PX4 then asks with ``MISSION_REQUEST_INT`` from the first item on.

Addresses (:func:`mission_export.gcs.connection.parse_address` with ``client="mavsdk"``): ``udp:HOST:PORT`` and its forms
(the vehicle listens; :class:`~mission_export.gcs.tlog.TlogRelay` sends to it), ``udpin:HOST:PORT`` (the relay
listens there and answers whoever sends) and ``tcp:HOST:PORT`` / ``tcp://`` / ``tcpout://`` (the relay is the TCP
client of the vehicle's server, e.g. ArduPilot SITL).  MAVSDK itself always talks UDP to the relay, so every form
keeps the tlog.  Other kinds (serial, ``tcpin:``) are refused at once with :class:`~mission_export.gcs.connection.AddressError`.
"""
from __future__ import annotations

import ctypes
import socket
import threading
import time
from typing import Any, Callable, Iterable, Sequence

from .mission import (STARTUP_RETRY_INTERVAL_S, TRANSIENT_COUNT_RESULTS, MissionItemLike,
                                        MissionUploadError, WireItem, compare_downloaded)
from .connection import (AddressError, STARTUP_RETRY_S, VehicleAddress, VehicleIdentity,
                                           VehicleLinkError, mavlink, parse_address, result_name)
from .commands import VehicleCommandError
from .patience import PATIENCE, Patience
from .tlog import RecordingRelay, TlogRelay, udp_socket

#: Wall seconds to wait for a vehicle's TCP server to accept the connection.
TCP_CONNECT_TIMEOUT_S = 3.0
#: Wall seconds between the relay's MISSION_REQUEST_INT that puts a PX4 vehicle in int mode and MAVSDK's upload
#: (whatever the vehicle answers to it has passed the relay by then and does not meet MAVSDK's transfer).
PX4_INT_MODE_WAIT_S = 0.3


def vehicle_endpoint(address: str) -> tuple[str, int]:
    """Where a UDP vehicle listens: ``udp://HOST:PORT``, ``udpout:HOST:PORT`` or ``HOST:PORT`` -> ``(HOST, PORT)``;
    :class:`~mission_export.gcs.connection.AddressError` for any other kind."""
    parsed = parse_address(address, "mavsdk")
    if parsed.kind != "udpout":
        raise AddressError(
            f"vehicle address {address!r}: not a UDP address the vehicle listens on (udp:HOST:PORT)")
    return parsed.host, parsed.port


class StreamRelay(RecordingRelay):
    """The recording relay for a vehicle reached over TCP or by listening on UDP (``udpin``).

    Same surface as :class:`~mission_export.gcs.tlog.TlogRelay`: MAVSDK sends UDP to ``127.0.0.1:self.port``
    (:attr:`client_url`); the relay forwards to the vehicle (its TCP connection, or the address the vehicle's
    datagrams come from) and hands every frame from the vehicle to the listeners before passing it on unchanged.
    """

    def __init__(self, address: VehicleAddress, on_message: list[Callable[[Any], None]] | None = None,
                 name: str = "", text: str = ""):
        self.address = address
        self.name = name or text
        where = text or f"{address.kind}:{address.host}:{address.port}"
        if address.kind == "tcp":
            try:
                self._vehicle_sock = socket.create_connection((address.host, address.port),
                                                              timeout=TCP_CONNECT_TIMEOUT_S)
            except OSError as exc:
                raise VehicleLinkError(f"vehicle {self.name}: cannot connect to {where}: "
                                       f"{exc.strerror or exc}") from None
            self._vehicle_sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._vehicle_addr: tuple[str, int] | None = None
        elif address.kind == "udpin":
            self._vehicle_sock = udp_socket()
            try:
                self._vehicle_sock.bind((address.host, address.port))
            except OSError as exc:
                self._vehicle_sock.close()
                raise VehicleLinkError(f"vehicle {self.name}: cannot listen on {where}: "
                                       f"{exc.strerror or exc}") from None
            self._vehicle_addr = None  # learnt from the first datagram
        else:
            raise ValueError(f"StreamRelay: tcp or udpin, got {address.kind!r}")
        self._vehicle_sock.setblocking(False)
        self._send_lock = threading.Lock()
        self.vehicle_closed = False
        self._start(on_message)

    def _to_vehicle(self, data: bytes) -> None:
        try:
            with self._send_lock:
                if self.address.kind == "tcp":
                    if not self.vehicle_closed:
                        self._vehicle_sock.setblocking(True)
                        try:
                            self._vehicle_sock.sendall(data)
                        finally:
                            self._vehicle_sock.setblocking(False)
                elif self._vehicle_addr is not None:
                    self._vehicle_sock.sendto(data, self._vehicle_addr)
        except OSError:
            pass

    def _vehicle_sockets(self) -> list[socket.socket]:
        return [] if self.vehicle_closed else [self._vehicle_sock]

    def _from_vehicle_socket(self, sock: socket.socket) -> bytes | None:
        try:
            if self.address.kind == "tcp":
                data = sock.recv(65535)
                if not data:  # the vehicle closed the connection: it counts as silent from now on
                    self.vehicle_closed = True
                return data
            data, self._vehicle_addr = sock.recvfrom(65535)
            return data
        except (BlockingIOError, InterruptedError):
            return None
        except OSError:
            if self.address.kind == "tcp":
                self.vehicle_closed = True
            return None


def make_relay(address: str, on_message: list[Callable[[Any], None]], name: str) -> Any:
    """The recording relay for ``address`` (:class:`AddressError` at once for a kind MAVSDK cannot use here)."""
    parsed = parse_address(address, "mavsdk")
    if parsed.kind == "udpout":
        return TlogRelay((parsed.host, parsed.port), on_message=on_message, name=name)
    return StreamRelay(parsed, on_message=on_message, name=name, text=address)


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


def set_mavsdk_timeout(sdk: Any, timeout_s: float) -> None:
    """MAVSDK's ``Mavsdk::set_timeout_s`` (the wait of every command and mission-transfer step), which the
    Python binding does not wrap: called on the bundled ``libcmavsdk`` directly."""
    setter = sdk._lib.mavsdk_set_timeout_s
    setter.argtypes = [ctypes.c_void_p, ctypes.c_double]
    setter.restype = None
    setter(sdk._handle, float(timeout_s))


class MavsdkVehicle:
    """One vehicle flown through MAVSDK (ground-station component), behind a recording relay."""

    #: whole-transfer attempts when MAVSDK reports a TIMEOUT (on a lossy link its 5 resends of a step can all be
    #: lost; each attempt has waited out at least 5 x the patience's first wait of silence)
    upload_attempts = 3

    def __init__(self, address: str, name: str = "", on_message: Iterable[Callable[[Any], None]] = (),
                 startup_retry_s: float = STARTUP_RETRY_S, patience: Patience = PATIENCE):
        self.address = address
        self.name = name or address
        self.startup_retry_s = startup_retry_s  #: wall seconds a transient reject of the count is retried
        self.patience = patience
        self._sniffer = _ProtocolSniffer()
        self._sdk = None
        self._relay = make_relay(address, [self._sniffer, *on_message], self.name)  # before MAVSDK loads

        from mavsdk import ComponentType
        from mavsdk.mavsdk import Configuration, Mavsdk

        self._sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        set_mavsdk_timeout(self._sdk, patience.first_s)
        self._sdk.add_any_connection(self._relay.client_url)
        self._system = None
        self._mission = None
        self._action = None
        self.identity: VehicleIdentity | None = None
        self._int_mode_sent = False

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> "MavsdkVehicle":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        self._mission = self._action = self._system = None
        if getattr(self, "_sdk", None) is not None:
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
        times.  A transient reject of the item count (the vehicle's ``MISSION_ACK`` seen by the relay is one of
        :data:`~mission_export.gcs.mission.TRANSIENT_COUNT_RESULTS` before any item was requested) is retried every
        :data:`~mission_export.gcs.mission.STARTUP_RETRY_INTERVAL_S` for :attr:`startup_retry_s` wall seconds.  Any
        other result is final.
        """
        from mavsdk.plugins.mission_raw import MissionRawError, MissionRawResult

        self._require()
        plan = [self._to_mavsdk(it) for it in items]
        self._px4_int_mode()
        timeouts = 0
        attempt = 0
        first_refusal: float | None = None
        refusals = 0
        while True:
            attempt += 1
            self._sniffer.reset()
            try:
                self._mission.upload_mission(plan)
                return True
            except MissionRawError as exc:
                failure = exc
                if exc.result == MissionRawResult.TIMEOUT:
                    timeouts += 1
                    if timeouts < self.upload_attempts:
                        continue
                    break
                if self._sniffer.last_requested is None and self._sniffer.last_ack in TRANSIENT_COUNT_RESULTS:
                    now = time.monotonic()
                    first_refusal = now if first_refusal is None else first_refusal
                    refusals += 1
                    if now - first_refusal < self.startup_retry_s:
                        time.sleep(STARTUP_RETRY_INTERVAL_S)
                        continue
                    raise MissionUploadError(
                        f"vehicle {self.name}: mission rejected at the item count: "
                        f"{result_name('MAV_MISSION_RESULT', self._sniffer.last_ack)} ({refusals} attempt(s) in "
                        f"{now - first_refusal:.1f} s; still refused after the {self.startup_retry_s:g} s start-up "
                        f"window; MAVSDK: {getattr(exc.result, 'name', exc.result)})") from None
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

    def _px4_int_mode(self) -> None:
        """Before the first upload to a PX4 vehicle: put it in MISSION_REQUEST_INT mode (module docstring)."""
        ident = self.identity
        if self._int_mode_sent or ident is None or ident.autopilot != mavlink.MAV_AUTOPILOT_PX4:
            return
        self._int_mode_sent = True
        for _ in range(2):  # against loss
            self._relay.send_to_vehicle("mission_request_int_send", ident.system_id, ident.component_id, 0,
                                        mavlink.MAV_MISSION_TYPE_MISSION)
        time.sleep(PX4_INT_MODE_WAIT_S)

    def download_mission(self) -> list[WireItem]:
        """Download through MAVSDK; a transfer it reports as ``TIMEOUT`` is started again as an upload is."""
        from mavsdk.plugins.mission_raw import MissionRawError, MissionRawResult

        self._require()
        timeouts = 0
        while True:
            try:
                got = self._mission.download_mission()
                break
            except MissionRawError as exc:
                if exc.result == MissionRawResult.TIMEOUT:
                    timeouts += 1
                    if timeouts < self.upload_attempts:
                        continue
                tries = f", {timeouts} attempts" if timeouts > 1 else ""
                raise MissionUploadError(f"vehicle {self.name}: mission download failed "
                                         f"(MAVSDK: {getattr(exc.result, 'name', exc.result)}{tries})") from None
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
