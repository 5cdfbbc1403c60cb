import os

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
from sitl_mock import MockVehicle, VehicleConfig  # noqa: E402
from sitl_mock.probe import Gcs  # noqa: E402


@pytest.fixture
def vehicle_and_gcs():
    """Factory: a started vehicle on a free loopback port and a pymavlink GCS that has seen its heartbeat."""
    made = []

    def make(gcs_key=None, **config):
        config.setdefault("port", 0)
        v = MockVehicle(VehicleConfig(**config)).start()
        g = Gcs(v.address, signing_key=gcs_key)
        made.append((v, g))
        assert g.wait_heartbeat(timeout=5) is not None, "no heartbeat from the vehicle"
        return v, g

    yield make
    for v, g in made:
        g.close()
        v.stop()
    for v, _ in made:
        assert v.error is None and v.handler_errors == [], (v.error, v.handler_errors)
