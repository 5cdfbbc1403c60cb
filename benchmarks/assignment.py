"""Task assignment figures.  Run: ``OMP_NUM_THREADS=1 python benchmarks/assignment.py``.

1. The paper scenarios: P1 and volume imbalance ((max - min) group Q / total Q) of every strategy.
2. EBTAS's P1 gap to the exhaustive optimum on random 2-UAV scenarios with K = 12..16 (``--seeds`` of them),
   for EBTAS as shipped and for Algorithm 1 alone (``polish=False``), measured on the same instances.
3. Wall time of EBTAS (all restarts, fresh scenario each run so the feature tables are included) for
   K = 20, 200, 2000 and N = 2, 4, 10: median of ``--runs`` runs.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from ebtas_mav.assignment import exhaustive_two_groups, get_strategy  # noqa: E402
from ebtas_mav.generate import random_scenario  # noqa: E402
from ebtas_mav.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAPER = ["paper-2uav-fig7", "paper-4uav-fig10", "paper-4uav-fig11", "paper-2uav-q100"]


def volume_imbalance(scenario, assignment) -> float:
    qs = [sum(scenario.point(p).q_bits for p in g) for g in assignment.groups.values()]
    return (max(qs) - min(qs)) / scenario.q_bits.sum()


def paper_table() -> None:
    print("== paper scenarios: P1 and volume imbalance (max-min group Q / total Q), seed 0")
    print(f"{'scenario':18s} {'strategy':9s} {'P1':>9s} {'imbalance':>10s} {'points per UAV':>18s} {'time_s':>7s}")
    for name in PAPER:
        s = load_scenario(ROOT / "examples" / f"{name}.toml")
        for strategy in ("ebtas", "region", "shortest", "kmeans"):
            t = time.perf_counter()
            a = get_strategy(strategy, seed=0).assign(s)
            dt = time.perf_counter() - t
            sizes = "/".join(str(len(g)) for g in a.groups.values())
            print(f"{name:18s} {strategy:9s} {a.p1:9.4f} {volume_imbalance(s, a):10.2%} {sizes:>18s} {dt:7.3f}")


def gap_table(seeds: int) -> None:
    print(f"\n== P1 gap to the exhaustive optimum: {seeds} random 2-UAV scenarios, K = 12 + seed % 5")
    gaps = {"ebtas": [], "algorithm 1 only": []}
    exhaustive_s = []
    for seed in range(seeds):
        s = random_scenario(12 + seed % 5, 2, 1000 + seed)
        t = time.perf_counter()
        _, best, _ = exhaustive_two_groups(s)
        exhaustive_s.append(time.perf_counter() - t)
        for label, polish in (("ebtas", True), ("algorithm 1 only", False)):
            p = get_strategy("ebtas", seed=0, polish=polish).assign(s).p1
            assert p >= best - 1e-9, "a strategy beat the exhaustive optimum: one of them is wrong"
            gaps[label].append(100.0 * (p - best) / best)
    for label, g in gaps.items():
        g = np.array(g)
        print(f"{label:17s}: median gap {np.median(g):.3f} %, mean {g.mean():.3f} %, worst {g.max():.3f} %, "
              f"optimal in {int((g < 1e-9).sum())}/{len(g)}")
    print(f"exhaustive search: median {statistics.median(exhaustive_s):.3f} s per instance")
    s = load_scenario(ROOT / "examples" / "paper-2uav-fig7.toml")
    t = time.perf_counter()
    _, best, count = exhaustive_two_groups(s)
    dt = time.perf_counter() - t
    p = get_strategy("ebtas", seed=0).assign(s).p1
    print(f"paper-2uav-fig7 (K = 20): exhaustive {count} partitions in {dt:.2f} s, optimum {best:.4f}; "
          f"EBTAS {p:.4f} (gap {100 * (p - best) / best:.3f} %)")


def timing_table(runs: int) -> None:
    print(f"\n== EBTAS time, all 10 restarts (+ polish), median of {runs} runs: wall [s] and this process's CPU [s]")
    print("   (CPU time is what the machine's load cannot inflate; both include building the feature tables)")
    print(f"{'K':>6s} {'N':>3s} {'ebtas wall':>11s} {'ebtas cpu':>10s} {'alg.1 wall':>11s} {'alg.1 cpu':>10s}")
    for k in (20, 200, 2000):
        for n in (2, 4, 10):
            times = {True: ([], []), False: ([], [])}
            for run in range(runs):
                for polish in (True, False):
                    s = random_scenario(k, n, run)  # a fresh object: feature tables are rebuilt and timed
                    wall, cpu = time.perf_counter(), time.process_time()
                    get_strategy("ebtas", seed=run, polish=polish).assign_all(s)
                    times[polish][0].append(time.perf_counter() - wall)
                    times[polish][1].append(time.process_time() - cpu)
            med = {key: [statistics.median(v) for v in pair] for key, pair in times.items()}
            print(f"{k:6d} {n:3d} {med[True][0]:11.3f} {med[True][1]:10.3f} {med[False][0]:11.3f} "
                  f"{med[False][1]:10.3f}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50, help="random instances for the gap (default 50)")
    parser.add_argument("--runs", type=int, default=5, help="timing runs per size (default 5)")
    parser.add_argument("--skip", choices=["paper", "gap", "timing"], action="append", default=[])
    args = parser.parse_args(argv)
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}, cpus {os.cpu_count()}")
    if "paper" not in args.skip:
        paper_table()
    if "gap" not in args.skip:
        gap_table(args.seeds)
    if "timing" not in args.skip:
        timing_table(args.runs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
