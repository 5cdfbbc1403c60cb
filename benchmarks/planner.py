"""Wall time of `ebtas plan` on the paper's 2-UAV and 4-UAV scenarios with 1 and 2 workers (median of runs).

    python benchmarks/planner.py [--runs 3]

Each run is a fresh `ebtas plan` process (imports, pool start-up and all), so the figure is what a user waits.
The ratio 1-worker / 2-worker is measured in the same run of this script.
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ["paper-2uav-fig7", "paper-4uav-fig10"]


def run_plan(scenario: str, workers: int, out: Path) -> float:
    cmd = [sys.executable, "-m", "ebtas_mav.cli", "plan", str(ROOT / "examples" / f"{scenario}.toml"),
           "--workers", str(workers), "--out", str(out), "--no-plots"]
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    print(f"{'scenario':<20} {'workers':>7} {'median_s':>9} {'min_s':>7} {'max_s':>7}")
    with tempfile.TemporaryDirectory() as tmp:
        for scenario in SCENARIOS:
            medians = {}
            for workers in (1, 2):
                times = [run_plan(scenario, workers, Path(tmp) / f"{scenario}-{workers}") for _ in range(args.runs)]
                medians[workers] = statistics.median(times)
                print(f"{scenario:<20} {workers:>7} {medians[workers]:>9.2f} {min(times):>7.2f} {max(times):>7.2f}",
                      flush=True)
            print(f"{scenario:<20} speed-up 1 -> 2 workers: {medians[1] / medians[2]:.2f}x")


if __name__ == "__main__":
    main()
