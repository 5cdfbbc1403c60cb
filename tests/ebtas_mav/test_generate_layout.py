"""The presets' GBS layouts: named spacings, the calibration target the ``paper`` layout was chosen by, the
paper's tables as transcribed, and ``ebtas scenario new --layout``."""
import numpy as np
import pytest

from ebtas_mav.cli import main
from ebtas_mav.errors import ScenarioError
from ebtas_mav.generate import (DEFAULT_LAYOUT, LAYOUTS, PAPER_TABLE_I, PAPER_TABLE_II, PAPER_TABLES, PRESETS,
                                honeycomb, layout_spacing, preset_scenario, random_scenario)
from ebtas_mav.scenario import load_scenario


def test_named_layouts_and_override():
    assert DEFAULT_LAYOUT == "paper" and LAYOUTS["dense"] == 500.0
    assert layout_spacing() == LAYOUTS["paper"] == layout_spacing("paper")
    assert layout_spacing("dense") == 500.0
    assert layout_spacing("dense", 730.0) == 730.0
    with pytest.raises(ScenarioError, match="unknown GBS layout 'sparse'.*paper, dense"):
        layout_spacing("sparse")


@pytest.mark.parametrize("name", list(PRESETS))
def test_layout_changes_the_gbss_only(name):
    paper, dense = preset_scenario(name), preset_scenario(name, layout="dense")
    assert paper.cruise_points == dense.cruise_points and paper.uavs == dense.uavs
    np.testing.assert_array_equal(paper.gbs_xy, honeycomb(2000.0, LAYOUTS["paper"]))
    np.testing.assert_array_equal(dense.gbs_xy, honeycomb(2000.0, 500.0))
    assert len(dense.gbs) == 23 and 3 <= len(paper.gbs) < len(dense.gbs)


def test_paper_layout_puts_some_points_where_the_data_binds():
    """The point of the calibrated layout: some cruise points are far from every GBS (a straight leg at full
    speed cannot process their data), while in the dense layout every point is within ~290 m of one."""
    from ebtas_mav.physics.channel import best_gbs_rate

    for layout, lo, hi in (("dense", 290.0 ** 2, None), ("paper", None, 500.0 ** 2)):
        s = preset_scenario("paper-2uav-fig7", layout=layout)
        d2 = ((s.point_xy[:, None, :] - s.gbs_xy[None, :, :]) ** 2).sum(-1).min(axis=1)
        if lo is not None:
            assert d2.max() <= lo
        if hi is not None:
            assert d2.max() >= hi
    dense = preset_scenario("paper-2uav-fig7", layout="dense")
    paper = preset_scenario("paper-2uav-fig7")
    rate_dense = best_gbs_rate(dense.point_xy, dense.gbs_xy, dense.params)[0]
    rate_paper = best_gbs_rate(paper.point_xy, paper.gbs_xy, paper.params)[0]
    # the point worst served in the paper layout gets under half the worst rate of the dense one
    assert rate_paper.min() < 0.5 * rate_dense.min()


def test_paper_tables_as_transcribed_add_up():
    """Table I and II: the averages and totals printed in the paper follow from the per-UAV rows (to the
    paper's rounding), so the figures were copied without a slip."""
    for table, n in ((PAPER_TABLE_I, 2), (PAPER_TABLE_II, 4)):
        assert set(table) == {"region", "shortest", "ebtas"}
        for row in table.values():
            assert len(row["time_s"]) == len(row["energy_j"]) == n
            assert sum(row["time_s"]) / n == pytest.approx(row["avg_time_s"], abs=0.051)
            assert sum(row["energy_j"]) == pytest.approx(row["total_energy_j"], abs=0.11)
    assert PAPER_TABLES["paper-2uav-fig7"] is PAPER_TABLE_I and PAPER_TABLES["paper-4uav-fig11"] is PAPER_TABLE_II
    assert PAPER_TABLE_I["shortest"]["total_energy_j"] == 184290.2


def test_random_library_default_stays_dense_cli_default_is_paper(tmp_path):
    assert len(random_scenario(20, 2, 0).gbs) == 23
    assert main(["scenario", "new", "--preset", "random", "--points", "20", "--seed", "0",
                 "-o", str(tmp_path / "r.toml")]) == 0
    r = load_scenario(tmp_path / "r.toml")
    np.testing.assert_array_equal(r.gbs_xy, honeycomb(2000.0, LAYOUTS["paper"]))
    assert r.cruise_points == random_scenario(20, 2, 0).cruise_points


def test_cli_layout_dense_and_spacing(tmp_path, capsys):
    assert main(["scenario", "new", "--preset", "paper-2uav-fig7", "--layout", "dense",
                 "-o", str(tmp_path / "d.toml")]) == 0
    assert load_scenario(tmp_path / "d.toml") == preset_scenario("paper-2uav-fig7", layout="dense")
    text = (tmp_path / "d.toml").read_text()
    assert "honeycomb lattice of 500 m (layout 'dense')" in text
    assert main(["scenario", "new", "--preset", "paper-2uav-fig7", "-o", str(tmp_path / "p.toml")]) == 0
    assert f"of {LAYOUTS['paper']:g} m (layout 'paper')" in (tmp_path / "p.toml").read_text()
    assert main(["scenario", "new", "--preset", "paper-2uav-fig7", "--gbs-spacing-m", "1000",
                 "-o", str(tmp_path / "s.toml")]) == 0
    assert len(load_scenario(tmp_path / "s.toml").gbs) == len(honeycomb(2000.0, 1000.0))
    capsys.readouterr()
    assert main(["scenario", "new", "--preset", "paper-2uav-fig7", "--layout", "dense", "--gbs-spacing-m", "700",
                 "-o", str(tmp_path / "x.toml")]) == 2
    assert "--layout and --gbs-spacing-m" in capsys.readouterr().err and not (tmp_path / "x.toml").exists()


@pytest.mark.slow
def test_paper_layout_meets_its_calibration_target():
    """The calibration target (docs/DECISIONS.md): the shortest-distance baseline's total energy on
    paper-2uav-fig7 within +-10 % of the paper's Table I figure (184 290.2 J); the dense layout misses it."""
    from ebtas_mav.planner import plan_fleet

    target = PAPER_TABLE_I["shortest"]["total_energy_j"]
    paper = plan_fleet(preset_scenario("paper-2uav-fig7"), "shortest", workers=2)
    assert abs(paper.total_energy_j / target - 1) <= 0.10
    dense = plan_fleet(preset_scenario("paper-2uav-fig7", layout="dense"), "shortest", workers=2)
    assert dense.total_energy_j < 0.9 * target
