"""Configuration of one mock vehicle."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from ebtas_mav.params import SystemParams
from ebtas_mav.scenario import Scenario

if TYPE_CHECKING:  # pragma: no cover
    from ebtas_mav.vehicle import VehicleProfile

#: Home without a scenario: the PX4/ArduPilot SITL default location (Zurich), ground altitude AMSL [m].
DEFAULT_HOME = (47.397742, 8.545594, 488.0)


@dataclass(frozen=True)
class VehicleConfig:
    """Everything one :class:`~sitl_mock.vehicle.MockVehicle` needs.

    Link: ``transport`` ``"udp"`` (bind ``host:port``, answer the last sender, also push to ``gcs`` if set) or
    ``"tcp"`` (server).  ``port=0`` picks a free port (see ``MockVehicle.address``).
    Flavour: ``autopilot`` ``"ardupilot"`` (item 0 is home and is not flown, ArduCopter mode numbers) or ``"px4"``
    (every item is flown, PX4 main/sub modes).
    Time: ``speedup`` simulated seconds per wall-clock second; the simulation step is ``dt_s`` simulated seconds,
    so the flight is the same at any speed-up.  Telemetry rates are per wall-clock second.
    World: with a ``scenario`` the vehicle is UAV ``uav_id`` (default: ``scenario.uavs[(system_id - 1) % N]``),
    parked at its start point, home = the scenario origin shifted there, and it simulates the data; without one,
    home is ``home`` (lat, lon, ground AMSL) and there is no data model.
    Faults (``loss``, ``latency_s``, ``duplicate``, ``link_cut`` in simulated seconds since boot, ``seed``) act on
    the link both ways; with ``signing_key`` (32 bytes) unsigned or wrongly signed input is rejected.
    """

    system_id: int = 1
    port: int = 14550
    host: str = "127.0.0.1"
    transport: str = "udp"
    autopilot: str = "ardupilot"
    speedup: float = 1.0
    scenario: Scenario | None = None
    uav_id: str | None = None
    home: tuple[float, float, float] | None = None
    gcs: tuple[str, int] | None = None
    # faults and security
    loss: float = 0.0
    latency_s: float = 0.0
    duplicate: float = 0.0
    link_cut: tuple[float, float] | None = None
    signing_key: bytes | None = None
    seed: int = 0
    # telemetry [Hz of wall-clock time]
    telemetry_hz: float = 10.0        #: position, attitude, VFR_HUD
    status_hz: float = 4.0            #: SYS_STATUS, BATTERY_STATUS, GPS_RAW_INT, EXTENDED_SYS_STATE, MISSION_CURRENT
    named_value_hz: float = 2.0       #: the NAMED_VALUE_FLOAT groups (energy and data)
    heartbeat_hz: float = 1.0
    # flight: the limits are the vehicle profile's (``profile``); commanded speeds are capped at params.v_max_mps
    takeoff_alt_m: float = 10.0       #: PX4 TAKEOFF mode / NAV_TAKEOFF without an altitude
    dt_s: float = 0.05
    # battery
    battery_capacity_j: float | None = None  #: usable capacity [J]; None: the profile's battery_wh
    battery_voltage_v: float = 22.2
    # mission protocol, vehicle side: re-request after the spec's timeouts; an upload is abandoned after
    # mission_retries silent re-requests in a row (32 x 0.25 s = 8 s, ArduCopter's upload timeout, so that a
    # ground station the machine keeps waiting for a while is still served)
    mission_first_timeout_s: float = 1.5
    mission_item_timeout_s: float = 0.25
    mission_retries: int = 32
    # real-autopilot behaviours of the ArduPilot flavour (ArduCopter 4.5.6, ../shared/ardupilot-sitl/README.md)
    #: MISSION_COUNT is answered MAV_MISSION_NO_SPACE until this many simulated seconds after boot (0: never)
    mission_refuse_until_s: float = 0.0
    #: ARM is answered MAV_RESULT_FAILED with a STATUSTEXT "Arm: ..." until this many simulated seconds after boot,
    #: as ArduCopter does while its pre-arm checks still fail (0: never)
    arm_refuse_until_s: float = 0.0
    #: a change to AUTO is answered MAV_RESULT_FAILED with "Mode change to AUTO failed: requires position" until
    #: this many simulated seconds after boot, as ArduCopter does after arming in STABILIZE before its EKF has a
    #: position (0: never)
    auto_refuse_until_s: float = 0.0
    #: how the vehicle flies: "ardupilot" (the navigation model of its autopilot, ebtas_mav.vehicle.models:
    #: fitted to ArduCopter 4.5.6, or to PX4 1.15.4 in the PX4 flavour) or "point-mass" (the idealised
    #: kinematics of sitl_mock.kinematics, for comparison)
    nav_model: str = "ardupilot"
    #: the vehicle profile: its limits, parameters and battery (default: the scenario's, else the default vehicle
    #: of the autopilot flavour: the calibration vehicle, or PX4's defaults); the "point-mass" model takes its
    #: acceleration, climb and descent rates, radius and cruise speed
    profile: "VehicleProfile | None" = None
    params: SystemParams | None = None  #: default: the scenario's, else SystemParams()

    def __post_init__(self) -> None:
        if not 1 <= self.system_id <= 254:
            raise ValueError(f"system_id: 1..254, got {self.system_id!r}")
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port: 0..65535, got {self.port!r}")
        if self.transport not in ("udp", "tcp"):
            raise ValueError(f"transport: 'udp' or 'tcp', got {self.transport!r}")
        if self.autopilot not in ("ardupilot", "px4"):
            raise ValueError(f"autopilot: 'ardupilot' or 'px4', got {self.autopilot!r}")
        if not self.speedup > 0:
            raise ValueError(f"speedup: must be > 0, got {self.speedup!r}")
        for name in ("telemetry_hz", "status_hz", "named_value_hz", "heartbeat_hz"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)!r}")
        if self.nav_model not in ("ardupilot", "point-mass"):
            raise ValueError(f"nav_model: 'ardupilot' or 'point-mass', got {self.nav_model!r}")
        if not self.mission_refuse_until_s >= 0:
            raise ValueError(f"mission_refuse_until_s: must be >= 0, got {self.mission_refuse_until_s!r}")
        for name in ("arm_refuse_until_s", "auto_refuse_until_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)!r}")
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ValueError(f"signing_key: MAVLink 2 keys are 32 bytes, got {len(self.signing_key)}")

    @property
    def system_params(self) -> SystemParams:
        if self.params is not None:
            return self.params
        if self.scenario is not None:
            return self.scenario.params
        return SystemParams()
