"""The PX4 navigation model against every flight recorded on PX4 1.15.4 SITL.

For each flight of ``px4-sitl/`` (21 missions, each with PX4's defaults and with the faster "capable" parameters):
fly the mission with :mod:`ebtas_mav.vehicle.px4` from the ground with the flight's recorded parameters, and print
per flight the recorded and predicted time of the last waypoint, its error, the worst relative error over every
reached waypoint (time since the mission start, as ``compare`` computes it) and the RMS error of the speed trace.
The model's clock is aligned on the recorded end of the take-off (``model_px4_flight``): the recorded take-offs
last 44.7-50.0 s, the model's one fixed time in that range; the last column, ``ground %``, is the worst error
with the model's own take-off instead.  The first-leg table compares the first leg as a plan states it and the flight
report measures it (``recorded_flights.px4_first_leg``: from the top of the climb, 0.5 m below the take-off's
altitude, to the first pass within 5 m of the first waypoint).  ``--fit`` refits the constants of ``px4.Px4Fit`` (least squares on the
relative reach-time errors, scipy) and prints them.

    python benchmarks/px4_navigation.py [--shared PATH] [--fit] [--out benchmarks/results/px4-navigation.txt]
"""
from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from ebtas_mav.vehicle.px4 import DEFAULT_PX4_FIT, Px4Fit
from mission_export.recorded_flights import (Px4Flight, compare, load_px4_flights, model_px4_flight, model_time,
                                              px4_first_leg)

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SHARED = ROOT.parent / "shared" / "px4-sitl"


def rows_for(flights: list[Px4Flight], fit: Px4Fit = DEFAULT_PX4_FIT) -> list[dict]:
    rows = []
    for f in flights:
        tr = model_px4_flight(f, fit)
        row = compare(f, tr.reached, tr.t, tr.speed)
        row["profile"] = f.profile
        row["ground_pct"] = compare(f, model_px4_flight(f, fit, from_takeoff=False).reached)["worst_pct"]
        rows.append(row)
    return rows


def table(rows: list[dict]) -> str:
    head = (f"{'flight':<36} {'n':>3} {'SITL s':>8} {'model s':>8} {'last %':>7} {'worst %':>8} {'v RMS':>6} "
            f"{'ground %':>9}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['flight']:<36} {r['n']:>3} {r['sitl_s']:>8.1f} {r['model_s']:>8.1f} {r['last_pct']:>+7.2f} "
                     f"{r['worst_pct']:>+8.2f} {r.get('speed_rms', float('nan')):>6.2f} {r['ground_pct']:>+9.2f}")
    worst = max(abs(r["worst_pct"]) for r in rows)
    lines.append(f"worst reach-time error over all {len(rows)} flights: {worst:.2f} % (target: within 3 %)")
    for profile in sorted({r["profile"] for r in rows}):
        sel = [r for r in rows if r["profile"] == profile]
        lines.append(f"  {profile:<8} ({len(sel)} flights): worst {max(abs(r['worst_pct']) for r in sel):.2f} %, "
                     f"mean |last| {np.mean([abs(r['last_pct']) for r in sel]):.2f} %")
    ground = max(abs(r["ground_pct"]) for r in rows)
    lines.append(f"with the model's own take-off (no clock alignment): worst {ground:.2f} % "
                 f"(the recorded take-offs alone spread by +-5.5 % about their middle)")
    return "\n".join(lines)


#: The constants ``--fit`` adjusts on the reach times (the take-off's are fitted to the climb alone: ``fit_takeoff``).
FIT_NAMES = ["accel_factor", "decel_factor", "land_decel_factor", "drag_speed_mps", "drag_exponent", "speed_factor",
             "creep_fraction", "creep_tau_s", "stop_reach_m", "start_delay_s", "leg_jerk_factor"]
#: bounds of each
FIT_BOUNDS = {"accel_factor": (0.4, 1.2), "decel_factor": (0.2, 1.2), "drag_speed_mps": (8.0, 12.0),
              "drag_exponent": (0.5, 1.5), "land_decel_factor": (0.2, 1.2),
              "speed_factor": (0.9, 1.02), "creep_fraction": (0.0, 0.5), "creep_tau_s": (1.0, 20.0),
              "stop_reach_m": (0.0, 8.0), "start_delay_s": (0.0, 3.0), "leg_jerk_factor": (0.3, 5.0)}


def corner_minima(flights: list[Px4Flight], fit: Px4Fit = DEFAULT_PX4_FIT) -> dict[float, float]:
    """The recorded minimum speed [m/s] at a corner of each knot's turn angle (``Px4Fit.corner_knots_deg``, inner
    knots): per interior waypoint the lowest recorded speed within 40 m (or half the shorter leg) of it, the
    median over the corners within 1.5 deg of the knot, from the vehicles that arrived at ``dwell_slow_mps`` or
    slower (the faster ones overshoot the turn: that is the dwell's part)."""
    from ebtas_mav.vehicle.commands import NAV_WAYPOINT
    from ebtas_mav.vehicle.px4 import turn_angle
    from mission_export.flown import nav_items

    found: dict[float, list[float]] = {}
    for f in flights:
        # the take-off point (home), then the waypoints
        wps = [(0.0, 0.0)] + [(it.east, it.north) for it in nav_items(f.items)[0] if it.command == NAV_WAYPOINT]
        e, n, v = f.track["east_m"], f.track["north_m"], f.track["speed_mps"]
        for (ax, ay), (bx, by), (cx, cy) in zip(wps, wps[1:], wps[2:]):
            turn = np.degrees(turn_angle((bx - ax, by - ay), (cx - bx, cy - by)))
            knot = min(fit.corner_knots_deg[1:-1], key=lambda k: abs(k - turn))
            if abs(knot - turn) > 1.5:
                continue
            before = np.hypot(ax - bx, ay - by)
            radius = min(40.0, 0.5 * before, 0.5 * np.hypot(cx - bx, cy - by))
            d = np.hypot(e - bx, n - by)
            on_leg = np.hypot(e - ax, n - ay) < before  # the leg before it, up to the corner
            if v[on_leg & (d > radius)].max(initial=0.0) > fit.dwell_slow_mps + 0.5:
                continue
            found.setdefault(knot, []).append(float(v[d < radius].min()))
    return {k: float(np.median(found[k])) for k in sorted(found)}


def fit_constants(flights: list[Px4Flight], start: Px4Fit) -> Px4Fit:
    """The corner speeds are the recorded minima (:func:`corner_minima`); then least squares on the relative
    reach-time errors [%] of every reached waypoint after the take-off: the general constants and both dwell
    tables at the inner knots (the end knots stay as they are: straight on and a reversal)."""
    from scipy.optimize import least_squares

    minima = corner_minima(flights, start)
    start = replace(start, corner_speed_mps=tuple(minima.get(k, v) for k, v in zip(start.corner_knots_deg,
                                                                                   start.corner_speed_mps)))
    inner = slice(1, len(start.corner_knots_deg) - 1)
    n_inner = len(start.corner_knots_deg) - 2
    x0 = ([getattr(start, n) for n in FIT_NAMES] + list(start.corner_dwell_s[inner])
          + list(start.corner_dwell_fast_s[inner]))
    lo = [FIT_BOUNDS[n][0] for n in FIT_NAMES] + [0.0] * (2 * n_inner)
    hi = [FIT_BOUNDS[n][1] for n in FIT_NAMES] + [12.0] * (2 * n_inner)
    x0 = [min(max(v, a + 1e-6), b - 1e-6) for v, a, b in zip(x0, lo, hi)]

    def make(x):
        kw = {n: float(v) for n, v in zip(FIT_NAMES, x)}
        k = len(FIT_NAMES)
        dwell = [float(v) for v in x[k:k + n_inner]]
        fast = [float(v) for v in x[k + n_inner:]]
        kw["corner_dwell_s"] = (start.corner_dwell_s[0], *dwell, start.corner_dwell_s[-1])
        kw["corner_dwell_fast_s"] = (start.corner_dwell_fast_s[0], *fast, start.corner_dwell_fast_s[-1])
        return replace(start, **kw)

    def residuals(x):
        fit = make(x)
        res = []
        for f in flights:
            tr = model_px4_flight(f, fit, dt=0.1)
            for seq, t in f.reached.items():
                if seq == 1:
                    continue
                mt = model_time(f, tr.reached, seq)
                res.append((mt - t) / t * 100 if mt is not None else 20.0)
        return np.array(res)

    sol = least_squares(residuals, x0, diff_step=0.02, max_nfev=40, verbose=1, loss="linear",
                        bounds=(lo, hi))
    return make(sol.x)


#: Heights [m] whose crossing times the take-off is fitted to (with its end).
TAKEOFF_HEIGHTS = (0.3, 5.0, 10.0, 20.0, 50.0, 90.0, 97.0, 99.0)
TAKEOFF_NAMES = ["spool_s", "tko_alt_m", "climb_factor", "climb_accel_mps2", "climb_gain", "takeoff_accept_m"]


def takeoff_times(flights: list[Px4Flight]) -> np.ndarray:
    """The recorded mean time [s] of each ``TAKEOFF_HEIGHTS`` crossing and of the take-off's end."""
    cross = [np.mean([f.track["t_s"][np.argmax(f.track["up_m"] > h)] for f in flights]) for h in TAKEOFF_HEIGHTS]
    return np.array(cross + [np.mean([f.reached[1] for f in flights])])


def model_takeoff_times(fit: Px4Fit) -> np.ndarray:
    from ebtas_mav.vehicle.commands import NAV_TAKEOFF
    from ebtas_mav.vehicle.navigation import NavItem
    from ebtas_mav.vehicle.px4 import PX4_DEFAULT, fly_mission

    tr = fly_mission([NavItem(0, NAV_TAKEOFF, up=100.0)], PX4_DEFAULT, fit=fit, dt=0.05, sample_s=0.05)
    return np.array([tr.t[np.argmax(tr.up > h)] for h in TAKEOFF_HEIGHTS] + [tr.reached[0]])


def fit_takeoff(flights: list[Px4Flight], start: Px4Fit) -> Px4Fit:
    """The take-off constants: least squares (Nelder-Mead) on the mean crossing times of the recorded climbs."""
    from scipy.optimize import minimize

    target = takeoff_times(flights)

    def make(x):
        return replace(start, **{n: float(v) for n, v in zip(TAKEOFF_NAMES, x)})

    sol = minimize(lambda x: float(np.sum((model_takeoff_times(make(x)) - target) ** 2)),
                   [getattr(start, n) for n in TAKEOFF_NAMES], method="Nelder-Mead",
                   options={"maxiter": 400, "xatol": 1e-3, "fatol": 1e-4})
    return make(sol.x)


def takeoff_table(flights: list[Px4Flight], fit: Px4Fit) -> str:
    rec, mod = takeoff_times(flights), model_takeoff_times(fit)
    ends = [f.reached[1] for f in flights]
    names = [f"{h:g} m" for h in TAKEOFF_HEIGHTS] + ["done"]
    lines = ["take-off from the ground to 100 m (mean of the recordings vs the model) [s]:",
             "  " + " ".join(f"{n:>7}" for n in names),
             "  " + " ".join(f"{v:>7.2f}" for v in rec),
             "  " + " ".join(f"{v:>7.2f}" for v in mod),
             f"  recorded take-off ends {min(ends):.2f}-{max(ends):.2f} s, the model's {mod[-1]:.2f} s"]
    return "\n".join(lines)


def first_leg_table(flights: list[Px4Flight], fit: Px4Fit) -> str:
    rows = [px4_first_leg(f, model_px4_flight(f, fit)) for f in flights]
    head = f"{'flight':<36} {'top rec s':>9} {'top model s':>11} {'leg rec s':>9} {'leg model s':>11} {'%':>7}"
    lines = ["first leg, top of the climb -> first waypoint (as node_times states and measures it):", head,
             "-" * len(head)]
    for r in rows:
        lines.append(f"{r['flight']:<36} {r['rec_top_s']:>9.2f} {r['model_top_s']:>11.2f} {r['rec_s']:>9.2f} "
                     f"{r['model_s']:>11.2f} {r['pct']:>+7.2f}")
    pct = np.array([r["pct"] for r in rows])
    tops = np.array([r["rec_top_s"] for r in rows])
    lines.append(f"first leg: median |error| {np.median(np.abs(pct)):.2f} %, worst {pct[np.argmax(np.abs(pct))]:+.2f} % "
                 f"(recorded top of the climb {tops.mean():.2f} s after the take-off's end on average, "
                 f"{tops.min():.2f}-{tops.max():.2f} s; the model's {rows[0]['model_top_s']:.2f} s)")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", type=Path, default=DEFAULT_SHARED)
    ap.add_argument("--fit", action="store_true", help="refit the model constants and print them")
    ap.add_argument("--out", type=Path, help="also write the table to this file")
    args = ap.parse_args(argv)
    flights = load_px4_flights(args.shared)
    fit = DEFAULT_PX4_FIT
    if args.fit:
        fit = fit_takeoff(flights, fit_constants(flights, fit))
        print(fit)
    text = (table(rows_for(flights, fit)) + "\n" + takeoff_table(flights, fit) + "\n\n"
            + first_leg_table(flights, fit))
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
