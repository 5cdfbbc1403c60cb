"""Hand-made fleet plans of straight legs (the shape the planner produces), whose figures are known in closed
form: for checking the exporter, the flight, the mock and the report without running the planner (tests,
``benchmarks/fly_bench.py``).

Each leg is flown straight at the reference speed ``min(V_mr, V_max)`` (MODEL.md, "Visit order") in
``pieces`` equal pieces; the planned energy is eq. 7 at that speed times the duration (no transmission or
computing terms: the data volumes are small, so any processing policy finishes them early).
"""
from __future__ import annotations

import numpy as np

from ebtas_mav.params import SystemParams
from ebtas_mav.physics.propulsion import propulsion_power, reference_speed
from ebtas_mav.plan import FleetPlan, SegmentPlan, UavPlan
from ebtas_mav.scenario import CruisePoint, GroundStation, Origin, Scenario, Uav

ORIGIN = Origin(lat=47.397742, lon=8.545594, alt_m=488.0)


def small_scenario(q_mbit: float = 20.0, scale: float = 1.0) -> Scenario:
    """Two UAVs sharing start (0, 0) and end (600, 600) * scale; three cruise points each; four GBSs."""
    pts = [("p1", 150.0, 60.0), ("p2", 330.0, 120.0), ("p3", 520.0, 300.0),
           ("p4", 60.0, 170.0), ("p5", 140.0, 380.0), ("p6", 330.0, 540.0)]
    gbs = [(150, 150), (450, 150), (150, 450), (450, 450)]
    end = (600.0 * scale, 600.0 * scale)
    return Scenario(
        name="straight-test",
        cruise_points=tuple(CruisePoint(i, e * scale, n * scale, q_mbit) for i, e, n in pts),
        gbs=tuple(GroundStation(f"g{k}", e * scale, n * scale) for k, (e, n) in enumerate(gbs, 1)),
        uavs=(Uav("a", (0.0, 0.0), end), Uav("b", (0.0, 0.0), end)),
        origin=ORIGIN, params=SystemParams())


def straight_segment(scenario: Scenario, uav: Uav, a: str, b: str, q_bits: float, pieces: int = 8) -> SegmentPlan:
    p = scenario.params
    xa, xb = scenario.node_xy(uav, a), scenario.node_xy(uav, b)
    v = reference_speed(p)
    wp = xa + np.linspace(0.0, 1.0, pieces + 1)[:, None] * (xb - xa)
    wp[-1] = xb
    lengths = np.linalg.norm(np.diff(wp, axis=0), axis=1)
    durations = lengths / v
    energy = float(propulsion_power(v, p)) * float(durations.sum())
    return SegmentPlan(from_id=a, to_id=b, q_bits=q_bits, processed_bits=q_bits, hover_s=0.0,
                       duration_s=float(durations.sum()), energy_j=energy,
                       energy_breakdown_j={"flight": energy, "transmission": 0.0, "computing": 0.0, "hover": 0.0},
                       waypoints=wp, durations=durations, bits_onboard=np.full(pieces, q_bits / pieces),
                       bits_offloaded=np.zeros(pieces), airtime_s=np.zeros((pieces, 0)), gbs_ids=())


def straight_plan(scenario: Scenario | None = None, routes: dict[str, list[str]] | None = None) -> FleetPlan:
    scenario = scenario or small_scenario()
    routes = routes or {"a": ["p1", "p2", "p3"], "b": ["p4", "p5", "p6"]}
    uavs = []
    for uav in scenario.uavs:
        route = (uav.start_id, *routes[uav.id], uav.end_id)
        segs = tuple(straight_segment(scenario, uav, route[i], route[i + 1],
                                      scenario.point(route[i]).q_bits if i > 0 else 0.0)
                     for i in range(len(route) - 1))
        straight = float(sum(np.linalg.norm(scenario.node_xy(uav, route[i + 1]) - scenario.node_xy(uav, route[i]))
                             for i in range(len(route) - 1)))
        uavs.append(UavPlan(id=uav.id, route=route, segments=segs, time_s=sum(s.duration_s for s in segs),
                            energy_j=sum(s.energy_j for s in segs),
                            energy_breakdown_j={"flight": sum(s.energy_j for s in segs)}, distance_m=straight,
                            straight_distance_m=straight, bits_onboard=sum(s.q_bits for s in segs),
                            bits_offloaded=0.0))
    return FleetPlan(strategy="hand-made", seed=0, scenario=scenario, uavs=tuple(uavs), objective=0.0)
