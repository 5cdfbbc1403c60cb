"""Synthetic fleet plans for the mission-export tests (the optimiser's output shape, built directly), and checks
that the builder itself is consistent.

A plan leg here is what the trajectory optimiser produces: a wavy path from one route node to the next (a detour
towards a GBS plus noise), flown at piecewise-constant speeds in [slow, V_max] with occasional waits in place
(zero-length pieces), so simplification and speed commanding have real work to do.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ebtas_mav.generate import random_scenario
from ebtas_mav.plan import FleetPlan, SegmentPlan, UavPlan
from ebtas_mav.scenario import Scenario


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


def test_synthetic_plan_is_consistent():
    plan = synthetic_plan(3, points=6)
    for u in plan.uavs:
        assert u.route[0] == plan.scenario.uav(u.id).start_id and u.route[-1] == plan.scenario.uav(u.id).end_id
        for s, (a, b) in zip(u.segments, zip(u.route[:-1], u.route[1:])):
            assert (s.from_id, s.to_id) == (a, b)
            assert np.allclose(s.waypoints[0], plan.scenario.node_xy(plan.scenario.uav(u.id), a))
            assert np.allclose(s.waypoints[-1], plan.scenario.node_xy(plan.scenario.uav(u.id), b))
            assert np.all(s.speeds <= plan.params.v_max_mps + 1e-9)
        assert u.time_s == sum(s.hover_s + s.duration_s for s in u.segments)
