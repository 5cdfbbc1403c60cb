"""On-board computing (DVFS, paper eq. 5) and transmission energy (paper eq. 4's companion)."""
from __future__ import annotations

import numpy as np

from ..params import DEFAULT_PARAMS, SystemParams


def computing_power(bits_per_s: np.ndarray, params: SystemParams = DEFAULT_PARAMS) -> np.ndarray:
    """Power of processing at rate ``r`` bit/s on board [W]: ``kappa_U f^3`` with ``f = C_U r`` (eq. 5)."""
    f = params.cycles_per_bit * np.asarray(bits_per_s, dtype=float)
    return params.kappa_uav * f ** 3


def computing_energy(bits: np.ndarray, duration_s: np.ndarray, params: SystemParams = DEFAULT_PARAMS) -> np.ndarray:
    """Energy of processing ``I`` bits on board in ``delta`` seconds at constant frequency [J].

    ``E_c = kappa_U * C_U^3 * I^3 / delta^2`` (eq. 5 with ``f_U = C_U I / delta``). Zero bits cost zero.
    """
    bits = np.asarray(bits, dtype=float)
    delta = np.asarray(duration_s, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        e = params.kappa_uav * params.cycles_per_bit ** 3 * bits ** 3 / delta ** 2
    return np.where(bits > 0, e, 0.0)


def transmission_energy(airtime_s: np.ndarray, params: SystemParams = DEFAULT_PARAMS) -> np.ndarray:
    """Transmission energy ``E_t = P * airtime`` [J] (the UAV's side only; GBS energy is not counted)."""
    return params.tx_power_w * np.asarray(airtime_s, dtype=float)
