"""EBTAS against its peers on seeded random scenarios: ratios peer / EBTAS of P0, energy, times, planning time.

    python benchmarks/peers.py --quick            # 2 seeds at K=20/N=2 and K=40/N=4, 1 seed at K=100/N=6
    python benchmarks/peers.py                    # 30 seeds per size (long: background it; it resumes)
    python benchmarks/peers.py --seeds 10 --sizes 20x2,40x4 --out peers.csv
    python benchmarks/peers.py --quick --layout dense   # the 500 m honeycomb (benchmarks/results/peers-full.*)

Scenarios are drawn on a 2 km map with the GBSs in the named layout (``--layout``, default ``paper``: the
honeycomb calibrated to the paper's Table I, see ``ebtas_mav.generate.LAYOUTS``); ``--gbs-spacing-m`` sets any
other spacing.  The committed full grid ``benchmarks/results/peers-full.*`` was run before the layouts were
named, on the 500 m (``dense``) honeycomb; ``benchmarks/results/peers-quick-paper.*`` is ``--quick`` on the
``paper`` layout.

Peers, each followed by our same ordering (P2) and trajectory (P3) stages (``plan_fleet`` with the strategy):

* ``region``, ``shortest`` — the paper's baselines (region criterion; shortest-distance mTSP by LKH-3);
* ``ortools-minmax`` — OR-Tools min-max multi-vehicle routing (span cost), see ``_peer_strategies.py``;
* ``kmeans-constrained`` — capacity-constrained k-means (``k-means-constrained``);
* ``ebtas-plain`` — EBTAS without the outer loop (the paper's Algorithm 1 alone), for reference.

EBTAS runs with its outer loop (the default of ``plan_fleet``).  The grid runs through :func:`ebtas_mav.sweep.
run_sweep` (one cell per scenario x strategy, cells in parallel on a 2-process pool, each planning with one
worker), so every strategy's planning time is measured under the same load, and an interrupted run resumes
from ``--out``.  Ratios are per scenario (peer / EBTAS: above 1 means EBTAS is better), then summarised by the
median, the worst (lowest) ratio and the count of scenarios where EBTAS's P0 is at most the peer's.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))  # so that cells (and pool workers) import _peer_strategies

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from ebtas_mav.sweep import SweepConfig, ScenarioSpec, StrategySpec, run_sweep  # noqa: E402

#: (K, N) measured: K = 20 / N = 2, K = 40 / N = 4, K = 100 / N = 6.
SIZES = ((20, 2), (40, 4), (100, 6))
REFERENCE = "ebtas"
STRATEGIES = (
    StrategySpec.of("ebtas"),
    StrategySpec.of("region"),
    StrategySpec.of("shortest"),
    StrategySpec.of("ortools-minmax", "_peer_strategies:OrToolsMinMaxStrategy"),
    StrategySpec.of("kmeans-constrained", "_peer_strategies:KMeansConstrainedStrategy"),
    StrategySpec.of("ebtas-plain", "ebtas", planner={"outer_loop": False}),
)
METRICS = (("objective_j", "P0"), ("total_energy_j", "energy"), ("avg_time_s", "avg_T"), ("max_time_s", "max_T"),
           ("plan_wall_s", "plan_time"))


def size_name(k: int, n: int) -> str:
    return f"k{k}-n{n}"


def build_cells(sizes, seeds_for, strategies=STRATEGIES, gbs_spacing_m: float | None = None):
    """The grid: one random paper-like scenario spec per size (2 km map, GBSs on a honeycomb of
    ``gbs_spacing_m``, default the ``paper`` layout's; Q in 50-500 Mbit), ``seeds_for(k)`` seeds each, every
    strategy."""
    from ebtas_mav.generate import layout_spacing

    spacing = layout_spacing(None, gbs_spacing_m)
    cells = []
    for k, n in sizes:
        config = SweepConfig(name="peers", scenarios=(ScenarioSpec(size_name(k, n), points=k, uavs=n,
                                                                   gbs_spacing_m=spacing),),
                             strategies=tuple(strategies), seeds=tuple(seeds_for(k)))
        cells += config.cells()
    return cells


def check_dependencies() -> None:
    missing = []
    for module, package in (("ortools", "ortools"), ("k_means_constrained", "k-means-constrained")):
        try:
            __import__(module)
        except ImportError:
            missing.append(package)
    if missing:
        sys.exit(f"peers.py needs {', '.join(missing)}: pip install {' '.join(missing)} "
                 f"(the benchmark extra of pyproject.toml)")


def ratio_table(rows, reference: str = REFERENCE):
    """Per size and peer: (n, median ratio per metric, worst P0 ratio, count with EBTAS P0 <= peer P0)."""
    by_scenario: dict[tuple[str, int], dict[str, dict]] = {}
    for r in rows:
        if r["status"] == "ok":
            by_scenario.setdefault((r["scenario"], r["seed"]), {})[r["strategy"]] = r
    sizes = sorted({s for s, _ in by_scenario}, key=lambda s: int(s.split("-")[0][1:]))
    peers = [s.label for s in STRATEGIES if s.label != reference]
    table = []
    for size in sizes:
        for peer in peers:
            pairs = [(v[peer], v[reference]) for (s, _), v in by_scenario.items()
                     if s == size and peer in v and reference in v]
            if not pairs:
                continue
            ratios = {col: [p[col] / e[col] for p, e in pairs if e[col]] for col, _ in METRICS}
            wins = sum(e["objective_j"] <= p["objective_j"] * (1 + 1e-9) for p, e in pairs)
            table.append([size, peer, len(pairs)] + [f"{statistics.median(ratios[c]):.3f}" for c, _ in METRICS]
                         + [f"{min(ratios['objective_j']):.3f}", f"{wins}/{len(pairs)}"])
    return table


def absolute_table(rows, reference: str = REFERENCE):
    """Per size: medians of the reference's own P0, energy, times and planning time."""
    out = []
    sizes = sorted({r["scenario"] for r in rows}, key=lambda s: int(s.split("-")[0][1:]))
    for size in sizes:
        rs = [r for r in rows if r["scenario"] == size and r["strategy"] == reference and r["status"] == "ok"]
        if rs:
            out.append([size, len(rs)] + [statistics.median(r[c] for r in rs) for c, _ in METRICS]
                       + [statistics.median(r["legs_solved"] for r in rs)])
    return out


def print_tables(rows, out=sys.stdout) -> None:
    from ebtas_mav.tables import print_table

    print("EBTAS (outer loop), medians per size:", file=out)
    print_table(["size", "n", "P0_J", "energy_J", "avg_T_s", "max_T_s", "plan_s", "legs"], absolute_table(rows),
                out=out)
    print("\nratios peer / EBTAS per scenario (median; > 1: EBTAS better); P0_worst = lowest P0 ratio; "
          "wins = scenarios with EBTAS P0 <= peer P0:", file=out)
    print_table(["size", "peer", "n"] + [f"{name}" for _, name in METRICS] + ["P0_worst", "wins"],
                ratio_table(rows), out=out)
    failed = [r for r in rows if r["status"] != "ok"]
    for r in failed:
        print(f"failed cell {r['cell']}: {r['message']}", file=out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="2 seeds at K=20 and K=40, 1 seed at K=100")
    ap.add_argument("--seeds", type=int, default=30, help="seeds per size (default 30; --quick overrides)")
    ap.add_argument("--sizes", default=None, help="comma-separated KxN, e.g. 20x2,40x4 (default: those three)")
    ap.add_argument("--workers", type=int, default=2, help="cells in parallel (default 2)")
    from ebtas_mav.generate import DEFAULT_LAYOUT, LAYOUTS

    ap.add_argument("--layout", choices=list(LAYOUTS), default=DEFAULT_LAYOUT,
                    help=f"GBS layout of the random scenarios (default {DEFAULT_LAYOUT})")
    ap.add_argument("--gbs-spacing-m", type=float, default=None, help="honeycomb spacing [m]; overrides --layout")
    ap.add_argument("--out", type=Path, default=None, help="results CSV (default peers-quick-<layout>.csv / "
                                                           "peers-full-<layout>.csv in the current directory); "
                                                           "resumed if it exists")
    args = ap.parse_args()
    check_dependencies()
    sizes = SIZES if args.sizes is None else tuple(tuple(int(v) for v in s.split("x")) for s in args.sizes.split(","))
    if args.quick:
        def seeds_for(k):
            return range(1) if k >= 100 else range(2)
    else:
        def seeds_for(k):
            return range(args.seeds)
    from ebtas_mav.generate import layout_spacing

    spacing = layout_spacing(args.layout, args.gbs_spacing_m)
    layout = args.layout if args.gbs_spacing_m is None else f"spacing{spacing:g}"
    # the layout is in the default file name: a resumed file never mixes cells of two layouts
    out = args.out or Path(f"peers-{'quick' if args.quick else 'full'}-{layout}.csv")
    cells = build_cells(sizes, seeds_for, gbs_spacing_m=spacing)
    started = time.perf_counter()
    result = run_sweep(cells, out, workers=args.workers)
    print(f"{len(cells)} cells ({len(result.ran)} planned now, {len(result.skipped)} from {out}) in "
          f"{time.perf_counter() - started:.0f} s, {args.workers} cells in parallel; GBS layout {layout} "
          f"(honeycomb {spacing:g} m)\n")
    print_tables(result.rows)


if __name__ == "__main__":
    main()
