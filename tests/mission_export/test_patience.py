"""The ground station's waiting policy (mission_export.gcs.patience), and both clients waiting out a vehicle that the
machine does not schedule for 2 s in the middle of a mission upload and of a download, then flying the mission.

The starved vehicle is the mock (real MAVLink over loopback UDP): :meth:`sitl_mock.MockVehicle.stall` stops its
whole loop for 2 wall seconds — no answers, no telemetry, no heartbeat — at the moment the client sees the chosen
protocol message, as an overloaded machine would.  With the clients' old waits (a download item given up after 5
resends of 250 ms) the download failed here.
"""
from __future__ import annotations

import time

import pytest

from mission_export.export import build_missions
from mission_export.gcs.flight import MissionMonitor
from mission_export.gcs.mission import MissionUploadError
from mission_export.gcs.commands import VehicleCommandError
from mission_export.gcs.vehicle import VehicleLink
from mission_export.gcs.patience import Patience
from sitl_mock import MockVehicle, VehicleConfig
from sitl_mock.fleet import MockFleet
from ebtas_mav.handmade import small_scenario, straight_plan

STALL_S = 2.0


# ------------------------------------------------------------------------------------------- the policy
def test_waits_double_up_to_the_cap_and_an_answer_restarts_them():
    p = Patience(first_s=0.2, next_s=0.05, max_wait_s=0.3, give_up_s=10.0, min_resends=2)
    s = p.silence()
    assert s.wait_s == 0.2
    assert not s.expired() and s.wait_s == pytest.approx(0.3)  # doubled, capped
    assert not s.expired() and s.wait_s == pytest.approx(0.3)
    assert s.resends == 2
    s.answered()
    assert s.wait_s == 0.05 and s.resends == 0
    assert not s.expired() and s.wait_s == pytest.approx(0.1)
    assert p.silence(first=False).wait_s == 0.05


def test_an_exchange_is_given_up_only_after_the_silence_and_the_resends():
    p = Patience(first_s=0.01, max_wait_s=0.01, give_up_s=0.3, min_resends=3)
    s = p.silence()
    for _ in range(3):
        assert not s.expired()  # three resends, but only a few ms of silence
    time.sleep(0.31)
    assert s.expired()
    quick = Patience(first_s=0.01, give_up_s=0.0, min_resends=4).silence()
    assert [quick.expired() for _ in range(5)] == [False, False, False, False, True]


def test_bad_policies_are_refused():
    with pytest.raises(ValueError, match="first_s"):
        Patience(first_s=0)
    with pytest.raises(ValueError, match="give_up_s"):
        Patience(give_up_s=-1)


def test_a_vehicle_that_never_answers_is_given_up_after_the_patience():
    """A command to a vehicle that has gone silent: resent, then one line after ``give_up_s``."""
    with MockVehicle(VehicleConfig(port=0)) as v:
        with VehicleLink(v.address, name="a",
                         patience=Patience(first_s=0.1, max_wait_s=0.2, give_up_s=1.0, min_resends=3)) as link:
            link.wait_heartbeat(5)
            v.stall(5.0)
            time.sleep(0.1)  # it takes effect at the vehicle loop's next pass
            started = time.monotonic()
            with pytest.raises(VehicleCommandError, match=r"vehicle a: .* not acknowledged \(\d+ resends in 1\.\d s\)"):
                link.commands.arm()
            assert 1.0 <= time.monotonic() - started < 2.5


# ------------------------------------------------------------------------------------------- a starved vehicle
class StallAt:
    """A client listener: stall ``vehicle`` for ``STALL_S`` when the vehicle sends ``mtype`` with ``seq``."""

    def __init__(self, vehicle, mtype: str, seq: int):
        self.vehicle, self.mtype, self.seq = vehicle, mtype, seq
        self.at: float | None = None

    def __call__(self, msg) -> None:
        if self.at is None and msg.get_type() == self.mtype and int(msg.seq) == self.seq:
            self.at = time.monotonic()
            self.vehicle.stall(STALL_S)


def _session(client: str, address: str, listeners: list):
    if client == "mavsdk":
        from mission_export.gcs.mavsdk_client import MavsdkVehicle

        return MavsdkVehicle(address, name="a", on_message=listeners)
    return VehicleLink(address, name="a", on_message=listeners)


@pytest.fixture(scope="module")
def plan():
    return straight_plan(small_scenario(scale=4.0))


@pytest.mark.timeout(180)
@pytest.mark.parametrize("client", ["pymavlink", "mavsdk"])
def test_both_clients_wait_out_a_stalled_vehicle_in_upload_and_download_and_fly(plan, client):
    items = build_missions(plan)["a"].items
    k = len(items) // 2
    with MockFleet(1, base_port=0, scenario=plan.scenario, speedup=50.0, nav_model="point-mass") as fleet:
        vehicle = fleet.vehicles[0]
        in_upload = StallAt(vehicle, "MISSION_REQUEST_INT", k)   # the vehicle asks for item k, then stalls
        in_download = StallAt(vehicle, "MISSION_ITEM_INT", k)    # it sends item k, then stalls
        monitor = MissionMonitor(len(items))
        with _session(client, fleet.addresses[0], [in_upload, monitor]) as session:
            session.wait_heartbeat(15)
            started = time.monotonic()
            session.upload_mission(items)
            upload_s = time.monotonic() - started
            assert in_upload.at is not None and upload_s >= STALL_S
            duplicates_before = vehicle.missions.stats["items_sent"]
            session_listeners = _listeners(session)
            session_listeners.append(in_download)
            started = time.monotonic()
            session.verify_mission(items)
            download_s = time.monotonic() - started
            assert in_download.at is not None and download_s >= STALL_S
            # the client resent its request during the stall: the vehicle answered more requests than items
            assert vehicle.missions.stats["items_sent"] - duplicates_before > len(items)
            if client == "pymavlink":  # it resent the item during the upload's stall too (MAVSDK waits for the
                assert vehicle.missions.stats["re_requests"] >= 1  # vehicle's next request, resending nothing)
            session.start_mission()
            assert monitor.finished.wait(60), f"mission not finished: last item {monitor.last_reached}"
        assert monitor.last_reached == len(items) - 1
        assert vehicle.mission_finished and vehicle.landed
        assert vehicle.clock.slipped_s >= 2 * STALL_S * 0.8  # both stalls slipped the clock, not caught up
    assert vehicle.error is None and vehicle.handler_errors == []


def _listeners(session) -> list:
    """The listener list a session hands every vehicle message to (pymavlink link or MAVSDK relay)."""
    if isinstance(session, VehicleLink):
        return session.listeners
    return session._relay.listeners


def test_a_vehicle_gone_for_good_still_fails_the_download_in_bounded_time(plan):
    items = build_missions(plan)["a"].items
    with MockFleet(1, base_port=0, scenario=plan.scenario, speedup=50.0) as fleet:
        vehicle = fleet.vehicles[0]
        patience = Patience(first_s=0.2, next_s=0.1, max_wait_s=0.3, give_up_s=1.5, min_resends=3)
        with VehicleLink(fleet.addresses[0], name="a", patience=patience) as link:
            link.wait_heartbeat(15)
            link.upload_mission(items)
            vehicle.stop()
            started = time.monotonic()
            with pytest.raises(MissionUploadError, match=r"vehicle a: download timed out waiting for the mission "
                                                         r"count \(\d+ resends in 1\.\d s"):
                link.download_mission()
            assert time.monotonic() - started < 3.0
