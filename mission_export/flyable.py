"""Plans the vehicle flies as planned: a plan's figures from the flight the vehicle will really fly.

The planner optimises each leg for the paper's point mass (the *idealised* optimum).  :func:`attach_flyable`
exports the plan's missions (:func:`~mission_export.export.build_missions`), flies each with the navigation model
(:mod:`ebtas_mav.vehicle.navigation`, fitted to ArduCopter 4.5.6) and puts the figures of that flight in the plan,
beside the idealised ones:

* per leg: the flown time between the two route nodes, found on the predicted track exactly as the flight report
  finds them on a flown one (:func:`ebtas_mav.vehicle.track.node_times`: the top of the climb, then each node's first pass within
  the reach radius), the energy (flight power, eq. 7 plus climb, integrated over the
  flown speeds, plus the leg's planned transmission and computing energy), and the bits any scheduler could
  process along the flown positions before the next point (the report's LP,
  :func:`ebtas_mav.vehicle.track.achievable_bits`);
* per UAV: ``T_i`` and ``E_i`` as flown, and the fleet's P0 (``p0_objective``) from them.

``plan.flyable`` holds them (``plan.json`` key ``"flyable"``); ``FleetPlan.figures(kind)`` gives per-UAV
(time, energy) of either kind, flyable by default where present.
"""
from __future__ import annotations

from concurrent.futures import Executor
from dataclasses import replace

import numpy as np

from ebtas_mav.plan import FleetPlan, FlownLeg, FlownUav, FlyableFigures, flight_part, p0_objective
from ebtas_mav.vehicle import VehicleProfile
from ebtas_mav.vehicle.models import MODEL_NAMES
from ebtas_mav.vehicle.track import Track, achievable_bits, flight_energy_j, node_times

from .corridor import polyline_distance
from .export import ExportOptions, Mission, build_missions, commanded_plan, plan_vehicle
from .flown import predict_flight

#: A mission item counts as a route node's when it lies this close to the node [m].
NODE_MATCH_M = 0.5
#: Data the flown track must be able to process, relative to the leg's Q, for the leg to be ``ok``.
DATA_TOLERANCE = 1e-3
#: Rounds of the plan <-> model speed iteration, the largest speed-up of a leg's commanded speeds, and when a
#: leg's flown flight time counts as matched.
SPEED_ITERATIONS = 12
#: A speed-up round keeps a leg's raised speeds only while the leg's flown track can still process
#: ``(1 + FLOWN_DATA_SPARE) Q`` (or what it could unraised, if less): the vehicle's own offload scheduling and
#: small differences of the flown track eat into it.  The check is the best schedule along the track (the LP);
#: the mock's greedy policy (offload whatever waits) can fall further behind it where a GBS's CPU is the
#: bottleneck: the demo's mock processed 99.7 % of a leg's Q where the raised speeds had left exactly Q
#: processable, and — with the joint leg iterations' plans — finished a leg's data 0.2–0.5 s after arrival
#: where the LP had left 2 % and 3 % to spare (2 of 5 demo runs failed at 2 %, 1 of 1 at 3 %; none of 4 at 4 %).
FLOWN_DATA_SPARE = 0.04
#: Slot length of the data LP on a flown leg [s].
LP_SLOT_S = 0.5
MAX_SPEED_SCALE = 2.0
#: ... and the most they are lowered by (a leg the vehicle flies faster than planned: a shorter flown path)
MIN_SPEED_SCALE = 0.5
SPEED_MATCH_TOLERANCE = 0.02
#: A scale that moves by less than this (relative) counts as unchanged: the predicted flight has stopped changing.
SCALE_CHANGE = 1e-3


def flyable_uav(plan: FleetPlan, mission: Mission, profile: VehicleProfile, dt: float = 0.05) -> FlownUav:
    """The flown figures of one UAV's mission (see the module docstring)."""
    uav_plan = plan.uav(mission.uav_id)
    uav = plan.scenario.uav(mission.uav_id)
    track = predict_flight(mission.items, profile, dt=dt)
    predicted = Track.from_flight(track, np.asarray(uav.start, float))
    times = node_times(predicted, plan, uav_plan)
    if any(t is None for t in times):
        missing = uav_plan.route[times.index(None)]
        raise ValueError(f"UAV {mission.uav_id!r}: the flown mission does not reach route node {missing!r}")
    cumulative = flight_energy_j(predicted, plan.params)
    energy_at = lambda t: float(np.interp(t, track.t, cumulative))  # noqa: E731
    legs = []
    for seg, t0, t1 in zip(uav_plan.segments, times[:-1], times[1:]):
        other = seg.energy_j - flight_part(seg.energy_j, seg.energy_breakdown_j)  # transmission + computing
        flown_energy = energy_at(t1) - energy_at(t0) + other
        reach = (achievable_bits(plan, predicted, t0, t1, seg.q_bits * (1 + FLOWN_DATA_SPARE), slot_s=LP_SLOT_S)
                 if seg.q_bits > 0 else 0.0)
        processable = min(reach, seg.q_bits)
        legs.append(FlownLeg(seg.from_id, seg.to_id, duration_s=t1 - t0, energy_j=flown_energy,
                             processable_bits=processable, q_bits=seg.q_bits, spare_bits=reach - processable,
                             ok=processable >= seg.q_bits * (1 - DATA_TOLERANCE),
                             max_deviation_m=leg_deviation_m(predicted, t0, t1, seg.waypoints)))
    return FlownUav(mission.uav_id, time_s=times[-1] - times[0], energy_j=float(sum(l.energy_j for l in legs)),
                    legs=tuple(legs), items=len(mission.items),
                    flight_s=(max(track.reached.values()) - times[0]) if track.reached else 0.0)


def leg_deviation_m(track: Track, t0: float, t1: float, waypoints) -> float:
    """Largest distance of the track's samples from ``t0`` to ``t1`` (and its positions at both) from the leg's
    planned path ``waypoints`` [m], as ``benchmarks/ardupilot_sitl.py`` measures a flown track."""
    sel = (track.t_s >= t0) & (track.t_s <= t1)
    pts = np.vstack([track.position_at(t0), track.xy[sel], track.position_at(t1)])
    return float(polyline_distance(pts, np.asarray(waypoints, float)).max())


def _at_v_max(mission: Mission, plan: FleetPlan, profile: VehicleProfile) -> np.ndarray:
    """Per leg: whether every piece of the mission's leg is commanded at the top speed (V_max, or the speed the
    airframe holds if lower) already: its speeds cannot be raised."""
    path = mission.timed_path
    top = min(plan.params.v_max_mps, profile.hold_speed_mps) - 1e-6
    n = len(plan.uav(mission.uav_id).segments)
    slow = np.bincount(path.leg_index, weights=(path.speed_mps < top).astype(float), minlength=n)
    return slow[:n] == 0


def _fly_uav(plan: FleetPlan, scales: np.ndarray, options: ExportOptions,
             profile: VehicleProfile) -> tuple[FlownUav, np.ndarray]:
    """One UAV's flyable figures at commanded speeds ``scales`` (one factor per leg): its mission exported and
    flown, and per leg whether it is commanded at the top speed already (:func:`_at_v_max`).  ``plan`` need hold
    only that UAV, so that a worker is sent no more than it flies."""
    uav_id = plan.uavs[0].id
    mission = build_missions(commanded_plan(plan, {uav_id: scales}), options)[uav_id]
    return flyable_uav(plan, mission, profile), _at_v_max(mission, plan, profile)


def _flyable_figures(plan: FleetPlan, uavs: list[FlownUav], profile: VehicleProfile, options: ExportOptions,
                     iterations: int, scales: dict[str, np.ndarray], converged: bool = False) -> FlyableFigures:
    times = [u.time_s for u in uavs]
    energies = [u.energy_j for u in uavs]
    return FlyableFigures(
        model=MODEL_NAMES[profile.autopilot], vehicle=profile.to_dict(),
        waypoints=options.waypoint_kind, objective=p0_objective(times, energies, plan.params),
        total_energy_j=float(sum(energies)), avg_time_s=float(np.mean(times)), uavs=tuple(uavs),
        legs_ok=all(l.ok for u in uavs for l in u.legs), speed_iterations=iterations,
        speed_scales={k: tuple(v.tolist()) for k, v in scales.items()}, converged=converged,
        corridor_m=options.corridor_m if options.waypoint_kind == "spline" else None)


def attach_flyable(plan: FleetPlan, options: ExportOptions | None = None, iterations: int = SPEED_ITERATIONS,
                   executor: Executor | None = None) -> FleetPlan:
    """The plan with ``flyable`` figures: the missions ``options`` exports, flown by the navigation model.

    Plan <-> model iteration (at most ``iterations`` rounds after the first flight): each leg's commanded speeds
    are scaled by the ratio of its flown to its planned flight time (within ``MIN_SPEED_SCALE`` ..
    ``MAX_SPEED_SCALE``; the exporter never commands more than V_max), the missions of the UAVs whose scales
    changed exported and flown again, until no scale changes: every leg is flown within
    ``SPEED_MATCH_TOLERANCE`` of its planned time, or cannot be brought closer, which its ``FlownLeg.not_raised``
    says — "v_max" (every piece commanded at the top speed already), "max_scale", or "data": a leg whose changed
    speeds cost it the data it had to spare (:data:`FLOWN_DATA_SPARE`) goes back to the last speeds that kept it
    and stays there (frozen).  Then the predicted flight has stopped changing (``plan.flyable.converged``); the
    figures are always those of the last flight, the one the missions command (``plan.flyable.speed_scales``:
    ``build_missions`` and ``ebtas export`` write those missions for the plan), whose every leg keeps its data
    where the unscaled missions did.

    Why the earlier rule (one round, then the round of lowest P0 kept) could not converge: a leg whose raised
    speeds overshot its planned time (flown faster: less time for its data) could not be slowed again (the scales
    were clipped at 1), so it lost its spare data and was reset to scale 1 and frozen, undoing its raising; each
    round froze more legs so, and the lowest P0 was that of the first raised round.

    ``executor`` (e.g. the planner's process pool): where the UAVs are flown, one job per changed UAV and round;
    the figures are the same as in this process (``None``).
    """
    plan = replace(plan, flyable=None)
    profile = plan_vehicle(plan)
    options = (options or ExportOptions()).for_autopilot(profile.autopilot)
    scales = {u.id: np.ones(len(u.segments)) for u in plan.uavs}
    planned = {u.id: np.array([s.duration_s for s in u.segments]) for u in plan.uavs}
    hover = {u.id: np.array([s.hover_s for s in u.segments]) for u in plan.uavs}

    alone = {u.id: replace(plan, uavs=(u,)) for u in plan.uavs}
    flights: dict[tuple, tuple[FlownUav, np.ndarray]] = {}   # (UAV, its commanded speeds) -> its flight: pure

    def fly() -> dict[str, tuple[FlownUav, np.ndarray]]:
        keys = {u.id: (u.id, tuple(scales[u.id].tolist())) for u in plan.uavs}
        todo = [u for u in plan.uavs if keys[u.id] not in flights]
        if executor is None:
            done = [_fly_uav(alone[u.id], scales[u.id], options, profile) for u in todo]
        else:
            jobs = [executor.submit(_fly_uav, alone[u.id], scales[u.id], options, profile) for u in todo]
            done = [job.result() for job in jobs]
        flights.update((keys[u.id], figures) for u, figures in zip(todo, done))
        return {u.id: flights[keys[u.id]] for u in plan.uavs}

    def short_of_spare(flown: FlownUav, unscaled: FlownUav) -> np.ndarray:
        """The legs whose flown track lost the spare data it had at the planned speeds."""
        return np.array([l.spare_bits < min(l0.spare_bits, FLOWN_DATA_SPARE * l.q_bits) - DATA_TOLERANCE * l.q_bits
                         for l, l0 in zip(flown.legs, unscaled.legs)])

    frozen = {u.id: np.zeros(len(u.segments), dtype=bool) for u in plan.uavs}
    reasons = {u.id: [""] * len(u.segments) for u in plan.uavs}
    safe = {uid: v.copy() for uid, v in scales.items()}        # per leg, the last scale that kept its data
    state = fly()
    unscaled = {uid: f for uid, (f, _) in state.items()}
    converged = False
    rounds = 0
    for rounds in range(1, iterations + 1):
        changed = False
        for u in plan.uavs:
            flown, at_top = state[u.id]
            ratio = (np.array([l.duration_s for l in flown.legs]) - hover[u.id]) / np.where(planned[u.id] > 0,
                                                                                            planned[u.id], 1.0)
            ratio = np.where(planned[u.id] > 0, ratio, 1.0)
            k = scales[u.id]
            for j in range(len(k)):
                reasons[u.id][j] = ""
                if frozen[u.id][j]:
                    reasons[u.id][j] = "data"
                    continue
                if abs(ratio[j] - 1.0) <= SPEED_MATCH_TOLERANCE:
                    continue
                target = float(np.clip(k[j] * ratio[j], MIN_SPEED_SCALE, MAX_SPEED_SCALE))
                if ratio[j] > 1.0 and at_top[j]:
                    reasons[u.id][j] = "v_max"
                    continue
                if ratio[j] > 1.0 and k[j] >= MAX_SPEED_SCALE - 1e-12:
                    reasons[u.id][j] = "max_scale"
                    continue
                if abs(target - k[j]) > SCALE_CHANGE * k[j]:
                    k[j] = target
                    changed = True
        if not changed:
            converged = True
            break
        state = fly()
        # legs that lost their spare data at the new speeds go back to the last speeds that kept it, for good
        # (until none does: going back changes the flight of the legs beside them)
        while True:
            lost = {u.id: short_of_spare(state[u.id][0], unscaled[u.id]) & ~frozen[u.id] for u in plan.uavs}
            for uid, legs in lost.items():
                safe[uid] = np.where(legs, safe[uid], scales[uid])
                scales[uid][legs] = safe[uid][legs]
                frozen[uid] |= legs
            if not any(v.any() for v in lost.values()):
                break
            state = fly()
    uavs = []
    for u in plan.uavs:
        flown = state[u.id][0]
        uavs.append(replace(flown, legs=tuple(replace(l, not_raised=r) for l, r in zip(flown.legs, reasons[u.id]))))
    return replace(plan, flyable=_flyable_figures(plan, uavs, profile, options, rounds, scales, converged))
