"""``ebtas mock`` as a user runs it: a subprocess, one line per vehicle, Ctrl-C ends it cleanly."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pymap3d

from ebtas_mav.scenario import load_scenario
from sitl_mock.probe import Gcs, free_port_block

ROOT = Path(__file__).resolve().parents[2]


def _as_in_a_terminal() -> None:
    """Ctrl-C's default action in the child, as in a foreground terminal.  A job a non-interactive shell starts in
    the background (``.ci/run &``) inherits SIGINT ignored, and Python then never raises KeyboardInterrupt."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(args):
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "ebtas_mav.cli", "mock", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT, preexec_fn=_as_in_a_terminal)


def test_mock_command_runs_vehicles_with_scenario_homes_until_ctrl_c():
    scenario_file = ROOT / "examples" / "paper-2uav-fig7.toml"
    sc = load_scenario(scenario_file)
    base = free_port_block(2)
    proc = start(["--vehicles", "2", "--base-port", str(base), "--scenario", str(scenario_file),
                  "--speedup", "10"])
    try:
        lines = [proc.stdout.readline() for _ in range(2)]
        assert lines[0].startswith(f"vehicle 1: udp:127.0.0.1:{base} ")
        assert lines[1].startswith(f"vehicle 2: udp:127.0.0.1:{base + 1} ")
        g = Gcs(f"udp:127.0.0.1:{base + 1}")
        try:
            assert g.wait_heartbeat().get_srcSystem() == 2
            home = g.recv("HOME_POSITION", timeout=3)
            o, uav = sc.origin, sc.uavs[1]
            lat, lon, _ = pymap3d.enu2geodetic(uav.start[0], uav.start[1], 0.0, o.lat, o.lon, o.alt_m)
            assert home.latitude == round(lat * 1e7) and home.longitude == round(lon * 1e7)
            names = set()
            end = time.monotonic() + 3
            while time.monotonic() < end and "bits_wait" not in names:
                m = g.recv("NAMED_VALUE_FLOAT", timeout=1)
                if m is not None:
                    names.add(m.name)
            assert {"E_total", "link_mbps", "gbs_id", "bits_wait"} <= names       # data model with a scenario
        finally:
            g.close()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_mock_command_errors_are_one_line():
    proc = start(["--vehicles", "0"])
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 2 and err.strip() == "ebtas: error: --vehicles: at least 1, got 0"
    proc = start(["--vehicles", "1", "--signing-key", "/nonexistent/key"])
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 2 and "--signing-key /nonexistent/key" in err and "Traceback" not in err


def test_no_scenario_means_no_link_values_and_signing_key_file(tmp_path):
    key = bytes(range(32))
    (tmp_path / "key").write_text(key.hex())
    base = free_port_block(1)
    proc = start(["--vehicles", "1", "--base-port", str(base), "--signing-key", str(tmp_path / "key"), "--tcp"])
    try:
        assert proc.stdout.readline().startswith(f"vehicle 1: tcp:127.0.0.1:{base} ")
        g = Gcs(f"tcp:127.0.0.1:{base}", signing_key=key)
        try:
            assert g.wait_heartbeat() is not None
            names = set()
            end = time.monotonic() + 2
            while time.monotonic() < end:
                m = g.recv("NAMED_VALUE_FLOAT", timeout=0.5)
                if m is not None:
                    names.add(m.name)
            assert "E_total" in names and "link_mbps" not in names
        finally:
            g.close()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
