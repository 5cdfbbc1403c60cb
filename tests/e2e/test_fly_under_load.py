"""``ebtas fly --mock`` with four vehicles beside two CPU-bound processes, as a user runs it (subprocesses).

On a 2-core machine the two busy loops leave the flight less than a core: the mock vehicles then run slower than
the asked speed-up (their clocks in lockstep with the work done) and the clients wait for them, so the flight
still passes every check of the report — every leg within 5 % of its planned time, every leg's data in time —
and the report states the speed-up the vehicles achieved, below the one asked.
"""
from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

pytestmark = [pytest.mark.e2e, pytest.mark.timeout(600)]
EBTAS = [sys.executable, "-m", "ebtas_mav.cli"]
BUSY_LOOP = "import time\nend = time.monotonic() + 300\nwhile time.monotonic() < end:\n    pass\n"


@pytest.fixture(scope="module")
def plandir(tmp_path_factory):
    out = tmp_path_factory.mktemp("load")
    scenario = out / "s.toml"
    subprocess.run(EBTAS + ["scenario", "new", "--preset", "random", "--points", "8", "--uavs", "4", "--seed", "5",
                            "-o", str(scenario)], check=True, capture_output=True)
    subprocess.run(EBTAS + ["plan", str(scenario), "--workers", "1", "--no-plots", "--out", str(out / "plan")],
                   check=True, capture_output=True, timeout=300)
    return out / "plan"


@pytest.mark.parametrize("client", ["pymavlink", "mavsdk"])
def test_four_vehicles_beside_two_cpu_bound_processes_fly_as_planned(plandir, client):
    burners = [subprocess.Popen([sys.executable, "-c", BUSY_LOOP]) for _ in range(2)]
    try:
        time.sleep(0.5)
        proc = subprocess.run(EBTAS + ["fly", str(plandir), "--mock", "--no-plot", "--client", client],
                              capture_output=True, text=True, timeout=500)
    finally:
        for p in burners:
            p.kill()
            p.wait()
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    report = json.loads((plandir / "flight" / "report.json").read_text())
    assert len(report["uavs"]) == 4 and report["ok"]
    for u in report["uavs"]:
        assert abs(u["flown_time_s"] / u["planned_time_s"] - 1) < 0.03
        for leg in u["legs"]:
            assert leg["status"] == "ok"
            assert abs(leg["flown_time_s"] / leg["planned_time_s"] - 1) < 0.05
        assert 0 < u["speedup"] <= 50 * 1.05  # stated, and never above the asked speed-up
    assert "vehicle clock:" in proc.stdout and "fly: the mock vehicles ran at" in proc.stdout
