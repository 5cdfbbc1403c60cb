"""Planning time per stage, this checkout against an older one, measured in the same session.

    python benchmarks/planning.py --old /path/to/old/checkout [--runs 3] [--workers 2] [--only fig10,40x4]

Every run is a fresh process that imports ``ebtas_mav`` from one checkout (``PYTHONPATH``), plans one scenario
with ``plan_fleet(strategy="ebtas")`` (outer loop on) on a ``--workers`` process pool, and times the stages by
wrapping the functions both versions share (exclusive times, nested calls subtracted):

* assignment — the EBTAS restarts (``EbtasStrategy.assign_all``);
* ordering — every visit-order solve (``routing.order_points``);
* estimate — the straight-flight leg matrices and their calibration (``LegEstimator._base_matrices``,
  ``LegEstimator.calibrate``);
* legs — solving legs (``LegSolver.solve``, wall time of the batches on the pool);
* outer loop — the rest of ``plan_fleet`` (local search, move evaluation, totals).

Printed per scenario: the median over ``--runs`` of each, old and new, their ratio, P0 of both (the planned,
idealised objective) and the legs solved against the legs in the plan.  Runs of old and new alternate.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("assignment", "ordering", "estimate", "legs", "outer loop")
SCENARIOS = {
    "fig7": ROOT / "examples" / "paper-2uav-fig7.toml",
    "q100": ROOT / "examples" / "paper-2uav-q100.toml",
    "fig10": ROOT / "examples" / "paper-4uav-fig10.toml",
    "fig11": ROOT / "examples" / "paper-4uav-fig11.toml",
    "20x2": (20, 2), "40x4": (40, 4), "100x6": (100, 6), "200x10": (200, 10), "500x20": (500, 20),
}


def _child(name: str, workers: int) -> dict:
    """One timed plan in this process (imports whatever ``ebtas_mav`` is first on the path)."""
    from ebtas_mav import planner, routing
    from ebtas_mav.assignment import ebtas as ebtas_assignment
    from ebtas_mav.scenario import load_scenario

    spent = {s: 0.0 for s in STAGES}
    stack: list[list] = []

    def timed(stage: str, owner, attr: str) -> None:
        real = getattr(owner, attr)

        def wrapper(*args, **kwargs):
            stack.append([stage, time.perf_counter(), 0.0])
            try:
                return real(*args, **kwargs)
            finally:
                st, t0, nested = stack.pop()
                total = time.perf_counter() - t0
                spent[st] += total - nested
                if stack:
                    stack[-1][2] += total

        setattr(owner, attr, wrapper)

    timed("assignment", ebtas_assignment.EbtasStrategy, "assign_all")
    timed("ordering", routing, "order_points")
    timed("estimate", planner.LegEstimator, "_base_matrices")
    timed("estimate", planner.LegEstimator, "calibrate")
    timed("legs", planner.LegSolver, "solve")
    spec = SCENARIOS[name]
    if isinstance(spec, tuple):
        sys.path.insert(0, str(ROOT / "benchmarks"))
        from scale import scenario as scale_scenario

        scenario = scale_scenario(*spec)
    else:
        scenario = load_scenario(spec)
    t0 = time.perf_counter()
    plan = planner.plan_fleet(scenario, "ebtas", workers=workers)
    wall = time.perf_counter() - t0
    spent["outer loop"] = wall - sum(v for k, v in spent.items() if k != "outer loop")
    legs_in_plan = sum(len(u.segments) for u in plan.uavs)
    return {"wall_s": wall, "stages_s": spent, "p0": plan.objective, "legs_solved": plan.info["legs_solved"],
            "legs_in_plan": legs_in_plan}


def _run(checkout: Path, name: str, workers: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(checkout), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, __file__, "--child", name, "--workers", str(workers)], env=env,
                         capture_output=True, text=True, check=True, cwd=str(checkout))
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", type=Path, help="an older checkout to compare with (e.g. a git worktree)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", default="", help="comma-separated scenario names (default: all): "
                    + ", ".join(SCENARIOS))
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(_child(args.child, args.workers)))
        return
    names = [n for n in args.only.split(",") if n] or list(SCENARIOS)
    versions = {"new": ROOT} | ({"old": args.old.resolve()} if args.old else {})
    print(f"# python benchmarks/planning.py {' '.join(sys.argv[1:])}   load {os.getloadavg()[0]:.2f} on "
          f"{os.cpu_count()} cores", flush=True)
    for name in names:
        results: dict[str, list[dict]] = {v: [] for v in versions}
        for _ in range(args.runs):
            for v, path in versions.items():
                results[v].append(_run(path, name, args.workers))

        def med(v: str, key: str, stage: str | None = None) -> float:
            vals = [r["stages_s"][stage] if stage else r[key] for r in results[v]]
            return statistics.median(vals)

        print(f"\n{name}: median of {args.runs} fresh runs, {args.workers} workers")
        print(f"  {'':<12} " + " ".join(f"{v:>9}" for v in versions) + ("   new/old" if "old" in versions else ""))
        for stage in (None, *STAGES):
            label = stage or "wall"
            vals = [med(v, "wall_s", stage) for v in versions]
            ratio = f"   {vals[0] / vals[1]:7.3f}" if len(vals) == 2 and vals[1] > 0 else ""
            print(f"  {label + ' s':<12} " + " ".join(f"{x:9.2f}" for x in vals) + ratio)
        for v in versions:
            r = results[v][0]
            print(f"  {v}: P0 {r['p0']:.1f} J, legs solved {r['legs_solved']} for {r['legs_in_plan']} in the plan")
        if "old" in versions:
            print(f"  P0 new/old {results['new'][0]['p0'] / results['old'][0]['p0']:.5f}")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
