"""The last mile: greedy descent of rendered D ends closer to the goal pose, never in a wall."""

import numpy as np
import pytest

from beings_warp import Camera, Renderer
from beings_warp.navigation.last_mile import LastMile, LastMileConfig
from beings_warp.navigation.motion import BlimpModel
from beings_warp.navigation.similarity import VladConfig, VladExtractor
from beings_warp.scene.occupancy import Occupancy
from beings_warp.scene.synthetic import demo_room


@pytest.fixture(scope="module")
def room():
    return demo_room(seed=0, spacing=0.12)


def test_descent_approaches_the_goal_and_stops(room, one_device):
    cam = Camera.from_fov(48, 36, 90.0)
    renderer = Renderer(room, cam, device=one_device)
    rng = np.random.default_rng(1)
    fit = np.concatenate([rng.uniform([-2.5, -2.5, 0.6], [2.5, 2.5, 1.8], (48, 3)), rng.uniform(-np.pi, np.pi, (48, 1))], 1)
    extractor = VladExtractor.fit(renderer, fit, VladConfig(patch=16, stride=4, cells=2, words=8, fit_views=48))
    occ = Occupancy.from_splats(room, radius=0.25, device=one_device)
    goal = np.array([0.8, -0.6, 1.2, 0.4])
    goal_desc = extractor.describe(renderer.render(goal[None]).rgb)
    lo, hi = np.array([-2.7, -2.7, 0.4]), np.array([2.7, 2.7, 2.1])
    motion = BlimpModel()
    lm = LastMile(renderer, extractor, occ, motion, goal_desc, lo, hi, LastMileConfig(max_steps=10, metre_price=0.0))
    state = goal + np.array([-np.cos(goal[3]) * 1.0, -np.sin(goal[3]) * 1.0, 0.0, 0.3])  # 1 m back, turned 0.3 rad
    start_err = np.linalg.norm(state[:2] - goal[:2])
    rendered = []
    for _ in range(12):
        u = lm.step(state)
        rendered.append(lm.last_dissimilarity[0])
        if u is None:
            break
        assert np.count_nonzero(u) == 1  # a motion primitive: one axis per step
        nxt = motion.rollout(state, u[None, None])[0, 0]
        assert not occ.occupied(nxt[None, :3])[0]
        # the chosen move lowers rendered D by more than the margin
        assert lm.last_dissimilarity[1:].min() < lm.last_dissimilarity[0] - lm.config.margin
        state = nxt
    else:
        pytest.fail("the descent did not stop within max_steps")
    assert lm.steps <= 10
    assert np.all(np.diff(rendered) < 0)  # D of the current pose falls every step
    assert rendered[-1] < 0.6 * rendered[0]
    assert np.linalg.norm(state[:2] - goal[:2]) < start_err  # the toy vocabulary's D has local minima; closer all the same
    assert lm.step(state) is None  # arrived: stays arrived

    # priced translation: with lambda = 10 per metre no move pays but a turn
    lm = LastMile(renderer, extractor, occ, motion, goal_desc, lo, hi, LastMileConfig(max_steps=10, metre_price=10.0))
    state = goal + np.array([0.0, 0.0, 0.0, 0.6])
    u = lm.step(state)
    assert u is not None and u[3] != 0.0 and not u[:3].any()


def test_last_mile_config_is_checked():
    with pytest.raises(ValueError, match="fractions"):
        LastMileConfig(fractions=(0.0,))
    with pytest.raises(ValueError, match="max_steps"):
        LastMileConfig(max_steps=-1)
