"""The parameter client (mission_export.gcs.params) over real loopback sockets: reads with retries on a lossy
link and a bounded timeout, sets read back and checked, the pre-flight check against the plan's vehicle profile,
and ``ebtas fly --set-params`` / the pre-flight stop on mock vehicles (values read back with pymavlink's own
client, independent of ours)."""
from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from types import SimpleNamespace

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from ebtas_mav.plan import save_plan  # noqa: E402
from ebtas_mav.vehicle import STOCK_ARDUCOPTER, VehicleProfile  # noqa: E402
from mission_export.export import export_plan  # noqa: E402
from mission_export.gcs.vehicle import VehicleLink  # noqa: E402
from mission_export.param_file import read_param_file, write_param_file  # noqa: E402
from mission_export.gcs.patience import Patience  # noqa: E402
from mission_export.gcs.params import (PreflightError, VehicleParamError, preflight_check,  # noqa: E402
                                       prepare_fleet, prepare_vehicle, read_parameters, set_parameters)
from sitl_mock import MockVehicle, VehicleConfig  # noqa: E402
from sitl_mock._mavlink import mavlink as M  # noqa: E402
from sitl_mock.param_vehicle import ParamOnlyVehicle  # noqa: E402
from ebtas_mav.handmade import synthetic_plan  # noqa: E402

NAMES = list(VehicleProfile().parameters())
#: quick resends for a lossy link, and a short give-up for a vehicle that never answers
FAST = Patience(first_s=0.2, next_s=0.2, max_wait_s=0.2)
SHORT = Patience(first_s=0.2, next_s=0.2, max_wait_s=0.2, give_up_s=0.5, min_resends=2)
AT_18 = [SimpleNamespace(command=22, param1=0.0, param2=0.0), SimpleNamespace(command=178, param1=1.0, param2=18.0),
         SimpleNamespace(command=16, param1=0.0, param2=2.0)]


@pytest.fixture
def harness():
    made = []

    def make(**kw):
        made.append(ParamOnlyVehicle(**kw))
        return made[-1]

    yield make
    for v in made:
        v.close()


@pytest.fixture
def mock_vehicle():
    """A started MockVehicle (the real mock) with the given profile."""
    made = []

    def make(profile, speedup=50.0, **config):
        v = MockVehicle(VehicleConfig(port=0, speedup=speedup, profile=profile, **config)).start()
        made.append(v)
        return v

    yield make
    for v in made:
        v.stop()
    for v in made:
        assert v.error is None and v.handler_errors == [], (v.error, v.handler_errors)


def independent_read(address: str, names) -> dict[str, float]:
    """pymavlink's own client (mavutil param_fetch_one), sharing nothing with mission_export."""
    _, host, port = address.split(":")
    conn = mavutil.mavlink_connection(f"udpout:{host}:{port}", source_system=254, source_component=190)
    try:
        end, hb = time.monotonic() + 5, None
        while hb is None and time.monotonic() < end:
            conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.3)
        assert hb is not None, f"no heartbeat from {address}"
        conn.target_system, conn.target_component = hb.get_srcSystem(), hb.get_srcComponent()
        out: dict[str, float] = {}
        for name in names:
            for _ in range(5):
                conn.param_fetch_one(name)
                m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5,
                                    condition=f"PARAM_VALUE.param_id == '{name}'")
                if m is not None:
                    out[name] = m.param_value
                    break
        return out
    finally:
        conn.close()


def _link(address, name="v"):
    link = VehicleLink(address, name=name)
    link.wait_heartbeat(5)
    return link


# ------------------------------------------------------------------------------------------- client
def test_read_and_set_over_a_lossy_link(harness):
    v = harness(profile=STOCK_ARDUCOPTER, loss=0.3)
    with _link(v.address) as link:
        assert read_parameters(link, NAMES, FAST) == STOCK_ARDUCOPTER.parameters()
        back = set_parameters(link, {"ANGLE_MAX": 4500, "WPNAV_ACCEL": 120.5}, FAST)
    assert back == {"ANGLE_MAX": 4500.0, "WPNAV_ACCEL": 120.5}
    assert v.service.values["ANGLE_MAX"] == 4500 and v.service.values["WPNAV_ACCEL"] == 120.5


def test_a_vehicle_that_does_not_answer_times_out_in_bounded_time(harness):
    v = harness(serve=False)
    with _link(v.address, "a") as link:
        started = time.monotonic()
        with pytest.raises(VehicleParamError) as err:
            read_parameters(link, ["ANGLE_MAX", "WPNAV_SPEED"], SHORT)
        took = time.monotonic() - started
        assert read_parameters(link, ["ANGLE_MAX"], Patience(first_s=0.1, give_up_s=0, min_resends=0), allow_missing=True) == {}
        with pytest.raises(VehicleParamError, match=r"vehicle a: parameter ANGLE_MAX: PARAM_SET to 6000 not answered"):
            set_parameters(link, {"ANGLE_MAX": 6000}, Patience(first_s=0.1, max_wait_s=0.1, give_up_s=0.1, min_resends=1))
    assert 0.55 <= took < 1.5 and v.requests >= 6  # 3 rounds of 0.2 s, 2 requests each
    message = str(err.value)
    assert message.startswith("vehicle a: parameters ANGLE_MAX, WPNAV_SPEED not answered") and "\n" not in message


def test_a_refused_value_is_a_one_line_error_with_wanted_and_read(harness):
    v = harness()
    with _link(v.address, "b") as link:
        with pytest.raises(VehicleParamError) as err:
            set_parameters(link, {"WPNAV_SPEED": 1500, "ANGLE_MAX": 9000})
    assert str(err.value) == "vehicle b: parameter ANGLE_MAX: wanted 9000, read 6000 after PARAM_SET"
    assert v.service.values["WPNAV_SPEED"] == 1500  # the one it could take was taken


# ------------------------------------------------------------------------------------------- the check
def test_preflight_check_error_warning_and_clean():
    plan = VehicleProfile()
    slow = preflight_check("a", STOCK_ARDUCOPTER.parameters(), plan, AT_18)
    assert not slow.ok and math.isclose(slow.hold_speed_mps, 10.3)
    (error,) = slow.errors
    assert "18.00 m/s" in error and "ANGLE_MAX = 3000" in error and "10.30 m/s" in error and "6000" in error
    assert "WPNAV_SPEED = 1000 on the vehicle, the plan assumes 2000" in slow.warnings
    assert slow.line().startswith("UAV a: the mission commands up to 18.00 m/s")
    slower_plan = preflight_check("a", STOCK_ARDUCOPTER.parameters(), plan, AT_18[:1] + [AT_18[2]])
    assert slower_plan.ok  # nothing commanded above what it holds: only the differences are reported
    accel = preflight_check("a", {**plan.parameters(), "WPNAV_ACCEL": 100.0}, plan, AT_18)
    assert accel.ok and accel.warnings == ["WPNAV_ACCEL = 100 on the vehicle, the plan assumes 250"]
    clean = preflight_check("a", plan.parameters(), plan, AT_18)
    assert clean.ok and not clean.warnings and "parameters as planned (holds 18.10 m/s" in clean.line()
    silent = preflight_check("a", {}, plan, AT_18)
    assert silent.ok and "reports none of the navigation parameters" in silent.warnings[0]
    # an airframe speed fixed by the plan scales with the vehicle's lean limit
    fixed = VehicleProfile(max_speed_mps=19.0)
    assert not preflight_check("a", {**fixed.parameters(), "ANGLE_MAX": 3000.0}, fixed, AT_18).ok
    assert preflight_check("a", fixed.parameters(), fixed, AT_18).ok
    px4 = preflight_check("a", VehicleProfile(autopilot="px4", angle_max_cdeg=3000).parameters(), plan, AT_18,
                          is_px4=True)
    assert not px4.ok and "MPC_TILTMAX_AIR = 30" in px4.errors[0]


def test_preflight_fires_on_a_mock_at_angle_max_3000_and_not_on_the_calibration_vehicle(mock_vehicle):
    stock = mock_vehicle(STOCK_ARDUCOPTER)
    calibration = mock_vehicle(VehicleProfile())
    missions = {"a": AT_18, "b": AT_18}
    with pytest.raises(PreflightError) as err:
        prepare_fleet(VehicleProfile(), missions, {"a": stock.address, "b": calibration.address})
    message = str(err.value)
    assert message.startswith("pre-flight check: UAV a: the mission commands up to 18.00 m/s but with ANGLE_MAX = "
                              "3000 the vehicle holds at most 10.30 m/s") and "UAV b" not in message
    assert "\n" not in message and err.value.exit_code == 2
    (ok,) = prepare_fleet(VehicleProfile(), {"b": AT_18}, {"b": calibration.address})
    assert ok.ok and not ok.warnings and ok.values == VehicleProfile().parameters()
    assert not stock.armed and not calibration.armed


def test_set_params_from_the_parm_file_then_check(mock_vehicle, tmp_path):
    v = mock_vehicle(STOCK_ARDUCOPTER)
    write_param_file({**VehicleProfile().parameters(), "ANGLE_MAX": 4500}, tmp_path / "uav-a.parm")
    with pytest.raises(PreflightError, match=r"ANGLE_MAX = 4500 the vehicle holds at most 15.20 m/s"):
        prepare_fleet(VehicleProfile(), {"a": AT_18}, {"a": v.address}, tmp_path, set_params=True)
    assert independent_read(v.address, ["ANGLE_MAX", "WPNAV_SPEED"]) == {"ANGLE_MAX": 4500.0, "WPNAV_SPEED": 2000.0}
    assert math.isclose(v.profile.hold_speed_mps, 15.2)
    (tmp_path / "uav-a.parm").unlink()  # no file: the plan profile's parameters
    r = prepare_vehicle("a", v.address, VehicleProfile(), AT_18, tmp_path, set_params=True)
    assert r.ok and r.set_values == VehicleProfile().parameters() and "after --set-params" in r.line()
    assert independent_read(v.address, NAMES) == VehicleProfile().parameters()


# ------------------------------------------------------------------------------------------- ebtas fly
def _ebtas(*args, timeout=180):
    return subprocess.run([sys.executable, "-m", "ebtas_mav.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture
def plandir(tmp_path):
    plan = synthetic_plan(4, points=2, uavs=1)
    save_plan(plan, tmp_path / "plan.json")
    export_plan(plan, tmp_path)
    return tmp_path


def test_fly_stops_before_arming_when_the_vehicle_cannot_hold_the_speed(mock_vehicle, plandir):
    v = mock_vehicle(STOCK_ARDUCOPTER, speedup=100.0)
    proc = _ebtas("fly", plandir, "--connect", v.address, "--speedup", "100", "--no-plot")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    (line,) = proc.stderr.splitlines()
    assert line.startswith("ebtas: error: pre-flight check: UAV a: the mission commands up to ")
    assert "ANGLE_MAX = 3000 the vehicle holds at most 10.30 m/s" in line and "Traceback" not in proc.stderr
    assert not v.armed and len(v.missions.mission) == 0  # nothing uploaded, never armed


def test_fly_set_params_applies_the_plan_parameters_then_flies(mock_vehicle, plandir):
    v = mock_vehicle(STOCK_ARDUCOPTER, speedup=100.0)
    assert read_param_file(plandir / "uav-a.parm") == VehicleProfile().parameters()
    proc = _ebtas("fly", plandir, "--connect", v.address, "--speedup", "100", "--no-plot", "--set-params")
    assert proc.returncode in (0, 6), proc.stdout + proc.stderr  # 6: a report check; the flight itself ran
    assert "fly: pre-flight: UAV a: parameters as planned (holds 18.10 m/s" in proc.stdout
    assert "after --set-params" in proc.stdout and "pre-flight" not in proc.stderr
    assert "UAV a: completed" in proc.stdout
    assert independent_read(v.address, NAMES) == VehicleProfile().parameters()
    assert v.profile == VehicleProfile()
