"""Batteries: the vehicle profile's battery, the refusal of a plan that does not fit, the rebalance.

The figures are checked independently from plan.json: each UAV's need is the sum of its legs' energies as written
there plus the take-off climb and the landing computed here from the profile's rates and eq. 7 at hover
(P0 + Pi), against battery_wh x 3600 x (1 - reserve_fraction) of the scenario embedded in the plan.
"""
from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import pytest

from ebtas_mav.battery import (BatteryError, battery_use, check_battery, over_budget, rebalance,
                               vertical_energy_j)
from ebtas_mav.cli import main
from ebtas_mav.plan import FleetPlan, UavPlan, load_plan, save_plan
from ebtas_mav.planner import PlannerOptions, plan_fleet
from ebtas_mav.scenario import load_scenario, save_scenario, scenario_from_dict
from ebtas_mav.vehicle import VehicleProfile
from ebtas_mav.vehicle.profile import ProfileError

#: 4 points, 2 UAVs on an 800 m square (what `ebtas scenario new --preset random --points 4 --uavs 2 --q-range
#: 50,300 --map-m 800 --gbs-spacing-m 500 --seed 4` wrote): the plain EBTAS plan (no outer loop) leaves UAV a
#: 0.8 kJ over a 12.2 Wh battery, and one swap of points fits both (found by the rebalance; pinned below)
SMALL = {
    "name": "battery-small", "origin": {"lat": 47.397742, "lon": 8.545594, "alt_m": 488.0},
    "cruise_points": [{"id": "s1", "east_m": 99.4, "north_m": 225.8, "q_mbit": 295.0},
                      {"id": "s2", "east_m": 570.4, "north_m": 272.5, "q_mbit": 158.0},
                      {"id": "s3", "east_m": 121.9, "north_m": 689.2, "q_mbit": 86.0},
                      {"id": "s4", "east_m": 610.5, "north_m": 696.5, "q_mbit": 65.0}],
    "gbs": [{"id": "g1", "east_m": 150.0, "north_m": 183.5}, {"id": "g2", "east_m": 650.0, "north_m": 183.5},
            {"id": "g3", "east_m": 400.0, "north_m": 616.5}],
    "uavs": [{"id": u, "start": [0.0, 0.0], "end": [800.0, 800.0]} for u in ("a", "b")],
}
BATTERY_WH = 12.2


def small_scenario(battery_wh=BATTERY_WH):
    return scenario_from_dict({**SMALL, "vehicle": {"battery_wh": battery_wh}}, "battery-small.toml")


def independent_vertical_j(data: dict) -> float:
    """Take-off climb and landing from a plan.json's scenario: hover power P0 + Pi (eq. 7 at v = 0) plus W v_up
    climbing at WPNAV_SPEED_UP, WPNAV_SPEED_DN down to 10 m, LAND_SPEED below (profile defaults where absent)."""
    params, vehicle = data["params"], data["scenario"].get("vehicle", {})
    hover = params["p0_w"] + params["pi_w"]
    up = vehicle.get("wpnav_speed_up_cms", 250.0) / 100
    dn = vehicle.get("wpnav_speed_dn_cms", 150.0) / 100
    land = vehicle.get("land_speed_cms", 50.0) / 100
    h = params["h_uav_m"]
    return (hover + params["uav_weight_newtons"] * up) * h / up + hover * ((h - 10) / dn + 10 / land)


def independent_needs(path: Path) -> tuple[dict[str, float], float]:
    """UAV id -> need [J] and the budget [J], read from plan.json alone: its flyable figures (the exported mission
    as the vehicle flies it) where it has them, else the idealised legs."""
    data = json.loads(Path(path).read_text())
    vehicle = data["scenario"].get("vehicle", {})
    battery = vehicle.get("battery_wh", 100.0) * 3600.0
    budget = battery * (1 - vehicle.get("reserve_fraction", 0.2))
    vertical = independent_vertical_j(data)
    needs = {}
    flyable = data.get("flyable")
    for u in (flyable["uavs"] if flyable else data["uavs"]):
        legs = sum(s["energy_j"] for s in (u["legs"] if flyable else u["segments"]))
        assert legs == pytest.approx(u["energy_j"], rel=1e-9)
        needs[u["id"]] = legs + vertical
    return needs, budget


# ------------------------------------------------------------------------------------------- the profile
def test_profile_battery_fields_defaults_and_validation():
    v = VehicleProfile()
    assert (v.battery_wh, v.reserve_fraction) == (100.0, 0.2)
    assert v.battery_j == 360_000.0 and v.energy_budget_j == pytest.approx(288_000.0)
    assert VehicleProfile.from_dict({"battery_wh": 50, "reserve_fraction": 0.3}).energy_budget_j == \
        pytest.approx(50 * 3600 * 0.7)
    assert v.to_dict() == {}                                     # defaults are not written to files
    for bad in ({"battery_wh": 0}, {"battery_wh": float("nan")}, {"reserve_fraction": 1.0},
                {"reserve_fraction": -0.1}, {"battery_wh": True}):
        with pytest.raises(ProfileError, match=f"vehicle.{next(iter(bad))}"):
            VehicleProfile(**bad)


def test_scenario_vehicle_table_sets_the_battery(tmp_path):
    sc = small_scenario(42.0)
    path = save_scenario(sc, tmp_path / "s.toml")
    assert "battery_wh = 42.0" in path.read_text()
    assert load_scenario(path).vehicle.battery_wh == 42.0
    data = sc.to_dict()
    data["vehicle"]["reserve_fraction"] = 1.5
    with pytest.raises(Exception, match=r"vehicle.reserve_fraction: must be in \[0, 1\), got 1.5"):
        scenario_from_dict(data, "s.toml")


def test_vertical_energy_matches_the_independent_formula():
    sc = small_scenario()
    data = {"params": sc.params.to_dict(), "scenario": sc.to_dict()}
    assert vertical_energy_j(sc) == pytest.approx(independent_vertical_j(data), rel=1e-12)
    assert vertical_energy_j(sc) == pytest.approx(22_208.0, abs=1.0)   # 100 m: 8.74 kJ up, 13.47 kJ down


# ------------------------------------------------------------------------------------------- the check
def _synthetic_plan(energies: dict[str, float], battery_wh: float) -> FleetPlan:
    sc = small_scenario(battery_wh)
    uavs = tuple(UavPlan(u, ("sI", p, "sF"), (), 100.0, e, {"flight": e}, 1000.0, 1000.0, 0.0, 0.0)
                 for (u, e), p in zip(energies.items(), sc.point_ids))
    return FleetPlan("test", 0, sc, uavs, sum(energies.values()))


def test_check_names_each_uav_over_budget_with_its_figures():
    vertical = vertical_energy_j(small_scenario())
    budget = 10 * 3600 * 0.8                                             # 10 Wh less 20 %
    plan = _synthetic_plan({"a": budget - vertical + 3000.0, "b": budget - vertical - 1.0}, 10.0)
    assert [b.uav_id for b in over_budget(plan)] == ["a"]
    with pytest.raises(BatteryError) as err:
        check_battery(plan)
    msg = str(err.value)
    assert "\n" not in msg and err.value.exit_code == 2
    assert msg.startswith("battery: UAV a needs 31.8 kJ (planned E_i 9.6 kJ idealised + take-off and landing 22.2 kJ), "
                          "3.0 kJ (10.4 %) more than its battery allows (28.8 kJ: 10 Wh less the 20 % reserve)")
    assert "UAV b" not in msg and "--rebalance" in msg
    fits = _synthetic_plan({"a": budget - vertical, "b": 0.0}, 10.0)
    check_battery(fits)                                                  # exactly at the budget fits
    assert [round(b.fraction, 3) for b in battery_use(fits)] == [0.8, round(vertical / 36000, 3)]


def test_rebalance_refuses_when_take_off_and_landing_alone_do_not_fit():
    plan = _synthetic_plan({"a": 1000.0, "b": 1000.0}, 7.0)             # 20.2 kJ budget < 22.2 kJ
    with pytest.raises(BatteryError, match=r"take-off and landing alone need 22.2 kJ, more than the 20.2 kJ"):
        rebalance(plan, workers=1)


# ------------------------------------------------------------------------------------------- rebalance
@pytest.fixture(scope="module")
def small_plan():
    return plan_fleet(small_scenario(), "ebtas", workers=1, options=PlannerOptions(outer_loop=False))


def test_rebalance_moves_points_until_every_uav_fits(small_plan, tmp_path):
    over = over_budget(small_plan)
    # only UAV a is over, by what plan.json alone says (a few hundred J over a 35 kJ budget)
    before, budget = independent_needs(save_plan(small_plan, tmp_path / "before.json"))
    assert [b.uav_id for b in over] == ["a"] and before["b"] <= budget
    assert over[0].excess_j == pytest.approx(before["a"] - budget, rel=1e-6) and 0 < over[0].excess_j < 0.05 * budget
    result = rebalance(small_plan, workers=1)
    # every UAV within its battery, checked from plan.json alone
    path = save_plan(result.plan, tmp_path / "plan.json")
    needs, budget = independent_needs(path)
    assert budget == pytest.approx(BATTERY_WH * 3600 * 0.8)
    assert all(n <= budget for n in needs.values()), (needs, budget)
    # every point still visited exactly once; the moves say what changed
    pts = sorted(p for u in result.plan.uavs for p in u.points)
    assert pts == sorted(small_plan.scenario.point_ids)
    assert [str(m) for m in result.moves] == ["s3 a->b", "s2 b->a"]   # one swap
    assert [str(m) for m in result.net_moves] == ["s2 b->a", "s3 a->b"]
    for m in result.moves:
        assert m.point_id in result.plan.uav(m.to_uav).points
    # the cost, against the figures of both plans
    assert result.delta_p0 == pytest.approx(result.plan.objective - small_plan.objective)
    assert result.delta_energy_j == pytest.approx(result.plan.total_energy_j - small_plan.total_energy_j)
    loaded = load_plan(path)
    assert loaded.info["rebalance"]["moves"][1] == {"point": "s3", "from": "a", "to": "b"}
    assert loaded.info["rebalance"]["delta_p0"] == pytest.approx(result.delta_p0)
    assert re.match(r"rebalance: moved 2 point\(s\) \(s2 b->a, s3 a->b\); cost dP0 [+-]\d+\.\d J", result.describe())
    # a plan that fits is left as it is
    again = rebalance(result.plan, workers=1)
    assert again.moves == () and again.plan is result.plan


def test_rebalance_says_when_no_assignment_fits(small_plan):
    tight = dataclasses.replace(small_plan, scenario=small_scenario(11.0))   # 31.7 kJ: 9.5 kJ per UAV for E_i
    with pytest.raises(BatteryError) as err:
        rebalance(tight, workers=1)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("battery: cannot rebalance so that every UAV fits")
    assert "add a UAV or raise --battery-wh" in msg


# ------------------------------------------------------------------------------------------- command line
def _cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_refuses_a_plan_over_the_battery_and_rebalances_on_request(tmp_path, capsys):
    """The command line compares the flyable figures (the exported mission as the vehicle flies it, about 25 %
    above the idealised on these short legs), so its battery is 13.4 Wh: enough for the idealised plan of UAV a
    (35.9 kJ with take-off and landing), not for its flyable one (38.7 kJ with the shaped missions)."""
    src = save_scenario(scenario_from_dict(SMALL), tmp_path / "s.toml")
    out = tmp_path / "plan"
    common = ("plan", src, "--no-outer-loop", "--workers", 1, "--no-plots", "--no-missions", "--out", out,
              "--battery-wh", 13.4)
    code, stdout, err = _cli(capsys, *common)
    assert code == 2 and err.count("\n") == 1
    assert err.startswith("ebtas: error: battery: UAV a needs ")
    m = re.search(r"UAV a needs (\d+\.\d) kJ \(planned E_i (\d+\.\d) kJ as flown by the vehicle \+ take-off and "
                  r"landing 22\.2 kJ\), (\d+\.\d) kJ .* allows \(38\.6 kJ: 13\.4 Wh less the 20 % reserve\)", err)
    assert m, err
    assert float(m.group(1)) == pytest.approx(float(m.group(2)) + 22.2, abs=0.11)
    assert not (out / "plan.json").exists()                       # nothing written for a refused plan

    code, stdout, err = _cli(capsys, *common, "--rebalance")
    assert code == 0, err
    assert "rebalance: moved 2 point(s) (s1 a->b, s4 b->a); cost dP0 " in stdout
    needs, budget = independent_needs(out / "plan.json")
    assert budget == pytest.approx(38_592.0)
    assert json.loads((out / "plan.json").read_text())["flyable"]   # the figures of the new routes
    assert all(n <= budget for n in needs.values()), needs
    assert "budget 38.6 kJ per UAV" in stdout

    code, _, err = _cli(capsys, "plan", src, "--workers", 1, "--out", out, "--battery-wh", -3)
    assert code == 2 and "vehicle.battery_wh: must be a number > 0 [Wh], got -3.0" in err


def test_the_battery_the_refusal_names_plans_and_one_wh_less_is_refused(tmp_path, capsys):
    """`ebtas plan`'s refusal names its two ways out, --battery-wh N and --rebalance; with N the same command
    plans (N - 1 is refused again: N is the least), and --rebalance is the other test's."""
    src = save_scenario(scenario_from_dict(SMALL), tmp_path / "s.toml")
    common = ("plan", src, "--no-outer-loop", "--workers", 1, "--no-plots", "--no-missions", "--out",
              tmp_path / "plan")
    code, _, err = _cli(capsys, *common, "--battery-wh", 13.4)
    assert code == 2 and err.count("\n") == 1
    m = re.search(r"; plan with --battery-wh (\d+) \(the least battery that fits; or battery_wh in the scenario's "
                  r"\[vehicle\] table\), or with --rebalance to move points to other UAVs$", err.strip())
    assert m, err
    least = int(m.group(1))
    code, stdout, err = _cli(capsys, *common, "--battery-wh", least)
    assert code == 0, err
    assert f"battery {least:g} Wh" in stdout and " OVER" not in stdout
    needs, budget = independent_needs(tmp_path / "plan" / "plan.json")
    assert max(needs.values()) <= budget < max(needs.values()) + 0.8 * 3600   # within one Wh of the need
    code, _, err = _cli(capsys, *common, "--battery-wh", least - 1)
    assert code == 2 and "more than its battery allows" in err


def test_the_refusal_names_the_battery_that_fits_and_the_rebalance():
    vertical = vertical_energy_j(small_scenario())
    budget = 10 * 3600 * 0.8
    plan = _synthetic_plan({"a": budget - vertical + 3000.0, "b": 0.0}, 10.0)
    with pytest.raises(BatteryError) as err:
        check_battery(plan)
    least = float(re.search(r"--battery-wh (\d+)", str(err.value)).group(1))
    assert "--rebalance" in str(err.value)
    assert not over_budget(_synthetic_plan({"a": budget - vertical + 3000.0, "b": 0.0}, least))
    assert over_budget(_synthetic_plan({"a": budget - vertical + 3000.0, "b": 0.0}, least - 1))
