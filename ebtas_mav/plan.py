"""The fleet plan: what the planner produces and everything downstream reads (``plan.json``).

A plan is self-contained: it embeds the whole scenario and the parameters, so a plan directory can be exported,
flown and reported on without the scenario file and without solving again.  The JSON is versioned
(:data:`PLAN_VERSION`); :func:`load_plan` rejects other versions and malformed files with a
:class:`~ebtas_mav.errors.PlanFileError` naming the file and the field.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import PlanFileError, ScenarioError
from .params import SystemParams
from .scenario import Origin, Scenario, scenario_from_dict

PLAN_VERSION = 1
ENERGY_KINDS = ("flight", "transmission", "computing", "hover")


@dataclass(frozen=True)
class SegmentPlan:
    """One leg ``from_id -> to_id`` of a UAV's route (MODEL.md, "Trajectory per segment").

    ``q_bits`` were captured at ``from_id`` and must be processed before ``to_id`` is reached.  The leg starts
    after ``hover_s`` of hold time at ``from_id``; ``duration_s`` is the flight time alone.
    ``waypoints`` (n+1, 2) are east/north metres with piece ``i`` flown at constant speed in ``durations[i]`` s.
    """

    from_id: str
    to_id: str
    q_bits: float
    processed_bits: float
    hover_s: float
    duration_s: float
    energy_j: float
    energy_breakdown_j: dict[str, float]
    waypoints: np.ndarray
    durations: np.ndarray
    bits_onboard: np.ndarray
    bits_offloaded: np.ndarray
    airtime_s: np.ndarray
    gbs_ids: tuple[str, ...] = ()

    @property
    def lengths(self) -> np.ndarray:
        """Length of each piece [m]."""
        return np.linalg.norm(np.diff(self.waypoints, axis=0), axis=1)

    @property
    def speeds(self) -> np.ndarray:
        """Commanded speed of each piece [m/s] (length / duration; 0 for a zero-duration piece)."""
        d = self.durations
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(d > 0, self.lengths / np.where(d > 0, d, 1.0), 0.0)

    @property
    def distance_m(self) -> float:
        return float(self.lengths.sum())

    def to_dict(self) -> dict[str, Any]:
        return {
            "from": self.from_id, "to": self.to_id, "duration_s": self.duration_s, "hover_s": self.hover_s,
            "energy_j": self.energy_j, "energy_breakdown_j": dict(self.energy_breakdown_j),
            "q_bits": self.q_bits, "processed_bits": self.processed_bits,
            "waypoints_enu_m": np.asarray(self.waypoints, float).tolist(),
            "durations_s": np.asarray(self.durations, float).tolist(),
            "bits_onboard": np.asarray(self.bits_onboard, float).tolist(),
            "bits_offloaded": np.asarray(self.bits_offloaded, float).tolist(),
            "airtime_s": np.asarray(self.airtime_s, float).tolist(),
            "gbs_ids": list(self.gbs_ids),
        }


@dataclass(frozen=True)
class UavPlan:
    """One UAV's route with its legs and totals (T_i, E_i of P0)."""

    id: str
    route: tuple[str, ...]
    segments: tuple[SegmentPlan, ...]
    time_s: float
    energy_j: float
    energy_breakdown_j: dict[str, float]
    distance_m: float
    straight_distance_m: float
    bits_onboard: float
    bits_offloaded: float

    @property
    def points(self) -> tuple[str, ...]:
        """The cruise points in visit order (route without start and end)."""
        return self.route[1:-1]

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id, "route": list(self.route), "time_s": self.time_s, "energy_j": self.energy_j,
            "energy_breakdown_j": dict(self.energy_breakdown_j), "distance_m": self.distance_m,
            "straight_distance_m": self.straight_distance_m, "bits_onboard": self.bits_onboard,
            "bits_offloaded": self.bits_offloaded, "segments": [s.to_dict() for s in self.segments],
        }


@dataclass(frozen=True)
class FlownLeg:
    """One leg as the vehicle flies the exported mission (``mission_export.flyable``): the flown time between
    its two route nodes, the energy (flight along the flown speeds plus the leg's planned transmission and
    computing), and the bits any scheduler could process along the flown positions before the next point."""

    from_id: str
    to_id: str
    duration_s: float
    energy_j: float
    processable_bits: float
    q_bits: float
    spare_bits: float          #: processable beyond ``q_bits`` (the check ran up to ``(1 + spare) q_bits``)
    ok: bool                   #: the leg's data is processable on the flown track
    #: largest distance of the flown track over the leg from the leg's planned path [m]
    max_deviation_m: float = 0.0
    #: why the speed iteration leaves the leg's flown time off its planned time ("" where it does not):
    #: "v_max" (its commanded speeds are at V_max already), "max_scale" (raised by MAX_SPEED_SCALE already),
    #: "data" (raising it would cost data its flown track must process: frozen)
    not_raised: str = ""
    #: the numeric fields, in the order ``plan.json`` writes them
    NUMBERS = ("duration_s", "energy_j", "processable_bits", "q_bits", "spare_bits")
    #: what the reasons of ``not_raised`` mean (summary.txt)
    NOT_RAISED = {"v_max": "commanded at V_max already", "max_scale": "raised by the largest factor already",
                  "data": "a speed-up would cost data its flown track must process (frozen)"}

    def to_dict(self) -> dict[str, Any]:
        return {"from": self.from_id, "to": self.to_id, **{k: getattr(self, k) for k in self.NUMBERS},
                "ok": self.ok, "max_deviation_m": self.max_deviation_m, "not_raised": self.not_raised}


@dataclass(frozen=True)
class FlownUav:
    """One UAV's flyable figures: ``T_i`` (top of climb to the end node, as flown), ``E_i`` (the legs' sum)."""

    id: str
    time_s: float
    energy_j: float
    legs: tuple[FlownLeg, ...]
    items: int                 #: mission items flown
    flight_s: float            #: top of climb to the last item reached

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "time_s": self.time_s, "energy_j": self.energy_j,
                "legs": [l.to_dict() for l in self.legs], "items": self.items, "flight_s": self.flight_s}


@dataclass(frozen=True)
class FlyableFigures:
    """The figures of the flight the vehicle really flies: the exported missions flown by the navigation
    model of the plan's vehicle (``plan.json`` key ``"flyable"``)."""

    model: str                                  #: the navigation model that flew them
    vehicle: dict[str, Any]                     #: the vehicle profile flown (``VehicleProfile.to_dict()``)
    waypoints: str                              #: the exporter's waypoint kind
    objective: float                            #: P0 of the flown times and energies
    total_energy_j: float
    avg_time_s: float
    uavs: tuple[FlownUav, ...]
    legs_ok: bool                               #: every leg's data is processable on its flown track
    speed_iterations: int                       #: rounds of the plan <-> model speed iteration run
    #: per UAV, the factor each leg's commanded speeds are raised by (what the exported missions command)
    speed_scales: dict[str, tuple[float, ...]] = field(default_factory=dict)
    #: the speed iteration ended because the predicted flight stopped changing (every leg matched or not raisable)
    converged: bool = False
    #: the corridor the export shaped the missions to [m] (None: not shaped)
    corridor_m: float | None = None

    @property
    def max_deviation_m(self) -> float:
        """Largest distance of any UAV's flown track from its planned path [m]."""
        return max((l.max_deviation_m for u in self.uavs for l in u.legs), default=0.0)

    def uav(self, uav_id: str) -> FlownUav:
        for u in self.uavs:
            if u.id == uav_id:
                return u
        raise KeyError(uav_id)

    def to_dict(self) -> dict[str, Any]:
        return {"model": self.model, "vehicle": self.vehicle, "waypoints": self.waypoints,
                "objective": self.objective, "total_energy_j": self.total_energy_j, "avg_time_s": self.avg_time_s,
                "uavs": [u.to_dict() for u in self.uavs], "legs_ok": self.legs_ok,
                "speed_iterations": self.speed_iterations,
                "speed_scales": {k: list(v) for k, v in self.speed_scales.items()},
                "converged": self.converged, "corridor_m": self.corridor_m}


@dataclass(frozen=True)
class FleetPlan:
    """The whole plan: scenario, strategy, per-UAV plans and the P0 objective."""

    strategy: str
    seed: int
    scenario: Scenario
    uavs: tuple[UavPlan, ...]
    objective: float
    version: int = PLAN_VERSION
    info: dict[str, Any] = field(default_factory=dict)
    #: the figures of the flight the vehicle really flies (mission_export.flyable.attach_flyable), or None
    flyable: FlyableFigures | None = None

    @property
    def origin(self) -> Origin:
        return self.scenario.origin

    @property
    def params(self) -> SystemParams:
        return self.scenario.params

    @property
    def avg_time_s(self) -> float:
        return float(np.mean([u.time_s for u in self.uavs])) if self.uavs else 0.0

    @property
    def total_energy_j(self) -> float:
        return float(sum(u.energy_j for u in self.uavs))

    def figures(self, kind: str = "flyable") -> dict[str, tuple[float, float]]:
        """UAV id -> (T_i [s], E_i [J]): ``"flyable"`` — as the vehicle flies the exported mission, where the plan
        has them (else the idealised) — or ``"ideal"``, the point-mass optimum the planner found."""
        if kind not in ("flyable", "ideal"):
            raise ValueError(f"figures: 'flyable' or 'ideal', got {kind!r}")
        if kind == "flyable" and self.flyable:
            return {u.id: (u.time_s, u.energy_j) for u in self.flyable.uavs}
        return {u.id: (u.time_s, u.energy_j) for u in self.uavs}

    def leg_figures(self, uav_id: str, kind: str = "flyable") -> tuple[FlownLeg, ...] | None:
        """The flyable per-leg figures of one UAV, or None where the plan has none."""
        if kind == "flyable" and self.flyable:
            for u in self.flyable.uavs:
                if u.id == uav_id:
                    return u.legs
        return None

    def objective_of(self, kind: str = "flyable") -> float:
        """P0 from :meth:`figures` of that kind."""
        if kind == "flyable" and self.flyable:
            return self.flyable.objective
        return self.objective

    def uav(self, uav_id: str) -> UavPlan:
        for u in self.uavs:
            if u.id == uav_id:
                return u
        raise KeyError(uav_id)

    def to_dict(self) -> dict[str, Any]:
        o = self.origin
        return {
            "version": self.version, "strategy": self.strategy, "seed": self.seed,
            "scenario": self.scenario.to_dict(),
            "origin": {"lat": o.lat, "lon": o.lon, "alt_m": o.alt_m},
            "params": self.params.to_dict(),
            "objective": self.objective, "avg_time_s": self.avg_time_s, "total_energy_j": self.total_energy_j,
            "uavs": [u.to_dict() for u in self.uavs],
            "info": self.info,
            **({"flyable": self.flyable.to_dict()} if self.flyable else {}),
        }


def p0_objective(times_s: list[float] | np.ndarray, energies_j: list[float] | np.ndarray,
                 params: SystemParams) -> float:
    """Fleet objective (P0) with the absolute balance term (MODEL.md, "Fleet objective"):
    ``sum_i (E_i + phi T_i + lambda |T_i - T_avg|)``."""
    t = np.asarray(times_s, dtype=float)
    e = np.asarray(energies_j, dtype=float)
    if t.size == 0:
        return 0.0
    return float(np.sum(e + params.phi_time_weight * t + params.lambda_balance * np.abs(t - t.mean())))


# ------------------------------------------------------------------------------------------- reading
class _Reader:
    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, message: str):
        raise PlanFileError(f"{self.source}: {where}: {message}")

    def get(self, obj: Mapping, key: str, where: str) -> Any:
        if not isinstance(obj, Mapping):
            self.fail(where, f"expected an object, got {type(obj).__name__}")
        if key not in obj:
            self.fail(f"{where}.{key}" if where else key, "missing")
        return obj[key]

    def num(self, obj: Mapping, key: str, where: str) -> float:
        v = self.get(obj, key, where)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            self.fail(f"{where}.{key}" if where else key, f"expected a finite number, got {v!r}")
        return float(v)

    def array(self, obj: Mapping, key: str, where: str, ndim: int, default: Any = None) -> np.ndarray:
        if default is not None and key not in obj:
            return np.asarray(default, dtype=float)
        v = self.get(obj, key, where)
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            self.fail(f"{where}.{key}", "expected an array of numbers")
        if a.size == 0:
            a = a.reshape((0,) * ndim if ndim == 1 else (0, 0))
        if a.ndim != ndim or not np.all(np.isfinite(a)):
            self.fail(f"{where}.{key}", f"expected a finite {ndim}-d array, got shape {a.shape}")
        return a


def plan_from_dict(data: Mapping[str, Any], source: str = "<plan>") -> FleetPlan:
    r = _Reader(source)
    version = r.get(data, "version", "")
    if version != PLAN_VERSION:
        r.fail("version", f"unsupported plan version {version!r} (this ebtas-mav reads {PLAN_VERSION})")
    try:
        scenario = scenario_from_dict(r.get(data, "scenario", ""), f"{source}: scenario")
    except ScenarioError as exc:
        raise PlanFileError(str(exc)) from None
    uavs = []
    raw_uavs = r.get(data, "uavs", "")
    if not isinstance(raw_uavs, list):
        r.fail("uavs", "expected an array")
    for i, u in enumerate(raw_uavs):
        w = f"uavs[{i}]"
        segments = []
        for j, s in enumerate(r.get(u, "segments", w)):
            ws = f"{w}.segments[{j}]"
            wp = r.array(s, "waypoints_enu_m", ws, 2)
            du = r.array(s, "durations_s", ws, 1)
            if wp.shape[1:] != (2,) or len(wp) != len(du) + 1:
                r.fail(f"{ws}.waypoints_enu_m", f"{len(wp)} waypoints do not match {len(du)} durations")
            if np.any(du < 0):
                r.fail(f"{ws}.durations_s", "negative duration")
            segments.append(SegmentPlan(
                from_id=str(r.get(s, "from", ws)), to_id=str(r.get(s, "to", ws)),
                q_bits=r.num(s, "q_bits", ws), processed_bits=r.num(s, "processed_bits", ws),
                hover_s=float(s.get("hover_s", 0.0)), duration_s=r.num(s, "duration_s", ws),
                energy_j=r.num(s, "energy_j", ws),
                energy_breakdown_j={k: float(v) for k, v in dict(s.get("energy_breakdown_j", {})).items()},
                waypoints=wp, durations=du,
                bits_onboard=r.array(s, "bits_onboard", ws, 1, default=np.zeros(len(du))),
                bits_offloaded=r.array(s, "bits_offloaded", ws, 1, default=np.zeros(len(du))),
                airtime_s=r.array(s, "airtime_s", ws, 2, default=np.zeros((len(du), 0))),
                gbs_ids=tuple(str(g) for g in s.get("gbs_ids", ()))))
        route = tuple(str(x) for x in r.get(u, "route", w))
        if len(segments) != max(len(route) - 1, 0):
            r.fail(f"{w}.segments", f"{len(segments)} segments for a route of {len(route)} nodes")
        uavs.append(UavPlan(
            id=str(r.get(u, "id", w)), route=route, segments=tuple(segments), time_s=r.num(u, "time_s", w),
            energy_j=r.num(u, "energy_j", w),
            energy_breakdown_j={k: float(v) for k, v in dict(r.get(u, "energy_breakdown_j", w)).items()},
            distance_m=r.num(u, "distance_m", w), straight_distance_m=float(u.get("straight_distance_m", 0.0)),
            bits_onboard=float(u.get("bits_onboard", 0.0)), bits_offloaded=float(u.get("bits_offloaded", 0.0))))
    return FleetPlan(strategy=str(r.get(data, "strategy", "")), seed=int(data.get("seed", 0)), scenario=scenario,
                     uavs=tuple(uavs), objective=r.num(data, "objective", ""), version=PLAN_VERSION,
                     info=dict(data.get("info", {})),
                     flyable=_flyable_from_dict(r, data["flyable"]) if data.get("flyable") else None)


def _flyable_from_dict(r: _Reader, f: Mapping[str, Any]) -> FlyableFigures:
    uavs = []
    for i, u in enumerate(r.get(f, "uavs", "flyable")):
        w = f"flyable.uavs[{i}]"
        legs = tuple(FlownLeg(
            from_id=str(r.get(l, "from", f"{w}.legs[{j}]")), to_id=str(r.get(l, "to", f"{w}.legs[{j}]")),
            **{k: r.num(l, k, f"{w}.legs[{j}]") for k in FlownLeg.NUMBERS}, ok=bool(r.get(l, "ok", f"{w}.legs[{j}]")),
            max_deviation_m=float(l.get("max_deviation_m", 0.0)), not_raised=str(l.get("not_raised", "")))
            for j, l in enumerate(r.get(u, "legs", w)))
        uavs.append(FlownUav(id=str(r.get(u, "id", w)), time_s=r.num(u, "time_s", w), energy_j=r.num(u, "energy_j", w),
                             legs=legs, items=int(r.num(u, "items", w)), flight_s=r.num(u, "flight_s", w)))
    scales = r.get(f, "speed_scales", "flyable") if "speed_scales" in f else {}
    return FlyableFigures(
        model=str(r.get(f, "model", "flyable")), vehicle=dict(r.get(f, "vehicle", "flyable")),
        waypoints=str(r.get(f, "waypoints", "flyable")), objective=r.num(f, "objective", "flyable"),
        total_energy_j=r.num(f, "total_energy_j", "flyable"), avg_time_s=r.num(f, "avg_time_s", "flyable"),
        uavs=tuple(uavs), legs_ok=bool(r.get(f, "legs_ok", "flyable")),
        speed_iterations=int(r.num(f, "speed_iterations", "flyable")),
        speed_scales={str(k): tuple(float(x) for x in r.array(scales, k, "flyable.speed_scales", 1))
                      for k in scales},
        converged=bool(f.get("converged", False)),
        corridor_m=None if f.get("corridor_m") is None else float(f["corridor_m"]))


def load_plan(path: str | Path) -> FleetPlan:
    """Read a ``plan.json`` (or a plan directory holding one)."""
    path = Path(path)
    if path.is_dir():
        path = path / "plan.json"
    if not path.exists():
        raise PlanFileError(f"{path}: no such plan file")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise PlanFileError(f"{path}: line {exc.lineno}: invalid JSON: {exc.msg}") from None
    return plan_from_dict(data, str(path))


def save_plan(plan: FleetPlan, path: str | Path) -> Path:
    """Write ``plan.json`` atomically (a failed write leaves the previous file intact)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(plan.to_dict(), indent=1) + "\n", encoding="utf-8")
    tmp.replace(path)
    return path


def flight_part(energy_j: float, breakdown: Mapping[str, float] | None) -> float:
    """The propulsion part of a planned energy: flight + hover of its breakdown (all of it without one); the rest
    is transmission and computing."""
    if not breakdown:
        return float(energy_j)
    return float(breakdown.get("flight", 0.0) + breakdown.get("hover", 0.0))
