"""Flight and energy over real loopback sockets, against closed-form / quadrature values of the same model."""
import math

import pymap3d
import pytest
from scipy.integrate import quad

from ebtas_mav.params import SystemParams
from ebtas_mav.physics.propulsion import hover_power, min_energy_per_metre, propulsion_power
from sitl_mock.probe import M, item
from sitl_mock import DEFAULT_HOME

HOME = DEFAULT_HOME
P = SystemParams()


def _xy(east, north):
    lat, lon, _ = pymap3d.enu2geodetic(east, north, 0.0, *HOME)
    return int(round(lat * 1e7)), int(round(lon * 1e7))


def straight_leg_mission(length_m=1000.0, speed=18.4, alt=100.0):
    x, y = _xy(length_m, 0.0)
    hx, hy = _xy(0.0, 0.0)
    return [item(16, hx, hy, HOME[2], frame=0),      # 0: home (ArduPilot convention, not flown)
            item(22, z=alt),                          # 1: take-off to alt above home
            item(178, p1=1, p2=speed),                # 2: DO_CHANGE_SPEED
            item(16, x, y, alt),                      # 3: the leg
            item(21)], (x, y)                         # 4: land where it is


def trapezoid_time(distance, v_max, accel):
    """Duration of a rest-to-rest move with accel/brake limit ``accel`` and speed limit ``v_max``."""
    if distance >= v_max ** 2 / accel:
        return distance / v_max + v_max / accel
    return 2 * math.sqrt(distance / accel)


def expected_leg_energy(distance, v, a):
    """Rest-to-rest horizontal leg: accelerate at a, cruise at v, brake at a (eq. 7 integrated by quad)."""
    t_a = v / a
    d_a = 0.5 * a * t_a ** 2
    e_ramp, _ = quad(lambda t: float(propulsion_power(a * t, P)), 0.0, t_a)
    return 2 * e_ramp + float(propulsion_power(v, P)) * (distance - 2 * d_a) / v


def fly(g, v, mission, timeout=30.0):
    assert g.upload(mission) == M.MAV_MISSION_ACCEPTED
    assert g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert g.command(M.MAV_CMD_DO_SET_MODE, 1, 3) == M.MAV_RESULT_ACCEPTED   # AUTO (ArduCopter 3)
    assert g.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_ACCEPTED
    reached = set()
    last = len(mission) - 1
    values = {}
    battery = None
    import time
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        msg = g.recv({"MISSION_ITEM_REACHED", "NAMED_VALUE_FLOAT", "BATTERY_STATUS", "EXTENDED_SYS_STATE"},
                     timeout=1.0)
        if msg is None:
            continue
        kind = msg.get_type()
        if kind == "MISSION_ITEM_REACHED":
            reached.add(msg.seq)
        elif last in reached and kind == "NAMED_VALUE_FLOAT":
            values[msg.name] = msg.value
        elif last in reached and kind == "BATTERY_STATUS":
            battery = msg
        if last in reached and battery is not None and {"E_total", "E_mission", "T_mission"} <= set(values):
            break
    return reached, values, battery


def test_straight_1km_leg_energy_matches_propulsion_model(vehicle_and_gcs):
    v, g = vehicle_and_gcs(speedup=200.0, nav_model="point-mass")
    mission, (x, y) = straight_leg_mission()
    reached, values, battery = fly(g, v, mission)
    assert reached == {1, 2, 3, 4}
    e, n, _ = pymap3d.geodetic2enu(x / 1e7, y / 1e7, HOME[2], *HOME)
    distance = math.hypot(e, n)
    assert abs(distance - 1000.0) < 0.05

    a, speed = 2.5, 18.4
    leg = expected_leg_energy(distance, speed, a)
    # the planned part: the leg from the take-off point at altitude to the waypoint
    assert values["E_mission"] == pytest.approx(leg, rel=0.01)
    assert values["T_mission"] == pytest.approx(trapezoid_time(distance, speed, a), rel=0.01)
    # the leg is 8.74 J/m (the least any flight needs per metre) times the distance plus the two ramps' excess
    assert min_energy_per_metre(P) == pytest.approx(8.74, abs=0.005)
    cruise_m = distance - 2 * 0.5 * speed ** 2 / a
    ramps = 2 * quad(lambda t: float(propulsion_power(a * t, P)), 0.0, speed / a)[0]
    assert (leg - ramps) / cruise_m == pytest.approx(8.74, rel=1e-3)

    # climb: hover power during the climb plus W * h (potential energy); descent: hover power only
    t_climb = trapezoid_time(100.0, 2.5, 2.5)
    t_land = trapezoid_time(100.0, 1.5, 2.5)
    climb = hover_power(P) * t_climb + P.uav_weight_newtons * 100.0
    landing = hover_power(P) * t_land
    total = climb + leg + landing
    assert values["E_total"] == pytest.approx(total, rel=0.01)
    assert values["E_flight"] == pytest.approx(values["E_total"], rel=1e-6)    # no scenario: no data energy
    assert battery.energy_consumed * 100 == pytest.approx(total, rel=0.01)      # hJ
    assert battery.current_consumed == pytest.approx(total / 22.2 / 3.6, rel=0.01)  # mAh at 22.2 V
    assert battery.battery_remaining == round(100 * (1 - values["E_total"] / 360_000.0))


def test_result_does_not_depend_on_speedup(vehicle_and_gcs):
    totals = []
    for speedup in (50.0, 200.0):
        v, g = vehicle_and_gcs(speedup=speedup, nav_model="point-mass")
        mission, _ = straight_leg_mission(length_m=300.0, speed=12.0, alt=30.0)
        reached, values, _ = fly(g, v, mission)
        assert reached == {1, 2, 3, 4}
        totals.append((values["E_total"], values["E_mission"], values["T_mission"]))
    assert totals[0] == totals[1]


def test_pass_through_waypoints_keep_speed_and_hold_stops(vehicle_and_gcs):
    """Three collinear waypoints at one speed fly like one straight leg; a hold time adds a stop and hover."""
    v, g = vehicle_and_gcs(speedup=200.0, nav_model="point-mass")
    hx, hy = _xy(0, 0)
    pts = [_xy(200.0 * k, 0.0) for k in (1, 2, 3)]
    mission = [item(16, hx, hy, HOME[2], frame=0), item(22, z=50.0), item(178, p2=15.0)] + \
        [item(16, x, y, 50.0) for x, y in pts] + [item(21)]
    reached, values, _ = fly(g, v, mission)
    assert reached == set(range(1, len(mission)))
    straight = expected_leg_energy(600.0, 15.0, 2.5)
    assert values["E_mission"] == pytest.approx(straight, rel=0.01)
    assert values["T_mission"] == pytest.approx(trapezoid_time(600.0, 15.0, 2.5), rel=0.01)

    v, g = vehicle_and_gcs(speedup=200.0, nav_model="point-mass")
    mission[4] = item(16, *pts[1], 50.0, p1=5.0)   # hold 5 s at the middle point
    reached, values, _ = fly(g, v, mission)
    with_stop = expected_leg_energy(400.0, 15.0, 2.5) + expected_leg_energy(200.0, 15.0, 2.5) + \
        5.0 * hover_power(P)
    assert values["E_mission"] == pytest.approx(with_stop, rel=0.01)
    assert values["T_mission"] == pytest.approx(trapezoid_time(400.0, 15.0, 2.5) + trapezoid_time(200.0, 15.0, 2.5)
                                                + 5.0, rel=0.01)
