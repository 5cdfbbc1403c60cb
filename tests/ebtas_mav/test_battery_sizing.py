"""The battery ``ebtas scenario new`` writes (``battery.size_battery``): a generated scenario plans as written.

The planner's own figure is read from the plan.json that ``ebtas plan`` writes of the generated file: each UAV's
flyable legs (the exported mission as the vehicle flies it) plus the take-off climb and the landing, computed
here from the profile's rates and eq. 7 at hover; the battery written must carry the largest of them with the
stated margin (SIZING_MARGIN) and be the least multiple of SIZING_STEP_WH that does.
"""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest

from ebtas_mav.battery import (SCREEN_FACTOR, SIZING_MARGIN, SIZING_STEP_WH, BatteryUse, least_battery_wh,
                               size_battery)
from ebtas_mav.cli import build_parser, main
from ebtas_mav.cli import scenario as scenario_cli
from ebtas_mav.cli.plan import PlanRequest
from ebtas_mav.generate import random_scenario
from ebtas_mav.scenario import load_scenario


def planned_needs_from_plan_json(path: Path) -> tuple[dict[str, float], float, float]:
    """UAV id -> need [J] by plan.json alone (flyable legs + take-off and landing), the reserve and battery."""
    data = json.loads(Path(path).read_text())
    params, vehicle = data["params"], data["scenario"].get("vehicle", {})
    hover = params["p0_w"] + params["pi_w"]
    up = vehicle.get("wpnav_speed_up_cms", 250.0) / 100
    dn = vehicle.get("wpnav_speed_dn_cms", 150.0) / 100
    land = vehicle.get("land_speed_cms", 50.0) / 100
    h = params["h_uav_m"]
    vertical = (hover + params["uav_weight_newtons"] * up) * h / up + hover * ((h - 10) / dn + 10 / land)
    needs = {u["id"]: sum(leg["energy_j"] for leg in u["legs"]) + vertical for u in data["flyable"]["uavs"]}
    return needs, vehicle.get("reserve_fraction", 0.2), vehicle.get("battery_wh", 100.0)


def assert_least_battery_with_the_margin(battery_wh: float, need_j: float, reserve: float) -> None:
    """``battery_wh`` carries ``need_j`` x (1 + margin) with the reserve, and one step less does not."""
    per_wh = 3600.0 * (1.0 - reserve)
    want = need_j * (1.0 + SIZING_MARGIN)
    assert battery_wh % SIZING_STEP_WH == 0, battery_wh
    assert battery_wh * per_wh >= want, (battery_wh, need_j)
    assert (battery_wh - SIZING_STEP_WH) * per_wh < want, (battery_wh, need_j)


def _new(capsys, tmp_path, *argv, name="s.toml"):
    path = tmp_path / name
    code = main(["scenario", "new", *[str(a) for a in argv], "-o", str(path)])
    out = capsys.readouterr()
    return code, path, out.out, out.err


def _plan(capsys, scenario: Path, out: Path, *argv):
    code = main(["plan", str(scenario), "--no-plots", "--no-missions", "--out", str(out), *[str(a) for a in argv]])
    got = capsys.readouterr()
    return code, got.out, got.err


# ------------------------------------------------------------------------------------------- the rule
def test_the_vehicle_battery_stays_where_the_need_fits_with_the_margin_else_the_least_step_that_does():
    scenario = random_scenario(4, 2, 0, None, (50.0, 300.0), 800.0, 500.0)   # the default 100 Wh, 20 % reserve
    budget = 100 * 3600 * 0.8
    fits = size_battery(scenario, {"a": budget / (1 + SIZING_MARGIN), "b": 1.0}, "as flown by the vehicle")
    assert (fits.battery_wh, fits.raised, fits.uav_id) == (100.0, False, "a")
    assert "battery 100 Wh: UAV a needs 274.3 kJ" in fits.describe() and "fits its 288.0 kJ budget" in fits.describe()
    # the issue's K = 200 figure: fits 100 Wh by itself, not with the margin -> 105 Wh
    tight = size_battery(scenario, {"a": 200e3, "b": 276.6e3}, "as flown by the vehicle")
    assert (tight.battery_wh, tight.raised, tight.uav_id) == (105.0, True, "b")
    assert_least_battery_with_the_margin(tight.battery_wh, 276.6e3, 0.2)
    assert tight.describe().startswith("battery_wh = 105: UAV b needs 276.6 kJ (E_i as flown by the vehicle")
    assert "100.8 Wh, rounded up to 5 Wh (the vehicle's 100 Wh would leave 4.1 % to spare)" in tight.describe()
    over = size_battery(scenario, {"a": 400e3, "b": 0.0})
    assert over.battery_wh == 150.0 and "(the vehicle's 100 Wh is too small)" in over.describe()   # 145.8 Wh


def test_the_screen_keeps_its_factor_as_its_margin_and_rounds_up_where_it_is_over():
    from ebtas_mav.battery import estimated_needs, vertical_energy_j

    scenario = random_scenario(4, 2, 4, None, (50.0, 300.0), 800.0, 500.0)
    needs = estimated_needs(scenario)
    assert set(needs) == {"a", "b"} and all(n > vertical_energy_j(scenario) for n in needs.values())
    sizing = size_battery(scenario)
    assert not sizing.planned and not sizing.raised and sizing.need_j == max(needs.values())
    assert f"x {SCREEN_FACTOR:g} + take-off and landing" in sizing.describe()
    # a vehicle keeping 90 % in reserve: the estimate is over its 36 kJ and the battery is the least step over it
    import dataclasses

    small = dataclasses.replace(scenario, vehicle=dataclasses.replace(scenario.vehicle, reserve_fraction=0.9))
    sizing = size_battery(small)
    per_wh = 3600 * 0.1
    assert sizing.raised and sizing.battery_wh % SIZING_STEP_WH == 0
    assert sizing.battery_wh * per_wh >= sizing.need_j > (sizing.battery_wh - SIZING_STEP_WH) * per_wh


def test_the_least_whole_battery_fits_exactly_and_one_less_does_not():
    for need in (97 * 2880.0, 97 * 2880.0 * (1 + 1e-11), 97 * 2880.0 * (1 - 1e-11), 1234.5):
        wh = least_battery_wh(need, 0.2)
        use = BatteryUse("a", need, 0.0, wh * 3600 * 0.8, wh * 3600)
        less = BatteryUse("a", need, 0.0, (wh - 1) * 3600 * 0.8, (wh - 1) * 3600)
        assert use.fits and not less.fits, (need, wh)
    assert least_battery_wh(97 * 2880.0 * (1 + 1e-11), 0.2) == 98.0    # just over 97 Wh's budget: 98
    assert least_battery_wh(101 * 2880.0, 0.2, 5.0) == 105.0


def test_the_sizing_plans_as_ebtas_plan_plans_by_default():
    args = build_parser().parse_args(["plan", "s.toml", "--out", "d"])
    assert args.strategy == "ebtas" and PlanRequest.from_args(args) == PlanRequest()


# ------------------------------------------------------------------------------------------- scenario new
def test_scenario_new_keeps_the_default_battery_where_the_estimate_fits_and_plans_nothing(tmp_path, capsys,
                                                                                          monkeypatch):
    monkeypatch.setattr(scenario_cli, "_planned_needs", lambda s: pytest.fail("planned a scenario the screen fits"))
    code, path, out, err = _new(capsys, tmp_path, "--preset", "random", "--points", 4, "--uavs", 2)
    assert code == 0 and err == ""
    assert "battery 100 Wh: the largest estimated need, UAV " in out and out.rstrip().endswith("; not planned")
    assert "[vehicle]" not in path.read_text()       # a scenario the default battery carries keeps the default
    assert "# Battery: battery 100 Wh: the largest estimated need" in path.read_text()


def test_a_given_battery_is_written_as_it_is(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(scenario_cli, "_with_sized_battery", lambda *a: pytest.fail("sized a given battery"))
    code, path, out, _ = _new(capsys, tmp_path, "--preset", "random", "--points", 4, "--uavs", 2, "--battery-wh", 42,
                              "--reserve-fraction", 0.3)
    assert code == 0 and "battery_wh = 42 (given with --battery-wh, not sized" in out
    vehicle = load_scenario(path).vehicle
    assert (vehicle.battery_wh, vehicle.reserve_fraction) == (42.0, 0.3)
    code, _, _, err = _new(capsys, tmp_path, "--preset", "random", "--battery-wh", -1, name="bad.toml")
    assert code == 2 and "battery_wh" in err and not (tmp_path / "bad.toml").exists()


def test_scenario_new_plans_where_the_estimate_is_over_and_writes_the_least_battery_that_plans(tmp_path, capsys):
    """K = 4, N = 2 on 800 m with 90 % kept in reserve (36 kJ of the default 100 Wh): the estimate is over, so
    the scenario is planned, and `ebtas plan` of the file then fits with the battery written, the least 5 Wh
    step that carries the planned need with the margin."""
    code, path, out, err = _new(capsys, tmp_path, "--preset", "random", "--points", 4, "--uavs", 2, "--map-m", 800,
                                "--seed", 4, "--reserve-fraction", 0.9)
    assert code == 0, err
    assert err.startswith("sizing the battery: the estimate puts UAV ") and err.count("\n") == 1
    written = load_scenario(path).vehicle.battery_wh
    m = re.search(rf"battery_wh = {written:g}: UAV (\w+) needs (\d+\.\d) kJ \(E_i as flown by the vehicle \+ "
                  r"take-off and landing, planned as `ebtas plan` plans it\); with 5 % to spare and the 90 % reserve "
                  r"that is (\d+\.\d) Wh, rounded up to 5 Wh \(the vehicle's 100 Wh is too small\) \(planned in \d+ s\)",
                  out)
    assert m, out

    code, stdout, err = _plan(capsys, path, tmp_path / "plan")
    assert code == 0, err
    needs, reserve, battery = planned_needs_from_plan_json(tmp_path / "plan" / "plan.json")
    assert (reserve, battery) == (0.9, written)
    worst = max(needs, key=needs.get)
    assert m.group(1) == worst and float(m.group(2)) == pytest.approx(needs[worst] / 1e3, abs=0.051)
    assert float(m.group(3)) == pytest.approx(needs[worst] * (1 + SIZING_MARGIN) / 360, abs=0.051)
    assert needs[worst] > 100 * 3600 * 0.1           # the default battery would have been refused
    assert_least_battery_with_the_margin(written, needs[worst], 0.9)
    assert "more than its battery allows" not in stdout + err


@pytest.mark.slow
@pytest.mark.timeout(2400)
def test_the_k200_scenario_of_the_issue_plans_as_written(tmp_path, capsys):
    """`ebtas scenario new --preset random --points 200 --uavs 8 --q-range 50,500 --map-m 6000 --seed 7` (the
    issue's scenario, refused by `ebtas plan` with the default 100 Wh before) plans without a battery refusal,
    with the least battery step that carries its plan's largest need with the margin (105 Wh when measured:
    UAV d 276.6 kJ). Two plans of K = 200: a few minutes on 2 cores."""
    code, path, out, err = _new(capsys, tmp_path, "--preset", "random", "--points", 200, "--uavs", 8, "--q-range",
                                "50,500", "--map-m", 6000, "--seed", 7)
    assert code == 0, err
    written = load_scenario(path).vehicle.battery_wh
    assert f"battery_wh = {written:g}: UAV " in out or f"battery {written:g} Wh: UAV " in out

    code, stdout, err = _plan(capsys, path, tmp_path / "plan")
    assert code == 0, err
    assert "more than its battery allows" not in stdout + err
    needs, reserve, battery = planned_needs_from_plan_json(tmp_path / "plan" / "plan.json")
    assert battery == written
    worst = max(needs.values())
    assert worst <= battery * 3600 * (1 - reserve)
    if written > 100:
        assert_least_battery_with_the_margin(written, worst, reserve)
    else:
        assert worst * (1 + SIZING_MARGIN) <= 100 * 3600 * (1 - reserve)
    assert math.isfinite(worst)
