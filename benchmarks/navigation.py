"""The navigation model against every flight recorded on ArduCopter 4.5.6 SITL.

For each calibration flight of ``ardupilot-sitl/`` (missions, tracks, reach times): fly the mission with
:mod:`ebtas_mav.vehicle.navigation` from the recorded state at the switch to AUTO, and print per flight the
predicted and flown time of the last waypoint, the worst relative error over every reached waypoint, the RMS
error of the speed trace (model vs track on the track's clock) and how far the recorded track strays from the
model's path (``geo m``: the largest distance of a recorded position from it).  Then the same for the plan flown
on the SITL (``plan-random-k16/``), with per route leg its planned (flyable), flown and modelled duration.
``--mock`` flies each calibration mission on a mock vehicle (ArduPilot flavour) over MAVLink too and adds its
columns.  ``--fit`` refits the constants of ``navigation.Fit`` on the calibration flights and prints them.

    python benchmarks/navigation.py [--shared PATH] [--mock] [--fit] [--out benchmarks/results/navigation.txt]
"""
from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from ebtas_mav.vehicle.navigation import DEFAULT_FIT, Fit
from mission_export.recorded_flights import (Flight, compare, leg_shapes, load_flights, load_plan_flights,
                                             model_flight, model_legs, model_time, track_deviation)

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SHARED = ROOT.parent / "shared" / "ardupilot-sitl"


def table(rows: list[dict], extra: list[str] = ()) -> str:
    head = (f"{'flight':<28} {'n':>3} {'SITL s':>8} {'model s':>8} {'last %':>7} {'worst %':>8} {'v RMS':>6} "
            f"{'geo m':>6}")
    for e in extra:
        head += f" {e:>10}"
    lines = [head, "-" * len(head)]
    for r in rows:
        line = (f"{r['flight']:<28} {r['n']:>3} {r['sitl_s']:>8.1f} {r['model_s']:>8.1f} {r['last_pct']:>+7.2f} "
                f"{r['worst_pct']:>+8.2f} {r.get('speed_rms', float('nan')):>6.2f} {r.get('geo_m', float('nan')):>6.1f}")
        for e in extra:
            val = r.get(e)
            line += f" {val:>+10.2f}" if isinstance(val, float) else f" {str(val):>10}"
        lines.append(line)
    worst = max(abs(r["worst_pct"]) for r in rows)
    lines.append(f"worst reach-time error over all flights: {worst:.2f} % (target: within 3 %)")
    for label, sel in (("the 13 spline-* flights", [r for r in rows if r["flight"].startswith("spline-")]),
                       ("the other flights", [r for r in rows if not r["flight"].startswith("spline-")])):
        if sel:
            lines.append(f"  {label}: {max(abs(r['worst_pct']) for r in sel):.2f} %, the recorded track at most "
                         f"{max(r.get('geo_m', float('nan')) for r in sel):.1f} m from the model's path")
    if "mock_worst_%" in extra:
        mock = max(abs(r["mock_worst_%"]) for r in rows)
        lines.append(f"worst reach-time error of the mock (ArduPilot flavour) over all flights: {mock:.2f} %")
    return "\n".join(lines)


#: The spline constants ``--fit`` refits, with their bounds.
SPLINE_CONSTANTS = {"spline_accel_factor": (0.1, 1.5), "spline_decel_factor": (0.1, 1.5),
                    "spline_jerk_factor": (0.3, 4.0), "lateral_accel_factor": (0.1, 8.0),
                    "spline_tangent_scale": (0.3, 1.0), "spline_lookahead_m": (10.0, 500.0),
                    "curvature_window_m": (0.0, 200.0), "spline_min_speed_mps": (0.0, 8.0)}


def fit_constants(flights: list[Flight], start: Fit) -> Fit:
    """The general constants on the waypoint flights (least squares on the relative reach-time errors), then the
    spline constants on the spline flights (:func:`_fit_splines`).  The plan flown on the SITL is not fitted to:
    it checks the result."""
    plain = [f for f in flights if "spline" not in f.name]
    splines = [f for f in flights if "spline" in f.name]
    names = ["accel_factor", "jerk_factor", "leg_jerk_factor", "stop_settle_s", "vertical_accel_mps2",
             "speed_tau_s"]
    fit = _least_squares(plain, start, names, True, [0.5, 0.4, 0.5, 0.0, 0.3, 0.0], [1.2, 2.0, 1.5, 2.0, 3.0, 3.0])
    return _fit_splines(splines, fit)


def _fit_splines(flights: list[Flight], start: Fit, max_evals: int = 250) -> Fit:
    """Nelder-Mead on the spline constants: the aim is every reach time within 3 %, so the cost is mostly the
    square of each error beyond 2 %, with a little of every error's square (least squares alone leaves a few
    waypoints far off to bring many a little closer)."""
    from scipy.optimize import minimize

    names = list(SPLINE_CONSTANTS)
    lo = np.array([SPLINE_CONSTANTS[n][0] for n in names])
    hi = np.array([SPLINE_CONSTANTS[n][1] for n in names])

    def make(x):
        return replace(start, **{n: float(v) for n, v in zip(names, np.clip(x, lo, hi))})

    def cost(x):
        fit, total = make(x), 0.0
        for f in flights:
            tr = model_flight(f, fit, dt=0.1)
            for seq, t in f.reached.items():
                mt = model_time(f, tr.reached, seq)
                e = abs(mt - t) / t * 100 if mt is not None else 50.0
                total += 0.01 * e * e + max(0.0, e - 2.0) ** 2
        return total

    sol = minimize(cost, [getattr(start, n) for n in names], method="Nelder-Mead",
                   options={"maxfev": max_evals, "xatol": 1e-3, "fatol": 1e-3})
    return make(sol.x)


def _least_squares(flights: list[Flight], start: Fit, names: list[str], corners: bool, lo: list, hi: list,
                   max_nfev: int = 10) -> Fit:
    from scipy.optimize import least_squares

    x0 = [getattr(start, n) for n in names] + (list(start.corner_gain) if corners else [])

    def make(x):
        kw = {n: float(v) for n, v in zip(names, x[:len(names)])}
        if corners:
            kw["corner_gain"] = tuple(float(g) for g in x[len(names):])
        return replace(start, **kw)

    def residuals(x):
        fit = make(x)
        res = []
        for f in flights:
            tr = model_flight(f, fit, dt=0.1)
            for seq, t in f.reached.items():
                mt = model_time(f, tr.reached, seq)
                if mt is not None:
                    res.append((mt - t) / t * 100)
        return np.array(res)

    n_gain = len(start.corner_gain) if corners else 0
    sol = least_squares(residuals, x0, diff_step=0.03, max_nfev=max_nfev, verbose=1, loss="soft_l1", f_scale=1.0,
                        bounds=(lo + [0.5] * n_gain, hi + [9.0] * n_gain))
    return make(sol.x)


def plan_table(plan_dir: Path, fit: Fit) -> str:
    """The plan flown on the SITL: per UAV its reach-time fit and track distance, and per route leg the planned
    (the plan's flyable figure), flown and modelled duration, how far the flown and the modelled track leave the
    plan's path and how long each is."""
    lines = [f"{plan_dir.name}: each UAV's exported mission flown on the SITL"]
    for pf in load_plan_flights(plan_dir):
        f = pf.flight
        tr = model_flight(f, fit)
        row = compare(f, tr.reached, tr.t, tr.speed)
        geo = track_deviation(f, tr)
        lines.append(f"{f.name}: last waypoint {row['sitl_s']:.1f} s flown, {row['model_s']:.1f} s model "
                     f"({row['last_pct']:+.2f} %), worst waypoint {row['worst_pct']:+.2f} %, speed RMS "
                     f"{row['speed_rms']:.2f} m/s; recorded track at most {geo['rec_max_m']:.1f} m from the model's "
                     f"path (95 % within {geo['rec_p95_m']:.1f} m), model at most {geo['model_max_m']:.1f} m "
                     f"from the recorded one")
        head = (f"  {'leg':>4} {'to seq':>6} {'plan s':>8} {'flown s':>8} {'model s':>8} {'plan/flown':>10} "
                f"{'model/flown':>11} {'off path m: flown':>17} {'model':>6} {'length m: flown':>15} {'model':>6}")
        lines += [head, "  " + "-" * (len(head) - 2)]
        legs = model_legs(pf, tr.reached)
        shapes = leg_shapes(pf, tr)
        for k, (plan, flown, model, seq, sh) in enumerate(zip(pf.plan_leg_s, pf.flown_leg_s, legs, pf.leg_end_seq,
                                                             shapes)):
            lines.append(f"  {k + 1:>4} {seq:>6} {plan:>8.1f} {flown:>8.1f} {model:>8.1f} {plan / flown:>10.2f} "
                         f"{model / flown:>11.2f} {sh['rec_off_m']:>17.1f} {sh['model_off_m']:>6.1f} "
                         f"{sh['rec_len_m']:>15.0f} {sh['model_len_m']:>6.0f}")
        lines.append(f"  {'all':>4} {'':>6} {sum(pf.plan_leg_s):>8.1f} {sum(pf.flown_leg_s):>8.1f} {sum(legs):>8.1f} "
                     f"{sum(pf.plan_leg_s) / sum(pf.flown_leg_s):>10.2f} {sum(legs) / sum(pf.flown_leg_s):>11.2f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", type=Path, default=DEFAULT_SHARED)
    ap.add_argument("--fit", action="store_true", help="refit the model constants and print them")
    ap.add_argument("--mock", action="store_true", help="also fly every mission on a mock vehicle over MAVLink")
    ap.add_argument("--out", type=Path, help="also write the table to this file")
    args = ap.parse_args(argv)
    flights = load_flights(args.shared)
    fit = DEFAULT_FIT
    if args.fit:
        fit = fit_constants(flights, fit)
        print(fit)
    rows = []
    for f in flights:
        tr = model_flight(f, fit)
        rows.append(compare(f, tr.reached, tr.t, tr.speed))
        rows[-1]["geo_m"] = track_deviation(f, tr)["rec_max_m"]
    extra = []
    if args.mock:
        from sitl_mock.replay import mock_reach_times
        for f, r in zip(flights, rows):
            reached = mock_reach_times(f)
            r["mock_last_%"] = 100 * (reached.get(max(f.reached), float("nan")) - f.reached[max(f.reached)]) / f.reached[max(f.reached)]
            r["mock_worst_%"] = compare(f, reached)["worst_pct"]
        extra = ["mock_last_%", "mock_worst_%"]
    text = table(rows, extra)
    plan_dir = args.shared / "plan-random-k16"
    if plan_dir.is_dir():
        text += "\n\n" + plan_table(plan_dir, fit)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
