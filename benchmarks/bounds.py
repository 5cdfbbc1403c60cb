"""Physical lower bounds per scenario and how far the plans are above them.

    python benchmarks/bounds.py --quick                      # plans EBTAS on the quick peers grid itself
    python benchmarks/bounds.py --results peers-quick.csv    # every strategy of a peers.py results table

Bounds (each a relaxation of problem P0, valid for any plan of the scenario; ``r_U = f_U/C_U`` the on-board
rate, ``R_max`` eq. 3 at horizontal distance 0 (the best rate anywhere), ``r_G = f_g/C_U`` one GBS's rate):

* **Data time.**  Under TDMA a UAV sends to one GBS at a time, so it gets bits processed at most at
  ``r_uav = r_U + R_max``; the M GBSs together process at most ``M r_G``.  Every bit is processed while the UAV
  is airborne (the latency rule), so ``sum_i T_i >= sum Q / r_uav`` and the makespan ``max T_i >= sum Q /
  r_fleet`` with ``r_fleet = min(N r_uav, N r_U + M r_G)`` — the issue's data bound.  Hence
  ``avg T >= T_avg_b = sum Q / (N r_uav)`` and ``max T >= T_max_b = sum Q / r_fleet``.
* **Flight energy** ``E_bound = max(e_min L_mtsp, P_min sum Q / r_uav)``: ``e_min = min_v P(v)/v`` (8.74 J/m,
  eq. 7, MODEL.md "Propulsion") times the shortest total straight-line length of N open paths
  start -> points -> end covering every point (the fleet mTSP, capacity dropped; every plan flies at least its
  routes' straight lines, which together are such paths); and ``P_min = min_v P(v)`` (125.4 W at V_me) times
  the least total airborne time above.  ``L_mtsp`` is LKH-3's (elkai, 10 runs) — near-optimal, not proven; the
  certified ``L_cert = max(MST(points, starts, ends), sum |start - end|)`` is printed beside it (the union of
  the paths is a connected graph through all nodes when the UAVs share a start or an end).  The capacitated
  mTSP (at most ``c_max`` points per UAV, LKH-3 plus the shortest-distance baseline's repair) is printed as a
  reference; it is not a proven bound.
* **Flight time** ``T_fly = L_mtsp / (N V_max)`` bounds the average T too.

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
from ebtas_mav.assignment.baselines import repair_path_capacity  # noqa: E402
from ebtas_mav.physics.channel import rate_from_geometry  # noqa: E402
from ebtas_mav.physics.propulsion import max_endurance_speed, min_energy_per_metre, propulsion_power  # noqa: E402
from ebtas_mav.sweep import ScenarioSpec, read_results, run_sweep  # noqa: E402


@dataclass(frozen=True)
class Bounds:
    mtsp_m: float          #: LKH-3 fleet mTSP length [m]
    mtsp_cmax_m: float     #: the same with at most c_max points per UAV (LKH-3 + capacity repair) [m]
    certified_m: float     #: max(MST, sum |start-end|) [m], a proven lower bound of the mTSP length
    distance_energy_j: float  #: e_min * mtsp_m [J]
    time_energy_j: float   #: P_min * total bits / r_uav [J]
    avg_time_s: float      #: total bits / (N r_uav) [s]
    data_time_s: float     #: total bits / r_fleet, the makespan bound [s]
    flight_time_s: float   #: mtsp_m / (N V_max) [s]

    @property
    def energy_j(self) -> float:
        """The flight-energy bound: the larger of the distance and the airborne-time bounds [J]."""
        return max(self.distance_energy_j, self.time_energy_j)


def fleet_mtsp_length(scenario, c_max: int | None = None) -> float:
    """Shortest total straight-line length of N open start -> end paths covering every point (LKH-3); with
    ``c_max``, paths above it are repaired by the shortest-distance baseline's capacity repair."""
    starts = np.array([u.start for u in scenario.uavs], float)
    ends = np.array([u.end for u in scenario.uavs], float)
    paths = solve_open_mtsp(scenario.point_xy, starts, ends, runs=10)
    if c_max is not None:
        paths = repair_path_capacity(paths, scenario.point_xy, starts, ends, c_max)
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


def uav_processing_rate(scenario) -> float:
    """``r_uav = f_U/C_U + R_max`` [bit/s]: on board at full CPU plus sending at the best rate anywhere (eq. 3
    at horizontal distance 0); under TDMA one GBS at a time, whatever the GBSs' own CPU caps."""
    p = scenario.params
    return p.uav_bits_per_s_max + float(rate_from_geometry(0.0, p))


def fleet_processing_rate(scenario) -> float:
    """``r_fleet = min(N r_uav, N f_U/C_U + M f_g/C_U)`` [bit/s] (eqs. 3-6)."""
    p = scenario.params
    n, m = scenario.n_uavs, len(scenario.gbs)
    return min(n * uav_processing_rate(scenario), n * p.uav_bits_per_s_max + m * p.gbs_bits_per_s_max)


def scenario_bounds(scenario) -> Bounds:
    p = scenario.params
    length = fleet_mtsp_length(scenario)
    bits = float(scenario.q_bits.sum())
    airborne_s = bits / uav_processing_rate(scenario)
    return Bounds(mtsp_m=length, mtsp_cmax_m=fleet_mtsp_length(scenario, scenario.c_max),
                  certified_m=certified_length(scenario),
                  distance_energy_j=min_energy_per_metre(p) * length,
                  time_energy_j=float(propulsion_power(max_endurance_speed(p), p)) * airborne_s,
                  avg_time_s=airborne_s / scenario.n_uavs,
                  data_time_s=bits / fleet_processing_rate(scenario),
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
        e_dist = [r["flight_energy_j"] / b.distance_energy_j for r, b in items]
        avg_t = [r["avg_time_s"] / max(b.avg_time_s, b.flight_time_s) for r, b in items]
        max_t = [r["max_time_s"] / b.data_time_s for r, b in items]
        tight = [b.mtsp_m / b.certified_m for _, b in items]
        flagged += [(r["cell"], x) for (r, _), x in zip(items, e_fly) if x < 1 - 1e-6]
        flagged += [(r["cell"], x) for (r, _), x in zip(items, avg_t) if x < 1 - 1e-6]
        med = statistics.median
        table.append([size, strategy, len(items), f"{med(e_tot):.3f}", f"{med(e_fly):.3f}", f"{min(e_fly):.3f}",
                      f"{med(e_dist):.3f}", f"{med(straight):.3f}", f"{med(avg_t):.3f}", f"{min(avg_t):.3f}",
                      f"{med(max_t):.3f}", f"{med(tight):.3f}"])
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
    from ebtas_mav.tables import print_table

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
    print("bounds per scenario, medians: E_dist = 8.74 J/m x fleet mTSP length, E_time = P_min x sum Q / r_uav, "
          "T_avg_b = sum Q / (N r_uav) (or T_fly if larger), T_max_b = sum Q / r_fleet")
    b_rows = []
    for size in sorted({s for s, _ in cache}, key=lambda s: int(s.split("-")[0][1:])):
        bs = [b for (s, _), b in cache.items() if s == size]
        med = statistics.median
        b_rows.append([size, len(bs), med(b.mtsp_m for b in bs), med(b.mtsp_cmax_m for b in bs),
                       med(b.certified_m for b in bs), med(b.distance_energy_j for b in bs),
                       med(b.time_energy_j for b in bs), med(b.avg_time_s for b in bs),
                       med(b.flight_time_s for b in bs), med(b.data_time_s for b in bs)])
    print_table(["size", "n", "mTSP_m", "mTSP_cmax_m", "certified_m", "E_dist_J", "E_time_J", "T_avg_b_s",
                 "T_fly_s", "T_max_b_s"], b_rows)
    print("\nplan / bound, medians over scenarios (E_fly: flight energy over max(E_dist, E_time); _min: the lowest "
          "ratio; E_fly/E_dist: over the distance bound alone; L/L_mtsp: routes' straight length over the mTSP's; "
          "mTSP/cert: LKH length over the certified bound):")
    print_table(["size", "strategy", "n", "E_tot/E_b", "E_fly/E_b", "E_fly_min", "E_fly/E_dist", "L/L_mtsp",
                 "avg_T/T_avg_b", "avg_T_min", "max_T/T_max_b", "mTSP/cert"], table)
    for cell, x in flagged:
        print(f"below a bound (LKH not optimal there?): {cell} ratio {x:.4f}")


if __name__ == "__main__":
    main()
