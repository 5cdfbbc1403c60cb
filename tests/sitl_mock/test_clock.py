"""The mock's lockstep clock (sitl_mock.clock) and the vehicle loop that follows it under load."""
from __future__ import annotations

import time

import pytest

from sitl_mock import MockVehicle, VehicleConfig
from sitl_mock.clock import LockstepClock


def test_a_vehicle_that_keeps_up_follows_the_asked_speedup():
    clock = LockstepClock(50.0, max_lag_s=0.1)
    clock.start(100.0)
    sim = 0.0
    for k in range(1, 101):  # one step of 0.05 s simulated every millisecond of wall: 50x exactly
        wall = 100.0 + k * 0.001
        target = clock.target(wall, sim)
        assert target == pytest.approx(k * 0.05)
        sim = target
    assert clock.slipped_s == 0.0
    assert clock.achieved(100.1, sim) == pytest.approx(50.0)
    assert clock.wall_at(sim + 0.05) == pytest.approx(100.101)


def test_a_short_hiccup_is_caught_up_a_long_one_slips():
    clock = LockstepClock(10.0, max_lag_s=0.1)
    clock.start(0.0)
    # 0.08 s of wall without stepping: owed 0.8 simulated s, within the 0.1 s lag -> caught up in full
    assert clock.target(0.08, 0.0) == pytest.approx(0.8)
    assert clock.slipped_s == 0.0
    # then 2 s of wall without stepping: only 0.1 s of wall (1 simulated s) is still owed; the rest slipped
    assert clock.target(2.08, 0.8) == pytest.approx(0.8 + 1.0)
    assert clock.slipped_s == pytest.approx(2.08 - 0.08 - 0.1)
    # from there on the clock runs at the asked speed again, anchored after the slip
    assert clock.target(2.18, 1.8) == pytest.approx(1.8 + 1.0)
    assert clock.achieved(2.18, 2.8) == pytest.approx(2.8 / 2.18)


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="speedup"):
        LockstepClock(0.0)
    with pytest.raises(ValueError, match="max_lag_s"):
        LockstepClock(1.0, max_lag_s=-1)


def test_a_stalled_vehicle_slips_its_clock_instead_of_bursting():
    """A vehicle that did not run for 1 s (``stall``) at 20x does not jump 20 simulated seconds ahead: its clock
    slips, it reports the lower speed-up, and it answers at once again."""
    with MockVehicle(VehicleConfig(port=0, speedup=20.0)) as v:
        time.sleep(0.5)
        before = v.sim_time
        assert before == pytest.approx(0.5 * 20.0, rel=0.3)
        v.stall(1.0)
        time.sleep(1.3)  # the stall, then 0.3 s of running again
        gained = v.sim_time - before
        assert gained < 1.3 * 20.0 * 0.6  # had it caught up, ~26 simulated s; lockstep gives ~6 + the lag
        assert v.clock.slipped_s > 0.8
        assert v.achieved_speedup < 0.75 * 20.0
    assert v.error is None and v.handler_errors == []
