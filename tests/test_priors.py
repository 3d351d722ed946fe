"""The baselines' scene priors find the Medium goal's neighbourhood on a coarse test field."""

import numpy as np
import pytest

import beings_warp.evaluation.catalog as scenes
from beings_warp.baselines import methods
from beings_warp.navigation.free_space import FreeSpaceGrid, WaypointFollower
from beings_warp.navigation.navigator import Navigator, NavigatorConfig
from beings_warp.navigation.priors import SplatPrior
from beings_warp.navigation.similarity import VladConfig


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def test_priors_and_the_waypoint_follower(one_device):
    field = scenes.load("test-field", spacing=0.15)
    m = field.manifest
    task = field.task("medium")
    cfg = NavigatorConfig(vlad=VladConfig(fit_views=64), similarity_prior=False)
    nav = Navigator(field.splats("medium").scene, field.goal_image("medium", one_device), field.camera, m.search_min, m.search_max, cfg, device=one_device)
    goal = np.array(task.goal)
    priors = [
        SplatPrior(nav.renderer, nav.extractor, nav.occupancy, nav.search_lo, nav.search_hi, nav.goal_descriptor, nav.belief, yaws=4),
        methods.semantic_prior(field, "medium", nav.occupancy, nav.search_lo, nav.search_hi, nav.belief),
        methods.vpr_prior(nav, field.splats("medium").scene, nav.renderer.config, seed=0),
    ]
    for prior in priors:
        est = prior.estimate()
        assert est.pose.shape == (4,) and est.scores[np.argmax(est.scores)] == est.scores.max()
        p = prior.cell_probabilities(nav.belief)
        assert p.shape == nav.belief.shape and p.sum() == pytest.approx(1.0) and (p >= 0).all()
        assert not nav.occupancy.occupied(est.pose[None, :3])[0]
    assert np.linalg.norm(priors[0].estimate().pose[:2] - goal[:2]) < 1.5  # the 3DGS puts the goal within 1.5 m on Medium
    assert "picture_coffee" in priors[1].goal_labels  # the semantic map, from the goal image's labels: facing its wall
    assert abs(priors[1].estimate().pose[3] - goal[3]) <= np.pi / 4 + 1e-9 and priors[1].estimate().pose[0] > 2.0

    # the follower reaches a waypoint behind the obstacle without entering occupied cells
    grid = FreeSpaceGrid(nav.occupancy, m.search_min, m.search_max)
    follow = WaypointFollower(grid, nav.motion)
    pose = np.array(task.start, float)
    for _ in range(60):
        u = follow.control(pose, goal)
        if u is None:
            break
        assert np.count_nonzero(u) <= 1
        pose = nav.motion.rollout(pose, u[None, None])[0, 0]
        assert not field.ground_truth("medium").collides(pose[None, :3])[0]
    assert np.linalg.norm(pose[:2] - goal[:2]) <= 0.25
