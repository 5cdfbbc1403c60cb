"""Sweeps: grid, cells, resume, results table, local pool vs Dask cluster (ebtas_mav.sweep, ``ebtas sweep``)."""
from __future__ import annotations

import csv
from pathlib import Path

import pytest

from ebtas_mav.cli import main
from ebtas_mav.errors import ScenarioError
from ebtas_mav.generate import random_scenario
from ebtas_mav.planner import PlannerOptions, plan_fleet
from ebtas_mav.sweep import (RESULT_COLUMNS, TIMING_COLUMNS, load_sweep_config, read_results, run_cell, run_sweep,
                             sweep_config_from_dict)
from ebtas_mav.trajectory.options import TrajectoryOptions

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

#: Tiny cells (5 points, 2 UAVs, 800 m map, coarse legs) keep every sweep here to a few seconds.
TINY = {"name": "k5-n2", "points": 5, "uavs": 2, "q_range": [50.0, 200.0], "map_m": 800.0, "gbs_spacing_m": 400.0}
FAST_TRAJECTORY = {"max_iterations": 6}


def tiny_config(seeds=(0, 1), strategies=("region", "shortest"), planner=None, **extra):
    data = {"name": "tiny", "seeds": list(seeds), "strategies": list(strategies), "scenarios": [dict(TINY)],
            "planner": planner or {"outer_loop": False}, "trajectory": dict(FAST_TRAJECTORY)}
    data.update(extra)
    return sweep_config_from_dict(data)


def comparable(rows):
    """The table without its timing columns (which differ from run to run)."""
    return [{c: r[c] for c in RESULT_COLUMNS if c not in TIMING_COLUMNS} for r in rows]


# ------------------------------------------------------------------------------------------ config
def test_grid_order_and_keys():
    cfg = tiny_config(seeds=(3, 1), strategies=("region", "shortest"))
    cells = cfg.cells()
    assert [c.key for c in cells] == ["k5-n2/region/3", "k5-n2/shortest/3", "k5-n2/region/1", "k5-n2/shortest/1"]
    # a random spec's seed draws the scenario: the same seed gives the same scenario, another seed another one
    assert cells[0].scenario.to_dict() == random_scenario(5, 2, 3, q_range=(50, 200), map_m=800,
                                                          gbs_spacing_m=400).to_dict()
    assert cells[0].scenario.to_dict() == cells[1].scenario.to_dict()
    assert cells[0].scenario.to_dict() != cells[2].scenario.to_dict()


def test_fingerprint_tracks_everything_that_changes_the_result():
    base = tiny_config().cells()[0]
    assert tiny_config().cells()[0].fingerprint == base.fingerprint
    changed = [
        tiny_config(planner={"outer_loop": True}).cells()[0],
        sweep_config_from_dict({"seeds": [0], "strategies": ["region"], "scenarios": [dict(TINY, map_m=900.0)],
                                "planner": {"outer_loop": False}, "trajectory": dict(FAST_TRAJECTORY)}).cells()[0],
        sweep_config_from_dict({"seeds": [0], "strategies": ["region"], "scenarios": [dict(TINY)],
                                "planner": {"outer_loop": False}, "trajectory": {"max_iterations": 7}}).cells()[0],
    ]
    assert all(c.key == base.key for c in changed)
    assert len({base.fingerprint, *(c.fingerprint for c in changed)}) == 4


@pytest.mark.parametrize("data, fragment", [
    ({"seeds": [0], "strategies": ["region"]}, "missing 'scenarios'"),
    ({"seeds": [0], "strategies": ["region"], "scenarios": [dict(TINY, colour=1)]}, "scenarios[0]: unknown key"),
    ({"seeds": [0], "strategies": ["region"], "scenarios": [{"name": "x"}]}, "either file or points"),
    ({"seeds": [0], "strategies": ["region"], "scenarios": [dict(TINY, points=0)]}, "points must be a positive"),
    ({"seeds": 0, "strategies": ["region"], "scenarios": [dict(TINY)]}, "seeds must be"),
    ({"seeds": [1, 1], "strategies": ["region"], "scenarios": [dict(TINY)]}, "seeds repeat"),
    ({"seeds": [0], "strategies": [3], "scenarios": [dict(TINY)]}, "strategies[0]"),
    ({"seeds": [0], "strategies": ["region"], "scenarios": [dict(TINY)], "colour": 1}, "unknown key"),
])
def test_config_errors_name_the_field(data, fragment):
    with pytest.raises(ScenarioError) as info:
        sweep_config_from_dict(data, source="cfg.toml")
    assert fragment in str(info.value) and "cfg.toml" in str(info.value)


def test_example_config_loads(tmp_path):
    cfg = load_sweep_config(EXAMPLES / "sweep-small.toml")
    cells = cfg.cells()
    assert len(cells) == len(cfg.scenarios) * len(cfg.seeds) * len(cfg.strategies) == 12
    plain = [c for c in cells if c.strategy.label == "ebtas-plain"][0]
    assert plain.planner_options().outer_loop is False
    assert plain.planner_options().trajectory_options == TrajectoryOptions(max_iterations=8)


def test_file_scenario_relative_to_config(tmp_path):
    (tmp_path / "scenarios").mkdir()
    (tmp_path / "scenarios" / "paper.toml").write_text((EXAMPLES / "paper-2uav-fig7.toml").read_text())
    (tmp_path / "sweep.toml").write_text('seeds = [0]\nstrategies = ["region"]\n[[scenarios]]\nname = "paper"\n'
                                         'file = "scenarios/paper.toml"\n')
    cell = load_sweep_config(tmp_path / "sweep.toml").cells()[0]
    assert cell.scenario.n_points == 20 and cell.scenario.name == "paper-2uav-fig7"
    (tmp_path / "bad.toml").write_text('seeds = [0]\nstrategies = ["region"]\n[[scenarios]]\nname = "x"\n'
                                       'file = "nowhere.toml"\n')
    with pytest.raises(ScenarioError, match="nowhere.toml: no such file"):
        load_sweep_config(tmp_path / "bad.toml").cells()


# ------------------------------------------------------------------------------------------ one cell
def test_cell_row_is_the_plan():
    cell = tiny_config(seeds=(2,), strategies=("shortest",)).cells()[0]
    row = run_cell(cell)
    plan = plan_fleet(random_scenario(5, 2, 2, q_range=(50, 200), map_m=800, gbs_spacing_m=400), "shortest",
                      seed=2, workers=1, options=PlannerOptions(outer_loop=False,
                                                                trajectory_options=TrajectoryOptions(max_iterations=6)))
    assert row["status"] == "ok"
    assert row["objective_j"] == pytest.approx(plan.objective, rel=1e-9)
    assert row["total_energy_j"] == pytest.approx(plan.total_energy_j, rel=1e-9)
    assert row["avg_time_s"] == pytest.approx(plan.avg_time_s, rel=1e-9)
    assert row["max_time_s"] == pytest.approx(max(u.time_s for u in plan.uavs), rel=1e-9)
    assert row["min_time_s"] == pytest.approx(min(u.time_s for u in plan.uavs), rel=1e-9)
    assert row["legs_solved"] == plan.info["legs_solved"] == 5 + 2  # K + N legs, each solved once
    assert (row["points"], row["uavs"]) == (5, 2)


def test_imported_strategy_class_equals_registered_name():
    cfg = sweep_config_from_dict({
        "seeds": [0], "scenarios": [dict(TINY)], "planner": {"outer_loop": False}, "trajectory": FAST_TRAJECTORY,
        "strategies": ["region", {"label": "region-by-class", "strategy": "ebtas_mav.assignment:RegionStrategy"}]})
    by_name, by_class = (run_cell(c) for c in cfg.cells())
    assert by_class["strategy"] == "region-by-class"
    for col in ("objective_j", "total_energy_j", "avg_time_s", "max_time_s", "legs_solved"):
        assert by_class[col] == by_name[col]


def test_user_error_becomes_an_error_row_and_the_sweep_goes_on(tmp_path):
    cfg = sweep_config_from_dict({
        "seeds": [0], "strategies": ["region"], "planner": {"outer_loop": False}, "trajectory": FAST_TRAJECTORY,
        "scenarios": [dict(TINY, name="too-few-points", points=2, uavs=3), dict(TINY)]})
    result = run_sweep(cfg, tmp_path / "r.csv", workers=1)
    bad, good = result.rows
    assert bad["status"] == "error" and "3 UAVs but only 2 cruise points" in bad["message"]
    assert good["status"] == "ok" and good["objective_j"] > 0


# ------------------------------------------------------------------------------------------ resume
def test_resume_runs_only_the_missing_cells(tmp_path):
    out = tmp_path / "results.csv"
    half = run_sweep(tiny_config(seeds=(0,)), out, workers=1)
    assert half.ran == ["k5-n2/region/0", "k5-n2/shortest/0"] and half.skipped == []
    whole = run_sweep(tiny_config(seeds=(0, 1)), out, workers=1)
    assert sorted(whole.ran) == ["k5-n2/region/1", "k5-n2/shortest/1"]
    assert whole.skipped == ["k5-n2/region/0", "k5-n2/shortest/0"]
    # the first half's rows are the very same rows (their wall times too: not recomputed), in grid order
    assert whole.rows[0] == half.rows[0] and whole.rows[1] == half.rows[1]
    assert [r["cell"] for r in read_results(out)] == [r["cell"] for r in whole.rows]
    again = run_sweep(tiny_config(seeds=(0, 1)), out, workers=1)
    assert again.ran == [] and again.rows == whole.rows


def test_interrupted_sweep_keeps_finished_rows(tmp_path):
    out = tmp_path / "results.csv"
    calls = []

    def crash_on_third(cell):
        calls.append(cell.key)
        if len(calls) == 3:
            raise RuntimeError("worker lost")
        return run_cell(cell)

    with pytest.raises(RuntimeError, match="worker lost"):
        run_sweep(tiny_config(), out, workers=1, cell_fn=crash_on_third)
    assert [r["cell"] for r in read_results(out)] == calls[:2]
    resumed = run_sweep(tiny_config(), out, workers=1)
    assert resumed.ran == calls[2:] + ["k5-n2/shortest/1"]


def test_results_of_another_configuration_are_refused(tmp_path):
    out = tmp_path / "results.csv"
    run_sweep(tiny_config(seeds=(0,), strategies=("region",)), out, workers=1)
    with pytest.raises(ScenarioError, match="another configuration"):
        run_sweep(tiny_config(seeds=(0,), strategies=("region",), planner={"outer_loop": True}), out, workers=1)


def test_parquet_needs_pyarrow_or_round_trips(tmp_path):
    cfg = tiny_config(seeds=(0,), strategies=("region",))
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        with pytest.raises(ScenarioError, match="pyarrow"):
            run_sweep(cfg, tmp_path / "r.parquet", workers=1)
        return
    result = run_sweep(cfg, tmp_path / "r.parquet", workers=1)
    assert comparable(read_results(tmp_path / "r.parquet")) == comparable(result.rows)


# ------------------------------------------------------------------------------------------ executors
def test_process_pool_and_dask_cluster_give_the_in_process_table(tmp_path):
    """The same grid in this process, on a 2-process local pool and on a Dask LocalCluster (127.0.0.1):
    one table, apart from the timing columns."""
    import distributed

    cfg = tiny_config(seeds=(0, 1), strategies=("region", "shortest", "ebtas"),
                      planner={"outer_loop": True, "candidates_planned": 1, "max_rounds": 1})
    serial = run_sweep(cfg, tmp_path / "serial.csv", workers=1)
    pool = run_sweep(cfg, tmp_path / "pool.csv", workers=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        dask = run_sweep(cfg, tmp_path / "dask.csv", dask_address=cluster.scheduler_address)
    assert len(serial.rows) == 6 and all(r["status"] == "ok" for r in serial.rows)
    assert comparable(pool.rows) == comparable(serial.rows)
    assert comparable(dask.rows) == comparable(serial.rows)
    assert sorted(dask.ran) == sorted(r["cell"] for r in serial.rows)


def test_unreachable_dask_scheduler_is_a_clear_error(tmp_path):
    import socket

    with socket.socket() as s:  # a free port on loopback that nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    from ebtas_mav import sweep

    with pytest.raises(ScenarioError, match="cannot connect"):
        with sweep.sweep_executor(dask_address=f"tcp://127.0.0.1:{port}", connect_timeout_s=1):
            pass


def test_cli_sweep_on_an_unreachable_scheduler_fails_in_one_line_and_writes_no_table(tmp_path, capsys):
    import socket

    import dask

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "r.csv"
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        code = main(["sweep", str(EXAMPLES / "sweep-small.toml"), "--out", str(out), "--dask",
                     f"tcp://127.0.0.1:{port}"])
    err = capsys.readouterr().err
    assert code == 2 and "cannot connect to the scheduler" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()     # no header-only table


def _free_loopback_port() -> int:
    import socket

    with socket.socket() as s:  # a free port on loopback that nobody listens on
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


TINY_TOML = ('strategies = ["region"]\n[planner]\nouter_loop = false\n[trajectory]\nmax_iterations = 6\n'
             '[[scenarios]]\nname = "k5-n2"\npoints = 5\nuavs = 2\nq_range = [50, 200]\nmap_m = 800\n'
             'gbs_spacing_m = 400\n')


def test_an_unreachable_scheduler_leaves_the_earlier_results_as_they_were(tmp_path, capsys):
    """`ebtas sweep --dask` at a loopback port nobody listens on, over a results table of an earlier run with a
    cell still to do: the process exits non-zero with one line naming the address, and the table is unchanged
    (byte for byte: not rewritten, no header or row appended)."""
    import os
    import subprocess
    import sys

    cfg = tmp_path / "sweep.toml"
    cfg.write_text("seeds = [0]\n" + TINY_TOML)
    out = tmp_path / "r.csv"
    assert main(["sweep", str(cfg), "--out", str(out), "--workers", "1"]) == 0
    capsys.readouterr()
    before = out.read_bytes()
    cfg.write_text("seeds = [0, 1]\n" + TINY_TOML)          # seed 1 still to do
    address = f"tcp://127.0.0.1:{_free_loopback_port()}"
    proc = subprocess.run([sys.executable, "-m", "ebtas_mav.cli", "sweep", str(cfg), "--out", str(out), "--dask",
                           address], capture_output=True, text=True, timeout=300, cwd=tmp_path,
                          env={**os.environ, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "1s"})
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == "" and proc.stderr.count("\n") == 1
    assert proc.stderr.startswith(f"ebtas: error: --dask {address}: cannot connect to the scheduler")
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.csv", "sweep.toml"]


def test_sweep_dask_without_dask_installed_is_one_line_and_writes_no_table(tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "distributed", None)     # `import distributed` raises ImportError
    out = tmp_path / "r.csv"
    code = main(["sweep", str(EXAMPLES / "sweep-small.toml"), "--out", str(out), "--dask",
                 f"tcp://127.0.0.1:{_free_loopback_port()}"])
    err = capsys.readouterr().err
    assert code == 2 and err == 'ebtas: error: --dask needs the dask distributed package (pip install ' \
                                '"dask[distributed]")\n'
    assert not out.exists()


# ------------------------------------------------------------------------------------------ CLI
def test_cli_sweep_writes_the_table_and_resumes(tmp_path, capsys):
    cfg = tmp_path / "sweep.toml"
    cfg.write_text('seeds = [0]\nstrategies = ["region"]\n[planner]\nouter_loop = false\n[trajectory]\n'
                   'max_iterations = 6\n[[scenarios]]\nname = "k5-n2"\npoints = 5\nuavs = 2\nq_range = [50, 200]\n'
                   'map_m = 800\ngbs_spacing_m = 400\n')
    out = tmp_path / "r.csv"
    assert main(["sweep", str(cfg), "--out", str(out), "--workers", "1"]) == 0
    first = capsys.readouterr().out
    assert "1 cell(s) planned, 0 already" in first
    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["cell"] for r in rows] == ["k5-n2/region/0"] and rows[0]["status"] == "ok"
    assert main(["sweep", str(cfg), "--out", str(out), "--workers", "1"]) == 0
    assert "0 cell(s) planned, 1 already" in capsys.readouterr().out
    assert main(["sweep", str(cfg), "--out", str(out), "--dask", "tcp://127.0.0.1:1", "--workers", "2"]) == 2
    assert "exclude each other" in capsys.readouterr().err
