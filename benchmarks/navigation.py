"""The navigation model against every flight recorded on ArduCopter 4.5.6 SITL (issue 14).

For each calibration flight of ``ardupilot-sitl/`` (missions, tracks, reach times): fly the mission with
:mod:`ebtas_mav.vehicle.navigation` from the recorded state at the switch to AUTO, and print per flight the
predicted and flown time of the last waypoint, the worst relative error over every reached waypoint, and the RMS
error of the speed trace (model vs track on the track's clock).  ``--mock`` flies each mission on a mock vehicle
(ArduPilot flavour) over MAVLink too and adds its columns.  ``--fit`` refits the constants of
``navigation.Fit`` (least squares on the relative reach-time errors) and prints them.

    python benchmarks/navigation.py [--shared PATH] [--mock] [--fit] [--out benchmarks/results/navigation.txt]
"""
from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from ebtas_mav.vehicle.navigation import DEFAULT_FIT, Fit
from mission_export.recorded_flights import Flight, compare, load_flights, model_flight, model_time

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SHARED = ROOT.parent / "shared" / "ardupilot-sitl"


def table(rows: list[dict], extra: list[str] = ()) -> str:
    head = f"{'flight':<28} {'n':>3} {'SITL s':>8} {'model s':>8} {'last %':>7} {'worst %':>8} {'v RMS':>6}"
    for e in extra:
        head += f" {e:>10}"
    lines = [head, "-" * len(head)]
    for r in rows:
        line = (f"{r['flight']:<28} {r['n']:>3} {r['sitl_s']:>8.1f} {r['model_s']:>8.1f} {r['last_pct']:>+7.2f} "
                f"{r['worst_pct']:>+8.2f} {r.get('speed_rms', float('nan')):>6.2f}")
        for e in extra:
            val = r.get(e)
            line += f" {val:>+10.2f}" if isinstance(val, float) else f" {str(val):>10}"
        lines.append(line)
    worst = max(abs(r["worst_pct"]) for r in rows)
    lines.append(f"worst reach-time error over all flights: {worst:.2f} % (target: within 3 %)")
    if "mock_worst_%" in extra:
        mock = max(abs(r["mock_worst_%"]) for r in rows)
        lines.append(f"worst reach-time error of the mock (ArduPilot flavour) over all flights: {mock:.2f} %")
    return "\n".join(lines)


def fit_constants(flights: list[Flight], start: Fit) -> Fit:
    """Least squares on the relative reach-time errors: the general constants on the waypoint flights, then the
    spline constants on the spline flights."""
    plain = [f for f in flights if "spline" not in f.name]
    splines = [f for f in flights if "spline" in f.name]
    names = ["accel_factor", "jerk_factor", "leg_jerk_factor", "stop_settle_s", "vertical_accel_mps2",
             "speed_tau_s"]
    fit = _least_squares(plain, start, names, True, [0.5, 0.4, 0.5, 0.0, 0.3, 0.0], [1.2, 2.0, 1.5, 2.0, 3.0, 3.0])
    return _least_squares(splines, fit, ["spline_accel_factor", "spline_decel_factor", "spline_jerk_factor",
                                         "lateral_accel_factor", "spline_tangent_scale"],
                          False, [0.1, 0.1, 0.3, 0.1, 0.3], [1.5, 1.5, 4.0, 4.0, 1.0])


def _least_squares(flights: list[Flight], start: Fit, names: list[str], corners: bool, lo: list, hi: list,
                   max_nfev: int = 30) -> Fit:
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
    extra = []
    if args.mock:
        from sitl_mock.replay import mock_reach_times
        for f, r in zip(flights, rows):
            reached = mock_reach_times(f)
            r["mock_last_%"] = 100 * (reached.get(max(f.reached), float("nan")) - f.reached[max(f.reached)]) / f.reached[max(f.reached)]
            r["mock_worst_%"] = compare(f, reached)["worst_pct"]
        extra = ["mock_last_%", "mock_worst_%"]
    text = table(rows, extra)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
