"""Air-to-ground channel: distance, elevation, line-of-sight factor and achievable rate (paper eqs. 1-3).

Positions are horizontal east/north coordinates in metres, shape ``(..., 2)``; GBS positions shape ``(M, 2)``.
Functions broadcast: positions ``(P, 2)`` against GBSs ``(M, 2)`` give ``(P, M)``.
"""
from __future__ import annotations

import numpy as np

from ..params import DEFAULT_PARAMS, SystemParams


def horizontal_distance(positions: np.ndarray, gbs: np.ndarray) -> np.ndarray:
    """Horizontal distance ``||q - w_g||`` [m], shape ``positions.shape[:-1] + (M,)``."""
    q = np.asarray(positions, dtype=float)
    w = np.asarray(gbs, dtype=float).reshape(-1, 2)
    return np.linalg.norm(q[..., None, :] - w, axis=-1)


def distance_to_gbs(positions: np.ndarray, gbs: np.ndarray, params: SystemParams = DEFAULT_PARAMS) -> np.ndarray:
    """3-D distance UAV-GBS, eq. 1: ``d = sqrt((H_U - H_G)^2 + ||q - w_g||^2)`` [m]."""
    return np.hypot(params.dh_m, horizontal_distance(positions, gbs))


def elevation_deg(positions: np.ndarray, gbs: np.ndarray, params: SystemParams = DEFAULT_PARAMS) -> np.ndarray:
    """Elevation angle seen from the GBS, eq. 2: ``theta = 180/pi * atan((H_U - H_G) / ||q - w_g||)`` [deg].

    Uses ``atan2`` so that a UAV straight above the GBS has 90 degrees, not a division by zero.
    """
    return np.degrees(np.arctan2(params.dh_m, horizontal_distance(positions, gbs)))


def los_probability(theta_deg: np.ndarray, params: SystemParams = DEFAULT_PARAMS) -> np.ndarray:
    """Line-of-sight factor of eq. 3: ``chi3 + chi4 / (1 + exp(-(chi1 + chi2 * theta)))`` (dimensionless)."""
    theta = np.asarray(theta_deg, dtype=float)
    return params.chi3 + params.chi4 / (1.0 + np.exp(-(params.chi1 + params.chi2 * theta)))


def rate_from_geometry(horizontal_m: np.ndarray, params: SystemParams = DEFAULT_PARAMS) -> np.ndarray:
    """Achievable rate eq. 3 [bit/s] as a function of the horizontal distance to one GBS."""
    h = np.asarray(horizontal_m, dtype=float)
    theta = np.degrees(np.arctan2(params.dh_m, h))
    d2 = params.dh_m ** 2 + h ** 2
    snr = params.gamma * params.tx_power_w / d2 ** (params.path_loss_exp / 2.0)
    return los_probability(theta, params) * params.bandwidth_hz * np.log2(1.0 + snr)


def rate_per_gbs(positions: np.ndarray, gbs: np.ndarray, params: SystemParams = DEFAULT_PARAMS) -> np.ndarray:
    """Rate from each position to each GBS, eq. 3 [bit/s], shape ``positions.shape[:-1] + (M,)``.

    ``R = (chi3 + chi4/(1+exp(-(chi1+chi2*theta)))) * B * log2(1 + gamma*P / d^alpha)``.
    """
    return rate_from_geometry(horizontal_distance(positions, gbs), params)


def best_gbs_rate(positions: np.ndarray, gbs: np.ndarray,
                  params: SystemParams = DEFAULT_PARAMS) -> tuple[np.ndarray, np.ndarray]:
    """The best GBS at each position under TDMA (the scheduler picks one): ``(rate [bit/s], gbs index)``."""
    rates = rate_per_gbs(positions, gbs, params)
    idx = np.argmax(rates, axis=-1)
    return np.take_along_axis(rates, idx[..., None], axis=-1)[..., 0], idx
