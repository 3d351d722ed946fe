"""The rows of the paper's table, by name: a scene prior with an exploration strategy, or BEINGS.

    controller = build(name, navigator, field, task, seed)

`navigator` is the BEINGS Navigator of the episode (its renderer, VLAD,
occupancy and goal descriptor are the shared perception of every method);
BEINGS rows return it (reconfigured for the ablations), the others wrap it.

The paper's rows under the paper's names (Sec. V-A) are the baselines as it
describes them: Directly drives a straight line at its prior's estimate (no
path planning; the simulator blocks and charges its collisions); FB, Stubborn
and Uniformly explore an occupancy grid built from the robot's own depth
(observed_grid.py), not from the map; the VPR and Semantic priors have no
3DGS, so no rendered last mile: they stop at D < epsilon (or, Directly, at
their estimate); only 3DGS+Directly keeps the last-mile descent. The VPR
database is a capture walk drawn per trial (`VPR_CAMERA`); the semantic prior
knows only the goal image's label fractions (`segment_goal`) and the 0.2 m
top-down label grid. The "<row>+planner" rows are the helped versions: the
same priors, paths through the map's FreeSpaceGrid, and the last mile.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from beings_warp.baselines.observed_grid import ObservedGrid, ObservedGridConfig
from beings_warp.baselines.strategies import STRATEGIES
from beings_warp.navigation.free_space import FreeSpaceGrid
from beings_warp.navigation.navigator import NavigatorConfig
from beings_warp.navigation.priors import SemanticPrior, SplatPrior, VPRPrior
from beings_warp.render.camera import Camera

BEINGS_VARIANTS = {
    "3DGS+BEINGS": lambda c: c,
    # the paper's ablations: no belief in J at all (the MC-MPC resamples by image similarity alone) ...
    "BEINGS w/o Bayes": lambda c: replace(c, bayes_update=False, mpc=replace(c.mpc, use_belief=False)),
    # ... and the belief without sampling or resampling (one-step primitives scored with P and V)
    "BEINGS w/o MC": lambda c: replace(c, mpc=replace(c.mpc, monte_carlo=False)),
    "Random": lambda c: replace(c, mpc=replace(c.mpc, random=True)),  # both off
    "BEINGS (paper's J)": lambda c: NavigatorConfig.paper(
        mpc=c.mpc.as_paper(), vlad=c.vlad,
        view_width=c.view_width, view_height=c.view_height, prediction_voxel=c.prediction_voxel, prediction_lod=c.prediction_lod, cpu_threads=c.cpu_threads, seed=c.seed,
        near=c.near, far=c.far,
    ),  # the method as written, run with the caller's resources
    "BEINGS fixed prior": lambda c: replace(c, bayes_update=False),  # the belief in J, never revised (not the paper's ablation)
}
PAPER_ROWS = {
    "VPR+Directly": ("VPR", "Directly"),
    "VPR+FB": ("VPR", "FB"),
    "Semantic+Directly": ("Semantic", "Directly"),
    "Semantic+FB": ("Semantic", "FB"),
    "Semantic+Stubborn": ("Semantic", "Stubborn"),
    "Semantic+Uniformly": ("Semantic", "Uniformly"),
    "3DGS+Directly": ("3DGS", "Directly"),
}
PLANNER_SUFFIX = "+planner"
# name -> (prior, strategy, helped): helped rows plan through the map's FreeSpaceGrid and keep the last mile
PRIORED = {name: (p, s, False) for name, (p, s) in PAPER_ROWS.items()} | {
    name + PLANNER_SUFFIX: (p, s, True) for name, (p, s) in PAPER_ROWS.items()
}
# the paper's order (its Table I), then the BEINGS rows, then the helped baselines
METHODS = tuple(PAPER_ROWS) + ("3DGS+BEINGS", "BEINGS w/o Bayes", "BEINGS w/o MC", "Random", "BEINGS (paper's J)", "BEINGS fixed prior") + tuple(
    name + PLANNER_SUFFIX for name in PAPER_ROWS
)
VPR_CAMERA = Camera.from_fov(256, 192, 70.0)  # the capture's camera: another field of view and size than the robot's
VPR_IMAGES = 534  # the paper's database size
SEGMENTER_SIZE = (64, 48)  # the goal image's label render (width, height)


def check(names) -> list[str]:
    names = list(names)
    bad = [n for n in names if n not in METHODS]
    if bad:
        raise ValueError(f"unknown method(s) {', '.join(map(repr, bad))}; known: {', '.join(METHODS)}")
    return names


def navigator_config(name: str, config: NavigatorConfig) -> NavigatorConfig:
    """The Navigator config a method's episode is built with (BEINGS variants change it; priors need no belief prior)."""
    check([name])
    if name in BEINGS_VARIANTS:
        return BEINGS_VARIANTS[name](config)
    return replace(config, similarity_prior=False)


def segment_goal(truth, goal_pose, size: tuple[int, int] = SEGMENTER_SIZE) -> dict[str, float]:
    """What a segmenter gives of the goal image: label name -> fraction of its pixels, from the ground truth's
    semantic render at the goal pose (labels seen by no pixel left out)."""
    labels = truth.semantic_render(np.asarray(goal_pose, float), *size, camera=truth.goal_view).ravel()
    labels = labels[labels >= 0]
    counts = np.bincount(labels, minlength=len(truth.names))
    return {truth.names[i]: float(counts[i]) / (size[0] * size[1]) for i in np.flatnonzero(counts)}


def semantic_prior(field, task: str, occupancy, search_lo, search_hi, belief, goal_camera=None) -> SemanticPrior:
    """The task's SemanticPrior: the goal image's label fractions (`segment_goal`, the one place the goal pose is
    read, through the goal image's camera) and the 0.2 m top-down label grid; the prior itself gets neither the pose
    nor the ground truth."""
    truth = field.ground_truth(task, goal_camera)
    fractions = segment_goal(truth, field.task(task).goal)
    fov = np.radians(truth.goal_view.fov_x_deg)  # the cones of what the goal image saw
    return SemanticPrior(fractions, truth.semantic_map(0.2), occupancy, search_lo, search_hi, belief, fov=fov)


def vpr_prior(nav, scene, render_config, seed: int) -> VPRPrior:
    """The trial's VPRPrior: a capture walk of VPR_IMAGES poses seeded by `seed`, rendered through VPR_CAMERA and
    described like the goal image (the navigator's describe_images)."""
    from beings_warp.render.renderer import Renderer

    capture = Renderer(scene, VPR_CAMERA, str(nav.device), render_config, cpu_threads=nav.config.cpu_threads)
    return VPRPrior(capture, nav.describe_images, nav.occupancy, nav.search_lo, nav.search_hi, nav.goal_descriptor, size=VPR_IMAGES, seed=seed)


def build(name: str, navigator, field, task: str, seed: int = 0, goal_camera=None):
    """The controller for `name`: the navigator itself for BEINGS rows, else a prior + strategy around it (the semantic
    prior segments the goal image as `goal_camera`, default the scene's, took it)."""
    check([name])
    if name in BEINGS_VARIANTS:
        return navigator
    prior_name, strategy_name, helped = PRIORED[name]
    nav = navigator
    m = field.manifest
    if prior_name == "VPR":
        prior = vpr_prior(nav, field.splats(task).scene, nav.renderer.config, seed)
    elif prior_name == "Semantic":
        prior = semantic_prior(field, task, nav.occupancy, nav.search_lo, nav.search_hi, nav.belief, goal_camera)
    else:
        prior = SplatPrior(nav.renderer, nav.extractor, nav.occupancy, nav.search_lo, nav.search_hi, nav.goal_descriptor, nav.belief)
    if helped:
        grid = FreeSpaceGrid(nav.occupancy, m.search_min, m.search_max)
    elif strategy_name == "Directly":
        grid = None  # a straight line, no path planning
    else:
        grid = ObservedGrid(m.search_min, m.search_max, ObservedGridConfig(robot_radius=nav.config.robot_radius))
    last_mile = helped or prior_name == "3DGS"  # only the 3DGS renders the last-mile descent
    return STRATEGIES[strategy_name](nav, prior, grid, nav.belief, nav.config, seed=seed, last_mile=last_mile)
