"""``ebtas mock``: run N mock MAVLink vehicles until Ctrl-C."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ..errors import EbtasError
from .common import add_real_autopilot_options


class MockError(EbtasError):
    """A mock-fleet option that cannot be used (bad key file, port in use)."""

    exit_code = 2


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "mock", help="run mock MAVLink vehicles (ArduPilot-SITL-like) until Ctrl-C",
        description="Run N mock vehicles. Vehicle i has system id i and listens on HOST:(base_port + i - 1), UDP "
                    "by default (connect with udpout:HOST:PORT; it answers whoever sent to it last) or TCP "
                    "with --tcp. With --scenario, vehicle i is parked at the start of UAV i and simulates the "
                    "patrol data (link rate, GBS, bits waiting); without it, flight and energy still work.")
    p.add_argument("--vehicles", type=int, required=True, metavar="N", help="number of vehicles")
    p.add_argument("--base-port", type=int, default=14550, help="port of vehicle 1 (default 14550)")
    p.add_argument("--scenario", type=Path, help="scenario file (TOML/JSON): home, GBSs and data volumes")
    p.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per wall second (default 1)")
    p.add_argument("--loss", type=float, default=0.0, help="packet loss probability, both ways (default 0)")
    p.add_argument("--latency", type=float, default=0.0, metavar="S", help="added link latency [s]")
    p.add_argument("--duplicate", type=float, default=0.0, metavar="P", help="duplicate-packet probability")
    p.add_argument("--seed", type=int, default=0, help="seed of the link faults")
    p.add_argument("--signing-key", type=Path, metavar="FILE",
                   help="MAVLink 2 signing key: a file of 32 raw bytes or 64 hex characters")
    p.add_argument("--tcp", action="store_true", help="TCP servers instead of UDP")
    p.add_argument("--gcs", metavar="HOST:PORT", help="also push every vehicle's stream to this UDP address")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--autopilot", choices=["ardupilot", "px4"], default="ardupilot",
                   help="heartbeat type and mode encoding (default ardupilot)")
    p.add_argument("--telemetry-hz", type=float, default=10.0, help="position/attitude stream rate (default 10)")
    add_real_autopilot_options(p)
    p.set_defaults(func=cmd_mock)


def read_signing_key(path: Path) -> bytes:
    """32 raw bytes, or 64 hexadecimal characters (whitespace ignored)."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise MockError(f"--signing-key {path}: cannot read ({exc.strerror})") from None
    if len(data) == 32:
        return data
    text = data.decode("ascii", errors="replace").strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != 32:
        raise MockError(f"--signing-key {path}: expected 32 raw bytes or 64 hex characters, got {len(data)} bytes")
    return key


def _parse_gcs(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise MockError(f"--gcs: expected HOST:PORT, got {text!r}")
    return host, int(port)


def cmd_mock(args: argparse.Namespace) -> int:
    from sitl_mock import MockFleet
    from sitl_mock.fleet import refuse_uploads_s

    if args.vehicles < 1:
        raise MockError(f"--vehicles: at least 1, got {args.vehicles}")
    if not 0 < args.base_port <= 65535 - args.vehicles + 1:
        raise MockError(f"--base-port: {args.base_port} is not a port from 1 to {65536 - args.vehicles} "
                        f"(room for {args.vehicles} consecutive ports)")
    if not args.speedup > 0:
        raise MockError(f"--speedup: must be > 0, got {args.speedup}")
    for name in ("loss", "duplicate"):
        if not 0 <= getattr(args, name) < 1:
            raise MockError(f"--{name}: a probability in [0, 1), got {getattr(args, name)}")
    scenario = None
    if args.scenario is not None:
        from ..scenario import load_scenario

        scenario = load_scenario(args.scenario)
        if args.vehicles > scenario.n_uavs:
            print(f"ebtas mock: note: {args.vehicles} vehicles, scenario has {scenario.n_uavs} UAVs; "
                  "the UAVs are reused in turn", file=sys.stderr)
    key = read_signing_key(args.signing_key) if args.signing_key else None
    try:
        refuse_s = refuse_uploads_s(args.autopilot, args.speedup, args.refuse_uploads_s)
    except ValueError as exc:
        raise MockError(str(exc)) from None
    try:
        fleet = MockFleet(args.vehicles, base_port=args.base_port, scenario=scenario, speedup=args.speedup,
                          loss=args.loss, latency_s=args.latency, duplicate=args.duplicate, seed=args.seed,
                          signing_key=key, transport="tcp" if args.tcp else "udp",
                          gcs=_parse_gcs(args.gcs) if args.gcs else None, host=args.host,
                          autopilot=args.autopilot, telemetry_hz=args.telemetry_hz,
                          mission_refuse_until_s=refuse_s, nav_model=args.nav_model)
    except OSError as exc:
        raise MockError(f"cannot open the vehicle sockets on {args.host} from port {args.base_port}: "
                        f"{exc.strerror}") from None
    except ValueError as exc:
        raise MockError(str(exc)) from None
    with fleet:
        for v in fleet.vehicles:
            where = f" uav {v.uav.id} at ({v.home_en[0]:.0f}, {v.home_en[1]:.0f}) m" if v.uav else ""
            lat, lon, alt = v.home
            print(f"vehicle {v.config.system_id}: {v.address} sysid {v.config.system_id} {args.autopilot} "
                  f"home {lat:.7f},{lon:.7f},{alt:.1f}{where}", flush=True)
        if refuse_s > 0:
            print(f"ebtas mock: uploads refused (MAV_MISSION_NO_SPACE) for the first {refuse_s:g} simulated s "
                  "after boot, as ArduCopter does (--refuse-uploads-s 0: off)", file=sys.stderr, flush=True)
        print(f"ebtas mock: {len(fleet)} vehicle(s) running at speed-up {args.speedup:g}; Ctrl-C stops",
              file=sys.stderr, flush=True)
        try:
            while all(v.running for v in fleet.vehicles):
                time.sleep(0.2)
        except KeyboardInterrupt:
            print("ebtas mock: stopping", file=sys.stderr)
            return 0
        failed = [v for v in fleet.vehicles if not v.running]
        raise MockError(f"vehicle {failed[0].config.system_id} stopped: {failed[0].error!r}")
