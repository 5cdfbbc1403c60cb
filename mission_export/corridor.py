"""Missions whose flown track stays on the planned path: the spline mission shaped by the flight the navigation
model predicts for it.

ArduCopter flies a run of NAV_SPLINE_WAYPOINTs along Hermite curves whose tangent at a waypoint is the vector
from the previous to the next waypoint (:mod:`ebtas_mav.vehicle.navigation`, ``Navigator._curve``): where the
mission turns sharply between long pieces, the curve swings tens of metres — on fig7 up to 150 m, as the model
and the SITL agree to 2 m — past the turn before it comes back.  The flown *path* of a spline run depends only on
the waypoints and their kinds, not on the speeds, so the export can shape it before any flight:
:func:`shape_path` predicts the path of every piece of the mission (the model's own curve, one call per run, no
stepping) and measures its largest distance from the leg's planned path; while a piece is off by more than
``target_m`` it

1. splits the piece and its neighbours in the same run that are longer than ``min_piece_m`` at their midpoints
   (extra spline points before and after the turn: the tangents there shrink with the pieces, and the curve
   hugs the corner; the calibration flights' corners were flown with 40 m pieces, within 4 m of the model), and
2. where all three are short already, makes the piece's end a plain NAV_WAYPOINT: the piece is flown straight
   (the model: along the chord; ArduCopter passes a plain waypoint within ~1 m), at the cost of the corner's
   speed cap.

Optionally (:data:`PLAIN_REVERSALS`, off by default: see there) a reversal is flown over plain waypoints from the
start (the turn's point and the next: the spline leaving a plain waypoint starts along the leg before it), as
ArduCopter SITL overshot the spline reversals of fig7 by 15-16 m where the model turns at the point.  (Also tried on the SITL: the last 30 m
into a reversal commanded at 3 m/s — the track 16.9 m off all the same, legs off their time by up to 17 %; only
the turn's point plain — 11.1 m, legs off by up to 11 %.)  Every stop (a waypoint with a hold, and the
last one) is a plain waypoint: a spline stop approached too fast is
passed and flown back to (the model's "overrun", up to 110 m on the recorded k16 plan).  The speeds into a turn
are the model's: a shaped corner's curvature caps the speed there, so the plan's flyable figures — flown by the
same model — state the time the slower corner costs.  The flight check (:mod:`mission_export.flyable`) measures
the deviation of the whole predicted track (``FlownLeg.max_deviation_m``).
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ebtas_mav.vehicle.navigation import spline_piece

from .timed_path import TimedPath

#: The corridor the issue states: every sample of the flown track within this of the planned path [m].
CORRIDOR_M = 10.0
#: The shaping aims at this fraction of the corridor: the rest is room for the model's error (its spline paths
#: lay within 4 m of the recorded tracks on the calibration flights).
TARGET_FRACTION = 0.6
#: Pieces at most this long are not split further [m] (twice the target of the default corridor).
MIN_PIECE_M = 12.0
#: With :data:`PLAIN_REVERSALS`, a turn at least this sharp [deg] (a reversal) is flown over plain waypoints, the
#: turn's and the next one: ArduCopter SITL passed the spline reversals of fig7 (180 deg) 15-16 m straight on
#: where the model turns at the point.
REVERSAL_DEG = 175.0
#: Off by default: the model times a plain waypoint inside a spline run 5-14 % slower than ArduCopter SITL flies
#: it (it brakes for it at the spline's gentler limits, the SITL brakes late and hard), and a leg flown that much
#: faster than stated loses data: on random-k28 two legs were "data late".  Measured on the SITL (fig7): every
#: turn from 150 deg plain, the track within 8.2 m of the planned path but 9 of 22 legs 5-11 % off their stated
#: time; from 175 deg, 12.7 m and 5 legs (up to 19 %); none plain, 16.1 m and 1 leg (-5.8 %).
PLAIN_REVERSALS = False
#: Rounds of the shaping (each splits or straightens at least one piece, or ends it).
MAX_ROUNDS = 200


def polyline_distance(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Horizontal distance of each point (m, 2) from the polyline ``path`` (n, 2) [m] (shapely/GEOS)."""
    import shapely

    p = np.asarray(points, float).reshape(-1, 2)
    q = np.asarray(path, float).reshape(-1, 2)
    if len(q) == 1:
        return np.hypot(*(p - q[0]).T)
    return shapely.distance(shapely.points(p), shapely.linestrings(q))


def stops(path: TimedPath) -> np.ndarray:
    """Per vertex: whether the vehicle stops there (a hold, or the last vertex; the first is where it starts)."""
    out = path.hold_s > 0
    out[-1] = True
    return out


_NAV = None


def _navigator():
    global _NAV
    if _NAV is None:
        from ebtas_mav.vehicle.navigation import Navigator
        from ebtas_mav.vehicle import VehicleProfile

        _NAV = Navigator([], VehicleProfile(), (0.0, 0.0, 0.0))   # its curve depends on the fit only
    return _NAV


@lru_cache(maxsize=65536)
def _piece_curve(window: tuple[float, ...], spline: tuple[bool, ...], index: int) -> np.ndarray:
    """The model's curve of piece ``index`` of the run stretch ``window`` (flattened points) whose legs are
    ``spline``: a piece's curve depends only on its two points, the one before and the one after, and the kinds
    of their legs, so a window of at most four points gives it exactly: the model's own
    :func:`~ebtas_mav.vehicle.navigation.spline_piece`, as ``Navigator._curve`` builds its path of them
    (``tests/mission_export/test_corridor.py`` checks the two agree)."""
    points = np.asarray(window, float).reshape(-1, 2)
    flags = spline
    j = index
    p0, p1 = points[j], points[j + 1]
    chord = float(np.hypot(*(p1 - p0)))
    if not flags[j] or chord <= 0:
        return points[j:j + 2].copy()
    fit = _navigator().fit
    return spline_piece(points, flags, j, fit.spline_tangent_gain, fit.spline_tangent_scale)


def _piece_keys(path: TimedPath, plain: np.ndarray) -> list[tuple]:
    """Per piece of ``path``: the arguments of :func:`_piece_curve` that give its curve — the piece's run
    neighbourhood (the point before it and the one after it, where they are in the same run), their legs' kinds
    and the piece's index in it."""
    is_stop = stops(path)
    spline_end = ~np.asarray(plain, bool)       # the piece ending at vertex v is a spline leg
    xy = path.xy.tolist()
    out = []
    start = 0                                   # the current run's first vertex
    for k in range(len(xy) - 1):
        lo = max(start, k - 1)
        hi = k + 1 if is_stop[k + 1] else min(k + 2, len(xy) - 1)
        window = tuple(c for v in xy[lo:hi + 1] for c in v)
        out.append((window, tuple(bool(f) for f in spline_end[lo + 1:hi + 1]), k - lo))
        if is_stop[k + 1]:
            start = k + 1
    return out


def piece_paths(path: TimedPath, plain: np.ndarray) -> list[np.ndarray]:
    """The model's flown path of every piece of ``path`` (vertex k -> k+1) as a dense polyline, with ``plain[k]``
    saying vertex k is a plain waypoint (else a spline waypoint).  Each run from a stop to the next is one curve
    of the model (``Navigator._curve``, the tangents of the run's waypoints), as the vehicle flies it; each piece
    is computed from its neighbourhood in the run (:func:`_piece_curve`, cached)."""
    return [_piece_curve(*key) for key in _piece_keys(path, plain)]


@lru_cache(maxsize=65536)
def _piece_deviation(window, spline, index, leg: bytes, within_m: float) -> float:
    return _leg_distance(_piece_curve(window, spline, index), np.frombuffer(leg).reshape(-1, 2), within_m)


def piece_deviations(path: TimedPath, plain: np.ndarray, planned_legs: list[np.ndarray],
                     within_m: float = math.inf) -> np.ndarray:
    """Per piece: the largest distance of its predicted path (:func:`piece_paths`) from its leg's planned path
    (exact up to ``within_m``, see :func:`_leg_distance`; cached per piece)."""
    legs = [np.ascontiguousarray(leg, float).tobytes() for leg in planned_legs]
    return np.array([_piece_deviation(*key, legs[int(path.leg_index[k])], within_m)
                     for k, key in enumerate(_piece_keys(path, plain))])


def _leg_distance(points: np.ndarray, planned: np.ndarray, within_m: float) -> float:
    """Largest distance of ``points`` from the polyline ``planned``, exact where it is at most ``within_m`` (only
    the planned segments near the points are looked at; beyond it the result may be larger than the truth)."""
    lo, hi = points.min(axis=0) - within_m, points.max(axis=0) + within_m
    a, b = planned[:-1], planned[1:]
    near = ~((np.maximum(a, b) < lo).any(axis=1) | (np.minimum(a, b) > hi).any(axis=1))
    if len(planned) < 2 or not math.isfinite(within_m) or not near.any():
        return float(polyline_distance(points, planned).max())
    idx = np.flatnonzero(near)
    seg = np.vstack([a[idx], b[idx][-1:]]) if np.all(np.diff(idx) == 1) else None
    if seg is not None:
        return float(polyline_distance(points, seg).max())
    d = np.full(len(points), np.inf)
    for i in idx:
        d = np.minimum(d, polyline_distance(points, planned[i:i + 2]))
    return float(d.max())


def turn_angles_deg(xy: np.ndarray) -> np.ndarray:
    """Per vertex of a polyline the turn of the path there [deg] (0 at the ends and straight on, 180 a reversal)."""
    out = np.zeros(len(xy))
    if len(xy) < 3:
        return out
    d = np.diff(np.asarray(xy, float), axis=0)
    n = np.hypot(*d.T)
    cos = np.einsum("ij,ij->i", d[:-1], d[1:]) / np.maximum(n[:-1] * n[1:], 1e-12)
    out[1:-1] = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return out


#: Where a piece is split: its midpoint, else the first of these fractions that keeps the shape point clear of
#: every cruise point (``avoid``).
SPLIT_FRACTIONS = (0.5, 0.35, 0.65, 0.25, 0.75)


def _split_fraction(a: np.ndarray, b: np.ndarray, avoid: np.ndarray | None, clear_m: float) -> float:
    """The fraction of the piece ``a -> b`` to split it at: a shape point within ``clear_m`` of a cruise point
    would be taken for a visit of it (a vehicle, or the mock, reaching a waypoint there is at that point)."""
    if avoid is None or not len(avoid):
        return 0.5
    for f in SPLIT_FRACTIONS:
        p = a + f * (b - a)
        if np.hypot(avoid[:, 0] - p[0], avoid[:, 1] - p[1]).min() > clear_m:
            return f
    return 0.5


def split_pieces(path: TimedPath, pieces, plain: np.ndarray, avoid: np.ndarray | None = None,
                 clear_m: float = 0.0) -> tuple[TimedPath, np.ndarray]:
    """``path`` with each of ``pieces`` split at its midpoint (a shape point flown at the piece's speed, taking
    its share of the time), or off it where the midpoint lies within ``clear_m`` of a cruise point of ``avoid``
    (:func:`_split_fraction`), and ``plain`` extended so (the new point is a spline waypoint)."""
    pieces = sorted(set(int(k) for k in pieces))
    if not pieces:
        return path, plain
    xy, hold, dur, speed, nodes, planned, legs = (list(path.xy), list(path.hold_s), list(path.durations_s),
                                                  list(path.speed_mps), list(path.node_ids),
                                                  list(path.planned_arrival_s), list(path.leg_index))
    flags = list(plain)
    for k in reversed(pieces):
        a, b = np.asarray(xy[k], float), np.asarray(xy[k + 1], float)
        f = _split_fraction(a, b, avoid, clear_m)
        mid = 0.5 * (a + b) if f == 0.5 else a + f * (b - a)
        xy.insert(k + 1, mid)
        hold.insert(k + 1, 0.0)
        nodes.insert(k + 1, None)
        planned.insert(k + 1, 0.5 * (planned[k] + planned[k + 1]) if f == 0.5
                       else planned[k] + f * (planned[k + 1] - planned[k]))
        flags.insert(k + 1, False)
        dur[k:k + 1] = [f * dur[k], (1.0 - f) * dur[k]]
        speed.insert(k, speed[k])
        legs.insert(k, legs[k])
    return (TimedPath(np.array(xy, float), np.array(hold, float), np.array(dur, float), np.array(speed, float),
                      tuple(nodes), np.array(planned, float), np.array(legs, dtype=int)),
            np.array(flags, bool))


def shape_path(path: TimedPath, planned_legs: list[np.ndarray], target_m: float,
               min_piece_m: float = MIN_PIECE_M, max_rounds: int = MAX_ROUNDS, avoid: np.ndarray | None = None,
               clear_m: float = 0.0) -> tuple[TimedPath, np.ndarray, dict]:
    """The mission path and which vertices are plain waypoints so that every piece's predicted path lies within
    ``target_m`` of its leg's planned path (``planned_legs[leg]``, the plan's waypoints); see the module
    docstring.  Returns the path, the per-vertex plain flags and a summary (``before_m``/``after_m``: the largest
    predicted deviation before and after, exact up to ``max(2 target, 20 m)`` (beyond, at least that), ``split``/``plain``: how many points were added / made plain,
    ``rounds``).  ``avoid``, ``clear_m``: no shape point within ``clear_m`` of these cruise points where a split
    can help it (:func:`split_pieces`)."""
    plain = stops(path).copy()
    plain[0] = False
    turns = turn_angles_deg(path.xy)
    if PLAIN_REVERSALS:
        for v in np.flatnonzero(turns >= REVERSAL_DEG):
            if not stops(path)[v]:
                plain[v] = plain[v + 1] = True
    within = max(2.0 * target_m, 20.0)
    before = None
    split = straightened = 0
    rounds = 0
    for rounds in range(1, max_rounds + 1):
        dev = piece_deviations(path, plain, planned_legs, within)
        if before is None:
            before = float(dev.max()) if len(dev) else 0.0
        bad = np.flatnonzero(dev > target_m)
        if not len(bad):
            break
        lengths = path.lengths_m
        is_stop = stops(path)
        to_split: set[int] = set()
        to_plain: set[int] = set()
        for k in bad:
            near = [j for j in (k - 1, k, k + 1) if 0 <= j < len(lengths)
                    and not (j < k and is_stop[j + 1]) and not (j > k and is_stop[k + 1])]   # the same run
            long = [j for j in near if lengths[j] > min_piece_m]
            if long:
                to_split.update(long)
            elif not plain[k + 1]:
                to_plain.add(k + 1)
        if not to_split and not to_plain:
            break   # straight pieces off by more than the target: the simplification's own tolerance
        for v in to_plain:
            plain[v] = True
        straightened += len(to_plain)
        split += len(to_split)
        path, plain = split_pieces(path, to_split, plain, avoid, clear_m)
    dev = piece_deviations(path, plain, planned_legs, within)
    return path, plain, {"before_m": before or 0.0, "after_m": float(dev.max()) if len(dev) else 0.0,
                         "split": split, "plain": int(straightened), "rounds": rounds}
