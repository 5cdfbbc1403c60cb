"""Vehicle parameters over MAVLink (pymavlink): read, set and check them against the plan.

* :class:`ParamClient` rides on a :class:`~mission_export.gcs.vehicle.VehicleLink` (it adds a listener for
  ``PARAM_VALUE`` and sends through the link): :meth:`~ParamClient.read` asks each name by ``PARAM_REQUEST_READ``
  and re-asks the missing ones by the link's :class:`~mission_export.gcs.patience.Patience` (quickly while answers
  come, backing off while none do, given up after its silence); :meth:`~ParamClient.set` sends ``PARAM_SET``
  (REAL32) per name, resent by the same policy until the vehicle answers with its ``PARAM_VALUE``, then reads every
  name back with a fresh ``PARAM_REQUEST_READ`` and
  compares (float32 precision, :data:`~ebtas_mav.vehicle.profile.PARAMETER_TOLERANCE`).  A failure is one
  :class:`VehicleParamError` line naming the vehicle, the parameter, the value wanted and the value read.
* :func:`preflight_check` compares what a vehicle reports with the plan's vehicle profile, before arming:

  - **error** (:class:`PreflightError`, exit 2): the mission commands a speed the vehicle cannot hold with its
    lean-angle limit — ``VehicleProfile.from_parameters(vehicle values).hold_speed_mps`` below the mission's
    highest ``DO_CHANGE_SPEED`` (ArduCopter flies such a leg at its top speed, e.g. 10.3 m/s at ANGLE_MAX 3000,
    and every timing of the plan is wrong);
  - **warning**: any other parameter that differs from the plan's profile (acceleration, jerk, radius, climb and
    descent rates change the flight time, not whether it can be flown), or a vehicle that reports none of them
    (no parameter protocol: nothing can be checked).

  When the plan's profile fixes the airframe speed (``max_speed_mps``) and the vehicle's ANGLE_MAX differs, the
  vehicle's speed is that value scaled by the calibration table's ratio of the two angles.
* :func:`prepare_fleet` does it for every UAV at once before ``ebtas fly`` flies (one short pymavlink link per
  vehicle, closed again before the flight's own link opens): optionally apply the plan's parameters
  (``uav-<id>.parm`` if the plan folder has it, else the profile's), then read and check.  The MAVSDK client
  (``--client mavsdk``) uses this pymavlink code for parameters too: MAVSDK's param plugin brings nothing here.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ebtas_mav.errors import EbtasError
from ebtas_mav.vehicle import ProfileError, VehicleProfile, hold_speed_for_angle
from ebtas_mav.vehicle.profile import PARAMETER_TOLERANCE

from mission_export.export import highest_commanded_speed
from .vehicle import VehicleLink
from .connection import Mailbox, mavlink
from .patience import Patience, Silence

PREFLIGHT_HEARTBEAT_S = 15.0
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32


class VehicleParamError(EbtasError):
    """A parameter could not be read or set, or reads back different; names the vehicle, parameter and values."""

    exit_code = 4


class PreflightError(EbtasError):
    """The plan needs more than a vehicle is set up for (a speed its lean-angle limit cannot hold)."""

    exit_code = 2


def _f32(value: float) -> float:
    return float(np.float32(value))


def same_value(want: float, have: float) -> bool:
    """Equal at the wire's float32 precision and the profile's read-back tolerance."""
    want, have = _f32(want), _f32(have)
    return abs(have - want) <= PARAMETER_TOLERANCE * max(1.0, abs(want))


def _name(raw: Any) -> str:
    if isinstance(raw, (bytes, bytearray)):
        raw = bytes(raw).split(b"\0", 1)[0].decode("ascii", "replace")
    return str(raw).split("\0", 1)[0].strip().upper()


class ParamClient:
    """The parameter protocol over one :class:`VehicleLink` (``PARAM_VALUE`` arrives through a listener)."""

    def __init__(self, link: VehicleLink, patience: Patience | None = None):
        self.link = link
        self.patience = patience or link.patience  #: how requests are resent and when they are given up
        self._inbox = Mailbox()   #: (name, value) of every PARAM_VALUE
        self.last_values: dict[str, float] = {}  #: every PARAM_VALUE seen, name -> value
        link.listeners.append(self._listen)

    @property
    def name(self) -> str:
        return self.link.name

    def _listen(self, msg: Any) -> None:
        if msg.get_type() == "PARAM_VALUE":
            name = _name(msg.param_id)
            self.last_values[name] = float(msg.param_value)
            self._inbox.put((name, float(msg.param_value)))

    def _collect(self, wanted: set[str], into: dict[str, float], timeout_s: float) -> bool:
        """Move answers for ``wanted`` names into ``into`` until all came or ``timeout_s`` passed; True if any came."""
        deadline = time.monotonic() + timeout_s
        came = False
        while wanted - set(into):
            answer = self._inbox.take(lambda a: a[0] in wanted and a[0] not in into, deadline - time.monotonic())
            if answer is None:
                break
            into[answer[0]] = answer[1]
            came = True
        return came

    def _ask(self, names: list[str], send: Any, got: dict[str, float]) -> Silence:
        """Send ``send(name)`` for every name not in ``got`` and collect answers, resending the missing ones by the
        patience, until all came or it gives up; returns the silence (``resends``, ``silent_s`` for the error)."""
        silence = self.patience.silence()
        while True:
            missing = [n for n in names if n not in got]
            if not missing:
                return silence
            for n in missing:
                send(n)
            if self._collect(set(missing), got, silence.wait_s):
                silence.answered()  # some came: the others were probably lost, ask again soon
            elif silence.expired():
                return silence

    def read(self, names: Iterable[str], allow_missing: bool = False) -> dict[str, float]:
        """Read ``names`` by PARAM_REQUEST_READ; missing ones raise unless ``allow_missing`` (then left out)."""
        names = [_name(n) for n in names]
        ts, tc = self.link.target()
        got: dict[str, float] = {}
        self._inbox.drain()
        silence = self._ask(names, lambda n: self.link.send("param_request_read_send", ts, tc, n.encode("ascii"), -1),
                            got)
        missing = [n for n in names if n not in got]
        if missing and not allow_missing:
            raise VehicleParamError(
                f"vehicle {self.name}: parameter{'s' if len(missing) > 1 else ''} {', '.join(missing)} not "
                f"answered ({silence.resends} resends of PARAM_REQUEST_READ in {silence.silent_s:.1f} s, from "
                f"{self.link.address})")
        return {n: got[n] for n in names if n in got}

    def set(self, values: Mapping[str, float]) -> dict[str, float]:
        """Set every parameter (PARAM_SET, resent until the vehicle's PARAM_VALUE), then read all back and compare.

        Returns the values read back; :class:`VehicleParamError` when one is not answered or reads back different.
        """
        values = {_name(k): float(v) for k, v in values.items()}
        for name, value in values.items():
            if not math.isfinite(value):
                raise VehicleParamError(f"vehicle {self.name}: parameter {name}: cannot set {value!r}")
        ts, tc = self.link.target()
        for name, value in values.items():
            self._inbox.drain()
            echo: dict[str, float] = {}
            silence = self._ask([name], lambda n, v=value: self.link.send("param_set_send", ts, tc, n.encode("ascii"),
                                                                          v, REAL32), echo)
            if name not in echo:
                raise VehicleParamError(f"vehicle {self.name}: parameter {name}: PARAM_SET to {value:g} not "
                                        f"answered ({silence.resends} resends in {silence.silent_s:.1f} s)")
        back = self.read(values)
        wrong = [f"parameter {n}: wanted {values[n]:g}, read {back[n]:g}" for n in values
                 if not same_value(values[n], back[n])]
        if wrong:
            raise VehicleParamError(f"vehicle {self.name}: " + "; ".join(wrong) + " after PARAM_SET")
        return back


def read_parameters(link: VehicleLink, names: Iterable[str], patience: Patience | None = None,
                    allow_missing: bool = False) -> dict[str, float]:
    """:meth:`ParamClient.read` on ``link`` (``patience``: default the link's)."""
    return ParamClient(link, patience).read(names, allow_missing)


def set_parameters(link: VehicleLink, values: Mapping[str, float], patience: Patience | None = None
                   ) -> dict[str, float]:
    """:meth:`ParamClient.set` on ``link`` (``patience``: default the link's)."""
    return ParamClient(link, patience).set(values)


def profile_for_autopilot(profile: VehicleProfile, is_px4: bool) -> VehicleProfile:
    """The plan's profile named for the vehicle's autopilot (PX4 vehicles report PX4 parameter names)."""
    autopilot = "px4" if is_px4 else "ardupilot"
    return profile if profile.autopilot == autopilot else replace(profile, autopilot=autopilot)


def vehicle_hold_speed(plan_profile: VehicleProfile, vehicle: VehicleProfile) -> float:
    """Top speed [m/s] of the vehicle as set up: its profile's hold speed; with an airframe speed fixed by the
    plan (``max_speed_mps``) at another ANGLE_MAX, that speed scaled by the calibration table's angle ratio."""
    if plan_profile.max_speed_mps is None or vehicle.angle_max_cdeg == plan_profile.angle_max_cdeg:
        return vehicle.hold_speed_mps
    return plan_profile.max_speed_mps * (hold_speed_for_angle(vehicle.angle_max_deg)
                                         / hold_speed_for_angle(plan_profile.angle_max_deg))


@dataclass
class PreflightResult:
    """What the pre-flight check found for one vehicle (lines without the ``UAV x:`` prefix)."""

    uav_id: str
    values: dict[str, float]
    vehicle_profile: VehicleProfile | None = None
    top_speed_mps: float | None = None
    hold_speed_mps: float | None = None
    errors: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    set_values: dict[str, float] | None = None

    @property
    def ok(self) -> bool:
        return not self.errors

    def line(self) -> str:
        """One line for this UAV: errors, else warnings, else what was checked."""
        prefix = f"UAV {self.uav_id}: "
        if self.errors:
            return prefix + "; ".join(self.errors)
        if self.warnings:
            return prefix + "; ".join(self.warnings)
        speed = (f", commands up to {self.top_speed_mps:.2f} m/s" if self.top_speed_mps is not None else "")
        return (prefix + f"parameters as planned (holds {self.hold_speed_mps:.2f} m/s{speed})"
                + (" after --set-params" if self.set_values else ""))


def preflight_check(uav_id: str, values: Mapping[str, float], plan_profile: VehicleProfile,
                    items: Sequence[Any] = (), is_px4: bool = False) -> PreflightResult:
    """Compare a vehicle's navigation parameters (``values``, what it reported) with the plan's profile."""
    expected = profile_for_autopilot(plan_profile, is_px4)
    names = list(expected.parameters())
    result = PreflightResult(uav_id, dict(values))
    top = highest_commanded_speed(items)
    result.top_speed_mps = top
    if not any(n in values for n in names):
        result.warnings.append(f"reports none of the navigation parameters ({', '.join(names)}): cannot check "
                               f"that it is set up for the plan")
        return result
    try:
        vehicle = VehicleProfile.from_parameters(values, base=expected, autopilot=expected.autopilot)
    except ProfileError as exc:
        result.warnings.append(f"its parameters make no valid vehicle profile ({exc}): speed not checked")
        vehicle = None
    result.vehicle_profile = vehicle
    if vehicle is not None:
        hold = vehicle_hold_speed(expected, vehicle)
        result.hold_speed_mps = hold
        angle = "MPC_TILTMAX_AIR" if expected.autopilot == "px4" else "ANGLE_MAX"
        have, want = values.get(angle), expected.parameters()[angle]
        if top is not None and top > hold * (1 + 1e-6):
            result.errors.append(
                f"the mission commands up to {top:.2f} m/s but with {angle} = {have:g} the vehicle holds at most "
                f"{hold:.2f} m/s (the plan assumes {angle} = {want:g}: {expected.hold_speed_mps:.2f} m/s); set it "
                f"(ebtas fly --set-params) or plan for this vehicle")
    result.warnings.extend(d for d in expected.differences(values))
    return result


def _fleet_parameters(plan_profile: VehicleProfile, plandir: Path | None, uav_id: str,
                      is_px4: bool) -> dict[str, float]:
    """What --set-params applies, always in the names of the vehicle's own autopilot (from its heartbeat): the
    plan directory's parameter file of that autopilot (``uav-<id>.parm`` for ArduPilot, ``uav-<id>.params`` for
    PX4) if there, else the plan profile's parameters in that autopilot's names.  Another autopilot's file is
    never sent (PX4 does not know WPNAV_SPEED)."""
    from mission_export.export import PARAMETER_FILE_FORMATS, mission_file_name
    from mission_export.param_file import read_param_file

    autopilot = "px4" if is_px4 else "ardupilot"
    if plandir is not None:
        path = Path(plandir) / mission_file_name(uav_id, PARAMETER_FILE_FORMATS[autopilot])
        if path.exists():
            return read_param_file(path)
    return profile_for_autopilot(plan_profile, is_px4).parameters()


def prepare_vehicle(uav_id: str, address: str, plan_profile: VehicleProfile, items: Sequence[Any],
                    plandir: Path | None = None, set_params: bool = False,
                    heartbeat_timeout_s: float = PREFLIGHT_HEARTBEAT_S) -> PreflightResult:
    """Connect to one vehicle, optionally set the plan's parameters (read back), read and check them."""
    with VehicleLink(address, name=uav_id) as link:
        ident = link.wait_heartbeat(heartbeat_timeout_s)
        client = ParamClient(link)
        applied = None
        if set_params:
            applied = client.set(_fleet_parameters(plan_profile, plandir, uav_id, ident.is_px4))
        names = list(profile_for_autopilot(plan_profile, ident.is_px4).parameters())
        values = client.read(names, allow_missing=True)
    result = preflight_check(uav_id, values, plan_profile, items, ident.is_px4)
    result.set_values = applied
    return result


def prepare_fleet(plan_profile: VehicleProfile | Mapping[str, VehicleProfile], missions: Mapping[str, Sequence[Any]],
                  addresses: Mapping[str, str], plandir: Path | None = None, set_params: bool = False,
                  heartbeat_timeout_s: float = PREFLIGHT_HEARTBEAT_S) -> list[PreflightResult]:
    """:func:`prepare_vehicle` for every UAV at once (one thread each), in ``missions`` order.

    A vehicle that gives no heartbeat is left to the flight to report, unless ``set_params`` (then its parameters
    cannot be applied: the error is raised).  Raises :class:`VehicleParamError` when setting fails and
    :class:`PreflightError` (one line, every failing UAV) when the plan needs more than a vehicle allows.
    """
    from .connection import VehicleLinkError

    uav_ids = list(missions)
    results: dict[str, PreflightResult] = {}
    failures: dict[str, EbtasError] = {}

    def run(uav: str) -> None:
        profile = plan_profile[uav] if isinstance(plan_profile, Mapping) else plan_profile
        try:
            results[uav] = prepare_vehicle(uav, addresses[uav], profile, missions[uav], plandir, set_params,
                                           heartbeat_timeout_s)
        except VehicleLinkError as exc:
            if set_params:
                failures[uav] = exc
            else:
                results[uav] = PreflightResult(uav, {}, warnings=[f"not checked: {exc}"])
        except EbtasError as exc:
            failures[uav] = exc

    threads = [threading.Thread(target=run, args=(u,), name=f"preflight-{u}", daemon=True) for u in uav_ids]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if failures:
        first = next(u for u in uav_ids if u in failures)
        raise type(failures[first])("; ".join(str(failures[u]) for u in uav_ids if u in failures))
    ordered = [results[u] for u in uav_ids]
    bad = [r for r in ordered if r.errors]
    if bad:
        raise PreflightError("pre-flight check: " + " | ".join(r.line() for r in bad))
    return ordered
