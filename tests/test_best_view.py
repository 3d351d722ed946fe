"""The arrival check's best view elsewhere (navigation/best_view.py): the local grid G, the cells apart, the prior's
best cells and the refined D, each against a plain enumeration on fresh random inputs; on a Navigator, the view
elsewhere lies apart, is no worse than the prior's samples that far and its D is a render's."""

import itertools

import numpy as np
import pytest

import beings_warp.evaluation.catalog as scenes
from beings_warp.navigation.best_view import BestViewConfig, cells_apart, local_offsets, refine_best_view, top_cells


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("BEINGS_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def test_the_local_grid_spans_a_third_of_the_cell_dz_and_half_a_heading_bin():
    rng = np.random.default_rng()
    cell, spacing, dz = float(rng.uniform(0.2, 1.0)), float(rng.uniform(0.2, 1.6)), float(rng.uniform(0.05, 0.5))
    config = BestViewConfig(xy_steps=3, heights=3, dz=dz, yaw_steps=5)
    got = local_offsets(cell, spacing, config)
    want = np.array(list(itertools.product([-cell / 3, 0, cell / 3], [-cell / 3, 0, cell / 3], [-dz, 0, dz],
                                           [-spacing / 2, -spacing / 4, 0, spacing / 4, spacing / 2])))
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert local_offsets(cell, spacing, BestViewConfig(xy_steps=1, heights=1, yaw_steps=1)).tolist() == [[0.0, 0.0, 0.0, 0.0]]
    for bad in ({"candidates": -1}, {"xy_steps": 0}, {"dz": float("nan")}):
        with pytest.raises(ValueError, match="BestViewConfig"):
            BestViewConfig(**bad)


def test_the_best_cells_are_those_of_least_d_and_never_occupied():
    rng = np.random.default_rng()
    m, yaws, k = int(rng.integers(10, 40)), int(rng.integers(1, 9)), int(rng.integers(1, 8))
    d = rng.uniform(0, 1, (m, yaws))
    free = rng.uniform(size=m) > 0.3
    free[0] = True
    got = top_cells(d, free, k)
    ranked = sorted((min(d[c]), c) for c in range(m) if free[c])[:k]
    assert [int(c) for c in got[:, 0]] == [c for _, c in ranked]
    assert all(int(h) == int(np.argmin(d[c])) for c, h in got)
    assert len(top_cells(d, np.zeros(m, bool), k)) == 0


def test_the_refined_view_is_the_least_d_pose_of_the_free_grid_in_the_box():
    rng = np.random.default_rng()
    samples = np.concatenate([rng.uniform(-2, 2, (4, 3)), rng.uniform(-np.pi, np.pi, (4, 1))], axis=1)
    offsets = local_offsets(0.5, np.pi / 4, BestViewConfig())
    target = samples[2] + offsets[int(rng.integers(len(offsets)))] + np.array([0.01, -0.01, 0.0, 0.0])
    lo, hi = np.array([-2.1, -2.1, -2.5]), np.array([2.1, 2.1, 2.5])
    blocked_centre = samples[1, :3]

    def occupied(points):
        return np.linalg.norm(points - blocked_centre, axis=1) < 0.3

    def d_of(poses):  # a dissimilarity of our own: the distance to the target, yaw wrapped
        dyaw = (poses[:, 3] - target[3] + np.pi) % (2 * np.pi) - np.pi
        return np.linalg.norm(poses[:, :3] - target[:3], axis=1) + 0.1 * np.abs(dyaw)

    seen = []
    pose, d = refine_best_view(lambda p: seen.append(p.copy()) or p, d_of, samples, offsets, occupied, lo, hi)
    every = []
    for s, o in itertools.product(samples, offsets):
        p = s + o
        p[3] = (p[3] + np.pi) % (2 * np.pi) - np.pi
        if np.all((p[:3] >= lo) & (p[:3] <= hi)) and not occupied(p[None, :3])[0]:
            every.append(p)
    every = np.array(every)
    assert len(seen[0]) == len(every)
    best = every[np.argmin(d_of(every))]
    np.testing.assert_allclose(pose, best, atol=1e-12)
    assert d == pytest.approx(float(d_of(best[None])[0]))
    assert not occupied(seen[0][:, :3]).any() and np.all((seen[0][:, :3] >= lo) & (seen[0][:, :3] <= hi))
    with pytest.raises(ValueError, match="no candidate pose"):
        refine_best_view(lambda p: p, d_of, samples, offsets, lambda pts: np.ones(len(pts), bool), lo, hi)


def test_cells_apart_are_those_farther_than_the_radius_in_xy():
    rng = np.random.default_rng()
    centres, here, apart = rng.uniform(-5, 5, (50, 3)), rng.uniform(-5, 5, 4), float(rng.uniform(0.5, 4))
    want = [np.sqrt((c[0] - here[0]) ** 2 + (c[1] - here[1]) ** 2) > apart for c in centres]
    assert cells_apart(centres, here, apart).tolist() == want


def test_the_best_view_elsewhere_lies_apart_and_is_a_renders_d(one_device):
    from beings_warp.navigation.navigator import Navigator, NavigatorConfig
    from beings_warp.navigation.similarity import VladConfig

    field = scenes.load("test-field", spacing=0.3)
    m = field.manifest
    apart = 2.0
    config = NavigatorConfig(vlad=VladConfig(fit_views=16, words=4), prior_yaws=4,
                             best_view=BestViewConfig(candidates=3, apart=apart, xy_steps=3, heights=1, yaw_steps=1))
    nav = Navigator(field.splats("medium").scene, field.goal_image("medium", one_device), field.camera, m.search_min, m.search_max, config, device=one_device)
    here = np.array(field.task("medium").goal, dtype=np.float64)
    pose, d_else = nav.best_view_elsewhere(here)
    d_here = nav.least_d_around(here)
    assert not nav.occupancy.occupied(pose[None, :3])[0]
    assert np.hypot(*(pose[:2] - here[:2])) > apart - np.sqrt(2) * config.belief_cell / 3  # a cell centre beyond apart, moved by G

    def rendered_d(p):  # the reference: the pose rendered and described on its own, D = (1 - cos) / 2 of unit descriptors
        desc = nav.extractor.describe(nav.renderer.render(np.asarray(p)[None]).rgb).numpy()[0]
        goal = nav.goal_descriptor.numpy().ravel()
        return (1 - float(desc @ goal) / (np.linalg.norm(desc) * np.linalg.norm(goal))) / 2

    assert d_else == pytest.approx(rendered_d(pose), abs=1e-5)
    assert d_here <= rendered_d(here) + 1e-5  # the zero offset is among G
    # no worse than the prior's best sample among the free cells that far (G holds the zero offset)
    poses, dis, free = nav._prior_samples
    centres = poses.reshape(len(dis), -1, 4)[:, 0]
    far = free & (np.hypot(centres[:, 0] - here[0], centres[:, 1] - here[1]) > apart)
    assert d_else <= dis[far].min() + 1e-5
    off = Navigator(field.splats("medium").scene, field.goal_image("medium", one_device), field.camera, m.search_min, m.search_max,
                    NavigatorConfig(vlad=VladConfig(fit_views=16, words=4), prior_yaws=4, best_view=BestViewConfig(candidates=0)), device=one_device)
    assert off.best_view_elsewhere(here) is None
    everywhere = Navigator(field.splats("medium").scene, field.goal_image("medium", one_device), field.camera, m.search_min, m.search_max,
                           NavigatorConfig(vlad=VladConfig(fit_views=16, words=4), prior_yaws=4, best_view=BestViewConfig(candidates=3, apart=100.0)),
                           device=one_device)
    assert everywhere.best_view_elsewhere(here) is None  # no cell that far


def test_an_arrival_stands_where_localised_e_here_is_within_the_margin_of_the_rivals():
    """arrival_localised: E_here <= E_rival + margin, each E the least the CEM finds near that pose, on random values."""
    from beings_warp.navigation.navigator import arrival_localised

    rng = np.random.default_rng()
    for _ in range(50):
        here, rival = rng.uniform(-3, 3, 4), rng.uniform(-3, 3, 4)
        e = {tuple(here): rng.uniform(0, 0.2), tuple(rival): rng.uniform(0, 0.2)}
        margin = rng.uniform(0, 0.05)
        asked = []
        stands = arrival_localised(lambda p: asked.append(tuple(p)) or e[tuple(p)], here, rival, margin)
        assert stands == (e[tuple(here)] <= e[tuple(rival)] + margin) and set(asked) == {tuple(here), tuple(rival)}
