"""Flight modes per autopilot flavour and the COMMAND_LONG / COMMAND_INT / SET_MODE service.

The vehicle keeps a flavour-neutral mode name (:data:`MODES`); :class:`ModeEncoding` turns it into the
HEARTBEAT ``custom_mode`` of ArduCopter or PX4 and back (MAVLINK.md, "Commands and telemetry"):

* ArduCopter: ``custom_mode`` is the copter mode number (STABILIZE 0, ALT_HOLD 2, AUTO 3, GUIDED 4, LOITER 5,
  RTL 6, LAND 9, BRAKE 17).  MAVSDK starts a mission with ``DO_SET_MODE(1, 3)`` then ``MISSION_START``.
* PX4: ``custom_mode = main << 16 | sub << 24`` (MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4 with sub-modes TAKEOFF 2,
  LOITER 3, MISSION 4, RTL 5, LAND 6).  MAVSDK starts a mission with ``DO_SET_MODE(1, 4, 4)``; GUIDED is
  AUTO.LOITER (hold).
"""
from __future__ import annotations

from dataclasses import dataclass

from ._mavlink import mavlink
from .services import CommandTarget


#: Flavour-neutral modes and what the vehicle does in them.
MODES = {
    "MANUAL": "hold position (no pilot: a manual mode just holds)",
    "ALT_HOLD": "hold position",
    "LOITER": "hold position",
    "GUIDED": "hold position; NAV_TAKEOFF climbs",
    "AUTO": "fly the mission",
    "RTL": "fly home at the current altitude and land",
    "LAND": "descend where it is and disarm on touch-down",
    "TAKEOFF": "climb to the default take-off altitude, then hold (PX4)",
}

ARDUCOPTER_MODES = {"MANUAL": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9}
PX4_MODES = {"MANUAL": (1, 0), "ALT_HOLD": (2, 0), "LOITER": (3, 0), "TAKEOFF": (4, 2), "GUIDED": (4, 3),
             "AUTO": (4, 4), "RTL": (4, 5), "LAND": (4, 6)}
#: Further custom modes accepted on input, mapped onto the neutral ones.
ARDUCOPTER_ALIASES = {17: "LOITER"}          # BRAKE holds
PX4_ALIASES = {(4, 1): "GUIDED", (4, 0): "GUIDED", (3, 1): "LOITER"}   # AUTO.READY, AUTO, POSCTL.ORBIT-ish

AUTOPILOT_IDS = {"ardupilot": mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, "px4": mavlink.MAV_AUTOPILOT_PX4}

#: AUTOPILOT_VERSION capability bits the vehicle announces.
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT)

#: ``param2`` of ARM_DISARM that forces a disarm in the air (MAVLink convention).
FORCE_DISARM_MAGIC = 21196


@dataclass(frozen=True)
class ModeEncoding:
    """custom_mode encoding of one autopilot flavour."""

    autopilot: str

    def __post_init__(self) -> None:
        if self.autopilot not in AUTOPILOT_IDS:
            raise ValueError(f"autopilot: 'ardupilot' or 'px4', got {self.autopilot!r}")

    @property
    def mav_autopilot(self) -> int:
        return AUTOPILOT_IDS[self.autopilot]

    def encode(self, mode: str) -> int:
        if self.autopilot == "ardupilot":
            return ARDUCOPTER_MODES[mode]
        main, sub = PX4_MODES[mode]
        return main << 16 | sub << 24

    def decode(self, custom_mode: int, sub_mode: int | None = None) -> str | None:
        """Neutral mode of a custom mode (``sub_mode`` is DO_SET_MODE's param3 for PX4), ``None`` if unknown."""
        if self.autopilot == "ardupilot":
            for name, number in ARDUCOPTER_MODES.items():
                if number == custom_mode:
                    return name
            return ARDUCOPTER_ALIASES.get(custom_mode)
        if sub_mode is None:  # a packed custom_mode from SET_MODE or a HEARTBEAT
            main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        else:
            main, sub = int(custom_mode), int(sub_mode)
        for name, pair in PX4_MODES.items():
            if pair == (main, sub):
                return name
        if main == 4 and sub == 0:
            return "GUIDED"
        return PX4_ALIASES.get((main, sub))

    def base_mode(self, mode: str, armed: bool) -> int:
        flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if mode in ("AUTO", "GUIDED", "RTL", "LAND", "TAKEOFF", "LOITER"):
            flags |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if mode == "AUTO":
            flags |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        if armed:
            flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return flags


class CommandService:
    """Answers COMMAND_LONG and COMMAND_INT with COMMAND_ACK and applies SET_MODE, acting on the vehicle."""

    HANDLED = frozenset({"COMMAND_LONG", "COMMAND_INT", "SET_MODE"})

    def __init__(self, vehicle: CommandTarget):
        self.v = vehicle

    def handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "SET_MODE":
            mode = self.v.modes.decode(msg.custom_mode)
            if mode is not None and msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                self.v.set_mode(mode)
            return
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if kind == "COMMAND_LONG":
            p += [msg.param5, msg.param6, msg.param7]
        else:  # COMMAND_INT: x, y are degrees * 1e7
            p += [msg.x / 1e7, msg.y / 1e7, msg.z]
        result = self.execute(msg.command, p)
        self.v.send(mavlink.MAVLink_command_ack_message(msg.command, result, 0, 0, msg.get_srcSystem(),
                                                        msg.get_srcComponent()))

    def execute(self, command: int, p: list[float]) -> int:
        """Run one command; returns its ``MAV_RESULT``."""
        v = self.v
        ok, denied, unsupported = (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED,
                                   mavlink.MAV_RESULT_UNSUPPORTED)
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1:
                refusal = v.arm_refusal()
                if refusal is not None:  # ArduCopter: pre-arm checks still failing, said in a STATUSTEXT
                    v.statustext(mavlink.MAV_SEVERITY_CRITICAL, refusal)
                    return mavlink.MAV_RESULT_FAILED
                return ok if v.arm() else denied
            return ok if v.disarm(force=int(p[1]) == FORCE_DISARM_MAGIC) else denied
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return unsupported
            mode = v.modes.decode(int(p[1]), int(p[2]) if v.modes.autopilot == "px4" else None)
            if mode is None:
                return mavlink.MAV_RESULT_FAILED
            refusal = v.mode_refusal(mode)
            if refusal is not None:  # ArduCopter: no position estimate yet for AUTO
                v.statustext(mavlink.MAV_SEVERITY_WARNING, refusal)
                return mavlink.MAV_RESULT_FAILED
            return ok if v.set_mode(mode) else denied
        if command == mavlink.MAV_CMD_MISSION_START:
            return ok if v.start_mission(int(p[0]) if p[0] > 0 else None) else denied
        if command == mavlink.MAV_CMD_NAV_TAKEOFF:
            return ok if v.command_takeoff(p[6]) else denied
        if command == mavlink.MAV_CMD_NAV_LAND:
            return ok if v.set_mode("LAND") else denied
        if command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return ok if v.set_mode("RTL") else denied
        if command == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
            return ok if v.set_current(int(p[0])) else denied
        if command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            if p[1] > 0:
                v.cruise_speed = min(p[1], v.limits.max_speed_mps)
                return ok
            return denied
        if command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            return ok if v.telemetry.send_now(int(p[0])) else unsupported
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return ok if v.telemetry.set_interval(int(p[0]), p[1]) else unsupported
        if command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            v.telemetry.send_now(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            return ok
        if command == mavlink.MAV_CMD_GET_HOME_POSITION:
            v.telemetry.send_now(mavlink.MAVLINK_MSG_ID_HOME_POSITION)
            return ok
        if command == mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION:
            return unsupported
        return unsupported
