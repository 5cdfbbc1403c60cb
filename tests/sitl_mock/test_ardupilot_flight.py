"""The mock's ArduPilot flavour flies with the navigation model: its reach times against the recorded ArduCopter
SITL flights, and ArduCopter's progress messages over a real loopback link."""
import time
from pathlib import Path

import pytest

from sitl_mock.probe import M, item
from test_flight_energy import _xy

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared" / "ardupilot-sitl"


@pytest.mark.skipif(not SHARED.is_dir(), reason=f"no calibration flights at {SHARED}")
@pytest.mark.parametrize("name", ["straight-v18", "corner-90deg-v15", "arc-R200-seg50-v14", "speed-steps",
                                  "hold-5s", "zigzag-60m-30deg-v12", "arc-R200-seg25-v14-spline",
                                  "spline-corner-150deg-v16", "spline-speed-steps", "spline-sbend-v12"])
def test_mock_reach_times_match_the_sitl_within_3_percent(name):
    from mission_export.recorded_flights import compare, load_flights
    from sitl_mock.replay import mock_reach_times

    flight = next(f for f in load_flights(SHARED) if f.name == name)
    row = compare(flight, mock_reach_times(flight))
    assert abs(row["worst_pct"]) <= 3.0, row
    # the idealised point mass, kept for comparison, is far kinder than the vehicle on short legs and corners
    if name in ("arc-R200-seg50-v14", "zigzag-60m-30deg-v12"):
        ideal = compare(flight, mock_reach_times(flight, nav_model="point-mass"))
        assert ideal["last_pct"] < -10.0, ideal


def test_progress_messages_are_arducopters(vehicle_and_gcs):
    """STATUSTEXT "Reached command #N" for every reached nav item; MISSION_ITEM_REACHED names the DO item that
    follows a waypoint (ArduCopter 4.5.6's quirk), MISSION_CURRENT the nav item being flown."""
    v, g = vehicle_and_gcs(speedup=100.0)
    hx, hy = _xy(0.0, 0.0)
    a, b = _xy(150.0, 0.0), _xy(150.0, 150.0)
    mission = [item(16, hx, hy, 488.0, frame=0), item(22, z=30.0), item(178, p1=1, p2=10.0),
               item(16, a[0], a[1], 30.0), item(178, p1=1, p2=6.0), item(16, b[0], b[1], 30.0), item(21)]
    assert g.upload(mission) == M.MAV_MISSION_ACCEPTED
    assert g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert g.command(M.MAV_CMD_DO_SET_MODE, 1, 3) == M.MAV_RESULT_ACCEPTED
    assert g.command(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_ACCEPTED
    texts, reached_msgs, currents = [], [], []
    end = time.monotonic() + 30
    while time.monotonic() < end and "Reached command #6" not in texts:
        msg = g.recv({"STATUSTEXT", "MISSION_ITEM_REACHED", "MISSION_CURRENT"}, timeout=1.0)
        if msg is None:
            continue
        if msg.get_type() == "STATUSTEXT":
            texts.append(msg.text)
        elif msg.get_type() == "MISSION_ITEM_REACHED":
            reached_msgs.append(msg.seq)
        elif not currents or currents[-1] != msg.seq:
            currents.append(msg.seq)
    assert [t for t in texts if t.startswith("Reached")] == [f"Reached command #{n}" for n in (1, 3, 5, 6)]
    assert reached_msgs[:3] == [1, 4, 5]      # waypoint 3 is followed by DO item 4: reported as 4
    assert 3 in currents and 5 in currents and 4 not in currents  # DO items are never the current nav item


PX4_SHARED = ROOT.parent / "shared" / "px4-sitl"


@pytest.mark.skipif(not PX4_SHARED.is_dir(), reason=f"no PX4 flights at {PX4_SHARED}")
@pytest.mark.parametrize("name", ["straight-v18--default", "corner-90deg-v15--capable", "speed-steps--default",
                                  "hold-5s--capable", "zigzag-60m-30deg-v12--default", "arc-R200-seg25-v14--capable"])
def test_the_px4_mock_flies_as_px4_did_within_3_percent(name):
    """The mock's PX4 flavour flies the PX4 model (ebtas_mav.vehicle.px4) from the ground, as PX4 1.15.4 SITL
    flew the recorded missions with the recorded parameters."""
    from mission_export.recorded_flights import compare, load_px4_flights
    from sitl_mock.replay import mock_px4_reach_times

    flight = next(f for f in load_px4_flights(PX4_SHARED) if f.name == name)
    row = compare(flight, mock_px4_reach_times(flight))
    assert abs(row["worst_pct"]) <= 3.0, row
