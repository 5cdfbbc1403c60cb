"""Flights recorded on a real autopilot (``../shared/ardupilot-sitl/``: missions, tracks on the autopilot's clock,
reach times) and how a model's reach times compare with them: what the navigation model is fitted and checked
against (``benchmarks/navigation.py``, the tests), read with our own mission reader.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ebtas_mav.vehicle import CALIBRATION_VEHICLE, VehicleProfile
from ebtas_mav.vehicle.navigation import DEFAULT_FIT, Fit, fly_mission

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
