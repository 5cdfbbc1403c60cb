"""Physics pinned to MODEL.md's reference values, plus properties."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ebtas_mav.params import CHANNEL_PRESETS, SystemParams
from ebtas_mav.physics import channel, computing, propulsion

P = SystemParams()


def test_hover_and_optimal_speeds_match_model_md():
    assert propulsion.hover_power(P) == pytest.approx(168.40, rel=1e-3)
    v_me = propulsion.max_endurance_speed(P)
    assert v_me == pytest.approx(10.26, rel=1e-3)
    assert float(propulsion.propulsion_power(v_me, P)) == pytest.approx(125.43, rel=1e-3)
    v_mr = propulsion.max_range_speed(P)
    assert v_mr == pytest.approx(18.42, rel=1e-3)
    assert float(propulsion.propulsion_power(v_mr, P)) == pytest.approx(160.91, rel=1e-3)
    assert propulsion.min_energy_per_metre(P) == pytest.approx(8.74, rel=1e-3)


def test_optimal_speeds_are_minima_on_a_dense_grid():
    v = np.linspace(0.01, 60, 200001)
    p = propulsion.propulsion_power(v, P)
    assert v[np.argmin(p)] == pytest.approx(propulsion.max_endurance_speed(P), abs=1e-3)
    assert v[np.argmin(p / v)] == pytest.approx(propulsion.max_range_speed(P), abs=1e-3)


def test_min_energy_per_metre_is_capped_by_vmax():
    slow = SystemParams(v_max_mps=12.0)
    assert propulsion.reference_speed(slow) == 12.0
    assert propulsion.min_energy_per_metre(slow) == pytest.approx(float(propulsion.propulsion_power(12.0, slow)) / 12)
    assert propulsion.min_energy_per_metre(slow) > propulsion.min_energy_per_metre(P)


def test_propulsion_matches_the_literal_formula():
    v = np.array([0.0, 3.0, 10.0, 25.0, 50.0])
    induced = P.pi_w * np.sqrt(np.sqrt(1 + v ** 4 / (4 * P.v0_mps ** 4)) - v ** 2 / (2 * P.v0_mps ** 2))
    literal = (P.p0_w * (1 + 3 * v ** 2 / P.u_tip_mps ** 2) + induced
               + 0.5 * P.d0 * P.rho_kgm3 * P.solidity * P.rotor_area_m2 * v ** 3)
    np.testing.assert_allclose(propulsion.propulsion_power(v, P), literal, rtol=1e-9)


def test_power_curve_shape_falls_then_rises():
    v = np.linspace(0, 40, 401)
    p = propulsion.propulsion_power(v, P)
    i = int(np.argmin(p))
    assert 0 < i < len(v) - 1
    assert np.all(np.diff(p[:i + 1]) <= 1e-9) and np.all(np.diff(p[i:]) >= -1e-9)


@pytest.mark.parametrize("h, mbps", [(0, 9.55), (100, 7.94), (300, 4.65), (500, 1.79), (1000, 0.25)])
def test_reference_rates(h, mbps):
    rate = channel.rate_per_gbs(np.array([[h, 0.0]]), np.array([[0.0, 0.0]]), P)
    assert rate[0, 0] / 1e6 == pytest.approx(mbps, abs=0.01)


def test_rate_formula_by_hand_at_300m():
    d = math.hypot(75.0, 300.0)
    theta = math.degrees(math.atan(75.0 / 300.0))
    los = 1 / (1 + math.exp(-(-3.684 + 0.43 * theta)))
    gamma = 10 ** (-50 / 10) / 10 ** ((-100 - 30) / 10)
    expected = los * 1e6 * math.log2(1 + gamma * 0.1 / d ** 2.2)
    got = channel.rate_per_gbs(np.array([300.0, 0.0]), np.array([[0.0, 0.0]]), P)
    assert float(got[0]) == pytest.approx(expected, rel=1e-12)


def test_rate_falls_with_distance_for_every_preset():
    h = np.linspace(0, 3000, 3001)
    for name in CHANNEL_PRESETS:
        r = channel.rate_from_geometry(h, SystemParams.with_channel(name))
        assert np.all(np.diff(r) < 0), name


def test_presets_order_suburban_best():
    h = np.array([300.0])
    rates = [channel.rate_from_geometry(h, SystemParams.with_channel(n))[0] for n in ("suburban", "urban", "dense-urban")]
    assert rates[0] > rates[1] > rates[2]


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(-3000, 3000), st.floats(-3000, 3000)), min_size=1, max_size=8),
       st.lists(st.tuples(st.floats(-3000, 3000), st.floats(-3000, 3000)), min_size=1, max_size=5))
def test_vectorised_equals_scalar(points, stations):
    q = np.array(points)
    g = np.array(stations)
    rates = channel.rate_per_gbs(q, g, P)
    best, idx = channel.best_gbs_rate(q, g, P)
    for i, pt in enumerate(q):
        for j, st_ in enumerate(g):
            h = math.hypot(*(pt - st_))
            assert rates[i, j] == pytest.approx(float(channel.rate_from_geometry(h, P)), rel=1e-12)
        assert best[i] == pytest.approx(rates[i].max()) and rates[i, idx[i]] == best[i]
    elev = channel.elevation_deg(q, g, P)
    assert np.all((elev > 0) & (elev <= 90))
    np.testing.assert_allclose(channel.distance_to_gbs(q, g, P) ** 2,
                               75.0 ** 2 + channel.horizontal_distance(q, g) ** 2, rtol=1e-12)


def test_computing_energy_dvfs():
    # 0.8 Mbit in 1 s at 1000 cycles/bit = 0.8 GHz: kappa f^3 = 1e-27 * 0.512e27 = 0.512 W for 1 s
    assert float(computing.computing_energy(0.8e6, 1.0, P)) == pytest.approx(0.512)
    assert float(computing.computing_power(0.8e6, P)) == pytest.approx(0.512)
    # spreading the same bits over twice the time costs a quarter of the energy (E ~ I^3 / delta^2)
    assert float(computing.computing_energy(0.8e6, 2.0, P)) == pytest.approx(0.128)
    assert float(computing.computing_energy(0.0, 0.0, P)) == 0.0
    assert float(computing.transmission_energy(10.0, P)) == pytest.approx(1.0)


def test_derived_params():
    assert P.uav_bits_per_s_max == pytest.approx(0.8e6)
    assert P.gbs_bits_per_s_max == pytest.approx(8e6)
    assert P.gamma == pytest.approx(1e8)
