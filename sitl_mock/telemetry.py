"""Telemetry streams of the mock vehicle: what is sent, how often, SET_MESSAGE_INTERVAL.

Intervals are seconds of the *stream clock*: simulated time divided by the asked speed-up, which is the wall clock
while the vehicle keeps up and runs slower with it when the vehicle's lockstep clock slips
(:mod:`sitl_mock.clock`), so every sample the rates ask for is sent at its simulated spacing and a slowed vehicle
sends proportionally fewer messages per wall second.  The HEARTBEAT is the exception: it keeps the real wall
clock, so that a ground station's link-loss timer (MAVSDK's 3 s) never fires on a vehicle that is only slow.

Default rates come from :class:`~sitl_mock.config.VehicleConfig`: ``telemetry_hz`` for GLOBAL_POSITION_INT,
LOCAL_POSITION_NED, ATTITUDE and VFR_HUD; ``status_hz`` for SYS_STATUS, BATTERY_STATUS, GPS_RAW_INT,
EXTENDED_SYS_STATE and MISSION_CURRENT; 1 Hz HEARTBEAT and HOME_POSITION; ``named_value_hz`` for the
NAMED_VALUE_FLOAT group (:data:`sitl_mock.energy.NAMED_VALUES`; an interval for NAMED_VALUE_FLOAT applies to the
whole group).  ``SET_MESSAGE_INTERVAL``: interval in microseconds, ``-1`` disables, ``0`` restores the default.
"""
from __future__ import annotations

import math
from typing import Callable

from ._mavlink import mavlink
from .services import TelemetrySource
from .commands import CAPABILITIES
from .energy import DATA_VALUES, PERIODIC_VALUES


M = mavlink
#: Sensors announced in SYS_STATUS (gyro, accel, mag, baro, GPS, motor outputs, battery).
SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
           | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS
           | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_SENSOR_BATTERY)


#: Streams timed by the wall clock instead of the stream clock: the link's heartbeat.
WALL_CLOCKED = frozenset({M.MAVLINK_MSG_ID_HEARTBEAT})


class Telemetry:
    """Builds the stream messages from the vehicle state and sends those that are due."""

    def __init__(self, vehicle: TelemetrySource):
        self.v = vehicle
        cfg = vehicle.config
        fast, status = 1.0 / cfg.telemetry_hz, 1.0 / cfg.status_hz
        self.builders: dict[int, Callable[[], list]] = {
            M.MAVLINK_MSG_ID_HEARTBEAT: lambda: [vehicle.heartbeat()],
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position_int,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position_ned,
            M.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            M.MAVLINK_MSG_ID_VFR_HUD: self.vfr_hud,
            M.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self.battery_status,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self.gps_raw_int,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: lambda: [vehicle.mission_current()],
            M.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: self.named_values,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
        }
        self.default_interval: dict[int, float] = {
            M.MAVLINK_MSG_ID_HEARTBEAT: 1.0 / cfg.heartbeat_hz,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: fast, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: fast,
            M.MAVLINK_MSG_ID_ATTITUDE: fast, M.MAVLINK_MSG_ID_VFR_HUD: fast,
            M.MAVLINK_MSG_ID_SYS_STATUS: status, M.MAVLINK_MSG_ID_BATTERY_STATUS: status,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: status, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: status,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: status, M.MAVLINK_MSG_ID_HOME_POSITION: 1.0,
            M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 1.0 / cfg.named_value_hz,
        }
        self.interval: dict[int, float | None] = dict(self.default_interval)
        self.next_due: dict[int, float] = {}

    # --------------------------------------------------------------- scheduling
    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL semantics; ``False`` for a message the vehicle cannot stream."""
        if msg_id not in self.builders or msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return False
        if interval_us == 0:
            self.interval[msg_id] = self.default_interval.get(msg_id)
        elif interval_us < 0:
            self.interval[msg_id] = None
        else:
            self.interval[msg_id] = interval_us / 1e6
        self.next_due.pop(msg_id, None)
        return True

    def send_now(self, msg_id: int) -> bool:
        """REQUEST_MESSAGE: send one instance now; ``False`` if unknown."""
        builder = self.builders.get(msg_id)
        if builder is None:
            return False
        for msg in builder():
            self.v.send(msg)
        return True

    def send_due(self, stream_now: float, wall_now: float | None = None) -> None:
        """Send every stream that is due at ``stream_now`` (the stream clock) and, if ``wall_now`` is given, the
        wall-clocked ones (:data:`WALL_CLOCKED`) due then; without it those wait for a call that gives it."""
        for msg_id, interval in self.interval.items():
            if interval is None:
                continue
            if msg_id in WALL_CLOCKED:
                if wall_now is None:
                    continue
                now = wall_now
            else:
                now = stream_now
            due = self.next_due.get(msg_id)
            if due is None or now >= due:
                # next slot on the grid; skip missed ones instead of bursting
                self.next_due[msg_id] = now + interval if due is None or now - due > interval else due + interval
                for msg in self.builders[msg_id]():
                    self.v.send(msg)

    # --------------------------------------------------------------- builders
    def _boot_ms(self) -> int:
        return int(self.v.sim_time * 1000) & 0xFFFFFFFF

    def global_position_int(self) -> list:
        v = self.v
        lat, lon = v.lat_lon()
        pm = v.body
        return [M.MAVLink_global_position_int_message(
            self._boot_ms(), int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(v.alt_amsl * 1000)),
            int(round(pm.up * 1000)), int(round(pm.v_north * 100)), int(round(pm.v_east * 100)),
            int(round(-pm.v_up * 100)), int(round(math.degrees(pm.heading) % 360 * 100)) % 36000)]

    def local_position_ned(self) -> list:
        v, pm = self.v, self.v.body
        return [M.MAVLink_local_position_ned_message(
            self._boot_ms(), pm.north - v.home_en[1], pm.east - v.home_en[0], -pm.up, pm.v_north, pm.v_east,
            -pm.v_up)]

    def attitude(self) -> list:
        pm = self.v.body
        yaw = math.atan2(math.sin(pm.heading), math.cos(pm.heading))
        return [M.MAVLink_attitude_message(self._boot_ms(), 0.0, 0.0, yaw, 0.0, 0.0, 0.0)]

    def vfr_hud(self) -> list:
        v, pm = self.v, self.v.body
        hover = v.energy.flight_power(0.0, 0.0)
        throttle = 0 if v.landed else min(100, int(round(50 * v.energy.last_power_w / hover)))
        return [M.MAVLink_vfr_hud_message(pm.h_speed, pm.h_speed, int(math.degrees(pm.heading) % 360), throttle,
                                          v.alt_amsl, pm.v_up)]

    def sys_status(self) -> list:
        """SYS_STATUS; ``drop_rate_comm`` is the incoming loss so far [c%], ``errors_comm`` the signing rejects."""
        e, link = self.v.energy, self.v.link
        rx = link.rx_faults.counters
        seen = rx.passed + rx.dropped + rx.cut
        drop = int(round(10_000 * (rx.dropped + rx.cut) / seen)) if seen else 0
        return [M.MAVLink_sys_status_message(
            SENSORS, SENSORS, SENSORS, 100, int(self.v.battery_voltage_mv), int(round(e.current_a * 100)),
            e.battery_remaining_pct, drop, min(link.signing_rejected, 65535), 0, 0, 0, 0)]

    def battery_status(self) -> list:
        e = self.v.energy
        mv = int(self.v.battery_voltage_mv)
        cells = [mv] + [65535] * 9  # one "cell" carrying the pack voltage; UINT16_MAX = not present
        return [M.MAVLink_battery_status_message(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, cells, int(round(e.current_a * 100)),
            e.current_consumed_mah, e.energy_consumed_hj, e.battery_remaining_pct, e.time_remaining_s,
            M.MAV_BATTERY_CHARGE_STATE_OK)]

    def gps_raw_int(self) -> list:
        v, pm = self.v, self.v.body
        lat, lon = v.lat_lon()
        return [M.MAVLink_gps_raw_int_message(
            int(v.sim_time * 1e6), M.GPS_FIX_TYPE_3D_FIX, int(round(lat * 1e7)), int(round(lon * 1e7)),
            int(round(v.alt_amsl * 1000)), 80, 120, int(round(pm.h_speed * 100)),
            int(round(math.degrees(pm.heading) % 360 * 100)) % 36000, 14)]

    def extended_sys_state(self) -> list:
        return [M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, self.v.landed_state())]

    def home_position(self) -> list:
        v = self.v
        lat, lon, alt = v.home
        return [M.MAVLink_home_position_message(int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                int(round(alt * 1000)), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                                0.0, 0.0, 0.0, int(v.sim_time * 1e6))]

    def named_values(self) -> list:
        v = self.v
        t = self._boot_ms()
        values = v.energy.named_values()
        out = [M.MAVLink_named_value_float_message(t, name.encode(), values[name]) for name in PERIODIC_VALUES]
        if v.data is not None:
            dm = v.data
            rate, gbs = dm.channel(v.body.east, v.body.north)
            data = {"link_mbps": rate / 1e6, "gbs_id": float(gbs), "bits_wait": dm.bits_waiting / 1e6,
                    "proc_mbit": dm.bits_processed / 1e6}
            out += [M.MAVLink_named_value_float_message(t, n.encode(), data[n]) for n in DATA_VALUES]
        return out

    def autopilot_version(self) -> list:
        v = self.v
        version = (4 << 24) | (5 << 16) | (0 << 8) | 255 if v.modes.autopilot == "ardupilot" else \
            (1 << 24) | (15 << 16) | (0 << 8) | 255
        return [M.MAVLink_autopilot_version_message(CAPABILITIES, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0,
                                                    0, v.config.system_id)]
