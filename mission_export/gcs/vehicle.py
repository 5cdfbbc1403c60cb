"""One vehicle as the ground station flies it (MAVSDK's ``System`` with its plugins): a
:class:`~mission_export.gcs.connection.Connection` and the microservices over it — :attr:`VehicleLink.mission`,
:attr:`VehicleLink.fence`, :attr:`VehicleLink.commands` (parameters: :class:`~mission_export.gcs.params.ParamClient`
on the link).

The flight needs one surface from either client (:mod:`mission_export.gcs.flight`; the MAVSDK client has the
same): ``wait_heartbeat``, ``set_message_interval``, ``upload_mission``, ``verify_mission``, ``upload_fence``,
``verify_fence``, ``start_mission``, ``seconds_since_last_message``, ``messages_received``.  Use as a context
manager::

    with VehicleLink("udp://127.0.0.1:14540", name="a", on_message=[recorder]) as link:
        link.wait_heartbeat()
        link.upload_mission(items)
        link.verify_mission(items)
        link.start_mission()
"""
from __future__ import annotations

from typing import Any, Sequence

from .commands import CommandClient
from .connection import Connection
from .fence import FenceClient
from .mission import MissionClient, MissionItemLike, WireItem


class VehicleLink(Connection):
    """A connection to one vehicle with its mission, fence and command services (see the module docstring)."""

    def __init__(self, address: str, name: str = "", **kwargs: Any):
        super().__init__(address, name, **kwargs)
        self.mission = MissionClient(self)
        self.fence = FenceClient(self.mission)
        self.commands = CommandClient(self)

    def __enter__(self) -> "VehicleLink":
        return self

    # the flight's surface (shared with the MAVSDK client)
    def upload_mission(self, items: Sequence[MissionItemLike], **kwargs: Any) -> bool:
        return self.mission.upload(items, **kwargs)

    def download_mission(self, **kwargs: Any) -> list[WireItem]:
        return self.mission.download(**kwargs)

    def verify_mission(self, items: Sequence[MissionItemLike], skip_home: bool | None = None) -> list[WireItem]:
        return self.mission.verify(items, skip_home)

    def upload_fence(self, exclusion_polygons, **kwargs: Any) -> bool:
        return self.fence.upload(exclusion_polygons, **kwargs)

    def verify_fence(self, exclusion_polygons) -> list[WireItem]:
        return self.fence.verify(exclusion_polygons)

    def set_message_interval(self, message_id: int, interval_s: float) -> None:
        self.commands.set_message_interval(message_id, interval_s)

    def start_mission(self) -> None:
        self.commands.start_mission()
