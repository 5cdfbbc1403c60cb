"""Real sites: inspection points and cell sites in latitude/longitude -> a scenario.

Readers (pure: a file in, records out; every error is one line naming the file and the line or feature):

* **Cruise points** (:func:`read_points`, by suffix):

  - GeoJSON (``.geojson``, ``.json``): a FeatureCollection of ``Point`` features; the data volume from the
    property named ``q_property`` (Mbit, default ``q_mbit``); the id from the feature's ``id``, else its
    ``id`` / ``name`` property, else ``p<n>``; an optional ``hover_s`` property.
  - CSV (``.csv``): a header row; columns found by name: ``lat``/``latitude``, ``lon``/``lng``/``longitude``,
    the data volume column ``q_property``, optional ``id``/``name`` and ``hover_s``.
  - KML (``.kml``, read with the standard library's expat parser): every ``Placemark`` with a ``Point``; the id
    from its ``name``; the data volume from ``ExtendedData`` (``Data name=...`` / ``SimpleData name=...``).

* **Ground base stations** (:func:`read_cell_sites`, by suffix):

  - CSV in OpenCelliD's column layout ``radio,mcc,net,area,cell,unit,lon,lat,range,samples,changeable,created,
    updated,averageSignal`` (with or without that header row, as OpenCelliD's full and per-country exports
    come); the id is ``<radio>-<mcc>-<net>-<area>-<cell>``.
  - GeoJSON ``Point`` features (id as for points, else ``g<n>``).

  :func:`select_cell_sites` keeps the cells of the chosen radio types within a distance of the nearest cruise
  point and merges cells closer than ``merge_m`` into one site (the sectors of one mast are one base station
  with one edge server; our channel model has no sectors).

Positions go to the local east/north frame of the scenario origin on the WGS84 ellipsoid with :mod:`pymap3d`, as
:mod:`ebtas_mav.geodesy` does: a point's east/north is where the origin's tangent plane at ground level
(``up = 0``) has that latitude and longitude, so an exported mission (``enu2geodetic`` at ``up = 0``) flies over
exactly the imported latitude and longitude.  :func:`build_site_scenario` keeps both in the scenario.
"""
from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from .errors import ScenarioError
from .geodesy import geodetic_to_horizontal

#: OpenCelliD's CSV columns, in order (https://wiki.opencellid.org/wiki/Menu_map_view#Database).
OPENCELLID_COLUMNS = ("radio", "mcc", "net", "area", "cell", "unit", "lon", "lat", "range", "samples",
                      "changeable", "created", "updated", "averageSignal")
#: Radio types OpenCelliD uses.
RADIO_TYPES = ("GSM", "UMTS", "CDMA", "LTE", "NR")
#: Default radio types kept: the ones that carry Mbit/s of data (the channel model's rates).
DEFAULT_RADIOS = ("LTE", "NR")
#: Default distance of a kept cell site from the nearest cruise point [m]; beyond ~1.5 km the channel model's
#: rate is below 0.1 Mbit/s (MODEL.md: 0.25 Mbit/s at 1 km).
DEFAULT_MAX_DISTANCE_M = 2000.0
#: Cells closer than this are one site [m].
DEFAULT_MERGE_M = 30.0

LAT_NAMES = ("lat", "latitude")
LON_NAMES = ("lon", "lng", "long", "longitude")
ID_NAMES = ("id", "name")


class SiteError(ScenarioError):
    """A malformed site file or row; the message names the file and the line (CSV, KML) or feature (GeoJSON)."""


@dataclass(frozen=True)
class SitePoint:
    """An inspection point: WGS84 degrees, data volume [Mbit], hover time [s]; ``where`` is its place in the file."""

    id: str
    lat: float
    lon: float
    q_mbit: float
    hover_s: float = 0.0
    where: str = ""


@dataclass(frozen=True)
class CellSite:
    """A base station (cell site): WGS84 degrees; ``radio`` from OpenCelliD (``""`` for GeoJSON)."""

    id: str
    lat: float
    lon: float
    radio: str = ""
    where: str = ""


# ---------------------------------------------------------------------------------------------- helpers
def _read_text(path: Path) -> str:
    if not path.exists():
        raise SiteError(f"{path}: no such file")
    try:
        return path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise SiteError(f"{path}: cannot read: {exc}") from None


def _number(value: Any, where: str, what: str, lo: float | None = None, hi: float | None = None) -> float:
    if isinstance(value, bool):
        raise SiteError(f"{where}: {what}: expected a number, got {value!r}")
    try:
        x = float(value.strip()) if isinstance(value, str) else float(value)
    except (TypeError, ValueError):
        raise SiteError(f"{where}: {what}: expected a number, got {value!r}") from None
    if not math.isfinite(x):
        raise SiteError(f"{where}: {what}: must be finite, got {value!r}")
    if lo is not None and x < lo or hi is not None and x > hi:
        bounds = f"within [{lo:g}, {hi:g}]" if hi is not None else f">= {lo:g}"
        raise SiteError(f"{where}: {what}: must be {bounds}, got {value!r}")
    return x


def _lat_lon(lat: Any, lon: Any, where: str) -> tuple[float, float]:
    return _number(lat, where, "latitude", -90.0, 90.0), _number(lon, where, "longitude", -180.0, 180.0)


def _ident(value: Any, where: str) -> str:
    if isinstance(value, bool) or not isinstance(value, (str, int)) or str(value).strip() == "":
        raise SiteError(f"{where}: id: expected a non-empty string or integer, got {value!r}")
    return str(value).strip()


def _unique(items: Sequence[SitePoint | CellSite], path: Path) -> None:
    seen: dict[str, str] = {}
    for it in items:
        if it.id in seen:
            raise SiteError(f"{path}: {it.where}: duplicate id {it.id!r} (also {seen[it.id]})")
        seen[it.id] = it.where


def _column(header: Sequence[str], names: Sequence[str], path: Path, what: str, required: bool = True,
            hint: str = "") -> int | None:
    lowered = [h.strip().lower() for h in header]
    for name in names:
        if name.lower() in lowered:
            return lowered.index(name.lower())
    if required:
        raise SiteError(f"{path}: line 1: no {what} column (looked for {', '.join(names)}; the header has "
                        f"{', '.join(h.strip() for h in header) or 'nothing'}){hint}")
    return None


# ---------------------------------------------------------------------------------------------- points
def read_points(path: str | Path, q_property: str = "q_mbit") -> list[SitePoint]:
    """Cruise points from a GeoJSON, CSV or KML file (by suffix; see the module docstring)."""
    path = Path(path)
    suffix = path.suffix.lower()
    readers = {".geojson": _points_geojson, ".json": _points_geojson, ".csv": _points_csv, ".kml": _points_kml}
    if suffix not in readers:
        raise SiteError(f"{path}: unknown point file format {suffix!r} (use .geojson, .json, .csv or .kml)")
    points = readers[suffix](path, q_property)
    if not points:
        raise SiteError(f"{path}: no points in the file")
    _unique(points, path)
    return points


def _geojson_features(path: Path) -> list[Mapping]:
    text = _read_text(path)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SiteError(f"{path}: line {exc.lineno}: invalid JSON: {exc.msg}") from None
    if isinstance(data, Mapping) and data.get("type") == "FeatureCollection":
        features = data.get("features")
        if not isinstance(features, list):
            raise SiteError(f"{path}: features: expected an array, got {features!r}")
        return features
    if isinstance(data, Mapping) and data.get("type") == "Feature":
        return [data]
    raise SiteError(f"{path}: expected a GeoJSON FeatureCollection or Feature, got "
                    f"{data.get('type') if isinstance(data, Mapping) else type(data).__name__!r}")


def _geojson_point(feature: Any, i: int, path: Path) -> tuple[str, Mapping, float, float]:
    """(where, properties, lat, lon) of feature ``i``, or a SiteError."""
    where = f"features[{i}]"
    if not isinstance(feature, Mapping) or feature.get("type") != "Feature":
        raise SiteError(f"{path}: {where}: expected a GeoJSON Feature, got {str(feature)[:60]!r}")
    props = feature.get("properties") or {}
    if not isinstance(props, Mapping):
        raise SiteError(f"{path}: {where}: properties: expected an object, got {props!r}")
    name = props.get("name") or props.get("id") or feature.get("id")
    if name is not None:
        where += f" ({name})"
    geom = feature.get("geometry")
    if not isinstance(geom, Mapping) or geom.get("type") != "Point":
        kind = geom.get("type") if isinstance(geom, Mapping) else geom
        raise SiteError(f"{path}: {where}: geometry: expected a Point, got {kind!r}")
    coords = geom.get("coordinates")
    if not isinstance(coords, (list, tuple)) or len(coords) < 2:
        raise SiteError(f"{path}: {where}: coordinates: expected [lon, lat], got {coords!r}")
    lat, lon = _lat_lon(coords[1], coords[0], f"{path}: {where}")
    return where, props, lat, lon


def _feature_id(feature: Mapping, props: Mapping, default: str, where: str) -> str:
    for value in (feature.get("id"), props.get("id"), props.get("name")):
        if value is not None:
            return _ident(value, where)
    return default


def _points_geojson(path: Path, q_property: str) -> list[SitePoint]:
    out = []
    for i, feature in enumerate(_geojson_features(path)):
        where, props, lat, lon = _geojson_point(feature, i, path)
        full = f"{path}: {where}"
        if q_property not in props:
            raise SiteError(f"{full}: no property {q_property!r} (the data volume [Mbit]; it has "
                            f"{', '.join(map(str, props)) or 'none'}; choose one with --q-property)")
        q = _number(props[q_property], full, q_property, 0.0)
        hover = _number(props.get("hover_s", 0.0), full, "hover_s", 0.0)
        out.append(SitePoint(_feature_id(feature, props, f"p{i + 1}", full), lat, lon, q, hover, where))
    return out


def _csv_rows(path: Path) -> tuple[list[str] | None, list[tuple[int, list[str]]]]:
    """All non-empty rows with their line numbers; the first row separately."""
    text = _read_text(path)
    reader = csv.reader(io.StringIO(text))
    rows = []
    try:
        for row in reader:
            if row and any(c.strip() for c in row) and not row[0].lstrip().startswith("#"):
                rows.append((reader.line_num, row))
    except csv.Error as exc:
        raise SiteError(f"{path}: line {reader.line_num}: malformed CSV: {exc}") from None
    if not rows:
        return None, []
    return rows[0][1], rows[1:]


def _points_csv(path: Path, q_property: str) -> list[SitePoint]:
    header, rows = _csv_rows(path)
    if header is None:
        raise SiteError(f"{path}: empty file (expected a header row with lat, lon and {q_property} columns)")
    i_lat = _column(header, LAT_NAMES, path, "latitude")
    i_lon = _column(header, LON_NAMES, path, "longitude")
    i_q = _column(header, (q_property,), path, "data volume [Mbit]", hint="; choose one with --q-property")
    i_id = _column(header, ID_NAMES, path, "id", required=False)
    i_hover = _column(header, ("hover_s",), path, "hover", required=False)
    out = []
    for n, (line, row) in enumerate(rows):
        where = f"line {line}"
        full = f"{path}: {where}"
        if len(row) != len(header):
            raise SiteError(f"{full}: {len(row)} fields, the header has {len(header)}")
        lat, lon = _lat_lon(row[i_lat], row[i_lon], full)
        q = _number(row[i_q], full, q_property, 0.0)
        hover = _number(row[i_hover], full, "hover_s", 0.0) if i_hover is not None and row[i_hover].strip() else 0.0
        pid = _ident(row[i_id], full) if i_id is not None else f"p{n + 1}"
        out.append(SitePoint(pid, lat, lon, q, hover, where))
    return out


class _KmlPlacemark:
    def __init__(self, line: int):
        self.line = line
        self.name: str | None = None
        self.coordinates: str | None = None
        self.geometry: str | None = None
        self.data: dict[str, str] = {}


def _kml_placemarks(path: Path) -> list[_KmlPlacemark]:
    """Every Placemark with its start line, name, first geometry and ExtendedData values (expat; namespaces
    ignored, so KML 2.2 with or without its xmlns and Google's gx: extensions read alike)."""
    from xml.parsers import expat

    text = _read_text(path)
    parser = expat.ParserCreate(namespace_separator=" ")
    placemarks: list[_KmlPlacemark] = []
    stack: list[str] = []
    state: dict[str, Any] = {"pm": None, "text": [], "data": None}

    def local(tag: str) -> str:
        return tag.rsplit(" ", 1)[-1].split(":")[-1]

    def start(tag, attrs):
        name = local(tag)
        stack.append(name)
        pm = state["pm"]
        if name == "Placemark":
            state["pm"] = _KmlPlacemark(parser.CurrentLineNumber)
        elif pm is not None:
            if name in ("Point", "LineString", "Polygon", "MultiGeometry", "LinearRing") and pm.geometry is None:
                pm.geometry = name
            if name in ("Data", "SimpleData"):
                state["data"] = next((v for k, v in attrs.items() if local(k) == "name"), None)
        state["text"] = []

    def end(tag):
        name = local(tag)
        stack.pop()
        pm = state["pm"]
        text_ = "".join(state["text"]).strip()
        if name == "Placemark" and pm is not None:
            placemarks.append(pm)
            state["pm"] = None
        elif pm is not None:
            parent = stack[-1] if stack else ""
            if name == "name" and parent == "Placemark":
                pm.name = text_
            elif name == "coordinates" and parent == "Point" and pm.coordinates is None:
                pm.coordinates = text_
            elif name == "value" and parent == "Data" and state["data"]:
                pm.data[state["data"]] = text_
            elif name == "SimpleData" and state["data"]:
                pm.data[state["data"]] = text_
        state["text"] = []

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = lambda data: state["text"].append(data)
    try:
        parser.Parse(text, True)
    except expat.ExpatError as exc:
        raise SiteError(f"{path}: line {exc.lineno}: invalid XML: {expat.ErrorString(exc.code)}") from None
    return placemarks


def _points_kml(path: Path, q_property: str) -> list[SitePoint]:
    out = []
    for n, pm in enumerate(_kml_placemarks(path)):
        where = f"line {pm.line}" + (f" (placemark {pm.name!r})" if pm.name else "")
        full = f"{path}: {where}"
        if pm.geometry != "Point" or pm.coordinates is None:
            raise SiteError(f"{full}: expected a Point placemark, got {pm.geometry or 'no geometry'}")
        parts = re.split(r"\s*,\s*", pm.coordinates.split()[0]) if pm.coordinates.split() else []
        if len(parts) < 2:
            raise SiteError(f"{full}: coordinates: expected lon,lat[,alt], got {pm.coordinates!r}")
        lat, lon = _lat_lon(parts[1], parts[0], full)
        if q_property not in pm.data:
            raise SiteError(f"{full}: no ExtendedData {q_property!r} (the data volume [Mbit]; it has "
                            f"{', '.join(pm.data) or 'none'}; choose one with --q-property)")
        q = _number(pm.data[q_property], full, q_property, 0.0)
        hover = _number(pm.data.get("hover_s", 0.0), full, "hover_s", 0.0)
        pid = _ident(pm.name, full) if pm.name else f"p{n + 1}"
        out.append(SitePoint(pid, lat, lon, q, hover, where))
    return out


# ---------------------------------------------------------------------------------------------- cell sites
def read_cell_sites(path: str | Path) -> list[CellSite]:
    """Cell sites from an OpenCelliD-layout CSV or a GeoJSON file (by suffix), every row, unfiltered."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        sites = _cells_csv(path)
    elif suffix in (".geojson", ".json"):
        sites = []
        for i, feature in enumerate(_geojson_features(path)):
            where, props, lat, lon = _geojson_point(feature, i, path)
            sites.append(CellSite(_feature_id(feature, props, f"g{i + 1}", f"{path}: {where}"), lat, lon,
                                  str(props.get("radio", "")).upper(), where))
    else:
        raise SiteError(f"{path}: unknown cell-site file format {suffix!r} (use .csv in OpenCelliD's layout, "
                        ".geojson or .json)")
    if not sites:
        raise SiteError(f"{path}: no cell sites in the file")
    _unique(sites, path)
    return sites


def _cells_csv(path: Path) -> list[CellSite]:
    first, rows = _csv_rows(path)
    if first is None:
        raise SiteError(f"{path}: empty file (expected OpenCelliD rows: {','.join(OPENCELLID_COLUMNS)})")
    if first[0].strip().lower() == "radio":  # a header: columns by name
        header = first
        cols = {name: _column(header, (name,), path, name) for name in ("radio", "mcc", "net", "area", "cell")}
        cols["lat"] = _column(header, LAT_NAMES, path, "lat")
        cols["lon"] = _column(header, LON_NAMES, path, "lon")
        width = len(header)
    else:  # OpenCelliD's per-country exports have no header: the standard order
        cols = {name: OPENCELLID_COLUMNS.index(name) for name in ("radio", "mcc", "net", "area", "cell", "lat", "lon")}
        width = len(OPENCELLID_COLUMNS)
        rows = [(1, first)] + rows
    out = []
    for line, row in rows:
        where = f"line {line}"
        full = f"{path}: {where}"
        if len(row) != width:
            raise SiteError(f"{full}: {len(row)} fields, expected {width} (OpenCelliD's "
                            f"{','.join(OPENCELLID_COLUMNS)})")
        radio = row[cols["radio"]].strip().upper()
        if radio not in RADIO_TYPES:
            raise SiteError(f"{full}: radio: expected one of {', '.join(RADIO_TYPES)}, got {row[cols['radio']]!r}")
        ids = []
        for name in ("mcc", "net", "area", "cell"):
            value = _number(row[cols[name]], full, name, 0.0)
            if value != int(value):
                raise SiteError(f"{full}: {name}: expected a whole number, got {row[cols[name]]!r}")
            ids.append(str(int(value)))
        lat, lon = _lat_lon(row[cols["lat"]], row[cols["lon"]], full)
        out.append(CellSite(f"{radio}-{'-'.join(ids)}", lat, lon, radio, where))
    return out


def select_cell_sites(sites: Sequence[CellSite], point_xy: np.ndarray, origin, radios: Iterable[str] | None =
                      DEFAULT_RADIOS, max_distance_m: float = DEFAULT_MAX_DISTANCE_M,
                      merge_m: float = DEFAULT_MERGE_M, source: str = "cell sites",
                      stats: dict | None = None) -> list[tuple[CellSite, np.ndarray]]:
    """The cell sites to use as GBSs, with their east/north [m]: of the radio types ``radios`` (``None``: all; a
    GeoJSON site without a radio type is always kept), within ``max_distance_m`` of the nearest cruise point,
    cells closer than ``merge_m`` to an earlier kept one merged into it (file order).  ``stats`` (a dict), if
    given, receives the counts: ``rows``, ``other_radio``, ``too_far``, ``merged``, ``kept``."""
    wanted = None if radios is None else {r.strip().upper() for r in radios}
    if wanted is not None:
        unknown = wanted - set(RADIO_TYPES)
        if unknown:
            raise SiteError(f"radio types: unknown {', '.join(sorted(unknown))} (OpenCelliD's are "
                            f"{', '.join(RADIO_TYPES)})")
    of_radio = [s for s in sites if wanted is None or not s.radio or s.radio in wanted]
    if not of_radio:
        have = sorted({s.radio for s in sites})
        raise SiteError(f"{source}: no cell site of radio type {', '.join(sorted(wanted or ()))} "
                        f"({len(sites)} sites, radio types {', '.join(have)}; choose with --gbs-radio)")
    xy = geodetic_to_horizontal([s.lat for s in of_radio], [s.lon for s in of_radio], origin)
    pts = np.asarray(point_xy, float).reshape(-1, 2)
    dist = np.min(np.linalg.norm(xy[:, None, :] - pts[None, :, :], axis=2), axis=1)
    kept: list[tuple[CellSite, np.ndarray]] = []
    for site, pos, d in zip(of_radio, xy, dist):
        if d > max_distance_m:
            continue
        if any(np.linalg.norm(pos - k[1]) < merge_m for k in kept):
            continue
        kept.append((site, pos))
    if stats is not None:
        stats.update(rows=len(sites), other_radio=len(sites) - len(of_radio),
                     too_far=int(np.sum(dist > max_distance_m)),
                     merged=int(np.sum(dist <= max_distance_m)) - len(kept), kept=len(kept))
    if not kept:
        raise SiteError(f"{source}: none of the {len(of_radio)} cell sites of the chosen radio types is within "
                        f"{max_distance_m:g} m of a cruise point (nearest {dist.min():.0f} m; raise --gbs-max-m)")
    return kept


# ---------------------------------------------------------------------------------------------- scenario
def build_site_scenario(points: Sequence[SitePoint], stations: Sequence[tuple[CellSite, np.ndarray]], n_uavs: int,
                        start: tuple[float, float], end: tuple[float, float], origin, name: str,
                        description: str = "", vehicle=None, uav_ids: Sequence[str] | None = None,
                        no_fly: Sequence | None = None):
    """A :class:`~ebtas_mav.scenario.Scenario` of ``points`` and ``stations`` (from :func:`select_cell_sites`),
    ``n_uavs`` UAVs all starting at ``start`` and ending at ``end`` (lat, lon), around ``origin``, keeping the
    geodetic positions beside the east/north ones.  ``no_fly``: zones for the scenario's ``no_fly`` field
    (:mod:`ebtas_mav.nofly`), refused while the scenario has no such field."""
    from .generate import UAV_NAMES
    from .scenario import CruisePoint, GroundStation, Scenario, Uav, scenario_from_dict
    from .vehicle import VehicleProfile

    if n_uavs < 1:
        raise SiteError(f"--uavs must be >= 1, got {n_uavs}")
    if n_uavs > len(points):
        raise SiteError(f"--uavs {n_uavs} is more than the {len(points)} points")
    pxy = geodetic_to_horizontal([p.lat for p in points], [p.lon for p in points], origin)
    ends = geodetic_to_horizontal([start[0], end[0]], [start[1], end[1]], origin)
    cruise = tuple(CruisePoint(p.id, float(x), float(y), p.q_mbit, p.hover_s, lat=p.lat, lon=p.lon)
                   for p, (x, y) in zip(points, pxy))
    gbs = tuple(GroundStation(s.id, float(xy[0]), float(xy[1]), lat=s.lat, lon=s.lon) for s, xy in stations)
    ids = list(uav_ids) if uav_ids else [UAV_NAMES[i] if n_uavs <= len(UAV_NAMES) else f"u{i + 1}"
                                         for i in range(n_uavs)]
    uavs = tuple(Uav(i, (float(ends[0, 0]), float(ends[0, 1])), (float(ends[1, 0]), float(ends[1, 1])),
                     start_geo=(float(start[0]), float(start[1])), end_geo=(float(end[0]), float(end[1])))
                 for i in ids)
    sc = Scenario(name=name, cruise_points=cruise, gbs=gbs, uavs=uavs, origin=origin, description=description,
                  vehicle=vehicle or VehicleProfile())
    if no_fly:
        sc = dataclasses.replace(sc, no_fly=tuple(no_fly))
    return scenario_from_dict(sc.to_dict(), f"<import {name}>")  # every scenario check (ids, separations, ...)


def parse_lat_lon(text: str, what: str) -> tuple[float, float]:
    """``"LAT,LON"`` -> (lat, lon) [deg]."""
    try:
        lat, lon = (float(v) for v in text.split(","))
    except ValueError:
        raise SiteError(f"{what}: expected LAT,LON in degrees, got {text!r}") from None
    return _lat_lon(lat, lon, what)
