"""The vehicle profile: what limits a real multirotor under its autopilot (DESIGN.md, "The vehicle").

A profile holds the autopilot's waypoint-navigation parameters that decide how a mission is flown, in the
autopilot's own units, and the speed the airframe can really hold.  The default is the calibration vehicle of
``ardupilot-sitl/`` (ArduCopter 4.5.6 SITL, quad "+", stock parameters but ``ANGLE_MAX = 6000`` and
``WPNAV_SPEED = 2000``).

ArduPilot parameter -> field (PX4 equivalent):

====================  ========================  ==========================================================
ArduPilot             field                     PX4
====================  ========================  ==========================================================
``WPNAV_SPEED``       ``wpnav_speed_cms``       ``MPC_XY_VEL_MAX`` (and ``MPC_XY_CRUISE``), m/s
``WPNAV_ACCEL``       ``wpnav_accel_cmss``      ``MPC_ACC_HOR``, m/s^2
``WPNAV_JERK``        ``wpnav_jerk_mps3``       ``MPC_JERK_AUTO``, m/s^3
``ANGLE_MAX``         ``angle_max_cdeg``        ``MPC_TILTMAX_AIR``, degrees
``WPNAV_RADIUS``      ``wpnav_radius_cm``       ``NAV_ACC_RAD``, m
``WPNAV_SPEED_UP``    ``wpnav_speed_up_cms``    ``MPC_Z_V_AUTO_UP`` (and ``MPC_Z_VEL_MAX_UP``, ``MPC_TKO_SPEED``), m/s
``WPNAV_SPEED_DN``    ``wpnav_speed_dn_cms``    ``MPC_Z_V_AUTO_DN`` (and ``MPC_Z_VEL_MAX_DN``), m/s
``LAND_SPEED``        ``land_speed_cms``        ``MPC_LAND_SPEED``, m/s
====================  ========================  ==========================================================

The speed a vehicle can hold is not ``WPNAV_SPEED``: it is set by the lean-angle limit against the airframe's
drag.  Measured on the calibration vehicle (2 km straight, DO_CHANGE_SPEED 18.4 m/s): 10.3 m/s at
``ANGLE_MAX`` 30 deg, 15.2 m/s at 45 deg, 18.1 m/s at 60 deg (``HOLD_SPEED_BY_ANGLE``), whatever ``WPNAV_SPEED``
(ArduCopter's DO_CHANGE_SPEED replaces it).  Without an explicit ``max_speed_mps`` the profile interpolates that
table.  ``WPNAV_SPEED`` is the cruise speed until the mission's first DO_CHANGE_SPEED.

PX4 flies a mission's climbs and descents at ``MPC_Z_V_AUTO_UP`` / ``MPC_Z_V_AUTO_DN`` (its take-off below
``MPC_LAND_ALT1`` at ``MPC_TKO_SPEED``); ``MPC_Z_VEL_MAX_UP`` / ``_DN`` only cap them (PX4 1.15
``MulticopterPositionControl``: an auto speed above its cap is lowered to the cap and saved, "Ascent speed has been
constrained by max speed").  So the climb and descent rates go to all of them, the cap first: set in
:data:`PX4_PARAMETERS`' order, no speed is clamped by the vehicle's old cap, and reading them back
(:meth:`VehicleProfile.from_parameters`) takes the auto speed, the one flown.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Mapping

import numpy as np

#: Lean-angle limit [deg] -> horizontal speed the calibration airframe holds at it [m/s] (ardupilot-sitl/README.md).
HOLD_SPEED_BY_ANGLE = ((30.0, 10.3), (45.0, 15.2), (60.0, 18.1))

#: PX4 1.15.4's SIH quadcopter holds ``PX4_TILT_SPEED_MPS * tan(MPC_TILTMAX_AIR) ** PX4_TILT_SPEED_EXPONENT`` at
#: its tilt limit (fitted to ``px4-sitl/``: 9.65 m/s at 45 deg, 16.4 m/s at 60 deg; ``vehicle.px4.Px4Fit``).
PX4_TILT_SPEED_MPS = 9.65
PX4_TILT_SPEED_EXPONENT = 0.969

#: The fields of a vehicle whose autopilot's defaults differ from the calibration vehicle's: PX4 1.15.4 as
#: recorded (``px4-sitl/``: MPC_XY_VEL_MAX 12 m/s, MPC_ACC_HOR 3 m/s^2, MPC_JERK_AUTO 4 m/s^3, MPC_TILTMAX_AIR
#: 45 deg, NAV_ACC_RAD 2 m, MPC_Z_VEL_MAX_UP 3 m/s, MPC_Z_VEL_MAX_DN 1.5 m/s, MPC_LAND_SPEED 0.7 m/s).
AUTOPILOT_DEFAULTS = {"px4": {"wpnav_speed_cms": 1200.0, "wpnav_accel_cmss": 300.0, "wpnav_jerk_mps3": 4.0,
                              "angle_max_cdeg": 4500.0, "wpnav_radius_cm": 200.0, "wpnav_speed_up_cms": 300.0,
                              "wpnav_speed_dn_cms": 150.0, "land_speed_cms": 70.0}}

#: ArduPilot parameter name -> (profile field, factor from the field to the parameter's unit).
ARDUPILOT_PARAMETERS = {
    "WPNAV_SPEED": ("wpnav_speed_cms", 1.0),
    "WPNAV_ACCEL": ("wpnav_accel_cmss", 1.0),
    "WPNAV_JERK": ("wpnav_jerk_mps3", 1.0),
    "ANGLE_MAX": ("angle_max_cdeg", 1.0),
    "WPNAV_RADIUS": ("wpnav_radius_cm", 1.0),
    "WPNAV_SPEED_UP": ("wpnav_speed_up_cms", 1.0),
    "WPNAV_SPEED_DN": ("wpnav_speed_dn_cms", 1.0),
    "LAND_SPEED": ("land_speed_cms", 1.0),
}
#: PX4 parameter name -> (profile field, factor from the field to the PX4 unit).
PX4_PARAMETERS = {
    "MPC_XY_VEL_MAX": ("wpnav_speed_cms", 0.01),
    "MPC_XY_CRUISE": ("wpnav_speed_cms", 0.01),
    "MPC_ACC_HOR": ("wpnav_accel_cmss", 0.01),
    "MPC_JERK_AUTO": ("wpnav_jerk_mps3", 1.0),
    "MPC_TILTMAX_AIR": ("angle_max_cdeg", 0.01),
    "NAV_ACC_RAD": ("wpnav_radius_cm", 0.01),
    "MPC_Z_VEL_MAX_UP": ("wpnav_speed_up_cms", 0.01),   # the caps before the speeds they cap (module docstring)
    "MPC_TKO_SPEED": ("wpnav_speed_up_cms", 0.01),
    "MPC_Z_V_AUTO_UP": ("wpnav_speed_up_cms", 0.01),
    "MPC_Z_VEL_MAX_DN": ("wpnav_speed_dn_cms", 0.01),
    "MPC_Z_V_AUTO_DN": ("wpnav_speed_dn_cms", 0.01),
    "MPC_LAND_SPEED": ("land_speed_cms", 0.01),
}
#: Of the PX4 names that share a profile field, the one a vehicle's value is read from: what it flies by.
PX4_READ_BACK = {"wpnav_speed_cms": "MPC_XY_VEL_MAX", "wpnav_speed_up_cms": "MPC_Z_V_AUTO_UP",
                 "wpnav_speed_dn_cms": "MPC_Z_V_AUTO_DN"}
#: The parameters whose value changes how a plan is flown, with the tolerance of a read-back check.
PARAMETER_TOLERANCE = 1e-3


class ProfileError(ValueError):
    """A vehicle profile field out of range, or a plan that needs more than the profile allows."""


def hold_speed_for_angle(angle_max_deg: float) -> float:
    """Horizontal speed [m/s] the calibration airframe holds at lean limit ``angle_max_deg`` (linear in the table,
    extrapolated linearly beyond it, at least 1 m/s)."""
    a, v = np.array(HOLD_SPEED_BY_ANGLE).T
    if angle_max_deg <= a[0]:
        slope = (v[1] - v[0]) / (a[1] - a[0])
        return max(1.0, float(v[0] + slope * (angle_max_deg - a[0])))
    if angle_max_deg >= a[-1]:
        slope = (v[-1] - v[-2]) / (a[-1] - a[-2])
        return float(v[-1] + slope * (angle_max_deg - a[-1]))
    return float(np.interp(angle_max_deg, a, v))


@dataclass(frozen=True)
class VehicleProfile:
    """Navigation limits of one vehicle type, in ArduPilot's units (see the module docstring for PX4).

    ``max_speed_mps``: the speed the vehicle can really hold; ``None`` derives it from ``ANGLE_MAX``.
    """

    autopilot: str = "ardupilot"
    wpnav_speed_cms: float = 2000.0     #: WPNAV_SPEED: horizontal waypoint speed limit [cm/s]
    wpnav_accel_cmss: float = 250.0     #: WPNAV_ACCEL: horizontal acceleration [cm/s^2]
    wpnav_jerk_mps3: float = 1.0        #: WPNAV_JERK: horizontal jerk [m/s^3]
    angle_max_cdeg: float = 6000.0      #: ANGLE_MAX: lean-angle limit [centidegrees]
    wpnav_radius_cm: float = 200.0      #: WPNAV_RADIUS: waypoint acceptance radius [cm]
    wpnav_speed_up_cms: float = 250.0   #: WPNAV_SPEED_UP: climb rate [cm/s]
    wpnav_speed_dn_cms: float = 150.0   #: WPNAV_SPEED_DN: descent rate [cm/s]
    land_speed_cms: float = 50.0        #: LAND_SPEED: final descent rate [cm/s]
    max_speed_mps: float | None = None  #: the speed the airframe holds [m/s]; None: from ANGLE_MAX
    #: usable battery energy [Wh].  Default 100 Wh = 360 kJ, the mock's battery: a 6S 4.5 Ah pack,
    #: the largest a drone battery may be and still travel without airline approval (IATA's 100 Wh line), and
    #: enough for the paper's missions (about 110-250 kJ per UAV)
    battery_wh: float = 100.0
    #: fraction of ``battery_wh`` kept in reserve: a plan may use at most ``battery_wh * (1 - reserve_fraction)``
    reserve_fraction: float = 0.2

    def __post_init__(self) -> None:
        if self.autopilot not in ("ardupilot", "px4"):
            raise ProfileError(f"vehicle.autopilot: 'ardupilot' or 'px4', got {self.autopilot!r}")
        limits = {"wpnav_speed_cms": (20.0, 2000.0), "wpnav_accel_cmss": (50.0, 500.0),
                  "wpnav_jerk_mps3": (0.5, 5.0), "angle_max_cdeg": (1000.0, 8000.0),
                  "wpnav_radius_cm": (5.0, 1000.0), "wpnav_speed_up_cms": (10.0, 1000.0),
                  "wpnav_speed_dn_cms": (10.0, 500.0), "land_speed_cms": (30.0, 200.0)}
        for name, (lo, hi) in limits.items():
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
                raise ProfileError(f"vehicle.{name}: must be in [{lo:g}, {hi:g}] (ArduPilot's range), got {value!r}")
        if self.max_speed_mps is not None and not (math.isfinite(self.max_speed_mps) and self.max_speed_mps > 0):
            raise ProfileError(f"vehicle.max_speed_mps: must be > 0, got {self.max_speed_mps!r}")
        if not (isinstance(self.battery_wh, (int, float)) and not isinstance(self.battery_wh, bool)
                and math.isfinite(self.battery_wh) and self.battery_wh > 0):
            raise ProfileError(f"vehicle.battery_wh: must be a number > 0 [Wh], got {self.battery_wh!r}")
        if not (isinstance(self.reserve_fraction, (int, float)) and not isinstance(self.reserve_fraction, bool)
                and 0.0 <= self.reserve_fraction < 1.0):
            raise ProfileError(f"vehicle.reserve_fraction: must be in [0, 1), got {self.reserve_fraction!r}")

    # ------------------------------------------------------------------ derived limits (SI units)
    @property
    def angle_max_deg(self) -> float:
        return self.angle_max_cdeg / 100.0

    @property
    def airframe_speed_mps(self) -> float:
        """The speed the airframe holds at its lean limit [m/s] (``max_speed_mps``, or from ``ANGLE_MAX`` /
        ``MPC_TILTMAX_AIR``: the calibration table for ArduPilot, the PX4 fit for PX4)."""
        if self.max_speed_mps is not None:
            return self.max_speed_mps
        if self.autopilot == "px4":
            return PX4_TILT_SPEED_MPS * math.tan(math.radians(self.angle_max_deg)) ** PX4_TILT_SPEED_EXPONENT
        return hold_speed_for_angle(self.angle_max_deg)

    @property
    def hold_speed_mps(self) -> float:
        """Top horizontal speed in a mission [m/s]: what the airframe holds at its lean limit (a DO_CHANGE_SPEED
        above it is flown at it); for PX4 never above ``MPC_XY_VEL_MAX``, which caps any commanded speed."""
        if self.autopilot == "px4":
            return min(self.airframe_speed_mps, self.wpnav_speed_cms / 100.0)
        return self.airframe_speed_mps

    @property
    def default_speed_mps(self) -> float:
        """Cruise speed before any DO_CHANGE_SPEED [m/s] (WPNAV_SPEED, capped by what the airframe holds)."""
        return min(self.wpnav_speed_cms / 100.0, self.hold_speed_mps)

    @property
    def accel_mps2(self) -> float:
        return self.wpnav_accel_cmss / 100.0

    @property
    def jerk_mps3(self) -> float:
        return self.wpnav_jerk_mps3

    @property
    def radius_m(self) -> float:
        return self.wpnav_radius_cm / 100.0

    @property
    def climb_mps(self) -> float:
        return self.wpnav_speed_up_cms / 100.0

    @property
    def descent_mps(self) -> float:
        return self.wpnav_speed_dn_cms / 100.0

    @property
    def land_mps(self) -> float:
        return self.land_speed_cms / 100.0

    @property
    def battery_j(self) -> float:
        """Usable battery energy [J] (``battery_wh`` x 3600)."""
        return float(self.battery_wh) * 3600.0

    @property
    def energy_budget_j(self) -> float:
        """What a plan may spend per UAV [J]: the battery less its reserve, ``battery_j * (1 - reserve_fraction)``."""
        return self.battery_j * (1.0 - float(self.reserve_fraction))

    def check_speed(self, speed_mps: float, what: str = "the plan") -> None:
        """Raise :class:`ProfileError` when ``speed_mps`` is more than this vehicle holds."""
        if speed_mps > self.hold_speed_mps * (1 + 1e-6):
            raise ProfileError(
                f"{what} asks for {speed_mps:.2f} m/s but the vehicle holds at most {self.hold_speed_mps:.2f} m/s "
                f"(ANGLE_MAX {self.angle_max_cdeg:g} cdeg"
                + (f", max_speed_mps {self.max_speed_mps:g}" if self.max_speed_mps is not None else "") + ")")

    # ------------------------------------------------------------------ parameters
    def parameters(self, autopilot: str | None = None) -> dict[str, float]:
        """The autopilot parameters this profile assumes, in the autopilot's units (name -> value)."""
        table = PX4_PARAMETERS if (autopilot or self.autopilot) == "px4" else ARDUPILOT_PARAMETERS
        return {name: round(float(getattr(self, fld)) * factor, 9) for name, (fld, factor) in table.items()}

    @classmethod
    def for_autopilot(cls, autopilot: str, **fields_: Any) -> "VehicleProfile":
        """The default vehicle of ``autopilot`` (ArduPilot: the calibration vehicle; PX4: PX4 1.15.4's defaults,
        :data:`AUTOPILOT_DEFAULTS`) with ``fields_`` changed."""
        return cls(**{**AUTOPILOT_DEFAULTS.get(autopilot, {}), "autopilot": autopilot, **fields_})

    @classmethod
    def from_parameters(cls, values: Mapping[str, float], base: "VehicleProfile | None" = None,
                        autopilot: str = "ardupilot") -> "VehicleProfile":
        """A profile from autopilot parameters (unknown names ignored, missing ones from ``base``).  Where several
        names map to one field, the one the vehicle flies by decides (:data:`PX4_READ_BACK`: MPC_XY_VEL_MAX, not
        MPC_XY_CRUISE, is the speed limit; MPC_Z_V_AUTO_UP, not its cap, the climb rate)."""
        table = PX4_PARAMETERS if autopilot == "px4" else ARDUPILOT_PARAMETERS
        base = base or cls.for_autopilot(autopilot)
        changes: dict[str, float] = {}
        for name, (fld, factor) in table.items():
            if name in values:
                changes.setdefault(fld, float(values[name]) / factor)
        if autopilot == "px4":
            for fld, name in PX4_READ_BACK.items():
                if name in values:
                    changes[fld] = float(values[name]) / PX4_PARAMETERS[name][1]
        return replace(base, **changes)

    def differences(self, values: Mapping[str, float]) -> list[str]:
        """One line per parameter of :meth:`parameters` whose value in ``values`` differs (or is missing)."""
        out = []
        for name, want in self.parameters().items():
            have = values.get(name)
            if have is None:
                out.append(f"{name}: not reported by the vehicle (the plan assumes {want:g})")
            elif abs(float(have) - want) > PARAMETER_TOLERANCE * max(1.0, abs(want)):
                out.append(f"{name} = {float(have):g} on the vehicle, the plan assumes {want:g}")
        return out

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict[str, Any]:
        """The fields that differ from the default profile (what a scenario file or plan.json stores)."""
        default = VehicleProfile()
        return {k: v for k, v in asdict(self).items() if v is not None and v != getattr(default, k)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "vehicle") -> "VehicleProfile":
        """A profile from a scenario's ``[vehicle]`` table; the fields it leaves out are the defaults of its
        autopilot (:meth:`for_autopilot`)."""
        known = {f.name for f in fields(cls)}
        for key in data:
            if key not in known:
                raise ProfileError(f"{where}.{key}: unknown field (known: {', '.join(sorted(known))})")
        try:
            return cls(**{**AUTOPILOT_DEFAULTS.get(data.get("autopilot", "ardupilot"), {}), **dict(data)})
        except TypeError as exc:  # pragma: no cover - guarded by the key check
            raise ProfileError(f"{where}: {exc}") from None


#: The calibration vehicle of ``ardupilot-sitl/`` (ANGLE_MAX 60 deg, WPNAV_SPEED 20 m/s): the default.
CALIBRATION_VEHICLE = VehicleProfile()
#: The same SITL vehicle with its stock parameters (ANGLE_MAX 30 deg, WPNAV_SPEED 10 m/s): tops out at 10.3 m/s.
STOCK_ARDUCOPTER = VehicleProfile(wpnav_speed_cms=1000.0, angle_max_cdeg=3000.0)
