"""report.png draws what the report's tables compare with: for a plan with flyable figures, the predicted track
and the flyable energy, not the idealised plan."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from ebtas_mav.handmade import synthetic_plan
from mission_export.flyable import attach_flyable
from mission_export.report import FlightReport, Tolerances, plot_report, uav_report


def drawn_lines(plan, monkeypatch, tmp_path):
    """The (map, energy) axes' lines of report.png, caught before the figure is closed."""
    import matplotlib.figure

    caught = {}
    save = matplotlib.figure.Figure.savefig

    def catch(fig, *args, **kwargs):
        caught["axes"] = fig.axes
        return save(fig, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", catch)
    report = FlightReport(plan.strategy, [uav_report(plan, u, None, Tolerances(), status="not flown")
                                          for u in plan.uavs], Tolerances())
    plot_report(plan, {}, report, tmp_path / "report.png")
    ax_map, ax_e = caught["axes"][:2]
    return ({l.get_label(): l for l in ax_map.get_lines()}, {l.get_label(): l for l in ax_e.get_lines()})


@pytest.fixture(scope="module")
def plans():
    plan = synthetic_plan(11, points=5, uavs=2, waits=False)
    return plan, attach_flyable(plan)


def test_the_energy_panel_draws_the_flyable_figures_it_compares_with(plans, monkeypatch, tmp_path):
    ideal, flyable = plans
    _, energy = drawn_lines(flyable, monkeypatch, tmp_path)
    for u, fu in zip(flyable.uavs, flyable.flyable.uavs):
        line = energy[f"UAV {u.id} planned (flyable)"]
        t, e = line.get_xdata(), line.get_ydata()
        # a real vehicle's flight is compared on its propulsion energy: the flyable legs' less transmission and
        # computing (all flight in this synthetic plan), over the flyable time
        other = sum(s.energy_j - s.energy_breakdown_j.get("flight", s.energy_j) - s.energy_breakdown_j.get("hover", 0)
                    for s in u.segments)
        assert e[-1] * 1e3 == pytest.approx(fu.energy_j - other, rel=5e-3)
        assert t[-1] == pytest.approx(fu.time_s, abs=0.15)
        assert abs(t[-1] - u.time_s) > 1.0                      # not the idealised plan's time
    _, energy0 = drawn_lines(ideal, monkeypatch, tmp_path)
    assert f"UAV {ideal.uavs[0].id} planned (idealised)" in energy0


def test_the_map_draws_the_predicted_track_beside_the_planned_path(plans, monkeypatch, tmp_path):
    _, flyable = plans
    lines, _ = drawn_lines(flyable, monkeypatch, tmp_path)
    predicted = [l for k, l in lines.items() if "predicted" in k]
    assert predicted
    u = flyable.uavs[0]
    start = np.asarray(flyable.scenario.uav(u.id).start, float)
    xy = np.column_stack([predicted[0].get_xdata(), predicted[0].get_ydata()])
    assert np.linalg.norm(xy[0] - start) < 1.0                  # the first UAV's flight, from its start point
    assert np.linalg.norm(xy[-1] - np.asarray(flyable.scenario.uav(u.id).end, float)) < 1.0
