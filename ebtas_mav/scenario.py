"""Scenarios: cruise points with data volumes, ground base stations, UAVs, the geodetic origin and parameters.

A scenario is read from TOML or JSON (same structure), validated field by field, and held as frozen
dataclasses with numpy views for the planner.  File layout::

    name = "paper-2uav-fig7"
    c_max = 11                       # optional, default ceil(K/N) + 1
    [origin]                         # geodetic origin of the local east/north frame
    lat = 47.397742
    lon = 8.545594
    alt_m = 488.0                    # ground altitude AMSL
    [params]                         # optional overrides of SystemParams fields (and channel_preset)
    v_max_mps = 18.0                 # default: the speed the vehicle holds (vehicle profile); more is an error
    [vehicle]                        # optional: the vehicle profile (ebtas_mav.vehicle.VehicleProfile fields)
    angle_max_cdeg = 6000.0          # ArduPilot ANGLE_MAX; the default profile is the calibration vehicle
    wpnav_speed_cms = 2000.0
    [[cruise_points]]
    id = "s1"
    east_m = 120.0
    north_m = 80.0
    q_mbit = 208.0
    hover_s = 0.0                    # optional
    lat = 47.398462                  # optional (with lon): the geodetic position the point was imported from
    lon = 8.547184                   # (ebtas scenario import); checked against east_m/north_m on reading
    [[gbs]]
    id = "g1"
    east_m = 250.0
    north_m = 250.0
    [[uavs]]
    id = "a"
    start = [0.0, 0.0]               # east, north [m]
    end = [2000.0, 2000.0]
    start_id = "sI"                  # optional; ids of the start and end nodes in routes
    end_id = "sF"
    start_geo = [47.397742, 8.545594]  # optional: [lat, lon] of start and end (imported sites)
    end_geo = [47.397742, 8.545594]
    [[no_fly]]                       # optional: zones every leg keeps out of (ebtas_mav.nofly)
    id = "airfield"
    polygon = [[900.0, 900.0], [1100.0, 900.0], [1100.0, 1100.0], [900.0, 1100.0]]   # east, north [m]
    margin_m = 20.0                  # optional, default 20: kept clear around the polygon

Every error names the file, the field (``cruise_points[7].q_mbit``) and the value.
"""
from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from .errors import ScenarioError
from .nofly import DEFAULT_MARGIN_M, NoFlyZone
from .params import SystemParams
from .vehicle.profile import ProfileError, VehicleProfile

MBIT = 1.0e6
MIN_POINT_SEPARATION_M = 1.0


@dataclass(frozen=True)
class Origin:
    """Geodetic origin of the local east/north/up frame (WGS84 degrees, ground altitude AMSL in metres)."""

    lat: float
    lon: float
    alt_m: float


@dataclass(frozen=True)
class CruisePoint:
    id: str
    east_m: float
    north_m: float
    q_mbit: float
    hover_s: float = 0.0
    lat: float | None = None   #: geodetic position [deg] of an imported point (east/north are its ENU)
    lon: float | None = None

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.east_m, self.north_m])

    @property
    def q_bits(self) -> float:
        return self.q_mbit * MBIT


@dataclass(frozen=True)
class GroundStation:
    id: str
    east_m: float
    north_m: float
    lat: float | None = None   #: geodetic position [deg] of an imported site
    lon: float | None = None

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.east_m, self.north_m])


@dataclass(frozen=True)
class Uav:
    id: str
    start: tuple[float, float]
    end: tuple[float, float]
    start_id: str = "sI"
    end_id: str = "sF"
    start_geo: tuple[float, float] | None = None   #: (lat, lon) [deg] of an imported start
    end_geo: tuple[float, float] | None = None


@dataclass(frozen=True)
class Scenario:
    name: str
    cruise_points: tuple[CruisePoint, ...]
    gbs: tuple[GroundStation, ...]
    uavs: tuple[Uav, ...]
    origin: Origin
    params: SystemParams = field(default_factory=SystemParams)
    c_max_override: int | None = None
    description: str = ""
    vehicle: VehicleProfile = field(default_factory=VehicleProfile)  #: what limits the flight
    no_fly: tuple[NoFlyZone, ...] = ()   #: zones every leg keeps out of, with their margins

    def __post_init__(self) -> None:
        # The planner's V_max never exceeds what the vehicle holds (a file asking for more is refused on reading).
        hold = self.vehicle.hold_speed_mps
        if self.params.v_max_mps > hold:
            object.__setattr__(self, "params", self.params.replace(v_max_mps=hold))

    # ------------------------------------------------------------------ derived views
    @cached_property
    def no_fly_map(self):
        """The zones as a :class:`~ebtas_mav.nofly.NoFlyMap` (detours, corridor, checks), None without zones."""
        from .nofly import no_fly_map

        return no_fly_map(self.no_fly)

    @cached_property
    def point_xy(self) -> np.ndarray:
        """Cruise point positions, shape (K, 2) [m]."""
        return np.array([[p.east_m, p.north_m] for p in self.cruise_points], dtype=float).reshape(-1, 2)

    @cached_property
    def q_bits(self) -> np.ndarray:
        """Data volume of each cruise point, shape (K,) [bit]."""
        return np.array([p.q_bits for p in self.cruise_points], dtype=float)

    @cached_property
    def gbs_xy(self) -> np.ndarray:
        """GBS positions, shape (M, 2) [m]."""
        return np.array([[g.east_m, g.north_m] for g in self.gbs], dtype=float).reshape(-1, 2)

    @cached_property
    def point_ids(self) -> tuple[str, ...]:
        return tuple(p.id for p in self.cruise_points)

    @cached_property
    def _point_index(self) -> dict[str, int]:
        return {p.id: i for i, p in enumerate(self.cruise_points)}

    def point_index(self, point_id: str) -> int:
        try:
            return self._point_index[point_id]
        except KeyError:
            raise ScenarioError(f"scenario {self.name!r}: no cruise point with id {point_id!r}") from None

    def point(self, point_id: str) -> CruisePoint:
        return self.cruise_points[self.point_index(point_id)]

    def uav(self, uav_id: str) -> Uav:
        for u in self.uavs:
            if u.id == uav_id:
                return u
        raise ScenarioError(f"scenario {self.name!r}: no UAV with id {uav_id!r}")

    def node_xy(self, uav: Uav, node_id: str) -> np.ndarray:
        """Position of a route node: the UAV's start or end, or a cruise point."""
        if node_id == uav.start_id:
            return np.array(uav.start, dtype=float)
        if node_id == uav.end_id:
            return np.array(uav.end, dtype=float)
        return self.point(node_id).xy

    @property
    def n_points(self) -> int:
        return len(self.cruise_points)

    @property
    def n_uavs(self) -> int:
        return len(self.uavs)

    @property
    def c_max(self) -> int:
        """Most cruise points one UAV may take: the file's value or ``ceil(K/N) + 1`` (MODEL.md)."""
        if self.c_max_override is not None:
            return self.c_max_override
        return math.ceil(self.n_points / max(self.n_uavs, 1)) + 1

    @property
    def map_side_m(self) -> float:
        """Side of the smallest square holding every point, GBS, start and end (for the D feature's ``d``)."""
        xy = np.vstack([self.point_xy, self.gbs_xy] + [np.array([u.start, u.end]) for u in self.uavs])
        span = xy.max(axis=0) - xy.min(axis=0)
        return float(max(span.max(), 1.0))

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict[str, Any]:
        """The file structure (what :func:`scenario_from_dict` reads)."""
        out: dict[str, Any] = {"name": self.name}
        if self.description:
            out["description"] = self.description
        if self.c_max_override is not None:
            out["c_max"] = self.c_max_override
        out["origin"] = {"lat": self.origin.lat, "lon": self.origin.lon, "alt_m": self.origin.alt_m}
        overrides = self.params.overrides()
        if overrides.get("v_max_mps") == self.vehicle.hold_speed_mps:  # derived from the vehicle on reading
            del overrides["v_max_mps"]
        if overrides:
            out["params"] = overrides
        vehicle = self.vehicle.to_dict()
        if vehicle:
            out["vehicle"] = vehicle
        out["cruise_points"] = []
        for p in self.cruise_points:
            item = {"id": p.id, "east_m": p.east_m, "north_m": p.north_m, "q_mbit": p.q_mbit}
            if p.hover_s:
                item["hover_s"] = p.hover_s
            if p.lat is not None:
                item["lat"], item["lon"] = p.lat, p.lon
            out["cruise_points"].append(item)
        out["gbs"] = [{"id": g.id, "east_m": g.east_m, "north_m": g.north_m,
                       **({} if g.lat is None else {"lat": g.lat, "lon": g.lon})} for g in self.gbs]
        out["uavs"] = [{"id": u.id, "start": list(u.start), "end": list(u.end), "start_id": u.start_id,
                        "end_id": u.end_id, **({} if u.start_geo is None else {"start_geo": list(u.start_geo)}),
                        **({} if u.end_geo is None else {"end_geo": list(u.end_geo)})} for u in self.uavs]
        if self.no_fly:
            out["no_fly"] = [z.to_dict() for z in self.no_fly]
        return out


# ---------------------------------------------------------------------- parsing and validation
_TOP_KEYS = {"name", "description", "c_max", "origin", "params", "vehicle", "cruise_points", "gbs", "uavs",
             "no_fly"}
_NOFLY_KEYS = {"id": True, "polygon": True, "margin_m": False}
_POINT_KEYS = {"id": True, "east_m": True, "north_m": True, "q_mbit": True, "hover_s": False, "lat": False,
               "lon": False}
_GBS_KEYS = {"id": True, "east_m": True, "north_m": True, "lat": False, "lon": False}
_UAV_KEYS = {"id": True, "start": True, "end": True, "start_id": False, "end_id": False, "start_geo": False,
             "end_geo": False}
#: Largest distance [m] between a stored geodetic position and its east/north before the file is refused.
GEODETIC_TOLERANCE_M = 0.5
_ORIGIN_KEYS = {"lat": True, "lon": True, "alt_m": True}


class _Checker:
    """Field-level validation helpers that prefix every message with the source file."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, message: str) -> None:
        raise ScenarioError(f"{self.source}: {where}: {message}")

    def table(self, value: Any, where: str, keys: Mapping[str, bool]) -> dict:
        if not isinstance(value, Mapping):
            self.fail(where, f"expected a table, got {value!r}")
        for key in value:
            if key not in keys:
                self.fail(f"{where}.{key}", f"unknown key (value {value[key]!r}); expected one of "
                                            f"{', '.join(keys)}")
        for key, required in keys.items():
            if required and key not in value:
                self.fail(f"{where}.{key}", "missing")
        return dict(value)

    def number(self, value: Any, where: str, minimum: float | None = None) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(where, f"expected a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            self.fail(where, f"must be finite, got {value!r}")
        if minimum is not None and value < minimum:
            self.fail(where, f"must be >= {minimum:g}, got {value!r}")
        return value

    def ident(self, value: Any, where: str) -> str:
        if isinstance(value, bool) or not isinstance(value, (str, int)) or str(value).strip() == "":
            self.fail(where, f"expected a non-empty string or integer id, got {value!r}")
        return str(value)

    def xy(self, value: Any, where: str) -> tuple[float, float]:
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            self.fail(where, f"expected [east_m, north_m], got {value!r}")
        return (self.number(value[0], f"{where}[0]"), self.number(value[1], f"{where}[1]"))

    def array(self, value: Any, where: str) -> list:
        if not isinstance(value, list):
            self.fail(where, f"expected an array of tables, got {value!r}")
        return value

    def unique(self, ids: Iterable[str], where: str) -> None:
        seen: dict[str, int] = {}
        for i, ident in enumerate(ids):
            if ident in seen:
                self.fail(f"{where}[{i}].id", f"duplicate id {ident!r} (also {where}[{seen[ident]}])")
            seen[ident] = i


def scenario_from_dict(data: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate a scenario mapping (as read from TOML/JSON) and build the :class:`Scenario`: the top level here,
    each table by its own reader; any error is one :class:`ScenarioError` naming ``source`` and the field."""
    c = _Checker(source)
    if not isinstance(data, Mapping):
        c.fail("top level", f"expected a table, got {type(data).__name__}")
    for key in data:
        if key not in _TOP_KEYS:
            c.fail(key, f"unknown key (value {data[key]!r}); expected one of {', '.join(sorted(_TOP_KEYS))}")
    for key in ("origin", "cruise_points", "gbs", "uavs"):
        if key not in data:
            c.fail(key, "missing")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str):
        c.fail("name", f"expected a string, got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        c.fail("description", f"expected a string, got {description!r}")
    origin = _read_origin(c, data["origin"])
    params, vehicle = _read_params_and_vehicle(c, data.get("params", {}), data.get("vehicle", {}), source)
    points = _read_points(c, data["cruise_points"])
    stations = _read_stations(c, data["gbs"])
    uavs = _read_uavs(c, data["uavs"], {p.id for p in points})
    c_max = data.get("c_max")
    if c_max is not None:
        if isinstance(c_max, bool) or not isinstance(c_max, int) or c_max < 1:
            c.fail("c_max", f"expected a positive integer, got {c_max!r}")
        if len(uavs) * c_max < len(points):
            c.fail("c_max", f"{len(uavs)} UAVs x c_max {c_max} = {len(uavs) * c_max} < {len(points)} cruise points")
    _check_geodetic(c, origin, points, stations, uavs)
    zones = _no_fly_zones(c, data.get("no_fly", []), points, uavs)
    _check_separation(c, points)
    return Scenario(name=name, cruise_points=tuple(points), gbs=tuple(stations), uavs=tuple(uavs), origin=origin,
                    params=params, c_max_override=c_max, description=description, vehicle=vehicle,
                    no_fly=zones)


def _read_origin(c: "_Checker", raw: Any) -> Origin:
    o = c.table(raw, "origin", _ORIGIN_KEYS)
    lat = c.number(o["lat"], "origin.lat")
    lon = c.number(o["lon"], "origin.lon")
    if not -90 <= lat <= 90:
        c.fail("origin.lat", f"must be within [-90, 90], got {lat!r}")
    if not -180 <= lon <= 180:
        c.fail("origin.lon", f"must be within [-180, 180], got {lon!r}")
    return Origin(lat, lon, c.number(o["alt_m"], "origin.alt_m"))


def _read_params_and_vehicle(c: "_Checker", raw_params: Any, raw_vehicle: Any,
                             source: str) -> tuple[SystemParams, VehicleProfile]:
    """``[params]`` and ``[vehicle]``; the planner's V_max comes from the vehicle: by default the speed it holds,
    and asking for more is an error."""
    if not isinstance(raw_params, Mapping):
        c.fail("params", f"expected a table, got {raw_params!r}")
    try:
        params = SystemParams.from_overrides(raw_params, where="params")
    except ScenarioError as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    if not isinstance(raw_vehicle, Mapping):
        c.fail("vehicle", f"expected a table, got {raw_vehicle!r}")
    try:
        vehicle = VehicleProfile.from_dict(raw_vehicle, where="vehicle")
    except ProfileError as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    hold = vehicle.hold_speed_mps
    if "v_max_mps" in raw_params:
        if params.v_max_mps > hold * (1 + 1e-9):
            c.fail("params.v_max_mps", f"{params.v_max_mps:g} m/s is more than the vehicle holds ({hold:.2f} m/s "
                                       f"at ANGLE_MAX {vehicle.angle_max_cdeg:g} cdeg); lower it or change [vehicle]")
    else:
        params = params.replace(v_max_mps=hold)
    return params, vehicle


def _read_points(c: "_Checker", raw_points: Any) -> list[CruisePoint]:
    points = []
    for i, raw in enumerate(c.array(raw_points, "cruise_points")):
        w = f"cruise_points[{i}]"
        p = c.table(raw, w, _POINT_KEYS)
        points.append(CruisePoint(
            id=c.ident(p["id"], f"{w}.id"), east_m=c.number(p["east_m"], f"{w}.east_m"),
            north_m=c.number(p["north_m"], f"{w}.north_m"), q_mbit=c.number(p["q_mbit"], f"{w}.q_mbit", 0.0),
            hover_s=c.number(p.get("hover_s", 0.0), f"{w}.hover_s", 0.0), **_lat_lon_fields(c, p, w)))
    if not points:
        c.fail("cruise_points", "at least one cruise point is needed")
    c.unique((p.id for p in points), "cruise_points")
    return points


def _read_stations(c: "_Checker", raw_stations: Any) -> list[GroundStation]:
    stations = []
    for i, raw in enumerate(c.array(raw_stations, "gbs")):
        w = f"gbs[{i}]"
        g = c.table(raw, w, _GBS_KEYS)
        stations.append(GroundStation(id=c.ident(g["id"], f"{w}.id"), east_m=c.number(g["east_m"], f"{w}.east_m"),
                                      north_m=c.number(g["north_m"], f"{w}.north_m"), **_lat_lon_fields(c, g, w)))
    if not stations:
        c.fail("gbs", "at least one ground base station is needed")
    c.unique((g.id for g in stations), "gbs")
    return stations


def _read_uavs(c: "_Checker", raw_uavs: Any, point_ids: set[str]) -> list[Uav]:
    uavs = []
    for i, raw in enumerate(c.array(raw_uavs, "uavs")):
        w = f"uavs[{i}]"
        u = c.table(raw, w, _UAV_KEYS)
        uav = Uav(id=c.ident(u["id"], f"{w}.id"), start=c.xy(u["start"], f"{w}.start"),
                  end=c.xy(u["end"], f"{w}.end"),
                  start_id=c.ident(u.get("start_id", "sI"), f"{w}.start_id"),
                  end_id=c.ident(u.get("end_id", "sF"), f"{w}.end_id"),
                  start_geo=_geo_pair(c, u.get("start_geo"), f"{w}.start_geo"),
                  end_geo=_geo_pair(c, u.get("end_geo"), f"{w}.end_geo"))
        if uav.start_id == uav.end_id:
            c.fail(f"{w}.end_id", f"must differ from start_id (both {uav.start_id!r})")
        uavs.append(uav)
    if not uavs:
        c.fail("uavs", "at least one UAV is needed")
    c.unique((u.id for u in uavs), "uavs")
    for i, u in enumerate(uavs):
        for key in ("start_id", "end_id"):
            if getattr(u, key) in point_ids:
                c.fail(f"uavs[{i}].{key}", f"{getattr(u, key)!r} is also a cruise point id")
    return uavs


def _check_separation(c: "_Checker", points: Sequence[CruisePoint]) -> None:
    """Cruise points at least :data:`MIN_POINT_SEPARATION_M` apart (the first too-close pair is named)."""
    if len(points) < 2:
        return
    from scipy.spatial import cKDTree

    xy = np.array([[p.east_m, p.north_m] for p in points])
    pairs = cKDTree(xy).query_pairs(MIN_POINT_SEPARATION_M)
    if pairs:
        i, j = sorted(min(pairs))
        dist = float(np.linalg.norm(xy[i] - xy[j]))
        c.fail(f"cruise_points[{j}]", f"{points[j].id!r} is {dist:.3f} m from cruise_points[{i}] "
                                      f"{points[i].id!r}; points must be at least {MIN_POINT_SEPARATION_M:g} m apart")



def _no_fly_zones(c: _Checker, raw_list: Any, points, uavs) -> tuple[NoFlyZone, ...]:
    """The ``[[no_fly]]`` tables: each a valid simple polygon; no cruise point, start or end inside a zone grown
    by its margin (GBSs may be: they are on the ground)."""
    from .nofly import open_ring, polygon_problem

    zones = []
    for i, raw in enumerate(c.array(raw_list, "no_fly")):
        w = f"no_fly[{i}]"
        z = c.table(raw, w, _NOFLY_KEYS)
        ident = c.ident(z["id"], f"{w}.id")
        poly = z["polygon"]
        if not isinstance(poly, list):
            c.fail(f"{w}.polygon", f"expected [[east_m, north_m], ...], got {poly!r}")
        verts = open_ring([c.xy(v, f"{w}.polygon[{j}]") for j, v in enumerate(poly)])
        problem = polygon_problem(verts)
        if problem:
            c.fail(f"{w}.polygon", f"zone {ident!r} {problem}")
        zones.append(NoFlyZone(ident, verts, c.number(z.get("margin_m", DEFAULT_MARGIN_M), f"{w}.margin_m", 0.0)))
    c.unique((z.id for z in zones), "no_fly")
    if zones:
        from .nofly import NoFlyMap

        zmap = NoFlyMap(zones)
        nodes = [(f"cruise_points[{i}] {p.id!r}", (p.east_m, p.north_m)) for i, p in enumerate(points)]
        for i, u in enumerate(uavs):
            nodes += [(f"uavs[{i}].start", u.start), (f"uavs[{i}].end", u.end)]
        inside = zmap.too_close(np.array([xy for _, xy in nodes], dtype=float))
        for (where, xy), bad in zip(nodes, inside):
            if bad:
                zid = zmap.zone_of(xy)
                k = next(k for k, zz in enumerate(zones) if zz.id == zid)
                c.fail(where, f"at {tuple(float(v) for v in xy)} is inside no-fly zone {zid!r} (no_fly[{k}], "
                              f"margin {zones[k].margin_m:g} m)")
    return tuple(zones)


def _lat_lon_fields(c: _Checker, raw: Mapping, where: str) -> dict[str, float]:
    """The optional ``lat``/``lon`` of a point or GBS (both or neither)."""
    if ("lat" in raw) != ("lon" in raw):
        c.fail(f"{where}.{'lon' if 'lat' in raw else 'lat'}", "missing (lat and lon go together)")
    if "lat" not in raw:
        return {}
    lat, lon = c.number(raw["lat"], f"{where}.lat"), c.number(raw["lon"], f"{where}.lon")
    if not -90 <= lat <= 90:
        c.fail(f"{where}.lat", f"must be within [-90, 90], got {lat!r}")
    if not -180 <= lon <= 180:
        c.fail(f"{where}.lon", f"must be within [-180, 180], got {lon!r}")
    return {"lat": lat, "lon": lon}


def _geo_pair(c: _Checker, value: Any, where: str) -> tuple[float, float] | None:
    if value is None:
        return None
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        c.fail(where, f"expected [lat, lon], got {value!r}")
    got = _lat_lon_fields(c, {"lat": value[0], "lon": value[1]}, where)
    return got["lat"], got["lon"]


def _check_geodetic(c: _Checker, origin: Origin, points, stations, uavs) -> None:
    """Stored geodetic positions must be where east/north say (within :data:`GEODETIC_TOLERANCE_M`), so that an
    edited east_m cannot silently disagree with its lat/lon."""
    rows = [(f"cruise_points[{i}]", p.lat, p.lon, (p.east_m, p.north_m)) for i, p in enumerate(points)
            if p.lat is not None]
    rows += [(f"gbs[{i}]", g.lat, g.lon, (g.east_m, g.north_m)) for i, g in enumerate(stations) if g.lat is not None]
    for i, u in enumerate(uavs):
        for key, geo, xy in (("start", u.start_geo, u.start), ("end", u.end_geo, u.end)):
            if geo is not None:
                rows.append((f"uavs[{i}].{key}_geo", geo[0], geo[1], xy))
    if not rows:
        return
    from .geodesy import geodetic_to_horizontal

    enu = geodetic_to_horizontal([r[1] for r in rows], [r[2] for r in rows], origin)
    for (where, lat, lon, xy), got in zip(rows, enu):
        off = float(np.hypot(got[0] - xy[0], got[1] - xy[1]))
        if off > GEODETIC_TOLERANCE_M:
            c.fail(where, f"lat {lat!r}, lon {lon!r} is at east {got[0]:.2f}, north {got[1]:.2f} m from the origin, "
                          f"{off:.2f} m from its east/north {tuple(xy)}; edit both or drop lat/lon")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (``.toml`` or ``.json``)."""
    path = Path(path)
    source = str(path)
    if not path.exists():
        raise ScenarioError(f"{source}: no such file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{source}: cannot read: {exc}") from None
    suffix = path.suffix.lower()
    try:
        if suffix == ".json":
            data = json.loads(text)
        elif suffix == ".toml":
            data = tomllib.loads(text)
        else:
            raise ScenarioError(f"{source}: unknown scenario format {suffix!r} (use .toml or .json)")
    except json.JSONDecodeError as exc:
        raise ScenarioError(f"{source}: line {exc.lineno}: invalid JSON: {exc.msg}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: invalid TOML: {exc}") from None
    return scenario_from_dict(data, source)


def dumps_scenario(scenario: Scenario, fmt: str = "toml", header: str = "") -> str:
    """Serialise a scenario to TOML or JSON text; ``header`` becomes leading ``#`` comment lines in TOML."""
    data = scenario.to_dict()
    if fmt == "json":
        return json.dumps(data, indent=2) + "\n"
    if fmt != "toml":
        raise ValueError(f"unknown format {fmt!r}")
    import tomli_w

    comments = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    return comments + tomli_w.dumps(data)


def save_scenario(scenario: Scenario, path: str | Path, header: str = "") -> Path:
    """Write a scenario file; the format follows the suffix (``.toml`` or ``.json``). Written atomically."""
    path = Path(path)
    fmt = "json" if path.suffix.lower() == ".json" else "toml"
    text = dumps_scenario(scenario, fmt, header)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)
    return path
