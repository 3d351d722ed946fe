"""Systematic resampling, the rollout cost kernel, and an MPC that lowers its cost on a small room."""

import numpy as np
import pytest

from beings_warp import Camera, Renderer
from beings_warp.belief import GridBelief
from beings_warp.mpc import MonteCarloMPC, MPCConfig, systematic_resample
from beings_warp.occupancy import Occupancy
from beings_warp.similarity import VladConfig, VladExtractor, dissimilarity
from beings_warp.synthetic import demo_room


def test_systematic_resampling_reproduces_weights():
    rng = np.random.default_rng()
    w = rng.dirichlet(np.ones(20) * 0.5)
    n = 1000
    idx = systematic_resample(w, rng, n)
    counts = np.bincount(idx, minlength=20)
    # systematic resampling draws every index floor(n w) or ceil(n w) times
    assert np.all(np.abs(counts - n * w) <= 1.0 + 1e-9)
    draws = np.concatenate([systematic_resample(w, rng, 50) for _ in range(400)])
    np.testing.assert_allclose(np.bincount(draws, minlength=20) / len(draws), w, atol=0.01)
    with pytest.raises(ValueError):
        systematic_resample(np.array([0.0, 0.0]), rng)


@pytest.fixture(scope="module")
def room():
    return demo_room(seed=0, spacing=0.15)


def _planner(room, device, config, seed=0):
    cam = Camera.from_fov(48, 36, 90.0)
    renderer = Renderer(room, cam, device=device)
    rng = np.random.default_rng(0)
    fit = np.concatenate([rng.uniform([-2.5, -2.5, 0.6], [2.5, 2.5, 1.8], (48, 3)), rng.uniform(-np.pi, np.pi, (48, 1))], 1)
    cfg = VladConfig(patch=16, stride=4, cells=2, words=8, fit_views=48)
    extractor = VladExtractor.fit(renderer, fit, cfg)
    occ = Occupancy.from_splats(room, radius=0.25, device=device)
    lo, hi = np.array([-2.7, -2.7, 0.4]), np.array([2.7, 2.7, 2.1])
    return MonteCarloMPC(renderer, extractor, occ, lo, hi, config, seed=seed), renderer, extractor, lo, hi


def test_occupancy_marks_walls_and_boxes_not_free_space(room, one_device):
    occ = Occupancy.from_splats(room, radius=0.25, device=one_device)
    assert occ.occupied([[0.0, 0.0, 1.2], [-2.0, 2.0, 1.0]]).tolist() == [False, False]
    assert occ.occupied([[2.9, 0.0, 1.2], [1.2, 1.0, 0.8], [0.0, 0.0, 0.1], [9.0, 0.0, 1.0]]).tolist() == [True, True, True, True]


def test_mpc_lowers_the_cost(room, one_device):
    config = MPCConfig(num_samples=24, horizon=4, temperature=5.0)
    mpc, renderer, extractor, lo, hi = _planner(room, one_device, config)
    goal = np.array([-1.0, 0.5, 1.2, 0.3])
    goal_desc = extractor.describe(renderer.render(goal[None]).rgb)
    belief = GridBelief.uniform(lo, hi, 0.5)
    state = np.array([-2.0, -0.5, 1.2, 1.6])

    def d_at(s):
        return float(dissimilarity(goal_desc, extractor.describe(renderer.render(s[None]).rgb)).numpy()[0])

    d0 = d_at(state)
    best = []
    for _ in range(8):
        plan = mpc.plan(state, belief, goal_desc)
        assert plan.states.shape == (24, 4, 4) and plan.weights.sum() == pytest.approx(1.0)
        assert (np.count_nonzero(plan.controls, axis=-1) <= 1).all()
        best.append(plan.costs.min())
        state = mpc.motion.step(state, plan.control)
    assert d_at(state) < d0 - 0.05
    assert best[-1] < best[0]


def test_mpc_predicted_collisions_cost_more(room, one_device):
    config = MPCConfig(num_samples=16, horizon=3, noise=0.0)
    mpc, renderer, extractor, lo, hi = _planner(room, one_device, config)
    goal_desc = extractor.describe(renderer.render(np.array([[0.0, 0.0, 1.2, 0.0]])).rgb)
    belief = GridBelief.uniform(lo, hi, 0.5)
    state = np.array([2.3, 0.0, 1.2, 0.0])  # 0.7 m from the +x wall, facing it
    seqs = mpc.motion.sample(np.random.default_rng(1), (16, 3))
    seqs[0] = [0.5, 0, 0, 0]  # straight into the wall
    seqs[1] = [0, 0, 0, 0.5]  # turning in place
    mpc.sequences = seqs
    plan = mpc.plan(state, belief, goal_desc)
    assert plan.collisions[0] > 0 and plan.costs[0] > 900
    assert plan.collisions[1] == 0 and plan.costs[1] < plan.costs[0]
    assert plan.collisions[plan.best] == 0


def test_ablation_modes_run(room, one_device):
    for cfg in (MPCConfig(monte_carlo=False), MPCConfig(random=True)):
        mpc, renderer, extractor, lo, hi = _planner(room, one_device, cfg)
        goal_desc = extractor.describe(renderer.render(np.array([[0.0, 0.0, 1.2, 0.0]])).rgb)
        plan = mpc.plan(np.array([0.5, 0.5, 1.2, 0.0]), GridBelief.uniform(lo, hi, 0.5), goal_desc)
        assert plan.control.shape == (4,) and np.count_nonzero(plan.control) <= 1
