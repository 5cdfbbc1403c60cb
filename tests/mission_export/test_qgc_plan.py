"""QGC .plan writer/reader (mission_export.qgc_plan): round trips, fence and rally points, line-numbered errors."""
import json

import numpy as np
import pytest

from mission_export.errors import MissionFileError
from mission_export.export import build_missions, export_plan
from ebtas_mav.geodesy import geodetic_to_horizontal
from mission_export.qgc_plan import parse_plan_document, read_plan_document, read_plan_file, write_plan_file

from ebtas_mav.handmade import synthetic_plan


@pytest.fixture(scope="module")
def plan():
    return synthetic_plan(31, points=6, uavs=2)


@pytest.fixture()
def plan_files(plan, tmp_path):
    return export_plan(plan, tmp_path, formats=("plan",))


def test_reading_back_gives_identical_items(plan, plan_files):
    missions = build_missions(plan)
    for path in plan_files:
        uav_id = path.stem.removeprefix("uav-")
        assert read_plan_file(path) == missions[uav_id].items


def test_layout_follows_qgc(plan_files):
    data = json.loads(plan_files[0].read_text())
    assert data["fileType"] == "Plan" and data["version"] == 1
    mission = data["mission"]
    assert mission["version"] == 2 and mission["firmwareType"] == 3 and mission["vehicleType"] == 2
    assert len(mission["plannedHomePosition"]) == 3
    first = mission["items"][0]
    assert first["type"] == "SimpleItem" and first["command"] == 22 and first["frame"] == 3
    assert first["doJumpId"] == 1 and len(first["params"]) == 7
    assert data["geoFence"]["version"] == 2 and data["rallyPoints"]["version"] == 2


def test_fence_contains_the_path_and_rally_is_the_end_point(plan, plan_files):
    for path in plan_files:
        doc = read_plan_document(path)
        uav = plan.scenario.uav(path.stem.removeprefix("uav-"))
        (poly,) = doc.fence_polygons
        corners = geodetic_to_horizontal([p[0] for p in poly], [p[1] for p in poly], plan.origin)
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        wps = [it for it in doc.items[1:] if it.x != 0]
        xy = geodetic_to_horizontal([it.x for it in wps], [it.y for it in wps], plan.origin)
        assert np.all(xy >= lo + 99.0) and np.all(xy <= hi - 99.0)  # 100 m margin
        (rally,) = doc.rally_points
        assert np.allclose(geodetic_to_horizontal(rally[0], rally[1], plan.origin), [uav.end], atol=1e-6)
        assert rally[2] == plan.params.h_uav_m


def test_nan_params_are_written_as_null_and_read_back(plan, tmp_path):
    from dataclasses import replace

    items = build_missions(plan)[plan.uavs[0].id].items
    items = [items[0], replace(items[1], param4=float("nan")), *items[2:]]
    path = write_plan_file(items, tmp_path / "nan.plan")
    assert json.loads(path.read_text())["mission"]["items"][0]["params"][3] is None
    back = read_plan_file(path)
    assert all(a.same_as(b) for a, b in zip(back, items)) and len(back) == len(items)


def _line_of(text: str, needle: str, occurrence: int = 0) -> int:
    pos = -1
    for _ in range(occurrence + 1):
        pos = text.index(needle, pos + 1)
    return text.count("\n", 0, pos) + 1


def test_errors_name_the_line(plan_files):
    text = plan_files[0].read_text()
    with pytest.raises(MissionFileError, match=r"line \d+: invalid JSON"):
        parse_plan_document(text[: len(text) // 2], "t.plan")
    # an unknown command in the 4th item: the error names the line where that item's object starts
    data = json.loads(text)
    data["mission"]["items"][3]["command"] = 9999
    bad = json.dumps(data, indent=2)
    item_line = _line_of(bad, '"type": "SimpleItem"', 3) - 1
    with pytest.raises(MissionFileError) as err:
        parse_plan_document(bad, "t.plan")
    assert str(err.value) == f"t.plan: line {item_line}: mission.items[3].command: unknown MAV_CMD 9999"
    data = json.loads(text)
    data["mission"]["items"][2]["params"][4] = "north"
    with pytest.raises(MissionFileError, match=r"line \d+: mission.items\[2\].params\[4\]: expected a finite number"):
        parse_plan_document(json.dumps(data, indent=2), "t.plan")
    data = json.loads(text)
    del data["rallyPoints"]
    with pytest.raises(MissionFileError, match=r"line 1: rallyPoints: missing"):
        parse_plan_document(json.dumps(data, indent=2), "t.plan")
    data = json.loads(text)
    data["mission"]["items"][0]["params"] = [0, 0]
    with pytest.raises(MissionFileError, match=r"mission.items\[0\].params: 2 values, expected 7"):
        parse_plan_document(json.dumps(data, indent=2), "t.plan")
