"""Commands (``COMMAND_LONG`` -> ``COMMAND_ACK``), MAVSDK's Action: arm, the mission mode, the mission start and
stream rates, over a :class:`~mission_export.gcs.connection.Connection`.

Starting a mission follows what MAVSDK does (MAVLINK.md, "Commands and telemetry"): for an ArduPilot-typed vehicle
``DO_SET_MODE(1, 3)`` (AUTO) then ``MISSION_START``; for a PX4-typed one ``DO_SET_MODE(1, 4, 4)`` (AUTO/MISSION);
both after ``ARM``.  A command is resent (with an increasing ``confirmation``) by the connection's patience.

Arming and the mission mode are retried while the vehicle refuses them as one still starting up does: ArduCopter
answers ``ARM`` with ``MAV_RESULT_FAILED`` for some seconds after boot, while its pre-arm checks fail ("Arm: Accels
inconsistent", "Arm: Gyros inconsistent"), and, armed in STABILIZE, refuses AUTO a little longer ("Mode change to
AUTO failed: requires position"; both measured on its 4.5.6 SITL flown at once after boot).  Such a refusal
(:data:`TRANSIENT_ARM_RESULTS`) is retried every :data:`ARM_RETRY_INTERVAL_S` for :attr:`CommandClient.arm_retry_s`
wall seconds (arming again before each mode attempt: ArduCopter disarms a vehicle idle on the ground); then the
error names the vehicle's own last "PreArm:" / "Arm:" / "Mode change" text.  Any other refusal is final at once.
"""
from __future__ import annotations

import time
from typing import Any

from ebtas_mav.errors import EbtasError

from .connection import Connection, mavlink, result_name

#: ArduCopter custom mode numbers and PX4 main/sub modes used here.
ARDUCOPTER_MODE_AUTO = 3
PX4_MAIN_MODE_AUTO = 4
PX4_SUB_MODE_AUTO_MISSION = 4
#: ARM results of a vehicle whose pre-arm checks still fail (retried; DENIED and the others are final).
TRANSIENT_ARM_RESULTS = frozenset({mavlink.MAV_RESULT_FAILED, mavlink.MAV_RESULT_TEMPORARILY_REJECTED})
#: Wall seconds between two ARM attempts, and how long a transient refusal is retried (ArduCopter SITL passes its
#: pre-arm checks about 24 s of its clock after boot: 2.4 s of wall time at speed-up 10, 24 s in real time).
ARM_RETRY_INTERVAL_S = 1.0
ARM_RETRY_S = 45.0
#: How an arming or mode refusal is explained in a STATUSTEXT (ArduPilot).
ARM_TEXT_PREFIXES = ("PreArm:", "Arm:", "Mode change")


class VehicleCommandError(EbtasError):
    """A command was refused (``COMMAND_ACK`` not accepted) or never acknowledged; names vehicle, command, result.

    ``result``: the ``MAV_RESULT`` of the refusal (None: not acknowledged)."""

    exit_code = 4

    def __init__(self, message: str, result: int | None = None):
        super().__init__(message)
        self.result = result


class CommandClient:
    """Commands to one vehicle."""

    def __init__(self, conn: Connection, arm_retry_s: float = ARM_RETRY_S):
        self.conn = conn
        self.arm_retry_s = arm_retry_s  #: wall seconds a transient ARM refusal is retried
        self.last_arm_text: str | None = None  #: the vehicle's latest "PreArm:" / "Arm:" / "Mode change" text
        conn.listeners.append(self._listen)

    def _listen(self, msg: Any) -> None:
        if msg.get_type() == "STATUSTEXT":
            text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else str(msg.text)
            if text.startswith(ARM_TEXT_PREFIXES):
                self.last_arm_text = text

    def command(self, command: int, *params: float) -> int:
        """``COMMAND_LONG`` with up to 7 params, resent with an increasing ``confirmation`` by the link's
        :attr:`patience` until a ``COMMAND_ACK`` arrives.

        Returns the ``MAV_RESULT`` (ACCEPTED or IN_PROGRESS); anything else raises :class:`VehicleCommandError`.
        """
        p = list(params) + [0.0] * (7 - len(params))
        ts, tc = self.conn.target()
        name = result_name("MAV_CMD", command)
        silence = self.conn.patience.silence()
        confirmation = 0
        while True:
            self.conn.send("command_long_send", ts, tc, command, min(confirmation, 255), *p)
            ack = self.conn.await_message(lambda m: m.get_type() == "COMMAND_ACK" and int(m.command) == command,
                              silence.wait_s)
            if ack is not None:
                break
            if silence.expired():
                raise VehicleCommandError(f"vehicle {self.conn.name}: {name} not acknowledged ({silence.resends} resends "
                                          f"in {silence.silent_s:.1f} s)")
            confirmation += 1
        if ack.result in (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS):
            return int(ack.result)
        raise VehicleCommandError(f"vehicle {self.conn.name}: {name} refused: {result_name('MAV_RESULT', ack.result)}",
                                  int(ack.result))

    def set_message_interval(self, message_id: int, interval_s: float) -> None:
        """``MAV_CMD_SET_MESSAGE_INTERVAL`` (511): stream ``message_id`` every ``interval_s`` wall seconds."""
        self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, interval_s * 1e6)

    def arm(self, started: float | None = None) -> None:
        """``ARM``; a transient refusal (pre-arm checks still failing) is retried until :attr:`arm_retry_s` after
        ``started`` (monotonic; default now)."""
        self._retrying("arming", lambda: self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1), started)

    def _retrying(self, what: str, attempt, started: float | None = None) -> None:
        """Run ``attempt`` until it succeeds; a transient refusal is retried every ARM_RETRY_INTERVAL_S until
        :attr:`arm_retry_s` after ``started``, then one line naming the vehicle's own reason."""
        started = time.monotonic() if started is None else started
        attempts = 0
        while True:
            attempts += 1
            try:
                attempt()
                return
            except VehicleCommandError as exc:
                if exc.result not in TRANSIENT_ARM_RESULTS:
                    raise
                waited = time.monotonic() - started
                if waited >= self.arm_retry_s or self.conn.closing.wait(ARM_RETRY_INTERVAL_S):
                    said = f"; the vehicle says {self.last_arm_text!r}" if self.last_arm_text else ""
                    raise VehicleCommandError(
                        f"vehicle {self.conn.name}: {what} refused: {result_name('MAV_RESULT', exc.result)} "
                        f"({attempts} attempt(s) in {waited:.1f} s{said})", exc.result) from None

    def set_mission_mode(self) -> None:
        """AUTO (ArduPilot) or AUTO/MISSION (PX4) by ``DO_SET_MODE``."""
        ident = self.conn.identity or self.conn.wait_heartbeat()
        custom = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if ident.is_px4:
            self.command(mavlink.MAV_CMD_DO_SET_MODE, custom, PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_MISSION)
        else:
            self.command(mavlink.MAV_CMD_DO_SET_MODE, custom, ARDUCOPTER_MODE_AUTO)

    def start_mission(self) -> None:
        """Arm, switch to the mission mode and (ArduPilot-like) send ``MISSION_START`` from item 0."""
        ident = self.conn.identity or self.conn.wait_heartbeat()
        started = time.monotonic()
        self.arm(started)

        attempts = 0

        def mission_mode() -> None:
            nonlocal attempts
            attempts += 1
            if attempts > 1:  # ArduCopter disarms a vehicle left idle on the ground while it refused AUTO
                self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            self.set_mission_mode()

        self._retrying("the mission mode", mission_mode, started)
        if not ident.is_px4:
            self.command(mavlink.MAV_CMD_MISSION_START, 0, 0)


