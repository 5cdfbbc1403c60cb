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

Every stop (a waypoint with a hold, and the last one) is a plain waypoint: a spline stop approached too fast is
passed and flown back to (the model's "overrun", up to 110 m on the recorded k16 plan).  The speeds into a turn
are the model's: a shaped corner's curvature caps the speed there, so the plan's flyable figures — flown by the
same model — state the time the slower corner costs.  The flight check (:mod:`mission_export.flyable`) measures
the deviation of the whole predicted track (``FlownLeg.max_deviation_m``).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from .timed_path import TimedPath

#: The corridor the issue states: every sample of the flown track within this of the planned path [m].
CORRIDOR_M = 10.0
#: The shaping aims at this fraction of the corridor: the rest is room for the model's error (its spline paths
#: lay within 4 m of the recorded tracks on the calibration flights).
TARGET_FRACTION = 0.6
#: Pieces at most this long are not split further [m] (twice the target of the default corridor).
MIN_PIECE_M = 12.0
#: Rounds of the shaping (each splits or straightens at least one piece, or ends it).
MAX_ROUNDS = 200


def polyline_distance(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Horizontal distance of each point (m, 2) from the polyline ``path`` (n, 2) [m]."""
    p = np.asarray(points, float).reshape(-1, 2)
    q = np.asarray(path, float).reshape(-1, 2)
    if len(q) == 1:
        return np.hypot(*(p - q[0]).T)
    a, b = q[:-1], q[1:]
    ab = b - a
    len2 = np.maximum((ab ** 2).sum(axis=1), 1e-12)
    out = np.full(len(p), np.inf)
    for lo in range(0, len(a), 256):  # bounded memory on long paths
        aa, bb, l2 = a[lo:lo + 256], ab[lo:lo + 256], len2[lo:lo + 256]
        ap = p[:, None, :] - aa[None, :, :]
        u = np.clip((ap * bb[None]).sum(axis=2) / l2[None], 0.0, 1.0)
        closest = aa[None] + u[..., None] * bb[None]
        out = np.minimum(out, np.hypot(*(p[:, None, :] - closest).transpose(2, 0, 1)).min(axis=1))
    return out


def stops(path: TimedPath) -> np.ndarray:
    """Per vertex: whether the vehicle stops there (a hold, or the last vertex; the first is where it starts)."""
    out = path.hold_s > 0
    out[-1] = True
    return out


def piece_paths(path: TimedPath, plain: np.ndarray, profile=None) -> list[np.ndarray]:
    """The model's flown path of every piece of ``path`` (vertex k -> k+1) as a dense polyline, with ``plain[k]``
    saying vertex k is a plain waypoint (else a spline waypoint).  Each run from a stop to the next is one curve
    of the model (``Navigator._curve``, the tangents of the run's waypoints), as the vehicle flies it."""
    from ebtas_mav.vehicle import VehicleProfile
    from ebtas_mav.vehicle.navigation import Navigator

    nav = Navigator([], profile or VehicleProfile(), (0.0, 0.0, 0.0))
    is_stop = stops(path)
    out: list[np.ndarray] = []
    start = 0
    for end in range(1, len(path.xy)):
        if not is_stop[end]:
            continue
        points = path.xy[start:end + 1]
        spline = ~np.asarray(plain[start + 1:end + 1], bool)
        if spline.any():
            xy, s, s_points = nav._curve(points, spline, nav.fit.spline_tangent_gain)
            for j in range(len(points) - 1):
                sel = (s >= s_points[j] - 1e-9) & (s <= s_points[j + 1] + 1e-9)
                out.append(np.vstack([points[j], xy[sel], points[j + 1]]))
        else:
            out.extend(points[j:j + 2].copy() for j in range(len(points) - 1))
        start = end
    return out


def piece_deviations(path: TimedPath, plain: np.ndarray, planned_legs: list[np.ndarray], profile=None) -> np.ndarray:
    """Per piece: the largest distance of its predicted path (:func:`piece_paths`) from its leg's planned path."""
    paths = piece_paths(path, plain, profile)
    return np.array([float(polyline_distance(p, planned_legs[int(path.leg_index[k])]).max())
                     for k, p in enumerate(paths)])


def split_pieces(path: TimedPath, pieces, plain: np.ndarray) -> tuple[TimedPath, np.ndarray]:
    """``path`` with each of ``pieces`` split at its midpoint (a shape point flown at the piece's speed, taking
    half its time), and ``plain`` extended so (the new point is a spline waypoint)."""
    pieces = sorted(set(int(k) for k in pieces))
    if not pieces:
        return path, plain
    xy, hold, dur, speed, nodes, planned, legs = (list(path.xy), list(path.hold_s), list(path.durations_s),
                                                  list(path.speed_mps), list(path.node_ids),
                                                  list(path.planned_arrival_s), list(path.leg_index))
    flags = list(plain)
    for k in reversed(pieces):
        mid = 0.5 * (np.asarray(xy[k]) + np.asarray(xy[k + 1]))
        xy.insert(k + 1, mid)
        hold.insert(k + 1, 0.0)
        nodes.insert(k + 1, None)
        planned.insert(k + 1, 0.5 * (planned[k] + planned[k + 1]))
        flags.insert(k + 1, False)
        half = 0.5 * dur[k]
        dur[k:k + 1] = [half, half]
        speed.insert(k, speed[k])
        legs.insert(k, legs[k])
    return (TimedPath(np.array(xy, float), np.array(hold, float), np.array(dur, float), np.array(speed, float),
                      tuple(nodes), np.array(planned, float), np.array(legs, dtype=int)),
            np.array(flags, bool))


def shape_path(path: TimedPath, planned_legs: list[np.ndarray], target_m: float, profile=None,
               min_piece_m: float = MIN_PIECE_M, max_rounds: int = MAX_ROUNDS
               ) -> tuple[TimedPath, np.ndarray, dict]:
    """The mission path and which vertices are plain waypoints so that every piece's predicted path lies within
    ``target_m`` of its leg's planned path (``planned_legs[leg]``, the plan's waypoints); see the module
    docstring.  Returns the path, the per-vertex plain flags and a summary (``before_m``/``after_m``: the largest
    predicted deviation before and after, ``split``/``plain``: how many points were added / made plain,
    ``rounds``)."""
    plain = stops(path).copy()
    plain[0] = False
    before = None
    split = straightened = 0
    rounds = 0
    for rounds in range(1, max_rounds + 1):
        dev = piece_deviations(path, plain, planned_legs, profile)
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
        path, plain = split_pieces(path, to_split, plain)
    dev = piece_deviations(path, plain, planned_legs, profile)
    return path, plain, {"before_m": before or 0.0, "after_m": float(dev.max()) if len(dev) else 0.0,
                         "split": split, "plain": int(straightened), "rounds": rounds}
