"""Flying a fleet end to end against the project's mock vehicles (real MAVLink over loopback UDP).

The plan is hand-made (straight legs at the reference speed, :mod:`test_report_plans`), the missions come from
the real exporter, the vehicles are ``sitl_mock`` (their own kinematics, energy meter and data model) in the
ArduPilot flavour with the real-autopilot behaviours on: uploads refused with NO_SPACE for their first half wall
second, items stored as ArduCopter stores them, reached items reported as it does.  The tests that hold the flight
to the plan within 5 % fly the idealised point-mass kinematics (the plan has no acceleration); the ArduPilot
navigation model (ArduCopter-like acceleration, jerk and corners) flies the MAVSDK test.
Assertions use independent references: pymavlink's ``mavloss.py`` for the loss, the plan for what was planned,
the vehicle's own state for what it flew.
"""
from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from mission_export.export import build_missions
from mission_export.gcs.flight import FlightOptions, fly_fleet
from mission_export.gcs.mission import MissionUploadError
from mission_export.gcs.vehicle import VehicleLink
from mission_export.report import build_report
from mission_export.telemetry import link_loss, read_flight_log
from sitl_mock.fleet import MockFleet, MockFleetProcess
from ebtas_mav.handmade import small_scenario, straight_plan

pytestmark = pytest.mark.timeout(120)
SPEEDUP = 100.0
REFUSE_S = 0.5 * SPEEDUP  #: simulated seconds of NO_SPACE after boot (ArduPilot flavour): half a wall second
MAVLOSS = Path(sys.executable).with_name("mavloss.py")


def fly(plan, out_dir: Path, client: str = "pymavlink", loss: float = 0.0, kill: str | None = None,
        kill_at_seq: int = 4, link_timeout_s: float = 5.0, autopilot: str = "ardupilot",
        nav_model: str = "point-mass"):
    missions = {k: m.items for k, m in build_missions(plan).items()}
    config = dict(scenario=plan.scenario, speedup=SPEEDUP, loss=loss, autopilot=autopilot, nav_model=nav_model,
                  mission_refuse_until_s=REFUSE_S)
    # the vehicles in a process of their own, as ebtas fly runs them; in this one only where the test stops one
    fleet_of = (lambda: MockFleet(len(plan.uavs), base_port=0, **config)) if kill is not None else \
        (lambda: MockFleetProcess(len(plan.uavs), **config))
    with fleet_of() as fleet:
        ids = [u.id for u in plan.scenario.uavs]
        addresses = dict(zip(ids, fleet.addresses))
        if kill is not None:
            victim = fleet.vehicles[ids.index(kill)]

            def killer() -> None:
                deadline = time.monotonic() + 60
                while victim.current_seq < kill_at_seq and time.monotonic() < deadline:
                    time.sleep(0.01)
                victim.stop()

            threading.Thread(target=killer, daemon=True).start()
        outcomes = fly_fleet(missions, addresses, out_dir, FlightOptions(client=client, speedup=SPEEDUP,
                                                                          link_timeout_s=link_timeout_s),
                             {u.id: u.time_s + 200 for u in plan.uavs})
    return outcomes


@pytest.fixture(scope="module")
def plan():
    return straight_plan(small_scenario(scale=8.0))


@pytest.fixture(scope="module")
def clean_flight(plan, tmp_path_factory):
    out = tmp_path_factory.mktemp("clean")
    return out, fly(plan, out)


def test_every_uav_completes_and_the_report_passes(plan, clean_flight):
    out, outcomes = clean_flight
    assert [o.status for o in outcomes] == ["completed", "completed"]
    report, logs = build_report(plan, out, outcomes)
    for u in report.uavs:
        assert u.points_reached == u.points_planned == 3
        assert all(leg.ok and leg.processed_bits == pytest.approx(leg.q_bits, rel=1e-6) for leg in u.legs)
        assert abs(u.flown_time_s - u.planned_time_s) / u.planned_time_s < 0.05
        assert abs(u.flown_energy_j - u.planned_energy_j) / u.planned_energy_j < 0.05
        # the flown mission is never shorter than the plan: the plan has no acceleration
        assert u.flown_time_s > u.planned_time_s
    assert report.ok, [c.to_dict() for u in report.uavs for c in u.failed_checks]


def test_tlogs_are_standard_and_loss_free(plan, clean_flight):
    out, outcomes = clean_flight
    for o in outcomes:
        text = subprocess.run([sys.executable, str(MAVLOSS), str(o.tlog)], capture_output=True, text=True,
                              check=True).stdout
        assert "lost 0.0%" in text.splitlines()[-1], text
        counts = link_loss(o.tlog)
        assert counts[(o.system_id, 1)][1] == 0
        # every message the client received is in the file
        assert counts[(o.system_id, 1)][0] == o.messages


def test_the_flown_track_ends_where_the_vehicle_landed(plan, clean_flight):
    out, outcomes = clean_flight
    for o in outcomes:
        log = read_flight_log(o.tlog, plan.origin)
        end = np.array(plan.scenario.uav(o.uav_id).end)
        assert np.linalg.norm(log.xy[-1] - end) < 1.0
        assert log.up_m[-1] < 0.1 and log.up_m.max() == pytest.approx(plan.params.h_uav_m, abs=0.5)


def test_mavsdk_client_flies_the_same_mission_on_the_ardupilot_navigation_model(plan, tmp_path):
    outcomes = fly(plan, tmp_path, client="mavsdk", nav_model="ardupilot")
    assert [o.status for o in outcomes] == ["completed", "completed"], [o.error for o in outcomes]
    assert all(o.last_item_reached == o.items_total - 1 for o in outcomes)
    report, _ = build_report(plan, tmp_path, outcomes)
    for u in report.uavs:
        assert u.points_reached == u.points_planned == 3
        assert all(leg.ok for leg in u.legs)
        # slower than a plan without acceleration, as ArduCopter is, but not by much on these long legs
        assert u.planned_time_s < u.flown_time_s < 1.15 * u.planned_time_s


def test_ten_percent_loss_shows_in_mavloss_and_the_flight_still_passes(plan, tmp_path):
    outcomes = fly(plan, tmp_path, loss=0.10)
    assert [o.status for o in outcomes] == ["completed", "completed"], [o.error for o in outcomes]
    for o in outcomes:
        text = subprocess.run([sys.executable, str(MAVLOSS), str(o.tlog)], capture_output=True, text=True,
                              check=True).stdout
        pct = float(text.splitlines()[-1].split("lost")[1].strip().rstrip("%"))
        assert 8.0 <= pct <= 12.0, text  # ~ the 10 % the mock was told to drop (binomial spread over ~10^4)
    report, _ = build_report(plan, tmp_path, outcomes)
    assert all(u.link_loss == pytest.approx(0.10, abs=0.02) for u in report.uavs)
    assert report.ok, [c.to_dict() for u in report.uavs for c in u.failed_checks]


def test_a_vehicle_killed_mid_mission_is_reported_and_the_other_finishes(plan, tmp_path):
    started = time.monotonic()
    outcomes = fly(plan, tmp_path, kill="b", kill_at_seq=5, link_timeout_s=2.0)
    assert time.monotonic() - started < 60  # no hang
    by_id = {o.uav_id: o for o in outcomes}
    assert by_id["a"].status == "completed"
    assert by_id["b"].status == "lost" and "vehicle b" in by_id["b"].error
    report, logs = build_report(plan, tmp_path, outcomes)
    assert not report.ok and report.uav("a").ok
    b = report.uav("b")
    not_flown = [f"{leg.from_id}->{leg.to_id}" for leg in b.legs if leg.status == "not flown"]
    assert not_flown and not_flown[-1] == "p6->sF"
    first = not_flown[0].replace("->", " -> ")
    assert b.error.startswith(f"UAV b lost on leg {first}; {len(not_flown)} leg(s) not flown (vehicle b: no message")
    assert b.points_reached < b.points_planned
    # both tlogs are complete and readable to their last frame by pymavlink's tools
    for o in outcomes:
        text = subprocess.run([sys.executable, str(MAVLOSS), str(o.tlog)], capture_output=True, text=True,
                              check=True).stdout
        assert "lost 0.0%" in text.splitlines()[-1]
        assert link_loss(o.tlog)[(o.system_id, 1)][0] == o.messages


def test_a_rejected_item_names_vehicle_item_and_result(plan, tmp_path):
    missions = {k: m.items for k, m in build_missions(plan).items()}
    items = list(missions["a"])
    from dataclasses import replace

    items[4] = replace(items[4], command=17)  # NAV_LOITER_UNLIM: the mock does not fly it
    with MockFleet(1, base_port=0, scenario=plan.scenario, speedup=SPEEDUP) as fleet:
        with VehicleLink(fleet.addresses[0], name="a") as link:
            link.wait_heartbeat(5)
            with pytest.raises(MissionUploadError, match=r"vehicle a: mission rejected at item 4 "
                                                         r"\(MAV_CMD_NAV_LOITER_UNLIM.*MAV_MISSION_UNSUPPORTED"):
                link.upload_mission(items)
            # the rejected upload left no partial mission behind (the mock replaces atomically)
            assert link.download_mission() == []
