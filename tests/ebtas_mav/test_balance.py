"""ebtas sweep-balance: which plans are made at which lambda, P0 / spread / Pareto front against independent
computations, the claim reading, and one real (tiny) sweep through the command line."""
import itertools
import json
from types import SimpleNamespace

import numpy as np
import pytest

from ebtas_mav.balance import (BalancePoint, BalanceSweep, claim_rows, parse_lambdas, pareto_front, plot_balance,
                               sweep_balance)
from ebtas_mav.cli import main
from ebtas_mav.errors import ScenarioError
from ebtas_mav.generate import random_scenario
from ebtas_mav.planner import PlannerOptions, plan_fleet
from ebtas_mav.scenario import save_scenario


# ------------------------------------------------------------------------------ with a stand-in planner
def fake_plan(times_by, energies_by, calls):
    """A stand-in ``plan_fn``: the fleet's (T_i, E_i) depend on the strategy and, for ebtas, on the lambda the
    scenario carries; every call is recorded."""
    def plan_fn(sc, strategy, seed, executor, options):
        lam = sc.params.lambda_balance
        calls.append((strategy, lam))
        key = (strategy, lam) if (strategy, lam) in times_by else strategy
        uavs = [SimpleNamespace(time_s=t, energy_j=e) for t, e in zip(times_by[key], energies_by[key])]
        return SimpleNamespace(uavs=uavs, info={"plan_wall_s": 0.0})
    return plan_fn


TIMES = {"region": (600.0, 700.0), "shortest": (500.0, 650.0), ("ebtas", 0.0): (520.0, 640.0),
         ("ebtas", 10.0): (560.0, 600.0), ("ebtas", 100.0): (580.0, 582.0)}
ENERGIES = {"region": (90e3, 95e3), "shortest": (80e3, 86e3), ("ebtas", 0.0): (79e3, 85e3),
            ("ebtas", 10.0): (81e3, 84e3), ("ebtas", 100.0): (84e3, 84.5e3)}


def run_fake(lambdas=(0.0, 10.0, 100.0), outer=True):
    calls = []
    scenario = random_scenario(6, 2, 0)
    sweep = sweep_balance(scenario, lambdas, ("region", "shortest", "ebtas"),
                          options=PlannerOptions(outer_loop=outer), plan_fn=fake_plan(TIMES, ENERGIES, calls))
    return sweep, calls


def test_baselines_planned_once_ebtas_once_per_lambda_with_that_lambda():
    sweep, calls = run_fake()
    assert sorted(calls) == sorted([("region", 0.0), ("shortest", 0.0), ("ebtas", 0.0), ("ebtas", 10.0),
                                    ("ebtas", 100.0)])
    assert len(sweep.points) == 9
    # the baseline's shared plan is read at every lambda
    assert {sweep.at("region", lam).times_s for lam in (0.0, 10.0, 100.0)} == {TIMES["region"]}
    assert not sweep.at("region", 10.0).planned_with_lambda and sweep.at("ebtas", 10.0).planned_with_lambda


def test_without_outer_loop_nothing_depends_on_lambda():
    _, calls = run_fake(outer=False)
    assert sorted(calls) == [("ebtas", 0.0), ("region", 0.0), ("shortest", 0.0)]


def test_point_figures_and_p0_match_a_direct_computation():
    sweep, _ = run_fake()
    for p in sweep.points:
        t, e = np.array(p.times_s), np.array(p.energies_j)
        assert p.total_energy_j == pytest.approx(e.sum())
        assert p.spread_s == pytest.approx(t.max() - t.min())
        assert p.max_time_s == t.max()
        assert p.balance_s == pytest.approx(np.abs(t - t.mean()).sum())
        # P0 with phi = 0 (the default): sum E + lambda sum |T - Tavg|
        assert p.objective_j == pytest.approx(e.sum() + p.lambda_balance * np.abs(t - t.mean()).sum())


def test_pareto_front_is_the_set_of_non_dominated_plans():
    sweep, _ = run_fake()
    front = pareto_front(sweep.points)
    pairs = {(p.total_energy_j, p.spread_s) for p in sweep.points}
    brute = {a for a in pairs if not any(b != a and b[0] <= a[0] and b[1] <= a[1] for b in pairs)}
    assert {(p.total_energy_j, p.spread_s) for p in front} == brute
    # ebtas lambda 0 (least energy), 10 and 100 (least spread) are the front; the baselines are dominated
    assert {(p.strategy, p.lambda_balance) for p in front} == {("ebtas", 0.0), ("ebtas", 10.0), ("ebtas", 100.0)}
    assert [p.total_energy_j for p in front] == sorted(p.total_energy_j for p in front)


def test_claim_reading_per_lambda():
    sweep, _ = run_fake()
    rows = {r[0]: r for r in claim_rows(sweep)}
    # lambda 0: ebtas has the least energy (164 < shortest's 166 kJ) but region's spread (100 s) beats its 120 s
    assert rows[0.0][5:] == ["yes", "no", "fails"]
    # lambda 10: 165 kJ < 166 kJ and 40 s < 100 s: the paper's claim holds
    assert rows[10.0][5:] == ["yes", "yes", "holds"]
    # lambda 100: spread 2 s, but 168.5 kJ > shortest's 166 kJ: fails on energy
    assert rows[100.0][5:] == ["no", "yes", "fails"]
    assert rows[100.0][2] == "shortest 166.0" and rows[100.0][4] == "region 100.0"


def test_claim_fails_on_spread_when_a_baseline_is_more_even():
    points = (BalancePoint("shortest", 1.0, False, (500.0, 505.0), (80e3, 80e3), 0.0, 0.0),
              BalancePoint("ebtas", 1.0, True, (480.0, 520.0), (78e3, 79e3), 0.0, 0.0))
    rows = claim_rows(BalanceSweep("x", (1.0,), ("shortest", "ebtas"), points))
    assert rows[0][5:] == ["yes", "no", "fails"]


@pytest.mark.parametrize("text, message", [("0,x", "comma-separated"), ("1,-2", ">= 0"), ("1,1", "twice"),
                                           ("nan", "finite")])
def test_bad_lambda_lists_are_refused(text, message):
    with pytest.raises(ScenarioError, match=message):
        parse_lambdas(text)
    assert parse_lambdas("0,1,10,100") == (0.0, 1.0, 10.0, 100.0)


def test_plot_is_written(tmp_path):
    sweep, _ = run_fake()
    path = plot_balance(sweep, tmp_path / "b.png", paper={"shortest": {"time_s": (729.9, 595.7),
                                                                       "total_energy_j": 184290.2}})
    assert path.stat().st_size > 10_000 and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ------------------------------------------------------------------------------ the real planner, tiny
def test_cli_sweep_on_a_tiny_scenario_equals_plans_made_directly(tmp_path, capsys):
    scenario = random_scenario(4, 2, 1, q_range=(50, 200), map_m=700.0, gbs_spacing_m=400.0)
    path = save_scenario(scenario, tmp_path / "s.toml")
    rc = main(["sweep-balance", str(path), "--lambda", "0,50", "--strategies", "shortest,ebtas", "--workers", "1",
               "--out", str(tmp_path / "out")])
    assert rc == 0
    data = json.loads((tmp_path / "out" / "balance.json").read_text())
    assert (tmp_path / "out" / "balance.png").exists()
    out = capsys.readouterr().out
    assert "the paper's claim" in out and "shortest" in out
    by = {(p["strategy"], p["lambda"]): p for p in data["points"]}
    assert set(by) == set(itertools.product(("shortest", "ebtas"), (0.0, 50.0)))
    for lam in (0.0, 50.0):
        import dataclasses

        sc = dataclasses.replace(scenario, params=dataclasses.replace(scenario.params, lambda_balance=lam))
        direct = plan_fleet(sc, "ebtas", workers=1)
        assert by[("ebtas", lam)]["total_energy_j"] == pytest.approx(direct.total_energy_j, rel=1e-9)
        assert by[("ebtas", lam)]["objective_j"] == pytest.approx(direct.objective, rel=1e-9)
    shortest = plan_fleet(scenario, "shortest", workers=1)
    assert by[("shortest", 50.0)]["total_energy_j"] == pytest.approx(shortest.total_energy_j, rel=1e-9)
    times = [u.time_s for u in shortest.uavs]
    assert by[("shortest", 50.0)]["spread_s"] == pytest.approx(max(times) - min(times), rel=1e-9)


def test_cli_refuses_an_unknown_strategy_before_planning(tmp_path, capsys):
    path = save_scenario(random_scenario(4, 2, 1, map_m=700.0), tmp_path / "s.toml")
    assert main(["sweep-balance", str(path), "--strategies", "ebtas,nosuch", "--out", str(tmp_path / "o")]) != 0
    assert "nosuch" in capsys.readouterr().err and not (tmp_path / "o").exists()
