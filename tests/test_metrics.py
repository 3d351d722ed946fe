"""The paper's metrics on hand-computed numbers."""

import math

import pytest

import beings_warp.evaluation.metrics as metrics


def test_path_cost_and_spc_by_hand():
    assert metrics.path_cost(3.0, 0) == 150.0
    assert metrics.path_cost(2.5, 2) == 125.0 + 2000.0
    assert metrics.spc(True, 300.0, 220.0) == pytest.approx(220.0 / 300.0)
    assert metrics.spc(True, 200.0, 220.0) == 1.0  # cheaper than C* (a looser goal-in-view test) caps at 1
    assert metrics.spc(False, 100.0, 220.0) == 0.0


def test_summary_of_four_trials_by_hand():
    eps = [
        {"success": True, "steps": 9, "spc": 0.8, "navigation_error": 0.5, "collisions": 0},
        {"success": True, "steps": 7, "spc": 0.6, "navigation_error": 1.5, "collisions": 1},
        {"success": False, "steps": 50, "spc": 0.0, "navigation_error": 4.0, "collisions": 2},
        {"success": True, "steps": 12, "spc": 1.0, "navigation_error": 1.0, "collisions": 0},
    ]
    s = metrics.summarise(eps)
    assert s.trials == 4 and s.sr == 75.0 and s.ns == 7.0
    assert s.spc_all == pytest.approx(2.4 / 4) and s.spc_success == pytest.approx(2.4 / 3)
    assert s.ne_mean == pytest.approx(7.0 / 4)
    assert s.ne_std == pytest.approx(math.sqrt(((0.5 - 1.75) ** 2 + (1.5 - 1.75) ** 2 + (4 - 1.75) ** 2 + (1 - 1.75) ** 2) / 4))
    assert s.collisions == pytest.approx(0.75) and s.mean_steps == pytest.approx(78 / 4)
    none = metrics.summarise([eps[2]])
    assert none.sr == 0.0 and math.isnan(none.ns) and math.isnan(none.spc_success)
