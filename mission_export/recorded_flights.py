"""Flights recorded on a real autopilot (``../shared/ardupilot-sitl/``, ``../shared/px4-sitl/``: missions, tracks
on the autopilot's clock, reach times) and how a model's reach times compare with them: what the navigation models
are fitted and checked against (``benchmarks/navigation.py``, ``benchmarks/px4_navigation.py``, the tests), read
with our own mission reader.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ebtas_mav.vehicle import CALIBRATION_VEHICLE, VehicleProfile
from ebtas_mav.vehicle.commands import NAV_TAKEOFF
from ebtas_mav.vehicle.navigation import DEFAULT_FIT, Fit, fly_mission
from ebtas_mav.vehicle.px4 import DEFAULT_PX4_FIT, Px4Fit, Px4Parameters
from ebtas_mav.vehicle.px4 import fly_mission as fly_px4_mission

from .flown import nav_items
from .qgc_wpl import read_waypoints


@dataclass
class Flight:
    name: str
    items: list
    reached: dict[int, float]
    track: np.ndarray   # structured: t_s, east_m, north_m, up_m, speed_mps


def load_flights(shared: Path) -> list[Flight]:
    meta = json.loads((shared / "flights.json").read_text())
    out = []
    for f in meta:
        name = f["mission"]
        items = read_waypoints(shared / "missions" / f"{name}.waypoints")
        track = np.genfromtxt(shared / "tracks" / f"{name}.csv", delimiter=",", names=True)
        out.append(Flight(name, items, {int(k): float(v) for k, v in f["reached_s"].items()}, track))
    return out


def model_flight(flight: Flight, fit: Fit = DEFAULT_FIT, profile: VehicleProfile = CALIBRATION_VEHICLE,
                 dt: float = 0.05):
    """Fly the flight's mission with the model from the recorded state at AUTO (altitude and climb rate)."""
    nav, _ = nav_items(flight.items)
    tr = flight.track
    up0 = float(tr["up_m"][0])
    climb0 = float((tr["up_m"][5] - tr["up_m"][0]) / (tr["t_s"][5] - tr["t_s"][0]))
    t0 = float(tr["t_s"][0])
    track = fly_mission(nav, profile, start=(0.0, 0.0, up0), vertical_speed=climb0, fit=fit, dt=dt)
    track.reached = {k: v + t0 for k, v in track.reached.items()}
    track.t = track.t + t0
    return track


def model_time(flight: Flight, reached_model: dict[int, float], seq: int) -> float | None:
    """The model's reach time of ``seq``; a DO item (which the SITL sometimes names for the nav item before it)
    takes the time of that nav item."""
    if seq in reached_model:
        return reached_model[seq]
    earlier = [it.seq for it in flight.items if it.seq < seq and it.seq in reached_model]
    return reached_model[max(earlier)] if earlier else None


def compare(flight: Flight, reached_model: dict[int, float], t_model=None, v_model=None) -> dict:
    errs = {}
    for seq, t in flight.reached.items():
        mt = model_time(flight, reached_model, seq)
        if mt is not None:
            errs[seq] = (mt - t) / t
        else:
            errs[seq] = float("nan")
    last = max(flight.reached)
    row = {"flight": flight.name, "sitl_s": flight.reached[last], "model_s": reached_model.get(last, float("nan")),
           "worst_pct": 100 * max(errs.values(), key=lambda e: abs(e) if np.isfinite(e) else 1e9),
           "last_pct": 100 * errs[last], "n": len(errs)}
    if t_model is not None:
        tt = flight.track["t_s"]
        sel = tt <= min(t_model[-1], tt[-1])
        v = np.interp(tt[sel], t_model, v_model)
        row["speed_rms"] = float(np.sqrt(np.mean((v - flight.track["speed_mps"][sel]) ** 2)))
    return row


# ------------------------------------------------------------------------------------------------ PX4
@dataclass
class Px4Flight(Flight):
    """A flight recorded on PX4 1.15.4 SITL (``../shared/px4-sitl/``): ``name`` is ``MISSION--PROFILE`` (the
    track's file name), ``reached`` is keyed by row of the ``.waypoints`` file (row 1: the end of the take-off)."""

    mission: str = ""
    profile: str = ""
    params: dict = None
    takeoff_done_s: float = 0.0


def load_px4_flights(shared: Path) -> list[Px4Flight]:
    """Every flight of a PX4 recording folder (``flights.json``, ``missions/NAME.waypoints``,
    ``tracks/NAME--PROFILE.csv``), in the order of ``flights.json``."""
    meta = json.loads((shared / "flights.json").read_text())
    out = []
    for f in meta:
        name = f"{f['mission']}--{f['profile']}"
        items = read_waypoints(shared / "missions" / f"{f['mission']}.waypoints")
        track = np.genfromtxt(shared / "tracks" / f"{name}.csv", delimiter=",", names=True)
        out.append(Px4Flight(name, items, {int(k): float(v) for k, v in f["reached_s"].items()}, track,
                             f["mission"], f["profile"], dict(f["params"]), float(f["takeoff_done_s"])))
    return out


def model_px4_flight(flight: Px4Flight, fit: Px4Fit = DEFAULT_PX4_FIT, dt: float = 0.05,
                     from_takeoff: bool = True):
    """Fly the flight's mission with the PX4 model, from the ground, with the flight's recorded parameters.

    The home row of the file is not flown (PX4 drops it); the reach times stay keyed by file row.  With
    ``from_takeoff`` the model's clock is set so that its take-off ends when the recorded one did: the recorded
    take-off lasts 44.7-50.0 s (random climb-rate sags), more than any fixed take-off meets within 3 %, and the
    model is then compared from the same state (at rest over home at the take-off altitude) as the recording."""
    nav, _ = nav_items(flight.items)
    track = fly_px4_mission(nav, Px4Parameters.from_params(flight.params), fit=fit, dt=dt)
    takeoff = next(it.seq for it in nav if it.command == NAV_TAKEOFF)
    if from_takeoff and takeoff in track.reached and takeoff in flight.reached:
        shift = flight.reached[takeoff] - track.reached[takeoff]
        track.reached = {k: v + shift for k, v in track.reached.items()}
        track.t = track.t + shift
    return track
