"""MAVSDK 4.x imports our files with the same items (an independent parser).

``MissionRaw.import_*`` needs a connected system, so an autopilot-side MAVSDK instance (``MissionRawServer``)
is the peer on loopback UDP: two ``Mavsdk`` instances in this process, one AUTOPILOT, one GROUND_STATION.
"""
import socket

import numpy as np
import pytest

from mission_export.export import build_missions, export_plan

from ebtas_mav.handmade import synthetic_plan

import mavsdk  # noqa: E402


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def mission_raw():
    from mavsdk import ComponentType
    from mavsdk.mavsdk import Configuration, Mavsdk
    from mavsdk.plugins.mission_raw import MissionRaw
    from mavsdk.plugins.mission_raw_server import MissionRawServer

    port = _free_udp_port()
    autopilot = Mavsdk(Configuration.create_with_component_type(ComponentType.AUTOPILOT))
    server = MissionRawServer(autopilot.server_component())
    gcs = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    gcs.add_any_connection(f"udpin://127.0.0.1:{port}")
    autopilot.add_any_connection(f"udpout://127.0.0.1:{port}")
    system = gcs.first_autopilot(10)
    plugin = MissionRaw(system)
    yield plugin
    for obj in (plugin, server, gcs, autopilot):
        destroy = getattr(obj, "destroy", None)
        if destroy:
            destroy()


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    plan = synthetic_plan(41, points=8, uavs=2)
    out = tmp_path_factory.mktemp("mavsdk")
    export_plan(plan, out, formats=("waypoints", "plan"))
    return build_missions(plan), out


def _assert_same(mavsdk_items, ours):
    assert len(mavsdk_items) == len(ours)
    for theirs, it in zip(mavsdk_items, ours):
        assert (theirs.frame, theirs.command, theirs.autocontinue) == (it.frame, it.command, it.autocontinue)
        assert abs(theirs.x - round(it.x * 1e7)) <= 1 and abs(theirs.y - round(it.y * 1e7)) <= 1
        assert np.allclose([theirs.param1, theirs.param2, theirs.param3, theirs.param4, theirs.z],
                           [it.param1, it.param2, it.param3, it.param4, it.z], rtol=1e-6, atol=1e-5)


def test_mavsdk_imports_the_waypoints_files(mission_raw, exported):
    missions, out = exported
    for uav_id, m in missions.items():
        data = mission_raw.import_mission_planner_mission(str(out / f"uav-{uav_id}.waypoints"))
        _assert_same(data.mission_items, m.items)  # home included, as seq 0
        assert [i.seq for i in data.mission_items] == list(range(len(m.items)))


def test_mavsdk_imports_the_plan_files_with_fence_and_rally(mission_raw, exported):
    missions, out = exported
    for uav_id, m in missions.items():
        data = mission_raw.import_qgroundcontrol_mission(str(out / f"uav-{uav_id}.plan"))
        _assert_same(data.mission_items, m.items[1:])  # a .plan keeps home out of the items
        assert len(data.geofence_items) == 4 and len(data.rally_items) == 1
