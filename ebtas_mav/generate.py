"""Seeded generator of paper-like scenarios (paper Section IV, Fig. 4).

A square map of side ``map_m`` with approximately uniform cruise points (a jittered grid), GBSs on a honeycomb
(hexagonal) lattice of spacing ``gbs_spacing_m`` and every UAV sharing one start and one end point at opposite
corners of the map.  The paper's presets fix the data volumes to the lists printed in its figure captions.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ScenarioError
from .params import SystemParams
from .scenario import CruisePoint, GroundStation, Origin, Scenario, Uav

#: Fig. 7 and Fig. 9 caption: 2 UAVs, 20 cruise points [Mbit].
Q_FIG7 = (208, 250, 212, 211, 52, 432, 247, 249, 396, 352, 356, 452, 300, 97, 252, 150, 312, 496, 459, 156)
#: Fig. 10 caption: 4 UAVs, 40 cruise points [Mbit].
Q_FIG10 = (100, 212, 496, 459, 356, 352, 311, 212, 200, 500, 97, 347, 156, 452, 200, 232, 347, 552, 249, 396,
           70, 123, 311, 359, 456, 252, 111, 412, 300, 228, 497, 307, 256, 352, 200, 432, 89, 372, 249, 96)
#: Fig. 11 caption: 4 UAVs, 40 cruise points [Mbit].
Q_FIG11 = (167, 109, 124, 140, 234, 154, 139, 351, 309, 119, 468, 377, 278, 409, 115, 135, 439, 192, 353, 474,
           394, 287, 112, 252, 414, 290, 374, 206, 423, 318, 363, 380, 209, 489, 171, 85, 223, 447, 76, 81)

#: Default geodetic origin (the PX4/ArduPilot SITL default field near Zurich), ground altitude AMSL.
DEFAULT_ORIGIN = Origin(lat=47.397742, lon=8.545594, alt_m=488.0)
UAV_NAMES = "abcdefghijklmnopqrstuvwxyz"


@dataclass(frozen=True)
class PresetSpec:
    uavs: int
    q_mbit: tuple[float, ...]
    seed: int
    caption: str


PRESETS: dict[str, PresetSpec] = {
    "paper-2uav-fig7": PresetSpec(2, Q_FIG7, 7, "2 UAVs / 20 points, Q list of the paper's Fig. 7"),
    "paper-4uav-fig10": PresetSpec(4, Q_FIG10, 10, "4 UAVs / 40 points, Q list of the paper's Fig. 10"),
    "paper-4uav-fig11": PresetSpec(4, Q_FIG11, 10, "4 UAVs / 40 points, Q list of the paper's Fig. 11"),
    "paper-2uav-q100": PresetSpec(2, (100.0,) * 20, 7, "2 UAVs / 20 points, Q = 100 Mbit everywhere (Fig. 5)"),
}


def jittered_grid(k: int, map_m: float, rng: np.random.Generator, jitter: float = 0.3) -> np.ndarray:
    """``k`` approximately uniform points in ``[0, map_m]^2``: one per cell of a near-square grid, jittered by
    ``jitter`` of a cell; if the grid has more cells than points, a random subset of cells is used."""
    cols = math.ceil(math.sqrt(k))
    rows = math.ceil(k / cols)
    cells = [(r, c) for r in range(rows) for c in range(cols)]
    chosen = sorted(rng.choice(len(cells), size=k, replace=False))
    cw, ch = map_m / cols, map_m / rows
    pts = []
    for idx in chosen:
        r, c = cells[idx]
        dx, dy = rng.uniform(-jitter, jitter, size=2)
        pts.append(((c + 0.5 + dx) * cw, (r + 0.5 + dy) * ch))
    return np.round(np.array(pts), 1)


def honeycomb(map_m: float, spacing_m: float) -> np.ndarray:
    """GBS sites on a hexagonal lattice of ``spacing_m`` (rows ``spacing*sqrt(3)/2`` apart, odd rows shifted by
    half a spacing), centred on the map and kept inside it."""
    if spacing_m <= 0:
        raise ScenarioError(f"gbs spacing must be > 0, got {spacing_m!r}")
    dy = spacing_m * math.sqrt(3) / 2
    rows = max(1, int(map_m // dy) + 1)
    y0 = (map_m - (rows - 1) * dy) / 2
    cols = int(map_m // spacing_m) + 1
    x0 = (map_m - (cols - 1) * spacing_m) / 2
    sites = []
    for r in range(rows):
        shift = spacing_m / 2 if r % 2 else 0.0
        for c in range(-1, cols + 1):
            x = x0 + shift + c * spacing_m
            if 0 <= x <= map_m:
                sites.append((x, y0 + r * dy))
    return np.round(np.array(sites), 1)


def make_scenario(name: str, q_mbit: np.ndarray | list[float], uavs: int, seed: int, map_m: float = 2000.0,
                  gbs_spacing_m: float = 500.0, params: SystemParams | None = None,
                  description: str = "") -> Scenario:
    """Build a paper-like scenario with the given data volumes (one cruise point per entry of ``q_mbit``)."""
    q = np.asarray(q_mbit, dtype=float)
    k = len(q)
    if k < 1:
        raise ScenarioError("a scenario needs at least one cruise point (--points)")
    if uavs < 1:
        raise ScenarioError(f"a scenario needs at least one UAV (--uavs), got {uavs}")
    if map_m <= 0:
        raise ScenarioError(f"map side must be > 0, got {map_m!r}")
    if np.any(q < 0) or not np.all(np.isfinite(q)):
        raise ScenarioError("data volumes must be finite and >= 0")
    rng = np.random.default_rng(seed)
    xy = jittered_grid(k, map_m, rng)
    points = tuple(CruisePoint(id=f"s{i + 1}", east_m=float(x), north_m=float(y), q_mbit=float(qq))
                   for i, ((x, y), qq) in enumerate(zip(xy, q)))
    stations = tuple(GroundStation(id=f"g{i + 1}", east_m=float(x), north_m=float(y))
                     for i, (x, y) in enumerate(honeycomb(map_m, gbs_spacing_m)))
    names = [UAV_NAMES[i] if uavs <= len(UAV_NAMES) else f"u{i + 1}" for i in range(uavs)]
    fleet = tuple(Uav(id=n, start=(0.0, 0.0), end=(float(map_m), float(map_m))) for n in names)
    return Scenario(name=name, cruise_points=points, gbs=stations, uavs=fleet, origin=DEFAULT_ORIGIN,
                    params=params or SystemParams(), description=description)


def preset_scenario(preset: str, map_m: float = 2000.0, gbs_spacing_m: float = 500.0,
                    seed: int | None = None) -> Scenario:
    """One of the paper's scenarios (see :data:`PRESETS`)."""
    if preset not in PRESETS:
        raise ScenarioError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)} or random")
    spec = PRESETS[preset]
    return make_scenario(preset, spec.q_mbit, spec.uavs, spec.seed if seed is None else seed, map_m,
                         gbs_spacing_m, description=spec.caption)


def random_scenario(points: int, uavs: int, seed: int, q_mbit: float | None = None,
                    q_range: tuple[float, float] = (50.0, 500.0), map_m: float = 2000.0,
                    gbs_spacing_m: float = 500.0) -> Scenario:
    """A paper-like random scenario: uniform Q in ``q_range`` (the paper's lists span about 50-550 Mbit) or a
    constant ``q_mbit``."""
    rng = np.random.default_rng([seed, 1])
    if q_mbit is not None:
        q = np.full(points, float(q_mbit))
    else:
        lo, hi = q_range
        if not (0 <= lo <= hi):
            raise ScenarioError(f"--q-range must be 0 <= LO <= HI, got {lo},{hi}")
        q = np.round(rng.uniform(lo, hi, size=points))
    return make_scenario(f"random-k{points}-n{uavs}-s{seed}", q, uavs, seed, map_m, gbs_spacing_m,
                         description=f"random paper-like scenario: {points} points, {uavs} UAVs, seed {seed}")


def provenance(command: str) -> str:
    """The comment header written into generated scenario files."""
    return (f"Generated by: {command}\n"
            "Map: square with a jittered-grid of cruise points, GBSs on a honeycomb lattice, shared start and end\n"
            "at opposite corners (ebtas_mav.generate). Edit freely; `ebtas scenario info` validates it.")
