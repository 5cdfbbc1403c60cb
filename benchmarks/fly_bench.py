"""Figures of the fly/report path, measured against the project's mock vehicles on loopback.

1. Mission upload + download-verify wall time by client, mission size and injected loss (median of runs).
2. A two-UAV flight of a hand-made straight-leg plan at speed-up 100: wall time, flown/planned mission time and
   energy, and the report's build time (median of runs).

Run: ``OMP_NUM_THREADS=1 python benchmarks/fly_bench.py [--runs N]``.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time


from mission_export.export import build_missions  # noqa: E402
from mission_export.gcs.flight import FlightOptions, fly_fleet  # noqa: E402
from mission_export.gcs.vehicle import VehicleLink  # noqa: E402
from mission_export.gcs.mavsdk_client import MavsdkVehicle  # noqa: E402
from mission_export.report import build_report  # noqa: E402
from sitl_mock.fleet import MockFleet  # noqa: E402
from ebtas_mav.handmade import small_scenario, straight_plan  # noqa: E402


def upload_time(client: str, items, scenario, loss: float, seed: int) -> float:
    with MockFleet(1, base_port=0, scenario=scenario, speedup=1.0, loss=loss, seed=seed) as fleet:
        cls = MavsdkVehicle if client == "mavsdk" else VehicleLink
        with cls(fleet.addresses[0], name="bench") as session:
            session.wait_heartbeat(10)
            t0 = time.perf_counter()
            session.upload_mission(items)
            session.verify_mission(items)
            return time.perf_counter() - t0


def padded(items, n: int):
    """The mission with extra DO_CHANGE_SPEED items (same speed) up to ``n`` items: size without new geometry."""
    from dataclasses import replace

    speed = next(it for it in items if it.command == 178)
    out = list(items[:2]) + [replace(speed) for _ in range(max(0, n - len(items)))] + list(items[2:])
    return [replace(it, seq=i, current=1 if i == 0 else 0) for i, it in enumerate(out)]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    plan = straight_plan(small_scenario(scale=8.0))
    base = build_missions(plan)["a"].items
    print(f"# upload + verify (download and compare) wall time, median of {args.runs} runs, mock vehicle")
    print(f"{'client':<10} {'items':>5} {'loss':>5} {'median_s':>9} {'per_item_ms':>11}")
    for client in ("pymavlink", "mavsdk"):
        for n in (50, 200):
            for loss in (0.0, 0.1):
                items = padded(base, n)
                times = [upload_time(client, items, plan.scenario, loss, seed) for seed in range(args.runs)]
                med = statistics.median(times)
                print(f"{client:<10} {n:>5} {loss:>5.2f} {med:>9.3f} {1000 * med / n:>11.2f}")

    print(f"\n# two-UAV flight, straight legs, speed-up 100, median of {max(1, args.runs // 2)} runs")
    missions = {k: m.items for k, m in build_missions(plan).items()}
    rows = []
    for run in range(max(1, args.runs // 2)):
        with tempfile.TemporaryDirectory() as tmp, MockFleet(2, base_port=0, scenario=plan.scenario, speedup=100,
                                                             seed=run) as fleet:
            t0 = time.perf_counter()
            outcomes = fly_fleet(missions, dict(zip(["a", "b"], fleet.addresses)), tmp,
                                 FlightOptions(speedup=100), {u.id: u.time_s + 200 for u in plan.uavs})
            fly_s = time.perf_counter() - t0
            t1 = time.perf_counter()
            report, _ = build_report(plan, tmp, outcomes)
            rep_s = time.perf_counter() - t1
            rows.append((fly_s, rep_s, [u.flown_time_s / u.planned_time_s for u in report.uavs],
                         [u.flown_energy_j / u.planned_energy_j for u in report.uavs], report.ok,
                         sum(o.messages for o in outcomes)))
    med = lambda k: statistics.median(r[k] for r in rows)  # noqa: E731
    print(f"fly wall {med(0):.2f} s for {plan.uavs[0].time_s:.0f}/{plan.uavs[1].time_s:.0f} s planned missions; "
          f"report build {med(1):.2f} s; messages recorded {int(med(5))}")
    print("flown/planned time  " + "  ".join(f"{statistics.median(r[2][i] for r in rows):.4f}" for i in range(2)))
    print("flown/planned energy " + "  ".join(f"{statistics.median(r[3][i] for r in rows):.4f}" for i in range(2)))
    print(f"report ok in {sum(r[4] for r in rows)}/{len(rows)} runs")


if __name__ == "__main__":
    main()
