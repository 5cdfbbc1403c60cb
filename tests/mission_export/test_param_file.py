"""``.parm`` files: our writer and reader round-trip, pymavlink's reader agrees, bad files fail in one line naming
the file and the line, and ``export_plan`` / ``ebtas export`` write ``uav-<id>.parm`` beside each mission."""
from __future__ import annotations

import contextlib
import io
import math

import pytest
from pymavlink import mavparm

from ebtas_mav.vehicle import STOCK_ARDUCOPTER, VehicleProfile
from mission_export.errors import MissionFileError
from mission_export.export import build_missions, export_plan
from mission_export.param_file import (ParamFileError, format_param_file, parse_param_file, read_param_file,
                                       write_param_file)

from ebtas_mav.handmade import synthetic_plan

VALUES = {"WPNAV_SPEED": 2000.0, "WPNAV_ACCEL": 250.0, "WPNAV_JERK": 1.0, "ANGLE_MAX": 6000.0,
          "WPNAV_RADIUS": 200.0, "ODD_VALUE": 0.1 + 0.2, "NEG": -12.5, "TINY": 1e-7, "BIG": 123456789.0}


def _pymavlink_load(path) -> dict[str, float]:
    d = mavparm.MAVParmDict()
    with contextlib.redirect_stdout(io.StringIO()):  # it prints "Loaded N parameters"
        assert d.load(str(path), use_excludes=False)
    return dict(d)


def test_round_trip_is_exact_and_keeps_order(tmp_path):
    path = write_param_file(VALUES, tmp_path / "v.parm", ["what it is for", "second line"])
    text = path.read_text()
    assert text.startswith("# what it is for\n# second line\n")
    assert "ANGLE_MAX,6000\n" in text and "WPNAV_JERK,1\n" in text
    back = read_param_file(path)
    assert back == VALUES and list(back) == list(VALUES)


def test_pymavlink_reads_our_file_the_same(tmp_path):
    path = write_param_file(VALUES, tmp_path / "v.parm", ["header # with a hash"])
    assert _pymavlink_load(path) == VALUES


def test_our_reader_reads_pymavlink_files(tmp_path):
    d = mavparm.MAVParmDict()
    d.update(VehicleProfile().parameters())
    d["SYSID_THISMAV"] = 3.0
    with contextlib.redirect_stdout(io.StringIO()):
        d.save(str(tmp_path / "saved.parm"))
    back = read_param_file(tmp_path / "saved.parm")
    assert set(back) == set(d) and all(math.isclose(back[k], d[k], abs_tol=1e-6) for k in d)


def test_other_dialects_are_read():
    text = ("# Onboard parameters for Vehicle 1\n"
            "#\n# Vehicle-Id Component-Id Name Value Type\n"
            "1\t1\tANGLE_MAX\t4500\t9\n"         # QGroundControl export
            "wpnav_speed  1500   # trailing comment, lower case name\n"
            "WPNAV_ACCEL\t0x10\n"                # hex integer (pymavlink accepts it)
            "LAND_SPEED , 30\n"
            "\n")
    assert parse_param_file(text, "x.parm") == {"ANGLE_MAX": 4500.0, "WPNAV_SPEED": 1500.0, "WPNAV_ACCEL": 16.0,
                                                "LAND_SPEED": 30.0}


@pytest.mark.parametrize("text, line, what", [
    ("ANGLE_MAX,6000\nWPNAV_SPEED\n", 2, "1 fields, expected NAME,VALUE"),
    ("ANGLE_MAX,6000,1\n", 1, "3 comma-separated fields"),
    ("# c\nANGLE_MAX,sixty\n", 2, "ANGLE_MAX: expected a number, got 'sixty'"),
    ("ANGLE_MAX,nan\n", 1, "ANGLE_MAX: must be finite"),
    ("ANGLE_MAX,inf\n", 1, "must be finite"),
    ("A_NAME_LONGER_THAN_16,1\n", 1, "longer than 16 characters"),
    ("ANGLE-MAX,1\n", 1, "only A-Z, 0-9 and _"),
    ("ANGLE_MAX,1\n\nangle_max,2\n", 3, "ANGLE_MAX given twice (first on line 1)"),
    ("ANGLE_MAX 1 2\n", 1, "3 fields"),
])
def test_bad_rows_name_the_file_and_the_line(tmp_path, text, line, what):
    path = tmp_path / "bad.parm"
    path.write_text(text)
    with pytest.raises(ParamFileError) as err:
        read_param_file(path)
    message = str(err.value)
    assert message.startswith(f"{path}: line {line}: ") and what in message and "\n" not in message
    assert isinstance(err.value, MissionFileError)  # the CLI's one-line, exit-2 path


def test_missing_and_unwritable(tmp_path):
    with pytest.raises(ParamFileError, match="no such file"):
        read_param_file(tmp_path / "nope.parm")
    with pytest.raises(ParamFileError, match="cannot write WPNAV_SPEED: .*finite"):
        format_param_file({"WPNAV_SPEED": float("nan")})
    with pytest.raises(ParamFileError, match="cannot write parameter name 'BAD NAME'"):
        format_param_file({"BAD NAME": 1.0})
    assert read_param_file(write_param_file({}, tmp_path / "empty.parm", ["only a comment"])) == {}


def test_export_writes_the_profile_parameters_beside_each_mission(tmp_path):
    plan = synthetic_plan(2, points=4, uavs=2)
    paths = export_plan(plan, tmp_path)
    assert sorted(p.name for p in paths) == sorted(f"uav-{u.id}.{e}" for u in plan.uavs
                                                   for e in ("waypoints", "parm", "plan"))
    missions = build_missions(plan)
    for u in plan.uavs:
        path = tmp_path / f"uav-{u.id}.parm"
        assert read_param_file(path) == VehicleProfile().parameters()
        assert _pymavlink_load(path) == VehicleProfile().parameters()
        header = [line for line in path.read_text().splitlines() if line.startswith("#")]
        assert f"UAV {u.id}" in header[0] and f"uav-{u.id}.waypoints" in header[0]
        assert any("--set-params" in line for line in header)
        top = max(it.param2 for it in missions[u.id].items if it.command == 178)
        assert any(f"up to {top:.2f} m/s" in line and "holds 18.10 m/s" in line for line in header)
    assert export_plan(plan, tmp_path / "only", formats=("plan",))[0].suffix == ".plan"
    assert not list((tmp_path / "only").glob("*.parm"))


def test_export_uses_the_plan_vehicle_profile(tmp_path):
    import dataclasses

    plan = synthetic_plan(2, points=4, uavs=1)
    try:
        plan = dataclasses.replace(plan, vehicle=STOCK_ARDUCOPTER)
    except TypeError:  # a FleetPlan without a vehicle field yet: the exporter reads the attribute
        object.__setattr__(plan, "vehicle", STOCK_ARDUCOPTER)
    export_plan(plan, tmp_path, formats=("waypoints", "parm"))
    values = read_param_file(tmp_path / f"uav-{plan.uavs[0].id}.parm")
    assert values["ANGLE_MAX"] == 3000 and values["WPNAV_SPEED"] == 1000
    assert "holds 10.30 m/s (ANGLE_MAX 3000 cdeg)" in (tmp_path / f"uav-{plan.uavs[0].id}.parm").read_text()
