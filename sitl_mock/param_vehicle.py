"""The smallest vehicle a ground station can talk to: the mock's parameter service (:mod:`.param_service`) behind
the mock's own UDP link (:mod:`.link`, with its fault injector) and a heartbeat, in a thread of its own.  For
checking a client's parameter protocol without a whole mock vehicle (the tests of both)."""
from __future__ import annotations

import threading
import time

from ebtas_mav.vehicle import VehicleProfile

from ._mavlink import mavlink as M
from .faults import FaultConfig
from .link import Link
from .param_service import ParamService

#: How often it beats [s] (ArduCopter: 1 Hz; faster, so that a client finds it at once).
HEARTBEAT_INTERVAL_S = 0.3


class ParamOnlyVehicle:
    """Serves the parameters of ``profile`` as system ``system_id`` on 127.0.0.1 (:attr:`address`), with the
    heartbeat of the profile's autopilot (ArduPilot or PX4: a client names the parameters by it).

    ``loss``: the link drops that share of datagrams both ways (seeded by ``seed``); ``serve=False``: it counts
    the PARAM_ requests (:attr:`requests`) but answers none (a vehicle that never answers).
    """

    def __init__(self, profile: VehicleProfile = VehicleProfile(), system_id: int = 9, loss: float = 0.0,
                 serve: bool = True, seed: int = 3):
        self.link = Link(system_id, "127.0.0.1", 0, faults=FaultConfig(loss=loss, seed=seed))
        self.service = ParamService(self._send, profile, extra={"SYSID_THISMAV": system_id})
        self.serve = serve
        self.requests = 0
        self._autopilot = M.MAV_AUTOPILOT_PX4 if profile.autopilot == "px4" else M.MAV_AUTOPILOT_ARDUPILOTMEGA
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"param-vehicle-{system_id}", daemon=True)
        self._thread.start()

    @property
    def address(self) -> str:
        return f"udp:127.0.0.1:{self.link.port}"

    def _send(self, msg) -> None:
        self.link.send(msg, time.monotonic(), 0.0)

    def _run(self) -> None:
        beat = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now - beat > HEARTBEAT_INTERVAL_S:
                self._send(M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, self._autopilot, 0, 0, 3, 3))
                beat = now
            for msg in self.link.receive(0.02, now, 0.0):
                if msg.get_type().startswith("PARAM_"):
                    self.requests += 1
                    if self.serve:
                        self.service.handle(msg)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.link.close()
