"""Straight-flight leg estimate: the one integration shared by the visit-order weights and the planner's proxy.

A *leg* goes from a node ``a`` to the next node ``b`` and must process the ``Q`` bits captured at ``a`` before the
UAV reaches ``b`` (MODEL.md, latency rule of P3).  On a straight line flown at a constant speed ``v`` for
``T = L / v`` seconds, the UAV can process

* on board, at most ``f_U / C_U`` bit/s (eq. 5 with the frequency cap), i.e. ``r_U T`` bits, and
* by offloading to the best GBS at each point of the line (TDMA: one GBS at a time), at the channel rate of
  eq. 3 capped by that GBS's processing rate ``f_g / C_U`` (the compute cap; bits are counted as processed
  when they arrive, which never breaks the causality of eq. 4).

Both terms are a time integral along the line; written per metre, the processable bits are

    Qhat(v) = (1/v) * integral_0^L (r_U + min(R_best(s), r_G)) ds  =  rbar * L / v,

with ``rbar`` the mean processing rate along the line [bit/s].  ``Qhat`` scales exactly as ``1/v``, so the
fastest constant speed ``<= v_ref = min(V_mr, V_max)`` that processes ``Q`` has a closed form (no bisection is
needed): the leg time is

    T = max(L / v_ref, Q / rbar),       v = L / T.

``L = 0`` is the continuous limit: the UAV hovers for ``Q / rbar`` seconds (``rbar`` is then the rate at the
point) and flight energy is the hover power times that time, the limit of ``P(v) L / v`` as ``L -> 0``.

The energy of the leg is ``P(v) T`` (eq. 7) plus transmission ``P_tx * airtime`` plus on-board computing
``kappa_U C_U^3 I^3 / T^2`` (eq. 5), with the bits split between on board and offload at least energy
(:func:`_least_energy_split`).  The visit-order weight ``W`` (:mod:`ebtas_mav.routing.weights`) uses the same
``rbar`` at the reference speed.

The integral is a midpoint rule with sample spacing at most ``params.delta_max_m`` (the trajectory's slot
length), the sample count rounded up to a power of two so that legs of similar length are evaluated together.

No-fly zones (``no_fly``, a :class:`~ebtas_mav.nofly.NoFlyMap`): a leg whose straight line touches a zone is
flown along the shortest path around the zones instead (:meth:`~ebtas_mav.nofly.NoFlyMap.detour`): ``L`` is
that path's length and ``rbar`` the mean along it (midpoints at equal arc length).  Without zones nothing
changes, bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from ..params import DEFAULT_PARAMS, SystemParams
from ..physics.channel import best_gbs_rate, rate_from_geometry
from ..physics.computing import computing_energy, transmission_energy
from ..physics.propulsion import propulsion_power, reference_speed

#: Upper bound on midpoint samples per leg: legs longer than 64 spacings (1.28 km at 20 m) are sampled more
#: sparsely.  Measured on 367 legs of 1.5-8.4 km of a K = 500 scenario: energy within 7e-7 and time identical to
#: 1024 samples (long legs are flown at the reference speed, their data fits), while the K = 500 leg matrix
#: (125 000 lines) took 20 s at 1024.
MAX_SAMPLES_PER_LEG = 64
#: Bound on the number of (sample x GBS) rate evaluations held in memory at once.
_CHUNK_ELEMENTS = 2_000_000
#: Line samples integrated at once (bounds the memory of the leg matrices: ~10 arrays of this many floats).
_SAMPLES_PER_CHUNK = 500_000


class LegEstimate(NamedTuple):
    """Straight-flight proxy of one optimised leg (scalars for scalar inputs, arrays for arrays)."""

    energy_j: float | np.ndarray     #: flight + transmission + on-board computing [J]
    time_s: float | np.ndarray       #: leg duration T [s]
    speed_mps: float | np.ndarray    #: constant speed L / T [m/s] (0 for a zero-length leg)
    feasible: bool | np.ndarray      #: False only if the leg's data cannot be processed at all (no rate)


@dataclass(frozen=True)
class StraightLegs:
    """Every quantity of :func:`estimate_straight_legs`, arrays of the broadcast shape of the inputs."""

    length_m: np.ndarray          #: straight-line length L [m]
    mean_rate_bps: np.ndarray     #: rbar, mean processing capacity along the line (on board + capped offload) [bit/s]
    time_s: np.ndarray            #: T = max(L / v_ref, Q / rbar) [s]
    speed_mps: np.ndarray         #: L / T [m/s]
    data_limited: np.ndarray      #: True where the data, not the reference speed, sets the time
    onboard_bits: np.ndarray      #: bits processed on board [bit]
    offload_bits: np.ndarray      #: bits offloaded to (and processed at) GBSs [bit]
    airtime_s: np.ndarray         #: transmission airtime [s]
    flight_j: np.ndarray          #: P(v) T [J]
    transmission_j: np.ndarray    #: P_tx * airtime [J]
    computing_j: np.ndarray       #: kappa_U C_U^3 I^3 / T^2 [J]

    @property
    def energy_j(self) -> np.ndarray:
        return self.flight_j + self.transmission_j + self.computing_j

    @property
    def feasible(self) -> np.ndarray:
        return np.isfinite(self.time_s)


def samples_for_length(length_m: np.ndarray, spacing_m: float) -> np.ndarray:
    """Midpoint samples per leg: ``ceil(L / spacing)`` rounded up to the next of 1, 2, 3, 4, 6, 8, 12, 16, ...
    (powers of two and 1.5 times them, so legs of similar length share one evaluation), within [1, MAX]."""
    need = np.ceil(np.asarray(length_m, dtype=float) / spacing_m).clip(1, MAX_SAMPLES_PER_LEG)
    pow2 = 2.0 ** np.floor(np.log2(need))
    steps = np.where(need <= pow2, pow2, np.where(need <= 1.5 * pow2, np.ceil(1.5 * pow2), 2 * pow2))
    return steps.astype(int).clip(1, MAX_SAMPLES_PER_LEG)


def _line_samples(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """Midpoints of ``n`` equal pieces of each line a -> b: shape (P, n, 2)."""
    t = (np.arange(n) + 0.5) / n
    return a[:, None, :] + (b - a)[:, None, :] * t[None, :, None]


def _rate_falls_with_distance(params: SystemParams) -> bool:
    """True when eq. 3 is non-increasing in the horizontal distance (LoS factor non-increasing: ``chi2 >= 0``,
    ``chi4 >= 0``); the best GBS is then the nearest one."""
    return params.chi2 >= 0 and params.chi4 >= 0


@lru_cache(maxsize=16)
def _gbs_tree(gbs_bytes: bytes):
    """k-d tree (``scipy.spatial.cKDTree``) over a GBS set given as the bytes of its (G, 2) float array; cached,
    as a scenario's GBSs are queried for every leg matrix."""
    from scipy.spatial import cKDTree

    return cKDTree(np.frombuffer(gbs_bytes, dtype=float).reshape(-1, 2))


def nearest_gbs_distance(pts: np.ndarray, gbs_xy: np.ndarray) -> np.ndarray:
    """Distance from each position ``(..., 2)`` to its nearest GBS [m], shape ``(...)``.  Exact (the brute-force
    minimum over every GBS) at ``O(log G)`` a query instead of ``O(G)``: at K = 500 the planner's leg matrices
    query some 50 million line samples."""
    tree = _gbs_tree(np.ascontiguousarray(gbs_xy, dtype=float).tobytes())
    return tree.query(pts.reshape(-1, 2))[0].reshape(pts.shape[:-1])


def _offload_rates(a: np.ndarray, b: np.ndarray, n: int, gbs_xy: np.ndarray,
                   params: SystemParams) -> tuple[np.ndarray, np.ndarray]:
    """Best-GBS channel rate R (eq. 3, TDMA best GBS) and processed offload rate ``min(R, f_g/C_U)`` at the
    ``n`` midpoints of each line, shape (P, n) [bit/s].

    When the rate falls with distance the best GBS is the nearest, so only the nearest distance (a k-d tree
    query, :func:`nearest_gbs_distance`) goes through the rate formula — the value of
    :func:`~ebtas_mav.physics.channel.best_gbs_rate` at a fraction of the cost.  Otherwise every GBS is
    evaluated (in chunks that bound memory).
    """
    if _rate_falls_with_distance(params):
        rate = rate_from_geometry(nearest_gbs_distance(_line_samples(a, b, n), gbs_xy), params)
    else:
        rate = np.empty((len(a), n))
        per_chunk = max(1, _CHUNK_ELEMENTS // max(1, n * len(gbs_xy)))
        for lo in range(0, len(a), per_chunk):
            hi = lo + per_chunk
            rate[lo:hi] = best_gbs_rate(_line_samples(a[lo:hi], b[lo:hi], n), gbs_xy, params)[0]
    return rate, np.minimum(rate, params.gbs_bits_per_s_max)


def _least_energy_split(q_bits: np.ndarray, time_s: np.ndarray, rate: np.ndarray, capped: np.ndarray,
                        params: SystemParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split ``Q`` bits between on board and offload at least transmission + computing energy.

    With ``S`` equal time pieces of ``dt = T / S``, piece ``k`` can offload ``dt * min(R_k, r_G)`` bits at
    ``P_tx / R_k`` joules per bit; on board, ``I`` bits in ``T`` cost ``kappa C^3 I^3 / T^2`` with marginal
    cost ``3 kappa C^3 I^2 / T^2``.  The optimum equalises marginal costs at a price ``lambda``: every piece
    cheaper than ``lambda`` is used in full, on board runs at ``I(lambda) = T sqrt(lambda / (3 kappa C^3))``
    (capped at ``r_U T``).  Found exactly by walking the pieces in order of price.
    Returns ``(onboard_bits, offload_bits, airtime_s)``, shape (P,).
    """
    p = params
    n = rate.shape[1]
    t = time_s[:, None]
    order = np.argsort(-rate, axis=1, kind="stable")          # cheapest (fastest) pieces first
    r_sorted = np.take_along_axis(rate, order, axis=1)
    cap = np.take_along_axis(capped, order, axis=1) * t / n    # bits each piece can offload
    with np.errstate(divide="ignore", invalid="ignore"):
        price = np.where(r_sorted > 0, p.tx_power_w / r_sorted, np.inf)
    cum_incl = np.cumsum(cap, axis=1)
    cum_excl = cum_incl - cap
    onboard_max = p.uav_bits_per_s_max * time_s
    cost_coeff = 3.0 * p.kappa_uav * p.cycles_per_bit ** 3
    with np.errstate(invalid="ignore", over="ignore"):
        onboard_at_price = np.minimum(onboard_max[:, None], t * np.sqrt(price / cost_coeff))
    q = q_bits[:, None]
    reached = onboard_at_price + cum_incl >= q
    has = reached.any(axis=1)
    k = np.where(has, np.argmax(reached, axis=1), n - 1)
    rows = np.arange(len(q_bits))
    before = cum_excl[rows, k]
    interior = has & (onboard_at_price[rows, k] + before >= q_bits)
    onboard = np.where(interior, q_bits - before, onboard_at_price[rows, k])
    # no price reached Q: every piece in full, the rest on board (feasible because T was chosen so)
    onboard = np.where(has, onboard, q_bits - cum_incl[:, -1])
    onboard = np.clip(onboard, 0.0, onboard_max)
    offload = np.maximum(q_bits - onboard, 0.0)
    used = np.clip(offload[:, None] - cum_excl, 0.0, cap)
    with np.errstate(divide="ignore", invalid="ignore"):
        airtime = np.where(used > 0, used / r_sorted, 0.0).sum(axis=1)
    return onboard, offload, airtime


def _integrate(a: np.ndarray, b: np.ndarray, q: np.ndarray, gbs_xy: np.ndarray, params: SystemParams,
               spacing_m: float, split: bool, no_fly=None) -> dict[str, np.ndarray]:
    """The shared integration over flat arrays of legs (P,): ``rbar``, time and (optionally) the energy split.

    The rate samples of a line do not depend on its direction (the midpoints of ``a -> b`` are those of
    ``b -> a``; the split sorts them), so each undirected line is sampled once: a leg matrix over n nodes costs
    n(n-1)/2 line evaluations, not n(n-1).  Only the data ``Q`` (and so the time and the split) is per leg.
    """
    length = np.linalg.norm(b - a, axis=-1)
    v_ref = reference_speed(params)
    out = {name: np.zeros(len(a)) for name in ("rbar", "time", "onboard", "offload", "airtime")}
    lines, leg_line = _undirected_lines(a, b)
    line_len = np.zeros(len(lines))
    line_len[leg_line] = length
    n_samples = samples_for_length(line_len, spacing_m)
    line_slot = np.full(len(lines), -1)
    for n in np.unique(n_samples):
        same_n = np.flatnonzero(n_samples == n)
        per_chunk = max(1, _SAMPLES_PER_CHUNK // int(n))
        for chunk in (same_n[lo:lo + per_chunk] for lo in range(0, len(same_n), per_chunk)):
            line_slot[chunk] = np.arange(len(chunk))
            legs = np.flatnonzero(line_slot[leg_line] >= 0)
            rate, capped = _offload_rates(lines[chunk, :2], lines[chunk, 2:], int(n), gbs_xy, params)
            slot = line_slot[leg_line[legs]]
            _integrate_legs(q, legs, rate[slot], capped[slot], length, v_ref, params, split, out)
            line_slot[chunk] = -1
    out["length"] = length
    if no_fly:
        _integrate_detours(a, b, q, gbs_xy, params, spacing_m, split, no_fly, v_ref, out)
    return out


def _integrate_detours(a: np.ndarray, b: np.ndarray, q: np.ndarray, gbs_xy: np.ndarray, params: SystemParams,
                       spacing_m: float, split: bool, no_fly, v_ref: float, out: dict[str, np.ndarray]) -> None:
    """Redo the legs whose straight line touches a no-fly zone along their detour (module docstring)."""
    blocked = np.flatnonzero(no_fly.blocked(a, b))
    if len(blocked) == 0:
        return
    length = out["length"].copy()
    samples: dict[int, np.ndarray] = {}
    for k in blocked:
        path = no_fly.detour(a[k], b[k])
        pieces = np.linalg.norm(np.diff(path, axis=0), axis=1)
        total = float(pieces.sum())
        length[k] = total
        n = int(samples_for_length(np.array(total), spacing_m))
        s = (np.arange(n) + 0.5) / n * total
        cum = np.concatenate([[0.0], np.cumsum(pieces)])
        samples[k] = np.column_stack([np.interp(s, cum, path[:, 0]), np.interp(s, cum, path[:, 1])])
    by_n: dict[int, list[int]] = {}
    for k, pts in samples.items():
        by_n.setdefault(len(pts), []).append(k)
    for n, legs in by_n.items():
        pts = np.stack([samples[k] for k in legs])                               # (P, n, 2)
        if _rate_falls_with_distance(params):
            rate = rate_from_geometry(nearest_gbs_distance(pts, gbs_xy), params)
        else:
            rate = best_gbs_rate(pts, gbs_xy, params)[0]
        capped = np.minimum(rate, params.gbs_bits_per_s_max)
        _integrate_legs(q, np.array(legs), rate, capped, length, v_ref, params, split, out)
    out["length"] = length


def _undirected_lines(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct undirected lines among the legs ``a -> b``: ``(lines (U, 4) as [x0, y0, x1, y1] with the
    lexicographically smaller end first, the line of each leg (P,))``."""
    swap = (a[:, 0] > b[:, 0]) | ((a[:, 0] == b[:, 0]) & (a[:, 1] > b[:, 1]))
    ends = np.where(swap[:, None], np.hstack([b, a]), np.hstack([a, b]))
    if len(ends) == 0:
        return ends, np.zeros(0, dtype=int)
    lines, leg_line = np.unique(ends, axis=0, return_inverse=True)
    return lines, leg_line.reshape(-1)


def _integrate_legs(q: np.ndarray, idx: np.ndarray, rate: np.ndarray, capped: np.ndarray, length: np.ndarray,
                    v_ref: float, params: SystemParams, split: bool, out: dict[str, np.ndarray]) -> None:
    """:func:`_integrate` for the legs ``idx`` given their sampled rates ``(len(idx), n)``; writes into ``out``."""
    rbar = params.uav_bits_per_s_max + capped.mean(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        data_time = np.where(q[idx] > 0, q[idx] / rbar, 0.0)
    time = np.maximum(length[idx] / v_ref, data_time)
    out["rbar"][idx] = rbar
    out["time"][idx] = time
    if split:
        finite = np.isfinite(time)
        onboard, offload, airtime = (np.full(len(idx), np.nan) for _ in range(3))
        if finite.any():
            f = finite
            onboard[f], offload[f], airtime[f] = _least_energy_split(q[idx][f], time[f], rate[f], capped[f],
                                                                     params)
        out["onboard"][idx], out["offload"][idx], out["airtime"][idx] = onboard, offload, airtime


def mean_processing_rate(a_xy: np.ndarray, b_xy: np.ndarray, gbs_xy: np.ndarray,
                         params: SystemParams = DEFAULT_PARAMS, spacing_m: float | None = None,
                         no_fly=None) -> np.ndarray:
    """``rbar``: mean of ``r_U + min(R_best, r_G)`` along each straight line a -> b [bit/s] (module docstring),
    along the detour where the line touches a zone of ``no_fly``.

    ``a_xy``, ``b_xy`` broadcast to shape ``(..., 2)``; the result has shape ``(...)``.
    """
    a, b = np.broadcast_arrays(np.asarray(a_xy, dtype=float), np.asarray(b_xy, dtype=float))
    shape = a.shape[:-1]
    res = _integrate(a.reshape(-1, 2), b.reshape(-1, 2), np.zeros(int(np.prod(shape, dtype=int))),
                     np.asarray(gbs_xy, dtype=float).reshape(-1, 2), params,
                     spacing_m or params.delta_max_m, split=False, no_fly=no_fly)
    return res["rbar"].reshape(shape)


def estimate_straight_legs(a_xy: np.ndarray, b_xy: np.ndarray, q_bits: np.ndarray, gbs_xy: np.ndarray,
                           params: SystemParams = DEFAULT_PARAMS, spacing_m: float | None = None,
                           no_fly=None) -> StraightLegs:
    """Straight legs flown at the fastest constant speed ``<= min(V_mr, V_max)`` that processes ``Q`` (around the
    zones of ``no_fly`` where the straight line touches one: ``length_m`` is then the detour's).

    Vectorised: ``a_xy`` and ``b_xy`` of shape ``(..., 2)`` and ``q_bits`` of shape ``(...)`` broadcast together.
    ``T = max(L / v_ref, Q / rbar)``; energy ``P(L/T) T`` (eq. 7) ``+ P_tx airtime + kappa C^3 I^3 / T^2``
    (eq. 5) at the least-energy split of the bits.  See the module docstring for the derivation.
    """
    a = np.asarray(a_xy, dtype=float)
    b = np.asarray(b_xy, dtype=float)
    q = np.asarray(q_bits, dtype=float)
    shape = np.broadcast_shapes(a.shape[:-1], b.shape[:-1], q.shape)
    a = np.broadcast_to(a, shape + (2,)).reshape(-1, 2)
    b = np.broadcast_to(b, shape + (2,)).reshape(-1, 2)
    q = np.broadcast_to(q, shape).reshape(-1)
    if np.any(q < 0) or not np.all(np.isfinite(q)):
        raise ValueError(f"q_bits must be finite and >= 0, got min {q.min() if q.size else 0!r}")
    res = _integrate(a, b, q, np.asarray(gbs_xy, dtype=float).reshape(-1, 2), params,
                     spacing_m or params.delta_max_m, split=True, no_fly=no_fly)
    length, time = res["length"], res["time"]
    v_ref = reference_speed(params)
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = np.where(time > 0, length / time, 0.0)
        flight = np.where(time > 0, propulsion_power(speed, params) * time, 0.0)
    flight = np.where(np.isfinite(time), flight, np.inf)
    computing = np.where(np.isfinite(time), computing_energy(res["onboard"], time, params), np.inf)
    transmission = np.where(np.isfinite(time), transmission_energy(res["airtime"], params), np.inf)
    data_limited = time > length / v_ref * (1 + 1e-12)

    def r(x: np.ndarray) -> np.ndarray:
        return x.reshape(shape)

    return StraightLegs(length_m=r(length), mean_rate_bps=r(res["rbar"]), time_s=r(time), speed_mps=r(speed),
                        data_limited=r(data_limited), onboard_bits=r(res["onboard"]),
                        offload_bits=r(res["offload"]), airtime_s=r(res["airtime"]), flight_j=r(flight),
                        transmission_j=r(transmission), computing_j=r(computing))


def straight_leg_estimate(a_xy: np.ndarray, b_xy: np.ndarray, q_bits: float | np.ndarray, gbs_xy: np.ndarray,
                          params: SystemParams = DEFAULT_PARAMS, no_fly=None) -> LegEstimate:
    """Fast proxy of an optimised leg for the planner: ``(energy_j, time_s, speed_mps, feasible)``.

    Fly the straight line at the fastest constant speed ``<= min(V_mr, V_max)`` at which the leg's ``Q`` is
    processed (on board at up to ``f_U/C_U`` plus best-GBS offload, GBS compute cap applied); energy =
    ``P(v) L / v`` + transmission + on-board computing (MODEL.md, eqs. 3, 5, 7).  Scalars in, scalars out;
    arrays broadcast (see :func:`estimate_straight_legs` for the full breakdown).
    """
    legs = estimate_straight_legs(a_xy, b_xy, q_bits, gbs_xy, params, no_fly=no_fly)
    if legs.time_s.ndim == 0:
        return LegEstimate(float(legs.energy_j), float(legs.time_s), float(legs.speed_mps), bool(legs.feasible))
    return LegEstimate(legs.energy_j, legs.time_s, legs.speed_mps, legs.feasible)
