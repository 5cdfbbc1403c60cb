"""The timed path of a mission as CSV and GeoJSON, for viewing in any GIS tool.

One row / point feature per vertex of the mission path (:class:`~mission_export.timing.TimedPath`): its route
node id (empty for a shape point), east/north [m], WGS84 lat/lon [deg], altitude above home [m], the planned and
the mission's (kinematic, at the commanded speeds) arrival times [s], the hold [s] and the commanded speed on the
piece that leaves it [m/s].  The GeoJSON also holds the whole path as one LineString (RFC 7946: ``[lon, lat,
alt]``, WGS84).
"""
from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from ebtas_mav.geodesy import horizontal_to_geodetic
from .qgc_wpl import atomic_write_text
from .timing import TimedPath

CSV_COLUMNS = ("vertex", "node_id", "east_m", "north_m", "lat_deg", "lon_deg", "alt_rel_m", "planned_arrival_s",
               "mission_arrival_s", "hold_s", "speed_mps")


def track_rows(path: TimedPath, origin, altitude_m: float) -> list[dict]:
    lat, lon = horizontal_to_geodetic(path.xy, origin)
    arrival = path.arrival_s
    rows = []
    for k in range(len(path.xy)):
        rows.append({"vertex": k, "node_id": path.node_ids[k] or "", "east_m": float(path.xy[k, 0]),
                     "north_m": float(path.xy[k, 1]), "lat_deg": float(lat[k]), "lon_deg": float(lon[k]),
                     "alt_rel_m": float(altitude_m), "planned_arrival_s": float(path.planned_arrival_s[k]),
                     "mission_arrival_s": float(arrival[k]), "hold_s": float(path.hold_s[k]),
                     "speed_mps": float(path.speed_mps[k]) if k < len(path.speed_mps) else None})
    return rows


def format_track_csv(path: TimedPath, origin, altitude_m: float) -> str:
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in track_rows(path, origin, altitude_m):
        writer.writerow({k: ("" if v is None else repr(v) if isinstance(v, float) else v) for k, v in row.items()})
    return out.getvalue()


def track_geojson(path: TimedPath, origin, altitude_m: float, uav_id: str) -> dict:
    rows = track_rows(path, origin, altitude_m)
    line = {"type": "Feature", "geometry": {"type": "LineString",
                                            "coordinates": [[r["lon_deg"], r["lat_deg"], r["alt_rel_m"]]
                                                            for r in rows]},
            "properties": {"uav": uav_id, "kind": "path", "length_m": path.length_m,
                           "planned_time_s": float(path.planned_arrival_s[-1]),
                           "mission_time_s": path.flight_time_s}}
    points = [{"type": "Feature", "geometry": {"type": "Point",
                                               "coordinates": [r["lon_deg"], r["lat_deg"], r["alt_rel_m"]]},
               "properties": {"uav": uav_id, "kind": "cruise" if r["node_id"] else "shape",
                              **{k: r[k] for k in CSV_COLUMNS if k not in ("lat_deg", "lon_deg")}}}
              for r in rows]
    return {"type": "FeatureCollection", "features": [line, *points]}


def write_track_csv(path: TimedPath, origin, altitude_m: float, out: str | Path) -> Path:
    return atomic_write_text(Path(out), format_track_csv(path, origin, altitude_m))


def write_track_geojson(path: TimedPath, origin, altitude_m: float, uav_id: str, out: str | Path) -> Path:
    return atomic_write_text(Path(out), json.dumps(track_geojson(path, origin, altitude_m, uav_id), indent=1) + "\n")
