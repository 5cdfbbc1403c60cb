"""MAVProxy (scripted through stdin) loads a .waypoints file into the mock and reads it back."""
import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from sitl_mock import MockVehicle, VehicleConfig

pytestmark = pytest.mark.e2e

WAYPOINTS = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488.000000\t1
1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t20.000000\t1
2\t0\t3\t178\t1\t12.000000\t0\t0\t0\t0\t0\t1
3\t0\t3\t16\t2\t0\t0\t0\t47.398642\t8.545594\t20.000000\t1
4\t0\t3\t16\t0\t3\t0\t0\t47.398642\t8.546894\t25.000000\t1
5\t0\t3\t21\t0\t0\t0\t0\t0\t0\t0\t1
"""


def arducopter_stored(row):
    """A row as ArduCopter 4.5.6 returns it (ardupilot-sitl/README.md): DO_CHANGE_SPEED in frame 0, a waypoint's
    acceptance radius (param 2) 0, NAV_LAND's param 4 1."""
    row = list(row)
    command = row[3]
    if command == 178:
        row[2] = 0.0
    if command == 16 and row[0] > 0:
        row[5] = 0.0
    if command == 21:
        row[7] = 1.0
    return row


def rows(path: Path):
    lines = path.read_text().splitlines()
    assert lines[0].strip() == "QGC WPL 110"
    return [[float(f) for f in line.split()] for line in lines[1:] if line.strip()]


def mavproxy_executable():
    found = shutil.which("mavproxy.py")
    if found is None:
        venv_bin = Path(os.sys.executable).parent / "mavproxy.py"
        found = str(venv_bin) if venv_bin.exists() else None
    return found


def test_mavproxy_loads_waypoints_and_reads_them_back(tmp_path):
    exe = mavproxy_executable()
    assert exe is not None, "MAVProxy (mavproxy.py, a test dependency) is not installed"
    src, back = tmp_path / "in.waypoints", tmp_path / "back.waypoints"
    src.write_text(WAYPOINTS)
    with MockVehicle(VehicleConfig(port=0, speedup=20.0)) as v:
        proc = subprocess.Popen(
            [exe, f"--master=udpout:127.0.0.1:{v.link.port}", f"--state-basedir={tmp_path}",
             "--default-modules=wp,cmdlong,mode,arm,link"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            def send(command, wait):
                proc.stdin.write(command + "\n")
                proc.stdin.flush()
                time.sleep(wait)

            deadline = time.monotonic() + 20
            while v.link.peer is None and time.monotonic() < deadline:  # MAVProxy has found the vehicle
                time.sleep(0.2)
            time.sleep(2)
            send(f"wp load {src}", 3)
            send(f"wp save {back}", 3)
            send("mode GUIDED", 1.5)
            out, _ = proc.communicate(input="", timeout=20)   # end of stdin: MAVProxy quits
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        assert "Sent all 6 waypoints" in out, out
        assert len(v.missions.mission) == 6
        assert v.mode == "GUIDED"
    want, got = [arducopter_stored(w) for w in rows(src)], rows(back)
    assert len(got) == len(want)
    for w, g in zip(want, got):
        assert g[:8] == w[:8] and g[11] == w[11]          # index, current, frame, command, params, autocontinue
        assert g[8] == pytest.approx(w[8], abs=2e-6) and g[9] == pytest.approx(w[9], abs=2e-6)  # float32 lat/lon
        assert g[10] == pytest.approx(w[10], abs=1e-4)
