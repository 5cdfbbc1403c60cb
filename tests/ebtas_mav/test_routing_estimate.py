"""The straight-flight integral, the leg estimate and the W weights, checked against independent computations."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from ebtas_mav.generate import honeycomb
from ebtas_mav.params import SystemParams
from ebtas_mav.physics.channel import best_gbs_rate
from ebtas_mav.physics.computing import computing_energy
from ebtas_mav.physics.propulsion import (hover_power, min_energy_per_metre, propulsion_power, reference_speed,
                                          straight_flight_energy)
from ebtas_mav.routing.estimate import (MAX_SAMPLES_PER_LEG, estimate_straight_legs, mean_processing_rate,
                                        samples_for_length, straight_leg_estimate)
from ebtas_mav.routing.weights import hybrid_weights, pairwise_lengths

P = SystemParams()
GBS = honeycomb(2000.0, 500.0)
MBIT = 1e6


def independent_rate_profile(a, b, params=P, n=4000):
    """Processing capacity r_U + min(R_best, r_G) at n midpoints of a -> b, straight from the physics module."""
    t = (np.arange(n) + 0.5) / n
    pts = np.asarray(a, float) + (np.asarray(b, float) - np.asarray(a, float)) * t[:, None]
    rate = best_gbs_rate(pts, GBS, params)[0]
    return rate, params.uav_bits_per_s_max + np.minimum(rate, params.gbs_bits_per_s_max)


def independent_qhat(a, b, speed, params=P):
    """Bits processable flying a -> b at ``speed``: integral of the capacity over time (fine midpoint rule)."""
    _, cap = independent_rate_profile(a, b, params)
    length = np.linalg.norm(np.subtract(b, a))
    return cap.mean() * length / speed


def test_sample_counts_cover_spacing():
    lengths = np.array([0.0, 5.0, 20.0, 21.0, 100.0, 333.0, 2828.4, 1e6])
    n = samples_for_length(lengths, 20.0)
    cap = MAX_SAMPLES_PER_LEG
    assert n[0] == 1 and n[-1] == cap and np.all(n <= cap)
    short = lengths <= cap * 20.0
    assert np.all(lengths[short] / n[short] <= 20.0 + 1e-9)          # spacing never exceeds delta_max below the cap
    assert np.all(n[short] < 2 * np.maximum(1, np.ceil(lengths[short] / 20.0)))   # and never doubles it
    assert np.all(n[~short] == cap)


@pytest.mark.parametrize("params", [P, SystemParams(chi2=-0.05), SystemParams(f_gbs_max_hz=1e12)],
                         ids=["default", "rate-rises-with-distance", "no-compute-cap"])
def test_mean_rate_matches_physics_integral(params):
    rng = np.random.default_rng(3)
    a, b = rng.uniform(0, 2000, (40, 2)), rng.uniform(0, 2000, (40, 2))
    ours = mean_processing_rate(a, b, GBS, params)
    ref = np.array([independent_rate_profile(x, y, params)[1].mean() for x, y in zip(a, b)])
    np.testing.assert_allclose(ours, ref, rtol=3e-3)


def test_compute_cap_binds_over_a_gbs():
    g = GBS[len(GBS) // 2]
    a, b = g - [30.0, 0.0], g + [30.0, 0.0]                       # 60 m right over the antenna: R > 8 Mbit/s
    capped = float(mean_processing_rate(a, b, GBS, P))
    uncapped = float(mean_processing_rate(a, b, GBS, P.replace(f_gbs_max_hz=1e12)))
    assert capped == pytest.approx(P.uav_bits_per_s_max + P.gbs_bits_per_s_max)
    assert uncapped > capped * 1.1


def test_weights_equal_the_papers_ratio():
    """W(i, j) = Q_i E_ij / min(Qhat_ij, Q_i), each factor computed independently (paper Section III-B)."""
    rng = np.random.default_rng(5)
    xy = rng.uniform(0, 2000, (9, 2))
    q = np.r_[0.0, rng.uniform(50, 500, 7) * MBIT, 0.0]
    w = hybrid_weights(xy, q, GBS, P)
    v = reference_speed(P)
    n = len(xy)
    for i in range(n):
        for j in range(n):
            if i == j or j == 0 or i == n - 1:
                assert np.isinf(w[i, j])
                continue
            length = np.linalg.norm(xy[j] - xy[i])
            energy = float(straight_flight_energy(length, v, P))
            qhat = independent_qhat(xy[i], xy[j], v)
            expected = energy if q[i] == 0 else q[i] * energy / min(qhat, q[i])
            assert w[i, j] == pytest.approx(expected, rel=3e-3)


def test_weights_grow_only_when_data_falls_short():
    xy = np.array([[0.0, 0.0], [1500.0, 900.0]])
    lengths = pairwise_lengths(xy)
    e = float(straight_flight_energy(lengths[0, 1], params=P))
    small = hybrid_weights(xy, [1 * MBIT, 0.0], GBS, P, start=None, end=None)
    large = hybrid_weights(xy, [2000 * MBIT, 0.0], GBS, P, start=None, end=None)
    assert small[0, 1] == pytest.approx(e)
    assert large[0, 1] > 2 * e


def test_zero_data_weights_are_distance():
    rng = np.random.default_rng(11)
    xy = rng.uniform(0, 2000, (12, 2))
    w = hybrid_weights(xy, np.zeros(12), GBS, P, start=None, end=None)
    off = ~np.eye(12, dtype=bool)
    np.testing.assert_allclose(w[off], pairwise_lengths(xy)[off] * min_energy_per_metre(P), rtol=1e-12)
    assert min_energy_per_metre(P) == pytest.approx(8.74, abs=0.005)


def test_leg_at_reference_speed_when_data_fits():
    a, b = np.array([100.0, 200.0]), np.array([900.0, 700.0])
    est = straight_leg_estimate(a, b, 10 * MBIT, GBS, P)
    length = np.linalg.norm(b - a)
    v = reference_speed(P)
    assert est.feasible and est.speed_mps == pytest.approx(v)
    assert est.time_s == pytest.approx(length / v)
    assert est.energy_j > float(straight_flight_energy(length, v, P))
    assert est.energy_j < float(straight_flight_energy(length, v, P)) * 1.01


def test_data_limited_leg_is_the_fastest_feasible_speed():
    """Closed form v = L rbar / Q against a scan of speeds with an independent Qhat(v)."""
    a, b = np.array([100.0, 200.0]), np.array([900.0, 700.0])
    q = 600 * MBIT
    est = straight_leg_estimate(a, b, q, GBS, P)
    assert est.speed_mps < reference_speed(P)
    speeds = np.linspace(0.5, reference_speed(P), 4000)
    _, capacity = independent_rate_profile(a, b)
    piece_m = np.linalg.norm(b - a) / len(capacity)
    feasible = np.array([(capacity * piece_m / v).sum() >= q for v in speeds])   # bits = sum rate * dt
    fastest = speeds[feasible].max()
    assert est.speed_mps == pytest.approx(fastest, abs=speeds[1] - speeds[0] + 0.003 * fastest)
    assert independent_qhat(a, b, est.speed_mps) == pytest.approx(q, rel=3e-3)
    legs = estimate_straight_legs(a, b, q, GBS, P)
    assert bool(legs.data_limited)
    assert float(legs.onboard_bits) == pytest.approx(P.uav_bits_per_s_max * est.time_s, rel=1e-9)
    assert float(legs.onboard_bits + legs.offload_bits) == pytest.approx(q)
    assert float(legs.flight_j) == pytest.approx(float(propulsion_power(est.speed_mps, P)) * est.time_s)


def test_split_is_least_energy():
    """Against a 1-D search over the on-board share, with offload filled greedily from the best rates."""
    a, b = np.array([0.0, 0.0]), np.array([1200.0, 300.0])
    for q in (20 * MBIT, 150 * MBIT, 300 * MBIT):
        legs = estimate_straight_legs(a, b, q, GBS, P)
        t = float(legs.time_s)
        n = int(samples_for_length(float(legs.length_m), P.delta_max_m))
        rate, _ = independent_rate_profile(a, b, P, n=n)
        order = np.argsort(-rate)
        cap = np.minimum(rate, P.gbs_bits_per_s_max)[order] * t / n

        def energy(onboard):
            rest = q - onboard
            used = np.clip(rest - (np.cumsum(cap) - cap), 0, cap)
            return float(computing_energy(onboard, t, P)) + P.tx_power_w * float((used / rate[order]).sum())

        lo = max(0.0, q - cap.sum())
        hi = min(q, P.uav_bits_per_s_max * t)
        best = minimize_scalar(energy, bounds=(lo, hi), method="bounded", options={"xatol": 1.0})
        ours = float(legs.computing_j + legs.transmission_j)
        assert ours <= best.fun * (1 + 1e-6) + 1e-9
        assert ours >= best.fun * (1 - 1e-3) - 1e-9
        assert float(legs.onboard_bits + legs.offload_bits) == pytest.approx(q)


def test_zero_length_leg_hovers():
    a = np.array([750.0, 433.0])
    q = 80 * MBIT
    est = straight_leg_estimate(a, a, q, GBS, P)
    r = float(best_gbs_rate(a, GBS, P)[0])
    t = q / (P.uav_bits_per_s_max + min(r, P.gbs_bits_per_s_max))
    assert est.feasible and est.speed_mps == 0.0
    assert est.time_s == pytest.approx(t, rel=1e-9)
    assert est.energy_j == pytest.approx(hover_power(P) * t, rel=0.01)
    # continuous in the length: a 1 cm leg costs about the same
    near = straight_leg_estimate(a, a + [0.01, 0.0], q, GBS, P)
    assert near.energy_j == pytest.approx(est.energy_j, rel=1e-3)
    empty = straight_leg_estimate(a, a, 0.0, GBS, P)
    assert (empty.energy_j, empty.time_s, empty.speed_mps, empty.feasible) == (0.0, 0.0, 0.0, True)
    w = hybrid_weights(np.array([a, a + [0.01, 0.0]]), [q, 0.0], GBS, P, start=None, end=None)
    assert np.isfinite(w[0, 1]) and w[0, 1] == pytest.approx(float(propulsion_power(reference_speed(P), P)) * t,
                                                              rel=1e-3)


def test_vectorised_equals_scalar_calls():
    rng = np.random.default_rng(8)
    a, b = rng.uniform(0, 2000, (25, 2)), rng.uniform(0, 2000, (25, 2))
    b[3] = a[3]
    q = rng.uniform(0, 900, 25) * MBIT
    q[5] = 0.0
    batch = straight_leg_estimate(a, b, q, GBS, P)
    for k in range(25):
        one = straight_leg_estimate(a[k], b[k], float(q[k]), GBS, P)
        assert isinstance(one.energy_j, float)
        assert one.energy_j == pytest.approx(batch.energy_j[k], rel=1e-12)
        assert one.time_s == pytest.approx(batch.time_s[k], rel=1e-12)


def test_bad_data_volume_is_rejected():
    with pytest.raises(ValueError, match="q_bits"):
        straight_leg_estimate([0, 0], [1, 1], -1.0, GBS, P)
    with pytest.raises(ValueError, match="q_bits"):
        hybrid_weights(np.zeros((2, 2)) + [[0, 0], [5, 5]], [np.nan, 0.0], GBS, P)


def test_leg_matrix_with_both_directions_equals_one_leg_at_a_time():
    # the integration samples each undirected line once and shares it between a -> b and b -> a; the split
    # (and so the energy) must still be the one of each directed leg with its own Q
    rng = np.random.default_rng(21)
    xy = rng.uniform(0, 2000, (7, 2))
    xy[4] = xy[2]                                   # a zero-length pair in the matrix too
    q = rng.uniform(0, 600, 7) * MBIT
    q[1] = 0.0
    legs = estimate_straight_legs(xy[:, None, :], xy[None, :, :], q[:, None], GBS, P)
    for i in range(7):
        for j in range(7):
            one = estimate_straight_legs(xy[i], xy[j], q[i], GBS, P)
            assert float(one.energy_j) == pytest.approx(legs.energy_j[i, j], rel=1e-12)
            assert float(one.airtime_s) == pytest.approx(legs.airtime_s[i, j], rel=1e-12, abs=1e-12)
            assert float(one.mean_rate_bps) == pytest.approx(legs.mean_rate_bps[j, i], rel=1e-12)


def test_nearest_gbs_distance_is_the_brute_force_minimum_for_each_gbs_set():
    from ebtas_mav.routing.estimate import nearest_gbs_distance

    rng = np.random.default_rng(5)
    pts = rng.uniform(-200, 2200, (50, 3, 2))
    for gbs in (GBS, rng.uniform(0, 2000, (9, 2)), GBS[:4]):   # a new set must not reuse another's tree
        brute = np.sqrt(((pts[..., None, :] - gbs[None, None, :, :]) ** 2).sum(-1)).min(-1)
        np.testing.assert_allclose(nearest_gbs_distance(pts, gbs), brute, rtol=1e-12)
