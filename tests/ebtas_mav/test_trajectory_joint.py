"""The joint iterations of the leg optimiser (``TrajectoryOptions.blocks == "joint"``, ebtas_mav.trajectory.sca).

The joint block frees path, durations and airtime together, with the offloaded bits ``L <= phi rho`` bounded by
the SCA restriction of :func:`~ebtas_mav.trajectory.sca.joint_bound`.  Checked here: the bound itself against
the exact product, the refined coarse iterate that starts a finer level, the stopping rule, and whole legs
against the BCD of the paper (both pass the independent evaluator).
"""
from __future__ import annotations

import numpy as np
import pytest

from ebtas_mav.params import SystemParams
from ebtas_mav.trajectory import TrajectoryOptions, evaluate_segment, optimise_segment
from ebtas_mav.trajectory import sca
from ebtas_mav.trajectory.discretise import discretise

P = SystemParams()
MBIT = 1e6
GBS = np.array([[0.0, 134.0], [500.0, 134.0], [1000.0, 134.0], [250.0, 567.0], [750.0, 567.0], [250.0, -299.0]])
LEGS = [  # (start, end, Q)
    ((0.0, 0.0), (300.0, 0.0), 60 * MBIT),
    ((0.0, 0.0), (600.0, 200.0), 350 * MBIT),
    ((100.0, 100.0), (160.0, 120.0), 200 * MBIT),
    ((0.0, 0.0), (900.0, -100.0), 500 * MBIT),
]


def _bound(c: dict, phi: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """The right side of the joint block's link row, ``L <= bound(phi, rho)``, from joint_bound's coefficients."""
    square = (c["alpha"] * phi - c["inv_alpha"] * rho) ** 2
    return (c["s_alpha2"] * phi + c["s_inv_alpha2"] * rho - c["s2"] - square) / 4


def test_the_joint_bound_is_below_the_product_everywhere_and_touches_it_at_the_iterate():
    rng = np.random.default_rng(7)
    phi_k = rng.uniform(0.0, 2.0, (30, 3))
    phi_k[::4, 1] = 0.0                                   # GBSs without airtime yet in some slots
    rho_k = rng.uniform(0.01, 3.0, (30, 3))
    d_k = rng.uniform(0.1, 2.0, 30)
    c = sca.joint_bound(phi_k, rho_k, d_k)
    assert set(c) == set(sca.JOINT_BOUND_PARAMS)
    for _ in range(200):
        phi = rng.uniform(0.0, 4.0, phi_k.shape)
        rho = rng.uniform(0.0, 6.0, phi_k.shape)
        assert np.all(_bound(c, phi, rho) <= phi * rho + 1e-12)
    np.testing.assert_allclose(_bound(c, phi_k, rho_k), phi_k * rho_k, atol=1e-12)
    # first order at the iterate: the bound's slopes are the product's, rho_k and phi_k (an SCA step)
    h = 1e-6
    np.testing.assert_allclose((_bound(c, phi_k + h, rho_k) - _bound(c, phi_k - h, rho_k)) / (2 * h), rho_k,
                               rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose((_bound(c, phi_k, rho_k + h) - _bound(c, phi_k, rho_k - h)) / (2 * h), phi_k,
                               rtol=1e-6, atol=1e-8)


def test_every_joint_block_keeps_its_offload_within_airtime_times_the_true_rate(monkeypatch):
    """Each joint solve's L, before any repair, is at most phi times the true rate at the slot's worse end of the
    path it chose — the bound is a restriction, not a relaxation."""
    checked = 0
    real = sca._LegSolver.path_step

    def checking(self, it, joint=False):
        nonlocal checked
        status, new, surrogate = real(self, it, joint)
        if joint and new is not None and new.phi.any():
            r = self.rates(new.q)
            slot_rate = np.minimum(r[:-1], r[1:])
            assert np.all(new.L <= new.phi * slot_rate * (1 + 1e-5) + 1e-3 * self.u.bits)
            checked += 1
        return status, new, surrogate

    monkeypatch.setattr(sca._LegSolver, "path_step", checking)
    for start, end, q in LEGS:
        optimise_segment(start, end, q, GBS, P)
    assert checked >= 10


def test_a_refined_coarse_iterate_is_feasible_on_the_fine_slots_and_costs_the_same():
    start, end, q = LEGS[1]
    coarse_opts = TrajectoryOptions(delta_max_m=4 * P.delta_max_m, quantise_slots=False, coarse_levels=0)
    disc = discretise(np.array(start), np.array(end), q, GBS, P, coarse_opts)
    solver = sca._LegSolver(disc, q, GBS, P, coarse_opts, "coarse")
    it, _ = solver.solve()
    it = sca.repair_schedule(it, solver.rates(it.q), q, P)
    fine_disc = sca.refined_discretisation(disc, it.q, it.d, P.delta_max_m, 0.8)
    cuts = sca.slot_cuts(it.q, P.delta_max_m, 0.8)
    assert fine_disc.n_slots == cuts.sum() > disc.n_slots
    fine = sca.refined_iterate(it, fine_disc, cuts)
    coarse_e = sca.leg_energy(it.q, it.d, it.phi, it.I, P)
    fine_e = sca.leg_energy(fine.q, fine.d, fine.phi, fine.I, P)
    for key in ("flight", "transmission", "computing", "time"):
        assert fine_e[key] == pytest.approx(coarse_e[key], rel=1e-9, abs=1e-9)
    np.testing.assert_allclose(fine.L.sum(axis=0), it.L.sum(axis=0), rtol=1e-12)
    seg = sca.segment_of(fine, disc.gbs_indices, q, P, "a", "b", {})
    ev = evaluate_segment(seg, GBS, P, start_xy=start, end_xy=end)
    assert ev.ok, ev.violations
    assert np.linalg.norm(np.diff(fine.q, axis=0), axis=1).max() <= P.delta_max_m * (1 + 1e-9)


def test_the_geometric_stop_rule_stops_where_the_remaining_steps_are_within_the_tolerance():
    tol = 1e-3
    fast = [100.0, 90.0, 89.5]                 # steps 10 then 0.5: at ratio 0.05 the rest is ~0.026 < 0.09
    slow = [100.0, 99.0, 98.1]                 # steps 1 then 0.9: at ratio 0.9 the rest is ~8.1
    assert not sca.changed_little(fast, tol) and sca.changed_little(fast, tol, geometric=True)
    assert not sca.changed_little(slow, tol) and not sca.changed_little(slow, tol, geometric=True)
    growing = [100.0, 99.9, 99.0]              # a step larger than the one before predicts nothing
    assert not sca.changed_little(growing, tol, geometric=True)
    small = [100.0, 99.0, 98.95]               # the step rule's own stop holds under either rule
    assert sca.changed_little(small, tol) and sca.changed_little(small, tol, geometric=True)
    assert not sca.changed_little([100.0], tol, geometric=True)


@pytest.mark.parametrize("leg", LEGS, ids=["light", "heavy", "short", "long"])
def test_joint_iterations_match_the_papers_bcd_in_fewer_solves(leg):
    start, end, q = leg
    joint = optimise_segment(start, end, q, GBS, P)
    bcd = optimise_segment(start, end, q, GBS, P, options=TrajectoryOptions(blocks="bcd"))
    for seg in (joint, bcd):
        ev = evaluate_segment(seg, GBS, P, start_xy=start, end_xy=end)
        assert ev.ok, ev.violations
        assert ev.processed_bits >= q * (1 - 1e-4)
    assert joint.energy_j <= bcd.energy_j * 1.01
    assert joint.stats["block_solves"] < bcd.stats["block_solves"]


def test_the_reference_backend_runs_the_same_joint_iterations():
    start, end, q = LEGS[1]
    conic = optimise_segment(start, end, q, GBS, P)
    reference = optimise_segment(start, end, q, GBS, P, options=TrajectoryOptions(backend="cvxpy"))
    assert reference.energy_j == pytest.approx(conic.energy_j, rel=1e-4)
    assert reference.stats["block_solves"] == conic.stats["block_solves"]


@pytest.mark.parametrize("kwargs, word", [({"blocks": "admm"}, "blocks"), ({"stop_rule": "never"}, "stop_rule"),
                                          ({"level_schedule": "first"}, "level_schedule"),
                                          ({"coarse_max_iterations": 0}, "coarse_max_iterations")])
def test_unknown_iteration_options_are_refused_in_one_line(kwargs, word):
    from ebtas_mav.errors import ScenarioError

    with pytest.raises(ScenarioError) as err:
        TrajectoryOptions(**kwargs)
    assert word in str(err.value) and "\n" not in str(err.value)


def _schedule_solve(solver, it, dropped=None):
    """The schedule block at ``it``'s path, optionally without GBS column ``dropped`` (its rates zeroed)."""
    real = solver.rates
    if dropped is not None:
        def rates(q):
            r = real(q).copy()
            r[:, dropped] = 0.0
            return r
        solver.rates = rates
    try:
        status, new, _ = solver.schedule_step(it, solver.initial_linearisation())
    finally:
        solver.rates = real
    assert status == "optimal"
    return new, solver.block("schedule", solver.g)


@pytest.mark.parametrize("backend", ["conic", "cvxpy"])
def test_the_duals_price_airtime_to_a_left_out_gbs_as_the_schedule_block_values_it(backend):
    """Column generation's pricing (sca.airtime_reduced_cost) checked on the schedule block, which can use every
    GBS: with the GBS it used most left out, the duals must price that GBS's airtime below its cost, and putting
    it back must lower the optimum; at the full optimum no GBS it leaves unused may be priced below cost."""
    start, end, q = LEGS[1]
    opts = TrajectoryOptions(backend=backend)
    disc = discretise(np.array(start), np.array(end), q, GBS, P, opts)
    solver = sca._LegSolver(disc, q, GBS, P, opts, "leg")
    n, g = solver.n, solver.g
    it = sca._Iterate(q=disc.waypoints.copy(), d=disc.durations.copy(), phi=np.zeros((n, g)), L=np.zeros((n, g)),
                      O=np.zeros((n, g)), I=np.zeros(n))
    full, block = _schedule_solve(solver, it)
    full_objective = block.objective_value
    reduced, cost = sca.airtime_reduced_cost(block, solver.rates(it.q), solver.u)
    used = full.phi.sum(axis=0) > 1e-6 * full.d.sum()
    assert used.any()
    assert np.all(reduced[:, ~used] >= -1e-3 * cost[:, ~used])
    best = int(np.argmax(full.phi.sum(axis=0)))
    _, block = _schedule_solve(solver, it, dropped=best)
    assert block.objective_value > full_objective * (1 + 1e-4)
    reduced, cost = sca.airtime_reduced_cost(block, solver.rates(it.q)[:, [best]], solver.u)
    assert np.any(reduced < -1e-3 * cost)
