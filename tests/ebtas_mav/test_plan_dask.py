"""``ebtas plan --dask ADDRESS``: one plan's legs on a Dask distributed cluster (a LocalCluster on 127.0.0.1)
give the plan of the local process pool; a bad address or ``--dask`` with ``--workers`` is a one-line error."""
from __future__ import annotations

import json
import os
import socket

import pytest

from ebtas_mav.cli import main

import distributed  # noqa: E402

#: Keys of plan.json that are wall times (they differ between any two runs).
TIMING_KEYS = {"plan_wall_s", "leg_solve_wall_s"}


def without_timing(value):
    if isinstance(value, dict):
        return {k: without_timing(v) for k, v in value.items() if k not in TIMING_KEYS}
    if isinstance(value, list):
        return [without_timing(v) for v in value]
    return value


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    from ebtas_mav.generate import random_scenario
    from ebtas_mav.scenario import save_scenario

    path = tmp_path_factory.mktemp("scenario") / "k8-n2.toml"
    save_scenario(random_scenario(8, 2, 3, map_m=1500.0, gbs_spacing_m=600.0), path)
    return path


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as c:
        yield c


def free_loopback_port() -> int:
    with socket.socket() as s:  # a port on loopback that nobody listens on
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_plan_on_a_dask_cluster_is_the_local_pool_plan(tmp_path, scenario_file, cluster, capsys):
    common = ["plan", str(scenario_file), "--no-plots"]
    assert main([*common, "--workers", "2", "--out", str(tmp_path / "pool")]) == 0
    assert main([*common, "--dask", cluster.scheduler_address, "--out", str(tmp_path / "dask")]) == 0
    capsys.readouterr()
    pool = json.loads((tmp_path / "pool" / "plan.json").read_text())
    dask = json.loads((tmp_path / "dask" / "plan.json").read_text())
    assert without_timing(dask) == without_timing(pool)
    assert dask["info"]["legs_solved"] > 0
    for name in ("summary.txt", "uav-a.waypoints", "uav-b.waypoints", "uav-a.plan", "uav-b.plan"):
        assert (tmp_path / "dask" / name).read_bytes() == (tmp_path / "pool" / name).read_bytes(), name
    with distributed.Client(cluster.scheduler_address) as client:
        # the legs ran on the cluster's workers, each with one BLAS thread
        executed = client.run(lambda dask_worker: dask_worker.state.executed_count)
        threads = client.run(lambda: os.environ.get("OMP_NUM_THREADS"))
    assert sum(executed.values()) >= dask["info"]["legs_solved"]
    assert set(threads.values()) == {"1"}


def test_rebalance_solves_on_the_cluster(tmp_path, scenario_file, cluster, monkeypatch, capsys):
    """--rebalance gets the cluster's executor (the real re-plan is stood in for: which battery makes this
    scenario rebalanceable depends on the leg solver's figures)."""
    from ebtas_mav import battery
    from ebtas_mav.battery import BatteryError

    seen = {}

    def fake_rebalance(plan, workers=None, executor=None, **kwargs):
        seen["executor"], seen["workers"] = executor, workers
        seen["pid"] = executor.submit(os.getpid).result()
        raise BatteryError("battery: stand-in rebalance")

    monkeypatch.setattr(battery, "rebalance", fake_rebalance)
    out = tmp_path / "out"
    code = main(["plan", str(scenario_file), "--strategy", "region", "--dask", cluster.scheduler_address,
                 "--battery-wh", "1", "--rebalance", "--out", str(out)])
    assert code == 2
    assert "stand-in rebalance" in capsys.readouterr().err
    assert seen["workers"] is None and seen["executor"] is not None
    assert seen["pid"] != os.getpid()
    assert not out.exists()


def test_unreachable_scheduler_is_a_one_line_error_and_writes_nothing(tmp_path, scenario_file, capsys):
    import dask

    address = f"tcp://127.0.0.1:{free_loopback_port()}"
    out = tmp_path / "out"
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        code = main(["plan", str(scenario_file), "--dask", address, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "cannot connect to the scheduler" in err and address in err
    assert not out.exists()


def test_malformed_address_is_a_one_line_error(tmp_path, scenario_file, capsys):
    out = tmp_path / "out"
    assert main(["plan", str(scenario_file), "--dask", "127.0.0.1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--dask 127.0.0.1: not a scheduler address" in err
    assert not out.exists()


def test_dask_and_workers_exclude_each_other(tmp_path, scenario_file, capsys):
    out = tmp_path / "out"
    assert main(["plan", str(scenario_file), "--dask", "tcp://127.0.0.1:1", "--workers", "2", "--out",
                 str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exclude each other" in err
    assert not out.exists()
