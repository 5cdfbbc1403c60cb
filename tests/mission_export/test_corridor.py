"""The exported missions keep the flown track on the planned path (mission_export.corridor).

The deviation is measured independently of the shaping: the exported items flown by the full navigation model
(``mission_export.flown.predict_flight``, the stepping flight, not the shaping's per-piece curves), every
sample at flight altitude against the plan's own waypoints, by plain point-to-segment geometry written here.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ebtas_mav.handmade import synthetic_plan
from ebtas_mav.vehicle.commands import NAV_SPLINE_WAYPOINT, NAV_WAYPOINT
from ebtas_mav.vehicle.navigation import Navigator
from ebtas_mav.vehicle import VehicleProfile
from mission_export.corridor import _piece_curve, shape_path, turn_angles_deg
from mission_export.export import ExportOptions, build_missions, plan_vehicle
from mission_export.flown import nav_items, predict_flight
from mission_export.timed_path import TimedPath

CORRIDOR = 10.0


def distance_to_path(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Distance of each point from the polyline, one segment at a time."""
    best = np.full(len(points), np.inf)
    for a, b in zip(path[:-1], path[1:]):
        ab = b - a
        u = np.clip(((points - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(points - (a + u[:, None] * ab), axis=1))
    return best


def flown_deviation(plan, options: ExportOptions | None = None) -> dict[str, float]:
    """Per UAV: the largest distance of the model's flown track at altitude from the UAV's planned path."""
    out = {}
    for uid, mission in build_missions(plan, options).items():
        track = predict_flight(mission.items, plan_vehicle(plan))
        start = np.asarray(plan.scenario.uav(uid).start, float)
        xy = np.column_stack([track.east, track.north]) + start
        high = track.up >= plan.params.h_uav_m - 0.5
        planned = np.vstack([s.waypoints for s in plan.uav(uid).segments])
        out[uid] = float(distance_to_path(xy[high], planned).max())
    return out


@pytest.fixture(scope="module")
def wavy():
    return synthetic_plan(11, points=5, uavs=2, waits=False)


def test_the_wavy_plans_track_stays_in_the_corridor_only_when_shaped(wavy):
    shaped = flown_deviation(wavy)
    unshaped = flown_deviation(wavy, ExportOptions(corridor_m=None))
    assert max(shaped.values()) <= CORRIDOR, shaped
    assert max(unshaped.values()) > CORRIDOR, unshaped     # the shaping is what keeps it there


@pytest.mark.slow
def test_an_exported_fig7_mission_stays_in_the_corridor():
    from ebtas_mav.planner import PlannerOptions, plan_fleet
    from ebtas_mav.scenario import load_scenario

    scenario = load_scenario(Path(__file__).parents[2] / "examples" / "paper-2uav-fig7.toml")
    plan = plan_fleet(scenario, "ebtas", workers=1, options=PlannerOptions(outer_loop=False))
    shaped = flown_deviation(plan)
    assert max(shaped.values()) <= CORRIDOR, shaped
    assert max(flown_deviation(plan, ExportOptions(corridor_m=None)).values()) > 50.0   # 150 m on SITL and model


def reversal_path():
    """A 180-degree turn between 300 m pieces at 15 m/s: start, a shape point, the turn (a cruise point), back."""
    xy = np.array([[0.0, 0.0], [300.0, 0.0], [600.0, 0.0], [300.0, 20.0], [0.0, 20.0]])
    n = len(xy) - 1
    speed = np.full(n, 15.0)
    lengths = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    path = TimedPath(xy, np.zeros(n + 1), lengths / speed, speed, ("s", None, "p", None, "e"),
                     np.concatenate([[0], np.cumsum(lengths / speed)]), np.array([0, 0, 1, 1]))
    return path, [xy[:3], xy[2:]]


def fly_shaped(path, plain):
    from ebtas_mav.scenario import Origin
    from mission_export.items import ItemOptions, build_items

    items = build_items(path, path.xy[0], 100.0, Origin(47.0, 8.0, 400.0), ItemOptions(), plain)
    track = predict_flight(items, VehicleProfile())
    high = track.up >= 99.5
    return items, np.column_stack([track.east, track.north])[high], track.speed[high]


@pytest.mark.parametrize("plain_reversals", [True, False])
def test_a_reversal_is_flown_over_plain_waypoints(plain_reversals, monkeypatch):
    """A 180-degree turn (a spline reversal was overshot by 15 m on ArduCopter SITL): its point and the next are
    plain waypoints, every other point but the stop a spline; the model's flight turns within the corridor
    either way (the model flies a spline reversal through the point)."""
    import mission_export.corridor as corridor

    monkeypatch.setattr(corridor, "PLAIN_REVERSALS", plain_reversals)
    path, legs = reversal_path()
    assert turn_angles_deg(path.xy)[2] > corridor.REVERSAL_DEG
    shaped, plain, info = shape_path(path, legs, 6.0)
    corner = int(np.flatnonzero(np.all(np.isclose(shaped.xy, [600.0, 0.0]), axis=1))[0])
    items, flown, speed = fly_shaped(shaped, plain)
    assert distance_to_path(flown, path.xy).max() <= CORRIDOR
    nav = [it.command for it in items if it.command in (NAV_WAYPOINT, NAV_SPLINE_WAYPOINT)][1:]
    assert nav.count(NAV_WAYPOINT) == int(plain[1:].sum()) and plain[-1]
    assert (plain[corner] and plain[corner + 1]) == plain_reversals
    assert plain[1:-1].sum() == (2 if plain_reversals else 0)
    if plain_reversals:     # a plain reversal is a stop: the model turns there at rest
        at = int(np.argmin(np.linalg.norm(flown - [600.0, 0.0], axis=1)))
        assert speed[at] < 0.5


@pytest.mark.parametrize("seed", range(6))
def test_the_piece_curve_is_the_models_curve(seed):
    """The shaping's per-piece curve equals that piece of Navigator._curve over the whole run."""
    rng = np.random.default_rng(seed)
    points = np.cumsum(rng.normal(0, 80, (7, 2)), axis=0)
    spline = rng.random(6) < 0.7
    nav = Navigator([], VehicleProfile(), (0.0, 0.0, 0.0))
    xy, s, s_points = nav._curve(points, spline, nav.fit.spline_tangent_gain)
    for j in range(len(points) - 1):
        lo, hi = max(0, j - 1), min(len(points) - 1, j + 2)
        piece = _piece_curve(tuple(points[lo:hi + 1].ravel()), tuple(bool(f) for f in spline[lo:hi]), j - lo)
        sel = (s >= s_points[j] - 1e-9) & (s <= s_points[j + 1] + 1e-9)
        want = np.vstack([points[j], xy[sel], points[j + 1]])
        # the same curve: each point of one lies on the other
        assert distance_to_path(piece, want).max() < 1e-6 and distance_to_path(want, piece).max() < 1e-6


def test_px4_and_unshaped_exports_are_not_touched(wavy):
    plain = build_missions(wavy, ExportOptions(waypoint_kind="waypoint"))
    for m in plain.values():
        assert all(it.command != NAV_SPLINE_WAYPOINT for it in m.items)
    unshaped = build_missions(wavy, ExportOptions(corridor_m=None))
    for m in unshaped.values():
        nav = [it.command for it in m.items if it.command in (NAV_WAYPOINT, NAV_SPLINE_WAYPOINT)][1:]
        assert set(nav) == {NAV_SPLINE_WAYPOINT}


def test_a_plan_is_exported_as_its_flyable_figures_were_flown(wavy):
    """build_missions of a plan with flyable figures shapes to the corridor recorded with them; a plan from before
    the shaping (no corridor recorded) is exported unshaped, as its figures were flown."""
    import dataclasses

    from mission_export.export import commanded_plan
    from mission_export.flyable import attach_flyable

    flyable = attach_flyable(wavy, iterations=0)
    assert flyable.flyable.corridor_m == CORRIDOR
    shaped = build_missions(flyable)
    for fu in flyable.flyable.uavs:
        assert len(shaped[fu.id].items) == fu.items
    old = dataclasses.replace(flyable, flyable=dataclasses.replace(flyable.flyable, corridor_m=None))
    unshaped = build_missions(commanded_plan(wavy, flyable.flyable.speed_scales), ExportOptions(corridor_m=None))
    for uid, m in build_missions(old).items():
        assert [it.same_as(jt) for it, jt in zip(m.items, unshaped[uid].items)] == [True] * len(m.items)
        assert len(m.items) == len(unshaped[uid].items) <= len(shaped[uid].items)
        assert len(m.items) < len(shaped[uid].items) or any(
            not it.same_as(jt) for it, jt in zip(m.items, shaped[uid].items))      # shaping changed the mission


def test_a_split_keeps_clear_of_other_cruise_points():
    """A shape point where another UAV's cruise point is would be taken for a visit of it (the mock captured that
    point's data and mis-counted a leg): the split moves along the piece, the piece's time is kept."""
    from mission_export.corridor import split_pieces

    xy = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 80.0]])
    path = TimedPath(xy, np.zeros(3), np.array([10.0, 8.0]), np.array([10.0, 10.0]), ("s", None, "e"),
                     np.array([0.0, 10.0, 18.0]), np.array([0, 0]))
    plain = np.zeros(3, bool)
    free, _ = split_pieces(path, [0], plain)
    assert np.allclose(free.xy[1], [50.0, 0.0])
    foreign = np.array([[51.0, 1.5]])
    moved, flags = split_pieces(path, [0], plain, avoid=foreign, clear_m=7.0)
    assert np.hypot(*(moved.xy[1] - foreign[0])) > 7.0 and moved.xy[1][1] == 0.0
    assert moved.durations_s[:2].sum() == pytest.approx(10.0) and len(flags) == 4
    f = moved.xy[1][0] / 100.0
    assert moved.durations_s[0] == pytest.approx(10.0 * f) and moved.planned_arrival_s[1] == pytest.approx(10.0 * f)
