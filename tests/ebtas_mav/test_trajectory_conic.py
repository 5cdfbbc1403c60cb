"""The conic backend of the leg blocks (ebtas_mav.trajectory.conic) against cvxpy's build of the same blocks.

Every block the conic backend solves on a set of legs — schedule, path and joint blocks, with and without no-fly
corridors, with a time budget — is re-solved by cvxpy from the same parameter values; the optima must agree.
And whole legs solved both ways agree in energy and both pass the independent evaluator.
"""
from __future__ import annotations

import numpy as np
import pytest

from ebtas_mav.nofly import NoFlyMap, NoFlyZone
from ebtas_mav.params import SystemParams
from ebtas_mav.trajectory import TrajectoryOptions, evaluate_segment, optimise_segment
from ebtas_mav.trajectory import sca
from ebtas_mav.trajectory.conic import Affine, ConicProgram

P = SystemParams()
MBIT = 1e6
GBS = np.array([[0.0, 134.0], [500.0, 134.0], [1000.0, 134.0], [250.0, 567.0], [750.0, 567.0], [250.0, -299.0]])
ZONE = NoFlyMap([NoFlyZone("z", ((220.0, -60.0), (300.0, -60.0), (300.0, 60.0), (220.0, 60.0)), 10.0)])

LEGS = [  # (start, end, Q, options, no_fly)
    ((0.0, 0.0), (300.0, 0.0), 60 * MBIT, {}, None),
    ((0.0, 0.0), (600.0, 200.0), 350 * MBIT, {}, None),
    ((100.0, 100.0), (160.0, 120.0), 200 * MBIT, {}, None),                   # short leg, lots of data
    ((0.0, 0.0), (500.0, 0.0), 150 * MBIT, {}, ZONE),                         # around a zone
    ((0.0, 0.0), (400.0, 0.0), 120 * MBIT, {"time_budget_s": 40.0}, None),
]


def _record_conic_blocks(monkeypatch) -> list:
    calls = []
    real = sca._ConicBlock.solve

    def recording(self, values, solver):
        out = real(self, values, solver)
        calls.append((self.shape, dict(values), out[0], self.objective_value))
        return out

    monkeypatch.setattr(sca._ConicBlock, "solve", recording)
    return calls


def test_every_conic_block_has_the_optimum_cvxpy_finds_for_the_same_values(monkeypatch):
    calls = _record_conic_blocks(monkeypatch)
    for blocks in ("joint", "bcd"):
        for start, end, q, opts, zones in LEGS:
            optimise_segment(start, end, q, GBS, P, options=TrajectoryOptions(blocks=blocks, **opts), no_fly=zones)
    kinds = {(shape[3], shape[6] > 0, shape[5]) for shape, *_ in calls}
    assert {("schedule", False, False), ("path", False, False), ("path", True, False), ("joint", False, False),
            ("joint", True, False), ("joint", False, True), ("schedule", False, True)} <= kinds
    checked = 0
    for (n, g, u, kind, pieces, budget, corridor), values, status, objective in calls[::3]:
        assert status == "optimal"
        block = sca.build_block(n, g, u, kind, pieces, budget, corridor)
        block.solve(values, "CLARABEL")
        assert block.problem.status == "optimal"
        assert objective == pytest.approx(block.problem.value, rel=1e-5, abs=1e-7)   # Clarabel without refinement
        checked += 1
    assert checked >= 10


@pytest.mark.parametrize("leg", LEGS, ids=["light", "heavy", "short", "zone", "budget"])
def test_a_leg_solved_by_either_backend_has_the_same_energy_and_passes_the_evaluator(leg):
    start, end, q, opts, zones = leg
    segs = {b: optimise_segment(start, end, q, GBS, P, options=TrajectoryOptions(backend=b, **opts), no_fly=zones)
            for b in ("conic", "cvxpy")}
    for seg in segs.values():
        ev = evaluate_segment(seg, GBS, P, start_xy=start, end_xy=end, no_fly=zones)
        assert ev.ok, ev.violations
        assert ev.processed_bits >= q * (1 - 1e-4)
    assert segs["conic"].energy_j == pytest.approx(segs["cvxpy"].energy_j, rel=1e-3)


def test_the_builder_solves_a_small_program_with_a_known_answer():
    """min x + y  s.t.  ||(x - 1, y - 2)|| <= 1 : the optimum 3 - sqrt(2) at (1 - 1/sqrt2, 2 - 1/sqrt2)."""
    prog = ConicProgram()
    x = prog.var(2)
    prog.minimise(Affine.of(x))
    prog.soc(Affine.constant(1.0, 1), [Affine.of(x[:1]) - 1.0, Affine.of(x[1:]) - 2.0])
    sol = prog.solve()
    assert sol.status == "optimal"
    assert sol.objective == pytest.approx(3 - np.sqrt(2), abs=1e-7)
    np.testing.assert_allclose(sol.x, [1 - 2 ** -0.5, 2 - 2 ** -0.5], atol=1e-7)
    # hyperbolic rows: x^2 <= y z with y = 2, z = 8 and max x: x = 4
    prog = ConicProgram()
    v = prog.var(1)
    prog.minimise(Affine.of(v, -1.0))
    prog.hyperbolic(Affine.of(v), Affine.constant(2.0, 1), Affine.constant(8.0, 1))
    assert prog.solve().x[0] == pytest.approx(4.0, abs=1e-7)


@pytest.mark.parametrize("leg", LEGS[:4], ids=["light", "heavy", "short", "zone"])
def test_coarse_to_fine_is_no_worse_than_bcd_on_the_fine_slots_alone(leg):
    """The coarse solution is a feasible fine start (sca._coarse_to_fine): the refined leg must not cost more
    than BCD from the straight line on the fine slots (up to the stopping tolerance), and must pass the
    evaluator with slots no longer than Delta_max."""
    start, end, q, opts, zones = leg
    fine_only = optimise_segment(start, end, q, GBS, P, options=TrajectoryOptions(coarse_factor=1), no_fly=zones)
    refined = optimise_segment(start, end, q, GBS, P, options=TrajectoryOptions(coarse_factor=4, coarse_min_slots=8),
                               no_fly=zones)
    assert refined.stats.get("coarse_slots", 0) > 0
    ev = evaluate_segment(refined, GBS, P, start_xy=start, end_xy=end, no_fly=zones)
    assert ev.ok, ev.violations
    assert np.linalg.norm(np.diff(refined.waypoints, axis=0), axis=1).max() <= P.delta_max_m * (1 + 1e-6)
    assert refined.energy_j <= fine_only.energy_j * (1 + 2e-3)


@pytest.mark.parametrize("kwargs, word", [({"backend": "osqp"}, "backend"), ({"solver": "ECOS"}, "Clarabel"),
                                          ({"coarse_levels": -1}, "coarse_levels")])
def test_options_that_the_backends_cannot_honour_are_refused_in_one_line(kwargs, word):
    from ebtas_mav.errors import ScenarioError

    with pytest.raises(ScenarioError) as err:
        TrajectoryOptions(**kwargs)
    assert word in str(err.value) and "\n" not in str(err.value)
    TrajectoryOptions(backend="cvxpy", solver="ECOS")     # cvxpy takes any of its solvers


def _recorded_programs(monkeypatch, legs=LEGS[:2]) -> list:
    """The conic programs one leg's BCD builds, in order, per block (kind, GBS columns) and level."""
    programs = []
    real = sca.build_conic_block

    def recording(*args, **kwargs):
        prog, idx = real(*args, **kwargs)
        programs.append(((args[0], args[1], args[3]), prog))
        return prog, idx

    monkeypatch.setattr(sca, "build_conic_block", recording)
    for start, end, q, opts, zones in legs:
        optimise_segment(start, end, q, GBS, P, options=TrajectoryOptions(**opts), no_fly=zones)
    monkeypatch.undo()
    return programs


def test_a_layout_hands_clarabel_the_same_matrix_as_a_plain_coordinate_assembly(monkeypatch):
    import scipy.sparse as sp

    for _, prog in _recorded_programs(monkeypatch, LEGS[3:4])[::5]:
        rows, cols, vals = [], [], []
        b = np.zeros(prog.layout().n_rows)
        for expr, first, stride in prog._placed():
            row_of = first + stride * np.arange(expr.rows)
            b[row_of] = expr.const
            for i, c in expr.terms:
                rows.append(np.repeat(row_of, i.shape[1]))
                cols.append(i.reshape(-1))
                vals.append(-c.reshape(-1))
        plain = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                              shape=(len(b), prog.n_vars)).tocsc()
        c, c0, A, b_layout, cones = prog.assemble()
        assert abs(A - plain).max() <= 1e-12 * max(1.0, abs(plain).max())
        np.testing.assert_array_equal(b_layout, b)
        assert sum(k.dim for k in cones) == len(b)          # the cones cover every row, once


def test_a_session_updating_its_solver_finds_the_optimum_a_fresh_solver_finds(monkeypatch):
    """Consecutive programs of one block shape (one leg's iterations) solved by one ClarabelSession — its
    Clarabel solver updated in place — have the optima of fresh solves, and the session did update."""
    from ebtas_mav.trajectory.conic import ClarabelSession

    sessions: dict = {}
    updated = 0
    for key, prog in _recorded_programs(monkeypatch, LEGS[:4]):
        session = sessions.setdefault(key, ClarabelSession(sca._CONIC_SETTINGS))
        before = session.updates
        kept = session.solve(prog)
        fresh = prog.solve(sca._CONIC_SETTINGS)
        assert kept.status == fresh.status == "optimal"
        assert kept.objective == pytest.approx(fresh.objective, rel=1e-5, abs=1e-7)
        updated += session.updates - before
    assert updated >= 5


def test_a_session_given_a_program_of_another_structure_starts_afresh():
    from ebtas_mav.trajectory.conic import ClarabelSession

    def program(n: int, centre: float) -> ConicProgram:     # min sum x  s.t.  |x_i - centre| <= 1
        prog = ConicProgram()
        x = prog.var(n)
        prog.minimise(Affine.of(x))
        prog.soc(Affine.constant(1.0, n), [Affine.of(x) - centre])
        return prog

    session = ClarabelSession()
    assert session.solve(program(3, 2.0)).objective == pytest.approx(3.0, abs=1e-6)
    assert session.solve(program(3, 5.0)).objective == pytest.approx(12.0, abs=1e-6)   # updated in place
    assert session.updates == 1
    assert session.solve(program(4, 5.0)).objective == pytest.approx(16.0, abs=1e-6)   # new structure
    assert session.updates == 1


def test_a_leg_is_solved_bit_for_bit_alike_whatever_was_solved_before():
    """Each leg's blocks keep their own Clarabel solvers, so a leg's answer cannot depend on a worker's history."""
    first = optimise_segment(*LEGS[1][:3], GBS, P)
    optimise_segment(*LEGS[0][:3], GBS, P)
    optimise_segment(*LEGS[2][:3], GBS, P)
    again = optimise_segment(*LEGS[1][:3], GBS, P)
    for name in ("waypoints", "durations", "airtime", "bits_onboard", "bits_offloaded"):
        np.testing.assert_array_equal(getattr(first, name), getattr(again, name))
    assert first.energy_j == again.energy_j


def test_on_board_bits_are_spread_over_the_slots_in_proportion_to_their_durations(monkeypatch):
    """The conic blocks carry the on-board bits as one total (Hoelder); per slot the optimum is the share
    I[n] = I_tot delta[n] / T, so every slot computes at the same CPU frequency — checked on blocks whose slot
    durations differ, against cvxpy's per-slot optimum."""
    calls = _record_conic_blocks(monkeypatch)
    optimise_segment((0.0, 0.0), (600.0, 200.0), 350 * MBIT, GBS, P)
    monkeypatch.undo()
    checked = 0
    for (n, g, u, kind, pieces, budget, corridor), values, status, _ in calls:
        block = sca._ConicBlock(n, g, u, kind, pieces, budget, corridor)
        block.solve(values, "CLARABEL")
        d, onboard = block.value("d"), block.value("I")
        if onboard.sum() < 1e-3 or np.ptp(d) < 0.2 * d.mean():
            continue
        np.testing.assert_allclose(onboard / d, onboard.sum() / d.sum(), rtol=1e-9)
        if checked < 2 and n <= 40:
            reference = sca.build_block(n, g, u, kind, pieces, budget, corridor)
            reference.solve(values, "CLARABEL")
            ref_onboard = reference.value("I")
            assert onboard.sum() == pytest.approx(ref_onboard.sum(), rel=1e-3, abs=1e-4)
            np.testing.assert_allclose(ref_onboard / d, onboard.sum() / d.sum(), rtol=1e-3, atol=1e-4)
        checked += 1
    assert checked >= 3
