"""``ebtas report`` on the tlogs of a real autopilot (ArduCopter V4.5.6 SITL, default parameters, the
``paper-2uav-fig7`` plan; ``shared/ardupilot-sitl/fig7-default-params``), as a user runs it (a subprocess).

A real autopilot streams none of the mock's values, so the report must say: times as flown (checked against our
own reading of ``GLOBAL_POSITION_INT`` with pymavlink, and against the autopilot's "Reached command #N"), energy
from the propulsion model on the flown velocities (integrated here independently), the vehicle's own battery shown
apart and labelled, and data legs late only where the flown track could not carry their data (bounded here
independently: a simple feasible schedule below, the channel's capacity above).
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pymap3d
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from ebtas_mav.physics.channel import best_gbs_rate  # noqa: E402
from ebtas_mav.physics.propulsion import propulsion_power  # noqa: E402
from ebtas_mav.plan import load_plan  # noqa: E402

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(300)]
ROOT = Path(__file__).resolve().parents[2]
SITL = ROOT.parent / "shared" / "ardupilot-sitl" / "fig7-default-params"
EBTAS = [sys.executable, "-m", "ebtas_mav.cli"]
EXIT_CHECKS_FAILED = 6
REACH_M = 5.0          # the report's default reach radius (Tolerances.reach_m)
ALTITUDE_TOL_M = 0.5   # and its "at flight altitude" tolerance

if not all((SITL / f).exists() for f in ("plan.json", "uav-a.tlog", "uav-b.tlog")):
    pytest.skip(f"the shared ArduCopter SITL recordings are not at {SITL} (shared/ beside the repository)",
                allow_module_level=True)


def lay_out(tmp: Path, plan_json: dict | None = None) -> Path:
    """DIR/plan.json and DIR/flight/uav-<id>.tlog + outcomes.json, as `ebtas fly DIR` writes them."""
    plandir = tmp / "plan"
    (plandir / "flight").mkdir(parents=True)
    if plan_json is None:
        shutil.copyfile(SITL / "plan.json", plandir / "plan.json")
    else:
        (plandir / "plan.json").write_text(json.dumps(plan_json))
    for name in ("uav-a.tlog", "uav-b.tlog", "outcomes.json"):
        if (SITL / name).exists():
            shutil.copyfile(SITL / name, plandir / "flight" / name)
    return plandir


def ebtas_report(plandir: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(EBTAS + ["report", str(plandir), "--no-plot", *extra], capture_output=True, text=True,
                          timeout=240)


class Tlog:
    """Our own reading of one vehicle's tlog, straight from pymavlink (not mission_export.telemetry)."""

    def __init__(self, path: Path, origin):
        mlog = mavutil.mavlink_connection(str(path), robust_parsing=True)
        system = None
        clock = 0.0
        pos, battery, reached, items = [], [], {}, {}
        while (m := mlog.recv_match()) is not None:
            kind = m.get_type()
            if kind == "BAD_DATA":
                continue
            if system is None and kind == "HEARTBEAT" and m.autopilot != mavutil.mavlink.MAV_AUTOPILOT_INVALID:
                system = m.get_srcSystem()
            if system is None or m.get_srcSystem() != system:
                continue
            if kind != "BATTERY_STATUS" and getattr(m, "time_boot_ms", None) is not None:
                clock = m.time_boot_ms / 1e3
            if kind == "GLOBAL_POSITION_INT":
                pos.append((clock, m.lat / 1e7, m.lon / 1e7, m.relative_alt / 1e3, m.vx / 100, m.vy / 100,
                            -m.vz / 100))
            elif kind == "BATTERY_STATUS":
                battery.append((clock, m.energy_consumed * 100.0))
            elif kind == "STATUSTEXT" and m.text.startswith("Reached command #"):
                reached.setdefault(int(m.text.split("#")[1]), clock)
            elif kind == "MISSION_ITEM_INT":
                items[m.seq] = (m.command, m.x / 1e7, m.y / 1e7)
        mlog.close()
        a = np.array(pos)
        self.t, self.up, self.v, self.climb = a[:, 0], a[:, 3], np.hypot(a[:, 4], a[:, 5]), a[:, 6]
        e, n, _ = pymap3d.geodetic2enu(a[:, 1], a[:, 2], origin.alt_m, origin.lat, origin.lon, origin.alt_m)
        self.xy = np.column_stack([e, n])
        b = np.array(battery)
        self.battery_t, self.battery_j = b[:, 0], b[:, 1]
        self.reached, self.items = reached, items
        self.origin = origin

    def at_altitude(self, h: float) -> float:
        i = int(np.nonzero(self.up >= h)[0][0])
        return float(np.interp(h, self.up[i - 1:i + 1], self.t[i - 1:i + 1]))

    def closest_pass(self, target: np.ndarray, after: float) -> float:
        """The first sample within REACH_M of target after ``after`` where the distance stops falling (the pass's
        closest sample; over the end point the vehicle then settles and lands, creeping about for seconds)."""
        d = np.linalg.norm(self.xy - target, axis=1)
        j = int(np.nonzero((d <= REACH_M) & (self.t > after))[0][0])
        while j + 1 < len(d) and d[j + 1] < d[j]:
            j += 1
        return float(self.t[j])

    def waypoint_seq(self, target: np.ndarray, after_seq: int) -> int:
        """The seq of the first NAV_WAYPOINT after ``after_seq`` within 1 m of ``target`` (the vehicle's mission)."""
        for seq in sorted(self.items):
            cmd, lat, lon = self.items[seq]
            if seq > after_seq and cmd == 16:
                e, n, _ = pymap3d.geodetic2enu(lat, lon, self.origin.alt_m, self.origin.lat, self.origin.lon,
                                               self.origin.alt_m)
                if np.hypot(e - target[0], n - target[1]) < 1.0:
                    return seq
        raise AssertionError(f"no waypoint at {target}")

    def position_at(self, ts: np.ndarray) -> np.ndarray:
        return np.column_stack([np.interp(ts, self.t, self.xy[:, 0]), np.interp(ts, self.t, self.xy[:, 1])])


def flown(plan, uav_id: str, tlog: Tlog) -> dict:
    """Our own flown times: the window from "at altitude" to the end point, each route node at closest pass."""
    sc = plan.scenario
    uav, up = sc.uav(uav_id), plan.uav(uav_id)
    times = [tlog.at_altitude(plan.params.h_uav_m - ALTITUDE_TOL_M)]
    seqs = [-1]
    for node in up.route[1:]:
        target = sc.node_xy(uav, node)
        times.append(tlog.closest_pass(target, times[-1]))
        seqs.append(tlog.waypoint_seq(target, seqs[-1]))
    return {"times": np.array(times), "seqs": seqs[1:]}


def data_bounds(plan, tlog: Tlog, t0: float, t1: float, dt: float = 0.05) -> tuple[float, float]:
    """(lower, upper) bits any schedule processes on the flown track between t0 and t1: on board f_U/C_U always,
    plus min(R_best, f_g/C_U) (a feasible schedule: always sending to the best GBS, which processes as it receives)
    or plus R_best (everything the channel carries, one GBS at a time)."""
    p = plan.params
    ts = np.arange(t0, t1, dt) + dt / 2
    r, _ = best_gbs_rate(tlog.position_at(ts), plan.scenario.gbs_xy, p)
    return (float(np.sum(p.uav_bits_per_s_max + np.minimum(r, p.gbs_bits_per_s_max)) * dt),
            float(np.sum(p.uav_bits_per_s_max + r) * dt))


@pytest.fixture(scope="module")
def sitl(tmp_path_factory):
    plandir = lay_out(tmp_path_factory.mktemp("sitl"))
    text = ebtas_report(plandir)
    data = json.loads(ebtas_report(plandir, "--json").stdout)
    plan = load_plan(plandir / "plan.json")
    tlogs = {u.id: Tlog(plandir / "flight" / f"uav-{u.id}.tlog", plan.origin) for u in plan.uavs}
    ours = {u.id: flown(plan, u.id, tlogs[u.id]) for u in plan.uavs}
    return plan, text, {u["id"]: u for u in data["uavs"]}, tlogs, ours


def test_the_report_runs_and_fails_only_what_a_slow_vehicle_fails(sitl):
    plan, text, reports, _, _ = sitl
    assert text.returncode == EXIT_CHECKS_FAILED, text.stderr
    assert "Traceback" not in text.stderr
    for u in plan.uavs:
        rep = reports[u.id]
        assert rep["status"] == "completed" and rep["points_reached"] == rep["points_planned"] == len(u.points)
        failed = {c["name"] for c in rep["checks"] if not c["ok"]}
        # it flew ~60 % longer than planned, so time and (propulsion-model) energy are off; nothing else is
        assert failed == {"mission time within tolerance", "mission energy within tolerance"}


def test_times_are_as_flown(sitl):
    plan, _, reports, tlogs, ours = sitl
    for u in plan.uavs:
        rep, mine = reports[u.id], ours[u.id]
        times = mine["times"]
        assert rep["window_s"][0] == pytest.approx(times[0], abs=0.05)
        assert rep["flown_time_s"] == pytest.approx(times[-1] - times[0], abs=0.15)
        flown_legs = [leg["flown_time_s"] for leg in rep["legs"]]
        np.testing.assert_allclose(flown_legs, np.diff(times), atol=0.15)
        # the autopilot's own "Reached command #N" (reliable, unlike its MISSION_ITEM_REACHED seqs): it fires within
        # the 2 m waypoint radius, its clock is the last time_boot_ms seen; over the end point it waits to settle
        reached = np.array([tlogs[u.id].reached[s] for s in mine["seqs"]])
        ends = np.array([leg["end_s"] for leg in rep["legs"]])
        np.testing.assert_allclose(ends[:-1], reached[:-1], atol=0.6)
        assert 0.0 <= reached[-1] - ends[-1] <= 2.5


def test_mission_time_ratio_is_what_was_measured_on_the_sitl(sitl):
    plan, text, reports, _, ours = sitl
    ratios = {}
    for u in plan.uavs:
        times = ours[u.id]["times"]
        ratios[u.id] = (times[-1] - times[0]) / u.time_s
        assert reports[u.id]["flown_time_s"] / reports[u.id]["planned_time_s"] == pytest.approx(ratios[u.id],
                                                                                               abs=0.002)
    assert ratios["a"] == pytest.approx(1.59, abs=0.006)   # measured on the SITL: +59 %
    assert ratios["b"] == pytest.approx(1.64, abs=0.006)   # and +64 %
    # the printed table says the same: its dt and flown/plan columns of each UAV's row
    lines = text.stdout.splitlines()
    header = lines[0].split()
    for uid, ratio in ratios.items():
        row = next(line.split() for line in lines[2:] if line.split() and line.split()[0] == uid)
        assert float(row[header.index("flown/plan")].rstrip("x")) == pytest.approx(ratio, abs=0.002)
        assert float(row[header.index("dt")].rstrip("%")) == pytest.approx(100 * (ratio - 1), abs=0.2)


def test_energy_is_the_propulsion_model_on_the_flown_velocities(sitl):
    plan, _, reports, tlogs, ours = sitl
    p = plan.params
    for u in plan.uavs:
        rep, tlog = reports[u.id], tlogs[u.id]
        t0, t1 = ours[u.id]["times"][0], ours[u.id]["times"][-1]
        sel = (tlog.t >= t0) & (tlog.t <= t1)
        power = propulsion_power(tlog.v[sel], p) + p.uav_weight_newtons * np.maximum(tlog.climb[sel], 0.0)
        expected = float(np.trapezoid(power, tlog.t[sel]))
        assert rep["flown_energy_j"] == pytest.approx(expected, rel=2e-3)
        assert rep["sources"]["energy"].startswith("propulsion model on flown track")
        # compared with the plan's flight energy (the propulsion part of its total)
        breakdown = u.energy_breakdown_j
        assert rep["energy_compared_j"] == pytest.approx(breakdown["flight"] + breakdown.get("hover", 0.0))
        # per leg, the model over each leg adds up to the window
        assert sum(leg["flown_energy_j"] for leg in rep["legs"]) == pytest.approx(rep["flown_energy_j"], rel=1e-9)


def test_the_vehicle_battery_is_shown_apart_as_its_own_model(sitl):
    plan, text, reports, tlogs, ours = sitl
    assert "vehicle battery (its own model)" in text.stdout
    for u in plan.uavs:
        rep, tlog = reports[u.id], tlogs[u.id]
        t0, t1 = ours[u.id]["times"][0], ours[u.id]["times"][-1]
        battery = float(np.interp(t1, tlog.battery_t, tlog.battery_j) - np.interp(t0, tlog.battery_t, tlog.battery_j))
        assert rep["vehicle_battery_j"] == pytest.approx(battery, rel=0.01)
        assert rep["sources"]["battery"].startswith("vehicle battery (its own model)")
        # the SITL's motor model is several times ours: had it been compared, dE would be about +330 %
        assert rep["vehicle_battery_j"] > 2.5 * rep["flown_energy_j"]
        energy_check = next(c for c in rep["checks"] if c["name"] == "mission energy within tolerance")
        assert energy_check["value"] == pytest.approx(rep["flown_energy_j"] / rep["energy_compared_j"] - 1, rel=1e-9)
        assert "not compared" in energy_check["detail"]


def test_no_leg_is_late_where_the_flown_time_sufficed(sitl):
    """Flown ~60 % slower than planned, every leg had time for its data: the simple schedule alone does it."""
    plan, text, reports, tlogs, ours = sitl
    assert "data late" not in text.stdout
    for u in plan.uavs:
        times = ours[u.id]["times"]
        for k, (leg, seg) in enumerate(zip(reports[u.id]["legs"], u.segments)):
            if seg.q_bits <= 0:
                continue
            lower, _ = data_bounds(plan, tlogs[u.id], times[k], times[k + 1])
            assert lower >= 1.01 * seg.q_bits, (u.id, k)
            assert leg["status"] == "ok" and leg["data_source"] == "best schedule"
            assert leg["processed_bits"] == pytest.approx(seg.q_bits)
        assert reports[u.id]["sources"]["data"].startswith("best schedule along flown track")


def test_a_leg_is_late_exactly_where_the_flown_track_cannot_carry_its_data(sitl, tmp_path):
    """The same flights against a plan whose every other data leg of UAV a asks for more than the channel and
    CPU can carry along the track flown (1.25x the upper bound); the rest keep their data."""
    plan, _, _, tlogs, ours = sitl
    raw = json.loads((SITL / "plan.json").read_text())
    times = ours["a"]["times"]
    ua = next(u for u in raw["uavs"] if u["id"] == "a")
    expect_late = []
    for k, seg in enumerate(ua["segments"]):
        if seg["q_bits"] > 0 and k % 2 == 1:
            seg["q_bits"] = 1.25 * data_bounds(plan, tlogs["a"], times[k], times[k + 1])[1]
            expect_late.append(f"{seg['from']}->{seg['to']}")
    assert len(expect_late) >= 5
    proc = ebtas_report(lay_out(tmp_path, raw), "--json")
    rep = next(u for u in json.loads(proc.stdout)["uavs"] if u["id"] == "a")
    late = [f"{leg['from']}->{leg['to']}" for leg in rep["legs"] if leg["status"].startswith("data late")]
    assert late == expect_late
    assert {leg["status"] for leg in rep["legs"] if f"{leg['from']}->{leg['to']}" in late} == {"data late: track"}
    for leg in rep["legs"]:
        if f"{leg['from']}->{leg['to']}" in late:
            k = [f"{s['from']}->{s['to']}" for s in ua["segments"]].index(f"{leg['from']}->{leg['to']}")
            lower, upper = data_bounds(plan, tlogs["a"], times[k], times[k + 1])
            assert lower * 0.99 <= leg["processed_bits"] <= upper * 1.01
