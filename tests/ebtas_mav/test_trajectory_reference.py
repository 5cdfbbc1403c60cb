"""The convexification test: on a small discretisation (8 slots, one GBS) the SCA/BCD result must be
within 2 % of — or better than — the best a general nonlinear solver finds on the *same* discretised problem
(scipy SLSQP on the exact, non-convex P3 with the true rate and the true propulsion power, several starts).

The reference below is written from MODEL.md directly; it shares nothing with the optimiser but the physics.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from ebtas_mav.params import SystemParams
from ebtas_mav.physics.channel import rate_per_gbs
from ebtas_mav.physics.propulsion import propulsion_power
from ebtas_mav.trajectory import TrajectoryOptions, evaluate_segment, optimise_segment

P = SystemParams()
N = 8
START, END = np.array([0.0, 0.0]), np.array([120.0, 0.0])
GBS = np.array([[60.0, 90.0]])
OPTIONS = TrajectoryOptions(min_slots=N, max_slots=N, quantise_slots=False, detour=False, max_gbs=1,
                            coarse_factor=1)   # exactly N slots, as the reference has

# units for the reference's own scaling
LU, TU = P.delta_max_m, P.delta_max_m / 18.0
BU = 8e6 * TU
EU = 168.0 * TU


class ReferenceP3:
    """Discretised P3 over x = (interior waypoints, delta, phi, L, O, I), all scaled, for SLSQP."""

    def __init__(self, q_bits: float):
        self.q = q_bits / BU
        self.n = N

    def unpack(self, x):
        n = self.n
        inner = x[:2 * (n - 1)].reshape(n - 1, 2)
        way = np.vstack([START / LU, inner, END / LU])
        d, phi, L, O, I = (x[2 * (n - 1) + k * n: 2 * (n - 1) + (k + 1) * n] for k in range(5))
        return way, d, phi, L, O, I

    def pack(self, way, d, phi, L, O, I):
        return np.concatenate([way[1:-1].ravel(), d, phi, L, O, I])

    def energy_j(self, x) -> float:
        way, d, phi, L, O, I = self.unpack(x)
        l_m = np.linalg.norm(np.diff(way, axis=0), axis=1) * LU
        d_s = np.maximum(d, 1e-9) * TU
        flight = np.sum(d_s * propulsion_power(l_m / d_s, P))
        tx = P.tx_power_w * np.sum(phi) * TU
        cpu = np.sum(P.kappa_uav * (P.cycles_per_bit * np.maximum(I, 0) * BU / d_s) ** 3 * d_s)
        return float(flight + tx + cpu)

    def objective(self, x) -> float:
        return self.energy_j(x) / EU

    def constraints(self, x) -> np.ndarray:
        way, d, phi, L, O, I = self.unpack(x)
        l = np.linalg.norm(np.diff(way, axis=0), axis=1)
        r = rate_per_gbs(way * LU, GBS, P)[:, 0] / 8e6            # rate in units of 8 Mbit/s
        cl, co = np.cumsum(L), np.cumsum(O)
        return np.concatenate([
            P.v_max_mps * d * TU / LU - l,                          # speed
            P.delta_max_m / LU - l,                                 # slot length
            d - phi,                                                # TDMA (one GBS)
            phi * r[:-1] - L, phi * r[1:] - L,                      # link at both slot ends
            P.gbs_bits_per_s_max / 8e6 * d - O,                     # GBS CPU
            P.uav_bits_per_s_max / 8e6 * d - I,                     # UAV CPU
            cl - co,                                                # causality
            [np.sum(I) + np.sum(O) - self.q, self.q - np.sum(I) - np.sum(L)],   # latency, captured bits
        ])

    def solve(self, x0):
        n = self.n
        bounds = [(None, None)] * (2 * (n - 1)) + [(1e-3, None)] * n + [(0, None)] * (4 * n)
        res = minimize(self.objective, x0, method="SLSQP", bounds=bounds,
                       constraints=[{"type": "ineq", "fun": self.constraints}],
                       options={"maxiter": 1000, "ftol": 1e-10})
        feasible = self.constraints(res.x).min() >= -1e-6
        return res, feasible

    def start(self, bend_m: float, time_s: float, rng=None):
        n = self.n
        t = np.linspace(0, 1, n + 1)
        way = (START + t[:, None] * (END - START)) / LU
        way[:, 1] += bend_m / LU * np.sin(np.pi * t)
        if rng is not None:
            way[1:-1] += rng.normal(0, 0.3, (n - 1, 2))
        d = np.full(n, time_s / n / TU)
        phi = 0.9 * d
        r = rate_per_gbs(way * LU, GBS, P)[:, 0] / 8e6
        L = phi * np.minimum(r[:-1], r[1:])
        return self.pack(way, d, phi, L, 0.9 * L, 0.05 * d)


@pytest.mark.slow
@pytest.mark.parametrize("q_mbit", [40.0, 200.0])
def test_sca_matches_or_beats_a_general_nonlinear_solver_on_eight_slots(q_mbit):
    q_bits = q_mbit * 1e6
    seg = optimise_segment(START, END, q_bits, GBS, P, options=OPTIONS)
    assert seg.n_slots == N
    ev = evaluate_segment(seg, GBS, P, start_xy=START, end_xy=END)
    assert ev.ok, ev.violations

    ref = ReferenceP3(q_bits)
    rng = np.random.default_rng(7)
    t_guess = q_bits / 8.8e6
    starts = [ref.start(0.0, t_guess), ref.start(60.0, t_guess), ref.start(85.0, 1.3 * t_guess),
              ref.start(-30.0, t_guess), ref.start(30.0, 0.8 * t_guess, rng), ref.start(70.0, t_guess, rng)]
    results = [ref.solve(x0) for x0 in starts]
    feasible = [ref.energy_j(res.x) for res, ok in results if ok]
    assert len(feasible) >= 2, [res.message for res, _ in results]
    best = min(feasible)
    # the SCA/BCD answer is within 2 % of (or better than) the best of the nonlinear solver
    assert seg.energy_j <= 1.02 * best, (seg.energy_j, sorted(feasible))
    # and the reference agrees with the optimiser's energy for the optimiser's own point (same problem)
    x_sca = ref.pack(seg.waypoints / LU, seg.durations / TU, seg.airtime[:, 0] / TU, seg.bits_offloaded[:, 0] / BU,
                     seg.bits_gbs_processed[:, 0] / BU, seg.bits_onboard / BU)
    assert ref.energy_j(x_sca) == pytest.approx(seg.energy_j, rel=1e-9)
    assert ref.constraints(x_sca).min() >= -1e-6
    # SLSQP started at the SCA point finds (almost) nothing better: the result is a local optimum
    polished, ok = ref.solve(x_sca)
    if ok:
        assert ref.energy_j(polished.x) >= seg.energy_j * (1 - 0.01)
