"""Figures (matplotlib, PNG, no screen needed)."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def pyplot():
    """matplotlib's pyplot on the Agg backend (no screen needed), imported only when a figure is drawn."""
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
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    draw_scenario_map(ax, scenario)
    ax.set_title(f"{scenario.name}: {scenario.n_points} cruise points (Q in Mbit), {len(scenario.gbs)} GBSs")
    ax.legend(loc="upper left", fontsize=7, framealpha=0.8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


UAV_COLOURS = ["tab:red", "tab:blue", "tab:green", "tab:orange", "tab:purple", "tab:brown", "tab:olive", "tab:cyan"]


def colour(i: int) -> str:
    """The colour of UAV (or strategy) ``i`` in every figure."""
    return UAV_COLOURS[i % len(UAV_COLOURS)]


def _figure(figsize):
    """A figure outside pyplot's global state (so that it can be drawn in a thread beside other work), for
    Agg."""
    from matplotlib.figure import Figure

    return Figure(figsize=figsize)


def _save(fig, path, dpi: int):
    """Write ``fig`` as a PNG at ``path``, atomically (a temporary file renamed over the target), or into
    ``path`` if it is a binary file object."""
    if hasattr(path, "write"):
        fig.savefig(path, dpi=dpi, format="png")
        return path
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    fig.savefig(tmp, dpi=dpi, format="png")
    tmp.replace(path)
    return path


def plot_plan_trajectories(plans: dict, path: str | Path) -> Path:
    """Routes (dashed straight lines) and optimised trajectories over the GBS map, one panel per strategy
    (paper Figs. 5, 7, 10, 11)."""
    n = len(plans)
    fig = _figure((6.2 * n, 7.0))
    axes = fig.subplots(1, n, squeeze=False)
    for ax, (name, plan) in zip(axes[0], plans.items()):
        draw_scenario_map(ax, plan.scenario, heat=True, labels=plan.scenario.n_points <= 60)
        for i, u in enumerate(plan.uavs):
            uav = plan.scenario.uav(u.id)
            straight = np.array([plan.scenario.node_xy(uav, nid) for nid in u.route])
            ax.plot(straight[:, 0], straight[:, 1], ls=":", lw=0.8, c=colour(i), alpha=0.7)
            track = np.vstack([s.waypoints for s in u.segments]) if u.segments else straight
            ax.plot(track[:, 0], track[:, 1], lw=1.6, c=colour(i),
                    label=f"UAV {u.id}: T={u.time_s:.0f} s, E={u.energy_j / 1e3:.1f} kJ")
        ax.set_title(f"{name}: total {plan.total_energy_j / 1e3:.1f} kJ, avg T {plan.avg_time_s:.0f} s", fontsize=10)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.11), ncol=2, fontsize=7, framealpha=0.85)
    fig.tight_layout()
    return _save(fig, path, 110)


def speed_rate_series(uav_plan):
    """Piecewise-constant speed [m/s] and achieved offload rate [Mbit/s] over the UAV's mission time:
    ``(t_edges, speed, rate)`` with hover times as zero-speed pieces."""
    t, edges, speed, rate = 0.0, [0.0], [], []
    for s in uav_plan.segments:
        if s.hover_s > 0:
            t += s.hover_s
            edges.append(t)
            speed.append(0.0)
            rate.append(0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(s.durations > 0, s.bits_offloaded / np.where(s.durations > 0, s.durations, 1), 0.0) / 1e6
        for d, v, rr in zip(s.durations, s.speeds, r):
            t += float(d)
            edges.append(t)
            speed.append(float(v))
            rate.append(float(rr))
    return np.array(edges), np.array(speed), np.array(rate)


def plot_speed_rate(plan, path: str | Path) -> Path:
    """Speed and communication rate over time per UAV (paper Figs. 8-9); cruise point arrivals marked.  The
    pieces are drawn as one step line (speed) and one filled step area (rate) per UAV, the arrivals as one
    line collection per panel: a handful of artists however many slots a plan has."""
    n = len(plan.uavs)
    fig = _figure((11, 2.4 * n))
    axes = fig.subplots(n, 2, squeeze=False, sharex="row")
    for i, u in enumerate(plan.uavs):
        edges, speed, rate = speed_rate_series(u)
        if len(speed):
            x = np.repeat(edges, 2)[1:-1]
            axes[i, 0].plot(x, np.repeat(speed, 2), color=colour(i))
            axes[i, 1].fill_between(x, np.repeat(rate, 2), color=colour(i), alpha=0.6, lw=0)
        axes[i, 0].axhline(plan.params.v_max_mps, color="k", lw=0.6, ls="--")
        axes[i, 0].set_ylabel(f"UAV {u.id}\nspeed [m/s]")
        axes[i, 1].set_ylabel("offload rate [Mbit/s]")
        arrivals = np.cumsum([s.hover_s + s.duration_s for s in u.segments[:-1]])
        if len(arrivals):
            for ax in axes[i]:
                ax.vlines(arrivals, 0, 1, transform=ax.get_xaxis_transform(), color="grey", lw=0.4)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(f"{plan.scenario.name} ({plan.strategy}): speed and communication rate")
    height = 2.4 * n  # fixed margins in inches: tight_layout would draw every tick label once more to find them
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.55 / height, top=1 - 0.45 / height, hspace=0.35,
                        wspace=0.22)
    return _save(fig, path, 110)


def plot_distances(plans: dict, path: str | Path) -> Path:
    """Straight-line versus flown distance per strategy and UAV (paper Fig. 12)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    names = list(plans)
    n_uav = max(len(p.uavs) for p in plans.values())
    width = 0.8 / n_uav
    for j in range(n_uav):
        x = np.arange(len(names)) + (j - (n_uav - 1) / 2) * width
        straight = [plans[n].uavs[j].straight_distance_m / 1e3 if j < len(plans[n].uavs) else 0 for n in names]
        flown = [plans[n].uavs[j].distance_m / 1e3 if j < len(plans[n].uavs) else 0 for n in names]
        ax.bar(x, flown, width * 0.9, color=colour(j), alpha=0.45, label=f"UAV {plans[names[0]].uavs[j].id} flown")
        ax.bar(x, straight, width * 0.5, color=colour(j), label=f"UAV {plans[names[0]].uavs[j].id} straight")
    ax.set_xticks(np.arange(len(names)), names)
    ax.set_ylabel("distance [km]")
    ax.legend(fontsize=7, ncol=2)
    ax.set_title("straight-line vs flown distance")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_q_sweep(results: dict, path: str | Path) -> Path:
    """Total energy and average completion time versus a uniform Q per strategy (paper Fig. 6)."""
    plt = pyplot()
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    for i, (name, rows) in enumerate(results.items()):
        q = [r["q_mbit"] for r in rows]
        a.plot(q, [r["total_energy_j"] / 1e3 for r in rows], "o-", c=colour(i), label=name)
        b.plot(q, [r["avg_time_s"] for r in rows], "o-", c=colour(i), label=name)
    a.set_xlabel("Q per point [Mbit]")
    a.set_ylabel("total energy [kJ]")
    b.set_xlabel("Q per point [Mbit]")
    b.set_ylabel("average completion time [s]")
    a.legend()
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
