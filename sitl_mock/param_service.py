"""The parameter microservice, vehicle side (mavlink.io "Parameter Protocol").

The vehicle's parameters are the autopilot parameters of its :class:`~ebtas_mav.vehicle.VehicleProfile`
(``VehicleProfile.parameters()``: ``WPNAV_SPEED``, ``WPNAV_ACCEL``, ``WPNAV_JERK``, ``ANGLE_MAX``, ``WPNAV_RADIUS``,
``WPNAV_SPEED_UP``, ``WPNAV_SPEED_DN``, ``LAND_SPEED`` for ArduPilot; the PX4 names for a ``px4`` profile), plus
any ``extra`` ones (e.g. ``SYSID_THISMAV``), in that order (the order gives ``param_index``).  Every value is a
``MAV_PARAM_TYPE_REAL32`` and is stored as the float32 the wire carries, so a value read back equals the value set.

* ``PARAM_REQUEST_LIST`` -> one ``PARAM_VALUE`` per parameter (``param_count``, ``param_index`` filled in).
* ``PARAM_REQUEST_READ`` -> the ``PARAM_VALUE`` of ``param_index`` when it is >= 0, else of ``param_id``.  An
  unknown name or an index out of range gets no answer (as ArduPilot does): the client's retries time out.
* ``PARAM_SET`` -> the parameter takes the value and the vehicle answers with its ``PARAM_VALUE``.  A value the
  vehicle cannot take (not finite, or outside the range :class:`VehicleProfile` accepts, e.g. ``ANGLE_MAX`` 9000)
  leaves the parameter unchanged: the answer carries the old value and a ``STATUSTEXT`` warning says why, so a
  client that reads back sees the refusal.  ``PARAM_SET`` of an unknown name is ignored (no answer).

:meth:`ParamService.profile` is the vehicle profile built from the current values
(``VehicleProfile.from_parameters``), so the vehicle flies with what a ground station set.  The service needs
only a ``send(message)`` callable; the vehicle dispatches the ``PARAM_*`` messages to :meth:`ParamService.handle`.
"""
from __future__ import annotations

import math
from typing import Callable, Mapping

import numpy as np

from ebtas_mav.vehicle import ProfileError, VehicleProfile

from ._mavlink import mavlink

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
#: The longest parameter name (MAVLink ``param_id`` is char[16]).
MAX_NAME_LENGTH = 16


def _f32(value: float) -> float:
    return float(np.float32(value))


def _name(raw) -> str:
    """A received ``param_id`` (str, or bytes padded with NULs) as a clean upper-case name."""
    if isinstance(raw, (bytes, bytearray)):
        raw = bytes(raw).split(b"\0", 1)[0].decode("ascii", "replace")
    return str(raw).split("\0", 1)[0].strip().upper()


class ParamService:
    """The vehicle's parameters and the parameter protocol over the vehicle's ``send``.

    ``ParamService(send, profile)``; ``handle(msg)`` returns True when it consumed a ``PARAM_*`` message.
    ``values``: name -> value (float32), in index order.  ``extra``: parameters besides the profile's (name ->
    value), stored and served alike.  ``on_change(name, value)``: called after a parameter changed.
    ``component_id``: the component that answers (requests for another non-zero component are ignored).
    """

    HANDLED = frozenset({"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"})

    def __init__(self, send: Callable[[object], None], profile: VehicleProfile | None = None,
                 extra: Mapping[str, float] | None = None,
                 on_change: Callable[[str, float], None] | None = None, component_id: int = 1):
        self.send = send
        self.base = profile or VehicleProfile()
        self.on_change = on_change
        self.component_id = component_id
        self.values: dict[str, float] = {}
        for name, value in {**self.base.parameters(), **dict(extra or {})}.items():
            key = _name(name)
            if not key or len(key) > MAX_NAME_LENGTH:
                raise ValueError(f"parameter name {name!r}: 1..{MAX_NAME_LENGTH} characters")
            self.values[key] = _f32(value)
        self.profile_names = frozenset(self.base.parameters())
        self.sets: list[tuple[str, float, bool]] = []  #: every PARAM_SET seen: (name, value asked, accepted)

    # ------------------------------------------------------------------ state
    def profile(self) -> VehicleProfile:
        """The vehicle profile of the current values (unknown names ignored, the rest from the initial profile)."""
        return VehicleProfile.from_parameters(self.values, base=self.base, autopilot=self.base.autopilot)

    @property
    def names(self) -> list[str]:
        return list(self.values)

    def index_of(self, name: str) -> int:
        return self.names.index(name)

    # ------------------------------------------------------------------ protocol
    def handle(self, msg) -> bool:
        """Answer a ``PARAM_*`` message; False for anything else (not consumed)."""
        kind = msg.get_type()
        if kind not in self.HANDLED:
            return False
        target = getattr(msg, "target_component", 0)
        if target not in (0, self.component_id):
            return True
        if kind == "PARAM_REQUEST_LIST":
            for name in self.names:
                self.send_value(name)
        elif kind == "PARAM_REQUEST_READ":
            index = int(msg.param_index)
            if index >= 0:
                if index < len(self.values):
                    self.send_value(self.names[index])
            else:
                name = _name(msg.param_id)
                if name in self.values:
                    self.send_value(name)
        else:
            self._set(_name(msg.param_id), float(msg.param_value))
        return True

    def send_value(self, name: str) -> None:
        self.send(mavlink.MAVLink_param_value_message(name.encode("ascii"), self.values[name], REAL32,
                                                      len(self.values), self.index_of(name)))

    def set(self, name: str, value: float) -> bool:
        """Set a parameter as a ``PARAM_SET`` would (no answer sent); False when refused or unknown."""
        name = _name(name)
        if name not in self.values:
            return False
        ok, _ = self._check(name, value)
        if ok:
            self._store(name, value)
        return ok

    def _check(self, name: str, value: float) -> tuple[bool, str]:
        if not math.isfinite(value):
            return False, "not a number"
        if name in self.profile_names:
            trial = dict(self.values)
            trial[name] = _f32(value)
            try:
                VehicleProfile.from_parameters(trial, base=self.base, autopilot=self.base.autopilot)
            except ProfileError as exc:
                return False, "out of range" if "must be in" in str(exc) else str(exc)
        return True, ""

    def _store(self, name: str, value: float) -> None:
        new = _f32(value)
        changed = new != self.values[name]
        self.values[name] = new
        if changed and self.on_change is not None:
            self.on_change(name, new)

    def _set(self, name: str, value: float) -> None:
        if name not in self.values:
            self.sets.append((name, value, False))
            return
        ok, why = self._check(name, value)
        self.sets.append((name, value, ok))
        if ok:
            self._store(name, value)
        else:
            text = f"Param {name} {value:g} refused: {why}"[:50]
            self.send(mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_WARNING, text.encode("ascii",
                                                                                                   "replace")))
        self.send_value(name)
