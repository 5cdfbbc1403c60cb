"""Several mock vehicles, one thread each, on consecutive ports."""
from __future__ import annotations

from dataclasses import replace
from typing import Any

from ebtas_mav.scenario import Scenario

from .config import VehicleConfig
from .vehicle import MockVehicle

#: Where the command line starts mocks (``ebtas mock``, ``ebtas fly --mock``) in the ArduPilot flavour, they
#: refuse uploads as ArduCopter does after boot (MAV_MISSION_NO_SPACE at the item count) for this many simulated
#: seconds ...
CLI_REFUSE_UPLOADS_S = 5.0
#: ... and for at least this many wall seconds at a high speed-up, so that a client really meets the refusal.
CLI_REFUSE_UPLOADS_MIN_WALL_S = 1.0


def refuse_uploads_s(autopilot: str, speedup: float, requested: float | None = None) -> float:
    """``VehicleConfig.mission_refuse_until_s`` for a mock started by the command line: ``requested`` if given
    (0 turns the refusal off), else :data:`CLI_REFUSE_UPLOADS_S` simulated seconds but at least
    :data:`CLI_REFUSE_UPLOADS_MIN_WALL_S` wall seconds, in the ArduPilot flavour; 0 for PX4 (it does not refuse).
    ``VehicleConfig`` itself defaults to 0 (tests and library users opt in)."""
    if requested is not None:
        if not requested >= 0:
            raise ValueError(f"--refuse-uploads-s: must be >= 0 simulated seconds, got {requested!r}")
        return float(requested)
    if autopilot != "ardupilot":
        return 0.0
    return max(CLI_REFUSE_UPLOADS_S, CLI_REFUSE_UPLOADS_MIN_WALL_S * speedup)


class MockFleet:
    """``n`` vehicles; vehicle ``i`` (1-based) has system id ``i`` and port ``base_port + i - 1``.

    Every keyword of :class:`~sitl_mock.config.VehicleConfig` may be given (``speedup``, ``loss``, ``transport``,
    ``autopilot``, ``signing_key``, ...); ``seed`` is offset by the vehicle index so that their faults differ.
    ``base_port=0`` gives each vehicle a free port of its own (read :attr:`addresses`).

    Connecting: vehicles answer whoever sent to them last (ArduPilot SITL style).  pymavlink:
    ``mavutil.mavlink_connection("udpout:127.0.0.1:14550", source_system=255)`` and send something (a
    HEARTBEAT) first; MAVSDK 4.x: ``await sdk.add_any_connection("udpout://127.0.0.1:14550")`` (MAVSDK sends its
    own heartbeats, so the vehicle learns its address); TCP (``transport="tcp"``): ``tcp:127.0.0.1:PORT`` /
    ``tcpout://127.0.0.1:PORT``.

    Use as a context manager (starts on enter, stops on exit) or call :meth:`start` / :meth:`stop`.
    """

    def __init__(self, n: int, base_port: int = 14550, scenario: Scenario | None = None, **config: Any):
        if n < 1:
            raise ValueError(f"fleet size n: at least 1, got {n!r}")
        if base_port and base_port + n - 1 > 65535:
            raise ValueError(f"base_port {base_port} + {n} vehicles exceeds port 65535")
        seed = config.pop("seed", 0)
        template = VehicleConfig(scenario=scenario, **config)
        self.vehicles: list[MockVehicle] = []
        try:
            for i in range(1, n + 1):
                cfg = replace(template, system_id=i, port=base_port + i - 1 if base_port else 0, seed=seed + i - 1)
                self.vehicles.append(MockVehicle(cfg))
        except BaseException:
            for v in self.vehicles:
                v.link.close()
            raise

    @property
    def achieved_speedups(self) -> list[float]:
        """Each vehicle's simulated seconds per wall second so far (below the asked speed-up when the machine could
        not keep up: the vehicles then run slower, :mod:`sitl_mock.clock`)."""
        return [v.achieved_speedup for v in self.vehicles]

    @property
    def addresses(self) -> list[str]:
        """``transport:host:port`` of each vehicle, in system-id order."""
        return [v.address for v in self.vehicles]

    def start(self) -> "MockFleet":
        for v in self.vehicles:
            v.start()
        return self

    def stop(self) -> None:
        for v in self.vehicles:
            v.stop()

    def __enter__(self) -> "MockFleet":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def __len__(self) -> int:
        return len(self.vehicles)


#: Wall seconds to wait for the fleet's process to start its vehicles (a fresh interpreter imports the model).
PROCESS_START_TIMEOUT_S = 60.0
#: Wall seconds to wait for it to stop them.
PROCESS_STOP_TIMEOUT_S = 15.0


class FleetProcessError(RuntimeError):
    """The fleet's process could not start its vehicles, or died."""


def _serve_fleet(conn: Any, n: int, scenario: Scenario | None, config: dict) -> None:
    """The fleet process: start the vehicles, report their addresses, stop them when told (or when the owner's
    end of the pipe closes), report each vehicle's achieved speed-up and errors."""
    try:
        fleet = MockFleet(n, base_port=0, scenario=scenario, **config)
    except Exception as exc:  # noqa: BLE001 - reported to the owner as one line
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    fleet.start()
    conn.send(("ready", fleet.addresses))
    try:
        conn.recv()
    except (EOFError, OSError, KeyboardInterrupt):
        pass
    speedups = fleet.achieved_speedups
    errors = [repr(v.error) if v.error is not None else None for v in fleet.vehicles]
    fleet.stop()
    try:
        conn.send(("stopped", speedups, errors))
    except (OSError, BrokenPipeError):
        pass


class MockFleetProcess:
    """A :class:`MockFleet` in a process of its own, beside the ground station as a simulator runs: the vehicles
    do not share the client's interpreter, so neither starves the other of its lock (with everything in one
    process, eight vehicles and their clients answered a mission item in 150-200 ms on 2 cores).

    Same arguments as :class:`MockFleet` (``base_port`` is always 0: free ports, read :attr:`addresses`); the
    scenario and the configuration are sent to a fresh interpreter (``spawn``).  :attr:`achieved_speedups` is
    known after :meth:`stop`.  Use as a context manager or call :meth:`start` / :meth:`stop`.
    """

    def __init__(self, n: int, scenario: Scenario | None = None, **config: Any):
        if n < 1:
            raise ValueError(f"fleet size n: at least 1, got {n!r}")
        VehicleConfig(scenario=None, **{k: v for k, v in config.items() if k != "seed"})  # bad values fail here
        self.n = n
        self._args = (n, scenario, dict(config))
        self._process = None
        self._conn = None
        self.addresses: list[str] = []
        self.achieved_speedups: list[float] = []
        self.errors: list[str | None] = []

    def start(self) -> "MockFleetProcess":
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._process = ctx.Process(target=_serve_fleet, args=(child, *self._args), name="mock-fleet", daemon=True)
        self._process.start()
        child.close()
        if not self._conn.poll(PROCESS_START_TIMEOUT_S):
            self._kill()
            raise FleetProcessError(f"mock fleet: the vehicles' process did not start in {PROCESS_START_TIMEOUT_S:g} s")
        try:
            reply = self._conn.recv()
        except EOFError:
            self._kill()
            raise FleetProcessError(f"mock fleet: the vehicles' process ended at start "
                                    f"(exit code {self._process.exitcode})") from None
        if reply[0] != "ready":
            self._kill()
            raise FleetProcessError(f"mock fleet: {reply[1]}")
        self.addresses = list(reply[1])
        return self

    def stop(self) -> None:
        if self._process is None:
            return
        try:
            self._conn.send("stop")
            if self._conn.poll(PROCESS_STOP_TIMEOUT_S):
                _, self.achieved_speedups, self.errors = self._conn.recv()
        except (EOFError, OSError, BrokenPipeError):
            pass
        self._process.join(PROCESS_STOP_TIMEOUT_S)
        self._kill()

    def _kill(self) -> None:
        if self._process is not None and self._process.is_alive():
            self._process.kill()
            self._process.join(5)
        if self._conn is not None:
            self._conn.close()
        self._process = self._conn = None

    def __enter__(self) -> "MockFleetProcess":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def __len__(self) -> int:
        return self.n
