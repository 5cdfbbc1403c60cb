"""``ebtas demo`` and ``ebtas fly/report`` end to end, as a user runs them (subprocesses, real files).

What the demo must do: the demo finishes in under 2 minutes; every cruise point is reached; flown time and
energy are within 5 % of planned per UAV; every leg's data is processed before the next point; the same with
``--client mavsdk`` and with 10 % loss; ``mavloss.py`` on each tlog reports the injected loss.
"""
from __future__ import annotations

import json

from mission_export.flown import predict_flight
from mission_export.qgc_wpl import read_waypoints
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(300)]
EBTAS = [sys.executable, "-m", "ebtas_mav.cli"]
MAVLOSS = Path(sys.executable).with_name("mavloss.py")
EXIT_CHECKS_FAILED = 6  # ebtas fly/demo: the flight ran but a check failed


def run(args, timeout=280):
    started = time.monotonic()
    proc = subprocess.run(EBTAS + args, capture_output=True, text=True, timeout=timeout)
    return proc, time.monotonic() - started


def mavloss_pct(tlog: Path) -> float:
    out = subprocess.run([sys.executable, str(MAVLOSS), str(tlog)], capture_output=True, text=True,
                         check=True).stdout
    return float(out.splitlines()[-1].split("lost")[1].strip().rstrip("%"))


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    proc, wall = run(["demo", "--out", str(out)])
    return out, proc, wall


def test_demo_runs_in_under_two_minutes_and_writes_everything(demo):
    out, proc, wall = demo
    assert proc.returncode in (0, EXIT_CHECKS_FAILED), proc.stderr  # the checks themselves: the tests below
    assert wall < 120, wall
    for name in ("plan.json", "uav-a.waypoints", "uav-b.waypoints", "flight/uav-a.tlog", "flight/uav-b.tlog",
                 "flight/report.json", "flight/report.png"):
        assert (out / name).exists(), name
    assert "result:" in proc.stdout


def _model_time_s(plandir, uav_id):
    """Take-off reached -> last waypoint reached, as the navigation model predicts for the exported mission."""
    items = read_waypoints(plandir / f"uav-{uav_id}.waypoints")
    track = predict_flight(items)
    takeoff = next(it.seq for it in items if it.command == 22)
    last = max(it.seq for it in items if it.command in (16, 82))
    return track.reached[last] - track.reached[takeoff]


def _flown_as_planned(report, plandir):
    """The plan's figures are the flyable ones: every mission within 3 % of its planned time and energy, every
    leg within 5 % of its planned time, and the flight what the navigation model predicts (an independent run
    of the model on the exported .waypoints)."""
    plan = json.loads((plandir / "plan.json").read_text())
    assert plan["flyable"]["legs_ok"]
    for u in report["uavs"]:
        assert u["status"] == "completed" and u["points_reached"] == u["points_planned"]
        assert abs(u["flown_time_s"] - u["planned_time_s"]) / u["planned_time_s"] <= 0.03
        assert abs(u["flown_energy_j"] - u["planned_energy_j"]) / u["planned_energy_j"] <= 0.03
        for leg in u["legs"]:
            assert abs(leg["flown_time_s"] - leg["planned_time_s"]) / leg["planned_time_s"] <= 0.05, leg
        assert u["flown_time_s"] == pytest.approx(_model_time_s(plandir, u["id"]), rel=0.02)
        ideal = next(p for p in plan["uavs"] if p["id"] == u["id"])
        assert u["planned_time_s"] > ideal["time_s"]  # flyability costs time: the vehicle is no point mass


def test_demo_flies_every_point_as_planned(demo):
    out, proc, _ = demo
    report = json.loads((out / "flight" / "report.json").read_text())
    _flown_as_planned(report, out)
    # every one of the scenario's 20 cruise points planned exactly once, each UAV's as many as its plan holds
    # (EBTAS splits paper-2uav-fig7 11/9 in the calibrated layout, 10/10 in the dense one)
    plan = json.loads((out / "plan.json").read_text())
    points = {p["id"]: p["route"][1:-1] for p in plan["uavs"]}   # the route without start and end
    assert sorted(pt for pts in points.values() for pt in pts) == sorted(f"s{i}" for i in range(1, 21))
    for u in report["uavs"]:
        assert u["points_planned"] == len(points[u["id"]]) >= 1
        assert mavloss_pct(out / "flight" / f"uav-{u['id']}.tlog") == 0.0


def test_demo_processes_every_leg_before_the_next_point(demo):
    """Needs the planner's data margin (the mock's greedy offload and the exported timing are not the plan's)."""
    out, proc, _ = demo
    report = json.loads((out / "flight" / "report.json").read_text())
    late = [(u["id"], l["from"], l["to"], l["status"]) for u in report["uavs"] for l in u["legs"] if not l["ok"]]
    assert not late
    assert report["ok"] and proc.returncode == 0


@pytest.mark.parametrize("extra", [["--client", "mavsdk"], ["--loss", "0.1"]], ids=["mavsdk", "loss10"])
def test_fly_again_with_mavsdk_or_loss_and_report_from_tlogs(demo, tmp_path, extra):
    out, _, _ = demo
    plandir = tmp_path / "plan"
    plandir.mkdir()
    for f in out.glob("*"):
        if f.is_file():
            (plandir / f.name).write_bytes(f.read_bytes())
    proc, wall = run(["fly", str(plandir), "--mock", "--no-plot", *extra])
    report = json.loads((plandir / "flight" / "report.json").read_text())
    failed = [(u["id"], c["name"], c["detail"]) for u in report["uavs"] for c in u["checks"] if not c["ok"]]
    assert proc.returncode == 0 and report["ok"], failed
    _flown_as_planned(report, plandir)
    for u in report["uavs"]:
        expected = 10.0 if "--loss" in extra else 0.0
        assert abs(mavloss_pct(plandir / "flight" / f"uav-{u['id']}.tlog") - expected) <= 2.0
    # `ebtas report` rebuilds the same figures from the tlogs alone
    rebuilt, _ = run(["report", str(plandir), "--json", "--no-plot"])
    again = json.loads(rebuilt.stdout)
    for a, b in zip(report["uavs"], again["uavs"]):
        assert a["flown_time_s"] == pytest.approx(b["flown_time_s"], abs=1e-9)
        assert a["points_reached"] == b["points_reached"]
        assert [l["processed_bits"] for l in a["legs"]] == [l["processed_bits"] for l in b["legs"]]


def test_fly_without_a_plan_is_a_one_line_error(tmp_path):
    proc, _ = run(["fly", str(tmp_path), "--mock"])
    assert proc.returncode == 2
    assert proc.stderr.startswith("ebtas: error:") and "plan.json" in proc.stderr
    assert "Traceback" not in proc.stderr
