"""Telemetry, reading side: the flown track and streams out of a ``.tlog`` (recorded by
:mod:`mission_export.gcs.tlog`).

:func:`read_flight_log` reads a tlog with pymavlink's own reader and extracts the time series the report needs,
on the **vehicle's clock** (``time_boot_ms``; a mock flying at a speedup runs its clock faster than the wall):

* the track: ``GLOBAL_POSITION_INT`` -> east/north (via :mod:`ebtas_mav.geodesy`, WGS84), height above
  home and the velocities (horizontal ground speed, climb rate); a log without any ``GLOBAL_POSITION_INT`` falls
  back to ``LOCAL_POSITION_NED`` about the EKF origin (``GPS_GLOBAL_ORIGIN``, else derived from
  ``HOME_POSITION``, else assumed to be the scenario origin — :attr:`FlightLog.position_source` says which);
* energy: ``BATTERY_STATUS.energy_consumed`` (hJ, so 100 J resolution) and the battery power ``current x voltage``,
  timed by the last ``time_boot_ms`` seen — on a real vehicle these are the vehicle's own battery model;
* every ``NAMED_VALUE_FLOAT`` stream by name (the mock's exact energy, link rate and data model; a real autopilot
  sends none of these);
* ``MISSION_ITEM_REACHED``, ``STATUSTEXT`` "Reached command #N" (ArduPilot; reliable where its
  MISSION_ITEM_REACHED sometimes names the DO item after a waypoint), armed state (HEARTBEAT) and landed state
  (EXTENDED_SYS_STATE).
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from ebtas_mav.errors import EbtasError  # noqa: E402

mavlink = mavutil.mavlink
HJ = 100.0  #: BATTERY_STATUS.energy_consumed unit [J]
#: ArduPilot's STATUSTEXT when a mission command completes (e.g. "Reached command #12").
REACHED_TEXT = re.compile(r"Reached command #\s*(\d+)")
#: BATTERY_STATUS.voltages entry that means "no value".
NO_VOLTAGE = 65535


class TelemetryError(EbtasError):
    """A tlog that cannot be read or holds no usable telemetry; the message names the file."""

    exit_code = 2


# ------------------------------------------------------------------------------------------- reading
@dataclass
class Series:
    """A time series on the vehicle clock: ``t_s`` (n,) and ``value`` (n,)."""

    t_s: np.ndarray
    value: np.ndarray

    def __len__(self) -> int:
        return len(self.t_s)

    def at(self, t: float | np.ndarray) -> np.ndarray:
        """Linear interpolation (held constant outside the samples)."""
        if len(self.t_s) == 0:
            return np.full(np.shape(t), np.nan)
        return np.interp(t, self.t_s, self.value)


@dataclass
class FlightLog:
    """What a tlog says about one flight, on the vehicle's clock (seconds since boot)."""

    path: Path
    system_id: int
    t_s: np.ndarray                  #: track sample times (GLOBAL_POSITION_INT)
    east_m: np.ndarray
    north_m: np.ndarray
    up_m: np.ndarray                 #: height above home (relative_alt)
    speed_mps: np.ndarray            #: ground speed from vx, vy
    energy: Series                   #: BATTERY_STATUS energy_consumed [J]
    named: dict[str, Series]         #: NAMED_VALUE_FLOAT streams by name
    items_reached: list[tuple[float, int]]  #: (t_s, seq) of MISSION_ITEM_REACHED, first time each seq
    armed: Series                    #: 1 armed / 0 disarmed, from HEARTBEAT base_mode
    landed_state: Series             #: MAV_LANDED_STATE from EXTENDED_SYS_STATE
    message_count: int
    message_types: dict[str, int] = field(default_factory=dict)
    wall_span_s: float = 0.0         #: tlog timestamps last - first [s]
    clock_span_s: float = 0.0        #: the vehicle's clock (time_boot_ms) last - first over the same messages [s]
    climb_mps: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: vertical speed, up positive [m/s]
    battery_power: Series = field(default_factory=lambda: Series(np.zeros(0), np.zeros(0)))  #: V x I [W]
    commands_reached: list[tuple[float, int]] = field(default_factory=list)  #: (t_s, N) of "Reached command #N"
    position_source: str = "GLOBAL_POSITION_INT"  #: the message the track came from (and the frame's origin)

    @property
    def xy(self) -> np.ndarray:
        return np.column_stack([self.east_m, self.north_m])

    @property
    def achieved_speedup(self) -> float | None:
        """Vehicle seconds per wall second over the log (a mock's speed-up as it ran, about 1 for a real vehicle);
        None for a log too short to tell."""
        if self.wall_span_s <= 1e-3 or self.clock_span_s <= 0:
            return None
        return self.clock_span_s / self.wall_span_s

    @property
    def last_time_s(self) -> float:
        return float(self.t_s[-1]) if len(self.t_s) else 0.0

    def position_at(self, t: float | np.ndarray) -> np.ndarray:
        """Interpolated east/north at time(s) ``t``."""
        return np.stack([np.interp(t, self.t_s, self.east_m), np.interp(t, self.t_s, self.north_m)], axis=-1)

    @property
    def vertical_speed_mps(self) -> np.ndarray:
        """Climb rate at each track sample [m/s, up positive]: the vehicle's own (``vz``) when the log has it,
        else the time derivative of the height."""
        if len(self.climb_mps) == len(self.t_s):
            return self.climb_mps
        if len(self.t_s) < 2:
            return np.zeros(len(self.t_s))
        return np.gradient(self.up_m, self.t_s)


def read_flight_log(path: str | Path, origin: Any, system_id: int | None = None) -> FlightLog:
    """Read a tlog with pymavlink's reader and extract the track and streams of one vehicle.

    ``origin`` (lat, lon, alt_m) is the scenario origin; positions come back in its east/north frame.
    ``system_id`` picks one vehicle (default: the system of the first autopilot HEARTBEAT).
    """
    path = Path(path)
    if not path.exists():
        raise TelemetryError(f"{path}: no such tlog")
    try:
        mlog = mavutil.mavlink_connection(str(path), robust_parsing=True)
    except Exception as exc:  # noqa: BLE001 - pymavlink raises bare exceptions on unreadable files
        raise TelemetryError(f"{path}: cannot open as a tlog: {exc}") from None
    streams = _Streams(system_id)
    try:
        while True:
            msg = mlog.recv_match()
            if msg is None:
                break
            if msg.get_type() != "BAD_DATA":
                streams.add(msg)
    except Exception as exc:  # noqa: BLE001
        raise TelemetryError(f"{path}: unreadable after {streams.count} messages: {exc}") from None
    finally:
        mlog.close()
    if streams.system_id is None:
        raise TelemetryError(f"{path}: no autopilot HEARTBEAT in the log")
    return streams.flight_log(path, origin)


class _Streams:
    """The time series of one vehicle, gathered message by message on its clock (the last ``time_boot_ms``)."""

    def __init__(self, system_id: int | None):
        self.system_id = system_id
        self.pos_t, self.lat, self.lon, self.up, self.spd, self.climb = [], [], [], [], [], []
        self.local: list[tuple[float, float, float, float, float, float, float]] = []  # t, x, y, z, vx, vy, vz NED
        self.ekf_origin: tuple[float, float, float] | None = None
        self.home: tuple[float, float, float, float, float, float] | None = None  # lat, lon, alt, x, y, z
        self.pw_t, self.pw = [], []
        self.commands: dict[int, float] = {}
        self.en_t, self.en = [], []
        self.named: dict[str, tuple[list, list]] = {}
        self.reached: dict[int, float] = {}
        self.arm_t, self.arm_v, self.land_t, self.land_v = [], [], [], []
        self.types: dict[str, int] = {}
        self.clock = 0.0
        self.clock_first: float | None = None
        self.count = 0
        self.wall_first = self.wall_last = None

    def add(self, msg: Any) -> None:
        mtype = msg.get_type()
        if self.system_id is None:
            if mtype == "HEARTBEAT" and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID:
                self.system_id = msg.get_srcSystem()
            else:
                return
        if msg.get_srcSystem() != self.system_id:
            return
        self.count += 1
        self.types[mtype] = self.types.get(mtype, 0) + 1
        stamp = getattr(msg, "_timestamp", None)
        if stamp is not None:
            self.wall_first = stamp if self.wall_first is None else self.wall_first
            self.wall_last = stamp
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is not None and mtype != "BATTERY_STATUS":
            self.clock = boot_ms / 1000.0
            self.clock_first = self.clock if self.clock_first is None else self.clock_first
        handler = getattr(self, f"_on_{mtype.lower()}", None)
        if handler is not None:
            handler(msg, self.clock)

    def _on_global_position_int(self, msg: Any, clock: float) -> None:
        self.pos_t.append(clock)
        self.lat.append(msg.lat / 1e7)
        self.lon.append(msg.lon / 1e7)
        self.up.append(msg.relative_alt / 1000.0)
        self.spd.append(float(np.hypot(msg.vx, msg.vy)) / 100.0)
        self.climb.append(-msg.vz / 100.0)

    def _on_local_position_ned(self, msg: Any, clock: float) -> None:
        self.local.append((clock, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz))

    def _on_gps_global_origin(self, msg: Any, clock: float) -> None:
        self.ekf_origin = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0)

    def _on_home_position(self, msg: Any, clock: float) -> None:
        self.home = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0, msg.x, msg.y, msg.z)

    def _on_battery_status(self, msg: Any, clock: float) -> None:
        if msg.energy_consumed >= 0:
            self.en_t.append(clock)
            self.en.append(msg.energy_consumed * HJ)
        volts = [v for v in list(msg.voltages) + list(getattr(msg, "voltages_ext", []) or []) if 0 < v < NO_VOLTAGE]
        if msg.current_battery >= 0 and volts:
            self.pw_t.append(clock)
            self.pw.append(sum(volts) / 1000.0 * msg.current_battery / 100.0)

    def _on_statustext(self, msg: Any, clock: float) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(errors="replace")
        m = REACHED_TEXT.search(text)
        if m:
            self.commands.setdefault(int(m.group(1)), clock)

    def _on_named_value_float(self, msg: Any, clock: float) -> None:
        name = msg.name.rstrip("\x00") if isinstance(msg.name, str) else msg.name.decode().rstrip("\x00")
        ts, vs = self.named.setdefault(name, ([], []))
        ts.append(clock)
        vs.append(float(msg.value))

    def _on_mission_item_reached(self, msg: Any, clock: float) -> None:
        self.reached.setdefault(int(msg.seq), clock)

    def _on_heartbeat(self, msg: Any, clock: float) -> None:
        self.arm_t.append(clock)
        self.arm_v.append(1.0 if msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED else 0.0)

    def _on_extended_sys_state(self, msg: Any, clock: float) -> None:
        self.land_t.append(clock)
        self.land_v.append(float(msg.landed_state))

    def flight_log(self, path: Path, origin: Any) -> FlightLog:
        from ebtas_mav.geodesy import geodetic_to_horizontal

        source = "GLOBAL_POSITION_INT"
        pos_t, up, spd, climb = self.pos_t, self.up, self.spd, self.climb
        if pos_t:
            xy = geodetic_to_horizontal(np.array(self.lat), np.array(self.lon), origin)
        elif self.local:
            pos_t, xy, up, spd, climb, source = _local_track(self.local, self.ekf_origin, self.home, origin)
        else:
            xy = np.zeros((0, 2))
        arr = lambda v: np.asarray(v, dtype=float)  # noqa: E731
        return FlightLog(path=path, system_id=int(self.system_id), t_s=arr(pos_t), east_m=xy[:, 0],
                         north_m=xy[:, 1], up_m=arr(up), speed_mps=arr(spd), energy=Series(arr(self.en_t), arr(self.en)),
                         named={k: Series(arr(t), arr(v)) for k, (t, v) in self.named.items()},
                         items_reached=sorted((t, s) for s, t in self.reached.items()),
                         armed=Series(arr(self.arm_t), arr(self.arm_v)),
                         landed_state=Series(arr(self.land_t), arr(self.land_v)),
                         message_count=self.count, message_types=self.types,
                         wall_span_s=float(self.wall_last - self.wall_first) if self.wall_first is not None else 0.0,
                         clock_span_s=self.clock - self.clock_first if self.clock_first is not None else 0.0,
                         climb_mps=arr(climb), battery_power=Series(arr(self.pw_t), arr(self.pw)),
                         commands_reached=sorted((t, n) for n, t in self.commands.items()), position_source=source)


@dataclass(frozen=True)
class _Geo:
    lat: float
    lon: float
    alt_m: float


def _local_track(local, ekf_origin, home, origin) -> tuple[list, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                           str]:
    """The track from ``LOCAL_POSITION_NED`` (north/east/down about the EKF origin) in the scenario's frame.

    The EKF origin is ``GPS_GLOBAL_ORIGIN`` when the log has it, else the home position moved back by home's own
    local coordinates (``HOME_POSITION`` x/y/z), else the scenario origin (assumed).  Height is above home when
    ``HOME_POSITION`` gives home's local ``z``, else above the EKF origin.
    """
    from ebtas_mav.geodesy import enu_to_geodetic, geodetic_to_horizontal

    a = np.asarray(local, float)
    t, x, y, z, vx, vy, vz = (a[:, k] for k in range(7))
    if ekf_origin is not None:
        geo, where = _Geo(*ekf_origin), "EKF origin from GPS_GLOBAL_ORIGIN"
    elif home is not None:
        h = _Geo(*home[:3])
        lat0, lon0, alt0 = enu_to_geodetic(-home[4], -home[3], home[5], h)
        geo, where = _Geo(float(lat0), float(lon0), float(alt0)), "EKF origin from HOME_POSITION"
    else:
        geo, where = _Geo(origin.lat, origin.lon, origin.alt_m), "EKF origin assumed at the scenario origin"
    lat, lon, _ = enu_to_geodetic(y, x, np.zeros(len(t)), geo)
    xy = geodetic_to_horizontal(lat, lon, origin)
    home_down = home[5] if home is not None else 0.0
    return (list(t), xy, -(z - home_down), np.hypot(vx, vy), -vz, f"LOCAL_POSITION_NED ({where})")


def link_loss(path: str | Path) -> dict[tuple[int, int], tuple[int, int]]:
    """Frames received and lost per (system, component), from MAVLink sequence numbers (as ``mavloss.py``)."""
    mlog = mavutil.mavlink_connection(str(path), robust_parsing=True)
    last: dict[tuple[int, int], int] = {}
    stats: dict[tuple[int, int], list[int]] = {}
    try:
        while True:
            msg = mlog.recv_match()
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                continue
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            st = stats.setdefault(src, [0, 0])
            seq = msg.get_seq()
            if src in last:
                st[1] += (seq - (last[src] + 1)) % 256
            last[src] = seq
            st[0] += 1
    finally:
        mlog.close()
    return {k: (v[0], v[1]) for k, v in stats.items()}
