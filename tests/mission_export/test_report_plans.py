"""The hand-made plans (ebtas_mav.handmade) are consistent: every leg at the reference speed, sI to sF."""
from __future__ import annotations

import numpy as np

from ebtas_mav.handmade import straight_plan
from ebtas_mav.physics.propulsion import reference_speed


def test_straight_plan_is_consistent():
    plan = straight_plan()
    v = reference_speed(plan.params)
    for u in plan.uavs:
        assert u.segments[0].from_id == "sI" and u.segments[-1].to_id == "sF"
        for s in u.segments:
            assert np.allclose(s.speeds, v)
            assert s.distance_m == np.linalg.norm(s.waypoints[-1] - s.waypoints[0])
        np.testing.assert_allclose(u.time_s * v, u.distance_m)
