"""Physical lower bounds per scenario and how far the plans are above them.

    python benchmarks/bounds.py --quick                      # plans EBTAS on the quick peers grid itself
    python benchmarks/bounds.py --results peers-quick.csv    # every strategy of a peers.py results table

Bounds (each a relaxation of problem P0, valid for any plan of the scenario):

* **Flight energy** ``E_bound = e_min * L_mtsp``: ``e_min = min_v P(v)/v`` (8.74 J/m, eq. 7, MODEL.md
  "Propulsion") times the shortest total straight-line length of N open paths start -> points -> end that
  cover every point (the fleet mTSP, capacity dropped).  Every plan flies at least its routes' straight
  lines, which together are such N paths.  ``L_mtsp`` is LKH-3's (elkai, 10 runs) — near-optimal, not proven;
  the certified ``L_cert = max(MST(points, starts, ends), sum |start - end|)`` is printed beside it (the union
  of the paths is a connected graph through all nodes when the UAVs share a start or an end).
* **Time, data bound** ``T_data = sum Q / r_fleet`` with ``r_fleet = min(N (f_U/C_U + min(R_max, f_g/C_U)),
  N f_U/C_U + M f_g/C_U)``: no UAV processes faster than on board at full CPU plus offload at the best rate
  anywhere (eq. 3 at horizontal distance 0, ``R_max``) capped by one GBS's CPU, and the M GBSs together
  process at most ``M f_g/C_U``.  By the makespan ``max T_i`` the fleet processed everything, so ``max T_i >=
  T_data``; and ``sum T_i >= sum Q / r_uav`` gives ``avg T_i >= T_data`` as well.
* **Time, flight bound** ``T_fly = L_mtsp / (N V_max)`` (bounds the average T).

Ratios plan / bound are per scenario, summarised by the median (and the lowest ratio, which must be >= 1 up to
LKH's optimality gap; a lower one is flagged).
"""
from __future__ import annotations

import argparse
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import peers  # noqa: E402  (the same grid and scenario generator)

from ebtas_mav.assignment import solve_open_mtsp  # noqa: E402
from ebtas_mav.physics.channel import rate_from_geometry  # noqa: E402
from ebtas_mav.physics.propulsion import min_energy_per_metre  # noqa: E402
from ebtas_mav.sweep import ScenarioSpec, read_results, run_sweep  # noqa: E402


@dataclass(frozen=True)
class Bounds:
    mtsp_m: float          #: LKH-3 fleet mTSP length [m]
    certified_m: float     #: max(MST, sum |start-end|) [m], a proven lower bound of the mTSP length
    energy_j: float        #: e_min * mtsp_m [J]
    data_time_s: float     #: total bits / fleet's best processing rate [s]
    flight_time_s: float   #: mtsp_m / (N V_max) [s]


def fleet_mtsp_length(scenario) -> float:
    """Shortest total straight-line length of N open start -> end paths covering every point (LKH-3)."""
    starts = np.array([u.start for u in scenario.uavs], float)
    ends = np.array([u.end for u in scenario.uavs], float)
    paths = solve_open_mtsp(scenario.point_xy, starts, ends, runs=10)
    total = 0.0
    for u, path in enumerate(paths):
        xy = np.vstack([starts[u], scenario.point_xy[path].reshape(-1, 2), ends[u]])
        total += float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())
    return total


def certified_length(scenario) -> float:
    """``max(MST over points, starts and ends, sum |start - end|)``: below any set of covering open paths (the
    MST part needs a shared start or end, which connects the paths)."""
    from scipy.sparse.csgraph import minimum_spanning_tree

    starts = np.array([u.start for u in scenario.uavs], float)
    ends = np.array([u.end for u in scenario.uavs], float)
    direct = float(np.linalg.norm(ends - starts, axis=1).sum())
    if not (np.allclose(starts, starts[0]) or np.allclose(ends, ends[0])):
        return direct
    xy = np.unique(np.vstack([scenario.point_xy, starts, ends]), axis=0)
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    return max(float(minimum_spanning_tree(d).sum()), direct)


def fleet_processing_rate(scenario) -> float:
    """``min(N (f_U/C_U + min(R_max, f_g/C_U)), N f_U/C_U + M f_g/C_U)`` [bit/s] (eqs. 3-6)."""
    p = scenario.params
    r_max = float(rate_from_geometry(0.0, p))
    per_uav = p.uav_bits_per_s_max + min(r_max, p.gbs_bits_per_s_max)
    n, m = scenario.n_uavs, len(scenario.gbs)
    return min(n * per_uav, n * p.uav_bits_per_s_max + m * p.gbs_bits_per_s_max)


def scenario_bounds(scenario) -> Bounds:
    p = scenario.params
    length = fleet_mtsp_length(scenario)
    return Bounds(mtsp_m=length, certified_m=certified_length(scenario),
                  energy_j=min_energy_per_metre(p) * length,
                  data_time_s=float(scenario.q_bits.sum()) / fleet_processing_rate(scenario),
                  flight_time_s=length / (scenario.n_uavs * p.v_max_mps))


def bound_table(rows):
    """Per (size, strategy): medians of plan / bound, the lowest energy ratio, and the mTSP tightness."""
    cache: dict[tuple[str, int], Bounds] = {}
    groups: dict[tuple[str, str], list] = {}
    for r in rows:
        if r["status"] != "ok":
            continue
        key = (r["scenario"], r["seed"])
        if key not in cache:
            spec = ScenarioSpec(r["scenario"], points=r["points"], uavs=r["uavs"])
            cache[key] = scenario_bounds(spec.build(r["seed"]))
        groups.setdefault((r["scenario"], r["strategy"]), []).append((r, cache[key]))
    table, flagged = [], []
    for (size, strategy), items in sorted(groups.items(), key=lambda kv: (int(kv[0][0].split("-")[0][1:]),
                                                                          kv[0][1])):
        e_tot = [r["total_energy_j"] / b.energy_j for r, b in items]
        e_fly = [r["flight_energy_j"] / b.energy_j for r, b in items]
        straight = [r["straight_m"] / b.mtsp_m for r, b in items]
        avg_t = [r["avg_time_s"] / b.data_time_s for r, b in items]
        max_t = [r["max_time_s"] / b.data_time_s for r, b in items]
        avg_t_both = [r["avg_time_s"] / max(b.data_time_s, b.flight_time_s) for r, b in items]
        tight = [b.mtsp_m / b.certified_m for _, b in items]
        flagged += [(r["cell"], x) for (r, _), x in zip(items, e_fly) if x < 1 - 1e-6]
        med = statistics.median
        table.append([size, strategy, len(items), f"{med(e_tot):.3f}", f"{med(e_fly):.3f}", f"{min(e_fly):.3f}",
                      f"{med(straight):.3f}", f"{med(avg_t):.2f}", f"{med(max_t):.2f}", f"{med(avg_t_both):.2f}",
                      f"{med(tight):.3f}"])
    return table, flagged, cache


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--results", type=Path, default=None, help="a peers.py results CSV (every strategy in it)")
    ap.add_argument("--quick", action="store_true", help="without --results: the quick peers grid, EBTAS only")
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--out", type=Path, default=None, help="without --results: where EBTAS's rows go "
                                                           "(default bounds-quick.csv / bounds-full.csv)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    from ebtas_mav.cli.common import print_table

    if args.results is not None:
        rows = read_results(args.results)
        if not rows:
            sys.exit(f"{args.results}: no results")
    else:
        seeds_for = (lambda k: range(1) if k >= 100 else range(2)) if args.quick else (lambda k: range(args.seeds))
        cells = peers.build_cells(peers.SIZES, seeds_for, strategies=[s for s in peers.STRATEGIES
                                                                      if s.label == peers.REFERENCE])
        out = args.out or Path(f"bounds-{'quick' if args.quick else 'full'}.csv")
        rows = run_sweep(cells, out, workers=args.workers).rows
    table, flagged, cache = bound_table(rows)
    print("per scenario: E_bound = 8.74 J/m x fleet mTSP length; T_data = total bits / fleet's best rate")
    b_rows = []
    for size in sorted({s for s, _ in cache}, key=lambda s: int(s.split("-")[0][1:])):
        bs = [b for (s, _), b in cache.items() if s == size]
        med = statistics.median
        b_rows.append([size, len(bs), med(b.mtsp_m for b in bs), med(b.certified_m for b in bs),
                       med(b.energy_j for b in bs), med(b.data_time_s for b in bs), med(b.flight_time_s for b in bs)])
    print_table(["size", "n", "mTSP_m", "certified_m", "E_bound_J", "T_data_s", "T_fly_s"], b_rows)
    print("\nplan / bound, medians per scenario (E_fly_min: the lowest flight-energy ratio; L/L_mtsp: the routes' "
          "straight length over the mTSP's; avg_T/T_both: over max(T_data, T_fly); mTSP/cert: LKH length over the "
          "certified bound):")
    print_table(["size", "strategy", "n", "E_tot/E_b", "E_fly/E_b", "E_fly_min", "L/L_mtsp", "avg_T/T_data",
                 "max_T/T_data", "avg_T/T_both", "mTSP/cert"], table)
    for cell, x in flagged:
        print(f"below the bound (LKH not optimal there?): {cell} flight energy / E_bound = {x:.4f}")


if __name__ == "__main__":
    main()
