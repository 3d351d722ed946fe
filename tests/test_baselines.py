"""The paper's baselines as it describes them (Sec. V-A): the occupancy grid the robot observes from its own depth,
Directly's straight line into an obstacle (its collisions blocked and charged) beside the +planner row that goes
round, a semantic prior that never sees the goal pose, and the VPR database as a capture walk."""

import inspect
import shutil
from pathlib import Path

import numpy as np
import pytest

import beings_warp.evaluation.catalog as scenes
from beings_warp.baselines import methods
from beings_warp.baselines.observed_grid import FREE, OCCUPIED, UNKNOWN, ObservedGrid, ObservedGridConfig
from beings_warp.evaluation.sim import CameraGap, run_episode
from beings_warp.navigation.belief import GridBelief
from beings_warp.navigation.mpc import MPCConfig
from beings_warp.navigation.navigator import NavigatorConfig
from beings_warp.navigation.priors import SemanticPrior, capture_walk
from beings_warp.navigation.similarity import VladConfig
from beings_warp.render.camera import Camera

ASSETS = Path(__file__).resolve().parents[1] / "scenes" / "assets"
# a 6 m x 4 m room, one block in the middle of the line from the start to a goal facing the picture
MANIFEST = """
name = "block-room"
splat_spacing = 0.2
[room]
min = [-3.0, -2.0, 0.0]
max = [3.0, 2.0, 2.0]
floor = { texture = "gravel", colour = [0.80, 0.74, 0.66], tile = 1.5 }
wall_px = { texture = "brick", colour = [0.85, 0.50, 0.40], tile = 1.0 }
wall_py = { texture = "grass", colour = [0.45, 0.75, 0.70], tile = 0.8 }
wall_nx = { texture = "gravel", colour = [0.55, 0.62, 0.85], tile = 1.2 }
wall_ny = { texture = "brick", colour = [0.90, 0.85, 0.55], tile = 0.7 }
[[pictures]]
image = "astronaut"
wall = "px"
centre = [0.0, 1.1]
size = [1.4, 1.2]
[[obstacles]]
id = "block"
centre = [0.0, 0.0]
size = [0.6, 0.6, 1.5]
material = { texture = "grass", colour = [0.6, 0.6, 0.62], tile = 0.5 }
[search]
min = [-2.7, -1.7, 0.3]
max = [2.7, 1.7, 1.7]
cell = 0.5
[robot]
radius = 0.25
[camera]
width = 64
height = 48
fov = 90.0
[tasks.blocked]
start = [-2.0, 0.0, 1.0, 0.0]
goal = [1.9, 0.0, 1.1, 0.0]
obstacles = ["block"]
[tasks.other]
start = [-2.0, 0.0, 1.0, 0.0]
goal = [-1.8, 1.0, 1.1, 3.14159265]
obstacles = ["block"]
"""


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    folder = tmp_path_factory.mktemp("block-room")
    shutil.copytree(ASSETS, folder / "assets")
    (folder / "room.toml").write_text(MANIFEST)
    return scenes.load(folder / "room.toml")


# ---------------------------------------------------------------- the observed grid
def _robot_frame(grid: ObservedGrid, pose) -> tuple[np.ndarray, np.ndarray]:
    """Cell centres as (forward, left) metres from the pose."""
    c = grid.centres - np.asarray(pose[:2])
    cy, sy = np.cos(pose[3]), np.sin(pose[3])
    return c[..., 0] * cy + c[..., 1] * sy, -c[..., 0] * sy + c[..., 1] * cy


def test_a_wall_in_a_synthetic_depth_image_marks_the_right_cells():
    """A constant depth D is a wall facing the camera at distance D (camera depth is z along the view axis): the
    cells on that wall segment (|left| <= D tan(fov/2)) are occupied, the cone in front of it free, behind it and
    outside the cone unknown; frontiers and inflation by their definitions."""
    rng = np.random.default_rng()
    cam = Camera.from_fov(160, 120, 90.0)
    cfg = ObservedGridConfig(cell=0.1, stride=1, max_range=4.0, robot_radius=0.25)
    pose = np.array([*rng.uniform(-0.5, 0.5, 2), 1.0, rng.uniform(-np.pi, np.pi)])
    dist = rng.uniform(1.2, 2.5)
    grid = ObservedGrid([-4.0, -4.0, 0.0], [4.0, 4.0, 2.0], cfg)
    assert (grid.state == UNKNOWN).all()
    grid.update(np.full((cam.height, cam.width), dist), pose, cam)
    f, left = _robot_frame(grid, pose)
    half = dist * np.tan(np.radians(45.0))
    to_wall = np.hypot(f - dist, np.maximum(np.abs(left) - half, 0.0))  # centre to the wall segment
    occ = grid.state == OCCUPIED
    on_wall = (np.abs(f - dist) < 0.3 * cfg.cell) & (np.abs(left) < 0.8 * half)  # the wall runs well through these
    assert on_wall.sum() >= 10 and occ[on_wall].all()
    assert (to_wall[occ] <= cfg.cell * np.sqrt(0.5) + 1e-9).all()  # nothing off the wall
    ahead = (f > 0.3) & (f < dist - 2 * cfg.cell) & (np.abs(left) < f - cfg.cell)
    assert (grid.state[ahead] == FREE).all()
    r = np.hypot(f, left)
    behind = f > dist + cfg.cell
    outside = (np.abs(left) > np.maximum(f, 0.0) + cfg.cell) & (r > cfg.robot_radius + cfg.cell)
    assert (grid.state[behind | outside] == UNKNOWN).all()
    assert (grid.state[r < cfg.robot_radius - cfg.cell] == FREE).all()  # the robot's footprint

    state, inside = grid.state, grid.inside
    ref = np.zeros_like(inside)
    for i in range(state.shape[0]):
        for j in range(state.shape[1]):
            nbs = [(i + a, j + b) for a, b in ((1, 0), (-1, 0), (0, 1), (0, -1)) if 0 <= i + a < state.shape[0] and 0 <= j + b < state.shape[1]]
            ref[i, j] = inside[i, j] and state[i, j] == FREE and any(state[n] == UNKNOWN for n in nbs)
    np.testing.assert_array_equal(grid.frontiers(), ref)
    oi = np.argwhere(occ)
    idx = np.indices(occ.shape).reshape(2, -1).T
    near = (((idx[:, None, :] - oi[None]) ** 2).sum(-1) <= 9).any(1).reshape(occ.shape)  # ceil(0.25 / 0.1) = 3 cells
    np.testing.assert_array_equal(grid.blocked, near)

    # a path to a point behind the wall goes round it through cells a path may use
    goal = pose[:2] + (dist + 0.8) * np.array([np.cos(pose[3]), np.sin(pose[3])])
    path = grid.path(pose, goal)
    assert all(grid.free[grid.index(p)] for p in path[:-1]) and np.allclose(path[-1], goal)
    assert np.max(np.abs(np.array([[-np.sin(pose[3]), np.cos(pose[3])]]) @ (path - pose[:2]).T)) > half  # past a wall end


def test_no_surface_within_range_frees_the_cone_up_to_the_range():
    cam = Camera.from_fov(80, 60, 90.0)
    cfg = ObservedGridConfig(cell=0.1, stride=1, max_range=2.0)
    grid = ObservedGrid([-4.0, -4.0, 0.0], [4.0, 4.0, 2.0], cfg)
    pose = np.array([0.0, 0.0, 1.0, 0.0])
    depth = np.zeros((cam.height, cam.width))
    depth[:, : cam.width // 2] = 7.0  # beyond the range on the left half of the image (the robot's right)
    grid.update(depth, pose, cam)
    f, left = _robot_frame(grid, pose)
    assert not (grid.state == OCCUPIED).any()
    r = np.hypot(f, left)
    assert (grid.state[(f > 0.3) & (r < 1.8) & (np.abs(left) < f - 0.1)] == FREE).all()
    assert (grid.state[r > 2.1] == UNKNOWN).all()
    with pytest.raises(ValueError, match=r"depth image: shape \(10, 10\) is not the camera's"):
        grid.update(np.zeros((10, 10)), pose, cam)
    with pytest.raises(ValueError, match="ObservedGridConfig.band"):
        ObservedGridConfig(band=(0.3, -0.3))


# ------------------------------------------------------------------ Directly
def test_directly_drives_into_the_block_on_its_line_and_the_planner_row_goes_round(room, one_device):
    """3DGS+Directly (the paper's): straight at its estimate past the block, so the simulator stops it at the block
    and charges every push (1000 each); 3DGS+Directly+planner follows the map's free-space path round it."""
    config = NavigatorConfig(mpc=MPCConfig(num_samples=8, horizon=2), vlad=VladConfig(fit_views=32))
    runs = {}
    for method in ("3DGS+Directly", "3DGS+Directly+planner"):
        seen = []
        runs[method] = run_episode(room, "blocked", config, device=one_device, seed=0, max_steps=14, camera_gap=CameraGap(), method=method,
                                   on_step=lambda step, robot, nav, info, seen=seen: seen.append(nav))
        runs[method + " controller"] = seen[0]
    honest, helped = runs["3DGS+Directly"], runs["3DGS+Directly+planner"]
    est = runs["3DGS+Directly controller"].goal
    assert est[0] > 0.6 and abs(est[1]) < 0.25  # the estimate lies beyond the block, on the start's line through it
    assert runs["3DGS+Directly controller"].grid is None and not runs["3DGS+Directly controller"].wants_depth
    x = np.array(honest.poses)[:, 0]
    assert honest.collisions >= 3 and x.max() < -0.3 - 0.25 + 1e-6  # stuck at the block's face
    assert honest.path_cost == pytest.approx(50 * honest.distance + 1000 * honest.collisions)
    assert helped.collisions == 0 and np.array(helped.poses)[:, 0].max() > 0.3 + 0.25


# ------------------------------------------------------------- semantic prior
def test_the_semantic_prior_cannot_see_the_goal_pose(room, monkeypatch):
    """Its constructor takes label fractions and a map, no pose and no ground truth; and the estimate is a function
    of those alone: two tasks of one room whose goal images give the same label fractions get the same scores,
    however far apart their goal poses are (a prior handed the pose would tell them apart), while the real
    segmenter's fractions of the two goal images give two different estimates, each facing its goal's wall."""
    params = inspect.signature(SemanticPrior).parameters
    assert not [p for p in params if "pose" in p or p in ("goal", "truth", "ground_truth", "task")]
    assert list(params)[:2] == ["goal_fractions", "semantic_map"]
    m = room.manifest
    lo, hi = np.array(m.search_min), np.array(m.search_max)
    belief = GridBelief.uniform(lo, hi, 0.5)
    occ = {t: room.occupancy(t) for t in ("blocked", "other")}

    def prior(task):
        return methods.semantic_prior(room, task, occ[task], lo, hi, belief)

    real = {t: prior(t) for t in ("blocked", "other")}
    goals = {t: np.array(room.task(t).goal) for t in real}
    assert np.linalg.norm(goals["blocked"][:2] - goals["other"][:2]) > 3.0
    for t, p in real.items():  # each faces the wall its goal image shows (within 45 degrees)
        assert abs(np.angle(np.exp(1j * (p.estimate().pose[3] - goals[t][3])))) <= np.radians(45.0) + 1e-9, t
    assert "picture_astronaut" in real["blocked"].goal_labels and "picture_astronaut" not in real["other"].goal_labels
    assert np.linalg.norm(real["blocked"].estimate().pose[:2] - real["other"].estimate().pose[:2]) > 1.0

    names = room.ground_truth("blocked").names
    # the segmenter: pixel fractions of the ground truth's label render at the goal pose (a plain count)
    fr = methods.segment_goal(room.ground_truth("blocked"), goals["blocked"], (16, 12))
    lab = room.ground_truth("blocked").semantic_render(goals["blocked"], 16, 12)
    for name, v in fr.items():
        assert v == pytest.approx(np.mean(lab == names.index(name)))
    assert sum(fr.values()) == pytest.approx(1.0)

    rng = np.random.default_rng()
    share = rng.dirichlet(np.ones(4)) * 0.9
    fixed = dict(zip(rng.choice([n for n in names if n != "floor"], 4, replace=False).tolist(), share.tolist()))
    monkeypatch.setattr(methods, "segment_goal", lambda truth, pose, size=methods.SEGMENTER_SIZE: dict(fixed))
    same = {t: prior(t) for t in ("blocked", "other")}
    np.testing.assert_array_equal(same["blocked"].scores, same["other"].scores)
    np.testing.assert_array_equal(same["blocked"].estimate().pose, same["other"].estimate().pose)

    with pytest.raises(ValueError, match="label 'unicorn' is not one of the semantic map's"):
        SemanticPrior({"unicorn": 0.5}, room.ground_truth("blocked").semantic_map(0.2), occ["blocked"], lo, hi, belief)


def test_the_semantic_score_of_a_view_cone_facing_a_picture():
    """A wall of label A across x = 5 with a picture B on it for |y - 5| <= w, seen from (x0, 5) facing +x: a ray
    at angle t meets B where |(5 - x0) tan t| < w, so h(B) = that share of the rays, h(A) the rest, and
    score = min(g'(B), h(B)) + min(g'(A), h(A)) with g' the goal's fractions without floor and ceiling."""
    from beings_warp.evaluation.ground_truth import SemanticMap
    from beings_warp.navigation.priors import goal_label_shares, semantic_score, view_cone_labels

    rng = np.random.default_rng()
    w, x0, rays = rng.uniform(0.3, 0.9), rng.uniform(1.5, 3.5), 64
    cell = 0.1
    labels = np.zeros((60, 100), np.int32)  # floor, 6 m x 10 m
    labels[50] = 2  # label A on the column x in [5.0, 5.1)
    yc = (np.arange(100) + 0.5) * cell
    labels[50, np.abs(yc - 5.0) <= w] = 3  # B
    names = ("floor", "ceiling", "A", "B")
    smap = SemanticMap(labels, names, ("floor", "ceiling", "wall", "picture"), (0.0, 0.0), cell)
    pose = np.array([[x0, 5.0, 1.0, 0.0]])
    cone = view_cone_labels(smap, pose, np.radians(90.0), 6.0, rays)
    t = np.radians(90.0) * ((np.arange(rays) + 0.5) / rays - 0.5)
    on_b = np.abs((5.0 - x0) * np.tan(t)) < w
    edge = np.abs(np.abs((5.0 - x0) * np.tan(t)) - w) < cell  # rays that graze the picture's edge cells may go either way
    np.testing.assert_array_equal(cone[0][~edge], np.where(on_b, 3, 2)[~edge])
    fractions = {"floor": 0.2, "ceiling": 0.2, "A": 0.6 * (1 - (b := rng.uniform(0.1, 0.9))), "B": 0.6 * b}
    g = goal_label_shares(fractions, names)
    np.testing.assert_allclose(g, [0.0, 0.0, 1 - b, b])
    h_b, h_a = np.mean(cone[0] == 3), np.mean(cone[0] == 2)
    assert semantic_score(g, cone)[0] == pytest.approx(min(b, h_b) + min(1 - b, h_a))
    assert view_cone_labels(smap, pose, np.radians(90.0), 1.0, rays)[0].tolist() == [-1] * rays  # nothing within 1 m


# -------------------------------------------------------------- VPR database
def test_the_vpr_database_is_a_capture_walk_through_free_space(room):
    occ = room.occupancy("blocked")
    m = room.manifest
    lo, hi = np.array(m.search_min), np.array(m.search_max)
    walks = [capture_walk(occ, lo, hi, 534, np.random.default_rng(s), spacing=0.3, heights=(1.2, 1.6)) for s in (1, 2, 1)]
    np.testing.assert_array_equal(walks[0], walks[2])  # seeded
    assert np.abs(walks[0][:, :2] - walks[1][:, :2]).max() > 1.0  # another trial, another walk
    gt = room.ground_truth("blocked")
    for w in walks[:2]:
        assert w.shape == (534, 4)
        assert ((w[:, 2] >= 1.2) & (w[:, 2] <= 1.6)).all()
        assert ((w[:, :2] >= lo[:2]) & (w[:, :2] <= hi[:2])).all()
        assert not occ.occupied(w[:, :3]).any() and not gt.collides(w[:, :3]).any()
        steps = np.diff(w[:, :2], axis=0)
        np.testing.assert_allclose(np.linalg.norm(steps, axis=1), 0.3, atol=1e-9)  # connected, ~0.3 m apart
        for a, b in zip(w[:-1, :3], w[1:, :3]):
            assert not gt.segment_collides(a, b, radius=0.0)
        heading = np.arctan2(steps[:, 1], steps[:, 0])
        off = np.abs(np.angle(np.exp(1j * (w[1:, 3] - heading))))
        assert np.median(off) < 0.5  # looking along the walk, with jitter
        assert np.ptp(w[:, 0]) > 3.0 and np.ptp(w[:, 1]) > 2.0  # it covers the room


def test_the_paper_rows_and_the_helped_rows():
    rows = methods.METHODS
    assert rows[:7] == ("VPR+Directly", "VPR+FB", "Semantic+Directly", "Semantic+FB", "Semantic+Stubborn", "Semantic+Uniformly", "3DGS+Directly")
    assert rows[7] == "3DGS+BEINGS" and rows[-7:] == tuple(r + "+planner" for r in rows[:7])
    assert methods.PRIORED["Semantic+FB"] == ("Semantic", "FB", False) and methods.PRIORED["Semantic+FB+planner"] == ("Semantic", "FB", True)


@pytest.mark.parametrize("method", ["Semantic+FB", "VPR+FB", "Semantic+Stubborn", "Semantic+Uniformly"])
def test_observed_rows_take_the_robots_depth_and_stop_at_epsilon(room, one_device, method):
    """The exploring rows in a short episode: the simulator hands the strategy its depth each step (the grid grows
    from it); no last mile without the 3DGS (stages search / reached only)."""
    config = NavigatorConfig(mpc=MPCConfig(num_samples=8, horizon=2), vlad=VladConfig(fit_views=32))
    known = []
    rec = run_episode(room, "blocked", config, device=one_device, seed=0, max_steps=4, camera_gap=CameraGap.realistic(), method=method,
                      on_step=lambda step, robot, nav, info: known.append((nav.grid.updates, int((nav.grid.state != UNKNOWN).sum()))))
    assert [u for u, _ in known] == list(range(1, len(known) + 1))
    assert known[0][1] > 100 and known[-1][1] >= known[0][1]
    assert set(rec.stages) <= {"search", "reached"}
