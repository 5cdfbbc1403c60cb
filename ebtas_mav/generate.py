"""Seeded generator of paper-like scenarios (paper Section IV, Fig. 4).

A square map of side ``map_m`` with approximately uniform cruise points (a jittered grid), GBSs on a honeycomb
(hexagonal) lattice of spacing ``gbs_spacing_m`` and every UAV sharing one start and one end point at opposite
corners of the map.  The paper's presets fix the data volumes to the lists printed in its figure captions.

The paper does not publish its GBS positions.  :data:`LAYOUTS` names the honeycomb spacings: ``paper`` (the
presets' default) was chosen by one calibration target — the shortest-distance baseline's total energy on
``paper-2uav-fig7`` nearest the paper's Table I (184.3 kJ), see ``benchmarks/layout_calibration.py`` and
``docs/DECISIONS.md`` — and ``dense`` is the earlier 500 m lattice, in which the data rarely binds.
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

#: The paper's Tables I (2 UAVs, Fig. 7 Q list) and II (4 UAVs, Fig. 11 Q list): per-UAV completion time [s]
#: and energy [J], average time and total energy, per strategy.
PAPER_TABLE_I = {
    "region": {"time_s": (678.3, 708.8), "energy_j": (97134.5, 100563.1), "avg_time_s": 693.6,
               "total_energy_j": 197697.6},
    "shortest": {"time_s": (729.9, 595.7), "energy_j": (99439.1, 84851.1), "avg_time_s": 662.8,
                 "total_energy_j": 184290.2},
    "ebtas": {"time_s": (624.4, 621.9), "energy_j": (85641.5, 87238.7), "avg_time_s": 623.2,
              "total_energy_j": 172880.2},
}
PAPER_TABLE_II = {
    "region": {"time_s": (991.0, 837.9, 889.8, 786.3), "energy_j": (140438.0, 118521.5, 125175.2, 116515.3),
               "avg_time_s": 876.2, "total_energy_j": 500650.0},
    "shortest": {"time_s": (790.6, 816.4, 809.2, 870.8), "energy_j": (110513.4, 113701.8, 113918.1, 120501.4),
                 "avg_time_s": 821.8, "total_energy_j": 458634.7},
    "ebtas": {"time_s": (789.8, 737.1, 800.2, 766.8), "energy_j": (109038.4, 101479.6, 110688.7, 105876.3),
              "avg_time_s": 773.5, "total_energy_j": 427083.0},
}
#: The paper's table for each preset that has one.
PAPER_TABLES = {"paper-2uav-fig7": PAPER_TABLE_I, "paper-4uav-fig11": PAPER_TABLE_II}

#: Named GBS layouts: honeycomb spacing [m] on the generator's map.  ``paper`` is calibrated (module docstring);
#: ``dense`` is the 500 m lattice the presets had before (every cruise point within ~290 m of a GBS).
LAYOUTS = {"paper": 1200.0, "dense": 500.0}
DEFAULT_LAYOUT = "paper"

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


def layout_spacing(layout: str | None = None, gbs_spacing_m: float | None = None) -> float:
    """The honeycomb spacing of a named layout (:data:`LAYOUTS`; default :data:`DEFAULT_LAYOUT`), unless an
    explicit ``gbs_spacing_m`` overrides it."""
    if gbs_spacing_m is not None:
        return float(gbs_spacing_m)
    name = DEFAULT_LAYOUT if layout is None else layout
    if name not in LAYOUTS:
        raise ScenarioError(f"unknown GBS layout {name!r}; choose one of {', '.join(LAYOUTS)}")
    return LAYOUTS[name]


def preset_scenario(preset: str, map_m: float = 2000.0, gbs_spacing_m: float | None = None,
                    seed: int | None = None, layout: str | None = None) -> Scenario:
    """One of the paper's scenarios (see :data:`PRESETS`), GBSs in the named ``layout`` (default ``paper``) or
    on a honeycomb of ``gbs_spacing_m``."""
    if preset not in PRESETS:
        raise ScenarioError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)} or random")
    spec = PRESETS[preset]
    return make_scenario(preset, spec.q_mbit, spec.uavs, spec.seed if seed is None else seed, map_m,
                         layout_spacing(layout, gbs_spacing_m), description=spec.caption)


def random_scenario(points: int, uavs: int, seed: int, q_mbit: float | None = None,
                    q_range: tuple[float, float] = (50.0, 500.0), map_m: float = 2000.0,
                    gbs_spacing_m: float = LAYOUTS["dense"]) -> Scenario:
    """A paper-like random scenario: uniform Q in ``q_range`` (the paper's lists span about 50-550 Mbit) or a
    constant ``q_mbit``.  The library default stays the ``dense`` 500 m honeycomb (existing sweeps and tests
    keep their scenarios); ``ebtas scenario new --preset random`` draws the ``paper`` layout unless told
    ``--layout dense``, and ``layout_spacing("paper")`` gives its spacing."""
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


def provenance(command: str, gbs_spacing_m: float | None = None) -> str:
    """The comment header written into generated scenario files."""
    lattice = "a honeycomb lattice" if gbs_spacing_m is None else f"a honeycomb lattice of {gbs_spacing_m:g} m"
    named = [n for n, s in LAYOUTS.items() if gbs_spacing_m is not None and s == gbs_spacing_m]
    if named:
        lattice += f" (layout '{named[0]}')"
    return (f"Generated by: {command}\n"
            f"Map: square with a jittered grid of cruise points, GBSs on {lattice},\n"
            "shared start and end at opposite corners (ebtas_mav.generate). Edit freely; `ebtas scenario info`\n"
            "validates it.")
