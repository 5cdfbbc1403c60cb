"""ENU <-> WGS84 (mission_export.geodesy): round trip and values known independently of pymap3d."""
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ebtas_mav.scenario import Origin
from ebtas_mav.geodesy import (enu_to_geodetic, geodetic_to_enu, geodetic_to_horizontal,
                                    horizontal_to_geodetic)

WGS84_A = 6378137.0
WGS84_F = 1 / 298.257223563
WGS84_E2 = WGS84_F * (2 - WGS84_F)


@settings(max_examples=40, deadline=None)
@given(lat=st.floats(-80, 80), lon=st.floats(-179, 179), alt=st.floats(-100, 4000), seed=st.integers(0, 2**16))
def test_round_trip_within_a_millimetre_over_a_10_km_box(lat, lon, alt, seed):
    origin = Origin(lat, lon, alt)
    rng = np.random.default_rng(seed)
    enu = rng.uniform([-5000, -5000, -50], [5000, 5000, 500], size=(200, 3))
    la, lo, h = enu_to_geodetic(enu[:, 0], enu[:, 1], enu[:, 2], origin)
    e, n, u = geodetic_to_enu(la, lo, h, origin)
    assert np.max(np.abs(np.column_stack([e, n, u]) - enu)) < 1e-3
    la2, lo2 = horizontal_to_geodetic(enu[:, :2], origin)
    assert np.max(np.abs(geodetic_to_horizontal(la2, lo2, origin) - enu[:, :2])) < 1e-3


def test_equator_values_match_the_ellipsoid_radii():
    """At (0, 0): 1 km east is atan(1000 / a) of longitude; 1 km north is 1000 / M of latitude with the
    meridian radius M = a (1 - e^2) (to first order; the error is far below a micrometre of arc here)."""
    origin = Origin(0.0, 0.0, 0.0)
    lat, lon, _ = enu_to_geodetic(1000.0, 0.0, 0.0, origin)
    assert abs(float(lat)) < 1e-12
    assert math.isclose(float(lon), math.degrees(math.atan(1000.0 / WGS84_A)), rel_tol=1e-9)
    lat, lon, _ = enu_to_geodetic(0.0, 100.0, 0.0, origin)
    assert math.isclose(float(lat), math.degrees(100.0 / (WGS84_A * (1 - WGS84_E2))), rel_tol=1e-6)
    assert abs(float(lon)) < 1e-12


def test_tangent_plane_rises_above_the_ground_with_distance():
    """A point 2 km away on the tangent plane is d^2 / (2 R) higher above the ellipsoid (curvature)."""
    origin = Origin(47.397742, 8.545594, 488.0)
    _, _, alt = enu_to_geodetic(0.0, 2000.0, 0.0, origin)
    assert math.isclose(float(alt) - 488.0, 2000.0 ** 2 / (2 * 6.37e6), rel_tol=0.02)
