"""Independent evaluation of a leg on a fine time grid, from the physics alone (DESIGN.md, "Conventions").

Nothing here uses the optimiser's objective, slacks or rate bounds.  The leg is replayed as a time-parametrised
path (straight, constant speed between waypoints), sampled ``samples_per_slot`` times per slot, and:

* flight energy is the time integral of the propulsion power (eq. 7) at the speed found by differencing the
  sampled positions; transmission energy ``P * airtime``; computing energy the integral of
  ``kappa_U (C_U I/delta)^3`` (eq. 5);
* each GBS's link is checked at every sample: with the TDMA share ``phi/delta`` of every frame, the bits the
  schedule sends in a slot need ``L <= phi * R(q(t))`` at every instant (eq. 3 at the sampled position);
* causality (eq. 4) is checked at every sample: bits a GBS has processed never exceed the bits it has
  received, both accumulating at the schedule's constant in-slot rates;
* TDMA ``sum_g phi_g <= delta``, CPU caps ``I/delta <= f_U/C_U`` and ``O/delta <= f_g/C_U``, the speed limit,
  the slot length ``Delta_max``, the fixed ends, and the latency rule ``processed >= Q``;
* with ``no_fly`` (a :class:`~ebtas_mav.nofly.NoFlyMap`), that no sample is inside a buffered no-fly zone.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..params import SystemParams
from ..physics.channel import rate_per_gbs
from ..physics.computing import computing_power, transmission_energy
from ..physics.propulsion import propulsion_power
from .result import SegmentTrajectory


@dataclass(frozen=True, eq=False)
class SegmentEvaluation:
    """Figures and checks of one leg; ``ok`` is true when ``violations`` is empty."""

    energy_flight_j: float
    energy_transmission_j: float
    energy_computing_j: float
    energy_j: float
    time_s: float
    length_m: float
    bits_onboard: float
    bits_received: np.ndarray          #: (G,) per GBS
    bits_gbs_processed: np.ndarray     #: (G,) per GBS
    processed_bits: float
    max_speed_mps: float
    max_slot_length_m: float
    min_link_margin: float             #: min over slots, GBSs, samples of (phi R(q(t)) - L) / max(L, 1 bit)
    min_causality_margin_bits: float   #: min over GBSs and samples of received - processed
    violations: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.violations


def evaluate_segment(seg: SegmentTrajectory, gbs_xy: np.ndarray, params: SystemParams, *,
                     start_xy=None, end_xy=None, delta_max_m: float | None = None, samples_per_slot: int = 16,
                     rtol: float = 1e-6, q_rtol: float = 1e-4, no_fly=None) -> SegmentEvaluation:
    """Replay ``seg`` on a fine time grid and check every constraint of P3 (module docstring).

    ``gbs_xy`` is the scenario's full GBS array (``seg.gbs_indices`` index it).  ``start_xy`` / ``end_xy``, if
    given, are checked against the path's ends; ``delta_max_m`` defaults to ``params.delta_max_m``.  ``rtol`` is
    the relative tolerance of the inequality checks, ``q_rtol`` that of the latency rule.
    """
    p = params
    violations: list[str] = []
    q = np.asarray(seg.waypoints, dtype=float)
    d = np.asarray(seg.durations, dtype=float)
    n = len(d)
    gbs = np.asarray(gbs_xy, dtype=float).reshape(-1, 2)[np.asarray(seg.gbs_indices, dtype=int)]
    G = len(gbs)
    phi = np.asarray(seg.airtime, dtype=float).reshape(n, G)
    L = np.asarray(seg.bits_offloaded, dtype=float).reshape(n, G)
    O = np.asarray(seg.bits_gbs_processed, dtype=float).reshape(n, G)
    I = np.asarray(seg.bits_onboard, dtype=float).reshape(n)
    delta_max = p.delta_max_m if delta_max_m is None else delta_max_m

    # ---- fine grid: samples tau in [0, 1] of each slot, positions on the straight piece
    tau = np.linspace(0.0, 1.0, samples_per_slot + 1)
    pos = q[:-1, None, :] + tau[None, :, None] * (q[1:] - q[:-1])[:, None, :]      # (n, k+1, 2)
    dt = d[:, None] * np.diff(tau)[None, :]                                         # (n, k)
    step = np.linalg.norm(np.diff(pos, axis=1), axis=-1)                            # (n, k)
    with np.errstate(divide="ignore", invalid="ignore"):
        speed = np.where(dt > 0, step / dt, np.where(step > 0, np.inf, 0.0))
    flight = float(np.sum(propulsion_power(np.where(np.isfinite(speed), speed, 0.0), p) * dt))
    if np.any(~np.isfinite(speed)):
        violations.append("a slot of zero duration moves the UAV (infinite speed)")
    with np.errstate(divide="ignore", invalid="ignore"):
        cpu_rate = np.where(d > 0, I / d, np.where(I > 0, np.inf, 0.0))             # bit/s on board
    computing = float(np.sum(computing_power(np.where(np.isfinite(cpu_rate), cpu_rate, 0.0), p) * d))
    transmission = float(np.sum(transmission_energy(phi, p)))
    time_s = float(d.sum())
    lengths = np.linalg.norm(np.diff(q, axis=0), axis=1)
    max_speed = float(np.max(speed, initial=0.0))

    def fail(cond: np.ndarray, what: str) -> None:
        cond = np.asarray(cond)
        if np.any(cond):
            where = np.argwhere(cond)[:3].tolist()
            violations.append(f"{what} (at {where}{' ...' if cond.sum() > 3 else ''})")

    # ---- geometry and kinematics
    if start_xy is not None and not np.array_equal(q[0], np.asarray(start_xy, dtype=float)):
        violations.append(f"path starts at {q[0].tolist()}, not {list(start_xy)}")
    if end_xy is not None and not np.array_equal(q[-1], np.asarray(end_xy, dtype=float)):
        violations.append(f"path ends at {q[-1].tolist()}, not {list(end_xy)}")
    fail(d < 0, "negative slot duration")
    fail(speed > p.v_max_mps * (1 + rtol) + 1e-9, f"speed above V_max = {p.v_max_mps} m/s")
    fail(lengths > delta_max * (1 + rtol) + 1e-9, f"slot longer than Delta_max = {delta_max} m")
    if no_fly:
        inside = no_fly.inside(pos)                                                   # (n, k+1)
        if inside.any():
            k, j = np.argwhere(inside)[0]
            zone = no_fly.zone_of(pos[k, j])
            fail(inside.any(axis=1), f"no-fly: path inside zone {zone!r} at {np.round(pos[k, j], 2).tolist()}")
    # ---- TDMA and computing caps
    tol_t = rtol * np.maximum(d, 1e-9)
    fail(phi < -1e-9, "negative airtime")
    fail(phi.sum(axis=1) > d + tol_t, "TDMA: airtime above the slot duration")
    fail(I > p.uav_bits_per_s_max * d * (1 + rtol) + 1e-3, "on-board bits above f_U/C_U * delta")
    fail(O > p.gbs_bits_per_s_max * d[:, None] * (1 + rtol) + 1e-3, "GBS bits above f_g/C_U * delta")
    for name, arr in (("on-board bits", I), ("offloaded bits", L), ("GBS-processed bits", O)):
        fail(arr < -1e-3, f"negative {name}")
    # ---- link: L <= phi * R(q(t)) at every sample of the slot
    if G:
        rates = rate_per_gbs(pos.reshape(-1, 2), gbs, p).reshape(n, samples_per_slot + 1, G)
        capacity = phi[:, None, :] * rates                                           # (n, k+1, G)
        margin = (capacity - L[:, None, :]) / np.maximum(L[:, None, :], 1.0)
        min_link = float(margin.min())
        fail((margin < -rtol).any(axis=1), "link: offloaded bits above airtime x rate somewhere in the slot")
        # ---- causality on the fine grid: both accumulate linearly inside a slot
        recv0 = np.vstack([np.zeros((1, G)), np.cumsum(L, axis=0)[:-1]])             # (n, G) at slot starts
        proc0 = np.vstack([np.zeros((1, G)), np.cumsum(O, axis=0)[:-1]])
        recv = recv0[:, None, :] + tau[None, :, None] * L[:, None, :]
        proc = proc0[:, None, :] + tau[None, :, None] * O[:, None, :]
        gap = recv - proc
        min_causal = float(gap.min())
        fail((gap < -(rtol * np.maximum(recv, 1.0) + 1e-3)).any(axis=1), "causality: GBS processed unreceived bits")
    else:
        min_link, min_causal = np.inf, np.inf
    # ---- data
    received = L.sum(axis=0)
    gbs_processed = O.sum(axis=0)
    processed = float(I.sum() + gbs_processed.sum())
    if processed < seg.q_bits * (1 - q_rtol) - 1e-3:
        violations.append(f"latency: processed {processed / 1e6:.6f} Mbit < Q = {seg.q_bits / 1e6:.6f} Mbit")
    handled = float(I.sum() + received.sum())
    if handled > seg.q_bits * (1 + q_rtol) + 1e-3:
        violations.append(f"bits handled {handled / 1e6:.6f} Mbit exceed the captured Q = {seg.q_bits / 1e6:.6f}")
    return SegmentEvaluation(
        energy_flight_j=flight, energy_transmission_j=transmission, energy_computing_j=computing,
        energy_j=flight + transmission + computing, time_s=time_s, length_m=float(lengths.sum()),
        bits_onboard=float(I.sum()), bits_received=received, bits_gbs_processed=gbs_processed,
        processed_bits=processed, max_speed_mps=max_speed, max_slot_length_m=float(lengths.max(initial=0.0)),
        min_link_margin=min_link, min_causality_margin_bits=min_causal, violations=violations)
