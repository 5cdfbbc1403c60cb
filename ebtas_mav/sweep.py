"""Sweeps: a grid of scenarios x strategies x seeds planned cell by cell into one results table.

A **cell** is one ``plan_fleet`` call: a scenario (a file, or a seeded random generator spec), a strategy and a
seed.  Cells are independent, so the parallelism is *across* cells — each cell plans with ``workers=1`` — through
any :class:`concurrent.futures.Executor`: a local :class:`~concurrent.futures.ProcessPoolExecutor` by default, or
a Dask ``distributed`` cluster (``Client(address).get_executor()``); both run the same code path
(:func:`run_sweep`).

Results are one row per cell (:data:`RESULT_COLUMNS`), appended to the output CSV as cells finish and rewritten
in grid order at the end, so the table does not depend on which worker finished first.  A sweep **resumes**:
a cell whose row is already in the output file is not recomputed.  Rows are matched by the cell key
``scenario/strategy/seed`` and checked against a fingerprint of everything that determines the result (the
scenario's full content, the strategy and its parameters, the seed, the planner and trajectory options), so a
results file written under another configuration is refused rather than silently mixed.

Config file (TOML)::

    name = "sweep-small"
    seeds = [0, 1]                       # or an integer n for seeds 0..n-1
    strategies = ["ebtas", "region"]     # or tables: {label = "ebtas-plain", strategy = "ebtas",
                                         #             planner = {outer_loop = false}, params = {restarts = 4}}
    out = "sweep-small.csv"              # optional default of --out (relative to the config file)
    [planner]                            # PlannerOptions fields (all cells)
    outer_loop = false
    [trajectory]                         # TrajectoryOptions fields (all cells)
    max_iterations = 10
    [[scenarios]]                        # a random generator spec (ebtas_mav.generate.random_scenario) ...
    name = "k5-n2"
    points = 5
    uavs = 2
    q_range = [50, 200]
    map_m = 800
    gbs_spacing_m = 400
    [[scenarios]]                        # ... or a scenario file (relative to the config file)
    name = "paper-2uav"
    file = "paper-2uav-fig7.toml"

For a random spec the cell's seed draws the scenario *and* seeds the strategy; for a file it seeds the strategy
only.  A strategy is a registered name (``ebtas``, ``region``, ``shortest``, ``kmeans``) or ``module:Class``,
an importable class built as ``Class(seed=seed, **params)`` with ``assign(scenario) -> Assignment``.
"""
from __future__ import annotations

import csv
import dataclasses
import hashlib
import importlib
import json
import math
import sys
import time
import tomllib
from concurrent.futures import Executor, Future, as_completed
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from .errors import EbtasError, ScenarioError
from .executors import open_executor

#: Columns of the results table, in order.  ``TIMING_COLUMNS`` differ between runs; every other column is a
#: deterministic function of the cell.
RESULT_COLUMNS = ("cell", "scenario", "strategy", "seed", "points", "uavs", "status", "objective_j",
                  "total_energy_j", "flight_energy_j", "avg_time_s", "max_time_s", "min_time_s", "flown_m",
                  "straight_m", "legs_solved", "plan_wall_s", "cell_wall_s", "message", "fingerprint")
TIMING_COLUMNS = ("plan_wall_s", "cell_wall_s")
_INT_COLUMNS = ("seed", "points", "uavs", "legs_solved")
_FLOAT_COLUMNS = ("objective_j", "total_energy_j", "flight_energy_j", "avg_time_s", "max_time_s", "min_time_s",
                  "flown_m", "straight_m", "plan_wall_s", "cell_wall_s")


# --------------------------------------------------------------------------------------------- specs
@dataclass(frozen=True)
class ScenarioSpec:
    """Where a cell's scenario comes from: a ``file`` or a random generator spec (``points``, ``uavs``, ...)."""

    name: str
    file: Path | None = None
    points: int | None = None
    uavs: int | None = None
    q_range: tuple[float, float] = (50.0, 500.0)
    q_mbit: float | None = None
    map_m: float = 2000.0
    gbs_spacing_m: float = 500.0

    def __post_init__(self) -> None:
        if (self.file is None) == (self.points is None):
            raise ScenarioError(f"sweep scenario {self.name!r}: give either file or points/uavs, not "
                                f"{'both' if self.file is not None else 'neither'}")
        if self.file is None:
            for attr in ("points", "uavs"):
                value = getattr(self, attr)
                if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                    raise ScenarioError(f"sweep scenario {self.name!r}: {attr} must be a positive integer, "
                                        f"got {value!r}")

    def build(self, seed: int):
        """The scenario of this spec for ``seed`` (random specs are drawn with it; files ignore it)."""
        if self.file is not None:
            from .scenario import load_scenario

            return load_scenario(self.file)
        from .generate import random_scenario

        return random_scenario(self.points, self.uavs, seed, q_mbit=self.q_mbit, q_range=tuple(self.q_range),
                               map_m=self.map_m, gbs_spacing_m=self.gbs_spacing_m)


@dataclass(frozen=True)
class StrategySpec:
    """A strategy column of the grid: ``label`` (the table's name for it), the registered name or
    ``module:Class``, constructor ``params`` and per-strategy ``planner`` option overrides."""

    label: str
    strategy: str
    params: tuple[tuple[str, Any], ...] = ()
    planner: tuple[tuple[str, Any], ...] = ()

    @classmethod
    def of(cls, label: str, strategy: str | None = None, params: Mapping | None = None,
           planner: Mapping | None = None) -> "StrategySpec":
        return cls(label, strategy or label, tuple(sorted(dict(params or {}).items())),
                   tuple(sorted(dict(planner or {}).items())))

    def build(self, seed: int) -> "str | object":
        """A registered name is passed to ``plan_fleet`` as it is; ``module:Class`` is imported and built."""
        if ":" not in self.strategy:
            return self.strategy
        module_name, _, attr = self.strategy.partition(":")
        try:
            factory = getattr(importlib.import_module(module_name), attr)
        except (ImportError, AttributeError) as exc:
            raise ScenarioError(f"sweep strategy {self.label!r}: cannot import {self.strategy!r}: {exc}") from None
        obj = factory(seed=seed, **dict(self.params))
        if getattr(obj, "name", None) is None:
            obj.name = self.label
        return obj


@dataclass(frozen=True)
class SweepCell:
    """One cell of the grid, with its scenario already built (so a cluster worker needs no files)."""

    scenario_spec: ScenarioSpec
    strategy: StrategySpec
    seed: int
    planner: Mapping[str, Any]
    trajectory: Mapping[str, Any]
    scenario: Any = field(compare=False, repr=False)

    @property
    def key(self) -> str:
        """``scenario/strategy/seed``: the cell's name in the results table."""
        return f"{self.scenario_spec.name}/{self.strategy.label}/{self.seed}"

    def planner_options(self):
        from .planner import PlannerOptions
        from .trajectory.options import TrajectoryOptions

        merged = {**dict(self.planner), **dict(self.strategy.planner)}
        traj = TrajectoryOptions(**dict(self.trajectory)) if self.trajectory else None
        try:
            return PlannerOptions(**merged, trajectory_options=traj)
        except TypeError as exc:
            raise ScenarioError(f"sweep cell {self.key}: bad planner option: {exc}") from None

    @property
    def fingerprint(self) -> str:
        """Hash of everything that determines the cell's result (12 hex digits)."""
        blob = json.dumps({"scenario": self.scenario.to_dict(), "strategy": self.strategy.strategy,
                           "strategy_params": list(map(list, self.strategy.params)), "seed": self.seed,
                           "planner": {**dict(self.planner), **dict(self.strategy.planner)},
                           "trajectory": dict(self.trajectory)}, sort_keys=True, default=str)
        return hashlib.sha1(blob.encode()).hexdigest()[:12]


@dataclass(frozen=True)
class SweepConfig:
    """The grid: scenario specs x strategy specs x seeds, with planner/trajectory options for every cell."""

    name: str
    scenarios: tuple[ScenarioSpec, ...]
    strategies: tuple[StrategySpec, ...]
    seeds: tuple[int, ...]
    planner: Mapping[str, Any] = field(default_factory=dict)
    trajectory: Mapping[str, Any] = field(default_factory=dict)
    out: Path | None = None

    def cells(self) -> list[SweepCell]:
        """Every cell in grid order (scenario, then seed, then strategy); scenarios are built here."""
        labels = [s.label for s in self.strategies]
        if len(set(labels)) != len(labels):
            raise ScenarioError(f"sweep {self.name!r}: strategy labels repeat: {labels}")
        names = [s.name for s in self.scenarios]
        if len(set(names)) != len(names):
            raise ScenarioError(f"sweep {self.name!r}: scenario names repeat: {names}")
        cells = []
        for spec in self.scenarios:
            for seed in self.seeds:
                scenario = spec.build(seed)
                for strategy in self.strategies:
                    cells.append(SweepCell(spec, strategy, int(seed), dict(self.planner), dict(self.trajectory),
                                           scenario))
        return cells


def _seeds(value: Any, where: str) -> tuple[int, ...]:
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 1:
            raise ScenarioError(f"{where}: seeds must be >= 1 (a count) or a list, got {value!r}")
        return tuple(range(value))
    if isinstance(value, list) and value and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
        if len(set(value)) != len(value):
            raise ScenarioError(f"{where}: seeds repeat: {value!r}")
        return tuple(value)
    raise ScenarioError(f"{where}: seeds must be a positive integer or a non-empty list of integers, got {value!r}")


def sweep_config_from_dict(data: Mapping[str, Any], base_dir: Path = Path("."), source: str = "sweep") -> SweepConfig:
    """Validate a parsed config (see the module docstring); relative paths are resolved against ``base_dir``."""
    known = {"name", "seeds", "strategies", "scenarios", "planner", "trajectory", "out"}
    unknown = set(data) - known
    if unknown:
        raise ScenarioError(f"{source}: unknown key(s) {sorted(unknown)} (known: {sorted(known)})")
    for key in ("scenarios", "strategies", "seeds"):
        if key not in data:
            raise ScenarioError(f"{source}: missing {key!r}")
    scenarios = []
    spec_fields = {f.name for f in dataclasses.fields(ScenarioSpec)}
    for i, item in enumerate(data["scenarios"]):
        where = f"{source}: scenarios[{i}]"
        if not isinstance(item, Mapping) or "name" not in item:
            raise ScenarioError(f"{where}: expected a table with a name, got {item!r}")
        bad = set(item) - spec_fields
        if bad:
            raise ScenarioError(f"{where}: unknown key(s) {sorted(bad)} (known: {sorted(spec_fields)})")
        item = dict(item)
        if "file" in item:
            item["file"] = (base_dir / item["file"]).resolve()
        if "q_range" in item:
            item["q_range"] = tuple(float(v) for v in item["q_range"])
        try:
            scenarios.append(ScenarioSpec(**item))
        except ScenarioError as exc:
            raise ScenarioError(f"{where}: {exc}") from None
    strategies = []
    for i, item in enumerate(data["strategies"]):
        if isinstance(item, str):
            strategies.append(StrategySpec.of(item))
        elif isinstance(item, Mapping) and ("label" in item or "strategy" in item):
            bad = set(item) - {"label", "strategy", "params", "planner"}
            if bad:
                raise ScenarioError(f"{source}: strategies[{i}]: unknown key(s) {sorted(bad)}")
            label = item.get("label", item.get("strategy"))
            strategies.append(StrategySpec.of(label, item.get("strategy"), item.get("params"), item.get("planner")))
        else:
            raise ScenarioError(f"{source}: strategies[{i}]: expected a name or a table with label/strategy, "
                                f"got {item!r}")
    if not scenarios or not strategies:
        raise ScenarioError(f"{source}: needs at least one scenario and one strategy")
    out = data.get("out")
    return SweepConfig(name=str(data.get("name", Path(source).stem)), scenarios=tuple(scenarios),
                       strategies=tuple(strategies), seeds=_seeds(data["seeds"], f"{source}: seeds"),
                       planner=dict(data.get("planner", {})), trajectory=dict(data.get("trajectory", {})),
                       out=(base_dir / out).resolve() if out else None)


def load_sweep_config(path: str | Path) -> SweepConfig:
    """Read a sweep config (TOML); errors name the file and the field."""
    path = Path(path)
    if not path.exists():
        raise ScenarioError(f"{path}: no such file")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read sweep config: {exc}") from None
    return sweep_config_from_dict(data, path.parent, str(path))


# --------------------------------------------------------------------------------------------- one cell
def run_cell(cell: SweepCell) -> dict[str, Any]:
    """Plan one cell in this process (``workers=1``) and return its results row.

    A user-caused failure (:class:`~ebtas_mav.errors.EbtasError`, e.g. an infeasible leg) becomes a row with
    ``status = "error"`` and the message; anything else is a bug and propagates.
    """
    from .planner import plan_fleet

    started = time.perf_counter()
    scenario = cell.scenario
    row: dict[str, Any] = {c: "" for c in RESULT_COLUMNS}
    row.update(cell=cell.key, scenario=cell.scenario_spec.name, strategy=cell.strategy.label, seed=cell.seed,
               points=scenario.n_points, uavs=scenario.n_uavs, fingerprint=cell.fingerprint)
    try:
        plan = plan_fleet(scenario, cell.strategy.build(cell.seed), seed=cell.seed, workers=1,
                          options=cell.planner_options(),
                          strategy_params=dict(cell.strategy.params) if ":" not in cell.strategy.strategy else None)
    except EbtasError as exc:
        row.update(status="error", message=str(exc), cell_wall_s=time.perf_counter() - started)
        return row
    times = [u.time_s for u in plan.uavs]
    row.update(status="ok", objective_j=plan.objective, total_energy_j=plan.total_energy_j,
               flight_energy_j=sum(u.energy_breakdown_j.get("flight", 0.0) for u in plan.uavs),
               avg_time_s=plan.avg_time_s, max_time_s=max(times), min_time_s=min(times),
               flown_m=sum(u.distance_m for u in plan.uavs), straight_m=sum(u.straight_distance_m for u in plan.uavs),
               legs_solved=plan.info.get("legs_solved", ""), plan_wall_s=plan.info.get("plan_wall_s", ""),
               cell_wall_s=time.perf_counter() - started)
    return row


# --------------------------------------------------------------------------------------------- results file
def _journal_path(out: Path) -> Path:
    """Rows are appended to a CSV: ``out`` itself, or ``out.journal.csv`` beside a Parquet ``out``."""
    return out if out.suffix.lower() != ".parquet" else out.with_name(out.name + ".journal.csv")


def _typed(row: Mapping[str, Any]) -> dict[str, Any]:
    out = {c: row.get(c, "") for c in RESULT_COLUMNS}
    for c in _INT_COLUMNS:
        if out[c] not in ("", None):
            out[c] = int(out[c])
    for c in _FLOAT_COLUMNS:
        if out[c] not in ("", None):
            out[c] = float(out[c])
    return out


def read_results(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a results file (CSV, or Parquet with its journal), typed; ``[]`` if there is none."""
    path = Path(path)
    journal = _journal_path(path)
    if journal.exists():
        with journal.open(newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            if reader.fieldnames is not None and list(reader.fieldnames) != list(RESULT_COLUMNS):
                raise ScenarioError(f"{journal}: not a sweep results table (columns {reader.fieldnames})")
            return [_typed(r) for r in reader]
    if path.exists() and path.suffix.lower() == ".parquet":
        pq = _require_pyarrow(path)
        return [_typed({k: ("" if v is None else v) for k, v in r.items()}) for r in pq.read_table(path).to_pylist()]
    return []


def _require_pyarrow(path: Path):
    try:
        import pyarrow.parquet as pq
    except ImportError:
        raise ScenarioError(f"{path}: writing Parquet needs pyarrow (pip install pyarrow); use a .csv output "
                            f"instead") from None
    return pq


def _format(value: Any) -> str:
    return repr(value) if isinstance(value, float) else str(value)


def _write_table(out: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Write the whole table (atomically): CSV, or Parquet plus its CSV journal."""
    journal = _journal_path(out)
    tmp = journal.with_name(journal.name + ".tmp")
    with tmp.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(RESULT_COLUMNS)
        for r in rows:
            writer.writerow([_format(r.get(c, "")) for c in RESULT_COLUMNS])
    tmp.replace(journal)
    if out.suffix.lower() == ".parquet":
        pq = _require_pyarrow(out)
        import pyarrow as pa

        columns = {c: [None if r.get(c, "") == "" else r[c] for r in rows] for c in RESULT_COLUMNS}
        pq.write_table(pa.table(columns), out)


class _Journal:
    """Appends finished rows to the CSV journal at once (flushed), so an interrupted sweep loses nothing."""

    def __init__(self, path: Path):
        self.path = path
        new = not path.exists() or path.stat().st_size == 0
        path.parent.mkdir(parents=True, exist_ok=True)
        self.fh = path.open("a", newline="", encoding="utf-8")
        self.writer = csv.writer(self.fh)
        if new:
            self.writer.writerow(RESULT_COLUMNS)
            self.fh.flush()

    def append(self, row: Mapping[str, Any]) -> None:
        self.writer.writerow([_format(row.get(c, "")) for c in RESULT_COLUMNS])
        self.fh.flush()

    def close(self) -> None:
        self.fh.close()


# --------------------------------------------------------------------------------------------- executors
#: The executor the cells run on: a Dask cluster's (``dask_address``), a local process pool of ``workers`` (default:
#: the CPU count), or ``None`` (in this process) for 1 worker (:func:`ebtas_mav.executors.open_executor`).
sweep_executor = open_executor


# --------------------------------------------------------------------------------------------- the sweep
@dataclass
class SweepResult:
    """The whole table in grid order, and which cells ran now and which were already in the file."""

    rows: list[dict[str, Any]]
    ran: list[str]
    skipped: list[str]
    out: Path


def run_sweep(cells: SweepConfig | Sequence[SweepCell], out: str | Path, executor: Executor | None = None,
              workers: int | None = None, dask_address: str | None = None, progress: bool | None = None,
              cell_fn: Callable[[SweepCell], dict] = run_cell) -> SweepResult:
    """Run every cell not already in ``out`` and write the full table (grid order) to ``out``.

    ``executor`` (any :class:`concurrent.futures.Executor`) wins; else :func:`sweep_executor` builds one from
    ``dask_address`` / ``workers``.  ``progress``: a tqdm bar on stderr (default: only on a terminal).
    Rows already in ``out`` must carry the fingerprint of the same cell, or :class:`ScenarioError` is raised
    (the file was written under another configuration).  Rows of cells no longer in the grid are kept at the
    end of the table.
    """
    out = Path(out)
    if out.suffix.lower() == ".parquet":
        _require_pyarrow(out)
    grid = cells.cells() if isinstance(cells, SweepConfig) else list(cells)
    keys = [c.key for c in grid]
    if len(set(keys)) != len(keys):
        raise ScenarioError(f"sweep: cells repeat: {sorted(k for k in set(keys) if keys.count(k) > 1)}")
    existing = {r["cell"]: r for r in read_results(out)}
    todo, skipped = [], []
    for c in grid:
        row = existing.get(c.key)
        if row is None:
            todo.append(c)
        elif row["fingerprint"] != c.fingerprint:
            raise ScenarioError(f"{out}: cell {c.key} was computed under another configuration (fingerprint "
                                f"{row['fingerprint']}, now {c.fingerprint}); write to a new --out file")
        else:
            skipped.append(c.key)
    show = sys.stderr.isatty() if progress is None else progress
    ran: list[str] = []
    with ExitStack() as stack:
        if executor is None and (dask_address is not None or (workers or 0) != 1):
            # connect before the journal is opened: a scheduler nobody answers at fails in one line and leaves
            # no results file behind (not a header-only one)
            executor = stack.enter_context(sweep_executor(workers, dask_address))
        bar = None
        if show and todo:
            from tqdm import tqdm

            bar = tqdm(total=len(grid), initial=len(skipped), desc="sweep", unit="cell", file=sys.stderr)
            stack.callback(bar.close)
        journal = _Journal(_journal_path(out))
        stack.callback(journal.close)
        _run_cells(todo, executor, cell_fn, journal, existing, ran, bar)
    order = {k: i for i, k in enumerate(keys)}
    rows = sorted(existing.values(), key=lambda r: order.get(r["cell"], len(order)))
    _write_table(out, rows)
    return SweepResult(rows=[_typed(r) for r in rows], ran=ran, skipped=skipped, out=out)


def _run_cells(todo: Sequence[SweepCell], executor: Executor | None, cell_fn, journal: _Journal,
               rows: dict[str, dict], ran: list[str], bar) -> None:
    def done(row: dict) -> None:
        rows[row["cell"]] = row
        journal.append(row)
        ran.append(row["cell"])
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(row["cell"], refresh=False)

    if executor is None:
        for cell in todo:
            done(cell_fn(cell))
        return
    futures: list[Future] = [executor.submit(cell_fn, cell) for cell in todo]
    try:
        for fut in as_completed(futures):
            done(fut.result())
    finally:
        for fut in futures:
            fut.cancel()


def summarise(rows: Sequence[Mapping[str, Any]]) -> list[list[Any]]:
    """Per (scenario, strategy): cells ok / all, and the means of P0, total energy, average and maximum T and
    plan wall time over the ok cells (the CLI's closing table)."""
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["scenario"], r["strategy"]), []).append(r)
    table = []
    for (scenario, strategy), rs in groups.items():
        ok = [r for r in rs if r["status"] == "ok"]

        def mean(col):
            return sum(float(r[col]) for r in ok) / len(ok) if ok else math.nan

        table.append([scenario, strategy, f"{len(ok)}/{len(rs)}", mean("objective_j"), mean("total_energy_j"),
                      mean("avg_time_s"), mean("max_time_s"), mean("plan_wall_s")])
    return table


SUMMARY_HEADERS = ["scenario", "strategy", "ok", "mean_P0_J", "mean_energy_J", "mean_avg_T_s", "mean_max_T_s",
                   "mean_plan_s"]
