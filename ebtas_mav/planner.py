"""The fleet planner (problem P0): assign -> order -> optimise every leg -> totals and objective.

``plan_fleet`` composes the three stages of the paper (Section III):

1. **Assignment** with a registered strategy (:mod:`ebtas_mav.assignment`).
2. **Visit order** per UAV, the hybrid time-energy open TSP (:mod:`ebtas_mav.routing`, P2).
3. **Trajectory** of every leg by SCA (joint blocks; BCD as an option; :mod:`ebtas_mav.trajectory`, P3), legs
   solved in parallel through a :class:`concurrent.futures.Executor` (a process pool by default).

The paper says the two steps are iterated.  For the ``ebtas`` strategy the planner runs an **outer loop**
(:func:`_outer_loop`):

* every distinct EBTAS restart is a candidate; each is improved by moving single cruise points between UAVs
  while that lowers P0 under a fast leg-cost estimate (straight flight at the fastest speed that still processes
  the leg's data, :func:`ebtas_mav.routing.straight_leg_estimate`), respecting ``c_max``;
* the best candidates by estimated P0 (``candidates_planned``) are planned for real (every leg optimised) and
  scored by their planned P0 — with them the best-P1 assignment as it is, whenever its estimate is within
  ``plain_slack`` of theirs, so that the loop does not end worse than EBTAS without it; they are planned best
  estimate first, and a later one is skipped when the estimate calibrated on the legs already solved puts it
  more than ``candidate_slack`` behind the best planned P0 (its legs would be solved for nothing);
* from the best planned candidate, the ``moves_per_round`` best single-point moves are proposed again, now with
  the estimate calibrated by what the solved legs cost (legs already solved use their true cost); their legs are
  solved in one batch, and the move with the lowest fully planned P0 is kept if it improves P0; the loop stops
  when P0 stops improving or after ``max_rounds``.

Legs are cached by their full inputs (ends, data, hover): a leg is never solved twice in one planning run.
"""
from __future__ import annotations

import math
import os
import time
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from .params import SystemParams
from .plan import FleetPlan, SegmentPlan, UavPlan, p0_objective
from .scenario import Scenario, Uav

ProgressFn = Callable[[str, int, int], None]


@dataclass(frozen=True)
class PlannerOptions:
    """Knobs of :func:`plan_fleet` (the physics lives in ``SystemParams``)."""

    outer_loop: bool = True          #: run the assignment/trajectory outer loop (ebtas strategy only)
    candidates_planned: int = 2      #: best EBTAS candidates (by estimated P0) planned in full, scored by planned P0
    #: plan the plain best-P1 assignment too when its estimated P0 is within this fraction of the best candidate's
    #: (default: always — its solved legs also calibrate the estimate the refinement rounds use; on the 4-UAV
    #: paper scenario 0.03 skipped it and ended 0.9 % higher in P0)
    plain_slack: float = float("inf")
    #: a candidate after the first is planned only if its estimated P0, calibrated on the legs solved so far, is
    #: within this fraction of the best planned P0 (``inf``: plan every candidate; docs/DECISIONS.md, "Planner")
    candidate_slack: float = 0.005
    #: outer-loop refinement rounds on the planned P0 (the loop stops earlier at a round that improves nothing),
    #: and the most promising single-point moves tried per round (docs/DECISIONS.md, "Planner")
    max_rounds: int = 10
    moves_per_round: int = 4
    trajectory_options: object | None = None   #: passed to ``optimise_segment``
    #: each leg is planned to process ``(1 + data_margin) * Q``, so that a real flight — which cuts corners at
    #: waypoints, accelerates, and schedules its offload greedily without knowing the plan — still clears the
    #: data before the next point.  The plan keeps ``q_bits = Q``; 0 plans exactly to the paper's constraint.
    data_margin: float = 0.05


# --------------------------------------------------------------------------------------------- legs
@dataclass(frozen=True)
class LegTask:
    from_id: str
    to_id: str
    a_xy: tuple[float, float]
    b_xy: tuple[float, float]
    q_bits: float
    hover_s: float


def _solve_leg(task: LegTask, gbs_xy: np.ndarray, params: SystemParams, trajectory_options,
               data_margin: float = 0.0, no_fly=None) -> object:
    from .trajectory import optimise_segment

    return optimise_segment(np.array(task.a_xy), np.array(task.b_xy), task.q_bits * (1.0 + data_margin), gbs_xy,
                            params, from_id=task.from_id, to_id=task.to_id, options=trajectory_options,
                            no_fly=no_fly)


class LegSolver:
    """Solves legs through an executor and caches them by ``(from, to)`` so that no leg is solved twice."""

    def __init__(self, scenario: Scenario, executor: Executor | None, trajectory_options=None,
                 progress: ProgressFn | None = None, data_margin: float = 0.0):
        if not (0.0 <= data_margin < 1.0) or not np.isfinite(data_margin):
            from .errors import ScenarioError

            raise ScenarioError(f"data margin must be within [0, 1), got {data_margin!r}")
        self.data_margin = float(data_margin)
        self.scenario = scenario
        self.executor = executor
        self.trajectory_options = trajectory_options
        self.progress = progress
        self.cache: dict[LegTask, object] = {}
        self.solve_time_s = 0.0

    def task(self, uav: Uav, a: str, b: str) -> LegTask:
        s = self.scenario
        q = 0.0 if a == uav.start_id else float(s.point(a).q_bits)
        hover = 0.0 if a == uav.start_id else float(s.point(a).hover_s)
        return LegTask(a, b, tuple(s.node_xy(uav, a)), tuple(s.node_xy(uav, b)), q, hover)

    def solve(self, tasks: Iterable[LegTask]) -> None:
        todo = {t: t for t in tasks if t not in self.cache}
        if not todo:
            return
        start = time.perf_counter()
        s = self.scenario
        items = list(todo.items())
        if self.executor is None:
            for n, (key, t) in enumerate(items, 1):
                self.cache[key] = _solve_leg(t, s.gbs_xy, s.params, self.trajectory_options, self.data_margin,
                                             s.no_fly_map)
                if self.progress:
                    self.progress("legs", n, len(items))
        else:
            # longest first, so that no worker is left with a long leg at the end of the batch (legs without
            # data are straight lines, solved at once); results are collected in the given order
            longest_first = sorted(items, key=lambda kt: (kt[1].q_bits > 0, math.dist(kt[1].a_xy, kt[1].b_xy)),
                                   reverse=True)
            futures = {key: self.executor.submit(_solve_leg, t, s.gbs_xy, s.params, self.trajectory_options,
                                                 self.data_margin, s.no_fly_map)
                       for key, t in longest_first}
            for n, (key, _) in enumerate(items, 1):
                self.cache[key] = futures[key].result()
                if self.progress:
                    self.progress("legs", n, len(items))
        self.solve_time_s += time.perf_counter() - start

    def solved(self, uav: Uav, a: str, b: str):
        """The solved leg ``a -> b`` of ``uav`` (its own start/end positions), or ``None``."""
        return self.cache.get(self.task(uav, a, b))


# --------------------------------------------------------------------------------------------- totals
def _segment_plan(seg, task: LegTask, scenario: Scenario) -> SegmentPlan:
    from .physics.propulsion import hover_power

    params = scenario.params
    hover_j = hover_power(params) * task.hover_s
    breakdown = {"flight": float(seg.energy_flight_j), "transmission": float(seg.energy_transmission_j),
                 "computing": float(seg.energy_computing_j), "hover": float(hover_j)}
    gbs_idx = np.asarray(seg.gbs_indices, dtype=int).reshape(-1)
    airtime = np.asarray(seg.airtime, dtype=float).reshape(len(seg.durations), len(gbs_idx))
    offl = np.asarray(seg.bits_offloaded, dtype=float).reshape(len(seg.durations), -1)
    return SegmentPlan(
        from_id=task.from_id, to_id=task.to_id, q_bits=float(task.q_bits), processed_bits=float(seg.processed_bits),
        hover_s=float(task.hover_s), duration_s=float(np.sum(seg.durations)),
        energy_j=float(sum(breakdown.values())), energy_breakdown_j=breakdown,
        waypoints=np.asarray(seg.waypoints, dtype=float), durations=np.asarray(seg.durations, dtype=float),
        bits_onboard=np.asarray(seg.bits_onboard, dtype=float).reshape(-1), bits_offloaded=offl.sum(axis=1),
        airtime_s=airtime, gbs_ids=tuple(scenario.gbs[int(i)].id for i in gbs_idx))


def uav_plan(scenario: Scenario, uav: Uav, route: Sequence[str], legs: LegSolver) -> UavPlan:
    """Sum the solved legs of one route into a :class:`UavPlan` (T_i, E_i and its split, distances, bits)."""
    segments = []
    for a, b in zip(route[:-1], route[1:]):
        task = legs.task(uav, a, b)
        segments.append(_segment_plan(legs.cache[task], task, scenario))
    breakdown = {k: float(sum(s.energy_breakdown_j.get(k, 0.0) for s in segments))
                 for k in ("flight", "transmission", "computing", "hover")}
    straight = float(sum(np.linalg.norm(s.waypoints[-1] - s.waypoints[0]) for s in segments))
    return UavPlan(
        id=uav.id, route=tuple(route), segments=tuple(segments),
        time_s=float(sum(s.duration_s + s.hover_s for s in segments)),
        energy_j=float(sum(s.energy_j for s in segments)), energy_breakdown_j=breakdown,
        distance_m=float(sum(s.distance_m for s in segments)), straight_distance_m=straight,
        bits_onboard=float(sum(s.bits_onboard.sum() for s in segments)),
        bits_offloaded=float(sum(s.processed_bits - s.bits_onboard.sum() for s in segments)))


# --------------------------------------------------------------------------------------------- estimate
class LegEstimator:
    """Fast leg costs (energy [J], time [s]) as matrices over ``[start, cruise points..., end]`` of a UAV.

    The base matrices come from one vectorised straight-flight estimate of every leg
    (:func:`ebtas_mav.routing.estimate.estimate_straight_legs`, hover at the leg's first point included), computed
    once per start/end pair.  With ``legs`` (a :class:`LegSolver`), :meth:`calibrate` scales them by the ratio of
    true to estimated cost over every solved leg, and solved legs use their true cost.
    """

    def __init__(self, scenario: Scenario, legs: LegSolver | None = None):
        self.scenario = scenario
        self.legs = legs
        self._base: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self._straight_time: dict[tuple, np.ndarray] = {}
        self._index: dict[tuple, dict[str, int]] = {}
        self._current: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self._orders: dict[tuple, tuple[str, ...]] = {}     # visit orders already solved (uncalibrated weights)
        self._raw: dict[LegTask, tuple[float, float]] = {}  # straight-flight estimate of each solved leg
        self.energy_ratio = 1.0
        self.time_ratio = 1.0

    def with_solved_legs(self, legs: LegSolver) -> "LegEstimator":
        """An estimator over the same base matrices (not recomputed) that calibrates to and uses ``legs``."""
        other = LegEstimator(self.scenario, legs)
        other._base, other._straight_time, other._index = self._base, self._straight_time, self._index
        other._orders, other._raw = self._orders, self._raw
        return other

    @staticmethod
    def _key(uav: Uav) -> tuple:
        return (uav.start_id, uav.end_id, tuple(uav.start), tuple(uav.end))

    def index(self, uav: Uav) -> dict[str, int]:
        """Matrix row of each route node of ``uav``."""
        key = self._key(uav)
        if key not in self._index:
            s = self.scenario
            self._index[key] = {uav.start_id: 0, **{pid: i + 1 for i, pid in enumerate(s.point_ids)},
                                uav.end_id: s.n_points + 1}
        return self._index[key]

    def _base_matrices(self, uav: Uav) -> tuple[np.ndarray, np.ndarray]:
        key = self._key(uav)
        if key not in self._base:
            from .physics.propulsion import hover_power
            from .routing.estimate import estimate_straight_legs

            s = self.scenario
            xy = np.vstack([np.array(uav.start, float), s.point_xy, np.array(uav.end, float)])
            q = np.concatenate([[0.0], s.q_bits, [0.0]])
            hover = np.concatenate([[0.0], [p.hover_s for p in s.cruise_points], [0.0]])
            legs = estimate_straight_legs(xy[:, None, :], xy[None, :, :], q[:, None], s.gbs_xy, s.params,
                                          no_fly=s.no_fly_map)
            energy = np.asarray(legs.energy_j, float) + hover_power(s.params) * hover[:, None]
            self._base[key] = (energy, np.asarray(legs.time_s, float) + hover[:, None])
            self._straight_time[key] = np.asarray(legs.time_s, float)
        return self._base[key]

    def route_weights(self, uav: Uav, point_ids: Sequence[str]) -> np.ndarray:
        """The visit-order weights ``W`` over ``(start, point_ids..., end)`` from the base matrices: ``W =
        P(v_ref) max(L / v_ref, Q / rbar)`` is the reference power times the straight-leg time
        (:mod:`ebtas_mav.routing.weights`), so the matrix is a sub-matrix here, not a new integration."""
        from .routing.weights import weights_from_leg_times

        self._base_matrices(uav)
        idx = self.index(uav)
        rows = np.array([0] + [idx[pid] for pid in point_ids] + [self.scenario.n_points + 1])
        return weights_from_leg_times(self._straight_time[self._key(uav)][np.ix_(rows, rows)], self.scenario.params)

    def order(self, uav: Uav, point_ids: Sequence[str]) -> tuple[str, ...]:
        """The visit order (P2) of ``point_ids`` for ``uav``, as route nodes, with :meth:`route_weights`."""
        from .routing import order_points

        ids = list(point_ids)
        key = (self._key(uav), uav.id, tuple(ids))     # the weights depend on the points and ends only
        if key not in self._orders:
            route = order_points(self.scenario, uav, ids, weights=self.route_weights(uav, ids))
            self._orders[key] = tuple(route.nodes)
        return self._orders[key]

    def matrices(self, uav: Uav) -> tuple[np.ndarray, np.ndarray]:
        """``(E, T)``: the estimated (calibrated, solved where known) cost of every leg ``i -> j`` of ``uav``."""
        key = self._key(uav)
        if key not in self._current:
            e, t = self._base_matrices(uav)
            e, t = e * self.energy_ratio, t * self.time_ratio
            if self.legs is not None:
                from .physics.propulsion import hover_power

                e, t = e.copy(), t.copy()
                idx = self.index(uav)
                p_hover = hover_power(self.scenario.params)
                for task, seg in self.legs.cache.items():
                    if task.from_id not in idx or task.to_id not in idx:
                        continue
                    if task != self.legs.task(uav, task.from_id, task.to_id):  # another UAV's start or end
                        continue
                    i, j = idx[task.from_id], idx[task.to_id]
                    e[i, j] = float(seg.energy_j) + p_hover * task.hover_s
                    t[i, j] = float(np.sum(seg.durations)) + task.hover_s
            self._current[key] = (e, t)
        return self._current[key]

    def calibrate(self) -> None:
        """Fit the ratio true/estimated cost over every solved leg (used for legs not solved yet)."""
        if self.legs is None or not self.legs.cache:
            return
        from .routing import straight_leg_estimate

        s = self.scenario
        est_e = est_t = true_e = true_t = 0.0
        new = [task for task in self.legs.cache if task not in self._raw]
        if new:                     # the straight-flight estimate of every newly solved leg, in one vectorised call
            raw = straight_leg_estimate(np.array([t.a_xy for t in new]), np.array([t.b_xy for t in new]),
                                        np.array([t.q_bits for t in new]), s.gbs_xy, s.params, no_fly=s.no_fly_map)
            for k, task in enumerate(new):
                self._raw[task] = (float(raw.energy_j[k]), float(raw.time_s[k]))
        for task, seg in self.legs.cache.items():
            est_e += self._raw[task][0]
            est_t += self._raw[task][1]
            true_e += float(seg.energy_j)
            true_t += float(np.sum(seg.durations))
        if est_e > 0 and est_t > 0:
            self.energy_ratio, self.time_ratio = true_e / est_e, true_t / est_t
        self._current.clear()

    def route(self, uav: Uav, route: Sequence[str]) -> tuple[float, float]:
        """Estimated ``(E_i, T_i)`` of a route."""
        e, t = self.matrices(uav)
        idx = self.index(uav)
        r = np.array([idx[n] for n in route])
        return float(e[r[:-1], r[1:]].sum()), float(t[r[:-1], r[1:]].sum())


def _p0_of_routes(scenario: Scenario, est: LegEstimator, routes: Mapping[str, Sequence[str]]) -> float:
    costs = [est.route(scenario.uav(uid), r) for uid, r in routes.items()]
    return p0_objective([c[1] for c in costs], [c[0] for c in costs], scenario.params)


def _order(scenario: Scenario, groups: Mapping[str, Sequence[str]],
           est: LegEstimator | None = None) -> dict[str, tuple[str, ...]]:
    """Every UAV's visit order (P2); with ``est``, the weights come from its leg matrices."""
    from .routing import order_points

    if est is not None:
        return {u.id: est.order(u, groups[u.id]) for u in scenario.uavs}
    return {u.id: tuple(order_points(scenario, u, list(groups[u.id])).nodes) for u in scenario.uavs}


def _single_point_moves(scenario: Scenario, est: LegEstimator, routes: dict[str, tuple[str, ...]],
                        limit: int | None = None, deltas: dict | None = None
                        ) -> list[tuple[float, dict[str, tuple[str, ...]]]]:
    """Every move of one cruise point from one UAV to another that lowers the estimated P0, best first.

    A move removes the point from its route and inserts it where it raises the destination's estimated
    ``E + lambda T`` least; ``c_max`` is respected and every UAV keeps at least one point.  Vectorised over all
    points of a source route and all insertion positions of a destination route, with P0 from per-route totals
    (P0 = ``sum E + phi T + lambda |T - T_avg|``).  ``deltas``: a dict kept by the caller across calls with the
    same estimator; the removal and insertion costs of a (source, destination) pair depend on those two routes
    only, so they are reused while both routes are unchanged (the local search changes two routes a step).
    """
    p = scenario.params
    uids = list(routes)
    uavs = {u: scenario.uav(u) for u in uids}
    mats = {u: est.matrices(uavs[u]) for u in uids}
    rows = {u: np.array([est.index(uavs[u])[n] for n in routes[u]]) for u in uids}
    tot_e = np.array([mats[u][0][rows[u][:-1], rows[u][1:]].sum() for u in uids])
    tot_t = np.array([mats[u][1][rows[u][:-1], rows[u][1:]].sum() for u in uids])

    def p0(te: np.ndarray, tt: np.ndarray) -> np.ndarray:  # one row per candidate
        balance = np.abs(tt - tt.mean(axis=1, keepdims=True))
        return (te + p.phi_time_weight * tt + p.lambda_balance * balance).sum(axis=1)

    def pair_deltas(src: str, dst: str) -> tuple[np.ndarray, ...]:
        """Per point of ``src``: its removal's change of (E, T) there, and its cheapest insertion into ``dst``."""
        r_src, r_dst = rows[src], rows[dst]
        e_src, t_src = mats[src]
        prev, pts, nxt = r_src[:-2], r_src[1:-1], r_src[2:]
        e_dst, t_dst = mats[dst]
        # the source's rows and the destination's differ only in start/end: map the moved points' rows
        pts_dst = pts if mats[dst] is mats[src] else np.array(
            [est.index(uavs[dst])[routes[src][j + 1]] for j in range(len(pts))])
        x, y = r_dst[:-1], r_dst[1:]
        ins_e = e_dst[x[:, None], pts_dst[None, :]] + e_dst[pts_dst[None, :], y[:, None]] - e_dst[x, y][:, None]
        ins_t = t_dst[x[:, None], pts_dst[None, :]] + t_dst[pts_dst[None, :], y[:, None]] - t_dst[x, y][:, None]
        best = np.argmin(ins_e + p.lambda_balance * ins_t, axis=0)     # cheapest position per point
        cols = np.arange(len(pts))
        return (e_src[prev, nxt] - e_src[prev, pts] - e_src[pts, nxt],
                t_src[prev, nxt] - t_src[prev, pts] - t_src[pts, nxt], ins_e[best, cols], ins_t[best, cols], best)

    base = p0(tot_e[None], tot_t[None])[0]
    kept = {}
    pairs = []
    for si, src in enumerate(uids):
        if len(rows[src]) <= 3:  # a UAV keeps at least one point
            continue
        for di, dst in enumerate(uids):
            if dst == src or len(rows[dst]) - 2 >= scenario.c_max:
                continue
            key = (src, dst, routes[src], routes[dst])
            d = deltas.get(key) if deltas is not None else None
            if d is None:
                d = pair_deltas(src, dst)
            kept[key] = d
            pairs.append((si, di, d))
    if deltas is not None:      # keep only the pairs of the current routes
        deltas.clear()
        deltas.update(kept)
    if not pairs:
        return []
    # P0 of every candidate move at once: one row per (pair, moved point)
    counts = [len(d[4]) for _, _, d in pairs]
    src_col = np.repeat([si for si, _, _ in pairs], counts)
    dst_col = np.repeat([di for _, di, _ in pairs], counts)
    rem_e, rem_t, add_e, add_t = (np.concatenate([d[k] for _, _, d in pairs]) for k in range(4))
    te = np.repeat(tot_e[None], len(src_col), axis=0)
    tt = np.repeat(tot_t[None], len(src_col), axis=0)
    rows_idx = np.arange(len(src_col))
    te[rows_idx, src_col] += rem_e
    tt[rows_idx, src_col] += rem_t
    te[rows_idx, dst_col] += add_e
    tt[rows_idx, dst_col] += add_t
    values = p0(te, tt)
    starts = np.concatenate([[0], np.cumsum(counts)])
    moves = []
    for k in np.flatnonzero(values < base - 1e-9):
        pair = int(np.searchsorted(starts, k, side="right")) - 1
        si, di, d = pairs[pair]
        j = int(k - starts[pair])
        src, dst, best = uids[si], uids[di], d[4]
        point = routes[src][j + 1]
        new = dict(routes)
        new[src] = routes[src][:j + 1] + routes[src][j + 2:]
        new[dst] = routes[dst][:best[j] + 1] + (point,) + routes[dst][best[j] + 1:]
        moves.append((float(values[k]), new))
    moves.sort(key=lambda m: m[0])
    return moves[:limit] if limit else moves


def _local_search(scenario: Scenario, est: LegEstimator, routes: dict[str, tuple[str, ...]],
                  max_moves: int = 200) -> dict[str, tuple[str, ...]]:
    """Greedy descent on the estimated P0 by single-point moves, re-ordering the two changed routes."""
    current = dict(routes)
    current_p0 = _p0_of_routes(scenario, est, current)
    deltas: dict = {}
    for _ in range(max_moves):
        moves = _single_point_moves(scenario, est, current, limit=1, deltas=deltas)
        if not moves:
            break
        _, new = moves[0]
        for uid in new:
            if new[uid] != current[uid]:
                new[uid] = est.order(scenario.uav(uid), new[uid][1:-1])
        p0 = _p0_of_routes(scenario, est, new)
        if p0 >= current_p0 - 1e-9:
            break
        current, current_p0 = new, p0
    return current


# --------------------------------------------------------------------------------------------- planning
@dataclass
class _Candidate:
    routes: dict[str, tuple[str, ...]]
    origin: str
    estimated_p0: float = np.inf
    planned_p0: float = np.inf
    plans: tuple[UavPlan, ...] = ()


def _plan_routes(scenario: Scenario, routes: Mapping[str, Sequence[str]], legs: LegSolver) -> tuple[UavPlan, ...]:
    tasks = [legs.task(u, a, b) for u in scenario.uavs for a, b in zip(routes[u.id][:-1], routes[u.id][1:])]
    legs.solve(tasks)
    return tuple(uav_plan(scenario, u, routes[u.id], legs) for u in scenario.uavs)


def _planned_p0(scenario: Scenario, plans: Sequence[UavPlan]) -> float:
    return p0_objective([u.time_s for u in plans], [u.energy_j for u in plans], scenario.params)


def _outer_loop(scenario: Scenario, strategy_obj, legs: LegSolver, options: PlannerOptions,
                log: list[dict]) -> _Candidate:
    est = LegEstimator(scenario, None)
    assignments = strategy_obj.assign_all(scenario) if hasattr(strategy_obj, "assign_all") \
        else [strategy_obj.assign(scenario)]
    candidates = []
    seen = set()
    for n, a in enumerate(assignments):
        routes = _local_search(scenario, est, _order(scenario, a.groups, est))
        key = tuple(sorted(tuple(sorted(r[1:-1])) for r in routes.values()))
        if key in seen:
            continue
        seen.add(key)
        c = _Candidate(routes, f"restart {n}", _p0_of_routes(scenario, est, routes))
        candidates.append(c)
    candidates.sort(key=lambda c: c.estimated_p0)
    # the plain best-P1 assignment is planned too unless the estimate already puts it clearly behind (the
    # estimate tracks the planned P0 to a few per cent with a consistent bias), so the loop does not end worse
    # than EBTAS without it
    plain_routes = _order(scenario, assignments[0].groups, est)
    plain = _Candidate(plain_routes, "best P1, no moves", _p0_of_routes(scenario, est, plain_routes))
    shortlist = candidates[:max(1, options.candidates_planned)]
    planned = [c for c in shortlist if c.routes != plain.routes]
    if not planned or plain.estimated_p0 <= (1 + options.plain_slack) * min(c.estimated_p0 for c in planned):
        planned.insert(0, plain)
    # best estimate first; each later candidate is planned only if the estimate calibrated on the legs solved so
    # far (solved legs at their true cost) puts it within candidate_slack of the best planned P0
    planned.sort(key=lambda c: c.estimated_p0)
    calibrated = est.with_solved_legs(legs)
    done: list[_Candidate] = []
    for c in planned:
        entry = {"stage": "candidate", "origin": c.origin, "estimated_p0": c.estimated_p0}
        if done:
            calibrated.calibrate()
            entry["calibrated_p0"] = _p0_of_routes(scenario, calibrated, c.routes)
            if entry["calibrated_p0"] > (1 + options.candidate_slack) * min(d.planned_p0 for d in done):
                log.append({**entry, "planned_p0": None, "skipped": True})
                continue
        c.plans = _plan_routes(scenario, c.routes, legs)
        c.planned_p0 = _planned_p0(scenario, c.plans)
        log.append({**entry, "planned_p0": c.planned_p0})
        done.append(c)
    best = min(done, key=lambda c: c.planned_p0)

    for rnd in range(options.max_rounds):
        calibrated.calibrate()
        proposals = []
        for est_p0, new in _single_point_moves(scenario, calibrated, best.routes, limit=options.moves_per_round):
            for uid in new:
                if new[uid] != best.routes[uid]:
                    new[uid] = calibrated.order(scenario.uav(uid), new[uid][1:-1])
            proposals.append((est_p0, new))
        if not proposals:
            break
        # the new legs of every proposal in one batch, so that all workers are busy
        legs.solve(legs.task(u, a, b) for _, new in proposals for u in scenario.uavs
                   for a, b in zip(new[u.id][:-1], new[u.id][1:]))
        round_best = None
        for est_p0, new in proposals:
            plans = _plan_routes(scenario, new, legs)
            p0 = _planned_p0(scenario, plans)
            accepted = p0 < best.planned_p0 - 1e-6 and (round_best is None or p0 < round_best.planned_p0)
            log.append({"stage": f"round {rnd + 1}", "estimated_p0": est_p0, "planned_p0": p0,
                        "accepted": accepted})
            if accepted:
                round_best = _Candidate(new, f"round {rnd + 1} move", est_p0, p0, plans)
        if round_best is None:
            break
        best = round_best
    return best


def default_executor(workers: int | None) -> Executor | None:
    """A process pool of ``workers`` (default: the CPU count), or ``None`` for in-process solving (1 worker)."""
    from .executors import process_pool

    n = workers if workers is not None else (os.cpu_count() or 1)
    if n <= 1:
        return None
    return process_pool(n)


def plan_fleet(scenario: Scenario, strategy: "str | object" = "ebtas", seed: int = 0, workers: int | None = None,
               executor: Executor | None = None, options: PlannerOptions | None = None,
               progress: ProgressFn | None = None, strategy_params: Mapping | None = None) -> FleetPlan:
    """Plan the fleet: assign with ``strategy``, order each UAV's points, optimise every leg, total up (P0).

    ``strategy`` is a registered name (``ebtas``, ``region``, ``shortest``, ``kmeans``) or any object with
    ``assign(scenario) -> Assignment`` (and optionally ``assign_all`` and a ``name``).

    ``executor`` (any :class:`concurrent.futures.Executor`) wins over ``workers``; with neither, a process pool
    of the CPU count is used.  The outer loop runs for ``ebtas`` unless ``options.outer_loop`` is false.
    """
    from .assignment import get_strategy

    options = options or PlannerOptions()
    started = time.perf_counter()
    if isinstance(strategy, str):
        strategy_obj = get_strategy(strategy, seed=seed, **dict(strategy_params or {}))
    else:  # any object with assign(scenario) -> Assignment (e.g. a benchmark's peer strategy)
        strategy_obj = strategy
        strategy = getattr(strategy_obj, "name", type(strategy_obj).__name__)
    own_executor = executor is None
    if own_executor:
        executor = default_executor(workers)
    log: list[dict] = []
    try:
        legs = LegSolver(scenario, executor, options.trajectory_options, progress, options.data_margin)
        if strategy == "ebtas" and options.outer_loop:
            best = _outer_loop(scenario, strategy_obj, legs, options, log)
            routes, plans = best.routes, best.plans
        else:
            assignment = strategy_obj.assign(scenario)
            routes = _order(scenario, assignment.groups)
            plans = _plan_routes(scenario, routes, legs)
    finally:
        if own_executor and executor is not None:
            executor.shutdown()
    objective = _planned_p0(scenario, plans)
    info = {"data_margin": options.data_margin, "legs_solved": len(legs.cache), "leg_solve_wall_s": round(legs.solve_time_s, 3),
            "plan_wall_s": round(time.perf_counter() - started, 3), "outer_loop": log}
    return FleetPlan(strategy=strategy, seed=seed, scenario=scenario, uavs=plans, objective=objective, info=info)
