"""A flown or predicted track, and what the plan's flyable figures and the flight report both read off one: when
it reaches each route node, the flight energy along it, and how much of a leg's data any schedule could process
along it.  Defined once, so that a plan states its figures exactly as a flight is judged.

A track is anything :class:`TrackLike`: sample times ``t_s`` [s], east/north [m] in the scenario's frame, height
above home ``up_m`` [m], horizontal ground speed ``speed_mps`` and climb rate ``vertical_speed_mps`` [m/s], and
``position_at(t)``: :class:`Track` (a predicted flight) and ``mission_export.telemetry.FlightLog`` (a flown one).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..params import SystemParams
from ..physics.channel import best_gbs_rate, rate_per_gbs
from ..physics.propulsion import flight_power
from ..plan import FleetPlan, UavPlan

#: A node counts as reached within this horizontal distance [m].
REACH_M = 5.0
#: "At flight altitude" means a height of at least ``h_uav_m`` less this [m].
ALTITUDE_TOL_M = 0.5
#: Height [m] at or below which the vehicle is on the ground (no propulsion power counted).
GROUND_M = 0.2


class TrackLike(Protocol):
    t_s: np.ndarray
    east_m: np.ndarray
    north_m: np.ndarray
    up_m: np.ndarray
    speed_mps: np.ndarray

    @property
    def xy(self) -> np.ndarray: ...

    @property
    def vertical_speed_mps(self) -> np.ndarray: ...

    def position_at(self, t: float | np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class Track:
    """A track as samples (see the module docstring)."""

    t_s: np.ndarray
    east_m: np.ndarray
    north_m: np.ndarray
    up_m: np.ndarray
    speed_mps: np.ndarray
    climb_mps: np.ndarray

    @classmethod
    def from_flight(cls, flight, offset) -> "Track":
        """A :class:`~ebtas_mav.vehicle.navigation.FlownTrack` (metres about home) moved by ``offset`` (home's
        east/north in the scenario's frame)."""
        return cls(flight.t, flight.east + offset[0], flight.north + offset[1], flight.up, flight.speed, flight.climb)

    @property
    def xy(self) -> np.ndarray:
        return np.column_stack([self.east_m, self.north_m])

    @property
    def vertical_speed_mps(self) -> np.ndarray:
        return self.climb_mps

    def position_at(self, t: float | np.ndarray) -> np.ndarray:
        """Interpolated east/north at time(s) ``t``."""
        return np.stack([np.interp(t, self.t_s, self.east_m), np.interp(t, self.t_s, self.north_m)], axis=-1)


# ------------------------------------------------------------------------------------------- when
def closest_on_segments(xy: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each track segment i -> i+1: (closest distance to ``target``, parameter u in [0, 1])."""
    a, b = xy[:-1], xy[1:]
    ab = b - a
    den = np.einsum("ij,ij->i", ab, ab)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(den > 0, np.einsum("ij,ij->i", target - a, ab) / np.where(den > 0, den, 1.0), 0.0)
    u = np.clip(u, 0.0, 1.0)
    d = np.linalg.norm(a + u[:, None] * ab - target, axis=1)
    return d, u


def arrival_time(track: "TrackLike", target: np.ndarray, after_s: float, reach_m: float,
                 closing_mps: float = 0.2) -> float | None:
    """Time of the first pass within ``reach_m`` of ``target`` after ``after_s``, at its closest approach.

    Between two samples ``a``, ``b`` (``dt`` apart) the track is the straight chord, and the pass ends where the
    chord's distance stops falling faster than ``closing_mps`` (a rate, so that it means the same at 4 Hz and at
    a real autopilot's 40 Hz; a vehicle settling over a point creeps closer for seconds after it arrived).  A
    corner can hide between samples (a lost
    ``GLOBAL_POSITION_INT``), so a segment also counts when the vehicle *could* have flown through the target in
    ``dt``: ``|a - p| + |p - b| <= max(v_a, v_b) dt + reach_m`` (an ellipse with foci a and b); the arrival is
    then interpolated by distance along ``a -> p -> b``.
    """
    t, xy = track.t_s, track.xy
    if len(t) < 2:
        return None
    p = np.asarray(target, float)
    d, u = closest_on_segments(xy, p)
    da = np.linalg.norm(xy[:-1] - p, axis=1)
    db = np.linalg.norm(xy[1:] - p, axis=1)
    dt = np.diff(t)
    v = np.maximum(track.speed_mps[:-1], track.speed_mps[1:]) if len(track.speed_mps) == len(t) else np.zeros(len(dt))
    near = d <= reach_m
    could = da + db <= v * dt + reach_m
    candidates = np.nonzero((near | could) & (t[1:] >= after_s))[0]
    if len(candidates) == 0:
        return None
    s = int(candidates[0])
    while s + 1 < len(d) and near[s + 1] and d[s + 1] < d[s] - closing_mps * dt[s + 1]:
        s += 1
    if near[s]:
        when = t[s] + u[s] * dt[s]
    else:
        when = t[s] + da[s] / max(da[s] + db[s], 1e-9) * dt[s]
    return float(max(when, after_s))


def node_times(track: "TrackLike", plan: FleetPlan, uav_plan: UavPlan, reach_m: float = REACH_M,
               altitude_tol_m: float = ALTITUDE_TOL_M) -> list[float | None]:
    """When a track reaches each node of the UAV's route: the start when the climb reaches the flight altitude
    (less ``altitude_tol_m``), then each node's first pass within ``reach_m`` after the previous one
    (:func:`arrival_time`); ``None`` from the first node not reached on."""
    uav = plan.scenario.uav(uav_plan.id)
    t_alt = altitude_time(track, plan.params.h_uav_m - altitude_tol_m)
    times: list[float | None] = [t_alt]
    after = t_alt
    for node in uav_plan.route[1:]:
        if after is None:
            times.append(None)
            continue
        t = arrival_time(track, plan.scenario.node_xy(uav, node), after, reach_m)
        times.append(t)
        after = t
    return times


def altitude_time(track: "TrackLike", height_m: float) -> float | None:
    """First time the height above home reaches ``height_m`` (interpolated between samples)."""
    up = track.up_m
    idx = np.nonzero(up >= height_m)[0]
    if len(idx) == 0:
        return None
    i = int(idx[0])
    if i == 0:
        return float(track.t_s[0])
    t0, t1, h0, h1 = track.t_s[i - 1], track.t_s[i], up[i - 1], up[i]
    return float(t0 + (height_m - h0) / (h1 - h0) * (t1 - t0)) if h1 != h0 else float(t1)


# ------------------------------------------------------------------------------------------- energy
def flight_power_w(track: TrackLike, params: SystemParams) -> np.ndarray:
    """Propulsion power at each track sample [W]: eq. 7 at the horizontal ground speed plus the climb term
    ``W max(v_up, 0)`` (``params.uav_weight_newtons``; descending recovers nothing), 0 on the ground
    (height <= :data:`GROUND_M`).  The same power the mock meters, without its transmission and computing terms."""
    speed = np.asarray(track.speed_mps, float)
    climb = np.asarray(track.vertical_speed_mps, float)
    power = flight_power(speed, climb, params)
    return np.where(np.asarray(track.up_m) > GROUND_M, power, 0.0)


def flight_energy_j(track: TrackLike, params: SystemParams) -> np.ndarray:
    """Cumulative propulsion energy at each track sample [J] (:func:`flight_power_w`, trapezoid rule)."""
    t = np.asarray(track.t_s, float)
    if len(t) == 0:
        return np.zeros(0)
    p = flight_power_w(track, params)
    return np.concatenate([[0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(t))])


# ------------------------------------------------------------------------------------------- data
def processing_capacity_bits(plan: FleetPlan, track: "TrackLike", t0: float, t1: float, samples: int = 400) -> float:
    """Most bits the flown track allowed between t0 and t1: ``int (f_U/C_U + R_best(q(t))) dt`` — the on-board
    CPU cap plus everything the channel (eq. 3 at the flown positions, one GBS at a time) can carry; GBSs never
    process more than they received (eq. 4)."""
    if t1 <= t0:
        return 0.0
    p = plan.params
    ts = np.linspace(t0, t1, samples)
    r_best, _ = best_gbs_rate(track.position_at(ts), plan.scenario.gbs_xy, p)
    rate = p.uav_bits_per_s_max + r_best
    return float(np.trapezoid(rate, ts))


#: Relative shortfall of :func:`greedy_bits` that is its own rounding (its sums fall short of a target they reach
#: by 1e-16..1e-15; the program's answer is no closer): within it, the target counts as reached.
GREEDY_ROUNDING = 1e-9


def achievable_bits(plan: FleetPlan, track: "TrackLike", t0: float, t1: float, q_bits: float,
                    slot_s: float = 0.25, nearest_gbs: int = 4) -> float:
    """The most of ``q_bits`` any scheduler could process between t0 and t1 along the *flown* track: a linear
    program over slots of about ``slot_s`` with the model's constraints (MODEL.md, "Computing" and "Channel"):

    * on board ``I[n] <= f_U / C_U * dt``;
    * TDMA airtime ``sum_g a[n, g] <= dt``, received ``a[n, g] * R_g(q[n])`` (eq. 3 at the flown slot midpoint,
      the ``nearest_gbs`` GBSs of that slot);
    * each GBS processes ``O[n, g] <= f_g / C_U * dt`` and never more than it has received so far (causality,
      eq. 4, as a fluid queue with backlog ``B[n, g] >= 0``: the continuous-time bound, so any vehicle's figure
      must stay below it);
    * nothing beyond the point's data: ``sum I + sum a R <= Q``.

    It maximises ``sum I + sum O``.  Compared with the vehicle's own figure it tells a vehicle's scheduling policy
    apart from a path or timing that made the data impossible.

    Where a simple schedule already processes all of ``q_bits`` (:func:`greedy_bits`: feasible for the same
    program, so the optimum can only be higher, and the answer is ``q_bits`` either way) the program is not
    solved: the flyable figures ask for a little more than each point's data, and most legs have it.
    """
    if t1 <= t0 or q_bits <= 0:
        return 0.0
    p = plan.params
    n = max(1, int(np.ceil((t1 - t0) / slot_s)))
    dt = (t1 - t0) / n
    mid = t0 + (np.arange(n) + 0.5) * dt
    rates = rate_per_gbs(track.position_at(mid), plan.scenario.gbs_xy, p)          # (n, M)
    if greedy_bits(rates, dt, q_bits, p) >= q_bits * (1.0 - GREEDY_ROUNDING):
        return float(q_bits)
    return _slot_program_bits(rates, dt, q_bits, p, nearest_gbs)


def greedy_bits(rates: np.ndarray, dt: float, q_bits: float, params) -> float:
    """Bits (at most ``q_bits``) a simple schedule processes, one that :func:`achievable_bits`' program allows:
    the on-board CPU busy in every slot, the rest of the data sent as early as it can go, in each slot to that
    slot's best GBS (``rates``: ``(slots, GBSs)`` [bit/s], slots of ``dt``), each GBS processing what it has
    received at its CPU's rate (eq. 4: never before it arrives).  A lower bound of the program's optimum."""
    local = params.uav_bits_per_s_max * dt * len(rates)
    if local >= q_bits:
        return float(q_bits)
    best = np.argmax(rates, axis=1)
    sent = np.minimum(np.cumsum(rates[np.arange(len(rates)), best] * dt), q_bits - local)
    arrived = np.diff(np.concatenate([[0.0], sent]))
    capacity = params.gbs_bits_per_s_max * dt
    backlog = np.zeros(rates.shape[1])
    done = 0.0
    for g, bits in zip(best.tolist(), arrived.tolist()):   # each GBS a fluid queue served at its CPU's rate
        backlog[g] += bits
        served = np.minimum(backlog, capacity)
        backlog -= served
        done += float(served.sum())
    return min(float(q_bits), local + done)


def _slot_program_bits(rates: np.ndarray, dt: float, q_bits: float, p, nearest_gbs: int) -> float:
    """:func:`achievable_bits`' linear program, solved (HiGHS)."""
    from scipy.optimize import linprog
    from scipy.sparse import coo_matrix

    n = len(rates)
    k = min(nearest_gbs, rates.shape[1])
    idx = np.argsort(-rates, axis=1)[:, :k]                                      # the k best GBSs per slot
    used = np.unique(idx)
    g = len(used)
    r = np.zeros((n, g))
    pos = {int(gid): j for j, gid in enumerate(used)}
    for i in range(n):
        for gid in idx[i]:
            r[i, pos[int(gid)]] = rates[i, gid]
    scale = 1e6  # work in Mbit for a well-scaled LP
    r_m, q_m = r / scale, q_bits / scale
    cu, cg = p.uav_bits_per_s_max * dt / scale, p.gbs_bits_per_s_max * dt / scale
    # variables: I (n) | a (n*g, airtime s) | O (n*g, processed at GBS) | B (n*g, GBS backlog after slot)
    ng = n * g
    nv = n + 3 * ng
    a0, o0, b0 = n, n + ng, n + 2 * ng
    slots = np.repeat(np.arange(n), g)
    cols = np.tile(np.arange(g), n)
    flat = slots * g + cols
    # inequalities: TDMA per slot (n rows), the data there is (1 row)
    ub_rows = np.concatenate([slots, np.full(n, n), np.full(ng, n)])
    ub_cols = np.concatenate([a0 + flat, np.arange(n), a0 + flat])
    ub_vals = np.concatenate([np.ones(ng), np.ones(n), r_m.reshape(-1)])
    A_ub = coo_matrix((ub_vals, (ub_rows, ub_cols)), shape=(n + 1, nv)).tocsr()
    b_ub = np.concatenate([np.full(n, dt), [q_m]])
    # equalities, causality (eq. 4) as a fluid queue: B[i] = B[i-1] + a[i] r[i] - O[i] (B >= 0: a GBS never
    # processes more than it has received; within a slot it may work on what arrives, as in continuous time)
    prev = flat[slots > 0] - g
    e_rows = np.concatenate([flat, flat, flat, flat[slots > 0]])
    e_cols = np.concatenate([b0 + flat, o0 + flat, a0 + flat, b0 + prev])
    e_vals = np.concatenate([np.ones(ng), np.ones(ng), -r_m.reshape(-1), -np.ones(prev.size)])
    A_eq = coo_matrix((e_vals, (e_rows, e_cols)), shape=(ng, nv)).tocsr()
    b_eq = np.zeros(ng)
    c = np.zeros(nv)
    c[:n] = -1.0
    c[o0:b0] = -1.0
    bounds = [(0.0, cu)] * n + [(0.0, dt)] * ng + [(0.0, cg)] * ng + [(0.0, None)] * ng
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs")
    if res.status != 0:
        return float("nan")
    return float(min(q_bits, -res.fun * scale))
