"""The flight report's reserve at landing: the vehicle profile's battery less what the flight drew
from lift-off to touchdown, on synthetic flights whose energy is known by construction (test_report)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mission_export.report import FlightReport, Tolerances, format_report, uav_report
from test_report import synthetic_log
from ebtas_mav.handmade import small_scenario, straight_plan


@pytest.fixture(scope="module")
def plan():
    return straight_plan(small_scenario(scale=8.0))


def with_battery(plan, battery_wh, reserve_fraction=0.2):
    vehicle = dataclasses.replace(plan.scenario.vehicle, battery_wh=battery_wh, reserve_fraction=reserve_fraction)
    return dataclasses.replace(plan, scenario=dataclasses.replace(plan.scenario, vehicle=vehicle))


def test_reserve_at_landing_is_the_battery_less_the_whole_flight(plan):
    log = synthetic_log(plan, "a")
    rep = uav_report(plan, plan.uav("a"), log, Tolerances(), status="completed")
    # independently: the synthetic meter starts at 0 on the ground and draws nothing there, so the whole flight
    # (climb, mission, descent) is its last value
    used = float(log.energy.value[-1])
    assert used > rep.flown_energy_j > 0                          # take-off and landing are in it
    assert rep.battery_j == 360_000.0
    assert rep.used_at_landing_j == pytest.approx(used, rel=1e-9)
    assert rep.reserve_j == pytest.approx(360_000.0 - used, rel=1e-9)
    check = next(c for c in rep.checks if c.name == "battery not exhausted at landing")
    assert check.ok and "above the 20 % the plan keeps" in check.detail
    d = rep.to_dict()
    assert d["reserve_j"] == rep.reserve_j and d["battery_j"] == 360_000.0 and d["used_at_landing_j"] > 0
    text = format_report(FlightReport(plan.strategy, [rep], Tolerances()))
    share = 100 * rep.reserve_j / 360_000.0
    assert f"battery at landing: a used {used / 1e3:.1f} of 360.0 kJ, reserve {rep.reserve_j / 1e3:.1f} kJ " \
           f"({share:.1f} %)" in text


def test_a_battery_too_small_for_the_flight_fails_and_a_thin_one_is_flagged(plan):
    log = synthetic_log(plan, "a")
    used = float(log.energy.value[-1])
    small = with_battery(plan, 0.9 * used / 3600)                 # 10 % short
    rep = uav_report(small, small.uav("a"), log, Tolerances(), status="completed")
    assert rep.reserve_j == pytest.approx(-0.1 * used, rel=1e-6)
    check = next(c for c in rep.checks if c.name == "battery not exhausted at landing")
    assert not check.ok and "BELOW the 20 %" in check.detail and not rep.ok
    thin = with_battery(plan, 1.1 * used / 3600)                  # 9 % left: flagged, not failed
    rep = uav_report(thin, thin.uav("a"), log, Tolerances(), status="completed")
    check = next(c for c in rep.checks if c.name == "battery not exhausted at landing")
    assert check.ok and "(9.1 %)" in check.detail and "BELOW the 20 %" in check.detail
    assert np.isclose(rep.reserve_j / rep.battery_j, 1 - 1 / 1.1)
