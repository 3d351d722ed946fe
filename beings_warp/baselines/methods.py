"""The rows of the paper's table, by name: a scene prior with an exploration strategy, or BEINGS.

    controller = build(name, navigator, field, task, seed)

`navigator` is the BEINGS Navigator of the episode (its renderer, VLAD,
occupancy and goal descriptor are the shared perception of every method);
BEINGS rows return it (reconfigured for the ablations), the others wrap it.
"""

from __future__ import annotations

from dataclasses import replace

from beings_warp.baselines.strategies import STRATEGIES
from beings_warp.navigation.free_space import FreeSpaceGrid
from beings_warp.navigation.navigator import NavigatorConfig
from beings_warp.navigation.priors import SemanticPrior, SplatPrior, VPRPrior

BEINGS_VARIANTS = {
    "3DGS+BEINGS": lambda c: c,
    "BEINGS w/o Bayes": lambda c: replace(c, bayes_update=False),  # the belief stays the prior
    "BEINGS w/o MC": lambda c: replace(c, mpc=replace(c.mpc, monte_carlo=False)),  # one-step primitives only
    "Random": lambda c: replace(c, mpc=replace(c.mpc, random=True)),  # both off
    "BEINGS (paper's J)": lambda c: NavigatorConfig.paper(
        mpc=c.mpc.as_paper(), vlad=c.vlad,
        view_width=c.view_width, view_height=c.view_height, prediction_voxel=c.prediction_voxel, prediction_lod=c.prediction_lod, cpu_threads=c.cpu_threads, seed=c.seed,
        near=c.near, far=c.far,
    ),  # the method as written, run with the caller's resources
}
PRIORED = {
    "VPR+Directly": ("VPR", "Directly"),
    "VPR+FB": ("VPR", "FB"),
    "Semantic+Directly": ("Semantic", "Directly"),
    "Semantic+FB": ("Semantic", "FB"),
    "Semantic+Stubborn": ("Semantic", "Stubborn"),
    "Semantic+Uniformly": ("Semantic", "Uniformly"),
    "3DGS+Directly": ("3DGS", "Directly"),
}
# the paper's order (its Table I), then the ablations
METHODS = tuple(PRIORED)[:7] + ("3DGS+BEINGS", "BEINGS w/o Bayes", "BEINGS w/o MC", "Random", "BEINGS (paper's J)")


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


def build(name: str, navigator, field, task: str, seed: int = 0):
    """The controller for `name`: the navigator itself for BEINGS rows, else a prior + strategy around it."""
    check([name])
    if name in BEINGS_VARIANTS:
        return navigator
    prior_name, strategy_name = PRIORED[name]
    nav = navigator
    m = field.manifest
    if prior_name == "VPR":
        prior = VPRPrior(nav.renderer, nav.extractor, nav.occupancy, nav.search_lo, nav.search_hi, nav.goal_descriptor, seed=0)
    elif prior_name == "Semantic":
        prior = SemanticPrior(field.ground_truth(task), nav.occupancy, nav.search_lo, nav.search_hi, field.task(task).goal, nav.belief)
    else:
        prior = SplatPrior(nav.renderer, nav.extractor, nav.occupancy, nav.search_lo, nav.search_hi, nav.goal_descriptor, nav.belief)
    grid = FreeSpaceGrid(nav.occupancy, m.search_min, m.search_max)
    return STRATEGIES[strategy_name](nav, prior, grid, nav.belief, nav.config, seed=seed)
