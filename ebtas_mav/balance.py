"""The balance trade-off of P0: total energy against the spread of the completion times T_i, per strategy and
balance weight lambda (``ebtas sweep-balance``).

P0 is ``sum_i E_i + phi T_i + lambda |T_i - T_avg|`` (MODEL.md, "Fleet objective").  lambda enters the plan only
through EBTAS's outer loop, which scores candidate assignments by P0: the region and shortest-distance
baselines, and EBTAS without the outer loop, plan the same fleet whatever lambda is (only their P0 value
changes).  So :func:`sweep_balance` plans each lambda-independent strategy once and EBTAS once per lambda, and
reports for every (strategy, lambda) the total energy, the spread ``max T_i - min T_i``, the largest T_i, the
balance term ``sum_i |T_i - T_avg|`` and P0 at that lambda.  The figures are the planner's own (the
point-mass optimum P0 is computed on, ``FleetPlan.uavs``), not the flyable figures ``ebtas compare`` reports
by default: lambda acts on the former.

:func:`claim_rows` reads the result against the paper's claim (Section IV, after Table I): EBTAS has the lowest
total energy *and* the smallest spread of the completion times.  :func:`pareto_front` marks the points no other
point beats in both energy and spread — the choices worth a user's lambda.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

#: Strategies whose plan depends on lambda (the P0-scored outer loop); the others are planned once.
LAMBDA_DEPENDENT = ("ebtas",)
DEFAULT_LAMBDAS = (0.0, 1.0, 10.0, 100.0)
DEFAULT_STRATEGIES = ("region", "shortest", "ebtas")


@dataclass(frozen=True)
class BalancePoint:
    """One plan of the sweep, described at one lambda."""

    strategy: str
    lambda_balance: float          #: the lambda of P0 [J/s] this point is read at (and, for ebtas, planned with)
    planned_with_lambda: bool      #: False for a lambda-independent plan shared by every lambda
    times_s: tuple[float, ...]     #: T_i per UAV
    energies_j: tuple[float, ...]  #: E_i per UAV
    objective_j: float             #: P0 at ``lambda_balance``
    plan_wall_s: float

    @property
    def total_energy_j(self) -> float:
        return float(sum(self.energies_j))

    @property
    def spread_s(self) -> float:
        return float(max(self.times_s) - min(self.times_s))

    @property
    def max_time_s(self) -> float:
        return float(max(self.times_s))

    @property
    def avg_time_s(self) -> float:
        return float(np.mean(self.times_s))

    @property
    def balance_s(self) -> float:
        """``sum_i |T_i - T_avg|``, the term lambda weights."""
        t = np.asarray(self.times_s)
        return float(np.abs(t - t.mean()).sum())

    def to_dict(self) -> dict:
        return {"strategy": self.strategy, "lambda": self.lambda_balance,
                "planned_with_lambda": self.planned_with_lambda, "times_s": list(self.times_s),
                "energies_j": list(self.energies_j), "total_energy_j": self.total_energy_j,
                "avg_time_s": self.avg_time_s, "max_time_s": self.max_time_s, "spread_s": self.spread_s,
                "balance_s": self.balance_s, "objective_j": self.objective_j, "plan_wall_s": self.plan_wall_s}


@dataclass(frozen=True)
class BalanceSweep:
    scenario: str
    lambdas: tuple[float, ...]
    strategies: tuple[str, ...]
    points: tuple[BalancePoint, ...] = field(default_factory=tuple)

    def at(self, strategy: str, lam: float) -> BalancePoint:
        for p in self.points:
            if p.strategy == strategy and p.lambda_balance == lam:
                return p
        raise KeyError((strategy, lam))

    def to_dict(self) -> dict:
        return {"scenario": self.scenario, "lambdas": list(self.lambdas), "strategies": list(self.strategies),
                "points": [p.to_dict() for p in self.points],
                "pareto": [[p.strategy, p.lambda_balance] for p in pareto_front(self.points)],
                "claim": [dict(zip(CLAIM_HEADERS, row)) for row in claim_rows(self)]}


def parse_lambdas(text: str) -> tuple[float, ...]:
    """``"0,1,10,100"`` -> ``(0.0, 1.0, 10.0, 100.0)``; each finite and >= 0, no repeats."""
    from .errors import ScenarioError

    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ScenarioError(f"--lambda: expected comma-separated numbers [J/s], got {text!r}") from None
    if not values or any(not math.isfinite(v) or v < 0 for v in values):
        raise ScenarioError(f"--lambda: values must be finite and >= 0, got {text!r}")
    if len(set(values)) != len(values):
        raise ScenarioError(f"--lambda: a value appears twice in {text!r}")
    return values


def with_lambda(scenario, lam: float):
    """The scenario with P0's balance weight set to ``lam`` [J/s]."""
    return dataclasses.replace(scenario, params=dataclasses.replace(scenario.params, lambda_balance=float(lam)))


def sweep_balance(scenario, lambdas: Sequence[float] = DEFAULT_LAMBDAS,
                  strategies: Sequence[str] = DEFAULT_STRATEGIES, seed: int = 0, workers: int | None = None,
                  options=None, progress: Callable[[str, float], None] | None = None,
                  plan_fn=None) -> BalanceSweep:
    """Plan ``scenario`` with every strategy at every lambda (lambda-independent strategies once) and collect
    the :class:`BalancePoint` of each (strategy, lambda).

    ``plan_fn(scenario, strategy, seed, executor, options)`` plans one fleet (default: :func:`ebtas_mav.planner.
    plan_fleet` on one shared process pool of ``workers``)."""
    from .plan import p0_objective
    from .planner import PlannerOptions, default_executor, plan_fleet

    lambdas = tuple(float(v) for v in lambdas)
    options = options or PlannerOptions()
    outer = getattr(options, "outer_loop", True)

    def depends(strategy: str) -> bool:
        return strategy in LAMBDA_DEPENDENT and outer

    executor = default_executor(workers) if plan_fn is None else None
    if plan_fn is None:
        def plan_fn(sc, strategy, seed, executor, options):
            return plan_fleet(sc, strategy, seed=seed, executor=executor, workers=1, options=options)
    points = []
    try:
        for strategy in strategies:
            shared = None
            for lam in lambdas:
                sc = with_lambda(scenario, lam)
                if depends(strategy) or shared is None:
                    if progress:
                        progress(strategy, lam)
                    plan = plan_fn(sc, strategy, seed, executor, options)
                    shared = plan
                plan = shared
                times = tuple(float(u.time_s) for u in plan.uavs)
                energies = tuple(float(u.energy_j) for u in plan.uavs)
                points.append(BalancePoint(strategy, lam, depends(strategy), times, energies,
                                           p0_objective(times, energies, sc.params),
                                           float(plan.info.get("plan_wall_s", 0.0))))
    finally:
        if executor is not None:
            executor.shutdown()
    return BalanceSweep(scenario.name, lambdas, tuple(strategies), tuple(points))


def pareto_front(points: Sequence[BalancePoint]) -> list[BalancePoint]:
    """The distinct plans no other plan beats in both total energy and spread (lower is better in both; a plan
    equal in both to another counts once)."""
    uniq: dict[tuple, BalancePoint] = {}
    for p in points:
        key = (round(p.total_energy_j, 6), round(p.spread_s, 6))
        uniq.setdefault(key, p)
    cands = list(uniq.values())
    front = []
    for p in cands:
        dominated = any(q is not p and q.total_energy_j <= p.total_energy_j and q.spread_s <= p.spread_s
                        and (q.total_energy_j < p.total_energy_j or q.spread_s < p.spread_s) for q in cands)
        if not dominated:
            front.append(p)
    return sorted(front, key=lambda p: p.total_energy_j)


CLAIM_HEADERS = ["lambda", "ebtas_E_kJ", "best_other_E", "ebtas_spread_s", "best_other_spread", "lowest_E",
                 "smallest_spread", "claim"]


def claim_rows(sweep: BalanceSweep, reference: str = "ebtas") -> list[list]:
    """Per lambda: EBTAS's energy and spread against the best other strategy's, and whether the paper's claim
    (lowest energy and smallest spread) holds."""
    rows = []
    if reference not in sweep.strategies or len(sweep.strategies) < 2:
        return rows
    for lam in sweep.lambdas:
        ref = sweep.at(reference, lam)
        others = [sweep.at(s, lam) for s in sweep.strategies if s != reference]
        best_e = min(others, key=lambda p: p.total_energy_j)
        best_s = min(others, key=lambda p: p.spread_s)
        lowest_e = ref.total_energy_j <= best_e.total_energy_j
        smallest_s = ref.spread_s <= best_s.spread_s
        rows.append([lam, ref.total_energy_j / 1e3, f"{best_e.strategy} {best_e.total_energy_j / 1e3:.1f}",
                     ref.spread_s, f"{best_s.strategy} {best_s.spread_s:.1f}", "yes" if lowest_e else "no",
                     "yes" if smallest_s else "no", "holds" if lowest_e and smallest_s else "fails"])
    return rows


POINT_HEADERS = ["strategy", "lambda", "E_total_kJ", "avg_T_s", "max_T_s", "spread_s", "sum|T-Tavg|_s", "P0_kJ",
                 "pareto"]


def point_rows(sweep: BalanceSweep) -> list[list]:
    front = {id(p) for p in pareto_front(sweep.points)}
    keys = {(round(p.total_energy_j, 6), round(p.spread_s, 6)) for p in pareto_front(sweep.points)}
    rows = []
    for p in sweep.points:
        on_front = id(p) in front or (round(p.total_energy_j, 6), round(p.spread_s, 6)) in keys
        rows.append([p.strategy, p.lambda_balance if p.planned_with_lambda else f"{p.lambda_balance:g} (same plan)",
                     p.total_energy_j / 1e3, p.avg_time_s, p.max_time_s, p.spread_s, p.balance_s,
                     p.objective_j / 1e3, "*" if on_front else ""])
    return rows


def plot_balance(sweep: BalanceSweep, path: str | Path, paper: dict | None = None) -> Path:
    """Two panels: total energy against the spread of T_i, and against the largest T_i; one series per strategy
    (EBTAS's points joined in lambda order and labelled with lambda), the Pareto front (energy, spread) drawn,
    and the paper's Table I/II points when ``paper`` (``{strategy: {"time_s": ..., "total_energy_j": ...}}``)
    is given."""
    from .plots import colour as colour_of, pyplot

    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11.5, 4.8))
    front = pareto_front(sweep.points)
    for ax, xkey, xlabel in ((axes[0], "spread_s", "spread of completion times max T_i - min T_i [s]"),
                             (axes[1], "max_time_s", "largest completion time max T_i [s]")):
        for i, strategy in enumerate(sweep.strategies):
            pts = [p for p in sweep.points if p.strategy == strategy]
            xs = [getattr(p, xkey) for p in pts]
            ys = [p.total_energy_j / 1e3 for p in pts]
            colour = colour_of(i)
            if any(p.planned_with_lambda for p in pts):
                ax.plot(xs, ys, "-o", color=colour, label=f"{strategy} (planned per lambda)", zorder=3)
                labels: dict[tuple, list[str]] = {}   # one label per distinct point: "λ=0, 1" for equal plans
                for p, x, y in zip(pts, xs, ys):
                    labels.setdefault((round(x, 6), round(y, 6)), []).append(f"{p.lambda_balance:g}")
                for (x, y), lams in labels.items():
                    ax.annotate(f"λ={', '.join(lams)}", (x, y), textcoords="offset points", xytext=(5, 4),
                                fontsize=7, color=colour)
            else:
                ax.plot(xs[:1], ys[:1], "s", color=colour, markersize=8, label=f"{strategy} (any lambda)", zorder=3)
            if paper and strategy in paper:
                t = paper[strategy]["time_s"]
                px = (max(t) - min(t)) if xkey == "spread_s" else max(t)
                ax.plot([px], [paper[strategy]["total_energy_j"] / 1e3], marker="x", color=colour, markersize=9,
                        linestyle="none", label=f"{strategy}, paper's table", zorder=2)
        if xkey == "spread_s" and len(front) > 1:
            ax.step([p.spread_s for p in front[::-1]], [p.total_energy_j / 1e3 for p in front[::-1]],
                    where="post", color="grey", linestyle=":", linewidth=1, label="Pareto front", zorder=1)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("total energy [kJ]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="best")
    fig.suptitle(f"{sweep.scenario}: energy against the balance of completion times, "
                 f"λ = {', '.join(f'{v:g}' for v in sweep.lambdas)} J/s")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
