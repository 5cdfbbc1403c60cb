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

from .export import ExportOptions, Mission, build_missions, commanded_plan, plan_vehicle
from .flown import predict_flight

#: A mission item counts as a route node's when it lies this close to the node [m].
NODE_MATCH_M = 0.5
#: Data the flown track must be able to process, relative to the leg's Q, for the leg to be ``ok``.
DATA_TOLERANCE = 1e-3
#: Rounds of the plan <-> model speed iteration, the largest speed-up of a leg's commanded speeds, and when a
#: leg's flown flight time counts as matched.
SPEED_ITERATIONS = 1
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
SPEED_MATCH_TOLERANCE = 0.02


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
                             ok=processable >= seg.q_bits * (1 - DATA_TOLERANCE)))
    return FlownUav(mission.uav_id, time_s=times[-1] - times[0], energy_j=float(sum(l.energy_j for l in legs)),
                    legs=tuple(legs), items=len(mission.items),
                    flight_s=(max(track.reached.values()) - times[0]) if track.reached else 0.0)


def _fly_uav(plan: FleetPlan, scales: np.ndarray, options: ExportOptions, profile: VehicleProfile) -> FlownUav:
    """One UAV's flyable figures at commanded speeds ``scales`` (one factor per leg): its mission exported and
    flown.  ``plan`` need hold only that UAV, so that a worker is sent no more than it flies."""
    uav_id = plan.uavs[0].id
    mission = build_missions(commanded_plan(plan, {uav_id: scales}), options)[uav_id]
    return flyable_uav(plan, mission, profile)


def _flyable_figures(plan: FleetPlan, uavs: list[FlownUav], profile: VehicleProfile, options: ExportOptions,
                     iterations: int, scales: dict[str, np.ndarray]) -> FlyableFigures:
    times = [u.time_s for u in uavs]
    energies = [u.energy_j for u in uavs]
    return FlyableFigures(
        model=MODEL_NAMES[profile.autopilot], vehicle=profile.to_dict(),
        waypoints=options.waypoint_kind, objective=p0_objective(times, energies, plan.params),
        total_energy_j=float(sum(energies)), avg_time_s=float(np.mean(times)), uavs=tuple(uavs),
        legs_ok=all(l.ok for u in uavs for l in u.legs), speed_iterations=iterations,
        speed_scales={k: tuple(v.tolist()) for k, v in scales.items()})


def attach_flyable(plan: FleetPlan, options: ExportOptions | None = None, iterations: int = SPEED_ITERATIONS,
                   executor: Executor | None = None) -> FleetPlan:
    """The plan with ``flyable`` figures: the missions ``options`` exports, flown by the navigation model.

    Plan <-> model iteration (``iterations`` rounds): each leg's commanded speeds are raised by the ratio of its
    flown to its planned flight time (at most ``MAX_SPEED_SCALE``, never above V_max), the missions exported and
    flown again; a leg whose raised speeds cost it the data it had to spare (:data:`FLOWN_DATA_SPARE`) flies
    at its commanded speeds again (the round is flown once more so); the round with the lowest flown P0 whose
    every leg still processes its data is kept, and
    ``plan.flyable.speed_scales`` says what the missions command: ``build_missions`` and ``ebtas export``
    write those missions for the plan.

    ``executor`` (e.g. the planner's process pool): where the UAVs are flown, one job per UAV and round; the
    figures are the same as in this process (``None``).
    """
    plan = replace(plan, flyable=None)
    profile = plan_vehicle(plan)
    options = (options or ExportOptions()).for_autopilot(profile.autopilot)
    scales = {u.id: np.ones(len(u.segments)) for u in plan.uavs}

    alone = {u.id: replace(plan, uavs=(u,)) for u in plan.uavs}
    flights: dict[tuple, FlownUav] = {}   # (UAV, its commanded speeds) -> its figures: a flight is pure

    def fly(round_: int) -> FlyableFigures:
        keys = {u.id: (u.id, tuple(scales[u.id].tolist())) for u in plan.uavs}
        todo = [u for u in plan.uavs if keys[u.id] not in flights]
        if executor is None:
            done = [_fly_uav(alone[u.id], scales[u.id], options, profile) for u in todo]
        else:
            jobs = [executor.submit(_fly_uav, alone[u.id], scales[u.id], options, profile) for u in todo]
            done = [job.result() for job in jobs]
        flights.update((keys[u.id], figures) for u, figures in zip(todo, done))
        return _flyable_figures(plan, [flights[keys[u.id]] for u in plan.uavs], profile, options, round_, scales)

    def short_of_spare(flyable: FlyableFigures, unraised: FlyableFigures) -> dict[str, np.ndarray]:
        """Per UAV, the legs whose flown track lost the spare data it had at the commanded speeds."""
        out = {}
        for u, u0 in zip(flyable.uavs, unraised.uavs):
            out[u.id] = np.array([l.spare_bits < min(l0.spare_bits, FLOWN_DATA_SPARE * l.q_bits)
                                  - DATA_TOLERANCE * l.q_bits for l, l0 in zip(u.legs, u0.legs)])
        return out

    best = unraised = None
    frozen = {u.id: np.zeros(len(u.segments), dtype=bool) for u in plan.uavs}   # legs kept at commanded speeds
    for round_ in range(iterations + 1):
        flyable = fly(round_)
        if unraised is None:
            unraised = flyable
        else:
            short = short_of_spare(flyable, unraised)
            if any(v.any() for v in short.values()):     # those legs fly at the commanded speeds again
                for uid, legs in short.items():
                    scales[uid][legs] = 1.0
                    frozen[uid] |= legs
                flyable = fly(round_)
                if any(v.any() for v in short_of_spare(flyable, unraised).values()):
                    break
        if best is None or (flyable.legs_ok and (not best.legs_ok or flyable.objective < best.objective)):
            best = flyable
        done = True
        for u, fu in zip(plan.uavs, flyable.uavs):
            flown = np.array([l.duration_s for l in fu.legs]) - np.array([s.hover_s for s in u.segments])
            planned = np.array([s.duration_s for s in u.segments])
            ratio = np.where(planned > 0, flown / np.where(planned > 0, planned, 1.0), 1.0)
            ratio[frozen[u.id]] = 1.0
            done &= bool(np.all(np.abs(ratio - 1.0) <= SPEED_MATCH_TOLERANCE))
            scales[u.id] = np.clip(scales[u.id] * ratio, 1.0, MAX_SPEED_SCALE)
        if done or not flyable.legs_ok:
            break
    return replace(plan, flyable=best)
