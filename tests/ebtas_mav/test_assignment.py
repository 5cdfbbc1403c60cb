"""Task assignment: D/Q/R features, P1, EBTAS (Algorithm 1), baselines, exhaustive reference, CLI.

Every expectation comes from an independent computation: loops written from MODEL.md's words, the paper's
matrix form of P1, hand arithmetic on a 4-point square, brute-force enumeration of partitions and of open paths.
"""
from __future__ import annotations

import dataclasses
import itertools
import json
import math

import numpy as np
import pytest

from ebtas_mav.assignment import (STRATEGIES, Assignment, EbtasStrategy, assignment_features, exhaustive_two_groups,
                                  get_strategy, neighbour_distance, neighbour_table,
                                  p1_objective, p1_of_labels, solve_open_mtsp)
from ebtas_mav.assignment.baselines import grid_shape, open_path_length
from ebtas_mav.assignment.base import canonical_labels
from ebtas_mav.assignment.ebtas import clustering_features, cluster_stats, modified_distance, shed_overflow
from ebtas_mav.assignment.features import default_half_side
from ebtas_mav.assignment.local_search import P1LocalSearch
from ebtas_mav.assignment.objective import mean_pairwise_abs_difference
from ebtas_mav.cli import main
from ebtas_mav.errors import AssignmentError
from ebtas_mav.generate import DEFAULT_ORIGIN, random_scenario
from ebtas_mav.params import SystemParams
from ebtas_mav.physics.channel import rate_from_geometry
from ebtas_mav.scenario import CruisePoint, GroundStation, Scenario, Uav, load_scenario

PAPER = ["paper-2uav-fig7", "paper-4uav-fig10", "paper-4uav-fig11"]


# ---------------------------------------------------------------------- helpers (independent references)
def scenario_of(xy, q_mbit=None, n_uavs=2, gbs=((0.0, 0.0),), starts=None, ends=None, c_max=None,
                params: SystemParams | None = None, name="test") -> Scenario:
    xy = np.asarray(xy, float)
    q = np.full(len(xy), 100.0) if q_mbit is None else np.asarray(q_mbit, float)
    points = tuple(CruisePoint(f"p{i}", float(x), float(y), float(qq)) for i, ((x, y), qq) in enumerate(zip(xy, q)))
    stations = tuple(GroundStation(f"g{i}", float(x), float(y)) for i, (x, y) in enumerate(gbs))
    starts = starts or [(0.0, 0.0)] * n_uavs
    ends = ends or [(1000.0, 1000.0)] * n_uavs
    uavs = tuple(Uav(chr(ord("a") + u), tuple(map(float, starts[u])), tuple(map(float, ends[u])))
                 for u in range(n_uavs))
    return Scenario(name=name, cruise_points=points, gbs=stations, uavs=uavs, origin=DEFAULT_ORIGIN,
                    params=params or SystemParams(), c_max_override=c_max)


def random_points(rng, k, side=1000.0):
    pts = []
    while len(pts) < k:
        p = rng.uniform(0, side, 2).round(1)
        if all(math.dist(p, q) >= 5 for q in pts):
            pts.append(p)
    return np.array(pts)


def reference_d(xy, labels, half_side):
    """D(i) from MODEL.md's words, with loops: per axis direction the nearest same-group point in that
    half-plane inside the 2d x 2d square; duplicates once; mean distance; d when the set is empty."""
    out = []
    tests = (lambda dx, dy: dx > 0, lambda dx, dy: dx < 0, lambda dx, dy: dy > 0, lambda dx, dy: dy < 0)
    for i, (xi, yi) in enumerate(xy):
        chosen = set()
        for test in tests:
            best = None
            for j, (xj, yj) in enumerate(xy):
                dx, dy = xj - xi, yj - yi
                if j == i or labels[j] != labels[i] or abs(dx) > half_side or abs(dy) > half_side or not test(dx, dy):
                    continue
                cand = (math.hypot(dx, dy), j)
                best = cand if best is None or cand < best else best
            if best is not None:
                chosen.add(best[1])
        dists = [math.dist(xy[i], xy[j]) for j in chosen]
        out.append(sum(dists) / len(dists) if dists else half_side)
    return np.array(out)


def reference_p1(d_norm, q_norm, r_norm, labels, n_groups, weights=(1.0, 1.0, 1.0)):
    """P1 with loops over groups and pairs: total D + weighted mean pair differences (MODEL.md)."""
    sums = [[sum(v[i] for i in range(len(labels)) if labels[i] == g) for g in range(n_groups)]
            for v in (d_norm, q_norm, r_norm)]
    pairs = list(itertools.combinations(range(n_groups), 2))
    total = sum(sums[0])
    for w, s in zip(weights, sums):
        if pairs:
            total += w * sum(abs(s[g] - s[h]) for g, h in pairs) / len(pairs)
    return total


def best_open_path(start, end, pts):
    """Shortest start -> every point of pts -> end (Held-Karp over subsets)."""
    n = len(pts)
    if n == 0:
        return math.dist(start, end)
    dp = {(1 << j, j): math.dist(start, pts[j]) for j in range(n)}
    for mask in range(1, 1 << n):
        for j in range(n):
            if (mask, j) in dp:
                for k in range(n):
                    if not mask & (1 << k):
                        key = (mask | (1 << k), k)
                        dp[key] = min(dp.get(key, math.inf), dp[(mask, j)] + math.dist(pts[j], pts[k]))
    return min(dp[((1 << n) - 1, j)] + math.dist(pts[j], end) for j in range(n))


def volume_imbalance(scenario, assignment):
    qs = [sum(scenario.point(p).q_bits for p in g) for g in assignment.groups.values()]
    return (max(qs) - min(qs)) / scenario.q_bits.sum()


@pytest.fixture(scope="module")
def paper(request):
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "examples"
    return {name: load_scenario(root / f"{name}.toml") for name in PAPER}


# ---------------------------------------------------------------------- features
@pytest.mark.parametrize("seed", range(6))
def test_neighbour_distance_matches_loops(seed):
    rng = np.random.default_rng(seed)
    k = int(rng.integers(5, 40))
    xy = random_points(rng, k)
    half = float(rng.choice([60.0, 150.0, 400.0, 2000.0]))      # from mostly isolated to the whole map
    table = neighbour_table(xy, half)
    batch = rng.integers(0, 3, size=(4, k))
    batch[0] = 0                                                  # the ungrouped D
    got = neighbour_distance(table, batch)
    for labels, row in zip(batch, got):
        np.testing.assert_allclose(row, reference_d(xy, labels, half), rtol=1e-12)
    np.testing.assert_allclose(neighbour_distance(table, batch[1]), got[1])


def test_neighbour_distance_rows_and_row_labels():
    rng = np.random.default_rng(3)
    xy = random_points(rng, 25)
    table = neighbour_table(xy, 300.0)
    labels = rng.integers(0, 3, 25)
    rows = np.array([[4, 25, 7], [0, 1, 25]])                     # 25 = padding row -> 0
    got = neighbour_distance(table, np.vstack([labels, labels]), rows)
    full = reference_d(xy, labels, 300.0)
    np.testing.assert_allclose(got, [[full[4], 0.0, full[7]], [full[0], full[1], 0.0]])
    # "D of point 4 if it were in group g": relabel it and recompute with loops
    for g in range(3):
        moved = labels.copy()
        moved[4] = g
        d = neighbour_distance(table, labels[None], np.array([[4]]), np.array([[g]]))
        assert d[0, 0] == pytest.approx(reference_d(xy, moved, 300.0)[4])


def test_one_point_nearest_in_two_directions_counts_once():
    # the paper's Fig. 2 case: the same point is nearest in X- and Y+
    xy = np.array([[0.0, 0.0], [-30.0, 40.0], [100.0, 0.0]])
    d = neighbour_distance(neighbour_table(xy, 200.0), np.zeros(3, dtype=int))
    assert d[0] == pytest.approx((50.0 + 100.0) / 2)              # set {p1 (50 m), p2 (100 m)}, p1 once


def test_default_square_and_normalisation():
    s = random_scenario(30, 3, 4)
    f = assignment_features(s)
    assert default_half_side(s) == pytest.approx(2 * s.map_side_m / math.sqrt(30))
    assert f.q_norm.mean() == pytest.approx(1.0) and f.r_norm.mean() == pytest.approx(1.0)
    d_all = reference_d(s.point_xy, np.zeros(30), default_half_side(s))
    assert f.d_scale == pytest.approx(d_all.mean())
    from ebtas_mav.physics.channel import best_gbs_rate

    np.testing.assert_allclose(f.rate_bps, best_gbs_rate(s.point_xy, s.gbs_xy, s.params)[0])


# ---------------------------------------------------------------------- P1
def test_p1_by_hand_on_a_square_of_four_points():
    """Unit square of side 100 m, one GBS at p0, Q = 100..400 Mbit; every value below is hand arithmetic."""
    s = scenario_of([(0, 0), (100, 0), (0, 100), (100, 100)], [100, 200, 300, 400],
                    params=SystemParams(neighbour_d_factor=10.0))  # square covers everything
    r0, r100, r141 = rate_from_geometry(np.array([0.0, 100.0, 100.0 * math.sqrt(2)]))
    r_mean = (r0 + 2 * r100 + r141) / 4
    # ungrouped: every point's X/Y neighbours are its two edge neighbours at 100 m -> D = 100, mean 100
    bottom_top = {"a": ("p0", "p1"), "b": ("p2", "p3")}
    # in a group of two edge neighbours each D is 100 -> normalised 1: total 4, equal sums
    # Q/250: a = 1.2, b = 2.8 -> 1.6; R: |(r0 + r100) - (r100 + r141)| / r_mean
    assert p1_objective(s, bottom_top) == pytest.approx(4 + 1.6 + abs(r0 - r141) / r_mean, rel=1e-12)
    diagonal = {"a": ("p0", "p3"), "b": ("p1", "p2")}
    # diagonal partners are 141.4 m apart -> D = sqrt(2) each; Q 2.0 vs 2.0; R |r0 + r141 - 2 r100| / r_mean
    assert p1_objective(s, diagonal) == pytest.approx(4 * math.sqrt(2) + abs(r0 + r141 - 2 * r100) / r_mean,
                                                      rel=1e-12)
    # a single group: no pairs, just the total D
    assert p1_objective(s, {"a": ("p0", "p1", "p2", "p3")}) == pytest.approx(4.0)


def test_p1_two_groups_equals_the_paper_matrix_form():
    """(P1) = ||D^T C||_1 + ||E (Y^T C O)||_1 with C the K x 2 0-1 matrix, written literally."""
    s = random_scenario(14, 2, 5)
    f = assignment_features(s)
    rng = np.random.default_rng(0)
    psi, v, w = 0.7, 1.3, 2.0
    f = dataclasses.replace(f, weights=(psi, v, w))
    for _ in range(10):
        labels = rng.integers(0, 2, 14)
        c = np.column_stack([labels == 0, labels == 1]).astype(float)
        d = f.d_norm(labels)
        y = np.column_stack([d, f.q_norm, f.r_norm])
        e = np.diag([psi, v, w])
        o = np.array([1.0, -1.0])
        expected = np.abs(d @ c).sum() + np.abs(e @ (y.T @ c @ o)).sum()
        assert float(p1_of_labels(f, labels, 2)) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("n_groups", [1, 3, 5])
def test_p1_n_groups_matches_loops(n_groups):
    s = random_scenario(25, n_groups, 8)
    f = assignment_features(s)
    rng = np.random.default_rng(n_groups)
    batch = rng.integers(0, n_groups, size=(5, 25))
    got = p1_of_labels(f, batch, n_groups)
    for labels, value in zip(batch, got):
        d = reference_d(s.point_xy, labels, f.table.half_side_m) / f.d_scale
        assert value == pytest.approx(reference_p1(d, f.q_norm, f.r_norm, labels, n_groups), rel=1e-10)


def test_mean_pairwise_abs_difference_matches_pairs():
    rng = np.random.default_rng(1)
    for n in range(1, 8):
        s = rng.normal(size=(3, n))
        ref = [np.mean([abs(a - b) for a, b in itertools.combinations(row, 2)]) if n > 1 else 0.0 for row in s]
        np.testing.assert_allclose(mean_pairwise_abs_difference(s), ref, atol=1e-12)


def test_p1_objective_rejects_incomplete_or_duplicated_groups(paper):
    s = paper["paper-2uav-fig7"]
    ids = s.point_ids
    with pytest.raises(AssignmentError, match="not assigned"):
        p1_objective(s, {"a": ids[:5], "b": ids[5:-1]})
    with pytest.raises(AssignmentError, match="assigned twice"):
        p1_objective(s, {"a": ids[:6], "b": ids[5:]})


# ---------------------------------------------------------------------- Algorithm 1 pieces
def test_cluster_variance_is_kappa_plus_m_nu_plus_n_varpi():
    """Eq. 17/18 with m = 2, n = 0.5: the cluster variance of the weighted features is the sum of the
    position variance (in units of d), m times the volume variance and n times the rate variance."""
    s = random_scenario(30, 3, 2)
    f = dataclasses.replace(assignment_features(s), variance_weights=(2.0, 0.5))
    fw = clustering_features(f)
    labels = np.arange(30) % 3
    _, _, var = cluster_stats(fw, labels, 3)
    d = f.table.half_side_m
    for g in range(3):
        m = labels == g
        kappa = ((f.xy[m] / d - (f.xy[m] / d).mean(0)) ** 2).sum(1).mean()
        expected = kappa + 2.0 * f.q_norm[m].var() + 0.5 * f.r_norm[m].var()
        assert var[g] == pytest.approx(expected, rel=1e-12)


def test_modified_distance_is_the_change_of_mean_cluster_variance():
    rng = np.random.default_rng(2)
    fw = rng.normal(size=(15, 4))
    n = 3
    labels = np.array([0, 1, 2] * 5)
    labels[[3, 7]] = -1                                           # two unassigned points

    def mean_var(lab):
        return np.mean([((fw[lab == g] - fw[lab == g].mean(0)) ** 2).sum(1).mean() for g in range(n)])

    got = modified_distance(fw, labels, n)
    before = mean_var(labels)
    for i in range(15):
        for j in range(n):
            moved = labels.copy()
            moved[i] = j
            assert got[i, j] == pytest.approx(mean_var(moved) - before, abs=1e-12)


def test_shed_overflow_moves_the_farthest_points_to_the_nearest_open_cluster():
    # cluster 0 has 5 points on a line at 0..4, cluster 1 one point at 10, cluster 2 one point at -8
    fw = np.array([[0.0], [1.0], [2.0], [3.0], [4.0], [10.0], [-8.0]])
    labels = np.array([0, 0, 0, 0, 0, 1, 2])
    out = shed_overflow(fw, labels, 3, c_max=3)
    # centre of cluster 0 is 2: the two farthest are 0 and 4 (tie broken by order: 0 first);
    # 0 is nearer cluster 2 (8 vs 10), 4 nearer cluster 1 (6 vs 12)
    assert out.tolist() == [2, 0, 0, 0, 1, 1, 2]
    assert np.bincount(out).max() <= 3


def test_local_search_ends_in_a_local_optimum():
    """No capacity-feasible single move or swap improves P1 after the search (checked by brute force)."""
    s = random_scenario(12, 3, 1)
    f = assignment_features(s)
    c_max = s.c_max
    labels0 = np.array([0, 1, 2] * 4)
    labels, p, _ = P1LocalSearch(f, 3, c_max, candidates=10_000).run(labels0)
    assert p == pytest.approx(float(p1_of_labels(f, labels, 3)), rel=1e-12)
    assert p <= float(p1_of_labels(f, labels0, 3))
    sizes = np.bincount(labels, minlength=3)
    neighbours = []
    for i in range(12):
        for g in range(3):
            if g != labels[i] and sizes[g] < c_max and sizes[labels[i]] > 1:
                m = labels.copy()
                m[i] = g
                neighbours.append(m)
    for i, j in itertools.combinations(range(12), 2):
        if labels[i] != labels[j]:
            m = labels.copy()
            m[i], m[j] = labels[j], labels[i]
            neighbours.append(m)
    assert p1_of_labels(f, np.array(neighbours), 3).min() >= p - 1e-9


def test_local_search_estimate_is_the_sum_update_it_claims():
    """The ranking estimate: exact Q/R sums, moved points take their D in the new group, others keep theirs."""
    from ebtas_mav.assignment.objective import group_sums, p1_from_sums

    for n in (2, 4, 7):
        s = random_scenario(40, n, 3)
        f = assignment_features(s)
        search = P1LocalSearch(f, n, s.c_max)
        rng = np.random.default_rng(n)
        labels = rng.integers(0, n, 40)
        x = search.x.copy()
        x[:, 0] = f.d_norm(labels)
        d_self = search._self_distance(labels, np.arange(40))
        sums = np.column_stack([group_sums(x[:, c], labels, n)[0] for c in range(3)])
        i = np.arange(40)
        g = (labels + 1) % n
        j = rng.permutation(40)
        est_move = search._estimate(sums, x, labels, i, g, None, d_self)
        keep = labels[j] != labels
        est_swap = search._estimate(sums, x, labels, i[keep], labels[j[keep]], j[keep], d_self)
        for t in range(40):
            moved = sums.copy()
            xi = x[t].copy()
            xi[0] = d_self[t, g[t]]
            moved[labels[t]] -= x[t]
            moved[g[t]] += xi
            assert est_move[t] == pytest.approx(float(p1_from_sums(*moved.T, f.weights)), abs=1e-9)
        for t, (a_pt, b_pt) in enumerate(zip(i[keep], j[keep])):
            ga, gb = labels[a_pt], labels[b_pt]
            swapped = sums.copy()
            xa, xb = x[a_pt].copy(), x[b_pt].copy()
            xa[0], xb[0] = d_self[a_pt, gb], d_self[b_pt, ga]
            swapped[ga] += xb - x[a_pt]
            swapped[gb] += xa - x[b_pt]
            assert est_swap[t] == pytest.approx(float(p1_from_sums(*swapped.T, f.weights)), abs=1e-9)


def test_iterated_local_search_keeps_sizes_and_never_worsens():
    from ebtas_mav.assignment.local_search import iterated_local_search

    s = random_scenario(30, 3, 7)
    f = assignment_features(s)
    search = P1LocalSearch(f, 3, s.c_max)
    start, p, _ = search.run(np.arange(30) % 3)
    runs = [iterated_local_search(search, start, p, np.random.default_rng(5), kicks=15) for _ in range(2)]
    (labels, p_ils), (labels2, _) = runs
    assert np.array_equal(labels, labels2)                                  # seeded: reproducible
    assert p_ils <= p and p_ils == pytest.approx(float(p1_of_labels(f, labels, 3)), rel=1e-12)
    assert np.bincount(labels, minlength=3).max() <= s.c_max and np.bincount(labels, minlength=3).min() >= 1


# ---------------------------------------------------------------------- strategies: contract
@pytest.mark.parametrize("name", ["ebtas", "region", "kmeans", "shortest"])
def test_every_strategy_assigns_each_point_once_within_capacity_and_is_deterministic(name, paper):
    for s in paper.values():
        a = get_strategy(name, seed=3).assign(s)
        assert isinstance(a, Assignment) and a.strategy == name
        assert list(a.groups) == [u.id for u in s.uavs]
        flat = [p for g in a.groups.values() for p in g]
        assert sorted(flat) == sorted(s.point_ids)                     # every point exactly once
        assert all(1 <= len(g) <= s.c_max for g in a.groups.values())
        assert a.p1 == pytest.approx(p1_objective(s, a.groups), rel=1e-12)
        assert get_strategy(name, seed=3).assign(s) == a              # same seed, same answer


@pytest.mark.parametrize("k, n", [(1, 1), (5, 1), (3, 3), (10, 10), (4, 3)])
@pytest.mark.parametrize("name", ["ebtas", "region", "kmeans", "shortest"])
def test_edge_sizes_one_uav_and_one_point_per_uav(name, k, n):
    s = random_scenario(k, n, 0)
    a = get_strategy(name).assign(s)
    assert sorted(p for g in a.groups.values() for p in g) == sorted(s.point_ids)
    assert all(1 <= len(g) <= s.c_max for g in a.groups.values())


def test_registry_names_and_errors():
    assert set(STRATEGIES) == {"ebtas", "region", "shortest", "kmeans"}
    with pytest.raises(AssignmentError, match="unknown assignment strategy 'nope'.*ebtas.*region"):
        get_strategy("nope")
    with pytest.raises(AssignmentError, match="restarts"):
        get_strategy("ebtas", restarts=0)
    with pytest.raises(AssignmentError, match="no_such_param"):
        get_strategy("region", no_such_param=1)


@pytest.mark.parametrize("name", ["ebtas", "region", "kmeans", "shortest"])
def test_bad_input_gives_an_assignment_error(name):
    xy = [(100, 100), (300, 500), (700, 200)]
    with pytest.raises(AssignmentError, match="4 UAVs but only 3 cruise points"):
        get_strategy(name).assign(scenario_of(xy, n_uavs=4))
    s = scenario_of(xy + [(900, 900), (500, 500)], n_uavs=2, c_max=2)
    with pytest.raises(AssignmentError, match="c_max 2 too small: 2 UAVs x 2 = 4 < 5"):
        get_strategy(name).assign(s)


def test_cli_prints_one_line_errors(tmp_path, capsys, examples_dir):
    assert main(["assign", str(examples_dir / "paper-2uav-fig7.toml"), "--strategy", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown assignment strategy 'nope'" in err[0]
    from ebtas_mav.scenario import save_scenario

    path = save_scenario(scenario_of([(100, 100), (300, 500)], n_uavs=3), tmp_path / "s.toml")
    assert main(["assign", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "3 UAVs but only 2 cruise points" in err[0]


@pytest.mark.parametrize("strategy", ["ebtas", "shortest"])
def test_cli_json_report(strategy, capsys, examples_dir, paper):
    s = paper["paper-4uav-fig11"]
    assert main(["assign", str(examples_dir / "paper-4uav-fig11.toml"), "--strategy", strategy, "--seed", "2",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    a = get_strategy(strategy, seed=2).assign(s)
    assert out["strategy"] == strategy and out["p1"] == pytest.approx(a.p1)
    assert [u["id"] for u in out["uavs"]] == list(a.groups)
    f = assignment_features(s)
    for u in out["uavs"]:
        idx = [s.point_index(p) for p in u["points"]]
        assert tuple(u["points"]) == a.groups[u["id"]]
        assert u["q_mbit"] == pytest.approx(sum(s.point(p).q_mbit for p in u["points"]))
        assert u["mean_rate_mbps"] == pytest.approx(f.rate_bps[idx].mean() / 1e6)
    assert sum(u["q_mbit"] for u in out["uavs"]) == pytest.approx(s.q_bits.sum() / 1e6)


def test_cli_text_report(capsys, examples_dir):
    assert main(["assign", str(examples_dir / "paper-2uav-fig7.toml"), "--strategy", "region"]) == 0
    out = capsys.readouterr().out
    assert "P1 = " in out and "region" in out
    lines = [line for line in out.splitlines() if line.startswith(("a ", "b "))]
    assert len(lines) == 2 and sum(int(line.split()[1]) for line in lines) == 20


# ---------------------------------------------------------------------- EBTAS quality
@pytest.mark.parametrize("layout", ["paper", "dense"])
@pytest.mark.parametrize("name", PAPER)
def test_ebtas_beats_region_and_kmeans_on_the_paper_scenarios(name, layout, paper):
    from ebtas_mav.generate import preset_scenario

    s = paper[name] if layout == "paper" else preset_scenario(name, layout="dense")
    ebtas = get_strategy("ebtas", seed=0).assign(s)
    for baseline in ("region", "kmeans"):
        other = get_strategy(baseline, seed=0).assign(s)
        assert ebtas.p1 < other.p1
        # On the dense 500 m lattice every point's best rate is 5-9 Mbit/s, so P1's rate term is small and the
        # volume balance decides it.  In the calibrated paper layout (3 GBSs) rates span 0.4-9 Mbit/s and P1
        # trades some volume balance for rate balance (fig11: 3.6 % imbalance against k-means' 3.0 %), so the
        # volume check belongs to the dense layout.
        if layout == "dense":
            assert volume_imbalance(s, ebtas) < volume_imbalance(s, other)


def test_assign_all_distinct_sorted_and_first_is_assign(paper):
    s = paper["paper-4uav-fig10"]
    strategy = EbtasStrategy(seed=1, restarts=8)
    all_ = strategy.assign_all(s)
    assert 1 <= len(all_) <= 8
    p1s = [a.p1 for a in all_]
    assert p1s == sorted(p1s)
    assert len({a.partition_key() for a in all_}) == len(all_)
    assert all_[0] == strategy.assign(s)


def test_ebtas_seed_matters_and_polish_only_improves(paper):
    s = random_scenario(60, 3, 11)
    results = {EbtasStrategy(seed=seed, restarts=1, polish=False).assign(s).partition_key() for seed in range(6)}
    assert len(results) > 1                                            # different seeds, different starts
    for seed in range(3):
        raw = EbtasStrategy(seed=seed, polish=False).assign_all(s)
        polished = EbtasStrategy(seed=seed).assign(s)
        assert polished.p1 <= raw[0].p1 + 1e-12


@pytest.mark.parametrize("seed", range(4))
def test_ebtas_is_close_to_the_exhaustive_optimum(seed):
    s = random_scenario(12, 2, 100 + seed)
    _, best, _ = exhaustive_two_groups(s)
    p = get_strategy("ebtas", seed=0).assign(s).p1
    assert best <= p + 1e-12                                           # the optimum is a lower bound
    assert p <= best * 1.05                                            # benchmarks/assignment.py: median 0 %


# ---------------------------------------------------------------------- exhaustive reference
def test_exhaustive_equals_enumeration_with_p1_objective():
    s = random_scenario(9, 2, 21)
    labels, best, count = exhaustive_two_groups(s)
    ids = s.point_ids
    values = []
    for r in range(1, 9):
        for group in itertools.combinations(range(9), r):
            if 0 not in group or max(r, 9 - r) > s.c_max:
                continue
            a = tuple(ids[i] for i in group)
            b = tuple(ids[i] for i in range(9) if i not in group)
            values.append(p1_objective(s, {"a": a, "b": b}))
    assert count == len(values)
    assert best == pytest.approx(min(values), rel=1e-12)
    assert float(p1_of_labels(assignment_features(s), labels, 2)) == pytest.approx(best, rel=1e-12)


@pytest.mark.slow
def test_ebtas_on_the_paper_2uav_scenario_is_within_one_percent_of_the_optimum(paper):
    s = paper["paper-2uav-fig7"]                                       # K = 20: 260 338 partitions, ~5 s
    _, best, _ = exhaustive_two_groups(s)
    p = get_strategy("ebtas", seed=0).assign(s).p1
    assert best <= p + 1e-12 and p <= best * 1.01


def test_exhaustive_refuses_large_or_multi_uav_cases():
    with pytest.raises(AssignmentError, match="K <= 20"):
        exhaustive_two_groups(random_scenario(21, 2, 0))
    with pytest.raises(AssignmentError, match="2 UAVs"):
        exhaustive_two_groups(random_scenario(10, 3, 0))


# ---------------------------------------------------------------------- baselines
def test_grid_shapes():
    assert grid_shape(2) == (2, 1) and grid_shape(4) == (2, 2) and grid_shape(3) == (3, 1)
    assert grid_shape(10) == (5, 2) and grid_shape(6) == (3, 2) and grid_shape(9) == (3, 3)


def test_region_halves_and_quadrants(paper):
    s = paper["paper-2uav-fig7"]                                       # map 0..2000 m
    a = get_strategy("region").assign(s)
    assert all(s.point(p).north_m >= 1000 for p in a.groups["a"])      # UAV a: upper half (paper Fig. 5a)
    assert all(s.point(p).north_m < 1000 for p in a.groups["b"])
    s4 = paper["paper-4uav-fig11"]
    a4 = get_strategy("region").assign(s4)
    quadrant = {"a": (False, True), "b": (True, True), "c": (False, False), "d": (True, False)}  # NW NE SW SE
    moved = 0
    for uid, pts in a4.groups.items():
        east, north = quadrant[uid]
        moved += sum((s4.point(p).east_m >= 1000) != east or (s4.point(p).north_m >= 1000) != north for p in pts)
    counts = np.bincount([(s4.point(p).east_m >= 1000) + 2 * (s4.point(p).north_m < 1000) for p in s4.point_ids],
                         minlength=4)
    assert moved == sum(max(0, c - s4.c_max) for c in counts)         # only the overflow left its quadrant


def test_region_gives_an_empty_region_a_point_and_respects_capacity():
    # every point in the lower half: UAV a (upper half) would get nothing
    xy = [(100 + 150 * i, 100 + 40 * (i % 3)) for i in range(6)]
    s = scenario_of(xy, n_uavs=2)
    a = get_strategy("region").assign(s)
    assert len(a.groups["a"]) >= 1 and all(len(g) <= s.c_max for g in a.groups.values())
    # the upper UAV takes the points nearest its half: first one at y = 180 (the empty block), then, since the
    # lower block holds 5 > c_max = 4, the other one at y = 180
    assert a.groups["a"] == ("p2", "p5")


def test_kmeans_finds_separated_blobs():
    rng = np.random.default_rng(4)
    centres = np.array([[200.0, 200.0], [800.0, 200.0], [500.0, 800.0]])
    xy = np.vstack([c + rng.uniform(-40, 40, size=(5, 2)) for c in centres])
    s = scenario_of(xy, n_uavs=3)
    a = get_strategy("kmeans", seed=0).assign(s)
    truth = {frozenset(f"p{i}" for i in range(5 * b, 5 * b + 5)) for b in range(3)}
    assert a.partition_key() == truth


def _brute_force_mtsp(xy, starts, ends, c_max):
    k = len(xy)
    best = math.inf
    for labels in itertools.product(range(len(starts)), repeat=k):
        groups = [[xy[i] for i in range(k) if labels[i] == u] for u in range(len(starts))]
        if any(len(g) == 0 or len(g) > c_max for g in groups):
            continue
        best = min(best, sum(best_open_path(starts[u], ends[u], g) for u, g in enumerate(groups)))
    return best


@pytest.mark.parametrize("seed", range(5))
def test_shortest_is_the_mtsp_optimum_on_tiny_cases(seed):
    rng = np.random.default_rng(seed)
    k = int(rng.integers(4, 8))
    xy = random_points(rng, k)
    s = scenario_of(xy, n_uavs=2, c_max=k - 1)                         # capacity not binding
    strategy = get_strategy("shortest")
    paths = strategy.paths(s)
    starts = [u.start for u in s.uavs]
    ends = [u.end for u in s.uavs]
    total = sum(open_path_length(np.vstack([starts[u], xy[p].reshape(-1, 2), ends[u]])) for u, p in enumerate(paths))
    assert total == pytest.approx(_brute_force_mtsp(xy, starts, ends, k - 1), rel=1e-5)
    assert all(len(p) >= 1 for p in paths)


def test_shortest_never_leaves_a_uav_empty():
    # points on the straight line from start to end: one UAV could take them all for sqrt(2) km and the other
    # fly nothing; with at least one point each, both fly the diagonal: 2 sqrt(2) km in total
    xy = [(100.0 * i, 100.0 * i) for i in range(1, 6)]
    s = scenario_of(xy, n_uavs=2, c_max=4)
    paths = get_strategy("shortest").paths(s)
    assert min(len(p) for p in paths) >= 1
    starts, ends = [u.start for u in s.uavs], [u.end for u in s.uavs]
    total = sum(open_path_length(np.vstack([starts[u], np.array(xy)[p], ends[u]])) for u, p in enumerate(paths))
    assert total == pytest.approx(2 * 1000 * math.sqrt(2), rel=1e-6)
    assert total == pytest.approx(_brute_force_mtsp(np.array(xy), starts, ends, 4), rel=1e-6)


def test_shortest_with_per_uav_starts_and_a_shared_end():
    rng = np.random.default_rng(9)
    xy = random_points(rng, 6)
    starts = [(0.0, 0.0), (1000.0, 0.0)]
    ends = [(500.0, 1000.0)] * 2
    s = scenario_of(xy, n_uavs=2, starts=starts, ends=ends, c_max=5)
    paths = get_strategy("shortest").paths(s)
    total = sum(open_path_length(np.vstack([starts[u], xy[p].reshape(-1, 2), ends[u]])) for u, p in enumerate(paths))
    assert total == pytest.approx(_brute_force_mtsp(xy, starts, ends, 5), rel=1e-5)
    with pytest.raises(AssignmentError, match="different starts AND different ends"):
        solve_open_mtsp(xy, np.array(starts), np.array([(0.0, 1000.0), (1000.0, 1000.0)]))


def test_shortest_respects_capacity(paper):
    for s in paper.values():
        paths = get_strategy("shortest").paths(s)
        assert sorted(i for p in paths for i in p) == list(range(s.n_points))
        assert all(1 <= len(p) <= s.c_max for p in paths)


def test_canonical_labels_identify_equal_partitions():
    assert canonical_labels(np.array([2, 2, 0, 1, 0])).tolist() == [0, 0, 1, 2, 1]
    assert (canonical_labels(np.array([1, 0, 1])) == canonical_labels(np.array([0, 1, 0]))).all()
