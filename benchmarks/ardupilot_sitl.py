"""Fly our exported plans on the real ArduCopter SITL, leg by leg: stated (plan) against flown times.

For each scenario (default ``examples/paper-2uav-fig7.toml``, ``--seed 1``): ``ebtas plan`` into a work
directory, one ArduCopter SITL per UAV (``--model +``, the stock copter defaults, home = the scenario origin,
instances ``--instance`` .. on TCP ``5760 + 10 * instance``), wait until every vehicle is ready to arm (GPS 3D
fix, a position, the pre-arm checks pass: ``SYS_STATUS`` bit ``MAV_SYS_STATUS_PREARM_CHECK``), then fly with our
own client, as a user does::

    ebtas fly PLANDIR --connect tcp:127.0.0.1:PORT ... --set-params --speedup 1 --no-plot

(``--speedup`` of ``ebtas fly`` only sets its telemetry intervals and wall-clock backstops; ArduPilot takes the
intervals on its own clock, so 1 gives the intended spacing whatever the SITL's speed-up; ``--fly-speedup``) and
read its ``flight/report.json`` and tlogs.  Per leg it prints the plan's stated (flyable) time, the flown
time of the report (track: closest approach to each route node within 5 m, from reaching the flight altitude),
the error, the flown time by the autopilot's ``STATUSTEXT`` "Reached command #N" (the recordings' method in
``shared/ardupilot-sitl/plan-random-k16/flights.json``: each leg ends at the first mission item within 1.5 m of
the leg's end point), and the largest horizontal distance of the flown track from the planned path
(``segments[j].waypoints_enu_m`` of plan.json) over the leg; then per-mission totals, the achieved simulation rate
(vehicle clock over wall clock of each tlog) and whether the autopilot kept its loop rate (its dataflash ``PM``
records: loop rate, long loops, the longest loop).

The SITL is built outside any checkout (``/work/sitl/NOTES.md``).  Its TCP ports bind to every interface (the
SITL has no option for the address), so the script runs the vehicles and the flight in a network namespace of
their own with only the loopback interface (``unshare(CLONE_NEWNET)``, needs root); without that it stops,
unless ``--shared-network`` is given.

Run (never imported by the tests or CI)::

    PYTHONPATH=. python benchmarks/ardupilot_sitl.py --sitl /work/sitl/ardupilot/build/sitl/bin/arducopter
    PYTHONPATH=. python benchmarks/ardupilot_sitl.py --sitl ... examples/paper-4uav-fig10.toml --out FILE
"""
from __future__ import annotations

import argparse
import ctypes
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SCENARIO = ROOT / "examples" / "paper-2uav-fig7.toml"
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "ardupilot-sitl.txt"
#: Where the stock SITL copter defaults lie relative to the binary (build/sitl/bin/arducopter).
DEFAULTS_IN_TREE = Path("Tools/autotest/default_params/copter.parm")
CLONE_NEWNET = 0x40000000
#: SYS_STATUS sensor bit: every pre-arm check passes (ArduPilot 4.x).
PREARM_BIT = 0x10000000
#: A leg ends at the first mission item within this distance of the leg's end point [m] (as the recordings).
LEG_END_MATCH_M = 1.5
READY_TIMEOUT_S = 180.0  #: wall seconds for a vehicle to become ready to arm
READY_RETRIES = 2        #: starts of a vehicle that dies at the first connection (BUILD.md pitfall)


def fail(message: str, code: int = 2) -> None:
    print(f"ardupilot_sitl: {message}", file=sys.stderr, flush=True)
    raise SystemExit(code)


# ------------------------------------------------------------------------------------------- isolation
def isolate_network() -> str | None:
    """Move this process (and every child it starts) into a new network namespace with only ``lo`` up; the
    reason it could not, or None."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.unshare(CLONE_NEWNET) != 0:
        return f"unshare(CLONE_NEWNET): {os.strerror(ctypes.get_errno())}"
    ip = shutil.which("ip")
    if ip is None:
        return "no `ip` command to bring up the loopback interface"
    done = subprocess.run([ip, "link", "set", "lo", "up"], capture_output=True, text=True)
    if done.returncode != 0:
        return f"ip link set lo up: {done.stderr.strip()}"
    return None


# ------------------------------------------------------------------------------------------- the vehicles
@dataclass
class Sitl:
    """One ArduCopter SITL process in its own run directory."""

    binary: Path
    defaults: Path
    instance: int
    home: tuple[float, float, float]
    run_dir: Path
    speedup: float
    proc: subprocess.Popen | None = None
    starts: int = 0

    @property
    def port(self) -> int:
        return 5760 + 10 * self.instance

    @property
    def address(self) -> str:
        return f"tcp:127.0.0.1:{self.port}"

    def start(self) -> None:
        self.stop()
        self.starts += 1
        d = self.run_dir / f"start{self.starts}"
        d.mkdir(parents=True, exist_ok=True)
        lat, lon, alt = self.home
        cmd = [str(self.binary), "--model", "+", "--speedup", f"{self.speedup:g}", "-I", str(self.instance), "-w",
               "--defaults", str(self.defaults), "--home", f"{lat:.7f},{lon:.7f},{alt:g},0"]
        (d / "command.txt").write_text(" ".join(cmd) + "\n")
        self.out = open(d / "sitl.out", "wb")
        self.proc = subprocess.Popen(cmd, cwd=d, stdout=self.out, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        if self.proc is not None:
            self.out.close()
        self.proc = None


@dataclass
class Readiness:
    ok: bool
    detail: str
    wall_s: float = 0.0
    boot_s: float | None = None     #: vehicle clock when ready [s]
    texts: list[str] = field(default_factory=list)


def wait_ready(sitl: Sitl, timeout_s: float = READY_TIMEOUT_S) -> Readiness:
    """Connect to SERIAL0, wait for the heartbeat, ask for SYS_STATUS / GPS_RAW_INT / GLOBAL_POSITION_INT once a
    vehicle second, and wait until the GPS has a 3D fix, there is a position and the pre-arm checks pass; then
    disconnect (the SITL takes the next client on the same port)."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    mav = mavutil.mavlink
    started = time.monotonic()
    deadline = started + timeout_s
    conn = None
    while conn is None:
        if not sitl.alive():
            return Readiness(False, f"SITL exited (status {sitl.proc.returncode if sitl.proc else '?'}) before a "
                                    f"connection", time.monotonic() - started)
        try:
            conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{sitl.port}", source_system=255, source_component=190,
                                              retries=1)
        except OSError:
            conn = None
            if time.monotonic() > deadline:
                return Readiness(False, f"cannot connect to {sitl.address}", time.monotonic() - started)
            time.sleep(0.2)
    texts: list[str] = []
    fix = 0
    have_position = False
    prearm = False
    boot_s = None
    asked = False
    last_beat = 0.0
    try:
        while time.monotonic() < deadline:
            if not sitl.alive():
                return Readiness(False, f"SITL exited (status {sitl.proc.returncode}) after the connection",
                                 time.monotonic() - started, boot_s, texts)
            now = time.monotonic()
            if now - last_beat > 0.5:
                conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                last_beat = now
            msg = conn.recv_match(blocking=True, timeout=0.2)
            if msg is None:
                continue
            t = msg.get_type()
            if t == "HEARTBEAT" and msg.autopilot != mav.MAV_AUTOPILOT_INVALID and not asked:
                for mid in (mav.MAVLINK_MSG_ID_SYS_STATUS, mav.MAVLINK_MSG_ID_GPS_RAW_INT,
                            mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
                    conn.mav.command_long_send(msg.get_srcSystem(), msg.get_srcComponent(),
                                               mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, 1e6, 0, 0, 0, 0, 0)
                asked = True
            elif t == "STATUSTEXT":
                texts.append(msg.text)
            elif t == "GPS_RAW_INT":
                fix = int(msg.fix_type)
            elif t == "GLOBAL_POSITION_INT":
                boot_s = msg.time_boot_ms / 1000.0
                have_position = msg.lat != 0 or msg.lon != 0
            elif t == "SYS_STATUS":
                prearm = bool(msg.onboard_control_sensors_health & PREARM_BIT)
            if fix >= 3 and have_position and prearm:
                return Readiness(True, "ready", time.monotonic() - started, boot_s, texts)
        return Readiness(False, f"not ready after {timeout_s:g} s (GPS fix {fix}, position {have_position}, "
                                f"pre-arm {prearm}; last texts: {texts[-3:]})", time.monotonic() - started, boot_s,
                         texts)
    finally:
        conn.close()


def start_ready(sitl: Sitl) -> Readiness:
    """Start the vehicle and wait until it is ready; start it again if it died (BUILD.md: a fresh SITL
    occasionally dies at the first connection)."""
    ready = Readiness(False, "not started")
    for _ in range(READY_RETRIES):
        sitl.start()
        ready = wait_ready(sitl)
        if ready.ok:
            time.sleep(0.5)
            if sitl.alive():
                return ready
            ready = Readiness(False, "SITL exited after the readiness check", ready.wall_s)
    return ready


# ------------------------------------------------------------------------------------------- geometry
def polyline_distance(points, path):
    """Horizontal distance of each point (m, 2) from the polyline ``path`` (n, 2) [m]."""
    import numpy as np

    p = np.asarray(points, float).reshape(-1, 2)
    q = np.asarray(path, float).reshape(-1, 2)
    if len(q) == 1:
        return np.hypot(*(p - q[0]).T)
    a, b = q[:-1], q[1:]
    ab = b - a
    len2 = np.maximum((ab ** 2).sum(axis=1), 1e-12)
    ap = p[:, None, :] - a[None, :, :]
    u = np.clip((ap * ab[None]).sum(axis=2) / len2[None], 0.0, 1.0)
    closest = a[None] + u[..., None] * ab[None]
    return np.hypot(*(p[:, None, :] - closest).transpose(2, 0, 1)).min(axis=1)


def path_length(xy) -> float:
    import numpy as np

    xy = np.asarray(xy, float).reshape(-1, 2)
    return float(np.hypot(*np.diff(xy, axis=0).T).sum()) if len(xy) > 1 else 0.0


def leg_end_seqs(items, segments, origin) -> list[int | None]:
    """Per leg the seq of the first mission item (after the previous leg's) within LEG_END_MATCH_M of the leg's
    end point (plan frame), as the recordings define it."""
    import numpy as np

    from ebtas_mav.geodesy import geodetic_to_horizontal

    nav = [it for it in items if it.seq > 0 and it.command in (16, 82, 21) and (it.x or it.y)]
    xy = geodetic_to_horizontal([it.x for it in nav], [it.y for it in nav], origin)
    out: list[int | None] = []
    after = 0
    for seg in segments:
        end = np.asarray(seg["waypoints_enu_m"][-1], float)
        found = None
        for it, p in zip(nav, xy):
            if it.seq > after and it.command != 21 and math.hypot(*(p - end)) <= LEG_END_MATCH_M:
                found = it.seq
                break
        out.append(found)
        if found is not None:
            after = found
    return out


# ------------------------------------------------------------------------------------------- one scenario
def run(cmd: list[str], log: Path, timeout_s: float | None = None) -> tuple[int, float]:
    started = time.monotonic()
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    with open(log, "w") as fh:
        fh.write("$ " + " ".join(cmd) + "\n")
        fh.flush()
        done = subprocess.run(cmd, cwd=ROOT, stdout=fh, stderr=subprocess.STDOUT, env=env, timeout=timeout_s)
    return done.returncode, time.monotonic() - started


def tail(path: Path, n: int = 12) -> str:
    lines = path.read_text(errors="replace").splitlines()
    return "\n".join("    " + line for line in lines[-n:])


def _plan_and_fly(scenario: Path, args, plandir: Path, say) -> int | None:
    """ebtas plan, the vehicles, ebtas fly; the fly exit status, or None when it could not fly."""
    code, wall = run([sys.executable, "-m", "ebtas_mav.cli", "plan", str(scenario), "--seed", str(args.seed),
                      "--workers", str(args.workers), "--no-plots", "--out", str(plandir)],
                     plandir.parent / "plan.log")
    if code != 0:
        say(f"ebtas plan failed (exit {code}):\n{tail(plandir.parent / 'plan.log')}")
        return None
    raw = json.loads((plandir / "plan.json").read_text())
    uav_ids = [u["id"] for u in raw["uavs"]]
    o = raw["origin"]
    home = (o["lat"], o["lon"], o["alt_m"])
    say(f"planned in {wall:.0f} s: {len(uav_ids)} UAVs ({', '.join(uav_ids)}); home {home[0]}, {home[1]}, "
        f"{home[2]} m AMSL")

    vehicles = [Sitl(args.sitl, args.defaults, args.instance + i, home, plandir.parent / f"sitl-{u}", args.speedup)
                for i, u in enumerate(uav_ids)]
    try:
        readiness: dict[int, Readiness] = {}

        def prepare(v: Sitl) -> None:
            if args.no_wait:  # as a user who flies at once: the SITL boots at ebtas fly's first connection
                v.start()
                time.sleep(0.5)
                readiness[v.instance] = Readiness(v.alive(), "started, not waited for (--no-wait)")
            else:
                readiness[v.instance] = start_ready(v)

        threads = [threading.Thread(target=prepare, args=(v,)) for v in vehicles]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        for u, v in zip(uav_ids, vehicles):
            r = readiness[v.instance]
            say(f"UAV {u}: SITL -I{v.instance} on {v.address}: {r.detail} after {r.wall_s:.1f} s wall"
                + (f" (vehicle clock {r.boot_s:.1f} s)" if r.boot_s is not None else "")
                + (f", {v.starts} starts" if v.starts > 1 else ""))
        if not all(readiness[v.instance].ok for v in vehicles):
            return None
        fly_cmd = [sys.executable, "-m", "ebtas_mav.cli", "fly", str(plandir), "--connect",
                   *[v.address for v in vehicles], "--set-params", "--speedup", f"{args.fly_speedup:g}", "--no-plot"]
        say("$ ebtas fly " + " ".join(fly_cmd[4:]))
        try:
            code, wall = run(fly_cmd, plandir.parent / "fly.log", timeout_s=args.fly_timeout)
        except subprocess.TimeoutExpired:
            code, wall = -1, args.fly_timeout
            say(f"ebtas fly did not end within {args.fly_timeout:g} s wall: stopped")
        for u, v in zip(uav_ids, vehicles):
            if not v.alive():
                say(f"UAV {u}: the SITL exited during the flight (status {v.proc.returncode})")
    finally:
        for v in vehicles:
            v.stop()
    say(f"ebtas fly: exit {code} after {wall:.0f} s wall ({'every check passes' if code == 0 else 'checks fail' if code == 6 else 'FAILED'})")
    fly_log = plandir.parent / "fly.log"
    for line in fly_log.read_text(errors="replace").splitlines():
        if "pre-flight" in line or "error" in line.lower() or "warning" in line.lower():
            say("  " + line.strip())
    return code


def fly_scenario(scenario: Path, args, work: Path, out: list[str]) -> bool:
    import numpy as np

    from ebtas_mav.plan import load_plan
    from mission_export.qgc_wpl import read_waypoints
    from mission_export.telemetry import TelemetryError, read_flight_log

    def say(line: str = "") -> None:
        print(line, flush=True)
        out.append(line)

    name = scenario.stem
    plandir = work / name / "plan"
    plandir.parent.mkdir(parents=True, exist_ok=True)
    say(f"## {name} (ebtas plan --seed {args.seed}), work directory {plandir.parent}")
    if args.reanalyse and (plandir / "flight" / "report.json").exists():
        say("(re-analysed from the work directory's earlier flight; plan, SITL and ebtas fly not run again)")
        code = None
    else:
        flown = _plan_and_fly(scenario, args, plandir, say)
        if flown is None:
            return False
        code = flown
    raw = json.loads((plandir / "plan.json").read_text())
    plan = load_plan(plandir)
    report_path = plandir / "flight" / "report.json"
    fly_log = plandir.parent / "fly.log"
    if not report_path.exists():
        say(f"no report: ebtas fly output ends:\n{tail(fly_log)}")
        return False
    report = json.loads(report_path.read_text())

    ok = code in (0, 6, None)
    for k, (uraw, urep) in enumerate(zip(raw["uavs"], report["uavs"])):
        uid = uraw["id"]
        try:
            log = read_flight_log(plandir / "flight" / f"uav-{uid}.tlog", plan.origin)
        except TelemetryError as exc:
            say(f"\nUAV {uid}: {exc}")
            ok = False
            continue
        items = read_waypoints(plandir / f"uav-{uid}.waypoints")
        segments = uraw["segments"]
        predicted_legs = next((fu["legs"] for fu in (raw.get("flyable") or {}).get("uavs", []) if fu["id"] == uid), [])
        ends = leg_end_seqs(items, segments, plan.origin)
        reached = {}
        for t, seq in log.commands_reached:
            reached.setdefault(seq, t)
        window = urep.get("window_s")
        t_start = window[0] if window else None
        xy = log.xy
        rows = []
        cmd_prev = t_start
        tot_plan = tot_flown = tot_cmd = 0.0
        all_flown = all_cmd = True
        for j, (seg, leg) in enumerate(zip(segments, urep["legs"])):
            plan_s = leg["planned_time_s"]
            flown_s = leg["flown_time_s"]
            end_seq = ends[j]
            t_end_cmd = reached.get(end_seq) if end_seq is not None else None
            cmd_s = (t_end_cmd - cmd_prev) if (t_end_cmd is not None and cmd_prev is not None) else None
            # the leg's window: the report's (track), else the reached-command one
            t0 = leg.get("start_s") if leg.get("start_s") is not None else cmd_prev
            t1 = leg.get("end_s") if leg.get("end_s") is not None else t_end_cmd
            dev = flown_m = None
            if t0 is not None and t1 is not None and t1 > t0:
                sel = (log.t_s >= t0) & (log.t_s <= t1)
                if sel.sum() >= 1:
                    pts = np.vstack([log.position_at(t0), xy[sel], log.position_at(t1)])
                    dev = float(polyline_distance(pts, seg["waypoints_enu_m"]).max())
                    flown_m = path_length(pts)
            pred = predicted_legs[j].get("max_deviation_m") if j < len(predicted_legs) else None
            rows.append((f"{seg['from']}->{seg['to']}", plan_s, flown_s, cmd_s, end_seq, dev, flown_m,
                         path_length(seg["waypoints_enu_m"]), pred))
            tot_plan += plan_s
            if flown_s is None:
                all_flown = False
            else:
                tot_flown += flown_s
            if cmd_s is None:
                all_cmd = False
            else:
                tot_cmd += cmd_s
            cmd_prev = t_end_cmd if t_end_cmd is not None else None
        say("")
        say(f"UAV {uid} ({urep['status']}; {urep['points_reached']}/{urep['points_planned']} points; "
            f"{len(items)} items; tlog {urep.get('messages')} messages)")
        say(f"{'leg':<10} {'plan_s':>8} {'flown_s':>8} {'err':>7} {'cmd_s':>8} {'err':>7} {'end#':>5} "
            f"{'maxdev_m':>8} {'flown_m':>8} {'plan_m':>8} {'pred_dev':>8}")
        pct = lambda a, b: "-" if a is None or not b else f"{100 * (a - b) / b:+.1f}%"  # noqa: E731
        num = lambda v, f="8.1f": f"{'-':>8}" if v is None else format(v, f)  # noqa: E731
        for leg, plan_s, flown_s, cmd_s, end_seq, dev, flown_m, plan_m, pred in rows:
            say(f"{leg:<10} {plan_s:8.1f} {num(flown_s)} {pct(flown_s, plan_s):>7} {num(cmd_s)} "
                f"{pct(cmd_s, plan_s):>7} {'-' if end_seq is None else end_seq:>5} {num(dev)} {num(flown_m)} "
                f"{plan_m:8.0f} {num(pred)}")
        say(f"{'total':<10} {tot_plan:8.1f} {num(tot_flown if all_flown else None)} "
            f"{pct(tot_flown if all_flown else None, tot_plan):>7} {num(tot_cmd if all_cmd else None)} "
            f"{pct(tot_cmd if all_cmd else None, tot_plan):>7}")
        devs = [r[5] for r in rows if r[5] is not None]
        extra = []
        if urep.get("flown_time_s") is not None:
            extra.append(f"mission window flown {urep['flown_time_s']:.1f} s vs plan {urep['planned_time_s']:.1f} s "
                         f"({pct(urep['flown_time_s'], urep['planned_time_s'])})")
        tk, ld = urep.get("takeoff", {}).get("time_s"), urep.get("landing", {}).get("time_s")
        if tk is not None:
            extra.append(f"take-off {tk:.1f} s")
        if ld is not None:
            extra.append(f"landing {ld:.1f} s")
        if len(log.speed_mps):
            extra.append(f"max ground speed {float(np.max(log.speed_mps)):.2f} m/s")
        if devs:
            extra.append(f"largest distance from the plan path {max(devs):.1f} m "
                         f"(legs over 30 m: {sum(d > 30 for d in devs)} of {len(devs)})")
        say("  " + "; ".join(extra))
        rate = log.achieved_speedup
        perf = loop_performance(plandir.parent / f"sitl-{uid}")
        say(f"  simulation rate achieved {rate:.2f}x wall (asked {args.speedup:g}x)" if rate else
            "  simulation rate: tlog too short")
        if perf:
            records, loops, long_loops, max_ms, rates = perf
            say(f"  autopilot loop (dataflash PM, {records} records): rate {'/'.join(map(str, sorted(rates)))} Hz, "
                f"{long_loops} long loops of {loops} ({100 * long_loops / max(loops, 1):.2f} %), longest {max_ms:.1f} ms")
        gaps = position_gaps(log, window)
        if gaps:
            say(f"  GLOBAL_POSITION_INT spacing on the vehicle clock over the mission window: median {gaps[0]:.3f} s, "
                f"max {gaps[1]:.3f} s")
        if urep.get("error"):
            say(f"  error: {urep['error']}")
    return ok


def loop_performance(run_dir: Path) -> tuple[int, int, int, float, set] | None:
    """The autopilot's own timing over its dataflash logs (``PM`` records, one per 10 s of vehicle clock):
    loops, long loops, the longest loop [ms] and the loop rates seen.  SYS_STATUS.load is 0 on the SITL."""
    from pymavlink import DFReader

    loops = long_loops = records = 0
    max_ms = 0.0
    rates: set = set()
    for path in sorted(run_dir.glob("start*/logs/*.BIN")):
        reader = DFReader.DFReader_binary(str(path))
        while True:
            m = reader.recv_match(type=["PM"])
            if m is None:
                break
            records += 1
            loops += int(m.NL)
            long_loops += int(m.NLon)
            max_ms = max(max_ms, m.MaxT / 1000.0)
            rates.add(int(m.LR))
    if not records:
        return None
    return records, loops, long_loops, max_ms, rates


def position_gaps(log, window) -> tuple[float, float] | None:
    import numpy as np

    t = log.t_s if not window else log.t_s[(log.t_s >= window[0]) & (log.t_s <= window[1])]
    if len(t) < 3:
        return None
    d = np.diff(t)
    return float(np.median(d)), float(np.max(d))


# ------------------------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenarios", nargs="*", type=Path, help=f"scenario files (default {DEFAULT_SCENARIO.name})")
    ap.add_argument("--sitl", type=Path, help="the ArduCopter SITL binary (build/sitl/bin/arducopter)")
    ap.add_argument("--defaults", type=Path, default=None,
                    help=f"SITL defaults file (default: {DEFAULTS_IN_TREE} of the binary's source tree)")
    ap.add_argument("--seed", type=int, default=1, help="ebtas plan --seed (default 1)")
    ap.add_argument("--workers", type=int, default=2, help="ebtas plan --workers (default 2)")
    ap.add_argument("--speedup", type=float, default=10.0, help="SITL --speedup (default 10, as the recordings)")
    ap.add_argument("--fly-speedup", type=float, default=1.0,
                    help="ebtas fly --speedup (default 1: ArduPilot takes SET_MESSAGE_INTERVAL on its own clock, so "
                         "1 gives the client's intended spacing, GLOBAL_POSITION_INT every 0.25 s of the vehicle "
                         "clock; the SITL's speed-up, as the recordings used, asks 10x that: 40 Hz)")
    ap.add_argument("--instance", type=int, default=5, help="SITL instance of the first UAV (default 5: TCP 5810)")
    ap.add_argument("--fly-timeout", type=float, default=1800.0, help="wall seconds for ebtas fly (default 1800)")
    ap.add_argument("--work", type=Path, default=None, help="work directory (default: a new one under /tmp, kept)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"results file (default {DEFAULT_OUT.relative_to(ROOT)})")
    ap.add_argument("--no-wait", action="store_true",
                    help="diagnosis: run ebtas fly as soon as the SITLs are started, without waiting until they "
                         "are ready to arm (they boot at its first connection)")
    ap.add_argument("--reanalyse", action="store_true",
                    help="with --work of an earlier run: only read its flights again (no plan, SITL or flight)")
    ap.add_argument("--append", action="store_true", help="append to the results file instead of replacing it")
    ap.add_argument("--shared-network", action="store_true",
                    help="run without a network namespace of its own (the SITL then listens on every interface)")
    args = ap.parse_args(argv)

    if args.sitl is None:
        fail("no SITL binary given: pass --sitl PATH/TO/arducopter (see /work/sitl/NOTES.md to build it)")
    args.sitl = args.sitl.resolve()
    if not args.sitl.is_file() or not os.access(args.sitl, os.X_OK):
        fail(f"SITL binary not found or not executable: {args.sitl}")
    if args.defaults is None:
        args.defaults = args.sitl.parents[3] / DEFAULTS_IN_TREE
    args.defaults = args.defaults.resolve()
    if not args.defaults.is_file():
        fail(f"SITL defaults file not found: {args.defaults} (give --defaults FILE)")
    scenarios = [s.resolve() for s in (args.scenarios or [DEFAULT_SCENARIO])]
    for s in scenarios:
        if not s.is_file():
            fail(f"no such scenario file: {s}")
    isolated = "shared network (--shared-network): the SITL listens on every interface"
    if not args.shared_network:
        why = isolate_network()
        if why is not None:
            fail(f"cannot give the SITL a network of its own ({why}); run as root, or pass --shared-network")
        isolated = "own network namespace, loopback only"
    work = args.work or Path(tempfile.mkdtemp(prefix="ebtas-ardupilot-sitl-"))
    work.mkdir(parents=True, exist_ok=True)

    out: list[str] = []
    version = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True).stdout.strip()
    header = [f"# benchmarks/ardupilot_sitl.py at {version or '?'}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}",
              f"# SITL {args.sitl} (--model + --speedup {args.speedup:g} -w --defaults {args.defaults}), "
              f"{isolated}; ebtas fly --set-params --speedup {args.fly_speedup:g}",
              f"# machine: {os.cpu_count()} cores, load {' '.join(f'{x:.2f}' for x in os.getloadavg())} at start",
              "# plan_s: the plan's stated (flyable) leg time; flown_s: the report's (track within 5 m of each node,",
              "# from reaching the flight altitude); cmd_s: by the autopilot's 'Reached command #N' of the leg's end",
              "# item end# (the recordings' method; the first leg from reaching the flight altitude); maxdev_m: the",
              "# largest horizontal distance of the flown track from the planned path over the leg; pred_dev: the",
              "# same of the track the plan's navigation model predicts (plan.json flyable max_deviation_m)."]
    for line in header:
        print(line, flush=True)
    out.extend(header)
    ok = True
    for s in scenarios:
        out.append("")
        print(flush=True)
        ok &= fly_scenario(s, args, work, out)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    text = "\n".join(out) + "\n"
    if args.append and args.out.exists():
        text = args.out.read_text() + "\n" + text
    args.out.write_text(text)
    print(f"\nwrote {args.out}; work directory {work}", flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
