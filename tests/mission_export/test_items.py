"""Mission items built from a plan (mission_export.items via build_missions): structure and conventions."""
import math
import warnings

import numpy as np
import pytest

from mission_export.errors import ExportError
from mission_export.export import ExportOptions, MissionBudgetWarning, build_missions
from ebtas_mav.geodesy import geodetic_to_horizontal
from ebtas_mav.vehicle.commands import (DO_CHANGE_SPEED, FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, NAV_LAND,
                                        NAV_RETURN_TO_LAUNCH, NAV_SPLINE_WAYPOINT, NAV_TAKEOFF, NAV_WAYPOINT)

from ebtas_mav.handmade import synthetic_plan


@pytest.fixture(scope="module")
def plan():
    return synthetic_plan(11, points=6, uavs=2)


def positions(items, origin):
    pos = [it for it in items if it.command in (NAV_WAYPOINT, NAV_SPLINE_WAYPOINT, NAV_LAND) and it.seq > 0]
    return pos, geodetic_to_horizontal([it.x for it in pos], [it.y for it in pos], origin)


def test_home_takeoff_speed_waypoints_land(plan):
    missions = build_missions(plan)
    for u in plan.uavs:
        m = missions[u.id]
        uav = plan.scenario.uav(u.id)
        items = m.items
        assert [it.seq for it in items] == list(range(len(items)))
        assert [it.current for it in items] == [1] + [0] * (len(items) - 1)
        home, takeoff, first_speed = items[0], items[1], items[2]
        assert (home.frame, home.command, home.z) == (FRAME_GLOBAL, NAV_WAYPOINT, plan.origin.alt_m)
        assert np.allclose(geodetic_to_horizontal(home.x, home.y, plan.origin), [uav.start], atol=1e-6)
        assert m.home == (home.x, home.y, home.z)
        assert (takeoff.command, takeoff.frame, takeoff.z) == (NAV_TAKEOFF, FRAME_GLOBAL_RELATIVE_ALT,
                                                               plan.params.h_uav_m)
        assert first_speed.command == DO_CHANGE_SPEED and first_speed.param1 == 1.0
        last = items[-1]
        assert last.command == NAV_LAND and last.frame == FRAME_GLOBAL_RELATIVE_ALT
        assert np.allclose(geodetic_to_horizontal(last.x, last.y, plan.origin), [uav.end], atol=1e-6)
        for it in items[1:]:
            if it.command in (NAV_WAYPOINT, NAV_SPLINE_WAYPOINT):
                assert it.frame == FRAME_GLOBAL_RELATIVE_ALT and it.z == plan.params.h_uav_m


def test_cruise_points_hold_their_hover_time_with_the_cruise_radius(plan):
    options = ExportOptions(cruise_acceptance_m=2.0, shape_acceptance_m=7.0)
    missions = build_missions(plan, options)
    for u in plan.uavs:
        wps, xy = positions(missions[u.id].items, plan.origin)
        for pid in u.points:
            point = plan.scenario.point(pid)
            k = int(np.argmin(np.linalg.norm(xy - point.xy, axis=1)))
            assert np.linalg.norm(xy[k] - point.xy) < 1e-6
            assert wps[k].param1 == math.ceil(point.hover_s) and wps[k].param2 == 2.0
        shape = [w for w in wps if w.command in (NAV_WAYPOINT, NAV_SPLINE_WAYPOINT) and w.param2 == 7.0]
        assert shape, "a wavy plan keeps some shape points"
        assert all(w.param1 == int(w.param1) for w in wps)  # whole seconds for ArduPilot


def test_rtl_option_ends_with_a_waypoint_over_the_end_point_then_rtl(plan):
    m = build_missions(plan, ExportOptions(end_action="rtl"))[plan.uavs[0].id]
    assert m.items[-1].command == NAV_RETURN_TO_LAUNCH and m.items[-2].command in (NAV_WAYPOINT, NAV_SPLINE_WAYPOINT)
    end = plan.scenario.uav(plan.uavs[0].id).end
    assert np.allclose(geodetic_to_horizontal(m.items[-2].x, m.items[-2].y, plan.origin), [end], atol=1e-6)
    assert all(it.command != NAV_LAND for it in m.items)


def test_speed_changes_only_where_the_speed_changes(plan):
    for m in build_missions(plan).values():
        speeds = [it.param2 for it in m.items if it.command == DO_CHANGE_SPEED]
        assert all(a != b for a, b in zip(speeds[:-1], speeds[1:]))
        # the DO_CHANGE_SPEEDs replay the path's piecewise-constant commanded speed exactly
        assert speeds == [float(m.timed_path.speed_mps[i]) for i in m.timed_path.speed_change_indices()]


def test_item_budget_warns_and_fit_budget_tightens():
    dense = synthetic_plan(5, points=10, uavs=1, pieces=120, noise_m=6.0)
    with pytest.warns(MissionBudgetWarning, match="above the budget of 700"):
        loose = build_missions(dense)
    (m,) = loose.values()
    assert len(m.items) > 700 and m.warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error", MissionBudgetWarning)
        (tight,) = build_missions(dense, ExportOptions(fit_budget=True)).values()
    assert len(tight.items) <= 700 and tight.tolerance_m > 2.0
    assert "tightened" in tight.warnings[0]


@pytest.mark.parametrize("field,value", [("tolerance_m", 0.0), ("tolerance_m", float("nan")),
                                         ("end_action", "hover"), ("item_budget", 2), ("firmware", "inav"),
                                         ("speed_threshold_mps", -1.0)])
def test_bad_options_name_the_field(field, value):
    with pytest.raises(ExportError, match=field):
        ExportOptions(**{field: value})


def test_items_and_timing_import_one_way_only():
    """No import circle: items (and the shared TimedPath module) never import timing; timing imports items.
    Checked on the source (TYPE_CHECKING imports count too) and in a fresh interpreter."""
    import ast
    import subprocess
    import sys
    from pathlib import Path

    import mission_export

    root = Path(mission_export.__file__).parent

    def imported(module: str) -> set[str]:
        tree = ast.parse((root / f"{module}.py").read_text())
        return {(n.module or "").lstrip(".") for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level}

    assert "timing" not in imported("items") and "timing" not in imported("timed_path")
    assert "items" not in imported("timed_path")
    assert "items" in imported("timing")
    code = ("import sys, mission_export.items; "
            "print('mission_export.timing' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
    from mission_export.items import TimedPath as from_items
    from mission_export.timing import TimedPath as from_timing

    assert from_items is from_timing
