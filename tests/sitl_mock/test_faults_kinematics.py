"""Unit checks of the fault injector and the point-mass profile against statistics and closed forms."""
import math

import pytest

from sitl_mock.faults import FaultConfig, FaultInjector
from sitl_mock.kinematics import Limits, PointMass


def test_loss_and_duplicates_follow_their_probabilities_and_the_seed():
    n = 20_000
    inj = FaultInjector(FaultConfig(loss=0.2, duplicate=0.1, seed=7), stream=1)
    delivered = [inj.submit(k, 0.0, 0.0) for k in range(n)]
    lost = sum(1 for d in delivered if not d)
    doubled = sum(1 for d in delivered if len(d) == 2)
    sigma = math.sqrt(n * 0.2 * 0.8)
    assert abs(lost - 0.2 * n) < 4 * sigma
    kept = n - lost
    assert abs(doubled - 0.1 * kept) < 4 * math.sqrt(kept * 0.1 * 0.9)
    assert all(d == [k] * len(d) for k, d in enumerate(delivered) if d)
    again = FaultInjector(FaultConfig(loss=0.2, duplicate=0.1, seed=7), stream=1)
    assert [again.submit(k, 0.0, 0.0) for k in range(n)] == delivered      # seeded: same pattern
    other = FaultInjector(FaultConfig(loss=0.2, duplicate=0.1, seed=8), stream=1)
    assert [other.submit(k, 0.0, 0.0) for k in range(n)] != delivered


def test_latency_keeps_order_and_cut_window_blocks_everything():
    inj = FaultInjector(FaultConfig(latency_s=0.5, link_cut=(10.0, 20.0)), stream=0)
    assert inj.submit("a", wall_now=1.0, sim_time_s=0.0) == []
    assert inj.submit("b", wall_now=1.1, sim_time_s=0.0) == []
    assert inj.due(1.4) == []
    assert inj.due(1.55) == ["a"]
    assert inj.due(2.0) == ["b"]
    assert inj.submit("c", wall_now=3.0, sim_time_s=15.0) == [] and inj.due(10.0) == []
    assert inj.counters.cut == 1
    with pytest.raises(ValueError, match="loss"):
        FaultConfig(loss=1.0)
    with pytest.raises(ValueError, match="link_cut"):
        FaultConfig(link_cut=(5.0, 1.0))


def test_rest_to_rest_leg_matches_the_trapezoid_profile():
    lim = Limits(accel_mps2=2.5, dt_s=0.05)
    pm = PointMass(lim)
    t, speeds = 0.0, [0.0]
    arrived = False
    while not arrived:
        arrived, _ = pm.step_horizontal(1000.0, 0.0, 18.4, 0.0)
        t += lim.dt_s
        speeds.append(pm.h_speed)
    t_expected = 1000.0 / 18.4 + 18.4 / 2.5
    assert t == pytest.approx(t_expected, abs=2 * lim.dt_s)
    assert (pm.east, pm.north, pm.h_speed) == (1000.0, 0.0, 0.0)
    assert max(speeds) == pytest.approx(18.4)
    accel = [abs(b - a) / lim.dt_s for a, b in zip(speeds, speeds[1:])]
    assert max(accel[:-1]) <= 2.5 * 1.02                                  # braking within the limit
    assert pm.heading == pytest.approx(math.pi / 2)                        # east


def test_pass_through_keeps_the_exit_speed_and_climb_is_limited():
    lim = Limits(accel_mps2=2.5, climb_mps=2.5, vertical_accel_mps2=2.5)
    pm = PointMass(lim)
    pm.h_speed = 15.0
    arrived = False
    while not arrived:
        arrived, _ = pm.step_horizontal(0.0, 300.0, 15.0, exit_speed=8.0)
    assert pm.h_speed == pytest.approx(8.0, abs=0.2)
    t, up_speeds = 0.0, []
    done = False
    while not done:
        done, vz = pm.step_vertical(50.0)
        t += lim.dt_s
        up_speeds.append(vz)
    assert max(up_speeds) <= 2.5 + 1e-12
    assert t == pytest.approx(50.0 / 2.5 + 2.5 / 2.5, abs=2 * lim.dt_s)
    assert pm.up == 50.0 and pm.v_up == 0.0


def test_a_lowered_speed_limit_is_reached_at_the_acceleration_limit():
    lim = Limits(accel_mps2=2.5, dt_s=0.05)
    pm = PointMass(lim)
    pm.h_speed = 18.0
    speeds = []
    for _ in range(100):
        pm.step_horizontal(5000.0, 0.0, 8.0, 8.0)
        speeds.append(pm.h_speed)
    drops = [a - b for a, b in zip([18.0] + speeds, speeds)]
    assert max(drops) == pytest.approx(2.5 * 0.05)
    assert speeds[-1] == 8.0 and speeds.index(8.0) == pytest.approx((18.0 - 8.0) / 2.5 / 0.05, abs=1)
