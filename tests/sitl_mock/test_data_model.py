"""The patrol data on board: capture, computing, offloading at the eq. 3 rate, GBS causality, leg reports."""
import time

import numpy as np
import pymap3d
import pytest

from ebtas_mav.params import SystemParams
from ebtas_mav.physics.channel import rate_per_gbs
from ebtas_mav.scenario import scenario_from_dict
from sitl_mock.probe import M, item
from sitl_mock import DEFAULT_HOME
from sitl_mock.data_model import DataModel

P = SystemParams()


def test_hover_over_gbs_clears_data_as_the_rates_say():
    """Stationary above a GBS: the UAV drains at f_U/C_U + R(0); the GBS then works its backlog at f_g/C_U."""
    q = 100e6
    dm = DataModel(np.array([[0.0, 0.0]]), np.array([q]), np.array([[0.0, 0.0]]), P)
    dm.arrive(0, "p0")
    r0 = float(rate_per_gbs(np.array([0.0, 0.0]), np.array([[0.0, 0.0]]), P)[0])
    assert r0 / 1e6 == pytest.approx(9.55, abs=0.01)                       # MODEL.md's reference value
    dt, t, e_tx, e_comp = 0.05, 0.0, 0.0, 0.0
    while dm.bits_waiting > 1.0 and t < 100:
        res = dm.step(dt, 0.0, 0.0)
        e_tx += res.e_tx
        e_comp += res.e_comp
        t += dt
        assert dm.processed_at_gbs <= dm.offloaded + 1e-6                    # causality (eq. 4)
    drain = q / (P.uav_bits_per_s_max + r0)                                 # UAV empty after this
    one_step = P.uav_bits_per_s_max * dt                                    # on board goes first in a step
    assert dm.offloaded == pytest.approx(r0 * drain, abs=one_step)
    assert dm.processed_on_board == pytest.approx(P.uav_bits_per_s_max * drain, abs=one_step)
    assert t == pytest.approx(r0 * drain / P.gbs_bits_per_s_max, abs=3 * dt)  # GBS finishes its backlog
    assert e_tx == pytest.approx(P.tx_power_w * drain, abs=P.tx_power_w * dt)
    assert e_comp == pytest.approx(P.kappa_uav * P.f_uav_max_hz ** 3 * drain, rel=dt / drain)
    assert dm.bits_processed == pytest.approx(q, abs=1.0)


def test_fifo_attribution_and_capture_once():
    dm = DataModel(np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([4e6, 4e6]), np.zeros((0, 2)), P)
    assert dm.arrive(0, "a") is None
    for _ in range(60):                                # 3 s on board at 0.8 Mbit/s, no GBS: 2.4 Mbit of "a"
        dm.step(0.05, 0.0, 0.0)
    report = dm.arrive(1, "b")
    assert report.point_id == "0" and report.processed_bits == pytest.approx(2.4e6, rel=1e-9)
    assert not report.complete and report.waiting_bits == pytest.approx(1.6e6, rel=1e-9)
    assert dm.bits_waiting == pytest.approx(5.6e6)
    dm.arrive(0, "a again")                            # revisiting a point does not capture its data twice
    assert dm.bits_waiting == pytest.approx(5.6e6)
    assert dm.match_point(10.5, 0.5, radius_m=0.0) == 1 and dm.match_point(13.0, 0.0, radius_m=1.0) is None


def scenario():
    return scenario_from_dict({
        "name": "mock-data",
        "origin": {"lat": DEFAULT_HOME[0], "lon": DEFAULT_HOME[1], "alt_m": DEFAULT_HOME[2]},
        "cruise_points": [{"id": "p1", "east_m": 300.0, "north_m": 0.0, "q_mbit": 50.0},
                          {"id": "p2", "east_m": 600.0, "north_m": 0.0, "q_mbit": 2000.0}],
        "gbs": [{"id": "g1", "east_m": 0.0, "north_m": 0.0}, {"id": "g2", "east_m": 900.0, "north_m": 400.0}],
        "uavs": [{"id": "a", "start": [0.0, 0.0], "end": [900.0, 0.0]}],
    })


def test_flight_through_cruise_points_reports_legs_and_link(vehicle_and_gcs):
    sc = scenario()
    v, g = vehicle_and_gcs(speedup=25.0, scenario=sc, named_value_hz=10.0)
    o = sc.origin

    def ll(e, n):
        lat, lon, _ = pymap3d.enu2geodetic(e, n, 0.0, o.lat, o.lon, o.alt_m)
        return int(round(lat * 1e7)), int(round(lon * 1e7))

    mission = [item(16, *ll(0, 0), o.alt_m, frame=0), item(22, z=100.0), item(178, p2=15.0),
               item(16, *ll(300, 0), 100.0), item(16, *ll(600, 0), 100.0), item(16, *ll(900, 0), 100.0),
               item(21)]
    assert g.upload(mission) == M.MAV_MISSION_ACCEPTED
    assert g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert g.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_ACCEPTED
    texts, legs, link_checks = [], [], []
    position = None
    end = time.monotonic() + 30
    while time.monotonic() < end and not (len(legs) >= 6 and any(sev == M.MAV_SEVERITY_WARNING for sev, _ in texts)):
        msg = g.recv({"STATUSTEXT", "NAMED_VALUE_FLOAT", "GLOBAL_POSITION_INT"}, timeout=1)
        if msg is None:
            continue
        if msg.get_type() == "STATUSTEXT":
            texts.append((msg.severity, msg.text))
        elif msg.get_type() == "GLOBAL_POSITION_INT":
            position = msg
        elif msg.name.startswith("leg_"):
            legs.append((msg.name, msg.value))
        elif msg.name == "link_mbps" and position is not None and position.relative_alt > 90_000:
            e, n, _ = pymap3d.geodetic2enu(position.lat / 1e7, position.lon / 1e7, o.alt_m, o.lat, o.lon, o.alt_m)
            expected = rate_per_gbs(np.array([e, n]), sc.gbs_xy, sc.params).max() / 1e6
            link_checks.append((msg.value, expected))
    # leg p1 -> p2 is cleared (50 Mbit in 20 s of flight), leg p2 -> final is not (2000 Mbit)
    assert legs[:3] == [("leg_idx", 0.0), ("leg_proc", pytest.approx(50.0, rel=1e-5)), ("leg_q", 50.0)]
    assert legs[3:6][0] == ("leg_idx", 1.0) and legs[3:6][2] == ("leg_q", 2000.0)
    assert legs[4][1] < 2000.0 * 0.5
    assert any(sev == M.MAV_SEVERITY_INFO and "p1" in t for sev, t in texts)
    warning = [t for sev, t in texts if sev == M.MAV_SEVERITY_WARNING]
    assert len(warning) == 1 and "p2" in warning[0]
    # the stream's link rate is eq. 3 at the reported position (telemetry is sampled: allow 15 m of travel)
    assert len(link_checks) >= 3
    for got, expected in link_checks:
        assert got == pytest.approx(expected, rel=0.1)
    # processing on the p2 leg is what the rates allow: at most (f_U/C_U + max rate) * leg time
    leg_time = 300.0 / 15.0 + 15.0 / 2.5
    assert legs[4][1] <= (0.8 + 9.6) * leg_time
    assert v.energy.e_tx > 0 and v.energy.e_comp > 0
    assert v.energy.e_mission >= v.energy.e_mission_flight
