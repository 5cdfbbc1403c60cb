"""MAVSDK 4.x (an independent C++ MAVLink implementation) against the mock fleet over UDP loopback."""
import asyncio
import math
import time

import pytest

import mavsdk  # noqa: E402
from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402

from sitl_mock import MockFleet  # noqa: E402

LAT, LON = 473977420, 85455940


def mission(ardupilot: bool, shift: int):
    items = []
    if ardupilot:  # item 0 is home on ArduPilot
        items.append(MissionItem(0, 0, 16, 1, 1, 0, 0, 0, 0, LAT, LON, 488.0, 0))
    rows = [(22, LAT, LON, 15.0), (178, 0, 0, 0.0), (16, LAT + 4000 + shift, LON, 15.0),
            (16, LAT + 4000 + shift, LON + 6000, 15.0), (21, LAT + 4000 + shift, LON + 6000, 0.0)]
    for command, x, y, z in rows:
        p2 = 12.0 if command == 178 else 0.0
        frame = 2 if command == 178 else 3
        items.append(MissionItem(len(items), frame, command, int(not items), 1, 1.0 if command == 178 else 0.0, p2,
                                 0, math.nan, x, y, z, 0))
    return items


def fields(it):
    return (it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1, it.param2, it.param3,
            "nan" if math.isnan(it.param4) else it.param4, it.x, it.y, it.z, it.mission_type)


def stored(it, ardupilot: bool):
    """The fields a download returns: as sent (PX4 flavour), or as ArduCopter 4.5.6 stores them (measured,
    ../shared/ardupilot-sitl/README.md): DO_CHANGE_SPEED in frame 0 without position, params 1-3 only; take-off
    and waypoints param 1 only; NAV_LAND param 4 = 1."""
    f = list(fields(it))
    if ardupilot and it.seq > 0:
        keep = {178: (1, 2, 3), 22: (1,), 16: (1,), 21: (1,)}[it.command]
        for i in range(1, 5):
            if i not in keep:
                f[4 + i] = 0.0
        if it.command == 178:
            f[1], f[9], f[10], f[11] = 0, 0, 0, 0.0
        if it.command == 21:
            f[8] = 1.0
    return tuple(f)


async def fly_with_mavsdk(addresses, ardupilot: bool):
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as sdk:
        for address in addresses:
            _, host, port = address.split(":")
            await sdk.add_any_connection(f"udpout://{host}:{port}")
        end = time.monotonic() + 15
        while await sdk.system_count() < len(addresses) and time.monotonic() < end:
            await asyncio.sleep(0.1)
        systems = await sdk.get_systems()
        ids = sorted([await s.get_system_id() for s in systems])
        assert ids == list(range(1, len(addresses) + 1))
        want = Autopilot.ARDUPILOT if ardupilot else Autopilot.PX4
        for s in systems:  # MAVSDK picks its mode encoding from the heartbeat's autopilot field
            while await s.autopilot_type() != want and time.monotonic() < end:
                await asyncio.sleep(0.05)
            assert await s.autopilot_type() == want
        flights = {}
        for s in systems:
            sid = await s.get_system_id()
            mr, action, tel = MissionRawAsync(s), ActionAsync(s), TelemetryAsync(s)
            items = mission(ardupilot, shift=sid * 1000)
            await mr.upload_mission(items)
            downloaded = await mr.download_mission()
            assert [fields(i) for i in downloaded] == [stored(i, ardupilot) for i in items]
            seen = []

            async def progress(mr=mr, seen=seen):
                async for p in mr.subscribe_mission_progress():
                    seen.append((p.current, p.total))
                    if p.total and p.current >= p.total:
                        return p
            watcher = asyncio.ensure_future(progress())
            await asyncio.sleep(0.2)
            await action.arm()
            await mr.start_mission()
            flights[sid] = (watcher, tel, len(items), seen)
        for sid, (watcher, tel, total, seen) in flights.items():
            done = await asyncio.wait_for(watcher, timeout=60)
            assert done.total == total and done.current == total       # every item reached
            currents = [c for c, _ in seen]
            assert currents == sorted(currents)
            async for pos in tel.subscribe_position():
                assert pos.latitude_deg == pytest.approx((LAT + 4000 + sid * 1000) / 1e7, abs=2e-6)
                assert pos.longitude_deg == pytest.approx((LON + 6000) / 1e7, abs=2e-6)
                assert pos.relative_altitude_m == pytest.approx(0.0, abs=0.05)
                break
            async for battery in tel.subscribe_battery():
                assert 0 < battery.remaining_percent < 100
                break


def test_mavsdk_discovers_uploads_downloads_and_flies_each_vehicle():
    with MockFleet(n=2, base_port=0, speedup=100.0) as fleet:
        asyncio.run(fly_with_mavsdk(fleet.addresses, ardupilot=True))
        for v in fleet.vehicles:
            assert v.reached == [1, 3, 4, 5]  # every nav item (the DO item at 2 is applied, not flown to)
            assert not v.armed and v.landed


def test_mavsdk_px4_flavour():
    with MockFleet(n=1, base_port=0, speedup=100.0, autopilot="px4") as fleet:
        asyncio.run(fly_with_mavsdk(fleet.addresses, ardupilot=False))
        assert fleet.vehicles[0].reached == [0, 2, 3, 4]  # every nav item, item 0 too on PX4
