"""The vehicle's MAVLink 2 link: UDP (ArduPilot-SITL style) or a TCP server, with signing and fault injection.

UDP: the vehicle binds ``host:port``, answers whoever sent to it last (the GCS connects with ``udpout:``) and, if
configured, also pushes everything to a fixed GCS address.  TCP: the vehicle listens and serves every connected
client (each with its own parser).  Outgoing frames are packed by one :class:`MAVLink` object (system id of the
vehicle, component 1) and pass the outgoing :class:`~sitl_mock.faults.FaultInjector`; incoming messages pass the
incoming one after parsing.  With a signing key, outgoing frames are signed and incoming unsigned or badly signed
frames are rejected by pymavlink and counted in :attr:`Link.signing_rejected`.
"""
from __future__ import annotations

import select
import socket
import time
from typing import Iterable

from ._mavlink import mavlink
from .faults import FaultConfig, FaultInjector

#: Seconds between 1970 and the MAVLink signing epoch (2015-01-01), for the initial signing timestamp.
SIGNING_EPOCH_OFFSET_S = 1420070400


def _setup_signing(mav, key: bytes | None, link_id: int) -> None:
    """MAVLink 2 signing as ``mavutil.setup_signing`` does it; unsigned frames are never accepted."""
    if key is None:
        return
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.allow_unsigned_callback = lambda _mav, _msg_id: False
    mav.signing.timestamp = int((max(time.time(), SIGNING_EPOCH_OFFSET_S) - SIGNING_EPOCH_OFFSET_S) * 100_000)


class _Capture:
    """File-like sink for ``MAVLink.send``: keeps the packed frame for the link to route."""

    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, buf: bytes) -> None:
        self.frames.append(bytes(buf))


class Link:
    """One vehicle's link.  Not thread-safe: the vehicle's own thread does every call."""

    def __init__(self, system_id: int, host: str, port: int, transport: str = "udp",
                 gcs: tuple[str, int] | None = None, signing_key: bytes | None = None,
                 faults: FaultConfig | None = None, component_id: int = 1):
        if transport not in ("udp", "tcp"):
            raise ValueError(f"transport: 'udp' or 'tcp', got {transport!r}")
        if signing_key is not None and len(signing_key) != 32:
            raise ValueError(f"signing_key: MAVLink 2 keys are 32 bytes, got {len(signing_key)}")
        self.system_id = system_id
        self.transport = transport
        self.gcs = gcs
        self.signing_key = signing_key
        self._capture = _Capture()
        self.mav = mavlink.MAVLink(self._capture, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        _setup_signing(self.mav, signing_key, link_id=system_id % 256)
        faults = faults or FaultConfig()
        self.tx_faults = FaultInjector(faults, stream=2 * system_id)
        self.rx_faults = FaultInjector(faults, stream=2 * system_id + 1)
        self._parsers: dict[object, object] = {}
        self._peer: tuple[str, int] | None = None
        self._clients: dict[socket.socket, object] = {}
        self.rx_count = 0
        self.tx_count = 0
        if transport == "udp":
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        else:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind((host, port))
        self._push: socket.socket | None = None
        if transport == "tcp":
            self.sock.listen(8)
            if gcs is not None:  # the fixed GCS address is pushed to over UDP in TCP mode too
                self._push = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self._push.bind((host, 0))
        self.sock.setblocking(False)
        self.host, self.port = self.sock.getsockname()[:2]

    # ------------------------------------------------------------------ addresses and counters
    @property
    def address(self) -> str:
        """What a GCS connects to, pymavlink style (``udp:127.0.0.1:14550`` means ``udpout`` from the GCS)."""
        return f"{self.transport}:{self.host}:{self.port}"

    @property
    def peer(self) -> tuple[str, int] | None:
        """UDP: the address that talked to the vehicle last."""
        return self._peer

    @property
    def signing_rejected(self) -> int:
        """Incoming frames rejected because they were unsigned or wrongly signed."""
        return sum(p.signing.reject_count for p in self._parsers.values())

    @property
    def signing_accepted(self) -> int:
        return sum(p.signing.goodsig_count for p in self._parsers.values())

    def _parser(self, key: object):
        parser = self._parsers.get(key)
        if parser is None:
            parser = mavlink.MAVLink(None, srcSystem=self.system_id, srcComponent=1)
            parser.robust_parsing = True
            _setup_signing(parser, self.signing_key, link_id=self.system_id % 256)
            self._parsers[key] = parser
        return parser

    # ------------------------------------------------------------------ sending
    def send(self, msg, wall_now: float, sim_time_s: float) -> None:
        """Pack (sign) ``msg`` and route it through the outgoing faults."""
        self.mav.send(msg)
        frames, self._capture.frames = self._capture.frames, []
        for frame in frames:
            for out in self.tx_faults.submit(frame, wall_now, sim_time_s):
                self._write(out)

    def flush_delayed(self, wall_now: float) -> None:
        for frame in self.tx_faults.due(wall_now):
            self._write(frame)

    def _write(self, frame: bytes) -> None:
        self.tx_count += 1
        if self.transport == "udp":
            targets = {t for t in (self._peer, self.gcs) if t is not None}
            for target in targets:
                try:
                    self.sock.sendto(frame, target)
                except OSError:  # a vanished peer (ICMP unreachable) must not stop the vehicle
                    pass
        else:
            for client in list(self._clients):
                try:
                    client.sendall(frame)
                except OSError:
                    self._drop_client(client)
            if self._push is not None:
                try:
                    self._push.sendto(frame, self.gcs)
                except OSError:
                    pass

    def _drop_client(self, client: socket.socket) -> None:
        self._clients.pop(client, None)
        self._parsers.pop(client, None)
        try:
            client.close()
        except OSError:
            pass

    # ------------------------------------------------------------------ receiving
    def fileno_list(self) -> list[socket.socket]:
        return [self.sock, *self._clients]

    def receive(self, timeout_s: float, wall_now: float, sim_time_s: float) -> list:
        """Wait up to ``timeout_s`` for input; return the messages that survive signing and the incoming faults."""
        messages: list = []
        try:
            readable, _, _ = select.select(self.fileno_list(), [], [], max(timeout_s, 0.0))
        except (OSError, ValueError):
            return messages
        for sock in readable:
            if self.transport == "udp":
                messages.extend(self._read_udp())
            elif sock is self.sock:
                self._accept()
            else:
                messages.extend(self._read_tcp(sock))
        out = []
        for msg in messages:
            out.extend(self.rx_faults.submit(msg, wall_now, sim_time_s))
        out.extend(self.rx_faults.due(wall_now))
        self.rx_count += len(out)
        return out

    def delayed_input(self, wall_now: float) -> list:
        return self.rx_faults.due(wall_now)

    def _read_udp(self) -> Iterable:
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            msgs = self._parse(self._parser("udp"), data)
            if msgs:  # a sender whose frames were all rejected (bad signature) does not become the peer
                self._peer = addr
            yield from msgs

    def _accept(self) -> None:
        try:
            client, _ = self.sock.accept()
        except OSError:
            return
        client.settimeout(1.0)  # a slow reader may stall sends briefly; a partial frame would corrupt the stream
        client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._clients[client] = True

    def _read_tcp(self, client: socket.socket) -> Iterable:
        try:
            data = client.recv(65535)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError:
            data = b""
        if not data:
            self._drop_client(client)
            return []
        return list(self._parse(self._parser(client), data))

    @staticmethod
    def _parse(parser, data: bytes) -> Iterable:
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a garbled frame from a peer is not our failure
            return []
        return [m for m in msgs if m.get_type() != "BAD_DATA"]

    def close(self) -> None:
        for client in list(self._clients):
            self._drop_client(client)
        if self._push is not None:
            self._push.close()
        try:
            self.sock.close()
        except OSError:
            pass
