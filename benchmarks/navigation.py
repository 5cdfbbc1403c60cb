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
import json
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ebtas_mav.vehicle import VehicleProfile  # noqa: E402
from ebtas_mav.vehicle.navigation import DEFAULT_FIT, Fit, fly_mission  # noqa: E402
from mission_export.flown import nav_items  # noqa: E402
from mission_export.qgc_wpl import read_waypoints  # noqa: E402

DEFAULT_SHARED = ROOT.parent / "shared" / "ardupilot-sitl"
#: The parameters of the calibration flights (README of ardupilot-sitl): ANGLE_MAX 60 deg, WPNAV_SPEED 20 m/s.
CALIBRATION_PROFILE = VehicleProfile(wpnav_speed_cms=2000.0, angle_max_cdeg=6000.0)


@dataclass
class Flight:
    name: str
    items: list
    reached: dict[int, float]
    track: np.ndarray   # structured: t_s, east_m, north_m, up_m, speed_mps


def load_flights(shared: Path) -> list[Flight]:
    meta = json.loads((shared / "flights.json").read_text())
    out = []
    for f in meta:
        name = f["mission"]
        items = read_waypoints(shared / "missions" / f"{name}.waypoints")
        track = np.genfromtxt(shared / "tracks" / f"{name}.csv", delimiter=",", names=True)
        out.append(Flight(name, items, {int(k): float(v) for k, v in f["reached_s"].items()}, track))
    return out


def model_flight(flight: Flight, fit: Fit = DEFAULT_FIT, profile: VehicleProfile = CALIBRATION_PROFILE,
                 dt: float = 0.05):
    """Fly the flight's mission with the model from the recorded state at AUTO (altitude and climb rate)."""
    nav, _ = nav_items(flight.items)
    tr = flight.track
    up0 = float(tr["up_m"][0])
    climb0 = float((tr["up_m"][5] - tr["up_m"][0]) / (tr["t_s"][5] - tr["t_s"][0]))
    t0 = float(tr["t_s"][0])
    track = fly_mission(nav, profile, start=(0.0, 0.0, up0), vertical_speed=climb0, fit=fit, dt=dt)
    track.reached = {k: v + t0 for k, v in track.reached.items()}
    track.t = track.t + t0
    return track


def model_time(flight: Flight, reached_model: dict[int, float], seq: int) -> float | None:
    """The model's reach time of ``seq``; a DO item (which the SITL sometimes names for the nav item before it)
    takes the time of that nav item."""
    if seq in reached_model:
        return reached_model[seq]
    earlier = [it.seq for it in flight.items if it.seq < seq and it.seq in reached_model]
    return reached_model[max(earlier)] if earlier else None


def compare(flight: Flight, reached_model: dict[int, float], t_model=None, v_model=None) -> dict:
    errs = {}
    for seq, t in flight.reached.items():
        mt = model_time(flight, reached_model, seq)
        if mt is not None:
            errs[seq] = (mt - t) / t
        else:
            errs[seq] = float("nan")
    last = max(flight.reached)
    row = {"flight": flight.name, "sitl_s": flight.reached[last], "model_s": reached_model.get(last, float("nan")),
           "worst_pct": 100 * max(errs.values(), key=lambda e: abs(e) if np.isfinite(e) else 1e9),
           "last_pct": 100 * errs[last], "n": len(errs)}
    if t_model is not None:
        tt = flight.track["t_s"]
        sel = tt <= min(t_model[-1], tt[-1])
        v = np.interp(tt[sel], t_model, v_model)
        row["speed_rms"] = float(np.sqrt(np.mean((v - flight.track["speed_mps"][sel]) ** 2)))
    return row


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
    return _least_squares(splines, fit, ["spline_accel_factor", "lateral_accel_factor", "spline_tangent_scale"],
                          False, [0.1, 0.1, 0.2], [1.5, 3.0, 3.0])


def _least_squares(flights: list[Flight], start: Fit, names: list[str], corners: bool, lo: list, hi: list) -> Fit:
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
    sol = least_squares(residuals, x0, diff_step=0.03, max_nfev=10, verbose=1, loss="soft_l1", f_scale=1.0,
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
        from benchmarks._mock_flights import mock_reach_times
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
