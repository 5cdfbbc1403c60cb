"""The mock's battery follows the vehicle profile: SYS_STATUS and BATTERY_STATUS report the share of
``battery_wh`` left, from the vehicle's own exact energy total (E_total), over real loopback sockets."""
import time

import pytest

from ebtas_mav.vehicle import VehicleProfile
from sitl_mock.probe import M
from sitl_mock.energy import Battery, profile_battery
from test_flight_energy import straight_leg_mission


def fly_collecting(g, mission, timeout=30.0):
    """Fly ``mission``; after the last item: the last E_total, BATTERY_STATUS and SYS_STATUS."""
    assert g.upload(mission) == M.MAV_MISSION_ACCEPTED
    assert g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert g.command(M.MAV_CMD_DO_SET_MODE, 1, 3) == M.MAV_RESULT_ACCEPTED
    assert g.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_ACCEPTED
    last = len(mission) - 1
    done, got = False, {}
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        msg = g.recv({"MISSION_ITEM_REACHED", "NAMED_VALUE_FLOAT", "BATTERY_STATUS", "SYS_STATUS"}, timeout=1.0)
        if msg is None:
            continue
        kind = msg.get_type()
        if kind == "MISSION_ITEM_REACHED" and msg.seq == last:
            done, got = True, {}
        elif done and kind == "NAMED_VALUE_FLOAT" and msg.name == "E_total":
            got["E_total"] = msg.value
        elif done and kind in ("BATTERY_STATUS", "SYS_STATUS") and "E_total" in got:
            got[kind] = msg
        if {"E_total", "BATTERY_STATUS", "SYS_STATUS"} <= set(got):
            return got
    raise AssertionError(f"flight did not finish: {got}")


@pytest.mark.parametrize("battery_wh", [10.0, 25.0])
def test_remaining_percentage_follows_the_profile_battery(vehicle_and_gcs, battery_wh):
    v, g = vehicle_and_gcs(speedup=200.0, nav_model="point-mass", profile=VehicleProfile(battery_wh=battery_wh))
    assert v.energy.battery.capacity_j == battery_wh * 3600
    mission, _ = straight_leg_mission(length_m=600.0, speed=12.0, alt=40.0)
    got = fly_collecting(g, mission)
    e_total = got["E_total"]               # stays constant on the ground: the total of the whole flight
    assert e_total > 10_000                # a flight of a few kJ on a 36 kJ battery: the share is visible
    expected = round(100 * (1 - e_total / (battery_wh * 3600)))
    assert got["BATTERY_STATUS"].battery_remaining == expected
    assert got["SYS_STATUS"].battery_remaining == expected
    # the default 100 Wh battery would have said something else
    assert expected != round(100 * (1 - e_total / 360_000.0))


def test_the_scenario_vehicle_battery_reaches_the_mock(vehicle_and_gcs):
    from ebtas_mav.generate import random_scenario
    import dataclasses

    sc = random_scenario(3, 1, 0)
    sc = dataclasses.replace(sc, vehicle=dataclasses.replace(sc.vehicle, battery_wh=42.0))
    v, _ = vehicle_and_gcs(speedup=50.0, scenario=sc)
    assert v.energy.battery.capacity_j == 42.0 * 3600


def test_a_configured_capacity_wins_over_the_profile():
    assert profile_battery(VehicleProfile(battery_wh=10.0)).capacity_j == 36_000.0
    assert profile_battery(VehicleProfile(battery_wh=10.0), 50_000.0).capacity_j == 50_000.0
    assert profile_battery(None).capacity_j == Battery().capacity_j
    assert profile_battery(VehicleProfile()).capacity_j == 360_000.0            # 100 Wh
    assert profile_battery(VehicleProfile(battery_wh=10.0), 360_000.0).capacity_j == 360_000.0  # explicit: kept
