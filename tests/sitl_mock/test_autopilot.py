"""Mission items and modes, driven step by step in-process (deterministic, no wall clock)."""
import math

import pymap3d
import pytest

from ebtas_mav.physics.propulsion import hover_power
from sitl_mock import DEFAULT_HOME, MockVehicle, VehicleConfig
from sitl_mock.mission_service import StoredItem


def ll(e, n):
    lat, lon, _ = pymap3d.enu2geodetic(e, n, 0.0, *DEFAULT_HOME)
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def load(v, rows):
    """rows: (command, east, north, z, p1, p2); frame 6 for everything but home (frame 0)."""
    items = []
    for seq, (cmd, e, n, z, p1, p2) in enumerate(rows):
        x, y = ll(e, n) if e is not None else (0, 0)
        items.append(StoredItem(seq, 0 if seq == 0 else 6, cmd, int(seq == 0), 1, p1, p2, 0.0, 0.0, x, y, z))
    v.missions.lists[0] = tuple(items)
    v._mission_changed(0)


def run_until(v, cond, limit_s=2000.0):
    while not cond() and v.sim_time < limit_s:
        v.step()
    assert cond(), f"condition not met by t={v.sim_time:.1f} s"


@pytest.fixture
def vehicle():
    v = MockVehicle(VehicleConfig(port=0, nav_model="point-mass"))  # the idealised kinematics; the ArduPilot
    # navigation model is tested in tests/sitl_mock/test_ardupilot_flight.py
    yield v
    v.link.close()


def test_loiter_time_delay_and_rtl_items(vehicle):
    v = vehicle
    load(v, [(16, 0, 0, 488.0, 0, 0), (22, None, None, 20.0, 0, 0), (19, 100.0, 0.0, 20.0, 4.0, 0),
             (93, None, None, 0.0, 3.0, 0), (20, None, None, 0.0, 0, 0)])
    assert v.arm() and v.set_mode("AUTO") and v.start_mission(None)
    run_until(v, lambda: 2 in v.reached)
    t_arrive = v.sim_time
    assert v.body.horizontal_distance_to(*v.item_en(v.missions.mission[2])) < 1e-6 and v.body.h_speed == 0.0
    run_until(v, lambda: 3 in v.reached)
    assert v.sim_time - t_arrive == pytest.approx(4.0 + 3.0, abs=0.15)    # loiter 4 s, then delay 3 s
    run_until(v, lambda: v.mission_finished)
    assert v.reached == [1, 2, 3, 4] and v.landed and not v.armed
    assert math.hypot(v.body.east - v.home_en[0], v.body.north - v.home_en[1]) < 1e-6   # back home


def test_rtl_mode_mid_mission_and_resume_rules(vehicle):
    v = vehicle
    load(v, [(16, 0, 0, 488.0, 0, 0), (22, None, None, 30.0, 0, 0), (16, 400.0, 300.0, 30.0, 0, 0), (21, None, None,
                                                                                                     0, 0, 0)])
    assert not v.start_mission(None)                                        # not armed
    assert v.arm() and v.set_mode("AUTO")
    v.step()
    assert v.landed and not v.mission_running                               # ArduCopter waits for MISSION_START
    assert v.start_mission(None)
    run_until(v, lambda: math.hypot(v.body.east, v.body.north) > 200)
    assert v.set_mode("RTL") and not v.mission_running
    run_until(v, lambda: v.landed)
    assert math.hypot(v.body.east, v.body.north) < 1e-6 and not v.armed
    assert 2 not in v.reached


def test_hover_energy_is_hover_power_times_time(vehicle):
    v = vehicle
    assert v.arm() and v.command_takeoff(10.0)
    run_until(v, lambda: v._takeoff_target is None)
    e0, t0 = v.energy.e_total, v.sim_time
    for _ in range(200):
        v.step()
    assert v.energy.e_total - e0 == pytest.approx(hover_power() * (v.sim_time - t0), rel=1e-9)
    assert v.disarm() is False and v.disarm(force=True) and v.landed


def test_px4_flies_item_zero_and_starts_on_mission_mode():
    v = MockVehicle(VehicleConfig(port=0, autopilot="px4"))
    try:
        load(v, [(22, None, None, 10.0, 0, 0), (16, 50.0, 0.0, 10.0, 0, 0), (21, None, None, 0, 0, 0)])
        assert v.arm() and v.set_mode("AUTO") and v.mission_running              # PX4: MISSION mode starts it
        run_until(v, lambda: v.mission_finished)
        assert v.reached == [0, 1, 2]
    finally:
        v.link.close()


def test_point_mass_flies_items_by_their_one_meaning(vehicle):
    """A climb-speed DO_CHANGE_SPEED (type 2) leaves the cruise speed alone, as in the timing and the navigation
    model (ebtas_mav.vehicle.items; tests/ebtas_mav/test_item_semantics.py); a hold is param 1."""
    v = vehicle
    load(v, [(16, 0, 0, 488.0, 0, 0), (22, None, None, 30.0, 0, 0), (178, None, None, 0.0, 1, 8.0),
             (16, 300.0, 0.0, 30.0, 5.0, 0), (178, None, None, 0.0, 2, 3.0), (16, 900.0, 0.0, 30.0, 0, 0),
             (21, None, None, 0.0, 0, 0)])
    assert v.arm() and v.set_mode("AUTO") and v.start_mission(None)
    run_until(v, lambda: 3 in v.reached)
    t_a = v.sim_time
    run_until(v, lambda: v.body.east > 600.0)
    assert v.cruise_speed == 8.0 and v.body.h_speed == pytest.approx(8.0, abs=1e-6)
    run_until(v, lambda: 5 in v.reached)
    # the 5 s hold, then 600 m at 8 m/s from a stop to a stop: v / a lost accelerating and braking
    assert v.sim_time - t_a == pytest.approx(5.0 + 600.0 / 8.0 + 8.0 / v.limits.accel_mps2, abs=0.1)
