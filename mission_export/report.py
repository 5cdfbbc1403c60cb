"""The flight report: each UAV and each leg, flown against planned, with a pass/fail per check.

Everything flown is measured from the tlog (:func:`mission_export.telemetry.read_flight_log`), on the vehicle's
clock, independently of what the vehicle says about itself where possible:

* **Mission window** (DESIGN.md notes; the plan's ``time_s``): from reaching the flight altitude over the start
  point (height above home >= ``h_uav_m - altitude_tol_m``) to arriving over the end point.  Take-off (arming to
  the window) and landing (window to touchdown) are reported separately.
* **Arrival at a route node**: the first pass of the flown track (linearly interpolated between telemetry samples)
  within ``reach_m`` of the node, at its closest approach.  Cruise points are searched in the planned order, so
  ``points_reached`` counts the points visited in order.
  Leg boundaries come from the track alone, never from the vehicle's reached-item seqs (ArduCopter's
  MISSION_ITEM_REACHED sometimes names the DO item after a waypoint).
* **Energy** — the source depends on the vehicle, and the report names it (:attr:`UavReport.sources`):

  - ``mock meter``: the mock's ``BATTERY_STATUS.energy_consumed`` (100 J resolution; the mock meters our own
    propulsion, transmission and computing model) interpolated at the window ends; the vehicle's exact
    ``E_mission`` (``NAMED_VALUE_FLOAT``) is a cross-check.  Used whenever the tlog has the mock's streams.
  - ``propulsion model on flown track``: any other vehicle (a real autopilot streams none of the mock's values):
    MODEL.md eq. 7 at the flown horizontal ground speed plus the climb term ``W max(v_up, 0)`` (as the mock
    meters it; hover is eq. 7 at 0 m/s, nothing on the ground), integrated over the track samples.  It is
    compared with the plan's *flight* energy; transmission and computing (a fraction of a percent) depend on a
    data schedule nobody measured.
  - ``vehicle battery (its own model)``: ``BATTERY_STATUS`` energy (or ``current x voltage`` integrated) of a
    real vehicle — its own motor and battery model (ArduCopter SITL's is about 4x ours), shown beside the other
    figures and never compared with the plan.
  The model figure is computed for the mock too, as a cross-check of the meter.
* **Data per leg**: ``q_bits`` captured at ``from`` must be processed before ``to`` is reached (MODEL.md, latency
  rule).  With the mock's streams (``mock stream``) the amount comes from the vehicle's ``leg_proc`` event at the
  arrival (or, if that frame was lost or the vehicle's arrival differs from ours, from the cumulative
  ``proc_mbit`` at our arrival time, oldest point first), cross-checked by recomputing eq. 3 along the flown
  track: the vehicle's ``link_mbps`` must match the rate to its serving GBS at the flown position, and no leg may
  process more than the best schedule along the flown track (:func:`achievable_bits`) or the on-board CPU plus
  the channel can carry along it, ``int (f_U/C_U + R_best(q(t))) dt`` (TDMA: one GBS at a time; causality, eq. 4:
  a GBS processes only what it received — several GBSs may work in parallel, so the GBS CPU cap does not bound
  the sum).  Without them (``best schedule along flown track``) the amount *is* :func:`achievable_bits`: a leg is
  late only where the flown positions and times could not carry its data before the next point
  (``data late: track``).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ebtas_mav.params import SystemParams
from ebtas_mav.physics.channel import rate_per_gbs
from ebtas_mav.plan import FleetPlan, UavPlan, flight_part
from ebtas_mav.vehicle.track import (achievable_bits, altitude_time, flight_energy_j, node_times,
                                     processing_capacity_bits)

from .telemetry import FlightLog, Series, TelemetryError, read_flight_log

MBIT = 1.0e6
REPORT_FILE = "report.json"
PLOT_FILE = "report.png"
#: MAV_LANDED_STATE_ON_GROUND
ON_GROUND = 1

#: NAMED_VALUE_FLOAT streams only the mock sends: energy meter, data model (sitl_mock.energy.NAMED_VALUES).
MOCK_ENERGY_STREAMS = ("E_total", "E_mission", "E_flight", "E_msn_fly", "T_mission")
MOCK_DATA_STREAMS = ("proc_mbit", "leg_idx", "leg_proc", "link_mbps")

#: Where each figure came from (the report prints these words).
TIME_TRACK = "flown track ({source}): closest approach to each route node"
ENERGY_MOCK = "mock meter"
ENERGY_MODEL = "propulsion model on flown track"
ENERGY_BATTERY = "vehicle battery (its own model)"
DATA_MOCK = "mock stream"
DATA_BEST = "best schedule along flown track"
#: LegReport.data_source of a leg whose amount is the best schedule's
LEG_DATA_BEST = "best schedule"


@dataclass(frozen=True)
class Tolerances:
    """Pass/fail limits of the report's checks (a flight within 5 % of the plan's time and energy passes)."""

    time_rel: float = 0.05          #: |flown - planned| / planned mission time
    energy_rel: float = 0.05        #: |flown - planned| / planned mission energy
    reach_m: float = 5.0            #: a node counts as reached within this horizontal distance [m]
    altitude_tol_m: float = 0.5     #: "at flight altitude" = height >= h_uav_m - this [m]
    data_rel: float = 1e-4          #: processed >= q (1 - data_rel) (float32 telemetry of Mbit values)
    rate_rel: float = 0.02          #: median |reported - recomputed| / recomputed link rate
    capacity_rel: float = 0.01      #: processed <= recomputed capacity (1 + this): the integral of sampled telemetry
    event_time_s: float = 0.5       #: a leg event counts if it is this close to our arrival time [s]
    energy_telemetry_j: float = 100.0  #: last BATTERY_STATUS (hJ: 50 J rounding) vs exact E_total then [J]


@dataclass
class Check:
    name: str
    ok: bool
    value: float | None = None
    limit: float | None = None
    detail: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "ok": self.ok, "value": self.value, "limit": self.limit, "detail": self.detail}


@dataclass
class LegReport:
    from_id: str
    to_id: str
    q_bits: float
    processed_bits: float | None
    planned_time_s: float
    flown_time_s: float | None
    planned_energy_j: float
    flown_energy_j: float | None
    reached: bool
    data_source: str = ""               #: "leg_proc", "proc_mbit", "none" or "" (no data on this leg)
    capacity_bits: float | None = None  #: upper bound along the flown track, int (f_U/C_U + R_best) dt
    achievable_bits: float | None = None  #: what an ideal scheduler could process on the flown track (LP)
    rate_error_rel: float | None = None  #: median relative error of the reported link rate
    rate_samples: int = 0
    ok: bool = False
    status: str = "not flown"           #: "ok", "data late: scheduling|track", "inconsistent", "not flown"
    planned_flight_energy_j: float | None = None  #: the propulsion part of planned_energy_j (flight + hover)
    model_energy_j: float | None = None   #: propulsion model on the flown track over the leg [J]
    vehicle_battery_j: float | None = None  #: the vehicle's own BATTERY_STATUS energy over the leg [J]
    time_s: tuple[float, float] | None = None  #: (start, end) of the leg on the vehicle clock [s since boot]

    def to_dict(self) -> dict[str, Any]:
        return {"from": self.from_id, "to": self.to_id, "q_bits": self.q_bits, "processed_bits": self.processed_bits,
                "ok": self.ok, "status": self.status, "reached": self.reached,
                "planned_time_s": self.planned_time_s, "flown_time_s": self.flown_time_s,
                "planned_energy_j": self.planned_energy_j, "flown_energy_j": self.flown_energy_j,
                "planned_flight_energy_j": self.planned_flight_energy_j, "model_energy_j": self.model_energy_j,
                "vehicle_battery_j": self.vehicle_battery_j,
                "start_s": None if self.time_s is None else self.time_s[0],
                "end_s": None if self.time_s is None else self.time_s[1],
                "data_source": self.data_source, "capacity_bits": self.capacity_bits,
                "achievable_bits": self.achievable_bits,
                "rate_error_rel": self.rate_error_rel, "rate_samples": self.rate_samples}


@dataclass
class UavReport:
    id: str
    status: str
    planned_time_s: float
    planned_energy_j: float
    points_planned: int
    flown_time_s: float | None = None
    flown_energy_j: float | None = None
    points_reached: int = 0
    vehicle_time_s: float | None = None     #: the vehicle's own T_mission
    vehicle_energy_j: float | None = None   #: the vehicle's own exact E_mission
    battery_final_j: float | None = None    #: last BATTERY_STATUS energy_consumed [J]
    exact_final_j: float | None = None      #: the exact E_total stream at that sample's time [J]
    planned_flight_energy_j: float | None = None  #: propulsion part of the plan (flight + hover) [J]
    energy_compared_j: float | None = None  #: the planned figure flown_energy_j is compared with [J]
    model_energy_j: float | None = None     #: propulsion model on the flown track, mission window [J]
    vehicle_battery_j: float | None = None  #: the vehicle's own BATTERY_STATUS energy, mission window [J]
    window_s: tuple[float, float] | None = None  #: mission window on the vehicle clock [s since boot]
    battery_j: float | None = None          #: usable battery of the plan's vehicle profile (battery_wh) [J]
    used_at_landing_j: float | None = None  #: energy drawn from lift-off to touchdown (or the last sample) [J]
    reserve_j: float | None = None          #: battery_j - used_at_landing_j: the reserve at landing [J]
    #: where each figure came from: "time", "energy", "data", "battery" (see the module docstring)
    sources: dict[str, str] = field(default_factory=dict)
    takeoff: dict[str, float | None] = field(default_factory=dict)
    landing: dict[str, float | None] = field(default_factory=dict)
    legs: list[LegReport] = field(default_factory=list)
    checks: list[Check] = field(default_factory=list)
    error: str | None = None
    tlog: str = ""
    messages: int = 0
    link_loss: float | None = None
    speedup: float | None = None            #: vehicle seconds per wall second over the tlog (a mock's, as run)

    @property
    def ok(self) -> bool:
        return bool(self.checks) and all(c.ok for c in self.checks)

    @property
    def failed_checks(self) -> list[Check]:
        return [c for c in self.checks if not c.ok]

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "status": self.status, "ok": self.ok, "error": self.error,
                "planned_time_s": self.planned_time_s, "flown_time_s": self.flown_time_s,
                "planned_energy_j": self.planned_energy_j, "flown_energy_j": self.flown_energy_j,
                "vehicle_time_s": self.vehicle_time_s, "vehicle_energy_j": self.vehicle_energy_j,
                "battery_final_j": self.battery_final_j, "exact_final_j": self.exact_final_j,
                "planned_flight_energy_j": self.planned_flight_energy_j,
                "energy_compared_j": self.energy_compared_j, "model_energy_j": self.model_energy_j,
                "vehicle_battery_j": self.vehicle_battery_j, "sources": self.sources,
                "battery_j": self.battery_j, "used_at_landing_j": self.used_at_landing_j,
                "reserve_j": self.reserve_j,
                "window_s": None if self.window_s is None else list(self.window_s),
                "points_reached": self.points_reached, "points_planned": self.points_planned,
                "takeoff": self.takeoff, "landing": self.landing, "tlog": self.tlog, "messages": self.messages,
                "link_loss": self.link_loss, "speedup": self.speedup,
                "checks": [c.to_dict() for c in self.checks], "legs": [leg.to_dict() for leg in self.legs]}


@dataclass
class FlightReport:
    plan_strategy: str
    uavs: list[UavReport]
    tolerances: Tolerances

    @property
    def ok(self) -> bool:
        return bool(self.uavs) and all(u.ok for u in self.uavs)

    def to_dict(self) -> dict[str, Any]:
        from dataclasses import asdict

        return {"ok": self.ok, "strategy": self.plan_strategy, "tolerances": asdict(self.tolerances),
                "uavs": [u.to_dict() for u in self.uavs]}

    def uav(self, uav_id: str) -> UavReport:
        for u in self.uavs:
            if u.id == uav_id:
                return u
        raise KeyError(uav_id)


# ------------------------------------------------------------------------------------------- geometry
def _energy_between(energy: Series, t0: float | None, t1: float | None) -> float | None:
    if t0 is None or t1 is None or len(energy) == 0:
        return None
    return float(energy.at(t1) - energy.at(t0))


# ------------------------------------------------------------------------------------------- energy sources
def has_mock_energy(log: FlightLog) -> bool:
    """Whether the tlog carries the mock's streams, so its BATTERY_STATUS is the mock's meter of our model."""
    return any(len(log.named.get(name, ())) for name in MOCK_ENERGY_STREAMS + MOCK_DATA_STREAMS)


def has_mock_data(log: FlightLog) -> bool:
    """Whether the tlog carries the mock's data model (processed bits, leg events, link rate)."""
    return any(len(log.named.get(name, ())) for name in MOCK_DATA_STREAMS)


def model_energy(log: FlightLog, params: SystemParams) -> Series:
    """Cumulative propulsion-model energy along the flown track [J] (:func:`ebtas_mav.vehicle.track
    .flight_energy_j`: eq. 7 at the flown ground speed plus climb)."""
    return Series(np.asarray(log.t_s, float), flight_energy_j(log, params))


def vehicle_battery(log: FlightLog) -> tuple[Series, str]:
    """The vehicle's own cumulative battery energy [J] and what it came from: ``BATTERY_STATUS.energy_consumed``,
    else ``current x voltage`` integrated (trapezoid); empty when the log has neither."""
    if len(log.energy):
        return log.energy, "BATTERY_STATUS energy_consumed"
    pw = log.battery_power
    if len(pw) >= 2:
        e = np.concatenate([[0.0], np.cumsum(0.5 * (pw.value[1:] + pw.value[:-1]) * np.diff(pw.t_s))])
        return Series(pw.t_s, e), "BATTERY_STATUS current x voltage, integrated"
    return Series(np.zeros(0), np.zeros(0)), ""


PLAN_FLYABLE = "flyable: the exported mission as the navigation model flies it (plan.json 'flyable')"
PLAN_IDEAL = "idealised: the planner's point-mass optimum (the plan has no flyable figures)"


def planned_figures(plan: FleetPlan, uav_plan: UavPlan) -> dict[str, Any]:
    """What a flight is compared with: the plan's flyable figures where it has them, else the
    idealised optimum.  ``time_s``, ``energy_j``, ``flight_energy_j`` (the propulsion part) for the UAV and per
    leg, and the ``source``."""
    flyable = plan.leg_figures(uav_plan.id)
    segments = uav_plan.segments
    if flyable is not None and len(flyable) == len(segments):
        legs = []
        for s, leg in zip(segments, flyable):
            other = s.energy_j - flight_part(s.energy_j, s.energy_breakdown_j)  # transmission + computing
            legs.append({"time_s": leg.duration_s, "energy_j": leg.energy_j, "flight_energy_j": leg.energy_j - other})
        time_s, energy_j = plan.figures("flyable")[uav_plan.id]
        return {"time_s": time_s, "energy_j": energy_j, "flight_energy_j": sum(l["flight_energy_j"] for l in legs),
                "legs": legs, "source": PLAN_FLYABLE}
    legs = [{"time_s": s.hover_s + s.duration_s, "energy_j": s.energy_j,
             "flight_energy_j": flight_part(s.energy_j, s.energy_breakdown_j)} for s in segments]
    return {"time_s": uav_plan.time_s, "energy_j": uav_plan.energy_j,
            "flight_energy_j": flight_part(uav_plan.energy_j, uav_plan.energy_breakdown_j), "legs": legs,
            "source": PLAN_IDEAL}


def _landing_time(log: FlightLog, after_s: float, ground_m: float = 0.1) -> float | None:
    """Touch-down after ``after_s``: the first track sample at or below ``ground_m`` height; without one, the first
    ``ON_GROUND`` landed state or disarmed heartbeat (coarser streams)."""
    idx = np.nonzero((log.t_s > after_s) & (log.up_m <= ground_m))[0]
    if len(idx):
        return float(log.t_s[idx[0]])
    ls = log.landed_state
    idx = np.nonzero((ls.t_s > after_s) & (ls.value == ON_GROUND))[0]
    if len(idx):
        return float(ls.t_s[idx[0]])
    arm = log.armed
    idx = np.nonzero((arm.t_s > after_s) & (arm.value == 0))[0]
    return float(arm.t_s[idx[0]]) if len(idx) else None


# ------------------------------------------------------------------------------------------- data checks
def _leg_events(log: FlightLog) -> dict[int, tuple[float, float]]:
    """``leg_idx`` -> (event time, ``leg_proc`` [bit]) of the vehicle's leg events (paired by time)."""
    idx, proc = log.named.get("leg_idx"), log.named.get("leg_proc")
    out: dict[int, tuple[float, float]] = {}
    if idx is None or proc is None or len(proc) == 0:
        return out
    for t, k in zip(idx.t_s, idx.value):
        j = int(np.argmin(np.abs(proc.t_s - t)))
        if abs(proc.t_s[j] - t) <= 1e-6:
            out.setdefault(int(round(k)), (float(t), float(proc.value[j]) * MBIT))
    return out


def _processed_from_total(log: FlightLog, q_bits: float, captured_before_bits: float,
                          t_arrive: float) -> float | None:
    """Bits of this point processed by ``t_arrive`` from the cumulative ``proc_mbit`` stream: the vehicle works
    oldest point first, so this point's share is ``clamp(processed(t) - data captured before it, 0, Q)``."""
    total = log.named.get("proc_mbit")
    if total is None or len(total) == 0 or t_arrive > total.t_s[-1] + 1e-9:
        return None
    done = float(total.at(t_arrive)) * MBIT
    return float(min(q_bits, max(0.0, done - captured_before_bits)))


def _rate_check(plan: FleetPlan, log: FlightLog, t0: float, t1: float) -> tuple[float | None, int]:
    """Median relative difference between the reported link rate and eq. 3 recomputed at the flown position."""
    rate, gbs = log.named.get("link_mbps"), log.named.get("gbs_id")
    if rate is None or gbs is None or len(rate) == 0:
        return None, 0
    sel = np.nonzero((rate.t_s >= t0) & (rate.t_s <= t1) & (rate.value > 0))[0]
    if len(sel) == 0:
        return None, 0
    ts = rate.t_s[sel]
    g = np.array([gbs.value[int(np.argmin(np.abs(gbs.t_s - t)))] for t in ts]).round().astype(int)
    keep = (g >= 0) & (g < len(plan.scenario.gbs))
    if not np.any(keep):
        return None, 0
    ts, g, reported = ts[keep], g[keep], rate.value[sel][keep] * MBIT
    pos = log.position_at(ts)
    per_gbs = rate_per_gbs(pos, plan.scenario.gbs_xy, plan.params)
    expected = per_gbs[np.arange(len(ts)), g]
    err = np.abs(reported - expected) / np.maximum(expected, 1.0)
    return float(np.median(err)), int(len(ts))


# ------------------------------------------------------------------------------------------- per UAV
def uav_report(plan: FleetPlan, uav_plan: UavPlan, log: FlightLog | None, tol: Tolerances,
               status: str | None = None, error: str | None = None) -> UavReport:
    """Compare one UAV's flown log with its plan (see the module docstring for every definition)."""
    scenario = plan.scenario
    planned = planned_figures(plan, uav_plan)
    rep = UavReport(id=uav_plan.id, status=status or "incomplete", planned_time_s=planned["time_s"],
                    planned_energy_j=planned["energy_j"], points_planned=len(uav_plan.points), error=error)
    legs = [LegReport(s.from_id, s.to_id, s.q_bits, None, leg["time_s"], None, leg["energy_j"], None, False,
                      planned_flight_energy_j=leg["flight_energy_j"])
            for s, leg in zip(uav_plan.segments, planned["legs"])]
    rep.legs = legs
    rep.planned_flight_energy_j = planned["flight_energy_j"]
    if log is None or len(log.t_s) < 2:
        rep.checks.append(Check("telemetry", False, detail=error or "no position telemetry in the tlog"))
        _mark_unflown(rep, 0)
        return rep
    rep.tlog, rep.messages = str(log.path), log.message_count
    mock_energy, mock_data = has_mock_energy(log), has_mock_data(log)
    model = model_energy(log, plan.params)
    battery, battery_from = vehicle_battery(log)
    energy = log.energy if mock_energy else model     # the figure compared with the plan
    rep.energy_compared_j = rep.planned_energy_j if mock_energy else rep.planned_flight_energy_j
    rep.sources = _sources(planned["source"], log, mock_energy, mock_data, battery_from)
    times = node_times(log, plan, uav_plan, tol.reach_m, tol.altitude_tol_m)
    reached_nodes = sum(t is not None for t in times[1:])
    rep.points_reached = min(reached_nodes, len(uav_plan.points))
    _mission_figures(rep, log, times, energy, model, battery, scenario.vehicle)
    events = _leg_events(log)
    captured_before = 0.0
    for k, (leg, seg) in enumerate(zip(legs, uav_plan.segments)):
        t0, t1 = times[k], times[k + 1]
        if t0 is None or t1 is None:
            _mark_unflown(rep, k)
            break
        leg.reached = True
        leg.time_s = (t0, t1)
        leg.flown_time_s = t1 - t0
        leg.flown_energy_j = _energy_between(energy, t0, t1)
        leg.model_energy_j = _energy_between(model, t0, t1)
        leg.vehicle_battery_j = _energy_between(battery, t0, t1)
        if seg.q_bits <= 0:
            leg.processed_bits, leg.data_source = 0.0, ""
        elif not mock_data:  # a vehicle without the mock's data model: what the best schedule could do here
            leg.capacity_bits = processing_capacity_bits(plan, log, t0, t1)
            leg.achievable_bits = achievable_bits(plan, log, t0, t1, seg.q_bits)
            leg.processed_bits, leg.data_source = leg.achievable_bits, LEG_DATA_BEST
        else:
            _mock_leg_data(leg, seg, plan, log, events, captured_before, tol)
            captured_before += seg.q_bits
        _judge_leg(leg, seg.q_bits, tol)
    rep.checks = _uav_checks(rep, tol)
    if rep.reserve_j is not None:
        rep.checks.append(reserve_check(rep, scenario.vehicle.reserve_fraction))
    if getattr(scenario, "no_fly", ()):
        rep.checks.append(no_fly_check(scenario, log, uav_plan.id, rep.window_s))
    return rep


def _sources(plan_source: str, log: FlightLog, mock_energy: bool, mock_data: bool, battery_from: str) -> dict:
    """Where each figure of a UAV's report comes from, in words."""
    return {
        "plan": plan_source,
        "time": TIME_TRACK.format(source=log.position_source),
        "energy": (f"{ENERGY_MOCK} (the mock's BATTERY_STATUS), compared with the plan's total energy" if mock_energy
                   else f"{ENERGY_MODEL} (eq. 7 at the flown ground speed + climb), compared with the plan's "
                        "flight energy (transmission and computing not measured)"),
        "data": f"{DATA_MOCK} (leg_proc / proc_mbit)" if mock_data else
                f"{DATA_BEST} (LP over the flown positions and times)",
        "battery": ("" if not battery_from else
                    f"{ENERGY_MOCK} ({battery_from})" if mock_energy else
                    f"{ENERGY_BATTERY}: {battery_from}; not compared with the plan"),
    }


def _mission_figures(rep: UavReport, log: FlightLog, times: list, energy: Series, model: Series, battery: Series,
                     vehicle: Any) -> None:
    """The mission window's time and energy, the vehicle's own figures, take-off, landing and the reserve."""
    t_start, t_end = times[0], times[-1]
    if t_start is not None and t_end is not None:
        rep.window_s = (t_start, t_end)
        rep.flown_time_s = t_end - t_start
        rep.flown_energy_j = _energy_between(energy, t_start, t_end)
        rep.model_energy_j = _energy_between(model, t_start, t_end)
        rep.vehicle_battery_j = _energy_between(battery, t_start, t_end)
    if "T_mission" in log.named and len(log.named["T_mission"]):
        rep.vehicle_time_s = float(log.named["T_mission"].value[-1])
    if "E_mission" in log.named and len(log.named["E_mission"]):
        rep.vehicle_energy_j = float(log.named["E_mission"].value[-1])
    if len(log.energy) and "E_total" in log.named and len(log.named["E_total"]):
        # the last battery sample against the exact total at the same vehicle time
        rep.battery_final_j = float(log.energy.value[-1])
        rep.exact_final_j = float(log.named["E_total"].at(log.energy.t_s[-1]))
    t_arm = _lift_off_time(log, t_start)
    rep.takeoff = {"time_s": None if t_arm is None or t_start is None else t_start - t_arm,
                   "energy_j": _energy_between(energy, t_arm, t_start)}
    t_land = _landing_time(log, t_end) if t_end is not None else None
    rep.landing = {"time_s": None if t_land is None else t_land - t_end,
                   "energy_j": _energy_between(energy, t_end, t_land)}
    battery_reserve(rep, vehicle, energy, t_arm, t_land)


def _mock_leg_data(leg: LegReport, seg: Any, plan: FleetPlan, log: FlightLog, events: dict, captured_before: float,
                   tol: Tolerances) -> None:
    """A leg's data on the mock: its own leg event at the arrival (else the processed total), the ceilings an
    ideal schedule gives on the flown track, and the check of its reported link rate."""
    scenario = plan.scenario
    t0, t1 = leg.time_s
    idx = scenario.point_index(seg.from_id) if seg.from_id in scenario.point_ids else None
    event = events.get(idx) if idx is not None else None
    if event is not None and abs(event[0] - t1) <= tol.event_time_s:
        leg.processed_bits, leg.data_source = event[1], "leg_proc"
    else:  # no event, or the vehicle's arrival is not ours (its final waypoint short of the end point)
        leg.processed_bits = _processed_from_total(log, seg.q_bits, captured_before, t1)
        leg.data_source = "proc_mbit" if leg.processed_bits is not None else "none"
    leg.capacity_bits = processing_capacity_bits(plan, log, t0, t1)
    leg.achievable_bits = achievable_bits(plan, log, t0, t1, seg.q_bits)
    leg.rate_error_rel, leg.rate_samples = _rate_check(plan, log, t0, t1)


def _judge_leg(leg: LegReport, q_bits: float, tol: Tolerances) -> None:
    """A flown leg's verdict: its data in time and consistent with what the flown track allows."""
    data_ok = leg.processed_bits is not None and leg.processed_bits >= q_bits * (1 - tol.data_rel)
    ceiling = leg.achievable_bits if leg.achievable_bits is not None else leg.capacity_bits
    consistent = (ceiling is None or leg.processed_bits is None or not np.isfinite(ceiling)
                  or leg.processed_bits <= ceiling * (1 + tol.capacity_rel))
    consistent &= leg.rate_error_rel is None or leg.rate_error_rel <= tol.rate_rel
    leg.ok = data_ok and consistent
    if leg.ok:
        leg.status = "ok"
    elif leg.data_source == LEG_DATA_BEST and not np.isfinite(leg.processed_bits):
        leg.status = "data unknown: the best-schedule LP failed"
    elif not consistent:
        leg.status = "inconsistent"
    elif leg.achievable_bits is not None and leg.achievable_bits >= q_bits * (1 - tol.data_rel):
        leg.status = "data late: scheduling"   # an ideal scheduler could have done it on this track
    else:
        leg.status = "data late: track"        # not possible on the track and timing flown


def no_fly_check(scenario, log: FlightLog, uav_id: str, window_s: tuple[float, float] | None = None) -> Check:
    """"no-fly zones kept out": fails when a flown track sample (any height, take-off and landing included) is
    inside a zone's polygon (what the vehicle's exclusion fence holds; the planning margin is not a breach),
    naming the UAV, each zone entered, when (vehicle clock, and into the mission window) and how deep.  The
    detail of a pass gives the closest approach to a zone."""
    import shapely

    xy = log.xy
    breaches, closest = [], None
    for zone in scenario.no_fly:
        poly = zone.shape()
        inside = shapely.contains_xy(poly, xy[:, 0], xy[:, 1])
        if inside.any():
            k = int(np.argmax(inside))
            t = float(log.t_s[k])
            depth = float(np.max(shapely.distance(poly.exterior, shapely.points(xy[inside]))))
            into = f", {t - window_s[0]:.1f} s into the mission" if window_s is not None else ""
            breaches.append(f"UAV {uav_id} inside no-fly zone {zone.id!r} at t = {t:.1f} s{into} "
                            f"({int(inside.sum())} samples, up to {depth:.1f} m deep)")
        else:
            d = float(np.min(shapely.distance(poly, shapely.points(xy))))
            if closest is None or d < closest[0]:
                closest = (d, zone.id, zone.margin_m)
    if breaches:
        return Check("no-fly zones kept out", False, float(len(breaches)), 0.0, "; ".join(breaches))
    detail = (f"track outside {len(scenario.no_fly)} zone(s); closest {closest[0]:.1f} m from zone {closest[1]!r} "
              f"(margin {closest[2]:g} m)") if closest else ""
    return Check("no-fly zones kept out", True, 0.0, 0.0, detail)


def battery_reserve(rep: UavReport, vehicle, energy: Series, t_lift: float | None, t_land: float | None) -> None:
    """The reserve at landing: the vehicle profile's battery less the energy the flight drew from
    lift-off (else the first sample) to touchdown (else the last sample) — the same energy figure the report
    compares with the plan (the mock's meter, or the propulsion model on the flown track), take-off and landing
    included."""
    if len(energy) == 0 or vehicle is None:
        return
    t0 = t_lift if t_lift is not None else float(energy.t_s[0])
    t1 = t_land if t_land is not None else float(energy.t_s[-1])
    rep.battery_j = float(vehicle.battery_j)
    rep.used_at_landing_j = _energy_between(energy, t0, t1)
    rep.reserve_j = rep.battery_j - rep.used_at_landing_j


def reserve_check(rep: UavReport, reserve_fraction: float) -> Check:
    """"battery not exhausted at landing": fails when the flight drew more than the battery holds; the detail
    says the reserve left against the one the plan kept (``reserve_fraction``)."""
    share = rep.reserve_j / rep.battery_j
    note = "above" if share >= reserve_fraction else "BELOW"
    return Check("battery not exhausted at landing", rep.reserve_j >= 0, rep.reserve_j, 0.0,
                 f"reserve {rep.reserve_j / 1e3:.1f} kJ ({100 * share:.1f} %) of {rep.battery_j / 1e3:.1f} kJ at "
                 f"touchdown, {note} the {100 * reserve_fraction:g} % the plan keeps")


def _lift_off_time(log: FlightLog, before_s: float | None, ground_m: float = 0.1) -> float | None:
    """Last time at or below ``ground_m`` height before ``before_s`` (the take-off climb starts there)."""
    if before_s is None:
        return None
    idx = np.nonzero((log.t_s <= before_s) & (log.up_m <= ground_m))[0]
    return float(log.t_s[idx[-1]]) if len(idx) else None


def _mark_unflown(rep: UavReport, first_leg: int) -> None:
    for leg in rep.legs[first_leg:]:
        leg.reached, leg.ok, leg.status = False, False, "not flown"


def _fmt_j(v: float | None) -> str:
    return "-" if v is None else f"{v:.0f} J"


def _rel(flown: float | None, planned: float) -> float | None:
    if flown is None:
        return None
    return abs(flown - planned) / planned if planned > 0 else (0.0 if flown == 0 else float("inf"))


def _uav_checks(rep: UavReport, tol: Tolerances) -> list[Check]:
    checks = [Check("flight completed", rep.status == "completed", detail=rep.error or rep.status)]
    checks.append(Check("cruise points reached", rep.points_reached == rep.points_planned
                        and all(leg.reached for leg in rep.legs),
                        rep.points_reached, rep.points_planned,
                        "" if all(leg.reached for leg in rep.legs) else
                        "not flown: " + ", ".join(f"{l.from_id}->{l.to_id}" for l in rep.legs if not l.reached)))
    dt = _rel(rep.flown_time_s, rep.planned_time_s)
    checks.append(Check("mission time within tolerance", dt is not None and dt <= tol.time_rel, dt, tol.time_rel,
                        f"flown {rep.flown_time_s} s, planned {rep.planned_time_s:.1f} s"))
    planned_e = rep.energy_compared_j if rep.energy_compared_j is not None else rep.planned_energy_j
    de = _rel(rep.flown_energy_j, planned_e)
    source = rep.sources.get("energy", "").split(" (")[0] or "flown"
    detail = f"{source} {_fmt_j(rep.flown_energy_j)}, planned {planned_e:.0f} J"
    if rep.vehicle_battery_j is not None and not source.startswith(ENERGY_MOCK):
        detail += f" (vehicle battery, its own model, not compared: {rep.vehicle_battery_j:.0f} J)"
    checks.append(Check("mission energy within tolerance", de is not None and de <= tol.energy_rel, de,
                        tol.energy_rel, detail))
    late = [l for l in rep.legs if l.reached and not l.ok]  # noqa: E741
    checks.append(Check("data processed before the next point", not late and all(l.reached for l in rep.legs),
                        detail=", ".join(f"{l.from_id}->{l.to_id}: {l.status}" for l in late)))
    if rep.battery_final_j is not None and rep.exact_final_j is not None:
        diff = abs(rep.battery_final_j - rep.exact_final_j)
        checks.append(Check("battery agrees with the vehicle's exact energy", diff <= tol.energy_telemetry_j, diff,
                            tol.energy_telemetry_j, f"last BATTERY_STATUS {rep.battery_final_j:.0f} J, E_total "
                                                    f"{rep.exact_final_j:.0f} J at that time"))
    return checks


# ------------------------------------------------------------------------------------------- fleet
def infer_status(log: FlightLog | None) -> str:
    """Status of a flight seen from its log alone: completed when it flew (armed, in the air) and landed/disarmed."""
    if log is None or len(log.armed) == 0:
        return "no telemetry"
    armed_idx = np.nonzero(log.armed.value == 1)[0]
    if len(armed_idx) == 0:
        return "never armed"
    t_arm = log.armed.t_s[armed_idx[0]]
    if _landing_time(log, t_arm) is not None and len(log.up_m) and log.up_m.max() > 1.0:
        return "completed"
    return "incomplete"


def build_report(plan: FleetPlan, flight_dir: str | Path, outcomes: Sequence[Any] | None = None,
                 tol: Tolerances = Tolerances()) -> tuple[FlightReport, dict[str, FlightLog]]:
    """Read every ``flight_dir/uav-<id>.tlog`` and compare with ``plan``; ``outcomes`` (from
    :func:`mission_export.gcs.flight.fly_fleet`) supply each flight's status, else it is inferred from the log."""
    from .gcs.flight import tlog_path
    from .telemetry import link_loss

    by_id = {o.uav_id: o for o in outcomes or ()}
    reports, logs = [], {}
    for up in plan.uavs:
        path = tlog_path(flight_dir, up.id)
        outcome = by_id.get(up.id)
        log, error = None, None
        try:
            log = read_flight_log(path, plan.origin)
            logs[up.id] = log
        except TelemetryError as exc:
            error = str(exc)
        if outcome is not None:
            status, error = outcome.status, outcome.error or error
        else:
            status = infer_status(log)
        rep = uav_report(plan, up, log, tol, status=status, error=error)
        if log is not None:
            rep.speedup = log.achieved_speedup
            counts = link_loss(path).get((log.system_id, 1))
            if counts is not None and sum(counts) > 0:
                rep.link_loss = counts[1] / (counts[0] + counts[1])
        if rep.status != "completed":
            first = next((leg for leg in rep.legs if not leg.reached), None)
            where = f"UAV {up.id} {rep.status}" + (f" on leg {first.from_id} -> {first.to_id}; "
                                                   f"{sum(not leg.reached for leg in rep.legs)} leg(s) not flown"
                                                   if first else "")
            rep.error = where + (f" ({rep.error})" if rep.error else "")
            if rep.checks:
                rep.checks[0].detail = rep.error
        reports.append(rep)
    return FlightReport(plan.strategy, reports, tol), logs


def write_report(report: FlightReport, flight_dir: str | Path) -> Path:
    path = Path(flight_dir) / REPORT_FILE
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(report.to_dict(), indent=1) + "\n", encoding="utf-8")
    tmp.replace(path)
    return path


def format_report(report: FlightReport) -> str:
    """The readable tables: one line per UAV, where each figure came from, then each UAV's legs and failed
    checks.  ``plan_kJ`` is the planned figure ``flown_kJ`` is compared with (the total for the mock's meter, the
    flight part for the propulsion model); ``battery_kJ`` is the vehicle's own BATTERY_STATUS."""
    import io

    from ebtas_mav.tables import print_table

    out = io.StringIO()
    rows = []
    for u in report.uavs:
        planned_e = u.energy_compared_j if u.energy_compared_j is not None else u.planned_energy_j
        rows.append([u.id, u.status, f"{u.points_reached}/{u.points_planned}", u.planned_time_s,
                     _num(u.flown_time_s), _pct(u.flown_time_s, u.planned_time_s), _ratio(u.flown_time_s,
                                                                                          u.planned_time_s),
                     planned_e / 1e3, _num(u.flown_energy_j, 1e-3), _pct(u.flown_energy_j, planned_e),
                     _num(u.vehicle_battery_j, 1e-3), f"{sum(l.ok for l in u.legs)}/{len(u.legs)}",
                     _num(u.takeoff.get("time_s")), _num(u.landing.get("time_s")), "PASS" if u.ok else "FAIL"])
    print_table(["uav", "status", "points", "plan_s", "flown_s", "dt", "flown/plan", "plan_kJ", "flown_kJ", "dE",
                 "battery_kJ", "legs_ok", "takeoff_s", "landing_s", "result"], rows, out=out)
    clocked = [u for u in report.uavs if u.speedup is not None]
    if clocked:
        print("\nvehicle clock: " + ", ".join(f"{u.id} {u.speedup:.1f}x" for u in clocked)
              + " wall time (vehicle seconds per wall second over each tlog: a mock's speed-up as it ran)", file=out)
    reserves = [u for u in report.uavs if u.reserve_j is not None]
    if reserves:
        print("\nbattery at landing: " + ", ".join(
            f"{u.id} used {u.used_at_landing_j / 1e3:.1f} of {u.battery_j / 1e3:.1f} kJ, reserve "
            f"{u.reserve_j / 1e3:.1f} kJ ({100 * u.reserve_j / u.battery_j:.1f} %)" for u in reserves), file=out)
    print("\nsources:", file=out)
    for u in report.uavs:
        if not u.sources:
            continue
        if u.sources.get("plan"):
            print(f"  UAV {u.id}: planned figures: {u.sources['plan']}", file=out)
        print(f"  UAV {u.id}: time: {u.sources['time']}", file=out)
        print(f"         energy (flown_kJ): {u.sources['energy']}", file=out)
        if u.model_energy_j is not None and not u.sources["energy"].startswith(ENERGY_MODEL):
            print(f"           cross-check, {ENERGY_MODEL}: {u.model_energy_j / 1e3:.2f} kJ", file=out)
        print(f"         data: {u.sources['data']}", file=out)
        if u.sources.get("battery"):
            print(f"         battery_kJ: {u.sources['battery']}", file=out)
    for u in report.uavs:
        print(f"\nUAV {u.id} legs:", file=out)
        model = bool(u.sources) and u.sources["energy"].startswith(ENERGY_MODEL)
        print_table(["leg", "q_Mbit", "processed_Mbit", "achievable_Mbit", "data_source", "plan_s", "flown_s",
                     "dt", "plan_kJ", "flown_kJ", "battery_kJ", "status"],
                    [[f"{l.from_id}->{l.to_id}", l.q_bits / MBIT, _num(l.processed_bits, 1 / MBIT),
                      _num(l.achievable_bits, 1 / MBIT), l.data_source or "-", l.planned_time_s,
                      _num(l.flown_time_s), _pct(l.flown_time_s, l.planned_time_s),
                      (l.planned_flight_energy_j if model and l.planned_flight_energy_j is not None
                       else l.planned_energy_j) / 1e3, _num(l.flown_energy_j, 1e-3),
                      _num(l.vehicle_battery_j, 1e-3), l.status] for l in u.legs], out=out)
        for c in u.failed_checks:
            print(f"  FAIL {c.name}: {c.detail}", file=out)
    print(f"\nresult: {'PASS' if report.ok else 'FAIL'} "
          f"({sum(u.ok for u in report.uavs)}/{len(report.uavs)} UAVs pass every check)", file=out)
    return out.getvalue()


def _ratio(flown: float | None, planned: float) -> str:
    if flown is None or planned <= 0:
        return "-"
    return f"{flown / planned:.3f}x"


def _num(v: float | None, scale: float = 1.0) -> Any:
    return "-" if v is None else float(v) * scale


def _pct(flown: float | None, planned: float) -> str:
    if flown is None or planned == 0:
        return "-"
    return f"{100.0 * (flown - planned) / planned:+.1f}%"


def predicted_flights(plan: FleetPlan) -> dict[str, tuple[Any, np.ndarray, float]]:
    """Per UAV of a plan with flyable figures: the track the navigation model predicts for its exported mission
    (what the flyable figures were read off: ``mission_export.flyable``), its cumulative propulsion energy [J] and
    the time it reaches the flight altitude over the start; ``{}`` for a plan without flyable figures."""
    if not plan.flyable:
        return {}
    from ebtas_mav.vehicle.track import Track

    from .export import build_missions, plan_vehicle
    from .flown import predict_flight

    out = {}
    profile = plan_vehicle(plan)
    for uid, mission in build_missions(plan).items():
        track = Track.from_flight(predict_flight(mission.items, profile), np.asarray(plan.scenario.uav(uid).start, float))
        times = node_times(track, plan, plan.uav(uid))
        out[uid] = (track, flight_energy_j(track, plan.params), times[0] if times and times[0] is not None else 0.0)
    return out


def plot_report(plan: FleetPlan, logs: Mapping[str, FlightLog], report: FlightReport, path: str | Path) -> Path:
    """Planned versus flown tracks (left) and energy over the mission time, planned and flown (right).

    "Planned" is what the report's tables compare with: for a plan with flyable figures the exported mission as
    the navigation model flies it — its predicted track on the map (beside the planned path), its energy over
    time (propulsion, plus the legs' planned transmission and computing where the flight's energy is the
    mock's, which counts them) — else the idealised plan."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_map, ax_e) = plt.subplots(1, 2, figsize=(13, 6))
    sc = plan.scenario
    ax_map.scatter(sc.gbs_xy[:, 0], sc.gbs_xy[:, 1], marker="^", c="grey", s=30, label="GBS")
    ax_map.scatter(sc.point_xy[:, 0], sc.point_xy[:, 1], marker="o", facecolors="none", edgecolors="k", s=40,
                   label="cruise point")
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    predicted = predicted_flights(plan)
    for i, up in enumerate(plan.uavs):
        c = colours[i % len(colours)]
        planned = np.vstack([s.waypoints for s in up.segments]) if up.segments else np.zeros((0, 2))
        ax_map.plot(planned[:, 0], planned[:, 1], "--", color=c, lw=1.2, label=f"UAV {up.id} planned")
        pred = predicted.get(up.id)
        if pred is not None:
            ax_map.plot(pred[0].east_m, pred[0].north_m, ":", color="k", lw=0.8,
                        label=f"UAV {up.id} predicted (model)" if i == 0 else None)
        log = logs.get(up.id)
        rep = report.uav(up.id)
        if log is not None and len(log.t_s):
            ax_map.plot(log.east_m, log.north_m, "-", color=c, lw=2, alpha=0.6, label=f"UAV {up.id} flown")
            t0 = altitude_time(log, plan.params.h_uav_m - report.tolerances.altitude_tol_m) or 0.0
            if has_mock_energy(log):
                if len(log.energy):
                    ax_e.plot(log.energy.t_s - t0, (log.energy.value - log.energy.at(t0)) / 1e3, "-", color=c,
                              label=f"UAV {up.id} flown ({ENERGY_MOCK})")
            else:
                model = model_energy(log, plan.params)
                ax_e.plot(model.t_s - t0, (model.value - model.at(t0)) / 1e3, "-", color=c,
                          label=f"UAV {up.id} flown ({ENERGY_MODEL})")
                battery, _ = vehicle_battery(log)
                if len(battery):
                    ax_e.plot(battery.t_s - t0, (battery.value - battery.at(t0)) / 1e3, ":", color=c,
                              label=f"UAV {up.id} {ENERGY_BATTERY}")
        legs = plan.leg_figures(up.id)
        if pred is not None and legs is not None:
            track, cumulative, t0 = pred
            times = np.concatenate([[t0], t0 + np.cumsum([l.duration_s for l in legs])])
            sel = (track.t_s >= t0) & (track.t_s <= times[-1])
            t_pred = track.t_s[sel]
            e_pred = cumulative[sel] - np.interp(t0, track.t_s, cumulative)
            if log is not None and has_mock_energy(log):     # the mock counts transmission and computing too
                other = np.array([s.energy_j - flight_part(s.energy_j, s.energy_breakdown_j) for s in up.segments])
                e_pred = e_pred + np.interp(t_pred, times, np.concatenate([[0.0], np.cumsum(other)]))
            ax_e.plot(t_pred - t0, e_pred / 1e3, "--", color=c, label=f"UAV {up.id} planned (flyable)")
        else:
            t_plan = np.cumsum([0.0] + [s.hover_s + s.duration_s for s in up.segments])
            e_plan = np.cumsum([0.0] + [s.energy_j for s in up.segments]) / 1e3
            ax_e.plot(t_plan, e_plan, "--", color=c, label=f"UAV {up.id} planned (idealised)")
        if not rep.ok:
            ax_map.annotate(f"UAV {up.id}: {rep.status}, failed: " + "; ".join(ch.name for ch in rep.failed_checks),
                            xy=(0.02, 0.97 - 0.04 * i), xycoords="axes fraction", color=c, fontsize=7)
    ax_map.set_xlabel("east [m]")
    ax_map.set_ylabel("north [m]")
    ax_map.set_aspect("equal", adjustable="datalim")
    ax_map.legend(fontsize=7, loc="lower right")
    ax_map.set_title("planned vs flown tracks")
    ax_e.set_xlabel("mission time [s] (0 = at altitude over the start)")
    ax_e.set_ylabel("energy [kJ]")
    ax_e.set_title("energy over time")
    ax_e.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
