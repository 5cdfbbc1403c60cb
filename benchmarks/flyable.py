"""Plans the vehicle flies as planned: plan -> flyable figures -> fly on the mock -> compare, and what
flyability costs.

For ``paper-2uav-fig7``, ``paper-4uav-fig10`` and random scenarios (K = 20-40): plan with EBTAS, attach the
flyable figures (``mission_export.flyable``), export, fly every UAV on mock vehicles in the ArduPilot flavour
(``ebtas fly DIR --mock``: MAVLink over loopback, the navigation model's flight) and print per scenario

* the worst per-leg and per-mission relative error of the flown time against the plan, the mission energy
  error, and whether every leg's data was processed before the next point (the flight report);
* the energy and time the flyable plan adds over the idealised optimum, and the same with plain waypoints (the
  export option measured against splines);
* the planning time with the flyable figures over the planning time without them (same process, same run).

``--ranking`` also plans region and shortest on each scenario and prints the strategies' order by flown and by
idealised P0 / energy, and where it changes.

    python benchmarks/flyable.py [--random 10] [--ranking] [--out benchmarks/results/flyable.txt]
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ebtas_mav.generate import preset_scenario, random_scenario  # noqa: E402
from ebtas_mav.plan import save_plan  # noqa: E402
from ebtas_mav.planner import plan_fleet  # noqa: E402
from ebtas_mav.tables import print_table  # noqa: E402
from mission_export.export import ExportOptions, export_plan  # noqa: E402
from mission_export.flyable import attach_flyable  # noqa: E402


def scenarios(n_random: int):
    yield preset_scenario("paper-2uav-fig7")
    yield preset_scenario("paper-4uav-fig10")
    for seed in range(n_random):
        k = 20 + (seed * 7) % 21              # 20..40 points
        n = 2 + seed % 3                      # 2..4 UAVs
        yield random_scenario(k, n, seed=100 + seed)


def fly_on_mock(plan, workdir: Path) -> dict:
    save_plan(plan, workdir / "plan.json")
    export_plan(plan, workdir)
    proc = subprocess.run([sys.executable, "-m", "ebtas_mav.cli", "fly", str(workdir), "--mock", "--no-plot",
                           "--speedup", "50"], capture_output=True, text=True, timeout=900)
    report_path = workdir / "flight" / "report.json"
    if not report_path.exists():
        raise RuntimeError(f"fly failed: {proc.stderr.strip()[-400:]}")
    return json.loads(report_path.read_text())


def measure(scenario, workers: int) -> dict:
    t0 = time.perf_counter()
    ideal = plan_fleet(scenario, "ebtas", seed=0, workers=workers)
    t_plan = time.perf_counter() - t0
    t0 = time.perf_counter()
    plan = attach_flyable(ideal)
    t_flyable = time.perf_counter() - t0
    plain = attach_flyable(ideal, ExportOptions(waypoint_kind="waypoint"), iterations=0)
    with tempfile.TemporaryDirectory() as tmp:
        report = fly_on_mock(plan, Path(tmp))
    leg_err = [abs(l["flown_time_s"] - l["planned_time_s"]) / l["planned_time_s"]
               for u in report["uavs"] for l in u["legs"] if l["flown_time_s"] is not None]
    mission_err = [abs(u["flown_time_s"] - u["planned_time_s"]) / u["planned_time_s"] for u in report["uavs"]]
    energy_err = [abs(u["flown_energy_j"] - u["planned_energy_j"]) / u["planned_energy_j"] for u in report["uavs"]]
    late = sum(1 for u in report["uavs"] for l in u["legs"] if not l["ok"])
    f, e_ideal = plan.flyable, ideal.total_energy_j
    return {"scenario": scenario.name, "K": scenario.n_points, "N": scenario.n_uavs,
            "leg_err_max": max(leg_err), "mission_err_max": max(mission_err), "energy_err_max": max(energy_err),
            "late_legs": late, "legs_ok_planned": f.legs_ok,
            "energy_added": f.total_energy_j / e_ideal - 1, "time_added": f.avg_time_s / ideal.avg_time_s - 1,
            "energy_added_waypoints": plain.flyable.total_energy_j / e_ideal - 1,
            "time_added_waypoints": plain.flyable.avg_time_s / ideal.avg_time_s - 1,
            "plan_s": t_plan, "flyable_s": t_flyable, "plan_ratio": (t_plan + t_flyable) / t_plan}


def ranking(scenario, workers: int) -> dict:
    out = {}
    for name in ("region", "shortest", "ebtas"):
        p = attach_flyable(plan_fleet(scenario, name, seed=0, workers=workers))
        out[name] = {"ideal_p0": p.objective, "flyable_p0": p.objective_of("flyable"),
                     "ideal_e": p.total_energy_j, "flyable_e": p.flyable.total_energy_j}
    order = lambda key: " < ".join(sorted(out, key=lambda n: out[n][key]))  # noqa: E731
    return {"scenario": scenario.name, "by_ideal_p0": order("ideal_p0"), "by_flyable_p0": order("flyable_p0"),
            "by_ideal_e": order("ideal_e"), "by_flyable_e": order("flyable_e"), **{
                f"{n}_flyable_p0_kJ": v["flyable_p0"] / 1e3 for n, v in out.items()}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--random", type=int, default=10, help="random scenarios (K = 20-40), default 10")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--ranking", action="store_true", help="also rank region / shortest / ebtas")
    ap.add_argument("--out", type=Path, help="also write the tables to this file")
    args = ap.parse_args(argv)
    rows, ranks = [], []
    for sc in scenarios(args.random):
        r = measure(sc, args.workers)
        rows.append(r)
        print(f"{r['scenario']}: legs {100 * r['leg_err_max']:.2f} %, missions {100 * r['mission_err_max']:.2f} %, "
              f"late {r['late_legs']}, energy +{100 * r['energy_added']:.1f} %", flush=True)
        if args.ranking:
            ranks.append(ranking(sc, args.workers))
    import io

    buf = io.StringIO()
    print_table(["scenario", "K", "N", "leg_err_max_%", "mission_err_max_%", "energy_err_max_%", "late_legs",
                 "E_added_%", "T_added_%", "E_added_wp_%", "T_added_wp_%", "plan_s", "flyable_s", "plan_ratio"],
                [[r["scenario"], r["K"], r["N"], 100 * r["leg_err_max"], 100 * r["mission_err_max"],
                  100 * r["energy_err_max"], r["late_legs"], 100 * r["energy_added"], 100 * r["time_added"],
                  100 * r["energy_added_waypoints"], 100 * r["time_added_waypoints"], r["plan_s"], r["flyable_s"],
                  r["plan_ratio"]] for r in rows], out=buf)
    print(f"worst leg {100 * max(r['leg_err_max'] for r in rows):.2f} % (target 5 %), worst mission "
          f"{100 * max(r['mission_err_max'] for r in rows):.2f} % (target 3 %), late legs "
          f"{sum(r['late_legs'] for r in rows)}; energy added over the idealised optimum: median "
          f"{100 * statistics.median(r['energy_added'] for r in rows):.1f} % with splines, "
          f"{100 * statistics.median(r['energy_added_waypoints'] for r in rows):.1f} % with plain waypoints; "
          f"planning time with flyable figures: median {statistics.median(r['plan_ratio'] for r in rows):.2f}x",
          file=buf)
    if ranks:
        print(file=buf)
        print_table(["scenario", "by_ideal_p0", "by_flyable_p0", "by_ideal_e", "by_flyable_e", "region_kJ",
                     "shortest_kJ", "ebtas_kJ"],
                    [[k["scenario"], k["by_ideal_p0"], k["by_flyable_p0"], k["by_ideal_e"], k["by_flyable_e"],
                      k["region_flyable_p0_kJ"], k["shortest_flyable_p0_kJ"], k["ebtas_flyable_p0_kJ"]]
                     for k in ranks], out=buf)
        changed = [k["scenario"] for k in ranks if k["by_ideal_p0"] != k["by_flyable_p0"]]
        print(f"ranking by P0 changes with the flyable figures in {len(changed)} of {len(ranks)} scenarios"
              + (f": {', '.join(changed)}" if changed else ""), file=buf)
    text = buf.getvalue()
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
