"""The README's "A real site" commands, run as written (outputs in a temporary directory): import, a refused
plan, the rebalanced plan within every UAV's battery, the flight on the mock and the report (about 2.5 min)."""
from __future__ import annotations

import json
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from ebtas_mav.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.e2e, pytest.mark.slow]


def site_commands() -> list[list[str]]:
    text = (ROOT / "README.md").read_text()
    section = text.split("## A real site", 1)[1].split("\n## ", 1)[0]
    return [shlex.split(line.strip()) for line in section.splitlines() if line.startswith("    ebtas ")]


def test_readme_site_commands(tmp_path):
    commands = site_commands()
    assert [c[1] for c in commands] == ["scenario", "scenario", "plan", "plan", "fly", "report"]
    out = tmp_path / "site"
    results = []
    for argv in commands:
        argv = [str(out) if a == "out/site" else str(tmp_path / "site.toml") if a == "examples/site/site.toml"
                and argv[1:3] == ["scenario", "import"] else a for a in argv]
        proc = subprocess.run([sys.executable, "-m", "ebtas_mav.cli", *argv[1:]], cwd=ROOT, capture_output=True,
                              text=True, timeout=600)
        results.append(proc)
    imp, info, refused, planned, fly, report = results
    assert imp.returncode == 0, imp.stderr
    # the committed example is what the command makes
    assert load_scenario(tmp_path / "site.toml").to_dict() == load_scenario(ROOT / "examples/site/site.toml").to_dict()
    assert info.returncode == 0 and "origin 47.3977000, 8.5456000" in info.stdout
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1
    assert "battery: UAV a needs" in refused.stderr and "21 Wh less the 20 % reserve" in refused.stderr
    assert planned.returncode == 0, planned.stderr
    assert "rebalance: moved" in planned.stdout
    plan = json.loads((out / "plan.json").read_text())
    budget = 21 * 3600 * 0.8
    vertical = 22_208.0
    for u in plan["flyable"]["uavs"]:
        assert u["energy_j"] + vertical <= budget * (1 + 1e-9), u["id"]
    assert fly.returncode == 0, fly.stdout[-3000:] + fly.stderr
    rep = json.loads((out / "flight" / "report.json").read_text())
    for u in rep["uavs"]:
        assert u["reserve_j"] > 0 and u["battery_j"] == 21 * 3600
        assert u["used_at_landing_j"] == pytest.approx(u["battery_j"] - u["reserve_j"])
    assert report.returncode == 0 and "battery at landing:" in report.stdout
