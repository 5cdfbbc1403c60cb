"""A mock MAVLink vehicle for the EBTAS flight plans.

It behaves like an ArduPilot (or PX4) SITL vehicle to any MAVLink client: heartbeat, mission protocol,
commands, a point-mass flight, telemetry; plus the project's accounting: propulsion energy from eq. 7 and the
data of the patrol (capture, on-board computing, offloading at the eq. 3 rate), streamed as NAMED_VALUE_FLOATs
(names in :data:`NAMED_VALUES`).  It imports pymavlink, numpy, pymap3d and ``ebtas_mav``'s light modules only.

    from sitl_mock import MockFleet
    with MockFleet(n=2, base_port=14550, speedup=50) as fleet:
        print(fleet.addresses)
"""
from .config import DEFAULT_HOME, VehicleConfig
from .energy import NAMED_VALUES
from .fleet import MockFleet
from .vehicle import MockVehicle

__all__ = ["DEFAULT_HOME", "MockFleet", "MockVehicle", "NAMED_VALUES", "VehicleConfig"]
