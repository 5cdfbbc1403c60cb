"""order_points on scenarios and the ``ebtas route`` command."""
from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from ebtas_mav.cli import main
from ebtas_mav.cli.route import routes_from_groups
from ebtas_mav.cli.scenario import scenario_info
from ebtas_mav.errors import AssignmentError, ScenarioError
from ebtas_mav.generate import make_scenario
from ebtas_mav.routing import Route, order_points, route_weights
from ebtas_mav.routing.tsp import path_cost
from ebtas_mav.scenario import save_scenario


def scenario(k=8, q=None, seed=2, uavs=1):
    q = np.random.default_rng(seed).uniform(50, 500, k) if q is None else q
    return make_scenario("test", q, uavs, seed)


def test_route_is_the_least_weight_order():
    s = scenario(7)
    uav = s.uavs[0]
    ids = list(s.point_ids)
    route = order_points(s, uav, ids)
    assert isinstance(route, Route) and route.uav_id == uav.id
    assert route.nodes[0] == uav.start_id and route.nodes[-1] == uav.end_id
    assert sorted(route.point_ids) == sorted(ids)
    _, w = route_weights(s, uav, ids)
    best = min(path_cost(w, [0, *p, len(ids) + 1]) for p in itertools.permutations(range(1, len(ids) + 1)))
    assert route.weight == pytest.approx(best, rel=1e-12)
    xy = [s.node_xy(uav, n) for n in route.nodes]
    assert route.length_m == pytest.approx(sum(np.linalg.norm(b - a) for a, b in zip(xy[:-1], xy[1:])))


def test_zero_data_gives_the_shortest_open_path():
    s = scenario(8, q=np.zeros(8), seed=4)
    uav = s.uavs[0]
    route = order_points(s, uav, s.point_ids)
    start, end = np.array(uav.start), np.array(uav.end)
    best = np.inf
    for perm in itertools.permutations(s.point_ids):
        pts = [start] + [s.point(p).xy for p in perm] + [end]
        best = min(best, sum(np.linalg.norm(b - a) for a, b in zip(pts[:-1], pts[1:])))
    assert route.length_m == pytest.approx(best, rel=1e-12)


def test_route_through_many_points_uses_the_heuristic_and_stays_valid():
    s = scenario(40, seed=6)
    route = order_points(s, "a", s.point_ids)
    assert len(route.nodes) == 42 and sorted(route.point_ids) == sorted(s.point_ids)
    assert route.weight == pytest.approx(order_points(s, "a", s.point_ids, method="lkh").weight)
    assert route.weight <= order_points(s, "a", s.point_ids, method="local").weight + 1e-9


def test_empty_group_flies_start_to_end():
    s = scenario(3)
    route = order_points(s, s.uavs[0], [])
    assert route.nodes == ("sI", "sF")
    assert route.length_m == pytest.approx(np.linalg.norm(np.subtract(s.uavs[0].end, s.uavs[0].start)))
    assert route.weight == pytest.approx(route.length_m * 8.7355, rel=1e-3)


def test_bad_groups_name_the_point():
    s = scenario(3)
    with pytest.raises(AssignmentError, match="'s2' appears twice"):
        order_points(s, "a", ["s1", "s2", "s2"])
    with pytest.raises(ScenarioError, match="'s99'"):
        order_points(s, "a", ["s1", "s99"])


def test_routes_json_uses_scenario_ids():
    s = scenario(12, uavs=2, seed=3)
    ids = s.point_ids
    routes = routes_from_groups(s, {"a": ids[:5], "b": ids[5:]})
    data = [r.to_dict() for r in routes]
    info = scenario_info(s)
    assert [d["id"] for d in data] == [u["id"] for u in info["uavs"]]
    known = {p["id"] for p in info["cruise_points"]}
    for d, u in zip(data, info["uavs"]):
        assert d["route"][0] == u["start_id"] and d["route"][-1] == u["end_id"]
        assert set(d["route"][1:-1]) <= known
        assert set(d.keys()) == {"id", "route", "length_m", "weight"}
    json.dumps(data)


def test_route_command(tmp_path, capsys):
    from ebtas_mav import assignment

    s = scenario(12, uavs=2, seed=3)
    path = save_scenario(s, tmp_path / "s.toml")
    assert main(["route", str(path), "--strategy", "region", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    groups = assignment.get_strategy("region", seed=0).assign(s).groups
    assert [u["id"] for u in data["uavs"]] == ["a", "b"]
    for u in data["uavs"]:
        assert sorted(u["route"][1:-1]) == sorted(groups[u["id"]])
        assert u["weight"] == pytest.approx(order_points(s, u["id"], groups[u["id"]]).weight)
    assert main(["route", str(path), "--strategy", "region"]) == 0
    text = capsys.readouterr().out
    assert "sI -> " in text and "total:" in text
    assert main(["route", str(path), "--strategy", "no-such-strategy"]) == 2
    assert "no-such-strategy" in capsys.readouterr().err


def test_planner_weights_from_its_leg_matrices_equal_the_hybrid_weights():
    # the planner orders with W taken from its straight-leg matrices instead of integrating again: the same
    # matrix as routing.route_weights, so the same visit order
    from ebtas_mav.generate import random_scenario
    from ebtas_mav.planner import LegEstimator

    s = random_scenario(30, 3, seed=4)
    est = LegEstimator(s)
    uav = s.uavs[1]
    ids = list(s.point_ids[3:17:2]) + [s.point_ids[0]]
    _, expected = route_weights(s, uav, ids)
    np.testing.assert_allclose(est.route_weights(uav, ids), expected, rtol=1e-12)
    assert est.order(uav, ids) == order_points(s, uav, ids).nodes
    with pytest.raises(ValueError, match="shape"):
        order_points(s, uav, ids, weights=expected[:-1, :-1])
