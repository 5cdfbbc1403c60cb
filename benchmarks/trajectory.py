"""Benchmark of the leg optimiser over the legs of the paper's 4-UAV scenario.

Legs: the region criterion's quadrants (MODEL.md, Section IV baselines), each UAV visiting its points in
nearest-neighbour order from its start and then flying to its end — a fixed, reproducible set of paper-like legs
(100-1500 m, Q 70-550 Mbit, 23 GBSs) that does not depend on the assignment and routing code.

Prints per leg: slots, iterations, solve time, energy over the physical minimum ``8.74 J/m x length``; then the
median and worst solve time, the iteration counts, the energy ratios, and a profile split of the time into
cvxpy compile (first solve of a new problem shape), cvxpy per-solve overhead and the solver itself.
Each leg is solved ``--repeats`` times (warm cache after the first) and the median time is reported.

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/trajectory.py [--scenario FILE] [--repeats 3]

Old against new in one session: run it once with an older checkout first on the path and ``--save``, then with
this one and ``--compare`` (per-leg energy ratios, and the time ratio of the two medians):

    PYTHONPATH=/path/to/old python benchmarks/trajectory.py --save /tmp/old.json
    python benchmarks/trajectory.py --compare /tmp/old.json
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np

from ebtas_mav.physics.propulsion import min_energy_per_metre
from ebtas_mav.scenario import load_scenario
from ebtas_mav.trajectory import evaluate_segment, optimise_segment
from ebtas_mav.trajectory import sca

ROOT = Path(__file__).resolve().parents[1]


def quadrant_legs(scenario) -> list[tuple[str, str, np.ndarray, np.ndarray, float]]:
    """``(from_id, to_id, start, end, Q of the from-point)`` for every leg of the quadrant split."""
    pts = scenario.point_xy
    q = scenario.q_bits
    ids = scenario.point_ids
    centre = pts.mean(axis=0)
    quadrant = (pts[:, 0] >= centre[0]).astype(int) + 2 * (pts[:, 1] >= centre[1]).astype(int)
    legs = []
    for k, uav in enumerate(scenario.uavs):
        members = list(np.flatnonzero(quadrant == k % 4))
        pos = np.asarray(uav.start, dtype=float)
        prev_id, prev_q = uav.start_id, 0.0
        while members:
            j = min(members, key=lambda i: float(np.linalg.norm(pts[i] - pos)))
            members.remove(j)
            legs.append((prev_id, ids[j], pos, pts[j], prev_q))
            pos, prev_id, prev_q = pts[j], ids[j], float(q[j])
        legs.append((prev_id, uav.end_id, pos, np.asarray(uav.end, dtype=float), prev_q))
    return legs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "examples" / "paper-4uav-fig10.toml"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--limit", type=int, default=0, help="only the first N legs (0: all)")
    ap.add_argument("--no-profile", action="store_true", help="skip the cProfile pass")
    ap.add_argument("--save", help="write the per-leg results to this JSON file")
    ap.add_argument("--compare", help="per-leg results of another run (--save) to compare energies and times with")
    args = ap.parse_args()
    import ebtas_mav

    print(f"ebtas_mav from {Path(ebtas_mav.__file__).parent.parent}")
    print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    sc = load_scenario(args.scenario)
    p, gbs = sc.params, sc.gbs_xy
    legs = quadrant_legs(sc)
    if args.limit:
        legs = legs[:args.limit]
    e_min = min_energy_per_metre(p)
    sca.clear_cache()
    rows = []
    print(f"{'leg':>12} {'len m':>7} {'Q Mbit':>7} {'slots':>5} {'iter':>4} {'time s':>7} {'E/Emin':>7} "
          f"{'T s':>6} {'offl %':>6} ok")
    for (a, b, s, e, q) in legs:
        times, cpu, seg = [], [], None
        first = None
        for r in range(args.repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            seg = optimise_segment(s, e, q, gbs, p, from_id=a, to_id=b)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            if first is None:
                first = seg.stats
        ev = evaluate_segment(seg, gbs, p, start_xy=s, end_xy=e)
        length = float(np.linalg.norm(e - s))
        ratio = seg.energy_j / (e_min * length) if length > 0 else float("nan")
        offl = 100 * seg.bits_gbs_processed.sum() / q if q else 0.0
        rows.append(dict(leg=f"{a}->{b}", energy=seg.energy_j, time=statistics.median(times), cpu=statistics.median(cpu), iters=seg.stats["iterations"],
                         solves=seg.stats.get("block_solves", 0), ratio=ratio,
                         compile=first.get("compile_time_s", 0.0), solver=seg.stats.get("solver_time_s", 0.0),
                         cvxpy=seg.stats.get("cvxpy_time_s", 0.0), first_time=times[0], ok=ev.ok,
                         shortcut=seg.stats.get("shortcut", False)))
        print(f"{a + '->' + b:>12} {length:7.0f} {q / 1e6:7.0f} {seg.n_slots:5d} {seg.stats['iterations']:4d} "
              f"{statistics.median(times):7.3f} {ratio:7.4f} {seg.time_s:6.1f} {offl:6.1f} "
              f"{'ok' if ev.ok else ev.violations[:1]}")
    solved = [r for r in rows if not r["shortcut"]]
    t = [r["time"] for r in solved]
    print()
    print(f"legs: {len(rows)} ({len(solved)} solved, {len(rows) - len(solved)} zero-data shortcuts); "
          f"all evaluator checks ok: {all(r['ok'] for r in rows)}")
    print(f"solve time per leg (median of {args.repeats} runs, compiled problems cached): "
          f"median {statistics.median(t):.3f} s, worst {max(t):.3f} s")
    c = [r["cpu"] for r in solved]
    print(f"CPU time per leg (this process only; the machine is shared): median {statistics.median(c):.3f} s, "
          f"worst {max(c):.3f} s")
    print(f"first-run time per leg (includes compiling new shapes): median "
          f"{statistics.median([r['first_time'] for r in solved]):.3f} s, worst "
          f"{max(r['first_time'] for r in solved):.3f} s")
    it = [r["iters"] for r in solved]
    print(f"iterations on the finest level: median {statistics.median(it):.0f}, min {min(it)}, max {max(it)}")
    solves = [r["solves"] for r in solved]
    print(f"block solves per leg, all levels: median {statistics.median(solves):.0f}, total {sum(solves)}")
    ratios = [r["ratio"] for r in rows if np.isfinite(r["ratio"])]
    print(f"energy / physical minimum (8.74 J/m x length): median {statistics.median(ratios):.4f}, "
          f"min {min(ratios):.4f}, max {max(ratios):.4f}")
    tot = sum(r["time"] for r in solved)
    solver = sum(r["solver"] for r in solved)
    cvx = sum(r["cvxpy"] for r in solved)
    comp = sum(r["compile"] for r in solved)
    print(f"profile of a warm run (sum over solved legs): total {tot:.2f} s = solver {solver:.2f} s "
          f"({100 * solver / tot:.0f} %) + per-solve overhead outside the solver (cvxpy, or the conic assembly and "
          f"Clarabel setup) {cvx:.2f} s ({100 * cvx / tot:.0f} %) + "
          f"numpy (bounds, evaluation) {tot - solver - cvx:.2f} s; one-off cvxpy compile in the first runs "
          f"{comp:.2f} s over {len(sca.compiled_blocks())} cached problems")
    if args.save:
        Path(args.save).write_text(json.dumps(rows))
    if args.compare:
        compare(rows, json.loads(Path(args.compare).read_text()))
    if not args.no_profile:
        profile_warm_pass(legs, gbs, p)


def compare(rows: list[dict], other: list[dict]) -> None:
    """Energy of every leg against the other run's, and the ratio of the median solve times."""
    theirs = {r["leg"]: r for r in other}
    pairs = [(r, theirs[r["leg"]]) for r in rows if r["leg"] in theirs and not r["shortcut"]]
    ratios = [r["energy"] / o["energy"] for r, o in pairs]
    worse = [(r["leg"], q) for (r, _), q in zip(pairs, ratios) if q > 1 + 1e-3]
    total = sum(r["energy"] for r, _ in pairs) / sum(o["energy"] for _, o in pairs)
    print(f"against {len(pairs)} solved legs of the other run: energy ratio median {statistics.median(ratios):.5f}, "
          f"min {min(ratios):.5f}, max {max(ratios):.5f}, total {total:.5f}; legs more than 0.1 % higher: "
          f"{len(worse)} {worse}")
    t_new = statistics.median(r["time"] for r, _ in pairs)
    t_old = statistics.median(o["time"] for _, o in pairs)
    print(f"median solve time {t_new:.3f} s against {t_old:.3f} s: {t_old / t_new:.2f}x faster")


def profile_warm_pass(legs, gbs, params) -> None:
    """One more warm pass under cProfile; time grouped into Clarabel, cvxpy and our own code."""
    import cProfile
    import pstats

    prof = cProfile.Profile()
    prof.enable()
    for (a, b, s, e, q) in legs:
        optimise_segment(s, e, q, gbs, params, from_id=a, to_id=b)
    prof.disable()
    stats = pstats.Stats(prof)
    groups = {"Clarabel interior-point solve": 0.0, "Clarabel setup or data update": 0.0,
              "cvxpy (parameter substitution, canonicalisation, unpacking)": 0.0,
              "ebtas_mav (bounds, iterates, repair)": 0.0, "numpy/scipy (mostly cvxpy's sparse matrices) and other": 0.0}
    total = 0.0
    for (file, _, func), (_, _, tottime, _, _) in stats.stats.items():
        total += tottime
        if "DefaultSolver" in func and "solve" in func:
            groups["Clarabel interior-point solve"] += tottime
        elif file.endswith("conic.py") and func == "solve":   # ClarabelSession.solve: the DefaultSolver constructor runs in here
            groups["Clarabel setup or data update"] += tottime
        elif "clarabel" in func.lower() or "DefaultSolver" in func or "clarabel" in file.lower() and "new_solver" in func:
            groups["Clarabel setup or data update"] += tottime
        elif "cvxpy" in file:
            groups["cvxpy (parameter substitution, canonicalisation, unpacking)"] += tottime
        elif "ebtas_mav" in file:
            groups["ebtas_mav (bounds, iterates, repair)"] += tottime
        else:
            groups["numpy/scipy (mostly cvxpy's sparse matrices) and other"] += tottime
    print(f"cProfile of a warm pass over the legs ({total:.2f} s of profiled time):")
    for name, secs in sorted(groups.items(), key=lambda kv: -kv[1]):
        print(f"  {name:<62} {secs:6.2f} s  {100 * secs / total:5.1f} %")


if __name__ == "__main__":
    main()
