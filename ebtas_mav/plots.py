"""Figures (matplotlib, PNG, no screen needed)."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def rate_grid(scenario, resolution: int = 160, margin_m: float = 100.0):
    """Best-GBS rate [Mbit/s] on a regular grid over the map: ``(xs, ys, rate[ny, nx])``."""
    from .physics.channel import best_gbs_rate

    xy = np.vstack([scenario.point_xy, scenario.gbs_xy] + [np.array([u.start, u.end]) for u in scenario.uavs])
    lo, hi = xy.min(axis=0) - margin_m, xy.max(axis=0) + margin_m
    xs = np.linspace(lo[0], hi[0], resolution)
    ys = np.linspace(lo[1], hi[1], resolution)
    gx, gy = np.meshgrid(xs, ys)
    rate, _ = best_gbs_rate(np.stack([gx, gy], axis=-1), scenario.gbs_xy, scenario.params)
    return xs, ys, rate / 1e6


def draw_scenario_map(ax, scenario, heat: bool = True, labels: bool = True) -> None:
    """Draw the rate heat map, GBSs (pentagrams), cruise points (squares labelled with Q) and start/end."""
    if heat:
        xs, ys, rate = rate_grid(scenario)
        mesh = ax.pcolormesh(xs, ys, rate, shading="auto", cmap="Blues", alpha=0.55)
        ax.figure.colorbar(mesh, ax=ax, label="best-GBS rate [Mbit/s]", shrink=0.8)
    ax.scatter(scenario.gbs_xy[:, 0], scenario.gbs_xy[:, 1], marker="*", s=160, c="hotpink",
               edgecolors="k", linewidths=0.5, zorder=4, label="GBS")
    ax.scatter(scenario.point_xy[:, 0], scenario.point_xy[:, 1], marker="s", s=40, c="white",
               edgecolors="k", zorder=5, label="cruise point")
    if labels:
        for p in scenario.cruise_points:
            ax.annotate(f"{p.id}\n{p.q_mbit:g}", (p.east_m, p.north_m), textcoords="offset points",
                        xytext=(5, 4), fontsize=6, zorder=6)
    ends = {tuple(u.start) for u in scenario.uavs} | {tuple(u.end) for u in scenario.uavs}
    e = np.array(sorted(ends))
    ax.scatter(e[:, 0], e[:, 1], marker="o", s=70, c="k", zorder=6, label="start / end")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal")


def plot_scenario(scenario, path: str | Path) -> Path:
    """Paper Fig. 4: cruise points labelled with Q [Mbit], GBSs and the best-GBS rate heat map."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    draw_scenario_map(ax, scenario)
    ax.set_title(f"{scenario.name}: {scenario.n_points} cruise points (Q in Mbit), {len(scenario.gbs)} GBSs")
    ax.legend(loc="upper left", fontsize=7, framealpha=0.8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
