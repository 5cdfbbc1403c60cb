"""Rotary-wing propulsion power (paper eq. 7, Zeng et al. 2019) and the speeds derived from it."""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.optimize import minimize_scalar

from ..params import DEFAULT_PARAMS, SystemParams


def propulsion_power(speed_mps: np.ndarray, params: SystemParams = DEFAULT_PARAMS) -> np.ndarray:
    """Power of level flight at speed ``v`` [W], eq. 7.

    ``P(v) = P0 (1 + 3 v^2/Utip^2) + Pi (sqrt(1 + v^4/(4 v0^4)) - v^2/(2 v0^2))^(1/2) + 1/2 d0 rho s A v^3``.
    """
    v = np.abs(np.asarray(speed_mps, dtype=float))
    p = params
    blade = p.p0_w * (1.0 + 3.0 * v ** 2 / p.u_tip_mps ** 2)
    # sqrt(1 + x^2) - x, x = v^2/(2 v0^2), written stably for large x: 1 / (sqrt(1 + x^2) + x)
    x = v ** 2 / (2.0 * p.v0_mps ** 2)
    induced = p.pi_w * np.sqrt(1.0 / (np.sqrt(1.0 + x ** 2) + x))
    parasite = 0.5 * p.d0 * p.rho_kgm3 * p.solidity * p.rotor_area_m2 * v ** 3
    return blade + induced + parasite


def flight_power(speed_mps: np.ndarray, climb_mps: np.ndarray,
                 params: SystemParams = DEFAULT_PARAMS) -> np.ndarray:
    """Propulsion power in 3-D flight [W]: eq. 7 at the horizontal speed plus lifting the weight ``W``
    (``params.uav_weight_newtons``) at the climb rate, ``W max(v_up, 0)`` (ideal rotor: the rate of potential
    energy; a descent recovers nothing, the rotors still carry the weight)."""
    return propulsion_power(speed_mps, params) + params.uav_weight_newtons * np.maximum(climb_mps, 0.0)


def hover_power(params: SystemParams = DEFAULT_PARAMS) -> float:
    """Hover power ``P(0) = P0 + Pi`` [W] (168.40 W for the defaults)."""
    return float(propulsion_power(0.0, params))


@lru_cache(maxsize=64)
def _optimal_speeds(params: SystemParams) -> tuple[float, float]:
    hi = max(params.u_tip_mps, 60.0)
    me = minimize_scalar(lambda v: float(propulsion_power(v, params)), bounds=(0.0, hi), method="bounded",
                         options={"xatol": 1e-9})
    mr = minimize_scalar(lambda v: float(propulsion_power(v, params)) / v, bounds=(0.5, hi), method="bounded",
                         options={"xatol": 1e-9})
    return float(me.x), float(mr.x)


def max_endurance_speed(params: SystemParams = DEFAULT_PARAMS) -> float:
    """Speed of least power ``V_me = argmin P(v)`` [m/s] (10.26 m/s, 125.43 W for the defaults)."""
    return _optimal_speeds(params)[0]


def max_range_speed(params: SystemParams = DEFAULT_PARAMS) -> float:
    """Speed of least energy per metre ``V_mr = argmin P(v)/v`` [m/s], not capped (18.42 m/s)."""
    return _optimal_speeds(params)[1]


def reference_speed(params: SystemParams = DEFAULT_PARAMS) -> float:
    """The reference cruise speed of straight flight: ``min(V_mr, V_max)`` [m/s] (MODEL.md, "Visit order")."""
    return min(max_range_speed(params), params.v_max_mps)


def min_energy_per_metre(params: SystemParams = DEFAULT_PARAMS) -> float:
    """``min_v P(v)/v`` [J/m] over speeds up to ``V_max``: 8.74 J/m, the physical lower bound of flight energy."""
    v = reference_speed(params)
    return float(propulsion_power(v, params)) / v


def straight_flight_energy(length_m: np.ndarray, speed_mps: float | None = None,
                           params: SystemParams = DEFAULT_PARAMS) -> np.ndarray:
    """Energy of a straight flight of ``length`` at constant ``speed`` [J]: ``P(v) * L / v`` (eq. 7 integrated).

    ``speed`` defaults to the reference speed ``min(V_mr, V_max)``.
    """
    v = reference_speed(params) if speed_mps is None else float(speed_mps)
    return float(propulsion_power(v, params)) * np.asarray(length_m, dtype=float) / v
