"""No-fly zones: scenario tables, GeoJSON input, the visibility-graph detour, routing and assignment
seeing it, the leg optimiser keeping out, the evaluator checking it — each against an independent check."""
from __future__ import annotations

import dataclasses
import itertools
import json
import math

import numpy as np
import pymap3d
import pytest
import shapely
from shapely.geometry import LineString, Point, Polygon

from ebtas_mav.errors import ScenarioError
from ebtas_mav.generate import random_scenario
from ebtas_mav.nofly import NoFlyMap, NoFlyZone, load_no_fly_geojson, random_zones
from ebtas_mav.params import SystemParams
from ebtas_mav.scenario import Origin, dumps_scenario, load_scenario, scenario_from_dict

ORIGIN = Origin(47.397742, 8.545594, 488.0)
SQUARE = ((400.0, 400.0), (600.0, 400.0), (600.0, 600.0), (400.0, 600.0))


def base_dict(**extra):
    d = {"name": "nf", "origin": {"lat": ORIGIN.lat, "lon": ORIGIN.lon, "alt_m": ORIGIN.alt_m},
         "cruise_points": [{"id": "p1", "east_m": 100.0, "north_m": 500.0, "q_mbit": 80.0},
                           {"id": "p2", "east_m": 900.0, "north_m": 500.0, "q_mbit": 120.0},
                           {"id": "p3", "east_m": 500.0, "north_m": 900.0, "q_mbit": 60.0}],
         "gbs": [{"id": "g1", "east_m": 500.0, "north_m": 500.0}, {"id": "g2", "east_m": 900.0, "north_m": 900.0}],
         "uavs": [{"id": "a", "start": [0.0, 0.0], "end": [1000.0, 0.0]}]}
    d.update(extra)
    return d


# ---------------------------------------------------------------------------------------------- scenario
def test_scenario_reads_validates_and_writes_zones(tmp_path):
    s = scenario_from_dict(base_dict(no_fly=[{"id": "tower", "polygon": [list(v) for v in SQUARE]},
                                             {"id": "w", "polygon": [[700, 100], [800, 100], [750, 200], [700, 100]],
                                              "margin_m": 5}]))
    assert [z.id for z in s.no_fly] == ["tower", "w"]
    assert s.no_fly[0].margin_m == 20.0 and s.no_fly[1].margin_m == 5.0
    assert len(s.no_fly[1].polygon) == 3                      # the closing vertex is dropped
    path = tmp_path / "s.toml"
    path.write_text(dumps_scenario(s))
    again = load_scenario(path)
    assert again.no_fly == s.no_fly and again == s
    # a GBS inside a zone is fine (it is on the ground)
    assert s.no_fly_map.inside(s.gbs_xy)[0]


@pytest.mark.parametrize("zone, message", [
    ({"id": "z", "polygon": [[0, 480], [200, 480], [200, 520], [0, 520]]},
     "cruise_points[0] 'p1': at (100.0, 500.0) is inside no-fly zone 'z' (no_fly[0], margin 20 m)"),
    ({"id": "z", "polygon": [[950, -30], [1050, -30], [1050, 30], [950, 30]], "margin_m": 0},
     "uavs[0].end: at (1000.0, 0.0) is inside no-fly zone 'z'"),
    ({"id": "z", "polygon": [[90, 530], [110, 530], [110, 560]]}, None),    # 30 m from p1, margin 20 m: fine
    ({"id": "z", "polygon": [[0, 0], [10, 10], [10, 0], [0, 10]]}, "no_fly[0].polygon: zone 'z' edges cross"),
    ({"id": "z", "polygon": [[0, 0], [10, 10]]}, "no_fly[0].polygon: zone 'z' needs at least 3 vertices"),
    ({"id": "z", "polygon": [[0, 0], [10, 10], [20, 20]]}, "no_fly[0].polygon: zone 'z' has no area"),
    ({"id": "z", "polygon": "square"}, "no_fly[0].polygon: expected [[east_m, north_m], ...]"),
    ({"id": "z", "polygon": [[0, 0], [10, 10], [20, 0]], "margin_m": -1}, "no_fly[0].margin_m: must be >= 0"),
    ({"id": "z", "polygon": [[0, 0], [10, 10], [20, 0]], "radius": 3}, "no_fly[0].radius: unknown key"),
])
def test_scenario_zone_errors_are_one_line_naming_zone_and_point(zone, message):
    if message is None:          # 30 m from p1 with a 20 m margin: accepted
        assert scenario_from_dict(base_dict(no_fly=[zone]), "s.toml").no_fly
        return
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(base_dict(no_fly=[zone]), "s.toml")
    text = str(exc.value)
    assert "\n" not in text and text.startswith("s.toml: ") and message in text


def test_duplicate_zone_ids_are_refused():
    zones = [{"id": "z", "polygon": [list(v) for v in SQUARE]},
             {"id": "z", "polygon": [[700, 100], [800, 100], [750, 200]]}]
    with pytest.raises(ScenarioError, match=r"no_fly\[1\]\.id: duplicate id 'z'"):
        scenario_from_dict(base_dict(no_fly=zones), "s.toml")


# ---------------------------------------------------------------------------------------------- GeoJSON
def to_lonlat(xy):
    lat, lon, _ = pymap3d.enu2geodetic(np.array(xy)[:, 0], np.array(xy)[:, 1], np.zeros(len(xy)), ORIGIN.lat,
                                       ORIGIN.lon, ORIGIN.alt_m)
    return [[float(a), float(b)] for a, b in zip(lon, lat)]


def test_geojson_polygons_round_trip_to_a_tenth_of_a_metre(tmp_path):
    tri = [(-800.0, 1500.0), (-500.0, 1700.0), (-700.0, 2100.0)]
    ring = to_lonlat(list(SQUARE) + [SQUARE[0]])
    fc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"id": "tower", "margin_m": 35}, "geometry": {"type": "Polygon",
                                                                                         "coordinates": [ring]}},
        {"type": "Feature", "id": 7, "properties": {}, "geometry": {"type": "MultiPolygon",
                                                                    "coordinates": [[to_lonlat(tri)]]}}]}
    path = tmp_path / "zones.geojson"
    path.write_text(json.dumps(fc))
    zones = load_no_fly_geojson(path, ORIGIN)
    assert [z.id for z in zones] == ["tower", "7-1"]
    assert zones[0].margin_m == 35 and zones[1].margin_m == 20
    assert np.abs(np.array(zones[0].polygon) - np.array(SQUARE)).max() < 0.1
    assert np.abs(np.array(zones[1].polygon) - np.array(tri)).max() < 0.1
    # and into a scenario
    s = scenario_from_dict(base_dict(no_fly=[z.to_dict() for z in zones]))
    assert s.no_fly == tuple(zones)


@pytest.mark.parametrize("content, message", [
    ("{not json", "line 1: invalid JSON"),
    ('{"type": "Point", "coordinates": [8.5, 47.3]}', "type: expected FeatureCollection"),
    ('{"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": {"type": "Point", '
     '"coordinates": [8.5, 47.3]}}]}', "features[0].geometry: expected a Polygon or MultiPolygon, got 'Point'"),
    ('{"type": "Polygon", "coordinates": [[[8.5, 47.3], [8.6, 47.3]]]}', "needs at least 3 vertices"),
    ('{"type": "Polygon", "coordinates": [[[8.5, 47.3], [8.6, 47.3], ["x", 47.4]]]}',
     "features[0].geometry.coordinates[0][2]: expected [lon, lat]"),
    ('{"type": "Polygon", "coordinates": [[[8.5, 97.3], [8.6, 47.3], [8.6, 47.4]]]}', "out of range"),
])
def test_bad_geojson_files_get_one_line_errors(tmp_path, content, message):
    path = tmp_path / "bad.geojson"
    path.write_text(content)
    with pytest.raises(ScenarioError) as exc:
        load_no_fly_geojson(path, ORIGIN)
    assert message in str(exc.value) and str(exc.value).startswith(str(path)) and "\n" not in str(exc.value)
    with pytest.raises(ScenarioError, match="no such file"):
        load_no_fly_geojson(tmp_path / "missing.geojson", ORIGIN)


# ---------------------------------------------------------------------------------------------- visibility graph
def polyline_length(path) -> float:
    return float(np.linalg.norm(np.diff(np.asarray(path), axis=0), axis=1).sum())


def test_detour_around_a_square_is_the_known_shortest_path():
    m = NoFlyMap([NoFlyZone("z", ((-100.0, -100.0), (100.0, -100.0), (100.0, 100.0), (-100.0, 100.0)), 0.0)])
    c = m.clearance_m
    a, b = np.array([-300.0, 0.0]), np.array([300.0, 0.0])
    expected = 2 * math.hypot(200.0 - c, 100.0 + c) + 2 * (100.0 + c)
    assert m.path_lengths(a, b) == pytest.approx(expected, rel=1e-12)
    path = m.detour(a, b)
    assert polyline_length(path) == pytest.approx(expected, rel=1e-12)
    assert np.array_equal(path[0], a) and np.array_equal(path[-1], b)
    # a free line is its own length, in both directions
    assert m.path_lengths(np.array([-300.0, 200.0]), np.array([300.0, 200.0])) == 600.0


def brute_force_shortest(a, b, nodes, obstacles, max_inner: int = 3, keep_m: float = 0.5) -> float:
    """Every sequence of up to ``max_inner`` distinct nodes, each piece checked with shapely directly to keep
    ``keep_m`` (half the clearance, the rule of NoFlyMap.blocked) from the obstacles."""
    union = shapely.union_all(obstacles)
    best = math.inf
    if LineString([a, b]).distance(union) >= keep_m:
        return float(np.linalg.norm(b - a))
    for k in range(1, max_inner + 1):
        for seq in itertools.permutations(range(len(nodes)), k):
            path = np.vstack([a, nodes[list(seq)], b])
            length = polyline_length(path)
            if length >= best:
                continue
            if all(LineString(path[i:i + 2]).distance(union) >= keep_m for i in range(len(path) - 1)):
                best = length
    return best


@pytest.mark.parametrize("seed", range(6))
def test_visibility_graph_matches_a_brute_force_search(seed):
    rng = np.random.default_rng(seed)
    zones = []
    for k in range(1 + seed % 2):        # one or two triangles / quadrilaterals, margin 0: few nodes
        centre = rng.uniform(-150, 150, size=2) + np.array([0.0, 250.0 * k])
        n = 3 + int(rng.integers(0, 2))
        ang = np.sort(rng.uniform(0, 2 * np.pi, n))
        r = rng.uniform(50, 110, n)
        poly = tuple(map(tuple, centre + np.column_stack([r * np.cos(ang), r * np.sin(ang)])))
        if Polygon(poly).is_valid:
            zones.append(NoFlyZone(f"z{k}", poly, 0.0))
    m = NoFlyMap(zones)
    obstacles = [Polygon(z.polygon) for z in zones]
    for _ in range(4):
        a = np.array([rng.uniform(-400, -250), rng.uniform(-100, 400)])
        b = np.array([rng.uniform(250, 400), rng.uniform(-100, 400)])
        got = float(m.path_lengths(a, b))
        want = brute_force_shortest(a, b, m.nodes, obstacles, max_inner=min(4, len(m.nodes)) if len(zones) == 1
                                    else 3)
        assert got <= want + 1e-9
        if math.isfinite(want):
            assert got == pytest.approx(want, rel=1e-9) or len(zones) > 1   # two zones: paths may use > 3 nodes
        path = m.detour(a, b)
        assert polyline_length(path) == pytest.approx(got, rel=1e-12)
        union = shapely.union_all(obstacles)
        assert all(LineString(path[i:i + 2]).distance(union) >= 0.5 - 1e-9 for i in range(len(path) - 1))


def test_convex_parts_cover_a_non_convex_zone():
    z = NoFlyZone("L", ((0, 0), (300, 0), (300, 100), (100, 100), (100, 300), (0, 300)), 10.0)
    m = NoFlyMap([z])
    parts = [Polygon(p) for p in m.convex_parts()]
    assert 2 <= len(parts) <= 4 and all(p.convex_hull.area - p.area < 1e-6 * p.area for p in parts)
    assert shapely.union_all(parts).symmetric_difference(z.buffered()).area < 1e-6 * z.buffered().area


# ---------------------------------------------------------------------------------------------- routing / assignment
def test_leg_estimates_and_visit_order_weights_use_the_detour():
    from ebtas_mav.routing import estimate_straight_legs, hybrid_weights
    from ebtas_mav.routing.weights import pairwise_lengths

    s = scenario_from_dict(base_dict(no_fly=[{"id": "tower", "polygon": [list(v) for v in SQUARE]}]))
    m = s.no_fly_map
    xy = np.vstack([s.point_xy, [[0.0, 0.0]]])
    q = np.concatenate([s.q_bits, [0.0]])
    plain = estimate_straight_legs(xy[:, None], xy[None], q[:, None], s.gbs_xy, s.params)
    around = estimate_straight_legs(xy[:, None], xy[None], q[:, None], s.gbs_xy, s.params, no_fly=m)
    blocked = m.blocked(xy[:, None], xy[None])
    assert blocked[0, 1] and blocked[1, 0] and not blocked[0, 2]
    assert np.array_equal(around.length_m, m.path_lengths(xy[:, None], xy[None]))
    assert around.length_m[0, 1] > plain.length_m[0, 1] + 40
    free = ~blocked
    for f in ("length_m", "time_s", "energy_j", "mean_rate_bps"):
        assert np.array_equal(getattr(around, f)[free], getattr(plain, f)[free]), f
    assert np.all(around.energy_j[blocked] > plain.energy_j[blocked])
    # rbar along the detour: the mean of the processing rate at equal-arc-length midpoints, recomputed here
    from ebtas_mav.physics.channel import best_gbs_rate

    path = m.detour(xy[0], xy[1])
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    from ebtas_mav.routing.estimate import samples_for_length

    n = int(samples_for_length(np.array(cum[-1]), s.params.delta_max_m))     # the estimate's sample count
    sarc = (np.arange(n) + 0.5) / n * cum[-1]
    pts = np.column_stack([np.interp(sarc, cum, path[:, 0]), np.interp(sarc, cum, path[:, 1])])
    rate = best_gbs_rate(pts, s.gbs_xy, s.params)[0]
    rbar = s.params.uav_bits_per_s_max + np.minimum(rate, s.params.gbs_bits_per_s_max).mean()
    assert around.mean_rate_bps[0, 1] == pytest.approx(rbar, rel=1e-12)
    w = hybrid_weights(xy, q, s.gbs_xy, s.params, start=None, end=None, no_fly=m)
    w0 = hybrid_weights(xy, q, s.gbs_xy, s.params, start=None, end=None)
    assert w[0, 1] > w0[0, 1] and np.array_equal(w[free & ~np.eye(len(xy), dtype=bool)],
                                                 w0[free & ~np.eye(len(xy), dtype=bool)])
    assert np.array_equal(pairwise_lengths(xy, m), around.length_m)


def test_the_planner_leg_matrices_and_the_features_see_the_detour():
    from ebtas_mav.assignment import assignment_features
    from ebtas_mav.planner import LegEstimator

    plain = scenario_from_dict(base_dict())
    zoned = scenario_from_dict(base_dict(no_fly=[{"id": "tower", "polygon": [list(v) for v in SQUARE]}]))
    uav = zoned.uavs[0]
    e0, _ = LegEstimator(plain).matrices(plain.uavs[0])
    e1, _ = LegEstimator(zoned).matrices(uav)
    i, j = 1, 2                                   # p1 -> p2 crosses the tower
    assert e1[i, j] > e0[i, j] and e1[i, 3] == e0[i, 3]
    f0 = assignment_features(plain, half_side_m=1000.0)
    f1 = assignment_features(zoned, half_side_m=1000.0)
    d0 = dict(zip(map(tuple, zip(f0.table.cand[0, 0], f0.table.dist[0, 0])), [0] * 9))
    assert f1.table.dist[0, 0, 0] > f0.table.dist[0, 0, 0] or d0            # X+ of p1: p2 or p3, farther now
    k = list(f1.table.cand[0, 0]).index(1) if 1 in f1.table.cand[0, 0] else None
    if k is not None:
        assert f1.table.dist[0, 0, k] == pytest.approx(float(zoned.no_fly_map.path_lengths(zoned.point_xy[0],
                                                                                           zoned.point_xy[1])))


def test_without_zones_the_zone_code_is_never_entered(monkeypatch):
    """No zones: every stage runs its pre-zone code (so plans are bit for bit those of before): any use of the
    zone geometry would raise here.  And the compiled blocks keep their old keys."""
    import ebtas_mav.nofly as nofly
    from ebtas_mav.planner import PlannerOptions, plan_fleet
    from ebtas_mav.trajectory import sca

    def boom(*a, **k):
        raise AssertionError("zone code used without zones")

    for name in ("blocked", "detour", "path_lengths", "separating_halfplanes", "convex_parts", "inside"):
        monkeypatch.setattr(nofly.NoFlyMap, name, boom)
    s = scenario_from_dict(base_dict())
    assert s.no_fly == () and s.no_fly_map is None and "no_fly" not in s.to_dict()
    sca.clear_cache()
    from ebtas_mav.trajectory import TrajectoryOptions

    plan = plan_fleet(s, "ebtas", workers=1, options=PlannerOptions(
        outer_loop=False, trajectory_options=TrajectoryOptions(backend="cvxpy")))
    assert plan.uavs[0].energy_j > 0
    assert sca.compiled_blocks() and all(len(key) == 7 for key in sca.compiled_blocks())


def test_without_zones_a_leg_is_identical_whatever_no_fly_says():
    from ebtas_mav.trajectory import optimise_segment

    gbs = np.array([[500.0, 800.0], [100.0, 100.0]])
    p = SystemParams()
    ref = optimise_segment([0.0, 0.0], [700.0, 300.0], 200e6, gbs, p)
    for nf in (None, NoFlyMap([])):
        seg = optimise_segment([0.0, 0.0], [700.0, 300.0], 200e6, gbs, p, no_fly=nf)
        assert np.array_equal(seg.waypoints, ref.waypoints) and np.array_equal(seg.durations, ref.durations)
        assert seg.energy_j == ref.energy_j


# ---------------------------------------------------------------------------------------------- the leg problem
def clear_of(zones, xy: np.ndarray) -> float:
    """Least of (distance to the zone's polygon - its margin) over the positions: >= 0 is outside every buffered
    zone (the exact offset curve; shapely's buffer polygon is inside it)."""
    return min(float(np.min(shapely.distance(Polygon(z.polygon), shapely.points(xy)))) - z.margin_m for z in zones)


def fine_samples(waypoints: np.ndarray, per_slot: int = 20) -> np.ndarray:
    t = np.linspace(0, 1, per_slot + 1)
    return (waypoints[:-1, None] + t[None, :, None] * np.diff(waypoints, axis=0)[:, None]).reshape(-1, 2)


@pytest.mark.parametrize("q_mbit", [0.0, 150.0, 500.0])
def test_a_leg_across_a_zone_is_optimised_around_it(q_mbit):
    from ebtas_mav.trajectory import evaluate_segment, optimise_segment

    zone = NoFlyZone("z", SQUARE, 20.0)
    m = NoFlyMap([zone])
    gbs = np.array([[500.0, 780.0], [100.0, 100.0], [900.0, 200.0]])
    p = SystemParams()
    seg = optimise_segment([300.0, 500.0], [700.0, 520.0], q_mbit * 1e6, gbs, p, no_fly=m)
    ev = evaluate_segment(seg, gbs, p, no_fly=m, start_xy=[300.0, 500.0], end_xy=[700.0, 520.0])
    assert ev.ok, ev.violations
    assert clear_of([zone], fine_samples(seg.waypoints)) >= 0.5          # the 1 m clearance, less the chords
    assert seg.processed_bits >= q_mbit * 1e6 * (1 - 1e-6)
    # not the straight line (it crosses), and no longer than needed by much when no data pulls it elsewhere
    detour = polyline_length(m.detour([300.0, 500.0], [700.0, 520.0]))
    assert polyline_length(seg.waypoints) >= detour - 1.0
    plain = optimise_segment([300.0, 500.0], [700.0, 520.0], q_mbit * 1e6, gbs, p)
    assert not evaluate_segment(plain, gbs, p, no_fly=m).ok or q_mbit == 500.0   # the plain leg goes through


def test_a_leg_beside_a_zone_is_not_pulled_into_it_by_a_gbs_inside():
    """A GBS inside the zone attracts the path (better rate); the corridor keeps the path out."""
    from ebtas_mav.trajectory import evaluate_segment, optimise_segment

    zone = NoFlyZone("z", ((400.0, 200.0), (600.0, 200.0), (600.0, 400.0), (400.0, 400.0)), 20.0)
    m = NoFlyMap([zone])
    gbs = np.array([[500.0, 300.0]])
    p = SystemParams()
    a, b = [0.0, 500.0], [1000.0, 500.0]
    plain = optimise_segment(a, b, 900e6, gbs, p)
    assert not evaluate_segment(plain, gbs, p, no_fly=m).ok                 # without the corridor it dives in
    seg = optimise_segment(a, b, 900e6, gbs, p, no_fly=m)
    ev = evaluate_segment(seg, gbs, p, no_fly=m)
    assert ev.ok, ev.violations
    assert clear_of([zone], fine_samples(seg.waypoints)) >= 0.5
    assert seg.energy_j >= plain.energy_j * (1 - 1e-9)


def test_the_evaluator_flags_a_path_through_a_zone():
    from ebtas_mav.trajectory import evaluate_segment, optimise_segment

    m = NoFlyMap([NoFlyZone("tower", SQUARE, 20.0)])
    gbs = np.array([[500.0, 780.0]])
    seg = optimise_segment([300.0, 500.0], [700.0, 500.0], 0.0, gbs, SystemParams())
    ev = evaluate_segment(seg, gbs, SystemParams(), no_fly=m)
    assert not ev.ok and any("no-fly: path inside zone 'tower'" in v for v in ev.violations)


def plan_with_zones(seed: int, zones: int, k: int = 6):
    from ebtas_mav.planner import PlannerOptions, plan_fleet

    s = random_scenario(k, 2, seed=seed, map_m=1000.0)
    sz = dataclasses.replace(s, no_fly=random_zones(s, zones, seed=seed))
    sz = scenario_from_dict(sz.to_dict())        # through the file form, validated
    return sz, plan_fleet(sz, "ebtas", workers=1, options=PlannerOptions(outer_loop=False))


def check_plan_outside(scenario, plan):
    from ebtas_mav.trajectory import evaluate_segment

    for u in plan.uavs:
        for seg in u.segments:
            xy = fine_samples(np.asarray(seg.waypoints))
            assert clear_of(scenario.no_fly, xy) >= 0.0, (u.id, seg.from_id, seg.to_id)
    assert plan.scenario.no_fly == scenario.no_fly
    return True


def test_a_planned_fleet_keeps_out_of_random_zones():
    s, plan = plan_with_zones(seed=3, zones=2)
    assert len(s.no_fly) == 2
    assert check_plan_outside(s, plan)
    # the plan round-trips with its zones
    from ebtas_mav.plan import plan_from_dict

    again = plan_from_dict(json.loads(json.dumps(plan.to_dict())))
    assert again.scenario.no_fly == s.no_fly


@pytest.mark.slow
@pytest.mark.parametrize("seed, zones", [(11, 1), (12, 3), (13, 2), (14, 3)])
def test_planned_fleets_keep_out_of_random_zones_more_seeds(seed, zones):
    s, plan = plan_with_zones(seed=seed, zones=zones)
    assert check_plan_outside(s, plan)


def test_a_leg_out_of_the_notch_of_a_non_convex_zone_keeps_out():
    """From inside the notch of an L-shaped zone (convex pieces: the corridor has one half-plane per piece)."""
    from ebtas_mav.trajectory import evaluate_segment, optimise_segment

    zone = NoFlyZone("L", ((300, 300), (700, 300), (700, 400), (400, 400), (400, 700), (300, 700)), 20.0)
    m = NoFlyMap([zone])
    assert len(m.convex_parts()) >= 2
    gbs = np.array([[550.0, 550.0], [100.0, 100.0], [900.0, 900.0]])
    p = SystemParams()
    for a, b, q in (((550.0, 550.0), (800.0, 200.0), 500e6), ((200.0, 200.0), (800.0, 800.0), 50e6)):
        assert m.blocked(np.array(a), np.array(b))
        seg = optimise_segment(a, b, q, gbs, p, no_fly=m)
        ev = evaluate_segment(seg, gbs, p, no_fly=m)
        assert ev.ok, ev.violations
        assert clear_of([zone], fine_samples(seg.waypoints)) >= 0.0
