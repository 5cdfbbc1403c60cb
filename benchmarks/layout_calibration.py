"""How the paper presets' GBS layout was chosen: a scan of the honeycomb spacing against one calibration target.

    python benchmarks/layout_calibration.py                       # spacings 500..1500 m in 50 m steps
    python benchmarks/layout_calibration.py --spacings 1000,1200 --workers 2

The paper does not publish its GBS positions ("a honeycomb-like pattern", Section IV).  The target is ONE figure:
the shortest-distance baseline's total energy on the 2-UAV / 20-point scenario with the Fig. 7 data volumes,
184 290.2 J in the paper's Table I.  For each spacing the script builds ``paper-2uav-fig7`` with that honeycomb
(same cruise points, same Q), plans it with the ``shortest`` strategy (``plan_fleet`` defaults: outer loop n/a,
5 % data margin, the default vehicle) and prints the total energy, its gap to the target, the average time and
the GBS count.  The chosen spacing is the one whose energy is nearest the target; every other figure of the
paper's Tables I-II is then a check, not a target (``ebtas compare`` on the presets).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from ebtas_mav.generate import PAPER_TABLE_I, preset_scenario  # noqa: E402
from ebtas_mav.physics.channel import best_gbs_rate  # noqa: E402
from ebtas_mav.planner import plan_fleet  # noqa: E402
from ebtas_mav.tables import print_table  # noqa: E402

TARGET_J = PAPER_TABLE_I["shortest"]["total_energy_j"]


def scan(spacings, workers: int):
    rows = []
    for s in spacings:
        sc = preset_scenario("paper-2uav-fig7", gbs_spacing_m=s)
        rate, _ = best_gbs_rate(sc.point_xy, sc.gbs_xy, sc.params)
        started = time.perf_counter()
        plan = plan_fleet(sc, "shortest", workers=workers)
        times = [u.time_s for u in plan.uavs]
        rows.append([s, len(sc.gbs), float(rate.min()) / 1e6, plan.total_energy_j / 1e3,
                     100 * (plan.total_energy_j / TARGET_J - 1), plan.avg_time_s, max(times) - min(times),
                     time.perf_counter() - started])
        print(f"  spacing {s:g} m: {rows[-1][3]:.2f} kJ ({rows[-1][4]:+.1f} %)", file=sys.stderr, flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spacings", default=",".join(str(500 + 50 * i) for i in range(21)),
                    help="comma-separated honeycomb spacings [m] (default 500..1500 in 50 m steps)")
    ap.add_argument("--workers", type=int, default=2, help="leg-solving processes (default 2)")
    args = ap.parse_args()
    spacings = [float(v) for v in args.spacings.split(",")]
    rows = scan(spacings, args.workers)
    print(f"target: shortest-distance baseline, paper-2uav-fig7, total energy {TARGET_J / 1e3:.1f} kJ "
          f"(paper Table I)")
    print_table(["spacing_m", "gbs", "min_rate_Mbps", "E_shortest_kJ", "gap_%", "avg_T_s", "T_spread_s", "wall_s"],
                rows)
    best = min(rows, key=lambda r: abs(r[4]))
    print(f"nearest the target: spacing {best[0]:g} m ({best[1]} GBSs), {best[3]:.2f} kJ ({best[4]:+.2f} %)")


if __name__ == "__main__":
    main()
