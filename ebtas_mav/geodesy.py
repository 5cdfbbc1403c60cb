"""Local east/north/up metres around the scenario origin <-> WGS84 geodetic coordinates (MODEL.md, "Geometry").

A thin layer over :mod:`pymap3d` (``enu2geodetic`` / ``geodetic2enu`` on the WGS84 ellipsoid), never a flat-earth
formula.  The origin is the scenario's :class:`~ebtas_mav.scenario.Origin` (lat, lon in degrees, ``alt_m`` the
ground altitude AMSL); ``up = 0`` is the tangent plane through the origin at ground level.  All functions are
vectorised: numpy arrays (or scalars) in, arrays of the same shape out.
"""
from __future__ import annotations

from typing import Protocol

import numpy as np
import pymap3d

WGS84 = pymap3d.Ellipsoid.from_name("wgs84")


class OriginLike(Protocol):
    lat: float
    lon: float
    alt_m: float


def enu_to_geodetic(east_m, north_m, up_m, origin: OriginLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """East/north/up [m] around ``origin`` -> (lat [deg], lon [deg], altitude above the ellipsoid [m]).

    The altitude is the origin's ``alt_m`` plus the height above the origin's tangent plane, so a point with
    ``up = 0`` far from the origin lies slightly above ``alt_m`` (earth curvature: about 0.3 m at 2 km).
    """
    lat, lon, alt = pymap3d.enu2geodetic(np.asarray(east_m, float), np.asarray(north_m, float),
                                         np.asarray(up_m, float), origin.lat, origin.lon, origin.alt_m,
                                         ell=WGS84, deg=True)
    return np.asarray(lat, float), np.asarray(lon, float), np.asarray(alt, float)


def geodetic_to_enu(lat_deg, lon_deg, alt_m, origin: OriginLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lat [deg], lon [deg], altitude [m]) -> east/north/up [m] around ``origin``; the inverse of
    :func:`enu_to_geodetic`."""
    e, n, u = pymap3d.geodetic2enu(np.asarray(lat_deg, float), np.asarray(lon_deg, float), np.asarray(alt_m, float),
                                   origin.lat, origin.lon, origin.alt_m, ell=WGS84, deg=True)
    return np.asarray(e, float), np.asarray(n, float), np.asarray(u, float)


def horizontal_to_geodetic(xy_m: np.ndarray, origin: OriginLike) -> tuple[np.ndarray, np.ndarray]:
    """Planning positions (k, 2) east/north [m] at ground level -> (lat, lon) [deg] each of shape (k,)."""
    xy = np.asarray(xy_m, float).reshape(-1, 2)
    lat, lon, _ = enu_to_geodetic(xy[:, 0], xy[:, 1], np.zeros(len(xy)), origin)
    return lat.reshape(-1), lon.reshape(-1)


def geodetic_to_horizontal(lat_deg, lon_deg, origin: OriginLike) -> np.ndarray:
    """(lat, lon) [deg] -> east/north (k, 2) [m], taking each point on the ground (the point of the origin's
    tangent plane ``up = 0`` with that latitude and longitude), the inverse of :func:`horizontal_to_geodetic`.

    A point's geodetic altitude on the tangent plane depends on its position, so this solves for it: one
    refinement of the altitude (``alt = origin alt - up``) brings the round trip below a micrometre over 10 km.
    """
    lat = np.asarray(lat_deg, float).reshape(-1)
    lon = np.asarray(lon_deg, float).reshape(-1)
    alt = np.full(lat.shape, float(origin.alt_m))
    for _ in range(3):
        e, n, u = geodetic_to_enu(lat, lon, alt, origin)
        alt = alt - u
    return np.column_stack([e.reshape(-1), n.reshape(-1)])
