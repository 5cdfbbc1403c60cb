"""The geofence over the mission protocol (``mission_type`` = ``MAV_MISSION_TYPE_FENCE``): the no-fly zones as
exclusion polygons, one ``MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION`` (5002) item per vertex, param1 the polygon's
vertex count, lat/lon in x/y (:func:`fence_items`); :meth:`FenceClient.upload` uploads it and
:meth:`FenceClient.verify` reads it back and compares every field.
"""
from __future__ import annotations

from typing import Any, Sequence

from ebtas_mav.vehicle.items import MissionFields

from .connection import mavlink, result_name
from .mission import MissionClient, MissionUploadError, WireItem, decode_xy


class FenceClient:
    """The fence list of one vehicle, over its :class:`~mission_export.gcs.mission.MissionClient`."""

    def __init__(self, mission: MissionClient):
        self.mission = mission

    def upload(self, exclusion_polygons: Sequence[Sequence[tuple[float, float]]], **kwargs: Any) -> bool:
        """Upload exclusion polygons ``[[(lat, lon), ...], ...]`` as the vehicle's fence list (:func:`fence_items`,
        ``MAV_MISSION_TYPE_FENCE``); arguments and result as :meth:`upload_mission`.  No polygon clears it."""
        return self.mission.upload(fence_items(exclusion_polygons), mission_type=mavlink.MAV_MISSION_TYPE_FENCE,
                                   **kwargs)

    def download(self, **kwargs: Any) -> list[WireItem]:
        """The vehicle's fence list (:meth:`download_mission` with ``MAV_MISSION_TYPE_FENCE``)."""
        return self.mission.download(mission_type=mavlink.MAV_MISSION_TYPE_FENCE, **kwargs)

    def verify(self, exclusion_polygons: Sequence[Sequence[tuple[float, float]]]) -> list[WireItem]:
        """Download the fence and compare every field of every item with what :func:`fence_items` sends; raise
        :class:`MissionUploadError` naming the vehicle, the item and the fields on any difference."""
        ours = [WireItem.from_item(it) for it in fence_items(exclusion_polygons)]
        theirs = self.download()
        if len(theirs) != len(ours):
            raise MissionUploadError(f"vehicle {self.mission.conn.name}: holds {len(theirs)} fence items, uploaded {len(ours)}")
        for a, b in zip(ours, theirs):
            diff = a.differences(b)
            if diff:
                raise MissionUploadError(f"vehicle {self.mission.conn.name}: fence item {a.seq} "
                                         f"({result_name('MAV_CMD', a.command)}) differs after upload: "
                                         f"{'; '.join(diff)}")
        return theirs


#: MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: a vertex of an exclusion polygon (param1 = vertex count).
FENCE_POLYGON_VERTEX_EXCLUSION = 5002


def fence_items(exclusion_polygons: Sequence[Sequence[tuple[float, float]]]) -> list[MissionFields]:
    """The fence list for exclusion polygons ``[[(lat, lon), ...], ...]`` (e.g.
    :func:`mission_export.qgc_plan.no_fly_fence_polygons`): every vertex in order, an exclusion vertex
    (``FENCE_POLYGON_VERTEX_EXCLUSION``, frame GLOBAL, lat/lon in degrees) with param1 = its polygon's count."""
    items: list[MissionFields] = []
    for k, poly in enumerate(exclusion_polygons):
        pts = list(poly)
        if len(pts) >= 2 and tuple(pts[0]) == tuple(pts[-1]):
            pts = pts[:-1]
        if len(pts) < 3:
            raise ValueError(f"fence polygon {k} has {len(pts)} vertices; at least 3 are needed")
        for lat, lon in pts:
            items.append(MissionFields(seq=len(items), frame=mavlink.MAV_FRAME_GLOBAL,
                                       command=FENCE_POLYGON_VERTEX_EXCLUSION, current=0, autocontinue=1,
                                       param1=float(len(pts)), param2=0.0, param3=0.0, param4=0.0, x=float(lat),
                                       y=float(lon), z=0.0))
    return items


def fence_polygons_from_items(items: Sequence[WireItem]) -> list[list[tuple[float, float]]]:
    """Exclusion polygons ``[[(lat, lon), ...], ...]`` from a downloaded fence list (the inverse of
    :func:`fence_items`, at the wire's 1e-7 degree resolution); other fence items are skipped."""
    polygons: list[list[tuple[float, float]]] = []
    left = 0
    for it in items:
        if it.command != FENCE_POLYGON_VERTEX_EXCLUSION:
            continue
        if left == 0:
            polygons.append([])
            left = int(it.param1)
        polygons[-1].append((decode_xy(it.frame, it.x), decode_xy(it.frame, it.y)))
        left -= 1
    return polygons


