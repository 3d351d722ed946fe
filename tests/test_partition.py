"""The issue's scenario (issue #40): a full-height partition between the start and the goal, which lies behind it out of
view, with a doorway at one end. BEINGS must go round through the doorway; with a cost-to-go that crossed walls at a
price (10x their length, under what the way round adds here) it drove to the partition and stayed pressed against it
for all 50 steps."""

from pathlib import Path

import numpy as np
import pytest

import beings_warp.evaluation.catalog as scenes
from beings_warp.evaluation.sim import run_episode
from beings_warp.navigation.mpc import MPCConfig
from beings_warp.navigation.navigator import NavigatorConfig
from beings_warp.navigation.similarity import VladConfig

ASSETS = Path(__file__).resolve().parents[1] / "scenes" / "assets"
DOORWAY_Y = 2.5  # the partition (x = 0) reaches from the -y wall to here; the doorway is y 2.5..4.5
MANIFEST = """# A room split by a full-height partition (x = 0, y -4.5..2.5) with a 2 m doorway at its +y end; the goal behind it.
name = "partition"
seed = 5
splat_spacing = 0.12

[room]
min = [-3.0, -4.5, 0.0]
max = [3.0, 4.5, 2.0]
floor = { texture = "gravel", colour = [0.80, 0.74, 0.66], tile = 1.5 }
ceiling = { colour = [0.92, 0.92, 0.88], spacing = 0.2 }
wall_px = { texture = "brick", colour = [0.85, 0.50, 0.40], tile = 1.0 }
wall_py = { texture = "grass", colour = [0.45, 0.75, 0.70], tile = 0.8 }
wall_nx = { texture = "gravel", colour = [0.55, 0.62, 0.85], tile = 1.2 }
wall_ny = { texture = "brick", colour = [0.90, 0.85, 0.55], tile = 0.7 }

[[pictures]]
image = "astronaut"
wall = "px"
centre = [-3.0, 1.1]
size = [1.4, 1.2]

[[pictures]]
image = "hubble"
wall = "nx"
centre = [-3.0, 1.1]
size = [1.4, 1.2]

[[pictures]]
image = "chelsea"
wall = "py"
centre = [0.0, 1.1]
size = [1.5, 1.0]

[[boxes]]
id = "partition"
class = "partition"
centre = [0.0, -1.0]
size = [0.1, 7.0, 2.0]
material = { texture = "grass", colour = [0.6, 0.6, 0.62], tile = 0.5 }

[search]
min = [-2.7, -4.2, 0.6]
max = [2.7, 4.2, 1.5]
cell = 0.5

[robot]
radius = 0.25

[camera]
width = 64
height = 48
fov = 90.0

[tasks.behind]
description = "the goal behind the partition, out of view from the start; the way is round through the doorway"
start = [-1.5, -3.5, 1.0, 0.0]
goal = [1.7, -3.0, 1.1, 0.0]
obstacles = []
"""


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


@pytest.fixture(scope="module")
def field(tmp_path_factory):
    folder = tmp_path_factory.mktemp("partition")
    (folder / "assets").symlink_to(ASSETS)
    (folder / "partition.toml").write_text(MANIFEST)
    return scenes.load(folder / "partition.toml")


def test_the_room_is_the_issues_scenario(field):
    """The partition is full height and the goal behind it: the ground truth's shortest path goes through the
    doorway, more than twice the straight line."""
    truth = field.ground_truth("behind")
    start, goal = np.array(field.task("behind").start), np.array(field.task("behind").goal)
    line = np.linspace(start[:3], goal[:3], 50)
    assert truth.collides(line).any()  # the straight way is through the partition
    for z in (0.3, 1.0, 1.7):
        assert truth.collides(np.array([[0.0, 0.0, z], [0.0, -4.0, z]])).all()  # at every height
    path = truth.shortest_path()
    assert path.length > 2 * np.linalg.norm(goal[:2] - start[:2]) and path.waypoints[:, 1].max() > DOORWAY_Y


@pytest.mark.parametrize("seed", [0, 1])
def test_beings_goes_round_the_partition_through_its_doorway(field, one_device, seed):
    """The whole loop on a coarse room (12 cm splats, 64 x 48 views, N = 16, K = 4, the default config otherwise):
    the goal in view at the end by the ground truth, within the 50 steps; the path crosses x = 0 in the doorway only."""
    config = NavigatorConfig(mpc=MPCConfig(num_samples=16, horizon=4), vlad=VladConfig(fit_views=64))
    rec = run_episode(field, "behind", config, device=one_device, seed=seed, max_steps=50)
    poses = np.array(rec.poses)
    assert rec.success, (rec.steps, poses[-1].tolist(), rec.navigation_error)
    assert rec.steps <= 50
    side = np.sign(poses[:, 0])
    crossings = np.flatnonzero(side[1:] != side[:-1])
    assert len(crossings) >= 1, "never reached the goal's side"
    for k in crossings:  # every step across x = 0 is in the doorway
        assert min(poses[k, 1], poses[k + 1, 1]) > DOORWAY_Y, (k, poses[k].tolist(), poses[k + 1].tolist())
    assert poses[-1, 0] > 0.5
