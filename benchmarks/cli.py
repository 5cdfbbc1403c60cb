"""What a user waits for: the command line end to end, this checkout against older ones, in the same session.

    python benchmarks/cli.py [--old CHECKOUT ...] [--runs 3] [--workers 2] [--only plan-fig10,compare-fig7]
                             [--check] [--out benchmarks/results/cli.txt]

Every run is a fresh process that imports ``ebtas_mav`` from one checkout (``PYTHONPATH``) and runs one command
through ``ebtas_mav.cli.main`` (what the ``ebtas`` entry point calls), writing everything the command writes
into a fresh folder.  The wall time of the whole process is the end-to-end figure.  Inside it, the functions
every version shares are timed as stages (inclusive wall time, summed over calls):

* ``plan_fleet`` — assignment, visit orders and every leg on the pool (``ebtas_mav.planner.plan_fleet``);
* ``flyable`` — the exported missions flown by the navigation model (``mission_export.flyable.attach_flyable``);
* ``export`` — ``plan.json``, ``summary.txt`` and the mission files (``save_plan``, ``write_summary``,
  ``export_plan``);
* ``plots`` — the PNG figures (``ebtas_mav.plots``) drawn in this process; where the command draws them in a
  thread beside the flights this overlaps ``flyable``, and where it draws them on a pool worker (``ebtas plan``
  since the flights left the pool) they are not timed here (0) and only what waits for them shows in ``rest``;
* ``rest`` — the rest: interpreter start, imports, reading the scenario, the battery check (and for ``demo``
  the mock flights).

Runs of the versions alternate (new, old, new, old, ...); printed per case: the median of each figure per
version, the median of the per-run ratios against each old version, the CPU seconds of the whole process tree
(user + system, pool workers included: less sensitive than wall time to other work on the machine), and the
share of ``flyable`` in the command's wall time.  ``--check`` diffs each old version's ``plan.json`` against the
new one's (``benchmarks/_plan_diff.py``: timings aside; ``identical`` means every number equal to the bit).

The scenarios are written once by this checkout's ``ebtas scenario new`` (the same files for every version):
``fig10-dense`` is ``--preset paper-4uav-fig10 --layout dense`` (the 23-GBS fig10 of the second turn, the same
file as ``examples/paper-4uav-fig10.toml`` then), ``k200`` the random K = 200 / N = 8 scenario of a 6 km map.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("plan_fleet", "flyable", "export", "plots", "rest")
#: What each timed function counts as (module, attribute, stage).
TIMED = (("ebtas_mav.planner", "plan_fleet", "plan_fleet"),
         ("mission_export.flyable", "attach_flyable", "flyable"),
         ("ebtas_mav.plan", "save_plan", "export"),
         ("ebtas_mav.cli.plan", "write_summary", "export"),
         ("mission_export.export", "export_plan", "export"),
         ("ebtas_mav.plots", "plot_plan_trajectories", "plots"),
         ("ebtas_mav.plots", "plot_speed_rate", "plots"),
         ("ebtas_mav.plots", "plot_distances", "plots"))
#: Scenario files written by ``ebtas scenario new`` (arguments after ``scenario new``).
SCENARIOS = {
    "fig10-dense": ["--preset", "paper-4uav-fig10", "--layout", "dense"],
    "k200": ["--preset", "random", "--points", "200", "--uavs", "8", "--q-range", "50,500", "--map-m", "6000",
             "--seed", "7"],
}
#: Case -> command (``{fig10}``, ``{fig7}``: the examples; ``{fig10-dense}``, ``{k200}``: the written
#: scenarios; ``{out}``: the run's folder; ``{workers}``).
CASES = {
    "plan-fig10": ["plan", "{fig10}", "--workers", "{workers}", "--out", "{out}"],
    "plan-fig10-dense": ["plan", "{fig10-dense}", "--workers", "{workers}", "--out", "{out}"],
    "plan-k200": ["plan", "{k200}", "--workers", "{workers}", "--out", "{out}"],
    "compare-fig7": ["compare", "{fig7}", "--workers", "{workers}", "--out", "{out}"],
    "demo": ["demo", "--out", "{out}"],
}


def _child(argv: list[str]) -> None:
    """Run ``ebtas <argv>`` in this process with the stages timed; print them as the last line."""
    import importlib
    import threading

    spent = {s: 0.0 for s in STAGES}
    lock = threading.Lock()

    checkout = Path(os.environ["PYTHONPATH"].split(os.pathsep)[0])

    def timed(module: str, attr: str, stage: str) -> None:
        if not (checkout / (module.replace(".", "/") + ".py")).is_file():  # not in this version (no figures...)
            return
        owner = importlib.import_module(module)
        real = getattr(owner, attr, None)
        if real is None:
            return

        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return real(*args, **kwargs)
            finally:
                with lock:
                    spent[stage] += time.perf_counter() - t0

        setattr(owner, attr, wrapper)

    for module, attr, stage in TIMED:
        timed(module, attr, stage)
    from ebtas_mav.cli import main

    code = main(argv)
    print("STAGES " + json.dumps({"code": code, "stages_s": spent}))


def _run(checkout: Path, argv: list[str]) -> dict:
    env = dict(os.environ, PYTHONPATH=str(checkout), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, __file__, "--child", "--", *argv], env=env, capture_output=True,
                         text=True, cwd=str(checkout))
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    last = [line for line in out.stdout.splitlines() if line.startswith("STAGES ")]
    if out.returncode != 0 or not last:
        raise SystemExit(f"{checkout}: ebtas {' '.join(argv)} failed ({out.returncode}):\n{out.stderr[-2000:]}")
    result = json.loads(last[-1][len("STAGES "):])
    stages = result["stages_s"]
    stages["rest"] = max(0.0, wall - sum(v for k, v in stages.items() if k not in ("plots", "rest"))
                          - (stages["plots"] if not _overlapped(checkout) else 0.0))
    return {"wall_s": wall, "cpu_s": cpu, "stages_s": stages}


def _overlapped(checkout: Path) -> bool:
    """Whether the checkout's ``ebtas plan`` draws its figures in a thread beside the flights."""
    return "BackgroundFigures" in (checkout / "ebtas_mav" / "cli" / "plan.py").read_text(encoding="utf-8")


def _scenarios(folder: Path, names: set[str]) -> dict[str, str]:
    files = {"fig10": str(ROOT / "examples" / "paper-4uav-fig10.toml"),
             "fig7": str(ROOT / "examples" / "paper-2uav-fig7.toml")}
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    for name, args in SCENARIOS.items():
        if name not in names:
            continue
        path = folder / f"{name}.toml"
        subprocess.run([sys.executable, "-m", "ebtas_mav.cli", "scenario", "new", *args, "-o", str(path)],
                       env=env, check=True, capture_output=True, cwd=str(ROOT))
        files[name] = str(path)
    return files


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", type=Path, action="append", default=[],
                    help="an older checkout to compare with (e.g. a git worktree); repeat for several")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", default="", help="comma-separated cases (default: all): " + ", ".join(CASES))
    ap.add_argument("--check", action="store_true", help="diff every old plan.json against the new one")
    ap.add_argument("--out", type=Path, help="also write the table to this file")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("argv", nargs="*", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        _child(args.argv)
        return
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from _plan_diff import differences

    cases = [n for n in args.only.split(",") if n] or list(CASES)
    versions = {"new": ROOT} | {f"old{k + 1}" if len(args.old) > 1 else "old": p.resolve()
                                for k, p in enumerate(args.old)}
    lines: list[str] = []

    def say(text: str = "") -> None:
        print(text, flush=True)
        lines.append(text)

    say(f"# python benchmarks/cli.py {' '.join(sys.argv[1:])}   load {os.getloadavg()[0]:.2f} on "
        f"{os.cpu_count()} cores")
    for v, path in versions.items():
        head = subprocess.run(["git", "-C", str(path), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True).stdout.strip()
        say(f"# {v}: {path} ({head or 'not a git checkout'})")
    with tempfile.TemporaryDirectory(prefix="ebtas-cli-bench-") as tmp:
        tmp = Path(tmp)
        needed = {part.strip("{}") for c in cases for part in CASES[c] if part.startswith("{")}
        files = _scenarios(tmp, needed)
        for case in cases:
            results: dict[str, list[dict]] = {v: [] for v in versions}
            for run in range(args.runs):
                for v, path in versions.items():
                    out = tmp / case / v / str(run)
                    argv = [part.format(out=out, workers=args.workers, **files) if part.startswith("{") else part
                            for part in CASES[case]]
                    results[v].append(_run(path, argv))
            say(f"\n{case}: ebtas {' '.join(CASES[case])}   (median of {args.runs} fresh runs, {args.workers} "
                f"workers)")
            olds = [v for v in versions if v != "new"]
            say(f"  {'':<14}" + "".join(f"{v:>10}" for v in versions) + "".join(f"  new/{v:<5}" for v in olds))
            for stage in (None, *STAGES):
                label = stage or "end to end"
                row = {v: statistics.median(r["stages_s"][stage] if stage else r["wall_s"] for r in results[v])
                       for v in versions}
                ratios = []
                for v in olds:
                    pairs = [(n["stages_s"][stage] if stage else n["wall_s"], o["stages_s"][stage] if stage
                              else o["wall_s"]) for n, o in zip(results["new"], results[v])]
                    rs = [a / b for a, b in pairs if b > 0]
                    ratios.append(f"  {statistics.median(rs):9.3f}" if rs else f"  {'':9}")
                say(f"  {label + ' s':<14}" + "".join(f"{row[v]:10.2f}" for v in versions) + "".join(ratios))
            cpu = {v: statistics.median(r["cpu_s"] for r in results[v]) for v in versions}
            cpu_ratios = "".join(
                f"  {statistics.median(n['cpu_s'] / o['cpu_s'] for n, o in zip(results['new'], results[v])):9.3f}"
                for v in olds)
            say(f"  {'cpu s':<14}" + "".join(f"{cpu[v]:10.2f}" for v in versions) + cpu_ratios)
            share = {v: statistics.median(r["stages_s"]["flyable"] / r["wall_s"] for r in results[v])
                     for v in versions}
            say(f"  {'flyable share':<14}" + "".join(f"{100 * share[v]:9.1f}%" for v in versions))
            if args.check and case.startswith(("plan-", "compare-")):
                name = "plan.json" if case.startswith("plan-") else "plan-ebtas.json"
                new_plan = json.loads((tmp / case / "new" / "0" / name).read_text())
                for v in olds:
                    diff, inexact = differences(json.loads((tmp / case / v / "0" / name).read_text()), new_plan,
                                                1e-3)
                    verdict = (f"{len(diff)} differences beyond 0.1 %: {diff[:3]}" if diff else
                               "within 0.1 %" if inexact else "identical but for timings")
                    say(f"  {name} {v} -> new: {verdict}")
    if args.out:
        args.out.write_text("\n".join(lines) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
