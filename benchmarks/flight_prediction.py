"""The flyable figures' cost: ``attach_flyable`` on planned examples, this checkout against older ones, in one
session.

    python benchmarks/flight_prediction.py --old CHECKOUT [--old ...] [--runs 5] [--out FILE]

The plans are made once by this checkout (``ebtas plan EXAMPLE --seed 1``, ArduPilot and PX4 vehicles); every
version then loads the same ``plan.json`` and attaches its flyable figures in a fresh process (imports, and the
compiled models' start, outside the timing), in this process only (no pool), ``--runs`` times, versions
alternating.  Printed per plan: the median seconds per version, the median of the per-run ratios, whether the
flyable objective is the same to 1e-9, and the speed-iteration rounds each version flew (a version that iterates
further flies more).
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PLANS = {"fig10 ardupilot": ("examples/paper-4uav-fig10.toml", "ardupilot"),
         "fig10 px4": ("examples/paper-4uav-fig10.toml", "px4"),
         "fig7 ardupilot": ("examples/paper-2uav-fig7.toml", "ardupilot")}
CHILD = """
import json, sys, time
from ebtas_mav.plan import load_plan
from mission_export.flyable import attach_flyable
plan = load_plan(sys.argv[1])
attach_flyable(plan)                      # warm: imports, the compiled models' start
t = time.perf_counter()
flyable = attach_flyable(plan).flyable
print(json.dumps({"s": time.perf_counter() - t, "objective": flyable.objective,
                  "rounds": flyable.speed_iterations}))
"""


def _time(checkout: Path, plan: Path) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(plan)], env={"PYTHONPATH": str(checkout),
                         "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"}, cwd=str(checkout),   # -c: cwd first
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", type=Path, action="append", default=[], help="an older checkout (repeatable)")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="ebtas-flight-bench-"))
    versions = [ROOT, *args.old]
    lines = [f"# python benchmarks/flight_prediction.py {' '.join(sys.argv[1:])}",
             "# versions: " + ", ".join(f"{v} ({_head(v)})" for v in versions), ""]
    head = f"{'plan':<16} " + " ".join(f"{'s v' + str(i):>8}" for i in range(len(versions))) + " " + " ".join(
        f"{'v0/v' + str(i):>8}" for i in range(1, len(versions))) + "  same objective  rounds"
    lines.append(head)
    for name, (example, autopilot) in PLANS.items():
        out = work / name.replace(" ", "-")
        subprocess.run([sys.executable, "-m", "ebtas_mav.cli", "plan", str(ROOT / example), "--seed", "1",
                        "--autopilot", autopilot, "--workers", "2", "--no-plots", "--out", str(out)],
                       check=True, capture_output=True, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
        runs: list[list[dict]] = [[] for _ in versions]
        for _ in range(args.runs):
            for i, v in enumerate(versions):
                runs[i].append(_time(v, out / "plan.json"))
        med = [statistics.median(r["s"] for r in rs) for rs in runs]
        ratios = [statistics.median(a["s"] / b["s"] for a, b in zip(runs[0], runs[i])) for i in range(1, len(runs))]
        same = all(abs(rs[0]["objective"] / runs[0][0]["objective"] - 1) < 1e-9 for rs in runs)
        lines.append(f"{name:<16} " + " ".join(f"{m:>8.2f}" for m in med) + " "
                     + " ".join(f"{r:>8.3f}" for r in ratios) + f"  {same!s:<14}  "
                     + "/".join(str(rs[0]["rounds"]) for rs in runs))
        print(lines[-1], flush=True)
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with open(args.out, "a") as f:
            f.write(text + "\n")
    return 0


def _head(checkout: Path) -> str:
    r = subprocess.run(["git", "-C", str(checkout), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    return r.stdout.strip() or "?"


if __name__ == "__main__":
    raise SystemExit(main())
