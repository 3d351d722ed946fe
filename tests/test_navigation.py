"""Navigator input checks, an episode end to end on a coarse test field, and its Rerun recording."""

from dataclasses import replace

import numpy as np
import pytest

import beings_warp.evaluation.catalog as scenes
from beings_warp.evaluation.sim import CameraGap, SimulatedRobot, run_episode
from beings_warp.navigation.mpc import MPCConfig
from beings_warp.navigation.navigator import NavigatorConfig, as_rgb_image
from beings_warp.navigation.similarity import VladConfig


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def test_goal_images_of_any_layout_and_bad_ones(tmp_path):
    import cv2

    grey = (np.random.default_rng().uniform(0, 255, (30, 40))).astype(np.uint8)
    assert as_rgb_image(grey).shape == (30, 40, 3)
    rgba = np.random.default_rng().uniform(0, 1, (30, 40, 4)).astype(np.float32)
    np.testing.assert_allclose(as_rgb_image(rgba), rgba[..., :3])
    path = tmp_path / "goal.png"
    cv2.imwrite(str(path), np.dstack([grey, grey // 2, grey // 3]))
    img = as_rgb_image(path)
    np.testing.assert_allclose(img[..., 0], grey / 3 // 1 / 255, atol=1 / 255 + 1e-6)  # BGR on disk -> RGB
    (tmp_path / "junk.png").write_text("not an image")
    with pytest.raises(ValueError, match=r"junk\.png: unreadable"):
        as_rgb_image(tmp_path / "junk.png", "goal image")
    with pytest.raises(ValueError, match="no such file"):
        as_rgb_image(tmp_path / "missing.png", "goal image")
    with pytest.raises(ValueError, match="empty image"):
        as_rgb_image(np.zeros((0, 5, 3)))
    with pytest.raises(ValueError, match="expected H x W"):
        as_rgb_image(np.zeros((10, 10, 5)))
    with pytest.raises(ValueError, match="NaN"):
        as_rgb_image(np.full((10, 10, 3), np.nan, dtype=np.float32))
    with pytest.raises(ValueError, match="too small"):
        as_rgb_image(np.zeros((4, 4, 3), dtype=np.uint8))


def test_goal_and_observation_images_must_have_the_cameras_aspect(tmp_path):
    import cv2

    from beings_warp.navigation.navigator import camera_image
    from beings_warp.render.camera import Camera

    cam = Camera.from_fov(320, 240, 90.0)
    rng = np.random.default_rng()
    for h, w in ((240, 320), (48, 64), (61, 80), (480, 641)):  # the camera's 4:3, at any size, within 2 %
        img = rng.uniform(0, 1, (h, w, 3)).astype(np.float32)
        np.testing.assert_array_equal(camera_image(img, cam, "goal image"), img)
    for h, w in ((10, 10), (48, 72), (240, 400)):
        with pytest.raises(ValueError, match=rf"goal image: {w}x{h} \(aspect {w / h:.3f}\) does not have the camera's aspect \(320x240, 1.333\)"):
            camera_image(rng.uniform(0, 1, (h, w, 3)).astype(np.float32), cam, "goal image")
    path = tmp_path / "wide.png"
    cv2.imwrite(str(path), rng.uniform(0, 255, (90, 160, 3)).astype(np.uint8))
    with pytest.raises(ValueError, match=r"observation .*wide\.png: 160x90"):
        camera_image(path, cam, "observation")


def test_simulated_robot_stops_at_walls(one_device):
    field = scenes.load("test-field", spacing=0.2)
    robot = SimulatedRobot(field, "easy", device=one_device)
    robot.pose = np.array([4.5, 0.0, 1.0, 0.0])  # 0.5 m from the +x wall, facing it
    assert robot.apply(np.array([0.5, 0, 0, 0]))
    assert robot.collisions == 1 and 4.5 < robot.pose[0] <= 5.0 - field.manifest.robot_radius + 1e-9
    assert not robot.truth.collides(robot.pose[None, :3])[0]
    assert not robot.apply(np.array([0, 0, 0, 0.5])) and robot.pose[3] == pytest.approx(0.5)


def test_episode_records_and_rerun_recording(tmp_path, one_device):
    rerun = pytest.importorskip("rerun")
    from rerun.chunk import RrdReader

    from beings_warp.viz import EpisodeLogger

    field = scenes.load("test-field", spacing=0.2)
    config = NavigatorConfig(mpc=MPCConfig(num_samples=12, horizon=3), vlad=VladConfig(fit_views=32))
    rrd = tmp_path / "episode.rrd"
    logger = EpisodeLogger(field, "easy", save=rrd)

    rec = run_episode(
        field, "easy", config, device=one_device, seed=3, max_steps=3, camera_gap=CameraGap.realistic(), on_step=logger.log_step, keep_views=True
    )
    rerun.disconnect()
    steps = len(rec.dissimilarity)
    assert 1 <= steps <= 4 and len(rec.poses) == steps and len(rec.controls) == rec.steps
    assert all(0.0 <= d <= 1.0 for d in rec.dissimilarity)
    assert rec.shortest_cost == pytest.approx(50 * field.ground_truth("easy").shortest_path().length)
    assert rec.to_dict()["path_cost"] == pytest.approx(50 * rec.distance + 1000 * rec.collisions)
    rows: dict[str, int] = {}
    for chunk in RrdReader(rrd).stream():
        if chunk.is_static:
            rows.setdefault(str(chunk.entity_path), 0)
            continue
        assert "step" in (chunk.timeline_names() if callable(chunk.timeline_names) else chunk.timeline_names)
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + (chunk.num_rows() if callable(chunk.num_rows) else chunk.num_rows)
    for entity in ("/world/splats", "/images/goal"):
        assert entity in rows
    for entity in ("/world/robot", "/world/trajectory", "/images/observation", "/scalars/D", "/world/belief"):
        assert rows.get(entity) == steps, (entity, rows.get(entity))
    assert len(rec.stages) == steps and set(rec.stages) <= {"search", "last_mile", "reached"}
    planned = rec.stages.count("search")
    assert rows.get("/world/rollouts", 0) == planned and rows.get("/images/predicted", 0) == planned


def test_easy_episode_reaches_the_goal_on_a_coarse_field(one_device):
    """The whole loop: a coarse test field (about 9k splats), N = 16, K = 3; seed 0 is deterministic on the CPU."""
    field = scenes.load("test-field", spacing=0.15)
    config = NavigatorConfig(mpc=MPCConfig(num_samples=16, horizon=3), vlad=VladConfig(fit_views=64))
    rec = run_episode(field, "easy", config, device=one_device, seed=0, max_steps=20)
    assert rec.reached and rec.success, (rec.steps, rec.dissimilarity)
    assert rec.collisions == 0 and rec.steps <= 20
    first = next(i for i, d in enumerate(rec.dissimilarity) if d < config.epsilon)
    assert set(rec.stages[:first]) == {"search"} and rec.stages[-1] == "reached"  # search until D < epsilon, then the last mile
    assert set(rec.stages[first:-1]) <= {"last_mile"}
    # to the goal pose itself: 0.6 m along x, then 0.1 m in height (one axis a move) against C*'s straight 0.61 m
    assert rec.navigation_error < 0.05 and rec.spc > 0.85


def test_similarity_prior_peaks_near_the_goal(one_device):
    """Ours (the paper's prior is uniform): the belief started from D of views rendered at every cell."""
    from beings_warp.navigation.navigator import Navigator

    field = scenes.load("test-field", spacing=0.15)
    m = field.manifest
    config = NavigatorConfig(vlad=VladConfig(fit_views=64), similarity_prior=True, prior_yaws=4)
    nav = Navigator(field.splats("medium").scene, field.goal_image("medium", one_device), field.camera, m.search_min, m.search_max, config, device=one_device)
    goal = np.array(field.task("medium").goal)
    assert nav.belief.masses.sum() == pytest.approx(1.0)
    assert np.linalg.norm(nav.belief.argmax_position() - goal[:2]) < 1.0
    assert nav.belief.mass_at(goal[:2]) > 20 * nav.belief.mass_at(np.array(field.task("medium").start)[:2])


def test_the_vocabulary_is_fitted_on_exact_renders(one_device, monkeypatch, tmp_path):
    """NavigatorConfig.fast_math reaches every view renderer, and the vocabulary is fitted on an exact build whatever
    the views use (k-means is chaotic in its inputs' last bits): the same vocabulary as an exact navigator's."""
    import beings_warp.navigation.navigator as navigator_module
    from beings_warp.navigation.navigator import Navigator

    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path / "cache"))  # fitted here, not loaded
    fitted_with = []
    fit = navigator_module.fit_or_load_vocabulary
    monkeypatch.setattr(navigator_module, "fit_or_load_vocabulary", lambda renderer, *a: fitted_with.append(renderer.fast_math) or fit(renderer, *a))
    field = scenes.load("test-field", spacing=0.3)
    m = field.manifest
    vocabularies = []
    for fast in (True, False):
        config = NavigatorConfig(vlad=VladConfig(fit_views=8, words=4), fast_math=fast, prediction_lod=2.0)
        nav = Navigator(field.splats("easy").scene, field.goal_image("easy", one_device), field.camera, m.search_min, m.search_max, config, device=one_device)
        assert nav.renderer.fast_math is fast and nav.rollout_renderer.fast_math is fast
        vocabularies.append(nav.extractor.vocabulary)
        for path in (tmp_path / "cache").rglob("vlad-*.npz") if fast else ():
            path.unlink()  # the exact navigator fits again
    assert fitted_with == [False, False]
    np.testing.assert_array_equal(vocabularies[0], vocabularies[1])
    # with the vocabulary cached, a fast navigator loads it through its own renderer (no exact one built for it)
    config = NavigatorConfig(vlad=VladConfig(fit_views=8, words=4), fast_math=True, prediction_lod=2.0)
    nav = Navigator(field.splats("easy").scene, field.goal_image("easy", one_device), field.camera, m.search_min, m.search_max, config, device=one_device)
    assert fitted_with == [False, False, True]
    np.testing.assert_array_equal(nav.extractor.vocabulary, vocabularies[1])


@pytest.mark.parametrize("verify, candidates", [(True, 0), (True, 4), (False, 0)])
def test_a_false_arrival_is_rejected_and_the_best_view_approached(one_device, verify, candidates):
    """The last mile ends at the start pose, far from the goal (rendered D well above the map's best view, or with
    candidates > 0 the refined best view elsewhere): with the arrival check the navigator drives to that view and
    descends again; without it, it stops."""
    from beings_warp.navigation.best_view import BestViewConfig
    from beings_warp.navigation.last_mile import LastMileConfig
    from beings_warp.navigation.navigator import Navigator

    field = scenes.load("test-field", spacing=0.15)
    m = field.manifest
    config = NavigatorConfig(vlad=VladConfig(fit_views=64), prior_yaws=4, last_mile=LastMileConfig(max_steps=1), verify_arrival=verify,
                             best_view=BestViewConfig(candidates=candidates, heights=1, yaw_steps=3))
    nav = Navigator(field.splats("medium").scene, field.goal_image("medium", one_device), field.camera, m.search_min, m.search_max, config, device=one_device)
    robot = SimulatedRobot(field, "medium", device=one_device)
    best_pose, best_d = nav.best_view
    assert np.linalg.norm(best_pose[:2] - np.array(field.task("medium").goal)[:2]) < 1.0
    nav.stage = "last_mile"  # as if D had fallen below epsilon at the start
    for _ in range(60):
        u = nav.step(robot.observe(), robot.pose)
        if nav.reached:
            break
        robot.apply(u)
    stages = [h.stage for h in nav.history]
    assert nav.reached
    if verify:
        assert nav.rejected_arrivals == 1 and "approach" in stages
        assert np.linalg.norm(nav.approach_target[:2] - np.array(field.task("medium").goal)[:2]) < 1.0  # the view elsewhere
        assert np.linalg.norm(robot.pose[:2] - nav.approach_target[:2]) < 0.5  # at that view, then at most one descent step
        assert stages.index("approach") < len(stages) - 1 and stages[-1] == "reached"
    else:
        assert nav.rejected_arrivals == 0 and "approach" not in stages and len(stages) <= 3
        assert np.linalg.norm(robot.pose[:2] - np.array(field.task("medium").start)[:2]) < 1.0


def test_merged_predictions_are_for_the_rollouts_only(one_device):
    """prediction_voxel: the MPC renders its rollouts from merged splats; the prior, the vocabulary and the
    last mile use the scene as given."""
    from beings_warp.navigation.navigator import Navigator

    field = scenes.load("test-field", spacing=0.15)
    m = field.manifest
    config = NavigatorConfig(vlad=VladConfig(fit_views=64), prior_yaws=4, prediction_voxel=0.3)
    scene = field.splats("easy").scene
    nav = Navigator(scene, field.goal_image("easy", one_device), field.camera, m.search_min, m.search_max, config, device=one_device)
    assert nav.renderer.scene is scene and nav.last_mile.renderer is nav.renderer
    far = np.array(field.task("easy").start) + [0.0, 100.0, 0.0, 0.0]  # a pose in another frame than the scene's
    with pytest.raises(ValueError, match=rf"pose \(.*{far[1]:.2f}.*\) lies outside .* the scene's frame"):
        nav.step(field.goal_image("easy", one_device), far)
    assert not nav.history  # refused before anything was done
    assert nav.mpc.renderer is nav.rollout_renderer and nav.rollout_renderer.scene.num_gaussians < scene.num_gaussians / 2
    plan = nav.mpc.plan(np.array(field.task("easy").start), nav.belief, nav.goal_descriptor)
    assert np.isfinite(plan.costs).all() and plan.dissimilarity.shape == (config.mpc.num_samples, config.mpc.horizon)
    # prediction_lod: the rollouts' renderer draws the scene's levels; the rest the scene as given
    lod = Navigator(scene, field.goal_image("easy", one_device), field.camera, m.search_min, m.search_max,
                    replace(config, prediction_voxel=None, prediction_lod=2.0), device=one_device)
    assert lod.renderer.levels is None and lod.mpc.renderer is lod.rollout_renderer is not lod.renderer
    assert lod.rollout_renderer.levels is not None and lod.rollout_renderer.config.lod_pixels == 2.0
    plan = lod.mpc.plan(np.array(field.task("easy").start), lod.belief, lod.goal_descriptor)
    assert np.isfinite(plan.costs).all()
    with pytest.raises(ValueError, match="not both"):
        NavigatorConfig(prediction_voxel=0.1, prediction_lod=2.0)


def test_search_box_is_checked_before_anything_is_built():
    from beings_warp.navigation.navigator import search_box

    rng = np.random.default_rng()
    lo = rng.uniform(-5, 0, 3)
    hi = lo + rng.uniform(0.1, 5, 3)
    got_lo, got_hi = search_box(list(lo), tuple(hi))
    assert got_lo.dtype == np.float64 and np.array_equal(got_lo, lo) and np.array_equal(got_hi, hi)
    for bad_lo, bad_hi in ((hi, lo), ([np.nan, 0, 0], hi), (lo[:2], hi), (lo, [*hi[:2], lo[2]]), ("abc", hi)):
        with pytest.raises(ValueError, match="search box: search_lo and search_hi must be 3 finite numbers"):
            search_box(bad_lo, bad_hi)


def test_mpc_and_belief_check_their_boxes():
    from beings_warp.navigation.belief import GridBelief
    from beings_warp.navigation.mpc import MonteCarloMPC

    rng = np.random.default_rng()
    lo = rng.uniform(-5, 0, 3)
    hi = lo + rng.uniform(0.1, 5, 3)
    with pytest.raises(ValueError, match="MonteCarloMPC: search_lo and search_hi must be 3 finite numbers"):
        MonteCarloMPC(None, None, None, hi, lo)  # the box is checked before the renderer is touched
    b = GridBelief.uniform(lo, hi, 0.5)
    assert np.array_equal(b.lo, lo[:2]) and np.isclose(b.masses.sum(), 1.0)
    for bad_lo, bad_hi, cell in ((hi, lo, 0.5), ([np.nan, 0.0], hi, 0.5), (lo[:1], hi, 0.5), (lo, hi, float("nan")), (lo, hi, -1.0)):
        with pytest.raises(ValueError, match="belief (bounds|cell size)"):
            GridBelief.uniform(bad_lo, bad_hi, cell)


def test_poses_and_search_boxes_in_another_frame_are_refused():
    """A search box that misses the Gaussians' box, and a pose farther outside the two than half their largest side,
    are in another frame than the scene's: one error each, naming the values."""
    from beings_warp.navigation.navigator import (
        Navigator,
        check_pose_in_frame,
        pose_frame_box,
    )
    from beings_warp.scene.gaussians import GaussianScene

    rng = np.random.default_rng()
    g = 50
    means = rng.uniform(-3, 3, (g, 3)) * rng.uniform(0.5, 2, 3)
    scene = GaussianScene.from_arrays(means, rng.uniform(0.01, 0.1, (g, 3)), rng.normal(size=(g, 4)), rng.uniform(0.1, 0.9, g), rng.uniform(0, 1, (g, 3)))
    g_lo, g_hi = means.min(0), means.max(0)
    s_lo = rng.uniform(g_lo, g_hi)
    s_hi = s_lo + rng.uniform(0.5, 4, 3)  # may reach past the Gaussians' box
    lo, hi = pose_frame_box(scene, s_lo, s_hi)
    u_lo, u_hi = np.minimum(g_lo, s_lo), np.maximum(g_hi, s_hi)
    margin = 0.5 * (u_hi - u_lo).max()
    assert np.allclose(lo, u_lo - margin) and np.allclose(hi, u_hi + margin)
    inside = np.concatenate([rng.uniform(lo, hi), [rng.uniform(-np.pi, np.pi)]])
    check_pose_in_frame(inside, (lo, hi))
    axis = rng.integers(3)
    for outside in (hi[axis] + 0.01, lo[axis] - 0.01, hi[axis] + 100.0):
        pose = inside.copy()
        pose[axis] = outside
        with pytest.raises(ValueError, match=rf"pose \(.*{outside:.2f}.*\) lies outside x .* the scene's frame"):
            check_pose_in_frame(pose, (lo, hi))
    shift = np.zeros(3)
    shift[axis] = (g_hi - g_lo)[axis] + 10.0
    with pytest.raises(ValueError, match=r"search box \(x .*\) does not overlap the box of the scene's Gaussians \(x .*<arrays>\)"):
        Navigator(scene, None, None, g_hi + shift - 0.5, g_hi + shift + 0.5)  # refused before anything is built


def test_a_learned_extractor_replaces_the_vlad(one_device):
    """Navigator(extractor=...): the belief prior, the MPC and the last mile compare views with it; an object
    without describe() or on another device is refused."""
    torch = pytest.importorskip("torch")
    from beings_warp.navigation.navigator import Navigator
    from beings_warp.navigation.similarity import TorchExtractor

    field = scenes.load("test-field", spacing=0.15)
    m = field.manifest
    torch.manual_seed(int(np.random.default_rng().integers(1 << 30)))
    ex = TorchExtractor(torch.nn.Sequential(torch.nn.Conv2d(3, 16, 5, stride=2), torch.nn.ReLU()), one_device)
    config = NavigatorConfig(mpc=MPCConfig(num_samples=8, horizon=3), prior_yaws=4)
    args = (field.splats("easy").scene, field.goal_image("easy", one_device), field.camera, m.search_min, m.search_max, config)
    nav = Navigator(*args, device=one_device, extractor=ex)
    assert nav.extractor is nav.mpc.extractor is nav.last_mile.extractor is ex
    assert nav.goal_descriptor.shape == (1, 16) and np.isclose(np.linalg.norm(nav.goal_descriptor.numpy()), 1.0, atol=1e-5)
    assert np.isclose(nav.belief.masses.sum(), 1.0) and nav.best_view is not None
    start = np.array(field.task("easy").start)
    u = nav.step(field.goal_image("easy", one_device), start)  # the goal view itself: D ~ 0, so it has arrived or descends
    assert u.shape == (4,) and nav.history[-1].dissimilarity < 0.3
    with pytest.raises(ValueError, match="extractor: a object has no describe"):
        Navigator(*args, device=one_device, extractor=object())

    class Elsewhere:
        device = "cuda:7"

        def describe(self, rgb):
            raise AssertionError("never called")

    with pytest.raises(ValueError, match="extractor runs on cuda:7, the navigator on"):
        Navigator(*args, device=one_device, extractor=Elsewhere())


def test_similarity_prior_over_cells_and_headings():
    """similarity_prior_masses against the rule written out: P(c, b) ~ exp(-(D(c, b) - min D) / T) on free cells,
    D(c, b) the least D of the rendered headings in bin b, or of the rendered heading nearest b's centre where none
    is in it; with one bin, the prior over cells (min over headings) bit for bit."""
    from beings_warp.navigation.navigator import similarity_prior_masses

    rng = np.random.default_rng()
    m, temperature = 30, 0.05
    free = rng.random(m) > 0.2
    for rendered, yaws in ((8, 1), (8, 8), (16, 8), (4, 8)):
        dis = rng.uniform(0.2, 0.9, (m, rendered))
        got = similarity_prior_masses(dis, free, temperature, yaws)
        assert got.shape == (m, yaws) and got.sum() == pytest.approx(1.0) and np.all(got[~free] == 0.0)
        heads = -np.pi + 2 * np.pi * np.arange(rendered) / rendered
        centres = -np.pi + 2 * np.pi * np.arange(yaws) / yaws
        gap = np.abs(np.angle(np.exp(1j * (heads[:, None] - centres[None, :]))))  # (rendered, yaws)
        ahead = np.angle(np.exp(1j * (centres[None, :] - heads[:, None]))) > 0  # the centre lies counterclockwise of the heading
        owner = []  # each rendered heading's bin: the nearest centre; midway between two, the one counterclockwise of it
        for h in range(rendered):
            near = np.flatnonzero(gap[h] <= gap[h].min() + 1e-9)
            owner.append(int(near[0]) if len(near) == 1 else int(near[ahead[h, near]][0]))
        d = np.empty((m, yaws))
        for b in range(yaws):
            mine = [h for h in range(rendered) if owner[h] == b]
            d[:, b] = dis[:, mine].min(axis=1) if mine else dis[:, int(np.argmin(gap[:, b]))]
        want = np.where(free[:, None], np.exp(-(d - d.min()) / temperature), 0.0)
        np.testing.assert_allclose(got, want / want.sum(), rtol=1e-12)
        if yaws == 1:
            p = np.exp(-(dis.min(axis=1) - dis.min()) / temperature)  # the prior over cells as it was
            p[~free] = 0.0
            np.testing.assert_array_equal(got[:, 0], p / p.sum())


def test_a_blocked_move_is_one_that_covered_less_than_half_its_length():
    from beings_warp.navigation.motion import BlimpModel
    from beings_warp.navigation.navigator import MIN_BLOCKED_MOVE, blocked_move

    rng = np.random.default_rng()
    model = BlimpModel()
    for _ in range(20):
        start = np.array([*rng.uniform(-3, 3, 3), rng.uniform(-np.pi, np.pi)])
        u = np.zeros(4)
        axis = int(rng.integers(3))
        u[axis] = rng.choice([-1, 1]) * rng.uniform(0.1, 0.5)
        end = model.step(start, u)[:3]
        share = float(rng.uniform(0.0, 1.0))
        sideways = np.cross(end - start[:3], rng.normal(size=3)) * 0.3  # a slip across the move does not count
        reached = start[:3] + share * (end - start[:3]) + sideways
        got = blocked_move(start, u, reached, model, 0.5)
        if share < 0.5:
            np.testing.assert_allclose(got, end, atol=1e-12)
        else:
            assert got is None
        assert blocked_move(start, u, start[:3], model, 0.0) is None  # the rule off
    turn = np.array([0.0, 0.0, 0.0, 0.5])
    assert blocked_move(start, turn, start[:3], model) is None  # a turn in place commands no translation
    short = np.array([0.5 * MIN_BLOCKED_MOVE, 0.0, 0.0, 0.0])
    assert blocked_move(start, short, start[:3], model) is None


class _RefusesPlusX(SimulatedRobot):
    """A robot that refuses every move that would increase its x (it stays where it is), and makes the others."""

    refused: list

    def apply(self, control):
        target = self.motion.step(self.pose, self.motion.project(control))
        if target[0] > self.pose[0] + 1e-6:
            self.refused.append(True)
            self.collisions += 1
            return True
        self.refused.append(False)
        self.pose = target
        return False


def test_a_blocked_moves_footprint_is_the_disc_ahead_of_where_it_stopped():
    from beings_warp.navigation.navigator import blocked_footprint

    rng = np.random.default_rng()
    stopped = rng.uniform(-3, 3, 3)
    end = stopped + np.append(rng.uniform(-1, 1, 2), rng.uniform(-0.2, 0.2))
    radius, voxel = float(rng.uniform(0.1, 0.5)), 0.1
    got = blocked_footprint(stopped, end, radius, voxel)
    d = (end[:2] - stopped[:2]) / np.linalg.norm(end[:2] - stopped[:2])
    centre = stopped[:2] + min(radius, np.linalg.norm(end[:2] - stopped[:2])) * d
    want = sorted((round(centre[0] + i * voxel, 9), round(centre[1] + j * voxel, 9), round(stopped[2] + k * voxel, 9))
                  for i in range(-10, 11) for j in range(-10, 11) for k in (-1, 0, 1) if (i * voxel) ** 2 + (j * voxel) ** 2 <= radius ** 2 + 1e-9)
    assert sorted(tuple(round(v, 9) for v in p) for p in got) == want
    assert len(blocked_footprint(stopped, end, 0.0, voxel)) == 0
    assert len(blocked_footprint(stopped, stopped + np.array([0, 0, 0.3]), radius, voxel)) == 0  # no x-y part
    with pytest.raises(ValueError, match="blocked_radius"):
        NavigatorConfig(blocked_radius=-0.1)


def test_a_blocked_move_is_not_repeated(one_device):
    """The belief's mass lies toward +x of the start and the robot refuses every move toward +x: after a refused move the
    navigator marks its way blocked (the planner's own occupancy copy and V; the scene's occupancy untouched) and
    never commands the same move from the same pose again."""
    from beings_warp.navigation.navigator import Navigator

    field = scenes.load("test-field", spacing=0.3)
    m = field.manifest
    # J = C + w_G V alone (w_D = 0), searching to the end (epsilon 0.01), the belief's mass 4 m toward +x
    config = NavigatorConfig(mpc=MPCConfig(num_samples=8, horizon=3, terminal_weight=0.0), vlad=VladConfig(fit_views=8, words=4), view_width=32,
                             view_height=24, similarity_prior=False, verify_arrival=False, epsilon=0.01, bayes_update=False)
    occupancy = field.occupancy("medium", config.robot_radius, config.occupancy_voxel, device=one_device)
    shared = occupancy.host_grid().copy()
    nav = Navigator(field.splats("medium").scene, field.goal_image("medium", one_device), field.camera, m.search_min, m.search_max, config,
                    device=one_device, occupancy=occupancy)
    goal = np.zeros(nav.belief.shape)
    goal[nav.belief.cell_index(np.array([2.4, -2.0])) // goal.shape[1], nav.belief.cell_index(np.array([2.4, -2.0])) % goal.shape[1]] = 1.0
    nav.belief.masses = goal
    robot = _RefusesPlusX(field, "medium", device=one_device)
    robot.refused = []
    controls = []
    for _ in range(12):
        u = nav.step(robot.observe(), robot.pose)
        controls.append(u)
        robot.apply(u)
    assert any(robot.refused), "no move toward +x was tried: the test saw no blocked move"
    for k in range(len(controls) - 1):
        if robot.refused[k]:
            assert not np.allclose(controls[k + 1], controls[k]), (k, controls[k])
    assert len(nav.blocked_moves) == sum(robot.refused[:-1]) and nav.mpc.blocked_cells
    assert nav.mpc.occupancy is not occupancy and nav.occupancy is occupancy and nav.last_mile.occupancy is occupancy
    np.testing.assert_array_equal(occupancy.host_grid(), shared)
    np.testing.assert_array_equal(occupancy.grid.numpy(), shared)
    assert nav.mpc.occupancy.host_grid().sum() > shared.sum()
