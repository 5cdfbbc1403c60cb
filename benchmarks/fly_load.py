"""Does ``ebtas fly --mock`` hold under load?  Flies one plan many times, as a user runs it, and counts passes.

Each run is a fresh ``ebtas fly PLANDIR --mock --no-plot`` process (default speed-up 50) on a copy of the plan
folder, optionally beside ``--burners`` CPU-bound processes (a bounded busy loop each, ended with the run).  A
run passes when the command exits 0 (every check of the report passes); from each run's ``report.json`` the
script also takes the worst leg and mission time against the plan, whether every leg's data was in time, and
the speed-up each mock vehicle achieved (vehicle clock over wall clock of its tlog).

Run (plan first, e.g. ``ebtas plan examples/paper-4uav-fig10.toml --strategy ebtas --seed 1 --workers 2 --out
/tmp/fig10``)::

    python benchmarks/fly_load.py /tmp/fig10 --runs 20 --client pymavlink
    python benchmarks/fly_load.py /tmp/fig10 --runs 10 --client mavsdk --burners 2

Prints one line per run and a summary; ``--out FILE`` appends the summary to FILE as well.
"""
from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: Longest a burner runs [s] (it is also ended when its run ends).
BURNER_MAX_S = 900


def start_burners(n: int) -> list[subprocess.Popen]:
    """``n`` CPU-bound processes, each a bounded busy loop."""
    code = f"import time\nend = time.monotonic() + {BURNER_MAX_S}\nwhile time.monotonic() < end:\n    pass\n"
    return [subprocess.Popen([sys.executable, "-c", code]) for _ in range(n)]


def stop_burners(burners: list[subprocess.Popen]) -> None:
    for p in burners:
        p.kill()
    for p in burners:
        p.wait()


def one_run(plandir: Path, client: str, speedup: float | None, burners: int, timeout_s: float) -> dict:
    """Fly a copy of ``plandir`` once; the figures of its report."""
    with tempfile.TemporaryDirectory(prefix="fly-load-") as tmp:
        work = Path(tmp) / "plan"
        shutil.copytree(plandir, work, ignore=shutil.ignore_patterns("flight"))
        cmd = [sys.executable, "-m", "ebtas_mav.cli", "fly", str(work), "--mock", "--no-plot", "--client", client]
        if speedup is not None:
            cmd += ["--speedup", str(speedup)]
        hot = start_burners(burners)
        started = time.monotonic()
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
            code, out = proc.returncode, proc.stdout + proc.stderr
        except subprocess.TimeoutExpired as exc:
            code, out = None, f"timed out after {timeout_s:g} s: {exc}"
        finally:
            stop_burners(hot)
        wall = time.monotonic() - started
        report_path = work / "flight" / "report.json"
        report = json.loads(report_path.read_text()) if report_path.exists() else None
    result = {"code": code, "wall_s": wall, "ok": code == 0, "leg_worst": None, "mission_worst": None,
              "data_ok": None, "speedups": [], "error": ""}
    if report is None:
        result["error"] = out.strip().splitlines()[-1] if out.strip() else "no report"
        return result
    legs, missions, data_ok = [], [], True
    for u in report["uavs"]:
        if u.get("flown_time_s") and u.get("planned_time_s"):
            missions.append(u["flown_time_s"] / u["planned_time_s"] - 1.0)
        for leg in u["legs"]:
            if leg.get("flown_time_s") and leg.get("planned_time_s"):
                legs.append(leg["flown_time_s"] / leg["planned_time_s"] - 1.0)
            data_ok &= leg["status"] == "ok"
        if u.get("speedup"):
            result["speedups"].append(u["speedup"])
    result["leg_worst"] = max(legs, key=abs) if legs else None
    result["mission_worst"] = max(missions, key=abs) if missions else None
    result["data_ok"] = data_ok
    if not result["ok"]:
        failed = [f"UAV {u['id']}: " + "; ".join(c["name"] + (f" ({c['detail']})" if c["detail"] else "")
                                                 for c in u["checks"] if not c["ok"])
                  for u in report["uavs"] if not u["ok"]]
        result["error"] = " | ".join(failed)[:300]
    return result


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:+.2f} %"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("plandir", type=Path, help="a folder written by `ebtas plan`")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--client", choices=["pymavlink", "mavsdk"], default="pymavlink")
    ap.add_argument("--speedup", type=float, default=None, help="default: ebtas fly's (50)")
    ap.add_argument("--burners", type=int, default=0, help="CPU-bound processes beside each run")
    ap.add_argument("--timeout", type=float, default=600.0, help="wall seconds a run may take")
    ap.add_argument("--out", type=Path, default=None, help="append the summary to this file")
    args = ap.parse_args(argv)
    if not (args.plandir / "plan.json").exists():
        ap.error(f"{args.plandir}: no plan.json (run `ebtas plan ... --out {args.plandir}` first)")
    results = []
    for i in range(args.runs):
        r = one_run(args.plandir, args.client, args.speedup, args.burners, args.timeout)
        results.append(r)
        sp = r["speedups"]
        print(f"run {i + 1:2d}: {'PASS' if r['ok'] else 'FAIL'}  wall {r['wall_s']:5.1f} s  worst leg "
              f"{_pct(r['leg_worst'])}  worst mission {_pct(r['mission_worst'])}  data in time {r['data_ok']}  "
              f"speed-up {min(sp):.1f}-{max(sp):.1f}x" if sp else f"run {i + 1:2d}: FAIL  {r['error']}", flush=True)
        if sp and not r["ok"]:
            print(f"        {r['error']}", flush=True)
    passed = sum(r["ok"] for r in results)
    legs = [r["leg_worst"] for r in results if r["leg_worst"] is not None]
    missions = [r["mission_worst"] for r in results if r["mission_worst"] is not None]
    speeds = [s for r in results for s in r["speedups"]]
    summary = (f"{args.plandir.name}: {args.client}, speed-up {args.speedup or 50:g} asked, {args.burners} CPU-bound "
               f"process(es) beside: {passed} of {len(results)} runs pass; worst leg "
               f"{_pct(max(legs, key=abs) if legs else None)}, worst mission "
               f"{_pct(max(missions, key=abs) if missions else None)}, data in time in "
               f"{sum(bool(r['data_ok']) for r in results)} of {len(results)}; achieved speed-up median "
               f"{statistics.median(speeds) if speeds else 0:.1f}x (min {min(speeds) if speeds else 0:.1f}x); "
               f"wall per run median {statistics.median(r['wall_s'] for r in results):.1f} s")
    print(summary)
    if args.out is not None:
        with open(args.out, "a", encoding="utf-8") as f:
            f.write(summary + "\n")
    return 0 if passed == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())
