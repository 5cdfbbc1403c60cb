"""The top of a PX4 take-off's climb, where a plan's first leg starts (ebtas_mav.vehicle.track.node_times: the
take-off altitude less 0.5 m first reached): the PX4 model gets there as the recorded PX4 1.15.4 SITL vehicles do,
just after the take-off's end and over home, not part-way along the first leg."""
from pathlib import Path

import numpy as np
import pytest

from ebtas_mav.vehicle.commands import DO_CHANGE_SPEED, NAV_DELAY, NAV_LAND, NAV_TAKEOFF, NAV_WAYPOINT
from ebtas_mav.vehicle.navigation import NavItem
from ebtas_mav.vehicle.px4 import DEFAULT_PX4_FIT, PX4_DEFAULT, fly_mission
from ebtas_mav.vehicle.track import ALTITUDE_TOL_M, Track
from ebtas_mav.vehicle.track import altitude_time as _altitude_time

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared" / "px4-sitl"
UP = 100.0


def altitude_time(flight, height):
    return _altitude_time(Track.from_flight(flight, (0.0, 0.0)), height)


def _mission(first=(0.0, 800.0), before=()):
    return ([NavItem(0, NAV_TAKEOFF, up=UP)] + [NavItem(1 + k, *it[0], **it[1]) for k, it in enumerate(before)]
            + [NavItem(1 + len(before), DO_CHANGE_SPEED, 1, 9.0, -1),
               NavItem(2 + len(before), NAV_WAYPOINT, 0, 0, 0, 0, first[0], first[1], UP),
               NavItem(3 + len(before), NAV_LAND, east=first[0], north=first[1], up=0.0)])


def test_the_top_of_the_climb_is_reached_over_home_just_after_the_take_off_ends():
    track = fly_mission(_mission(), PX4_DEFAULT)
    end = track.reached[0]
    top = altitude_time(track, UP - ALTITUDE_TOL_M)
    # the recorded vehicles: 0.82 s after the take-off's end on average (0.38-2.10 s); the model's 0.78 s
    assert 0.6 <= top - end <= 1.0
    k = np.searchsorted(track.t, top)
    assert np.hypot(track.east[k], track.north[k]) < 1.0      # still over home: the first leg starts there
    # the rest of the height is closed within seconds (recorded: within 0.2 m after ~2.4 s), never overshot,
    # and the first leg is flown level at the altitude
    assert altitude_time(track, UP - 0.2) - end == pytest.approx(2.4, abs=0.5)
    leg = (track.t > end + 10.0) & (np.hypot(track.east, track.north) < 790.0)
    assert leg.any() and np.all(np.abs(track.up[leg] - UP) < 0.01)
    assert track.up.max() <= UP + 1e-9
    assert track.climb[track.t <= top].max() > 0 and np.all(np.abs(track.climb[leg]) < 0.01)


def test_the_top_of_the_climb_does_not_depend_on_the_first_leg():
    tops = []
    for north in (60.0, 400.0, 1500.0):
        track = fly_mission(_mission((0.0, north)), PX4_DEFAULT)
        tops.append(altitude_time(track, UP - ALTITUDE_TOL_M) - track.reached[0])
    assert max(tops) - min(tops) < 0.11                       # one sample of the track


def test_the_height_left_is_closed_during_a_delay_after_the_take_off_too():
    track = fly_mission(_mission(before=[((NAV_DELAY, 5.0), {})]), PX4_DEFAULT)
    end = track.reached[0]
    assert altitude_time(track, UP - ALTITUDE_TOL_M) - end == pytest.approx(
        np.log(DEFAULT_PX4_FIT.takeoff_accept_m / ALTITUDE_TOL_M) / DEFAULT_PX4_FIT.level_gain, abs=0.15)
    still = (track.t > end) & (track.t < end + 5.0)
    assert np.all(np.hypot(track.east[still], track.north[still]) < 1e-9)


@pytest.mark.skipif(not SHARED.is_dir(), reason=f"no PX4 recordings at {SHARED}")
def test_the_first_leg_as_a_plan_states_it_matches_every_recorded_px4_flight():
    from mission_export.recorded_flights import load_px4_flights, px4_first_leg

    rows = [px4_first_leg(f) for f in load_px4_flights(SHARED)]
    assert len(rows) == 42
    rec_tops = np.array([r["rec_top_s"] for r in rows])
    assert abs(np.mean(rec_tops) - rows[0]["model_top_s"]) < 0.15
    pct = np.array([r["pct"] for r in rows])
    assert np.median(np.abs(pct)) <= 3.0
    # each within 7 % or 1.5 s (the recorded top of the climb alone spreads 0.4-2.1 s after the take-off's end)
    bad = [(r["flight"], round(r["pct"], 2)) for r in rows
           if not (abs(r["pct"]) <= 7.0 or abs(r["model_s"] - r["rec_s"]) <= 1.5)]
    assert not bad
