"""QGC WPL 110 writer/reader (mission_export.qgc_wpl) against pymavlink's independent parser, round trips and
one-line errors with the line number."""
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mission_export.errors import MissionFileError
from mission_export.export import build_missions
from mission_export.qgc_wpl import format_float, parse_waypoints, read_waypoints, write_waypoints

from ebtas_mav.handmade import synthetic_plan

os.environ.setdefault("MAVLINK20", "1")


@pytest.fixture(scope="module")
def missions():
    return build_missions(synthetic_plan(21, points=8, uavs=2))


@pytest.fixture()
def written(missions, tmp_path):
    paths = {}
    for uav_id, m in missions.items():
        paths[uav_id] = write_waypoints(m.items, tmp_path / f"uav-{uav_id}.waypoints")
    return paths


def test_pymavlink_loads_the_same_items(missions, written):
    from pymavlink import mavwp

    for uav_id, path in written.items():
        items = missions[uav_id].items
        loader = mavwp.MAVWPLoader()
        assert loader.load(str(path)) == len(items)
        for it in items:
            wp = loader.wp(it.seq)
            assert (wp.seq, wp.frame, wp.command, wp.current, wp.autocontinue) == (
                it.seq, it.frame, it.command, it.current, it.autocontinue)
            # MAVWPLoader keeps lat/lon as float32 (ulp 3.8e-6 deg near 47 deg), params likewise
            assert np.allclose([wp.x, wp.y], [it.x, it.y], rtol=0, atol=4e-6)
            assert np.allclose([wp.param1, wp.param2, wp.param3, wp.param4, wp.z],
                               [it.param1, it.param2, it.param3, it.param4, it.z], rtol=1e-6, atol=1e-6)


def test_reading_back_gives_identical_items(missions, written):
    for uav_id, path in written.items():
        assert read_waypoints(path) == missions[uav_id].items  # exact float64 equality


def test_at_least_seven_decimals_in_coordinates(written):
    for path in written.values():
        for line in path.read_text().splitlines()[1:]:
            fields = line.split("\t")
            assert len(fields) == 12
            assert all(len(f.split(".")[1]) >= 7 for f in fields[4:11])


@settings(max_examples=300, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e7, max_value=1e7))
def test_float_format_round_trips_exactly(value):
    text = format_float(value)
    assert float(text) == value and len(text.split(".")[1]) >= 7 and "e" not in text


GOOD = "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.3977420\t8.5455940\t488.0\t1\n" \
       "1\t0\t3\t22\t0\t0\t0\t0\t47.3977420\t8.5455940\t100.0\t1\n" \
       "2\t0\t3\t16\t0\t2\t0\t0\t47.3987420\t8.5465940\t100.0\t1\n"


@pytest.mark.parametrize("text,line,what", [
    ("QGC WPL 120\n" + GOOD.split("\n", 1)[1], 1, "bad header"),
    ("", 1, "bad header"),
    (GOOD.replace("2\t0\t3\t16\t0\t2\t0\t0\t47.3987420\t8.5465940\t100.0\t1", "2\t0\t3\t16\t0\t2\t0\t0\t47.39"), 4,
     "9 fields, expected 12"),
    (GOOD.replace("47.3987420", "north"), 4, "latitude: expected a number, got 'north'"),
    (GOOD.replace("\t22\t", "\t9999\t"), 3, "unknown MAV_CMD 9999"),
    (GOOD.replace("1\t0\t3\t22", "5\t0\t3\t22"), 3, "index 5 out of sequence, expected 1"),
    (GOOD.replace("1\t0\t3\t22", "1\t0\t99\t22"), 3, "unknown MAV_FRAME 99"),
    (GOOD.replace("\t3\t22\t", "\t3.5\t22\t"), 3, "frame: expected an integer"),
])
def test_malformed_files_give_one_line_errors_with_the_line_number(text, line, what):
    with pytest.raises(MissionFileError) as err:
        parse_waypoints(text, "x.waypoints")
    message = str(err.value)
    assert message.startswith(f"x.waypoints: line {line}: ") and what in message and "\n" not in message


def test_truncated_file_is_an_error(written):
    path = next(iter(written.values()))
    text = path.read_text()
    cut = text[: len(text) - 20]  # in the middle of the last row
    n_lines = cut.count("\n") + 1
    with pytest.raises(MissionFileError, match=rf"line {n_lines}: \d+ fields, expected 12"):
        parse_waypoints(cut, str(path))


def test_ground_station_variants_are_accepted():
    variant = GOOD.replace("QGC WPL 110", "QGC WPL 100").replace("\t", "  ").replace("0  0  47.398", "0  nan  47.398")
    items = parse_waypoints(variant)
    assert len(items) == 3 and np.isnan(items[2].param4) and items[2].same_as(items[2])


def test_cli_prints_one_line_and_exits_2(tmp_path):
    bad = tmp_path / "bad.waypoints"
    bad.write_text(GOOD.replace("\t22\t", "\t9999\t"))
    proc = subprocess.run([sys.executable, "-m", "ebtas_mav.cli", "mission", "show", str(bad)], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"ebtas: error: {bad}: line 3: command: unknown MAV_CMD 9999"
