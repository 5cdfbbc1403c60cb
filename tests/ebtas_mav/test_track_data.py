"""The data check on a flown track: the simple schedule that lets :func:`achievable_bits` skip its linear
program is feasible for that program (never above its optimum), and skipping changes no answer."""
import numpy as np
import pytest

from ebtas_mav.params import SystemParams
from ebtas_mav.vehicle.track import _slot_program_bits, greedy_bits

P = SystemParams()


def _random_rates(rng, slots, gbss):
    """Rates [bit/s] of a vehicle passing GBSs: each GBS's rate a bump in time, some slots out of range."""
    t = np.linspace(0.0, 1.0, slots)[:, None]
    centre = rng.uniform(0.0, 1.0, gbss)[None, :]
    width = rng.uniform(0.05, 0.4, gbss)[None, :]
    peak = rng.uniform(2e6, 40e6, gbss)[None, :]
    return peak * np.exp(-((t - centre) / width) ** 2)


@pytest.mark.parametrize("seed", range(12))
def test_the_greedy_schedule_never_beats_the_program(seed):
    rng = np.random.default_rng(seed)
    rates = _random_rates(rng, int(rng.integers(20, 160)), int(rng.integers(1, 6)))
    dt = float(rng.uniform(0.2, 0.6))
    total = dt * len(rates) * (P.uav_bits_per_s_max + rates.max(axis=1).mean())
    q = float(rng.uniform(0.2, 1.2)) * total
    greedy, optimum = greedy_bits(rates, dt, q, P), _slot_program_bits(rates, dt, q, P, nearest_gbs=4)
    assert 0.0 < greedy <= optimum * (1 + 1e-7) + 1.0
    assert optimum <= q * (1 + 1e-9)


def test_greedy_of_one_gbs_at_a_constant_rate_is_the_closed_form():
    """One GBS at rate R for n slots: on board f_U/C_U every slot; the GBS receives R dt a slot until the rest of
    the data is sent and processes min(backlog, f_g/C_U dt) a slot — with R above the GBS's CPU rate its backlog
    grows by (R - f) dt a slot and is never worked off, so it processes f dt in each slot after the first one's
    data arrived: n f dt in all, if the data lasts."""
    n, dt = 50, 0.5
    f = P.gbs_bits_per_s_max
    rate = 3.0 * f
    rates = np.full((n, 1), rate)
    local = P.uav_bits_per_s_max * dt * n
    q = local + 10 * rate * dt                     # ten slots' worth to send: 30 slots of GBS work, all done
    assert greedy_bits(rates, dt, q, P) == pytest.approx(q)
    q_big = local + rate * dt * n                  # more than the GBS can work off: n f dt of it processed
    assert greedy_bits(rates, dt, q_big, P) == pytest.approx(local + n * f * dt)


@pytest.mark.parametrize("seed", range(6))
def test_where_the_greedy_schedule_suffices_the_program_agrees(seed):
    """The shortcut's claim: a target the greedy schedule reaches is the program's answer too."""
    rng = np.random.default_rng(100 + seed)
    rates = _random_rates(rng, 120, 3)
    dt = 0.5
    q = 0.5 * greedy_bits(rates, dt, 1e15, P)       # half of what the greedy schedule could do: it reaches it
    assert greedy_bits(rates, dt, q, P) == pytest.approx(q)
    assert _slot_program_bits(rates, dt, q, P, nearest_gbs=4) == pytest.approx(q, rel=1e-7)
