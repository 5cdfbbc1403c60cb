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
