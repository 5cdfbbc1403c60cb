"""The fleet planner end to end on small scenarios: totals, P0, evaluator checks, cache, determinism, CLI."""
import json
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from ebtas_mav.cli import main
from ebtas_mav.generate import random_scenario
from ebtas_mav.plan import load_plan, p0_objective, save_plan
from ebtas_mav.planner import PlannerOptions, plan_fleet
from ebtas_mav.physics.propulsion import min_energy_per_metre
from ebtas_mav.trajectory import evaluate_segment, optimise_segment


@pytest.fixture(scope="module")
def small():
    return random_scenario(8, 2, seed=3, q_range=(50, 300), map_m=1200.0, gbs_spacing_m=500.0)


@pytest.fixture(scope="module")
def small_plan(small):
    return plan_fleet(small, "ebtas", seed=0, workers=1)


def test_every_point_once_and_routes_share_start_end(small, small_plan):
    visited = [p for u in small_plan.uavs for p in u.points]
    assert sorted(visited) == sorted(small.point_ids)
    for u in small_plan.uavs:
        uav = small.uav(u.id)
        assert u.route[0] == uav.start_id and u.route[-1] == uav.end_id
        assert len(u.points) <= small.c_max
        assert [s.from_id for s in u.segments] == list(u.route[:-1])
        assert [s.to_id for s in u.segments] == list(u.route[1:])


def test_totals_and_objective_are_sums_of_legs(small, small_plan):
    for u in small_plan.uavs:
        assert u.time_s == pytest.approx(sum(s.duration_s + s.hover_s for s in u.segments))
        assert u.energy_j == pytest.approx(sum(s.energy_j for s in u.segments))
        assert u.energy_j == pytest.approx(sum(u.energy_breakdown_j.values()))
        assert u.distance_m >= u.straight_distance_m - 1e-6
        # no flight can beat the physical bound on the straight-line length
        assert u.energy_breakdown_j["flight"] >= 0.999 * min_energy_per_metre(small.params) * u.straight_distance_m
        for s in u.segments:
            assert s.processed_bits >= s.q_bits * (1 - 1e-4)
    t = np.array([u.time_s for u in small_plan.uavs])
    e = np.array([u.energy_j for u in small_plan.uavs])
    by_hand = e.sum() + small.params.lambda_balance * np.abs(t - t.mean()).sum()
    assert small_plan.objective == pytest.approx(by_hand)
    assert small_plan.objective == pytest.approx(p0_objective(t, e, small.params))


def test_every_leg_passes_the_independent_evaluator(small, small_plan):
    """Every planned leg joins its two route nodes within V_max, and solved again from the same inputs (the
    plan keeps no GBS-side processing, which the evaluator needs) passes the evaluator with the plan's energy."""
    margin = small_plan.info["data_margin"]
    for u in small_plan.uavs:
        uav = small.uav(u.id)
        for s in u.segments:
            a, b = small.node_xy(uav, s.from_id), small.node_xy(uav, s.to_id)
            np.testing.assert_allclose(s.waypoints[0], a, atol=1e-6)
            np.testing.assert_allclose(s.waypoints[-1], b, atol=1e-6)
            assert np.all(s.speeds <= small.params.v_max_mps * (1 + 1e-6))
            seg = optimise_segment(a, b, s.q_bits * (1 + margin), small.gbs_xy, small.params, from_id=s.from_id,
                                   to_id=s.to_id)
            ev = evaluate_segment(seg, small.gbs_xy, small.params, start_xy=a, end_xy=b)
            assert ev.ok, (u.id, s.from_id, s.to_id, ev)
            assert seg.processed_bits >= s.q_bits * (1 + margin) * (1 - 1e-4)
            assert seg.energy_j == pytest.approx(s.energy_j - s.energy_breakdown_j.get("hover", 0.0), rel=1e-6)


def test_legs_never_solved_twice(small, small_plan):
    legs = sum(len(u.segments) for u in small_plan.uavs)
    assert small_plan.info["legs_solved"] >= legs
    plain = plan_fleet(small, "region", workers=1)
    assert plain.info["legs_solved"] == sum(len(u.segments) for u in plain.uavs)


def test_outer_loop_not_worse_than_plain_ebtas(small, small_plan):
    plain = plan_fleet(small, "ebtas", seed=0, workers=1, options=PlannerOptions(outer_loop=False))
    assert small_plan.objective <= plain.objective * (1 + 1e-9)


def test_same_seed_same_plan_and_any_executor(small, small_plan, tmp_path):
    with ThreadPoolExecutor(2) as pool:
        again = plan_fleet(small, "ebtas", seed=0, executor=pool)
    a, b = small_plan.to_dict(), again.to_dict()
    a.pop("info"), b.pop("info")
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def test_plan_json_round_trip(small_plan, tmp_path):
    path = save_plan(small_plan, tmp_path / "plan.json")
    back = load_plan(path)
    assert back.to_dict() == json.loads(path.read_text())
    assert back.objective == small_plan.objective
    data = json.loads(path.read_text())
    for key in ("version", "strategy", "scenario", "origin", "params", "objective", "uavs"):
        assert key in data
    seg = data["uavs"][0]["segments"][0]
    for key in ("from", "to", "duration_s", "energy_j", "q_bits", "processed_bits", "waypoints_enu_m", "durations_s"):
        assert key in seg
    assert data["params"]["v_max_mps"] == small_plan.scenario.vehicle.hold_speed_mps  # V_max from the vehicle


@pytest.mark.slow
def test_cli_plan_writes_outputs_and_keeps_them_on_bad_input(small, tmp_path, capsys):
    from ebtas_mav.scenario import save_scenario

    scen = save_scenario(small, tmp_path / "s.toml")
    out = tmp_path / "out"
    assert main(["plan", str(scen), "--out", str(out), "--workers", "1"]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"plan.json", "summary.txt", "trajectories.png", "speed-rate.png"} <= names
    before = (out / "plan.json").read_bytes()
    bad = tmp_path / "bad.toml"
    bad.write_text(scen.read_text().replace("q_mbit = ", "q_mbit = -", 1))
    assert main(["plan", str(bad), "--out", str(out)]) == 2
    assert (out / "plan.json").read_bytes() == before


@pytest.mark.slow
def test_cli_plan_draws_its_figures_on_the_pool_as_in_this_process(small, tmp_path):
    """With a pool the figures are drawn by a worker beside the flights: the same PNG bytes as drawn here from
    the plan the command wrote."""
    from ebtas_mav.cli.plan import plan_figures
    from ebtas_mav.scenario import save_scenario

    scen = save_scenario(small, tmp_path / "s.toml")
    out = tmp_path / "out"
    assert main(["plan", str(scen), "--out", str(out), "--workers", "2", "--no-missions"]) == 0
    here = plan_figures(load_plan(out / "plan.json"))
    assert set(here) == {"trajectories.png", "speed-rate.png"}
    for name, png in here.items():
        assert (out / name).read_bytes() == png, name


@pytest.mark.slow
def test_cli_compare_and_sweep_q(small, tmp_path, capsys):
    from ebtas_mav.scenario import save_scenario

    scen = save_scenario(small, tmp_path / "s.toml")
    out = tmp_path / "cmp"
    assert main(["compare", str(scen), "--out", str(out), "--workers", "1"]) == 0
    comp = json.loads((out / "comparison.json").read_text())
    assert set(comp["strategies"]) == {"region", "shortest", "ebtas"}
    assert comp["figures"] == "flyable"
    for name, row in comp["strategies"].items():
        # the table's figures are the plan file's flyable ones (the exported mission as the vehicle flies it),
        # each at least the idealised optimum's time
        plan = load_plan(out / f"plan-{name}.json")
        flyable = {u.id: u for u in plan.flyable.uavs}
        assert row["total_energy_j"] == pytest.approx(sum(u.energy_j for u in flyable.values()))
        assert row["avg_time_s"] == pytest.approx(np.mean([u.time_s for u in flyable.values()]))
        assert all(flyable[u.id].time_s > u.time_s for u in plan.uavs)
        assert [u["id"] for u in row["uavs"]] == [u.id for u in small.uavs]
    ideal = tmp_path / "ideal"
    assert main(["compare", str(scen), "--out", str(ideal), "--workers", "1", "--figures", "ideal"]) == 0
    comp = json.loads((ideal / "comparison.json").read_text())
    for name, row in comp["strategies"].items():
        plan = load_plan(ideal / f"plan-{name}.json")
        assert row["total_energy_j"] == pytest.approx(sum(u.energy_j for u in plan.uavs))
        assert row["avg_time_s"] == pytest.approx(np.mean([u.time_s for u in plan.uavs]))
    assert "completion time (s)" in capsys.readouterr().out
    sweep = tmp_path / "sq"
    assert main(["sweep-q", str(scen), "--q-mbit", "0,300", "--out", str(sweep), "--workers", "1"]) == 0
    rows = json.loads((sweep / "sweep-q.json").read_text())
    for name, series in rows.items():
        # more data per point can only cost more energy and time (Fig. 6)
        assert series[1]["total_energy_j"] > series[0]["total_energy_j"], name
        assert series[1]["avg_time_s"] >= series[0]["avg_time_s"], name
    assert (sweep / "sweep-q.png").stat().st_size > 10000
    assert main(["sweep-q", str(scen), "--q-mbit", "a,b", "--out", str(sweep)]) == 2
