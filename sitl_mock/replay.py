"""Fly a recorded flight's mission on a mock vehicle (ArduPilot flavour) and read its reach times: the mock
checked against the real autopilot (``benchmarks/navigation.py --mock``, the tests).

The vehicle is driven in-process, step by step on its own simulated clock (no wall-clock wait), through the same
code the MAVLink loop runs: the stored mission, arming, a GUIDED take-off to the altitude the SITL flights
switched to AUTO at (switching while it still climbs, as they did), then AUTO.  Reach times are those of its "Reached command #N" STATUSTEXTs, on the clock of
the switch to AUTO.
"""
from __future__ import annotations

import re

from ebtas_mav.vehicle import CALIBRATION_VEHICLE, VehicleProfile

from .config import VehicleConfig
from .mission_service import StoredItem
from .vehicle import MockVehicle

REACHED = re.compile(r"Reached command #(\d+)")


def _stored(items, renumber: bool = False) -> tuple[StoredItem, ...]:
    """Mission items (x/y in degrees) as the mock stores them; ``renumber``: from seq 0 (PX4's numbering)."""
    return tuple(StoredItem(k if renumber else it.seq, it.frame, it.command, int(renumber and k == 0), 1, it.param1,
                            it.param2, it.param3, it.param4, int(round(it.x * 1e7)), int(round(it.y * 1e7)), it.z)
                 for k, it in enumerate(items))


def mock_reach_times(flight, profile: VehicleProfile | None = None, nav_model: str = "ardupilot",
                     max_s: float = 2000.0) -> dict[int, float]:
    """seq -> seconds since AUTO for ``flight`` flown on the mock: anything with ``items`` (the mission, item 0
    home, x/y in degrees), ``track`` (``t_s``, ``up_m`` columns: the recorded state at AUTO) and ``reached``
    (seq -> recorded time), e.g. :class:`mission_export.recorded_flights.Flight`.  ``profile``: default the
    calibration vehicle the recordings were flown with."""
    home = flight.items[0]
    v = MockVehicle(VehicleConfig(port=0, home=(home.x, home.y, home.z), profile=profile or CALIBRATION_VEHICLE,
                                  nav_model=nav_model))
    try:
        v.missions.lists[0] = _stored(flight.items)
        log: list[tuple[float, str]] = []
        original = v.statustext

        def record(severity, text):
            log.append((v.sim_time, text))
            original(severity, text)

        v.statustext = record
        up0 = float(flight.track["up_m"][0])  # the SITL switched to AUTO here, still climbing
        takeoff_alt = next(it.z for it in flight.items if it.command == 22)
        assert v.arm() and v.set_mode("GUIDED") and v.command_takeoff(takeoff_alt)
        while v.body.up < up0 and v.sim_time < max_s:
            v.step()
        assert v.set_mode("AUTO") and v.start_mission(None)
        t0 = v.sim_time
        last = max(flight.reached)
        while v.sim_time - t0 < max_s and not any(f"#{last}" in t for _, t in log) and v.mission_running:
            v.step()
        out = {}
        for t, text in log:
            m = REACHED.fullmatch(text)
            if m:
                out.setdefault(int(m.group(1)), t - t0 + float(flight.track["t_s"][0]))
        return out
    finally:
        v.link.close()


def mock_px4_reach_times(flight, max_s: float = 2000.0) -> dict[int, float]:
    """File row -> seconds since the mission start for a PX4 recording (``mission_export.recorded_flights
    .Px4Flight``) flown on the mock's PX4 flavour with the flight's parameters: the mission stored as PX4 numbers
    it (the home row dropped), the vehicle on the ground, arm, AUTO, MISSION_START; reach times are those of its
    MISSION_ITEM_REACHED, put back on the file's rows, on a clock set (as the model's comparison,
    ``recorded_flights.model_px4_flight``) so that the take-off ends when the recorded one did."""
    home = flight.items[0]
    profile = VehicleProfile.from_parameters(flight.params, autopilot="px4")
    v = MockVehicle(VehicleConfig(port=0, home=(home.x, home.y, home.z), profile=profile, autopilot="px4"))
    try:
        v.missions.lists[0] = _stored(flight.items[1:], renumber=True)
        reached: dict[int, float] = {}
        original = v.send

        def record(msg):
            if msg.get_type() == "MISSION_ITEM_REACHED":
                reached.setdefault(int(msg.seq) + 1, v.sim_time)       # vehicle seq k is the file's row k + 1
            original(msg)

        v.send = record
        assert v.arm() and v.set_mode("AUTO") and v.start_mission(None)
        t0 = v.sim_time
        last = max(flight.reached)
        while v.sim_time - t0 < max_s and last not in reached and v.mission_running:
            v.step()
        takeoff = min(reached)
        shift = flight.reached.get(takeoff, reached[takeoff] - t0) - (reached[takeoff] - t0)
        return {row: t - t0 + shift for row, t in reached.items()}
    finally:
        v.link.close()
