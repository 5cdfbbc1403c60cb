"""Open asymmetric path solvers: exact against brute force, heuristics against exact, and their contracts."""
from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ebtas_mav.generate import honeycomb
from ebtas_mav.params import SystemParams
from ebtas_mav.routing.tsp import (EXACT_MAX_INNER, held_karp_open_path, improve_open_path, lkh_open_path,
                                   local_search_open_path, nearest_neighbour_path, path_cost, solve_open_path)
from ebtas_mav.routing.weights import hybrid_weights

GBS = honeycomb(2000.0, 500.0)


def brute_force(w, start, end):
    n = len(w)
    inner = [i for i in range(n) if i not in (start, end)]
    return min(path_cost(w, [start, *p, end]) for p in itertools.permutations(inner))


def random_asymmetric(rng, n):
    return rng.uniform(1.0, 100.0, (n, n)) * rng.choice([1.0, 3.0], (n, n))


def paper_like(rng, inner):
    """Hybrid W of uniform points in a 2 km map, Q uniform 50..500 Mbit, start and end at opposite corners."""
    xy = np.vstack([[0.0, 0.0], rng.uniform(0, 2000, (inner, 2)), [2000.0, 2000.0]])
    q = np.r_[0.0, rng.uniform(50e6, 500e6, inner), 0.0]
    return hybrid_weights(xy, q, GBS, SystemParams())


def assert_is_open_path(path, n, start, end):
    assert path[0] == start and path[-1] == end
    assert sorted(path) == list(range(n))


@pytest.mark.parametrize("n", range(2, 10))
def test_exact_equals_brute_force(n):
    rng = np.random.default_rng(100 + n)
    for trial in range(4):
        w = random_asymmetric(rng, n)
        start, end = rng.choice(n, 2, replace=False)
        path = held_karp_open_path(w, start, end)
        assert_is_open_path(path, n, start, end)
        assert path_cost(w, path) == pytest.approx(brute_force(w, start, end), rel=1e-12)


def test_exact_honours_forbidden_edges():
    rng = np.random.default_rng(1)
    w = random_asymmetric(rng, 8)
    w[rng.random((8, 8)) < 0.3] = np.inf
    w[0, 1] = w[1, 2] = w[2, 3] = w[3, 4] = w[4, 5] = w[5, 6] = w[6, 7] = 1e3   # one finite path at least
    path = held_karp_open_path(w, 0, 7)
    assert np.isfinite(path_cost(w, path))
    assert path_cost(w, path) == pytest.approx(brute_force(w, 0, 7))


def test_no_finite_path_is_an_error():
    w = np.ones((5, 5))
    w[:, 3] = np.inf                         # node 3 cannot be entered
    for method in ("exact", "lkh", "local"):
        with pytest.raises(ValueError, match="no open path of finite weight"):
            solve_open_path(w, 0, 4, method=method)


@pytest.mark.parametrize("bad, message", [
    (np.ones((3, 4)), "square"), (np.ones((1, 1)), "start and an end"),
    (np.array([[0, 1, np.nan], [1, 0, 1], [1, 1, 0]]), "NaN"), (-np.ones((3, 3)), "negative"),
])
def test_malformed_matrices_are_rejected(bad, message):
    with pytest.raises(ValueError, match=message):
        solve_open_path(bad, 0, len(bad) - 1)


def test_bad_ends_are_rejected():
    with pytest.raises(ValueError, match="differ"):
        solve_open_path(np.ones((4, 4)), 2, 2)
    with pytest.raises(ValueError, match="not a node index"):
        solve_open_path(np.ones((4, 4)), 0, 4)
    with pytest.raises(ValueError, match="unknown method"):
        solve_open_path(np.ones((4, 4)), 0, 3, method="fast")


@pytest.mark.parametrize("kind", ["paper-like", "random"])
def test_heuristic_matches_exact_on_10_to_13_points(kind):
    """30 seeds, 10..13 inner points: LKH + polish equals Held–Karp on most and is never 2 % worse."""
    equal, worst = 0, 0.0
    for seed in range(30):
        rng = np.random.default_rng(seed)
        inner = 10 + seed % 4
        w = paper_like(rng, inner) if kind == "paper-like" else random_asymmetric(rng, inner + 2)
        exact = path_cost(w, held_karp_open_path(w, 0, inner + 1))
        path = solve_open_path(w, 0, inner + 1, method="lkh")
        assert_is_open_path(path, inner + 2, 0, inner + 1)
        gap = path_cost(w, path) / exact - 1
        assert gap >= -1e-12
        worst = max(worst, gap)
        equal += gap < 1e-9
    assert worst <= 0.02
    assert equal >= 25, f"heuristic optimal on only {equal}/30"


def test_auto_switches_at_the_exact_limit():
    rng = np.random.default_rng(4)
    w = paper_like(rng, EXACT_MAX_INNER)
    assert solve_open_path(w, 0, EXACT_MAX_INNER + 1) == held_karp_open_path(w, 0, EXACT_MAX_INNER + 1)
    big = paper_like(rng, 60)
    path = solve_open_path(big, 0, 61)
    assert_is_open_path(path, 62, 0, 61)
    assert path_cost(big, path) <= path_cost(big, local_search_open_path(big, 0, 61)) + 1e-9


def test_lkh_on_200_points_beats_plain_local_search_and_stays_valid():
    """Integer scaling for elkai must not break the path (SOLVERS.md: overflow above ~2e7)."""
    rng = np.random.default_rng(7)
    w = paper_like(rng, 200)
    w[5, 9] = 1e9                                       # a huge edge must not overflow LKH's integers
    path = lkh_open_path(w, 0, 201)
    assert_is_open_path(path, 202, 0, 201)
    local = path_cost(w, local_search_open_path(w, 0, 201))
    assert path_cost(w, path) <= local


def test_ends_anywhere_in_the_matrix():
    rng = np.random.default_rng(9)
    w = random_asymmetric(rng, 20)
    path = solve_open_path(w, 7, 3)
    assert_is_open_path(path, 20, 7, 3)
    assert path_cost(w, path) <= path_cost(w, local_search_open_path(w, 7, 3)) + 1e-9


@settings(max_examples=40, deadline=None)
@given(n=st.integers(3, 14), seed=st.integers(0, 2 ** 31 - 1))
def test_descent_keeps_ends_and_never_worsens(n, seed):
    rng = np.random.default_rng(seed)
    w = random_asymmetric(rng, n)
    start = nearest_neighbour_path(w, 0, n - 1)
    rng.shuffle(start[1:-1])
    better = improve_open_path(w, start)
    assert_is_open_path(better, n, 0, n - 1)
    assert path_cost(w, better) <= path_cost(w, start) + 1e-9


def test_descent_reaches_a_local_optimum_of_its_moves():
    """After the descent no single Or-opt or reversal improves (checked by enumerating them naively)."""
    rng = np.random.default_rng(12)
    w = random_asymmetric(rng, 11)
    p = improve_open_path(w, list(range(11)))
    base = path_cost(w, p)
    for i in range(1, 10):
        for k in range(i + 1, 10):
            q = p[:i] + p[i:k + 1][::-1] + p[k + 1:]
            assert path_cost(w, q) >= base - 1e-9
        for length in (1, 2, 3):
            if i + length > 10:
                continue
            seg, rest = p[i:i + length], p[:i] + p[i + length:]
            for at in range(1, len(rest)):
                for s in (seg, seg[::-1]):
                    q = rest[:at] + s + rest[at:]
                    assert path_cost(w, q) >= base - 1e-9
