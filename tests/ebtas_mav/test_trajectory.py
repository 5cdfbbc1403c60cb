"""Leg trajectory optimisation (P3): each test checks the optimiser against an independent answer —
the physics (8.74 J/m), the fine-grid evaluator, brute-force sampling of the surrogates, or a second solver."""
from __future__ import annotations

import os
import pickle

import numpy as np
import pytest

from ebtas_mav.errors import SegmentInfeasibleError
from ebtas_mav.params import SystemParams
from ebtas_mav.physics.propulsion import (max_range_speed, min_energy_per_metre, propulsion_power,
                                          reference_speed)
from ebtas_mav.trajectory import (SegmentTrajectory, TrajectoryOptions, evaluate_segment, optimise_segment)
from ebtas_mav.trajectory import bounds, sca
from ebtas_mav.trajectory.discretise import discretise, point_segment_distance, straight_line_capacity_bits

P = SystemParams()
MBIT = 1e6
#: A honeycomb-ish patch of GBSs like the paper's (500 m spacing).
GBS = np.array([[0.0, 134.0], [500.0, 134.0], [1000.0, 134.0], [250.0, 567.0], [750.0, 567.0], [250.0, -299.0]])


def check_solved(seg: SegmentTrajectory, gbs: np.ndarray, params: SystemParams, start, end) -> None:
    """Everything a solved leg must hold, against the independent evaluator."""
    ev = evaluate_segment(seg, gbs, params, start_xy=start, end_xy=end)
    assert ev.ok, ev.violations
    assert ev.processed_bits >= seg.q_bits * (1 - 1e-4)
    assert ev.max_speed_mps <= params.v_max_mps * (1 + 1e-6)
    assert seg.energy_j == pytest.approx(ev.energy_j, rel=5e-3)
    assert seg.energy_flight_j == pytest.approx(ev.energy_flight_j, rel=5e-3)
    assert seg.energy_transmission_j == pytest.approx(ev.energy_transmission_j, rel=5e-3, abs=1e-9)
    assert seg.energy_computing_j == pytest.approx(ev.energy_computing_j, rel=5e-3, abs=1e-9)
    assert seg.time_s == pytest.approx(ev.time_s, rel=1e-9)
    if not seg.stats.get("shortcut"):
        # the convex model's own energy (with the slack and the rate surrogate) agrees too (on legs of a
        # fraction of a second the solver's absolute tolerance dominates: about a joule)
        assert seg.stats["model_energy_j"] == pytest.approx(ev.energy_j, rel=5e-3, abs=2.0)
    straight = float(np.linalg.norm(np.subtract(end, start)))
    assert ev.energy_flight_j >= straight * min_energy_per_metre(params) * (1 - 1e-9)
    np.testing.assert_array_equal(seg.waypoints[0], np.asarray(start, dtype=float))
    np.testing.assert_array_equal(seg.waypoints[-1], np.asarray(end, dtype=float))


# ---------------------------------------------------------------------------------------------- surrogates
@pytest.mark.parametrize("preset", ["suburban", "urban", "dense-urban"])
def test_rate_surrogate_is_below_the_rate_everywhere_and_tight_at_the_expansion_point(preset):
    p = SystemParams.with_channel(preset)
    rng = np.random.default_rng(1)
    s_k = np.concatenate([[0.0, 1.0], (rng.uniform(0, 1500, 60)) ** 2, np.linspace(0, 300, 31) ** 2])
    s = np.concatenate([np.linspace(0, 3000, 30001), rng.uniform(0, 20000, 2000)]) ** 2
    true = bounds.rate_of_squared_distance(s, p)[:, None]
    lb = bounds.rate_lower_bound(s[:, None], s_k[None, :], p)
    assert np.all(lb <= true + 1e-9 * true.max())
    at_k = bounds.rate_lower_bound(s_k, s_k, p)
    np.testing.assert_allclose(at_k, bounds.rate_of_squared_distance(s_k, p), rtol=1e-12)
    # concave and non-increasing in s (so concave in q): slopes non-negative, left <= right
    _, c_left, c_right = bounds.rate_bound_slopes(s_k, p)
    assert np.all(c_left >= 0) and np.all(c_left <= c_right)


def test_suburban_rate_is_convex_in_squared_distance_so_the_surrogate_is_the_tangent():
    assert bounds.rate_is_convex_in_squared_distance(P)
    assert not bounds.rate_is_convex_in_squared_distance(SystemParams.with_channel("urban"))
    s_k = np.array([50.0, 200.0, 700.0]) ** 2
    _, c_left, c_right = bounds.rate_bound_slopes(s_k, P)
    h = 1e-3 * s_k
    numeric = -(bounds.rate_of_squared_distance(s_k + h, P) - bounds.rate_of_squared_distance(s_k - h, P)) / (2 * h)
    np.testing.assert_allclose(c_left, numeric, rtol=1e-4)
    np.testing.assert_allclose(c_right, numeric, rtol=1e-4)


def test_induced_slack_reproduces_the_propulsion_model():
    """w = delta y solves delta^4/w^2 = w^2 + l^2/v0^2, and the split P0/Pi/parasite terms sum to eq. 7."""
    v = np.linspace(0.0, 30.0, 61)
    delta = np.full_like(v, 1.7)
    length = v * delta
    w = bounds.induced_slack(length, delta, P)
    np.testing.assert_allclose(delta ** 4 / w ** 2, w ** 2 + length ** 2 / P.v0_mps ** 2, rtol=1e-10)
    blade = P.p0_w * delta * (1 + 3 * v ** 2 / P.u_tip_mps ** 2)
    drag = 0.5 * P.d0 * P.rho_kgm3 * P.solidity * P.rotor_area_m2 * length ** 3 / delta ** 2
    np.testing.assert_allclose(blade + P.pi_w * w + drag, delta * propulsion_power(v, P), rtol=1e-10)


# ---------------------------------------------------------------------------------------------- zero data
@pytest.mark.parametrize("v_max", [20.0, 15.0])
def test_zero_data_solve_is_the_straight_line_at_max_range_speed(v_max):
    p = P.replace(v_max_mps=v_max)
    start, end = np.array([10.0, -20.0]), np.array([560.0, 230.0])
    seg = optimise_segment(start, end, 0.0, GBS, p, options=TrajectoryOptions(shortcut_zero_data=False))
    length = float(np.linalg.norm(end - start))
    assert not seg.stats["shortcut"] and seg.stats["iterations"] >= 1
    assert point_segment_distance(seg.waypoints, start, end).max() < 0.5
    np.testing.assert_allclose(seg.speeds, min(max_range_speed(p), v_max), rtol=0.02)
    assert seg.energy_j == pytest.approx(length * min_energy_per_metre(p), rel=0.01)
    if v_max == 20.0:
        assert seg.energy_j == pytest.approx(length * 8.7355, rel=0.01)
    assert seg.bits_offloaded.sum() < 1.0 and seg.airtime.sum() < 1e-6
    check_solved(seg, GBS, p, start, end)


def test_zero_data_shortcut_is_cheap_and_exact():
    start, end = np.array([0.0, 0.0]), np.array([300.0, 400.0])
    seg = optimise_segment(start, end, 0.0, GBS, P, from_id="a", to_id="b")
    assert seg.stats["shortcut"] and seg.stats["iterations"] == 0
    np.testing.assert_allclose(seg.speeds, reference_speed(P))
    assert seg.energy_j == pytest.approx(500.0 * min_energy_per_metre(P), rel=1e-12)
    assert seg.slot_lengths.max() <= P.delta_max_m
    check_solved(seg, GBS, P, start, end)


# ---------------------------------------------------------------------------------------------- solved legs
LEGS = [
    # (start, end, Q Mbit, params)
    ((0.0, 0.0), (600.0, 0.0), 150.0, P),
    ((100.0, 50.0), (400.0, 300.0), 350.0, P),
    ((0.0, 0.0), (3.0, 0.0), 40.0, P),                     # a very short leg
    ((250.0, 100.0), (250.0, 100.0), 20.0, P),             # zero length: process while hovering
    ((900.0, 300.0), (700.0, 150.0), 5.0, P),              # little data: on board suffices
    ((0.0, 0.0), (500.0, 200.0), 250.0, SystemParams.with_channel("urban")),
    ((0.0, 0.0), (400.0, 0.0), 200.0, P.replace(v_max_mps=50.0)),
]


@pytest.mark.parametrize("start,end,q_mbit,params", LEGS)
def test_every_solved_leg_passes_the_independent_evaluator(start, end, q_mbit, params):
    seg = optimise_segment(start, end, q_mbit * MBIT, GBS, params, from_id="s1", to_id="s2")
    check_solved(seg, GBS, params, start, end)
    hist = np.asarray(seg.stats["objective_history_j"])
    # the objective never increases over BCD iterations (within solver tolerance)
    assert np.all(np.diff(hist) <= 1e-6 * hist[:-1] + 1e-3)   # solver tolerance: 1e-6 rel, 1 mJ abs
    assert seg.stats["iterations"] == len(hist) <= TrajectoryOptions().max_iterations
    assert seg.stats["solve_time_s"] > 0
    assert seg.slot_lengths.max() <= params.delta_max_m * (1 + 1e-6)


def test_leg_without_any_gbs_processes_on_board():
    start, end = np.array([0.0, 0.0]), np.array([200.0, 0.0])
    seg = optimise_segment(start, end, 30 * MBIT, np.zeros((0, 2)), P)
    assert seg.gbs_indices.shape == (0,) and seg.airtime.shape == (seg.n_slots, 0)
    assert seg.bits_onboard.sum() == pytest.approx(30 * MBIT, rel=1e-4)
    # on board at most f_U/C_U: the leg takes at least Q / 0.8 Mbit/s
    assert seg.time_s >= 30 * MBIT / P.uav_bits_per_s_max * (1 - 1e-6)
    check_solved(seg, np.zeros((0, 2)), P, start, end)


def test_data_on_the_straight_line_costs_almost_nothing_extra():
    """A leg passing over a GBS with modest data: the max-range straight flight already processes it."""
    start, end = np.array([0.0, 134.0]), np.array([500.0, 134.0])
    disc = discretise(start, end, 1.0, GBS, P, TrajectoryOptions())
    capacity = straight_line_capacity_bits(disc.waypoints, disc.durations, GBS[disc.gbs_indices], P)
    seg = optimise_segment(start, end, 0.5 * capacity, GBS, P)
    check_solved(seg, GBS, P, start, end)
    assert seg.energy_j <= 500.0 * min_energy_per_metre(P) * 1.002


def test_large_data_far_from_every_gbs_bends_the_path_towards_one_and_slows_near_it():
    """Figs. 7-9: with a large Q on a leg far from the GBSs, the UAV detours to a GBS and lingers there."""
    gbs = np.array([[300.0, 260.0], [1400.0, 900.0]])
    start, end = np.array([0.0, 0.0]), np.array([600.0, 0.0])
    q = 500 * MBIT
    seg = optimise_segment(start, end, q, gbs, P)
    check_solved(seg, gbs, P, start, end)
    straight_closest = point_segment_distance(gbs[:1], start, end)[0]
    closest = np.linalg.norm(seg.waypoints - gbs[0], axis=1).min()
    assert closest < 0.5 * straight_closest
    # the straight line flown in the same total time could offload less than this schedule did
    n = seg.n_slots
    straight = start + np.linspace(0, 1, n + 1)[:, None] * (end - start)
    cap = straight_line_capacity_bits(straight, np.full(n, seg.time_s / n), gbs, P) - P.uav_bits_per_s_max * seg.time_s
    assert seg.bits_gbs_processed.sum() > cap
    # clearly slower near the GBS than at the leg's ends (about 9 against 15 m/s)
    mid = 0.5 * (seg.waypoints[1:] + seg.waypoints[:-1])
    near = np.linalg.norm(mid - gbs[0], axis=1) < closest + 40.0
    assert seg.speeds[near].mean() < 0.7 * min(seg.speeds[0], seg.speeds[-1])


# ---------------------------------------------------------------------------------------------- interface
def test_result_is_picklable_and_names_its_leg():
    seg = optimise_segment((0.0, 0.0), (300.0, 100.0), 80 * MBIT, GBS, P, from_id="s3", to_id="s9")
    back = pickle.loads(pickle.dumps(seg))
    assert (back.from_id, back.to_id, back.q_bits) == ("s3", "s9", 80 * MBIT)
    np.testing.assert_array_equal(back.waypoints, seg.waypoints)
    assert back.energy_j == seg.energy_j and back.stats["iterations"] == seg.stats["iterations"]
    n, g = seg.n_slots, len(seg.gbs_indices)
    assert seg.waypoints.shape == (n + 1, 2) and seg.durations.shape == (n,)
    assert seg.airtime.shape == seg.bits_offloaded.shape == seg.bits_gbs_processed.shape == (n, g)
    assert seg.bits_onboard.shape == (n,) and seg.speeds.shape == (n,)
    assert g == P.gbs_per_slot
    assert seg.energy_j == pytest.approx(seg.energy_flight_j + seg.energy_transmission_j + seg.energy_computing_j)
    assert seg.processed_bits == pytest.approx(seg.bits_onboard.sum() + seg.bits_gbs_processed.sum())
    for key in ("iterations", "objective_history_j", "solve_time_s", "compile_time_s", "solver_time_s", "status"):
        assert key in seg.stats


def test_gbs_subset_is_the_nearest_to_the_leg_and_configurable():
    start, end = np.array([0.0, 0.0]), np.array([500.0, 0.0])
    seg = optimise_segment(start, end, 50 * MBIT, GBS, P, options=TrajectoryOptions(max_gbs=2))
    dist = point_segment_distance(GBS, start, end)
    assert sorted(seg.gbs_indices.tolist()) == sorted(np.argsort(dist)[:2].tolist())
    check_solved(seg, GBS, P, start, end)


def test_slot_count_grows_with_length_and_with_a_needed_detour():
    opts = TrajectoryOptions(quantise_slots=False)
    short = discretise((0, 0), (200, 0), 0.0, GBS, P, opts)
    long = discretise((0, 0), (1200, 0), 0.0, GBS, P, opts)
    assert long.n_slots > short.n_slots
    assert long.n_slots * P.delta_max_m * opts.slot_fill >= 1200
    far_gbs = np.array([[300.0, 400.0]])
    light = discretise((0, 0), (600, 0), 1 * MBIT, far_gbs, P, opts)
    heavy = discretise((0, 0), (600, 0), 400 * MBIT, far_gbs, P, opts)
    assert heavy.n_slots > light.n_slots


def test_compiled_problems_are_reused_for_legs_of_one_shape():
    opts = TrajectoryOptions(min_slots=10, max_slots=10, quantise_slots=False, backend="cvxpy", coarse_factor=1)
    first = optimise_segment((0, 0), (150, 0), 60 * MBIT, GBS, P, options=opts)
    second = optimise_segment((500, 0), (650, 40), 90 * MBIT, GBS, P, options=opts)
    assert first.n_slots == second.n_slots == 10
    assert second.stats["compile_time_s"] == 0.0 and sca.compiled_blocks()
    for block in sca.compiled_blocks().values():
        assert block.problem.is_dcp(dpp=True)


def test_the_compiled_problem_cache_keeps_only_the_most_recent_shapes(monkeypatch):
    monkeypatch.setattr(sca, "CACHE_MAX_BLOCKS", 3)
    sca.clear_cache()
    for slots in (8, 10, 12):
        opts = TrajectoryOptions(min_slots=slots, max_slots=slots, quantise_slots=False, backend="cvxpy",
                                 coarse_factor=1)
        optimise_segment((0, 0), (150, 0), 60 * MBIT, GBS, P, options=opts)
        assert len(sca.compiled_blocks()) <= 3
    shapes = {key[1] for key in sca.compiled_blocks()}
    assert 12 in shapes and 8 not in shapes
    sca.clear_cache()


def test_time_budget_that_cannot_be_met_raises_a_project_error_naming_the_leg():
    opts = TrajectoryOptions(time_budget_s=5.0)
    with pytest.raises(SegmentInfeasibleError) as err:
        optimise_segment((0, 0), (50, 0), 400 * MBIT, GBS, P, from_id="s4", to_id="s7", options=opts)
    msg = str(err.value)
    assert "s4 -> s7" in msg and "400.000 Mbit" in msg and "time budget 5.0 s" in msg


def test_a_feasible_time_budget_is_respected():
    opts = TrajectoryOptions(time_budget_s=30.0)
    seg = optimise_segment((0, 0), (300, 0), 150 * MBIT, GBS, P, options=opts)
    assert seg.time_s <= 30.0 * (1 + 1e-6)
    check_solved(seg, GBS, P, (0, 0), (300, 0))


@pytest.mark.parametrize("q", [-1.0, float("nan")])
def test_invalid_data_volume_raises(q):
    with pytest.raises(SegmentInfeasibleError, match="s1 -> s2"):
        optimise_segment((0, 0), (10, 0), q, GBS, P, from_id="s1", to_id="s2")


# ---------------------------------------------------------------------------------------------- evaluator
def test_evaluator_catches_what_the_optimiser_must_not_do():
    """The evaluator is not vacuous: corrupting a valid schedule trips the matching check."""
    import dataclasses

    start, end = (0.0, 0.0), (400.0, 0.0)
    seg = optimise_segment(start, end, 150 * MBIT, GBS, P)
    assert evaluate_segment(seg, GBS, P).ok
    k, g = np.unravel_index(np.argmax(seg.bits_offloaded), seg.bits_offloaded.shape)

    def corrupt(**fields):
        return evaluate_segment(dataclasses.replace(seg, **fields), GBS, P, start_xy=start, end_xy=end)

    more_l = seg.bits_offloaded.copy()
    more_l[k, g] *= 1.01
    assert any("link" in v for v in corrupt(bits_offloaded=more_l).violations)
    early = seg.bits_gbs_processed.copy()
    first = np.flatnonzero(seg.bits_offloaded[:, g] > 1)[0]
    early[first, g] += seg.bits_offloaded[first, g] + 1e4
    assert any("causality" in v for v in corrupt(bits_gbs_processed=early).violations)
    fast = seg.durations.copy()
    fast[0] = seg.slot_lengths[0] / (P.v_max_mps * 1.05)
    assert any("V_max" in v for v in corrupt(durations=fast).violations)
    air = seg.airtime.copy()
    air[k] += seg.durations[k]
    assert any("TDMA" in v for v in corrupt(airtime=air).violations)
    short = dataclasses.replace(seg, bits_onboard=seg.bits_onboard * 0, bits_gbs_processed=seg.bits_gbs_processed * 0.9)
    assert any("latency" in v for v in evaluate_segment(short, GBS, P).violations)
    moved = seg.waypoints.copy()
    moved[-1] += 1.0
    assert any("ends" in v for v in corrupt(waypoints=moved).violations)


def test_evaluator_energy_is_the_propulsion_integral_of_the_flown_path():
    """An independent figure: a hand-made two-slot leg at known speeds."""
    wp = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 50.0]])
    d = np.array([10.0, 5.0])
    z = np.zeros((2, 1))
    seg = SegmentTrajectory("a", "b", 0.0, wp, d, np.array([0]), z, np.zeros(2), z, z, 0.0, 0, 0, 0, 0, 15.0)
    ev = evaluate_segment(seg, GBS, P, delta_max_m=100.0)
    expect = 10.0 * float(propulsion_power(10.0, P)) + 5.0 * float(propulsion_power(10.0, P))
    assert ev.energy_flight_j == pytest.approx(expect, rel=1e-12)
    assert ev.ok and ev.max_speed_mps == pytest.approx(10.0)


def test_long_leg_beyond_the_dpp_threshold_is_solved_without_compiling():
    start, end = np.array([0.0, 0.0]), np.array([1400.0, 300.0])
    opts = TrajectoryOptions(dpp_max_slots=32, backend="cvxpy")
    seg = optimise_segment(start, end, 250 * MBIT, GBS, P, options=opts)
    assert seg.n_slots > 32
    shapes = [block.use_dpp for key, block in sca.compiled_blocks().items() if key[1] == seg.n_slots]
    assert shapes and not any(shapes)
    check_solved(seg, GBS, P, start, end)
    # the same leg through the DPP-compiled problem: the same answer
    same = optimise_segment(start, end, 250 * MBIT, GBS, P, options=TrajectoryOptions(dpp_max_slots=256,
                                                                                         backend="cvxpy"))
    assert same.n_slots == seg.n_slots and same.stats["compile_time_s"] > 0
    assert same.energy_j == pytest.approx(seg.energy_j, rel=2e-3)


def test_slot_cap_never_makes_slots_longer_than_delta_max():
    disc = discretise((0, 0), (1000, 300), 0.0, GBS, P, TrajectoryOptions(max_slots=16))
    assert disc.n_slots >= np.hypot(1000, 300) / P.delta_max_m
    assert np.linalg.norm(np.diff(disc.waypoints, axis=0), axis=1).max() <= P.delta_max_m


def test_legs_can_be_solved_from_several_threads_at_once():
    """The planner may use a thread pool: compiled problems are per thread, so concurrent legs do not collide."""
    from concurrent.futures import ThreadPoolExecutor

    legs = [((0.0, 0.0), (200.0 + 10 * k, 30.0), (60 + 10 * k) * MBIT) for k in range(4)]
    opts = TrajectoryOptions(min_slots=16, max_slots=16, quantise_slots=False)
    with ThreadPoolExecutor(max_workers=2) as pool:
        segs = list(pool.map(lambda leg: optimise_segment(*leg[:2], leg[2], GBS, P, options=opts), legs))
    for (start, end, _), seg in zip(legs, segs):
        check_solved(seg, GBS, P, start, end)
        alone = optimise_segment(start, end, seg.q_bits, GBS, P, options=opts)
        assert alone.energy_j == pytest.approx(seg.energy_j, rel=1e-6)


def test_a_leg_is_bit_for_bit_reproducible_whatever_was_solved_before():
    opts = TrajectoryOptions(min_slots=12, max_slots=12, quantise_slots=False)
    leg = ((0.0, 0.0), (180.0, 60.0), 120 * MBIT)
    sca.clear_cache()
    fresh = optimise_segment(*leg[:2], leg[2], GBS, P, options=opts)
    optimise_segment((50.0, 0.0), (200.0, -40.0), 300 * MBIT, GBS, P, options=opts)   # same shape, other data
    again = optimise_segment(*leg[:2], leg[2], GBS, P, options=opts)
    np.testing.assert_array_equal(fresh.waypoints, again.waypoints)
    np.testing.assert_array_equal(fresh.durations, again.durations)
    np.testing.assert_array_equal(fresh.bits_offloaded, again.bits_offloaded)
    assert fresh.energy_j == again.energy_j


def test_only_the_cvxpy_reference_backend_imports_cvxpy():
    import subprocess
    import sys

    code = ("import sys; from ebtas_mav.trajectory import SegmentTrajectory, TrajectoryOptions, evaluate_segment; "
            "from ebtas_mav.trajectory import optimise_segment, sca; assert 'cvxpy' not in sys.modules; "
            "from ebtas_mav.params import SystemParams; "
            "sca.build_block(4, 1, sca.ScaledUnits.of(SystemParams(), 10.0), 'schedule'); "
            "assert 'cvxpy' in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)


from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402


#: Random legs per run (raise it locally: EBTAS_HYPOTHESIS_EXAMPLES=200 pytest -k random_legs).
RANDOM_LEG_EXAMPLES = int(os.environ.get("EBTAS_HYPOTHESIS_EXAMPLES", "8"))


@settings(max_examples=RANDOM_LEG_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(x=st.floats(-300, 300), y=st.floats(-300, 300), length=st.floats(0.0, 500.0), angle=st.floats(0, 6.283),
       q_mbit=st.floats(0.0, 300.0), spacing=st.floats(250.0, 900.0))
def test_random_legs_always_pass_the_evaluator(x, y, length, angle, q_mbit, spacing):
    start = np.array([x, y])
    end = start + length * np.array([np.cos(angle), np.sin(angle)])
    gbs = spacing * np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.87], [-0.5, 0.87], [-1.0, 0.0], [0.5, -0.87]])
    seg = optimise_segment(start, end, q_mbit * MBIT, gbs, P, options=TrajectoryOptions(shortcut_zero_data=False))
    check_solved(seg, gbs, P, start, end)
    hist = np.asarray(seg.stats["objective_history_j"])
    assert np.all(np.diff(hist) <= 1e-6 * hist[:-1] + 1e-3)   # solver tolerance: 1e-6 rel, 1 mJ abs
