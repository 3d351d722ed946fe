"""The paper's metrics on hand-computed numbers."""

import math

import numpy as np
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


def test_wilson_interval_and_sign_test_match_scipy_on_random_counts():
    from scipy.stats import binomtest

    rng = np.random.default_rng()
    for _ in range(40):
        n = int(rng.integers(1, 200))
        k = int(rng.integers(0, n + 1))
        ci = binomtest(k, n).proportion_ci(0.95, method="wilson")
        lo, hi = metrics.wilson_interval(k, n)
        assert lo == pytest.approx(100 * ci.low, abs=1e-6) and hi == pytest.approx(100 * ci.high, abs=1e-6)
        w, losses = int(rng.integers(0, 60)), int(rng.integers(0, 60))
        if w + losses:
            assert metrics.sign_test(w, losses) == pytest.approx(binomtest(w, w + losses, 0.5).pvalue, rel=1e-9)
    assert metrics.sign_test(0, 0) == 1.0
    assert all(math.isnan(x) for x in metrics.wilson_interval(0, 0))
    lo, hi = metrics.wilson_interval(10, 10)  # 10 of 10: 72-100 % (Clopper-Pearson would give 69-100 %)
    assert round(lo) == 72 and hi == pytest.approx(100.0)


def test_summary_steps_over_successes_and_paired_comparison():
    eps = [{"success": s, "steps": n, "spc": c, "navigation_error": 0.0, "collisions": 0}
           for s, n, c in ((True, 9, 0.8), (True, 7, 0.6), (False, 50, 0.0), (True, 12, 1.0))]
    s = metrics.summarise(eps)
    assert s.steps_success_mean == pytest.approx(28 / 3) and s.steps_success_median == 9.0
    assert (s.sr_low, s.sr_high) == pytest.approx(metrics.wilson_interval(3, 4))
    a = {("easy", 0): 0.9, ("easy", 1): 0.0, ("easy", 2): 0.5, ("hard", 0): 0.7, ("hard", 9): 1.0}
    b = {("easy", 0): 0.4, ("easy", 1): 0.3, ("easy", 2): 0.5, ("hard", 0): 0.2}
    c = metrics.paired_comparison(a, b)
    assert (c.pairs, c.wins, c.losses, c.ties) == (4, 2, 1, 1)
    assert c.p_value == pytest.approx(1.0)  # 2 : 1 is no evidence


def test_least_steps_and_the_step_limit_by_hand_and_on_random_paths():
    """least_steps: legs over b_t plus turns over b_r (start yaw -> each leg's heading -> goal yaw, each the smaller
    angle), rounded up once; step_limit: max(max_steps, ceil(budget x least)), 0 keeping max_steps."""
    b_t, b_r = 0.5, math.radians(45)
    straight = np.array([[0.0, 0.0, 1.0], [3.0, 0.0, 1.0]])
    assert metrics.least_steps(straight, 0.0, 0.0, b_t, b_r) == 6  # 3 m at 0.5, no turn
    assert metrics.least_steps(straight, math.pi, 0.0, b_t, b_r) == 6 + 4  # first a half turn (4 x 45 degrees)
    corner = np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 1.0], [2.0, 2.0, 1.2]])  # a left turn of 90 degrees, 0.2 m up
    assert metrics.least_steps(corner, 0.0, -math.pi / 2, b_t, b_r) == math.ceil(4.0 / b_t + 0.2 / b_t + (2 + 4))  # then turn to -90
    assert metrics.least_steps(np.array([[1.0, 1.0, 1.0], [1.0, 1.0, 1.0]]), 0.3, 0.3, b_t, b_r) == 0
    rng = np.random.default_rng()
    for _ in range(20):
        w = np.cumsum(rng.uniform(-2, 2, (int(rng.integers(2, 6)), 3)), axis=0)
        ys, yg = rng.uniform(-math.pi, math.pi, 2)
        bt, br = rng.uniform(0.2, 1.0), rng.uniform(0.2, 1.0)
        heading, turn, travel = ys, 0.0, abs(w[-1, 2] - w[0, 2])
        for a, b in zip(w[:-1], w[1:]):
            h = math.atan2(b[1] - a[1], b[0] - a[0])
            turn += abs(math.atan2(math.sin(h - heading), math.cos(h - heading)))
            travel += math.dist(a[:2], b[:2])
            heading = h
        turn += abs(math.atan2(math.sin(yg - heading), math.cos(yg - heading)))
        assert metrics.least_steps(w, ys, yg, bt, br) == math.ceil(travel / bt + turn / br - 1e-9)
    assert metrics.step_limit(50, 2.0, 25) == 50 and metrics.step_limit(50, 2.0, 31) == 62 and metrics.step_limit(50, 0.0, 400) == 50
    assert metrics.step_limit(10, 1.5, 7) == 11


def test_the_shortest_path_is_searched_once_per_start_and_goal():
    """GroundTruth keeps its shortest paths: the same (start, goal, cell) gives the same result without a second search,
    read-only; another start is searched anew."""
    import beings_warp.evaluation.catalog as catalog

    gt = catalog.load("test-field", spacing=0.2).ground_truth("easy")
    first = gt.shortest_path()
    assert gt.shortest_path() is first and not first.waypoints.flags.writeable
    other = gt.shortest_path(start=np.asarray(gt.start[:3]) + [0.3, 0.0, 0.0])
    assert other is not first and other.length != first.length
    assert gt.shortest_path(cell=0.2) is not first
