"""The last mile: the photometric E against its definition, CEM's estimate, the drive to it, and both searches over
rendered views (localise ends at the goal pose; the greedy descent of D ends closer to it), never in a wall."""

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter

from beings_warp import Camera, Renderer
from beings_warp.navigation.goal_pose import GoalPoseConfig, estimate_goal_pose
from beings_warp.navigation.last_mile import LastMile, LastMileConfig, drive_toward
from beings_warp.navigation.motion import BlimpModel, GroundRobotModel
from beings_warp.navigation.photometric import photometric_dissimilarity
from beings_warp.navigation.similarity import VladConfig, VladExtractor, dissimilarity
from beings_warp.scene.occupancy import Occupancy
from beings_warp.scene.synthetic import demo_room


@pytest.fixture(scope="module")
def room():
    return demo_room(seed=0, spacing=0.12)


def zncc_reference(a: np.ndarray, b: np.ndarray, sigma: float) -> float:
    """(1 - ZNCC) / 2 of two RGB images after a Gaussian blur (scipy, reflected borders, 4 sigma), written from the
    definition: per-channel zero mean, the correlation over every pixel and channel."""

    def prep(img):
        img = np.stack([gaussian_filter(img[..., c].astype(np.float64), sigma, mode="reflect", truncate=4.0) for c in range(3)], -1) if sigma else img
        img = img - img.mean(axis=(0, 1))
        return img / np.sqrt((img**2).sum())

    return float((1.0 - (prep(a) * prep(b)).sum()) / 2.0)


@pytest.mark.parametrize("sigma", [0.0, 1.0, 2.5])
def test_photometric_dissimilarity_follows_its_definition(sigma):
    rng = np.random.default_rng()
    goal = rng.random((24, 32, 3)).astype(np.float32)
    views = rng.random((5, 24, 32, 3)).astype(np.float32)
    views[1] = 0.6 * goal + np.array([0.1, -0.2, 0.3], np.float32)  # another gain and offset per channel: the same image
    views[2] = goal[:, ::-1]
    got = photometric_dissimilarity(goal, views, sigma)
    want = [zncc_reference(goal, v, sigma) for v in views]
    assert got == pytest.approx(want, abs=2e-5)
    assert got[1] == pytest.approx(0.0, abs=1e-5) and np.all((got >= 0) & (got <= 1))
    assert photometric_dissimilarity(goal, np.full((1, 24, 32, 3), 0.4, np.float32), sigma)[0] == pytest.approx(0.5)


def test_cem_finds_the_floor_of_a_tilted_valley():
    """E = a narrow valley along x + yaw (a sideways step and a turn alike), its floor at g; where x > g_x + 0.2 the
    poses are refused (+inf): the estimate is g, and no refused pose is ever the answer."""
    rng = np.random.default_rng()
    state = np.array([0.0, 0.0, 1.0, 0.0])
    g = state + np.concatenate([rng.uniform(-0.4, 0.4, 2), [0.0], rng.uniform(-0.3, 0.3, 1)])

    def cost(poses):
        d = poses - g
        e = 40.0 * (d[:, 0] - d[:, 3]) ** 2 + 0.5 * (d[:, 0] + d[:, 3]) ** 2 + d[:, 1] ** 2 + 4.0 * d[:, 2] ** 2
        return np.where(poses[:, 0] > g[0] + 0.2, np.inf, e)

    pose, e, tried = estimate_goal_pose(cost, state, GoalPoseConfig(iterations=10), rng, np.array([True, True, False, True]))
    assert np.abs(pose - g)[[0, 1, 3]].max() < 0.03 and pose[2] == state[2]
    assert len(tried) == 10 * GoalPoseConfig().population and np.all(tried[:, 2] == state[2])
    e_tried = cost(tried)
    assert np.isfinite(e) and e == pytest.approx(float(cost(pose[None])[0])) and e == pytest.approx(float(e_tried.min()))  # the best of all tried
    assert np.isinf(e_tried).any()  # the refused side was sampled, and never chosen


@pytest.mark.parametrize("motion", [BlimpModel(), GroundRobotModel()], ids=["blimp", "ground"])
def test_drive_toward_reaches_the_target_one_axis_at_a_time(motion):
    rng = np.random.default_rng()
    for _ in range(5):
        state = np.array([0.0, 0.0, 1.0, rng.uniform(-np.pi, np.pi)])
        target = state + np.array([*rng.uniform(-1.2, 1.2, 2), 0.0 if 2 not in motion.axes else rng.uniform(-0.3, 0.3), rng.uniform(-2, 2)])
        target[3] = (target[3] + np.pi) % (2 * np.pi) - np.pi
        for _ in range(30):
            u = drive_toward(state, target, motion, (0.02, 0.02))
            if u is None:
                break
            assert np.count_nonzero(u) == 1 and np.all(np.abs(u) <= motion.bounds + 1e-12)
            state = motion.rollout(state, u[None, None])[0, 0]
        else:
            pytest.fail("drive_toward did not reach the target in 30 moves")
        gap = state - target
        assert np.hypot(gap[0], gap[1]) <= 0.02 and abs(gap[2]) <= 0.01 and abs((gap[3] + np.pi) % (2 * np.pi) - np.pi) <= 0.02


def _toy_navigation(room, device):
    cam = Camera.from_fov(48, 36, 90.0)
    renderer = Renderer(room, cam, device=device)
    rng = np.random.default_rng(1)
    fit = np.concatenate([rng.uniform([-2.5, -2.5, 0.6], [2.5, 2.5, 1.8], (48, 3)), rng.uniform(-np.pi, np.pi, (48, 1))], 1)
    extractor = VladExtractor.fit(renderer, fit, VladConfig(patch=16, stride=4, cells=2, words=8, fit_views=48))
    occ = Occupancy.from_splats(room, radius=0.25, device=device)
    return renderer, extractor, occ, np.array([-2.7, -2.7, 0.4]), np.array([2.7, 2.7, 2.1])


def test_localise_ends_at_the_goal_pose(room, one_device):
    """From 0.5 m beside and 0.35 rad off the goal (where one-axis descents stall in E's valley), the localising last
    mile ends within 0.1 m and 0.1 rad of the pose the goal view was rendered from (its tolerance, 0.06, and the
    estimate's error at 48x36), every move free."""
    renderer, extractor, occ, lo, hi = _toy_navigation(room, one_device)
    goal = np.array([0.8, -0.6, 1.2, 0.4])
    goal_rgb = renderer.render(goal[None]).rgb
    motion = BlimpModel()
    lm = LastMile(renderer, extractor, occ, motion, extractor.describe(goal_rgb), lo, hi, LastMileConfig(), goal_image=goal_rgb.numpy()[0], seed=3)
    side = np.array([-np.sin(goal[3]), np.cos(goal[3])])
    state = goal + np.array([*(0.5 * side), 0.0, 0.35])
    for _ in range(lm.config.max_steps + 1):
        u = lm.step(state)
        if u is None:
            break
        assert np.count_nonzero(u) == 1 and np.all(np.abs(u) <= motion.bounds + 1e-12)  # one axis a move, within its bound
        nxt = motion.rollout(state, u[None, None])[0, 0]
        assert not occ.occupied(nxt[None, :3])[0]
        state = nxt
    assert u is None
    assert np.linalg.norm(state[:3] - goal[:3]) < 0.1 and abs((state[3] - goal[3] + np.pi) % (2 * np.pi) - np.pi) < 0.1, state - goal
    here = float(dissimilarity(extractor.describe(goal_rgb), extractor.describe(renderer.render(state[None]).rgb)).numpy()[0])
    assert lm.last_dissimilarity[0] == pytest.approx(here, abs=1e-6) and here < 0.1  # D where it stopped, for the arrival check
    # a robot that cannot change height: the estimate keeps the robot's z, every pose tried too
    ground = LastMile(renderer, extractor, occ, GroundRobotModel(), extractor.describe(goal_rgb), lo, hi, LastMileConfig(), goal_image=goal_rgb.numpy()[0])
    pose = ground.estimate(goal + np.array([0.3, 0.2, 0.15, 0.2]), GoalPoseConfig(iterations=3))
    assert pose[2] == pytest.approx(goal[2] + 0.15) and np.all(ground.last_candidates[:, 2] == pose[2])
    with pytest.raises(ValueError, match="needs the goal image"):
        LastMile(renderer, extractor, occ, motion, extractor.describe(goal_rgb), lo, hi, LastMileConfig())
    with pytest.raises(ValueError, match=r"finite RGB image \(H, W, 3\), got shape \(36, 48\)"):
        LastMile(renderer, extractor, occ, motion, extractor.describe(goal_rgb), lo, hi, LastMileConfig(), goal_image=np.zeros((36, 48)))


def test_refinement_rounds_estimate_again_from_the_first_estimate(room, one_device):
    """rounds = 2: once at the first estimate, a second CEM with its spread times `refine`, started where the robot
    drove to; then arrival, with no third estimate."""
    renderer, extractor, occ, lo, hi = _toy_navigation(room, one_device)
    goal = np.array([0.8, -0.6, 1.2, 0.4])
    goal_rgb = renderer.render(goal[None]).rgb
    cfg = LastMileConfig(rounds=2, refine=0.25, goal_pose=GoalPoseConfig(population=48, elites=6, iterations=3))
    lm = LastMile(renderer, extractor, occ, BlimpModel(), extractor.describe(goal_rgb), lo, hi, cfg, goal_image=goal_rgb.numpy()[0], seed=5)
    calls = []
    estimate = lm.estimate
    lm.estimate = lambda state, config: calls.append((state.copy(), config)) or estimate(state, config)
    state = goal + np.array([0.25, 0.0, 0.0, 0.2])
    for _ in range(cfg.max_steps + 1):
        u = lm.step(state)
        if u is None:
            break
        state = lm.motion.rollout(state, u[None, None])[0, 0]
    assert u is None and len(calls) == 2 and lm.rounds == 2
    assert calls[0][1] == cfg.goal_pose and np.array_equal(calls[0][0], goal + np.array([0.25, 0.0, 0.0, 0.2]))
    assert calls[1][1].spread == pytest.approx(tuple(0.25 * s for s in cfg.goal_pose.spread))
    assert np.linalg.norm(calls[1][0][:3] - goal[:3]) < 0.2  # from where the robot drove to, near the goal
    assert lm.step(state) is None and len(calls) == 2  # arrived: no third estimate
    lm.restart()
    assert lm.rounds == 0 and lm.target is None and lm.steps == 0


def test_least_objective_near_localises_without_touching_the_last_mile(room, one_device):
    """The arrival check's E near a pose (`least_objective_near`): the least E of the admissible poses the goal-pose CEM
    tries around it, with draws of its own: the same value twice, the last mile's draws and kept results untouched;
    E at its pose is the blurred ZNCC by the definition; from 0.25 m and 0.2 rad off the goal it finds the goal's
    basin (E well below E where it started)."""
    renderer, extractor, occ, lo, hi = _toy_navigation(room, one_device)
    goal = np.array([0.8, -0.6, 1.2, 0.4])
    goal_rgb = renderer.render(goal[None]).rgb
    cfg = LastMileConfig(goal_pose=GoalPoseConfig(population=48, elites=6, iterations=4))
    lm = LastMile(renderer, extractor, occ, BlimpModel(), extractor.describe(goal_rgb), lo, hi, cfg, goal_image=goal_rgb.numpy()[0], seed=7)
    start = goal + np.array([0.25 * np.cos(1.0), 0.25 * np.sin(1.0), 0.0, 0.2])
    rng_before, kept = lm.rng.bit_generator.state, (lm.last_candidates, lm.last_dissimilarity, lm.last_objective)
    seen = []
    objective = lm._admissible_objective
    lm._admissible_objective = lambda poses: seen.append((poses.copy(), e := objective(poses))) or e
    e = lm.least_objective_near(start)
    assert lm.rng.bit_generator.state == rng_before and (lm.last_candidates, lm.last_dissimilarity, lm.last_objective) == kept
    poses, values = np.concatenate([p for p, _ in seen]), np.concatenate([v for _, v in seen])
    assert len(poses) == 4 * 48 and e == values.min()
    best = poses[np.argmin(values)]
    sigma = cfg.blur * renderer.camera.width
    assert e == pytest.approx(zncc_reference(goal_rgb.numpy()[0], renderer.render(best[None]).rgb.numpy()[0], sigma), abs=2e-5)
    e_start = zncc_reference(goal_rgb.numpy()[0], renderer.render(start[None]).rgb.numpy()[0], sigma)
    assert e < 0.5 * e_start, (e, e_start)
    assert lm.least_objective_near(start) == e  # its own draws, the same each call


def test_descent_approaches_the_goal_and_stops(room, one_device):
    renderer, extractor, occ, lo, hi = _toy_navigation(room, one_device)
    goal = np.array([0.8, -0.6, 1.2, 0.4])
    goal_desc = extractor.describe(renderer.render(goal[None]).rgb)
    motion = BlimpModel()
    descent = dict(search="descent", objective="descriptor")
    lm = LastMile(renderer, extractor, occ, motion, goal_desc, lo, hi, LastMileConfig(max_steps=10, metre_price=0.0, **descent))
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
        assert lm.last_dissimilarity[1:].min() < lm.last_dissimilarity[0] - lm.config.step_margin
        state = nxt
    else:
        pytest.fail("the descent did not stop within max_steps")
    assert lm.steps <= 10
    assert np.all(np.diff(rendered) < 0)  # D of the current pose falls every step
    assert rendered[-1] < 0.6 * rendered[0]
    assert np.linalg.norm(state[:2] - goal[:2]) < start_err  # the toy vocabulary's D has local minima; closer all the same
    assert lm.step(state) is None  # arrived: stays arrived

    # priced translation: with lambda = 10 per metre no move pays but a turn
    lm = LastMile(renderer, extractor, occ, motion, goal_desc, lo, hi, LastMileConfig(max_steps=10, metre_price=10.0, **descent))
    state = goal + np.array([0.0, 0.0, 0.0, 0.6])
    u = lm.step(state)
    assert u is not None and u[3] != 0.0 and not u[:3].any()


def test_last_mile_config_is_checked():
    with pytest.raises(ValueError, match="fractions"):
        LastMileConfig(fractions=(0.0,))
    with pytest.raises(ValueError, match="max_steps"):
        LastMileConfig(max_steps=-1)
    for bad, match in ((dict(search="grid"), "search must be one of localise, descent"), (dict(objective="ssd"), "objective must be one of"),
                       (dict(rounds=0), "rounds"), (dict(tolerance=(0.03,)), "tolerance"), (dict(refine=0.0), "refine"),
                       (dict(tolerance=0.06), "tolerance must be"), (dict(fractions=0.5), "fractions"), (dict(fractions=("a",)), "fractions"),
                       (dict(goal_pose={}), "goal_pose must be a GoalPoseConfig")):
        with pytest.raises(ValueError, match=match):
            LastMileConfig(**bad)
    with pytest.raises(ValueError, match="elites"):
        GoalPoseConfig(population=4, elites=8)
    with pytest.raises(ValueError, match="spread must hold 4"):
        GoalPoseConfig(spread=(0.1, 0.1))
