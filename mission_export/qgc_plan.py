"""QGroundControl ``.plan`` files (JSON): writer and strict reader (MAVLINK.md, "QGC .plan").

Layout written::

    {"fileType": "Plan", "version": 1, "groundStation": "ebtas-mav",
     "mission": {"version": 2, "firmwareType": 3 (ArduPilot) | 12 (PX4), "vehicleType": 2 (quadrotor),
                 "cruiseSpeed": .., "hoverSpeed": .., "plannedHomePosition": [lat, lon, alt_AMSL],
                 "items": [{"type": "SimpleItem", "command": 22, "frame": 3, "autoContinue": true,
                            "doJumpId": 1, "params": [p1, p2, p3, p4, lat, lon, alt]}, ...]},
     "geoFence": {"version": 2, "circles": [], "polygons": [{"inclusion": true, "version": 1,
                                                               "polygon": [[lat, lon], ...]},
                                                              {"inclusion": false, "version": 1,
                                                               "polygon": [[lat, lon], ...]}]},
     "rallyPoints": {"version": 2, "points": [[lat, lon, alt_rel], ...]}}

The exclusion polygons are the scenario's no-fly zones (:func:`no_fly_fence_polygons`; as
QGroundControl writes them).  Home (seq 0 of our items) is ``plannedHomePosition``, not an item; item *k* of the file is seq *k*.  Floats are
written by :mod:`json` (``repr``, exact float64), NaN params as ``null`` (as QGC does), so reading back a file we
wrote gives identical items.  MAVSDK's ``import_qgroundcontrol_mission`` needs ``geoFence`` and ``rallyPoints``
to exist (checked), so they are always written.

Errors are :class:`MissionFileError` with the file, the line of the offending JSON object and the field.
"""
from __future__ import annotations

import json
import json.decoder
import json.scanner
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from .errors import MissionFileError, read_mission_text
from ebtas_mav.vehicle.commands import FRAME_GLOBAL, NAV_WAYPOINT
from .items import KNOWN_FRAMES, MissionItem, is_known_command
from .qgc_wpl import atomic_write_text

FIRMWARE_TYPES = {"ardupilot": 3, "px4": 12, "generic": 0}
VEHICLE_TYPE_QUADROTOR = 2


@dataclass(frozen=True)
class PlanDocument:
    """What a ``.plan`` file holds: items (seq 0 = home), the geofence polygons (``[(lat, lon), ...]`` each,
    inclusion ones), rally points ``(lat, lon, alt_rel)``, the mission's header values and the exclusion
    polygons (no-fly zones)."""

    items: list[MissionItem]
    fence_polygons: list[list[tuple[float, float]]] = field(default_factory=list)
    rally_points: list[tuple[float, float, float]] = field(default_factory=list)
    cruise_speed_mps: float | None = None
    hover_speed_mps: float | None = None
    firmware_type: int = FIRMWARE_TYPES["ardupilot"]
    fence_exclusions: list[list[tuple[float, float]]] = field(default_factory=list)


# ------------------------------------------------------------------------------------------------ writing
def _json_number(v: float) -> float | None:
    v = float(v)
    if math.isinf(v):
        raise ValueError(f"cannot write an infinite value ({v!r}) into a plan file")
    return None if math.isnan(v) else v


def plan_document_dict(doc: PlanDocument) -> dict[str, Any]:
    home = doc.items[0]
    items = []
    for it in doc.items[1:]:
        items.append({"type": "SimpleItem", "command": int(it.command), "frame": int(it.frame),
                      "autoContinue": bool(it.autocontinue), "doJumpId": int(it.seq),
                      "params": [_json_number(v) for v in
                                 (it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z)]})
    mission: dict[str, Any] = {"version": 2, "firmwareType": int(doc.firmware_type),
                               "vehicleType": VEHICLE_TYPE_QUADROTOR,
                               "plannedHomePosition": [float(home.x), float(home.y), float(home.z)],
                               "items": items}
    if doc.cruise_speed_mps is not None:
        mission["cruiseSpeed"] = float(doc.cruise_speed_mps)
    if doc.hover_speed_mps is not None:
        mission["hoverSpeed"] = float(doc.hover_speed_mps)
    return {
        "fileType": "Plan", "version": 1, "groundStation": "ebtas-mav", "mission": mission,
        "geoFence": {"version": 2, "circles": [],
                     "polygons": [{"inclusion": inclusion, "version": 1,
                                   "polygon": [[float(lat), float(lon)] for lat, lon in poly]}
                                  for inclusion, polys in ((True, doc.fence_polygons), (False, doc.fence_exclusions))
                                  for poly in polys]},
        "rallyPoints": {"version": 2, "points": [[float(a), float(b), float(c)] for a, b, c in doc.rally_points]},
    }


def write_plan_file(items: Sequence[MissionItem], path: str | Path, *,
                    fence_polygons: Sequence[Sequence[tuple[float, float]]] = (),
                    rally_points: Sequence[tuple[float, float, float]] = (),
                    cruise_speed_mps: float | None = None, hover_speed_mps: float | None = None,
                    firmware: str = "ardupilot",
                    exclusion_polygons: Sequence[Sequence[tuple[float, float]]] = ()) -> Path:
    """Write ``items`` (seq 0 = home) as a QGC ``.plan`` file, atomically; ``exclusion_polygons`` (``[(lat, lon),
    ...]`` each, e.g. :func:`no_fly_fence_polygons`) become the geofence's exclusion polygons."""
    if firmware not in FIRMWARE_TYPES:
        raise ValueError(f"unknown firmware {firmware!r} (choose {', '.join(FIRMWARE_TYPES)})")
    if not items or items[0].frame != FRAME_GLOBAL:
        raise ValueError("items[0] must be home (frame 0, AMSL)")
    doc = PlanDocument(list(items), [list(p) for p in fence_polygons], list(rally_points), cruise_speed_mps,
                       hover_speed_mps, FIRMWARE_TYPES[firmware], [list(p) for p in exclusion_polygons])
    return atomic_write_text(Path(path), json.dumps(plan_document_dict(doc), indent=2) + "\n")


# ------------------------------------------------------------------------------------------------ reading
class _Obj(dict):
    """A JSON object that remembers the line it starts on."""

    line: int = 0


class _LineDecoder(json.JSONDecoder):
    """``json`` decoding with the pure-Python scanner, recording each object's starting line."""

    def __init__(self, text: str):
        super().__init__()
        newlines = [i for i, ch in enumerate(text) if ch == "\n"]

        def parse_object(s_and_end, strict, scan_once, object_hook, object_pairs_hook, memo=None):
            s, end = s_and_end
            pairs, new_end = json.decoder.JSONObject(s_and_end, strict, scan_once, None, list, memo)
            obj = _Obj(pairs)
            import bisect

            obj.line = bisect.bisect_left(newlines, end - 1) + 1
            return obj, new_end

        self.parse_object = parse_object
        self.scan_once = json.scanner.py_make_scanner(self)


class _Reader:
    def __init__(self, source: str):
        self.source = source

    def fail(self, obj: Any, where: str, message: str):
        line = getattr(obj, "line", 0)
        at = f"line {line}: " if line else ""
        raise MissionFileError(f"{self.source}: {at}{where}: {message}")

    def get(self, obj: Any, key: str, where: str, kind: type | tuple[type, ...] | None = None) -> Any:
        if not isinstance(obj, dict):
            self.fail(obj, where, f"expected an object, got {type(obj).__name__}")
        if key not in obj:
            self.fail(obj, f"{where}.{key}" if where else key, "missing")
        value = obj[key]
        if kind is not None and (not isinstance(value, kind) or (isinstance(value, bool) and bool not in (
                kind if isinstance(kind, tuple) else (kind,)))):
            self.fail(obj, f"{where}.{key}" if where else key, f"expected {_kind_name(kind)}, got {value!r}")
        return value

    def number(self, obj: Any, value: Any, where: str, allow_null: bool = False) -> float:
        if value is None and allow_null:
            return math.nan
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
            self.fail(obj, where, f"expected a finite number, got {value!r}")
        return float(value)


def _kind_name(kind) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    names = {int: "an integer", float: "a number", str: "a string", list: "an array", dict: "an object",
             bool: "true/false"}
    return " or ".join(names.get(k, k.__name__) for k in kinds)


def parse_plan_document(text: str, source: str = "<plan>") -> PlanDocument:
    try:
        data = _LineDecoder(text).decode(text)
    except json.JSONDecodeError as exc:
        raise MissionFileError(f"{source}: line {exc.lineno}: invalid JSON: {exc.msg}") from None
    r = _Reader(source)
    if not isinstance(data, dict):
        raise MissionFileError(f"{source}: line 1: expected a JSON object, got {type(data).__name__}")
    if data.get("fileType") != "Plan":
        r.fail(data, "fileType", f"expected 'Plan', got {data.get('fileType')!r}")
    mission = r.get(data, "mission", "", dict)
    for key in ("geoFence", "rallyPoints"):
        r.get(data, key, "", dict)
    home_raw = r.get(mission, "plannedHomePosition", "mission", list)
    if len(home_raw) != 3:
        r.fail(mission, "mission.plannedHomePosition", f"expected [lat, lon, alt], got {home_raw!r}")
    lat, lon, alt = (r.number(mission, v, f"mission.plannedHomePosition[{k}]") for k, v in enumerate(home_raw))
    items = [MissionItem(0, FRAME_GLOBAL, NAV_WAYPOINT, 1, 1, 0.0, 0.0, 0.0, 0.0, lat, lon, alt)]
    for k, raw in enumerate(r.get(mission, "items", "mission", list)):
        where = f"mission.items[{k}]"
        kind = r.get(raw, "type", where, str)
        if kind != "SimpleItem":
            r.fail(raw, f"{where}.type", f"only SimpleItem is supported, got {kind!r} (flatten complex items in "
                                         f"QGC first)")
        command = r.get(raw, "command", where, int)
        frame = r.get(raw, "frame", where, int)
        if not is_known_command(command):
            r.fail(raw, f"{where}.command", f"unknown MAV_CMD {command}")
        if frame not in KNOWN_FRAMES:
            r.fail(raw, f"{where}.frame", f"unknown MAV_FRAME {frame}")
        params = r.get(raw, "params", where, list)
        if len(params) != 7:
            r.fail(raw, f"{where}.params", f"{len(params)} values, expected 7 (p1..p4, lat, lon, alt)")
        values = [r.number(raw, v, f"{where}.params[{j}]", allow_null=j < 4) for j, v in enumerate(params)]
        auto = raw.get("autoContinue", True)
        if not isinstance(auto, bool):
            r.fail(raw, f"{where}.autoContinue", f"expected true/false, got {auto!r}")
        items.append(MissionItem(len(items), frame, command, 0, int(auto), *values))
    fence = data["geoFence"]
    polygons, exclusions = [], []
    for k, poly in enumerate(fence.get("polygons", [])):
        pts = r.get(poly, "polygon", f"geoFence.polygons[{k}]", list)
        inclusion = poly.get("inclusion", True)
        if not isinstance(inclusion, bool):
            r.fail(poly, f"geoFence.polygons[{k}].inclusion", f"expected true/false, got {inclusion!r}")
        (polygons if inclusion else exclusions).append([(r.number(poly, p[0], f"geoFence.polygons[{k}].polygon[{j}][0]"),
                          r.number(poly, p[1], f"geoFence.polygons[{k}].polygon[{j}][1]"))
                         if isinstance(p, list) and len(p) == 2 else r.fail(poly, f"geoFence.polygons[{k}]",
                                                                            f"bad vertex {p!r}")
                         for j, p in enumerate(pts)])
    rally = []
    for j, p in enumerate(data["rallyPoints"].get("points", [])):
        if not (isinstance(p, list) and len(p) == 3):
            r.fail(data["rallyPoints"], f"rallyPoints.points[{j}]", f"expected [lat, lon, alt], got {p!r}")
        rally.append(tuple(r.number(data["rallyPoints"], v, f"rallyPoints.points[{j}]") for v in p))

    def optional_speed(key):
        v = mission.get(key)
        return None if v is None else r.number(mission, v, f"mission.{key}")

    firmware = mission.get("firmwareType", FIRMWARE_TYPES["ardupilot"])
    return PlanDocument(items, polygons, rally, optional_speed("cruiseSpeed"), optional_speed("hoverSpeed"),
                        int(firmware) if isinstance(firmware, int) else FIRMWARE_TYPES["ardupilot"], exclusions)


def no_fly_fence_polygons(scenario) -> list[list[tuple[float, float]]]:
    """The scenario's no-fly zones as geofence exclusion polygons ``[(lat, lon), ...]`` (the polygons themselves,
    without the planning margin: what the vehicle must never enter), converted about the scenario's origin."""
    from ebtas_mav.geodesy import horizontal_to_geodetic

    out = []
    for zone in getattr(scenario, "no_fly", ()):
        lat, lon = horizontal_to_geodetic(zone.polygon, scenario.origin)
        out.append([(float(a), float(b)) for a, b in zip(lat, lon)])
    return out


def read_plan_document(path: str | Path) -> PlanDocument:
    """Read a ``.plan`` file with its fence and rally points."""
    return parse_plan_document(read_mission_text(path), str(path))


def read_plan_file(path: str | Path) -> list[MissionItem]:
    """The mission items of a ``.plan`` file, seq 0 = home (from ``plannedHomePosition``)."""
    return read_plan_document(path).items
