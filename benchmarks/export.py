"""Mission export figures: how far the missions shrink the optimised paths, and how closely they keep the plan.

    python benchmarks/export.py [--plan plan.json] [--runs 5]

Without ``--plan`` it plans ``examples/paper-2uav-fig7.toml`` once (``ebtas plan``, in a temporary folder).
Printed per UAV and cross-track tolerance: optimiser pieces, mission items, DO_CHANGE_SPEEDs, the largest distance
of an optimiser waypoint from the mission path (independent point-to-segment geometry), planned time, the
mission's kinematic time at its commanded speeds and the worst leg-time error.  Then the median wall time of
``build_missions`` and of writing all four formats (``--runs`` repetitions, same process).
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ebtas_mav.plan import load_plan  # noqa: E402
from mission_export.export import ExportOptions, build_missions, export_plan  # noqa: E402
from ebtas_mav.geodesy import geodetic_to_horizontal  # noqa: E402
from ebtas_mav.vehicle.commands import DO_CHANGE_SPEED, NAV_LAND, NAV_WAYPOINT  # noqa: E402
from mission_export.timing import mission_timing  # noqa: E402


def max_cross_track_m(items, origin, start_xy, segments) -> float:
    nav = [it for it in items[2:] if it.command in (NAV_WAYPOINT, NAV_LAND)]
    poly = np.vstack([np.asarray(start_xy, float).reshape(1, 2),
                      geodetic_to_horizontal([i.x for i in nav], [i.y for i in nav], origin)])
    a, b = poly[:-1], poly[1:]
    worst = 0.0
    for seg in segments:
        p = seg.waypoints[:, None, :]
        ab = b - a
        t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-300), 0, 1)
        d = np.linalg.norm(p - (a + t[..., None] * ab), axis=-1).min(axis=1)
        worst = max(worst, float(d.max()))
    return worst


def leg_errors(items, uav_plan, scenario, origin) -> float:
    """Worst relative leg-time error: arrival over each route node (found by position) vs the plan."""
    timing = mission_timing(items)
    steps = [s for s in timing.steps if s.command in (NAV_WAYPOINT, NAV_LAND)]
    by_seq = {it.seq: it for it in items}
    xy = geodetic_to_horizontal([by_seq[s.seq].x for s in steps], [by_seq[s.seq].y for s in steps], origin)
    uav = scenario.uav(uav_plan.id)
    arrivals, k = [0.0], 0
    for node in uav_plan.route[1:]:
        target = scenario.node_xy(uav, node)
        while np.linalg.norm(xy[k] - target) > 1e-6:
            k += 1
        arrivals.append(steps[k].arrival_s)
        k += 1
    planned = np.cumsum([0.0] + [s.hover_s + s.duration_s for s in uav_plan.segments])
    return float(np.max(np.abs(np.diff(arrivals) / np.diff(planned) - 1)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--plan", type=Path, help="a plan.json (default: plan paper-2uav-fig7 now)")
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if args.plan is None:
            out = Path(tmp) / "plan"
            subprocess.run([sys.executable, "-m", "ebtas_mav.cli", "plan", str(ROOT / "examples" /
                                                                          "paper-2uav-fig7.toml"),
                            "--out", str(out), "--no-plots", "--no-missions"], check=True, stdout=subprocess.DEVNULL)
            args.plan = out / "plan.json"
        plan = load_plan(args.plan)
        print(f"plan {args.plan.name}: {plan.scenario.name}, {len(plan.uavs)} UAVs")
        print(f"{'uav':<4} {'tol_m':>5} {'pieces':>6} {'items':>5} {'ratio':>6} {'speeds':>6} {'xtrack_m':>8} "
              f"{'planned_s':>9} {'mission_s':>9} {'diff_%':>7} {'worst_leg_%':>11}")
        for tol in (0.5, 2.0, 5.0, 10.0):
            missions = build_missions(plan, ExportOptions(tolerance_m=tol))
            for u in plan.uavs:
                m = missions[u.id]
                pieces = sum(len(s.durations) for s in u.segments)
                t = mission_timing(m.items).flight_time_s
                n_speed = sum(1 for it in m.items if it.command == DO_CHANGE_SPEED)
                xt = max_cross_track_m(m.items, plan.origin, plan.scenario.uav(u.id).start, u.segments)
                print(f"{u.id:<4} {tol:>5.1f} {pieces:>6} {len(m.items):>5} {len(m.items) / pieces:>6.3f} "
                      f"{n_speed:>6} {xt:>8.3f} {u.time_s:>9.2f} {t:>9.2f} {100 * (t / u.time_s - 1):>+7.3f} "
                      f"{100 * leg_errors(m.items, u, plan.scenario, plan.origin):>11.3f}")
        build, write = [], []
        for _ in range(args.runs):
            start = time.perf_counter()
            build_missions(plan)
            build.append(time.perf_counter() - start)
            start = time.perf_counter()
            export_plan(plan, Path(tmp) / "m", formats=("waypoints", "plan", "geojson", "csv"))
            write.append(time.perf_counter() - start)
        print(f"build_missions: median {1e3 * statistics.median(build):.1f} ms over {args.runs} runs; "
              f"export_plan (build + 4 formats): median {1e3 * statistics.median(write):.1f} ms")


if __name__ == "__main__":
    main()
