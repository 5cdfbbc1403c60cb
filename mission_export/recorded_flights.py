"""Flights recorded on a real autopilot (``../shared/ardupilot-sitl/``, ``../shared/px4-sitl/``: missions, tracks
on the autopilot's clock, reach times) and how a model's reach times and track compare with them: what the
navigation models are fitted and checked against (``benchmarks/navigation.py``, ``benchmarks/px4_navigation.py``,
the tests), read with our own mission reader.

Frames: our mission reader gives WGS84 east/north about home.  The calibration tracks are in a spherical frame
(``east = R cos(lat0) dlon``, ``north = R dlat``, R = 6378137 m; 0.15 % of the distance off WGS84), so a model
track is put into that frame before it is compared with them (:func:`track_deviation`); the tracks of a flown
plan (``plan-random-k16/``) are in the plan's WGS84 frame already.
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


#: Earth radius [m] of the calibration tracks' spherical frame.
SPHERE_R_M = 6378137.0


@dataclass
class Flight:
    name: str
    items: list
    reached: dict[int, float]
    track: np.ndarray   # structured: t_s, east_m, north_m, up_m, speed_mps
    frame: str = "spherical"   #: the track's east/north: "spherical" (calibration flights) or "wgs84"


@dataclass
class PlanFlight:
    """One UAV of a plan flown on the autopilot: the flight, and per route leg its planned (flyable) and flown
    duration, the seq of the waypoint that ends it and the plan's path (east/north points)."""

    flight: Flight
    plan_leg_s: list[float]
    flown_leg_s: list[float]
    leg_end_seq: list[int]
    plan_paths: list[np.ndarray]


def load_flights(shared: Path) -> list[Flight]:
    meta = json.loads((shared / "flights.json").read_text())
    out = []
    for f in meta:
        name = f["mission"]
        items = read_waypoints(shared / "missions" / f"{name}.waypoints")
        track = np.genfromtxt(shared / "tracks" / f"{name}.csv", delimiter=",", names=True)
        out.append(Flight(name, items, {int(k): float(v) for k, v in f["reached_s"].items()}, track))
    return out


def load_plan_flights(plan_dir: Path) -> list[PlanFlight]:
    """The UAVs of a plan flown on the autopilot (``plan-random-k16/``: ``flights.json``, ``uav-<id>.waypoints``
    and ``.csv``)."""
    plan = json.loads((plan_dir / "plan.json").read_text())
    paths = {f"uav-{u['id']}": [np.asarray(seg["waypoints_enu_m"], float)[:, :2] for seg in u["segments"]]
             for u in plan["uavs"]}
    out = []
    for f in json.loads((plan_dir / "flights.json").read_text()):
        name = f["mission"]
        items = read_waypoints(plan_dir / f"{name}.waypoints")
        track = np.genfromtxt(plan_dir / f"{name}.csv", delimiter=",", names=True)
        flight = Flight(f"{plan_dir.name}/{name}", items, {int(k): float(v) for k, v in f["reached_s"].items()},
                        track, frame="wgs84")
        out.append(PlanFlight(flight, [float(x) for x in f["plan_leg_s"]], [float(x) for x in f["flown_leg_s"]],
                              [int(x) for x in f["leg_end_seq"]], paths[name]))
    return out


def leg_shapes(plan_flight: PlanFlight, track) -> list[dict]:
    """Per route leg, for the recorded track and the model's ``track``: the largest distance from the plan's path
    of that leg (``rec_off_m``, ``model_off_m``) and the length flown (``rec_len_m``, ``model_len_m``), each
    between the reach times of the leg's end waypoints (the first from the start)."""
    from scipy.spatial import cKDTree

    f = plan_flight.flight
    rec = f.track
    rec_t = [0.0] + [f.reached[s] for s in plan_flight.leg_end_seq]
    mod_t = [0.0] + [model_time(f, track.reached, s) for s in plan_flight.leg_end_seq]
    me, mn = to_track_frame(f, track.east, track.north)
    out = []
    for k, path in enumerate(plan_flight.plan_paths):
        seg = np.diff(path, axis=0)
        m = np.maximum(1, np.ceil(np.hypot(*seg.T) / 0.25).astype(int))
        dense = np.vstack([path[:1]] + [p + np.outer(np.arange(1, c + 1) / c, d) for p, d, c in zip(path[:-1], seg, m)])
        tree = cKDTree(dense)
        row = {}
        for key, t, e, n, (t0, t1) in (("rec", rec["t_s"], rec["east_m"], rec["north_m"], rec_t[k:k + 2]),
                                       ("model", track.t, me, mn, mod_t[k:k + 2])):
            sel = (t >= t0 - 1e-6) & (t <= t1 + 1e-6)
            xy = np.column_stack([e[sel], n[sel]])
            row[f"{key}_off_m"] = float(tree.query(xy)[0].max()) if len(xy) else float("nan")
            row[f"{key}_len_m"] = float(np.hypot(*np.diff(xy, axis=0).T).sum()) if len(xy) > 1 else 0.0
        out.append(row)
    return out


def model_legs(plan_flight: PlanFlight, reached_model: dict[int, float]) -> list[float]:
    """The model's duration of each route leg, counted as the flown ones are: between the reach times of the
    legs' end waypoints, the first from the start (AUTO)."""
    ends = [model_time(plan_flight.flight, reached_model, seq) for seq in plan_flight.leg_end_seq]
    return [t1 - t0 for t0, t1 in zip([0.0] + ends[:-1], ends)]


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


def to_track_frame(flight: Flight, east: np.ndarray, north: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A model track's WGS84 east/north about home in the frame of ``flight``'s recorded track."""
    if flight.frame == "wgs84":
        return east, north
    from ebtas_mav.geodesy import enu_to_geodetic
    from ebtas_mav.scenario import Origin

    home = flight.items[0]
    lat, lon, _ = enu_to_geodetic(east, north, np.zeros_like(east), Origin(float(home.x), float(home.y), 0.0))
    lat0 = np.radians(float(home.x))
    return (SPHERE_R_M * np.cos(lat0) * np.radians(lon - float(home.y)),
            SPHERE_R_M * np.radians(lat - float(home.x)))


def track_deviation(flight: Flight, track, spacing_m: float = 0.25) -> dict:
    """How far the recorded track and the model's ``track`` (a FlownTrack on the flight's clock) lie apart, up
    to each one's last reached waypoint: ``rec_max_m`` the largest distance of a recorded position from the
    model's path (and where: ``rec_at``, east/north and time), ``model_max_m`` the largest distance of a model
    position from the recorded path, ``rec_p95_m`` the 95th percentile of the first.  Paths are densified to
    ``spacing_m`` (the distances are that exact)."""
    from scipy.spatial import cKDTree

    last = max(flight.reached)
    rec = flight.track
    sel = rec["t_s"] <= flight.reached[last] + 1e-6
    re, rn = rec["east_m"][sel], rec["north_m"][sel]
    t_end = track.reached.get(last, track.t[-1])
    msel = track.t <= t_end + 1e-6
    me, mn = to_track_frame(flight, track.east[msel], track.north[msel])

    def dense(e, n):
        pts = np.column_stack([e, n])
        seg = np.diff(pts, axis=0)
        k = np.maximum(1, np.ceil(np.hypot(*seg.T) / spacing_m).astype(int))
        parts = [pts[:1]] + [p + np.outer(np.arange(1, m + 1) / m, d) for p, d, m in zip(pts[:-1], seg, k)]
        return np.vstack(parts)

    d_rec, _ = cKDTree(dense(me, mn)).query(np.column_stack([re, rn]))
    d_mod, _ = cKDTree(dense(re, rn)).query(np.column_stack([me, mn]))
    i = int(np.argmax(d_rec))
    return {"flight": flight.name, "rec_max_m": float(d_rec[i]), "rec_p95_m": float(np.percentile(d_rec, 95)),
            "model_max_m": float(d_mod.max()),
            "rec_at": (float(re[i]), float(rn[i]), float(rec["t_s"][sel][i]))}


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
                             mission=f["mission"], profile=f["profile"], params=dict(f["params"]),
                             takeoff_done_s=float(f["takeoff_done_s"])))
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


def px4_first_leg(flight: Px4Flight, track=None, reach_m: float = 5.0, altitude_tol_m: float = 0.5) -> dict:
    """The first leg of a recorded PX4 flight as a plan states it and the flight report measures it
    (:func:`ebtas_mav.vehicle.track.node_times`): from the top of the climb (the take-off's altitude less
    ``altitude_tol_m`` first reached) to the first pass within ``reach_m`` of the first waypoint, on the recorded
    track and on the model's ``track`` (default: :func:`model_px4_flight`).  Returns the recorded and model
    figures: ``rec_top_s``/``model_top_s`` (top of the climb after the take-off's end [s]), ``rec_s``/``model_s``
    (the leg [s]) and ``pct`` (the model's leg against the recorded one, %)."""
    from ebtas_mav.vehicle.commands import NAV_WAYPOINT
    from ebtas_mav.vehicle.track import Track, altitude_time, arrival_time

    track = track if track is not None else model_px4_flight(flight)
    home = flight.items[0]
    takeoff = next(it for it in flight.items if it.command == NAV_TAKEOFF)
    wp = next(it for it in flight.items if it.command == NAV_WAYPOINT and it.seq > 0)
    lat0 = np.radians(float(home.x))
    target = np.array([SPHERE_R_M * np.cos(lat0) * np.radians(float(wp.y) - float(home.y)),
                       SPHERE_R_M * np.radians(float(wp.x) - float(home.x))])
    height = float(takeoff.z) - altitude_tol_m
    r = flight.track
    rec = Track(r["t_s"], r["east_m"], r["north_m"], r["up_m"], r["speed_mps"], np.zeros(len(r)))
    me, mn = to_track_frame(flight, track.east, track.north)
    mod = Track(track.t, me, mn, track.up, track.speed, track.climb)
    out = {"flight": flight.name}
    for key, tr, t_end in (("rec", rec, flight.reached[takeoff.seq]), ("model", mod, track.reached[takeoff.seq])):
        top = altitude_time(tr, height)
        arrive = arrival_time(tr, target, top, reach_m) if top is not None else None
        out[f"{key}_top_s"] = None if top is None else top - t_end
        out[f"{key}_s"] = None if arrive is None else arrive - top
    out["pct"] = (100 * (out["model_s"] / out["rec_s"] - 1) if out["rec_s"] and out["model_s"] is not None
                  else float("nan"))
    return out
