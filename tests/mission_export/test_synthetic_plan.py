"""The synthetic plans the mission-export tests fly (:func:`ebtas_mav.handmade.synthetic_plan`) are consistent."""
import numpy as np

from ebtas_mav.handmade import synthetic_plan


def test_synthetic_plan_is_consistent():
    plan = synthetic_plan(3, points=6)
    for u in plan.uavs:
        assert u.route[0] == plan.scenario.uav(u.id).start_id and u.route[-1] == plan.scenario.uav(u.id).end_id
        for s, (a, b) in zip(u.segments, zip(u.route[:-1], u.route[1:])):
            assert (s.from_id, s.to_id) == (a, b)
            assert np.allclose(s.waypoints[0], plan.scenario.node_xy(plan.scenario.uav(u.id), a))
            assert np.allclose(s.waypoints[-1], plan.scenario.node_xy(plan.scenario.uav(u.id), b))
            assert np.all(s.speeds <= plan.params.v_max_mps + 1e-9)
        assert u.time_s == sum(s.hover_s + s.duration_s for s in u.segments)
