"""What the mock's microservices need of the vehicle they serve (DESIGN.md: one service per microservice).

The command service and the telemetry streamer talk to the vehicle through these protocols, so that neither
imports :mod:`sitl_mock.vehicle` (which composes them): the imports run one way, vehicle -> services.
:class:`~sitl_mock.vehicle.MockVehicle` satisfies both structurally.
"""
from __future__ import annotations

from typing import Any, Protocol


class CommandTarget(Protocol):
    """The vehicle as ``COMMAND_LONG`` / ``COMMAND_INT`` handlers see it."""

    modes: Any                 #: the flavour's mode encoding (ModeEncoding)
    telemetry: Any             #: its streamer (message intervals, one-off requests)
    limits: Any                #: kinematic limits (speed caps)
    cruise_speed: float

    def send(self, msg: Any) -> None: ...
    def statustext(self, severity: int, text: str) -> None: ...
    def arm(self) -> bool: ...
    def arm_refusal(self) -> str | None: ...
    def mode_refusal(self, mode: str) -> str | None: ...
    def disarm(self, force: bool = False) -> bool: ...
    def set_mode(self, mode: str) -> bool: ...
    def start_mission(self, first: int | None) -> bool: ...
    def set_current(self, seq: int) -> bool: ...
    def command_takeoff(self, altitude: float) -> bool: ...


class TelemetrySource(Protocol):
    """The vehicle as the telemetry streamer reads it."""

    body: Any                  #: position and velocity (east/north/up, speeds, heading)
    energy: Any                #: the energy meter and battery
    data: Any                  #: the data model, or None without a scenario
    modes: Any
    link: Any
    config: Any
    sim_time: float
    home: tuple[float, float, float]
    home_en: tuple[float, float]
    landed: bool
    alt_amsl: float
    battery_voltage_mv: float

    def send(self, msg: Any) -> None: ...
    def lat_lon(self) -> tuple[float, float]: ...
    def landed_state(self) -> int: ...
