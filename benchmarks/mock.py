"""Benchmark of the mock vehicle: CPU per simulated minute and 300-item upload times.

1. CPU cost: ``ebtas mock --vehicles 4 --speedup 50 --telemetry-hz 10 --scenario paper-4uav-fig11`` in a
   subprocess; a GCS here uploads a patrol mission to each vehicle (its cruise points in scenario order at
   18.4 m/s), arms and starts them, and keeps reading all four streams.  The figure is the subprocess's CPU time
   (user + system, from /proc) over a window of wall time, divided by the simulated minutes in that window
   (window * speedup / 60).  Also the same fleet idle (on the ground, streaming) for comparison.
2. Upload: 300 items to one vehicle with the spec's timeouts (1.5 s first request, 250 ms per item, 5 retries),
   loss 0 % and 20 % both ways, by a client that resends its last message after 250 ms of silence.

Medians of ``--runs`` repetitions (default 3).  Run: ``OMP_NUM_THREADS=1 python benchmarks/mock.py``.
"""
from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

import pymap3d  # noqa: E402

from ebtas_mav.scenario import load_scenario  # noqa: E402
from sitl_mock.probe import Gcs, M, free_port_block, item  # noqa: E402  (an independent pymavlink client)
from sitl_mock import MockVehicle, VehicleConfig  # noqa: E402

SCENARIO = ROOT / "examples" / "paper-4uav-fig11.toml"
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def process_cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS   # utime + stime


def patrol_mission(sc, uav_index: int) -> list[dict]:
    o = sc.origin
    uav = sc.uavs[uav_index]

    def ll(e, n):
        lat, lon, _ = pymap3d.enu2geodetic(e, n, 0.0, o.lat, o.lon, o.alt_m)
        return int(round(lat * 1e7)), int(round(lon * 1e7))

    items = [item(16, *ll(*uav.start), o.alt_m, frame=0), item(22, z=sc.params.h_uav_m), item(178, p2=18.4)]
    for p in sc.cruise_points[uav_index::len(sc.uavs)]:
        items.append(item(16, *ll(p.east_m, p.north_m), sc.params.h_uav_m))
    items += [item(16, *ll(*uav.end), sc.params.h_uav_m), item(21)]
    return items


def drain(gcs: list[Gcs], seconds: float) -> int:
    """Read every vehicle's stream for ``seconds``; returns the number of messages read."""
    end = time.monotonic() + seconds
    n = 0
    while time.monotonic() < end:
        for g in gcs:
            while g.conn.recv_match(blocking=False) is not None:
                n += 1
        time.sleep(0.01)
    return n


def cpu_per_sim_minute(flying: bool, window_s: float, speedup: float = 50.0) -> tuple[float, float]:
    sc = load_scenario(SCENARIO)
    base = free_port_block(4)
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-m", "ebtas_mav.cli", "mock", "--vehicles", "4", "--base-port",
                             str(base), "--speedup", str(speedup), "--telemetry-hz", "10", "--scenario",
                             str(SCENARIO)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            env=env, cwd=ROOT)
    gcs: list[Gcs] = []
    try:
        for _ in range(4):
            proc.stdout.readline()
        gcs = [Gcs(f"udp:127.0.0.1:{base + k}") for k in range(4)]
        for k, g in enumerate(gcs):
            assert g.wait_heartbeat() is not None
            if flying:
                assert g.upload(patrol_mission(sc, k)) == M.MAV_MISSION_ACCEPTED
                assert g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
                assert g.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_ACCEPTED
        drain(gcs, 1.0)
        cpu0, t0 = process_cpu_s(proc.pid), time.monotonic()
        messages = drain(gcs, window_s)
        cpu1, t1 = process_cpu_s(proc.pid), time.monotonic()
        sim_minutes = (t1 - t0) * speedup / 60.0
        return (cpu1 - cpu0) / sim_minutes, messages / (t1 - t0)
    finally:
        for g in gcs:
            g.close()
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


def upload_time(loss: float, seed: int, n_items: int = 300, item_timeout_s: float = 0.25,
                resend_s: float = 0.25) -> float:
    items = [item(16, 473977420, 85455940, 488.0, frame=0), item(22, z=30.0)] + \
        [item(16, 473977420 + 100 * (k % 17), 85455940 + 130 * (k // 17), 30.0) for k in range(n_items - 2)]
    with MockVehicle(VehicleConfig(port=0, loss=loss, seed=seed, mission_item_timeout_s=item_timeout_s)) as v:
        g = Gcs(v.address)
        try:
            assert g.wait_heartbeat(timeout=10) is not None
            t0 = time.monotonic()
            result = g.upload(items, timeout=300, resend_s=resend_s)
            elapsed = time.monotonic() - t0
            assert result == M.MAV_MISSION_ACCEPTED, result
            assert len(v.missions.mission) == n_items
            return elapsed
        finally:
            g.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--window", type=float, default=6.0, help="wall seconds measured per CPU run")
    args = ap.parse_args()
    print(f"mock vehicle benchmark, {args.runs} runs each, medians; {os.cpu_count()} CPUs")
    for flying in (True, False):
        runs = [cpu_per_sim_minute(flying, args.window) for _ in range(args.runs)]
        cpu = statistics.median(r[0] for r in runs)
        rate = statistics.median(r[1] for r in runs)
        label = "flying patrol missions" if flying else "idle on the ground"
        print(f"4 vehicles, 10 Hz telemetry, speedup 50, {label}: {cpu:.3f} CPU s per simulated minute "
              f"({cpu * 50 / 60:.2f} CPU s per wall s; GCS read {rate:.0f} msg/s)  runs: "
              + ", ".join(f"{r[0]:.3f}" for r in runs))
    for loss in (0.0, 0.2):
        times = [upload_time(loss, seed) for seed in range(args.runs)]
        print(f"300-item upload, loss {loss:.0%} both ways, spec timeouts: median {statistics.median(times):.2f} s"
              "  runs: " + ", ".join(f"{t:.2f}" for t in times))
    # the client must retransmit faster than the vehicle's whole retry budget (5 x 50 ms), as in the tests
    times = [upload_time(0.2, seed, item_timeout_s=0.05, resend_s=0.02) for seed in range(args.runs)]
    print(f"300-item upload, loss 20% both ways, 50 ms item timeout, client resend 20 ms (the tests): median "
          f"{statistics.median(times):.2f} s  runs: " + ", ".join(f"{t:.2f}" for t in times))


if __name__ == "__main__":
    main()
