"""Hand-made fleet plans, for checking the exporter, the flight, the mock and the report without running the
planner (tests, ``benchmarks/fly_bench.py``):

* :func:`straight_plan`: straight legs (the shape the planner produces) whose figures are known in closed form;
* :func:`synthetic_plan`: what the trajectory optimiser produces, built directly — a wavy path from one route node
  to the next (a detour towards a GBS plus noise), flown at piecewise-constant speeds in [slow, V_max] with
  occasional waits in place (zero-length pieces), so that simplification and speed commanding have real work to
  do.  Its energies are zero: it checks geometry and timing, not accounting.

Each leg is flown straight at the reference speed ``min(V_mr, V_max)`` (MODEL.md, "Visit order") in
``pieces`` equal pieces; the planned energy is eq. 7 at that speed times the duration (no transmission or
computing terms: the data volumes are small, so any processing policy finishes them early).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ebtas_mav.generate import random_scenario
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


# ------------------------------------------------------------------------ the optimiser's shape, synthetic
def with_hover(scenario: Scenario, rng: np.random.Generator, whole_seconds: bool = True,
               max_hover_s: float = 8.0) -> Scenario:
    points = []
    for p in scenario.cruise_points:
        h = float(rng.integers(0, int(max_hover_s) + 1)) if whole_seconds else float(rng.uniform(0, max_hover_s))
        points.append(dataclasses.replace(p, hover_s=h))
    return dataclasses.replace(scenario, cruise_points=tuple(points))


def synthetic_leg(a: np.ndarray, b: np.ndarray, from_id: str, to_id: str, hover_s: float, v_max: float,
                  rng: np.random.Generator, pieces: int | None = None, noise_m: float = 1.5,
                  detour_m: float | None = None, slow_mps: float | None = None, waits: bool = True) -> SegmentPlan:
    n = int(pieces if pieces is not None else rng.integers(8, 60))
    t = np.linspace(0.0, 1.0, n + 1)
    direction = (b - a) / max(np.linalg.norm(b - a), 1e-9)
    normal = np.array([-direction[1], direction[0]])
    detour = float(rng.uniform(-60, 60) if detour_m is None else detour_m)
    wp = a + np.outer(t, b - a) + np.outer(detour * np.sin(np.pi * t), normal)
    wp[1:-1] += rng.normal(0.0, noise_m, (n - 1, 2))
    wp[0], wp[-1] = a, b
    # piecewise-constant speed levels, sometimes one slow stretch (offloading) and waits in place
    levels = rng.uniform(6.0, v_max, size=int(rng.integers(1, 5)))
    cuts = np.sort(rng.integers(0, n, size=len(levels) - 1))
    speed = levels[np.searchsorted(cuts, np.arange(n), side="right")]
    if slow_mps is not None or rng.random() < 0.3:
        k = int(rng.integers(0, n))
        speed[k:k + 3] = slow_mps if slow_mps is not None else rng.uniform(0.3, 2.0)
    lengths = np.linalg.norm(np.diff(wp, axis=0), axis=1)
    durations = lengths / speed
    if waits and rng.random() < 0.3 and n > 4:  # wait in place: duplicate a vertex with a positive duration
        k = int(rng.integers(1, n - 1))
        wp = np.insert(wp, k, wp[k], axis=0)
        durations = np.insert(durations, k, rng.uniform(1.0, 20.0))
    m = len(durations)
    return SegmentPlan(from_id, to_id, 1e8, 1e8, hover_s, float(durations.sum()), 0.0, {}, wp, durations,
                       np.zeros(m), np.zeros(m), np.zeros((m, 0)), ())


def synthetic_plan(seed: int, points: int = 8, uavs: int = 2, whole_second_hover: bool = True,
                   **leg_kwargs) -> FleetPlan:
    """A random paper-like scenario with a plan of wavy legs (see the module docstring)."""
    rng = np.random.default_rng(seed)
    scenario = with_hover(random_scenario(points, uavs, seed, map_m=1500.0), rng, whole_second_hover)
    v_max = scenario.params.v_max_mps
    ids = list(scenario.point_ids)
    rng.shuffle(ids)
    groups = np.array_split(np.array(ids, dtype=object), uavs)
    plans = []
    for uav, group in zip(scenario.uavs, groups):
        route = [uav.start_id, *[str(g) for g in group], uav.end_id]
        segments = []
        for a, b in zip(route[:-1], route[1:]):
            hover = 0.0 if a == uav.start_id else scenario.point(a).hover_s
            segments.append(synthetic_leg(scenario.node_xy(uav, a), scenario.node_xy(uav, b), a, b, hover, v_max,
                                          rng, **leg_kwargs))
        time_s = sum(s.hover_s + s.duration_s for s in segments)
        distance = sum(s.distance_m for s in segments)
        plans.append(UavPlan(uav.id, tuple(route), tuple(segments), time_s, 0.0, {}, distance, 0.0, 0.0, 0.0))
    return FleetPlan("synthetic", seed, scenario, tuple(plans), 0.0)
