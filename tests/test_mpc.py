"""Importance weights and systematic resampling, q from D, the rollout and cost kernels, the paper's J, and an MPC
that lowers its cost on a small room."""

import re

import numpy as np
import pytest
import warp as wp

from beings_warp import Camera, Renderer
from beings_warp.kernels import mpc as mk
from beings_warp.navigation.belief import GridBelief
from beings_warp.navigation.motion import BlimpModel, blimp_step_warp
from beings_warp.navigation.mpc import (
    MonteCarloMPC,
    MPCConfig,
    importance_weights,
    rollout_cost_parameters,
    systematic_resample,
)
from beings_warp.navigation.similarity import VladConfig, VladExtractor, dissimilarity
from beings_warp.scene.occupancy import Occupancy
from beings_warp.scene.synthetic import demo_room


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
    # an offset drawn ahead gives the indices the rng's own draw would
    seed = int(rng.integers(1 << 30))
    offset = float(np.random.default_rng(seed).random())
    np.testing.assert_array_equal(systematic_resample(w, None, 64, offset=offset), systematic_resample(w, np.random.default_rng(seed), 64))
    with pytest.raises(ValueError, match="offset"):
        systematic_resample(w, None, offset=1.0)


def test_importance_weights_are_the_normalised_exp_of_minus_j_over_t():
    """w^n = exp(-J^n / T) / sum_m exp(-J^m / T), the shift by min J only keeping exp finite."""
    rng = np.random.default_rng()
    costs = rng.uniform(0.0, 50.0, 40)
    temperature = float(rng.uniform(1.0, 20.0))
    want = np.exp(-costs / temperature) / np.exp(-costs / temperature).sum()
    w = importance_weights(costs, temperature)
    np.testing.assert_allclose(w, want, rtol=1e-12)
    assert w.sum() == pytest.approx(1.0) and int(np.argmax(w)) == int(np.argmin(costs))
    far = importance_weights(costs + 1e5, temperature)  # exp(-J / T) alone would underflow to 0 / 0
    np.testing.assert_allclose(far, want, rtol=1e-9)


def test_the_papers_j_is_one_set_of_overrides():
    """MPCConfig.as_paper: the paper's J (no V, P in L, terminal terms at s_K, no straight lines), the rest kept;
    MPCConfig.paper and the "BEINGS (paper's J)" row both take it from there."""
    from dataclasses import replace

    import beings_warp.baselines.methods as methods
    from beings_warp.navigation.navigator import NavigatorConfig

    ours = MPCConfig(num_samples=16, horizon=3, temperature=7.0)
    paper = ours.as_paper()
    assert (paper.goal_weight, paper.belief_floor, paper.straight_lines, paper.best_prefix) == (0.0, 1e-6, False, False)
    assert replace(paper, goal_weight=ours.goal_weight, belief_floor=ours.belief_floor, straight_lines=True, best_prefix=True) == ours
    assert MPCConfig.paper() == MPCConfig().as_paper() and MPCConfig.paper(horizon=4) == replace(MPCConfig().as_paper(), horizon=4)
    row = methods.navigator_config("BEINGS (paper's J)", NavigatorConfig(mpc=ours))
    assert row.mpc == paper and NavigatorConfig.paper().mpc == MPCConfig.paper()


def test_mpc_config_refuses_what_would_score_garbage():
    MPCConfig(terminal_weight=0.0, goal_weight=0.0, belief_weight=2.0, q_min=1.0)  # the edges pass
    for field, value, words in (("num_samples", 0, "an integer >= 1"), ("horizon", 2.5, "an integer >= 1"),
                                ("temperature", float("nan"), "a finite number > 0"), ("temperature", 0.0, "a finite number > 0"),
                                ("terminal_weight", -1.0, "a finite number >= 0"), ("collision_cost", float("inf"), "a finite number >= 0"),
                                ("move_cost", float("nan"), "a finite number >= 0"), ("q_min", 0.0, "a finite number in (0, 1]"),
                                ("noise", 1.5, "a finite number in [0, 1]")):  # fmt: skip
        with pytest.raises(ValueError, match=rf"MPCConfig\.{field} must be {re.escape(words)}, got {re.escape(repr(value))}$"):
            MPCConfig(**{field: value})


def test_q_from_dissimilarity_in_warp_and_numpy_agree(device):
    """q = 1 - D: the kernels' @wp.func and its NumPy twin (the belief's update), on fresh random D in [0, 1]."""
    d = np.random.default_rng().uniform(0.0, 1.0, 257)
    d[:2] = 0.0, 1.0
    got = wp.empty(len(d), dtype=float, device=device)
    wp.launch(_q_of_d, dim=len(d), inputs=[wp.array(d.astype(np.float32), dtype=float, device=device)], outputs=[got], device=device)
    np.testing.assert_allclose(got.numpy(), mk.q_from_dissimilarity_np(d), atol=1e-7)
    np.testing.assert_array_equal(mk.q_from_dissimilarity_np(d), 1.0 - d)
    assert mk.q_from_dissimilarity_np(0.25) == 0.75


@wp.kernel
def _q_of_d(d: wp.array(dtype=float), q: wp.array(dtype=float)):
    i = wp.tid()
    q[i] = mk.q_from_dissimilarity(d[i])


def test_rollout_kernel_matches_the_motion_model_and_the_camera(device):
    """rollout_states(BlimpModel.warp_step): F along every sequence (yaw wrapping included) and the view matrices
    of the states, against BlimpModel.rollout and camera_from_world in float64, on fresh random controls;
    state_view_matrices: the view matrices of given states."""
    from beings_warp.render.camera import camera_from_world

    rng = np.random.default_rng()
    n, k = 29, 9
    model = BlimpModel()
    controls = model.sample(rng, (n, k))
    controls[0, :, 3] = model.max_rotation  # turns through +-pi
    start = np.array([*rng.uniform(-3, 3, 2), rng.uniform(0.5, 2.0), rng.uniform(-np.pi, np.pi)])
    want = model.rollout(start, controls)
    wp_start = wp.array(start[None].astype(np.float32), dtype=wp.vec4, device=device)
    wp_controls = wp.array(controls.astype(np.float32), dtype=wp.vec4, device=device)
    states = wp.zeros((n, k), dtype=wp.vec4, device=device)
    viewmats = wp.zeros(n * k, dtype=wp.mat44, device=device)
    wp.launch(mk.rollout_states(model.warp_step), dim=n, inputs=[wp_start, wp_controls], outputs=[states, viewmats], device=device)
    got = states.numpy()
    np.testing.assert_allclose(got[..., :3], want[..., :3], atol=2e-5)
    yaw_err = (got[..., 3] - want[..., 3] + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(yaw_err).max() < 2e-5 and got[..., 3].min() >= -np.pi - 1e-6 and got[..., 3].max() < np.pi + 1e-6
    np.testing.assert_allclose(viewmats.numpy(), camera_from_world(want.reshape(-1, 4)), atol=5e-5)
    # states rolled out elsewhere (a motion model without a Warp F): only described by their view matrices
    given = np.concatenate([rng.uniform(-3, 3, (n, k, 3)), rng.uniform(-np.pi, np.pi, (n, k, 1))], -1)
    states = wp.array(given.astype(np.float32), dtype=wp.vec4, device=device)
    wp.launch(mk.state_view_matrices, dim=n, inputs=[states], outputs=[viewmats], device=device)
    np.testing.assert_array_equal(states.numpy(), given.astype(np.float32))
    np.testing.assert_allclose(viewmats.numpy(), camera_from_world(given.reshape(-1, 4)), atol=5e-5)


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
    # a state the planner cannot have: NaN, the wrong shape, or in another frame (far outside the room's box)
    for bad, message in ((np.array([np.nan, 0.0, 1.2, 0.0]), "poses must be finite"), (np.zeros(3), r"poses must have shape \(4,\)"),
                         (np.array([40.0, 0.0, 1.2, 0.0]), r"pose \(40.00, 0.00, 1.20\) lies outside .* the scene's frame")):
        with pytest.raises(ValueError, match=message):
            mpc.plan(bad, belief, goal_desc)


def test_sync_free_step_equals_the_counted_step(room, device):
    """The GPU's sync-free step (renderer buffers sized from the last step, checked when J is read) plans
    exactly as the counted one, including when the buffers were too small and the step is scored again, and
    when the step's views need several counted passes (no CUDA graph can hold those: the step runs eagerly)."""
    config = MPCConfig(num_samples=16, horizon=3)
    plans = []
    variants = [(False, False, False, False), (True, False, False, False), (True, True, False, False), (True, False, False, True)]
    if device.startswith("cuda"):  # the step replayed as a captured CUDA graph, also after a short reserve and when split
        variants += [(True, False, True, False), (True, True, True, False), (True, False, True, True)]
    for sync_free, shrink, graph, split in variants:
        mpc, renderer, extractor, lo, hi = _planner(room, device, config)
        goal_desc = extractor.describe(renderer.render(np.array([[-1.0, 0.5, 1.2, 0.3]])).rgb)
        if split:  # passes of at most 5 views (as memory would force): the step's views render in counted sub-batches, which sync
            renderer._views_per_pass = lambda n, ws: min(n, 5)
        belief = GridBelief.uniform(lo, hi, 0.5)
        mpc.sync_free, mpc.cuda_graph = sync_free, graph
        state, steps = np.array([-2.0, -0.5, 1.2, 1.6]), []
        for _ in range(3):
            if shrink:  # reserves far too small for the step's views
                for ws in renderer._workspaces:
                    ws.reserve = {v: (10, 10) for v in ws.reserve}
            steps.append(mpc.plan(state, belief, goal_desc))
            state = mpc.motion.step(state, steps[-1].control)
        plans.append(steps)
    for other in plans[1:]:
        for a, b in zip(plans[0], other):
            np.testing.assert_array_equal(a.costs, b.costs)
            np.testing.assert_array_equal(a.control, b.control)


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
    for cfg in (MPCConfig(monte_carlo=False), MPCConfig(random=True), MPCConfig(use_belief=False, num_samples=8, horizon=2)):
        mpc, renderer, extractor, lo, hi = _planner(room, one_device, cfg)
        goal_desc = extractor.describe(renderer.render(np.array([[0.0, 0.0, 1.2, 0.0]])).rgb)
        plan = mpc.plan(np.array([0.5, 0.5, 1.2, 0.0]), GridBelief.uniform(lo, hi, 0.5), goal_desc)
        assert plan.control.shape == (4,) and np.count_nonzero(plan.control) <= 1


def test_the_papers_ablations_use_the_belief_as_they_say(room, one_device):
    """"w/o Bayes" (use_belief=False): J does not read the belief at all (two beliefs, the same J), the sampling and
    resampling still run; "w/o MC" (monte_carlo=False): the belief in J (another belief, another J) over one-step
    primitives, nothing sampled or resampled; the full method reads it and resamples."""
    rng = np.random.default_rng()
    goal_pose = np.array([[-1.0, 0.5, 1.2, 0.3]])
    state = np.array([0.5, 0.5, 1.2, 0.0])
    for cfg, reads_belief, resamples in ((MPCConfig(num_samples=8, horizon=2, use_belief=False, belief_floor=1e-6, belief_weight=50.0), False, True),
                                         (MPCConfig(monte_carlo=False, belief_floor=1e-6), True, False),
                                         (MPCConfig(num_samples=8, horizon=2), True, True)):  # fmt: skip
        costs = []
        for trial in range(2):
            mpc, renderer, extractor, lo, hi = _planner(room, one_device, cfg, seed=3)
            goal_desc = extractor.describe(renderer.render(goal_pose).rgb)
            belief = GridBelief.uniform(lo, hi, 0.5, yaws=4)
            if trial:
                belief.masses = rng.dirichlet(np.ones(belief.heading_masses.size) * 0.3).reshape(belief.heading_masses.shape)
            plan = mpc.plan(state, belief, goal_desc)
            costs.append(plan.costs)
            assert (mpc.sequences is not None) == resamples
            if not cfg.monte_carlo:
                np.testing.assert_array_equal(plan.controls[:, 0], mpc.primitives())
        if reads_belief:
            assert not np.allclose(costs[0], costs[1])
        else:
            np.testing.assert_array_equal(costs[0], costs[1])


def _nearest_heading(yaw: float, yaws: int) -> int:
    """The heading bin whose centre -pi + b 2 pi / yaws is nearest to yaw, by angle on the circle."""
    centres = -np.pi + 2 * np.pi * np.arange(yaws) / yaws
    return int(np.argmin(np.abs(np.angle(np.exp(1j * (yaw - centres))))))


def _reference_costs(start, states, controls, dis, masses, lo, cell, search_lo, search_hi, occ, origin, voxel, to_go, cfg):
    """J per rollout in float64, as kernels/mpc.py states it; masses (nx, ny, yaws) per cell and heading bin, V (to_go)
    on the path grid: each belief cell cut s x s (s = to_go.shape[0] / nx), the same lower corner."""
    n, k = states.shape[:2]
    nx, ny, yaws = masses.shape
    out = np.zeros(n)
    hits = np.zeros(n, int)

    def occupied(p):
        ijk = np.floor((p - origin) / voxel).astype(int)
        if np.any(ijk < 0) or np.any(ijk >= occ.shape):
            return True
        return bool(occ[tuple(ijk)])

    def cell_of(p):
        i = int(np.clip(np.floor((p[0] - lo[0]) / cell[0]), 0, nx - 1))
        j = int(np.clip(np.floor((p[1] - lo[1]) / cell[1]), 0, ny - 1))
        return i, j

    def bilinear(p):
        mx, my = to_go.shape
        f = np.clip((p[:2] - lo) / (cell * nx / mx) - 0.5, 0, [mx - 1, my - 1])
        i0 = np.clip(np.floor(f).astype(int), 0, [mx - 2, my - 2])
        t = f - i0
        v = to_go
        a = v[i0[0], i0[1]] * (1 - t[1]) + v[i0[0], i0[1] + 1] * t[1]
        b = v[i0[0] + 1, i0[1]] * (1 - t[1]) + v[i0[0] + 1, i0[1] + 1] * t[1]
        return a * (1 - t[0]) + b * t[0]

    for r in range(n):
        prev, total, terms, stopped = start.astype(np.float64), 0.0, [], False
        for t in range(k):
            p = states[r, t, :3].astype(np.float64)
            c = cfg.move_cost * np.linalg.norm(controls[r, t, :3])
            hit = any(occupied(prev + (p - prev) * m / cfg.collision_checks) for m in range(1, cfg.collision_checks + 1))
            hit = hit or np.any(p < search_lo) or np.any(p > search_hi)
            hits[r] += hit
            if stopped:  # (best prefix) past its first collision a rollout scores nothing more
                prev = p
                continue
            c += cfg.collision_cost * hit
            mass = masses[(*cell_of(p), _nearest_heading(float(states[r, t, 3]), yaws))] / masses.max()
            if not cfg.use_belief:
                mass = 1.0
            q = max(1.0 - dis[r, t], cfg.q_min)
            total += c / (max(mass, cfg.belief_floor) * q)
            to_go_term = cfg.goal_weight * bilinear(prev if hit else p) if cfg.use_belief else 0.0  # V where the robot stops
            terms.append(total + cfg.terminal_weight * dis[r, t] + cfg.belief_weight * (1 - mass) + to_go_term)
            stopped = bool(hit) and cfg.best_prefix
            prev = p
        out[r] = min(terms) if cfg.best_prefix else terms[-1]
    return out, hits


@pytest.mark.parametrize("best_prefix, yaws, use_belief", [(True, 1, True), (False, 1, True), (True, 6, True), (True, 8, False)])
def test_rollout_cost_kernel_matches_a_float64_reference(device, best_prefix, yaws, use_belief):
    """J and the collision counts against the module's formula in float64, on fresh random states, D, masses per
    (cell, heading bin) (P read at the state's cell and the heading bin nearest its yaw), V and occupancy; without
    the belief (the "w/o Bayes" ablation) no P and no V."""
    rng = np.random.default_rng()
    n, k, nx, ny = 37, 5, 9, 7
    subdivision = int(rng.integers(1, 4))  # V's path cells: 0.5 m belief cells cut s x s
    cfg = MPCConfig(
        belief_weight=float(rng.uniform(0, 300)), goal_weight=float(rng.uniform(10, 200)), belief_floor=0.05, best_prefix=best_prefix,
        use_belief=use_belief, to_go_cell=0.5 / subdivision + 0.01,
    )
    lo, cell = np.array([-2.0, -1.5]), np.array([0.5, 0.5])
    search_lo, search_hi = np.array([-2.0, -1.5, 0.3]), np.array([2.5, 2.0, 1.7])
    start = np.array([0.1, 0.2, 1.0])
    controls = np.zeros((n, k, 4))
    axis = rng.integers(0, 4, (n, k))
    np.put_along_axis(controls, axis[..., None], rng.uniform(-0.5, 0.5, (n, k, 1)), axis=2)
    controls[0] = 0.0  # stays at the (free) start: no collision
    controls[1] = [0.5, 0.0, 0.0, 0.0]  # leaves the search box at the last step: a collision
    states = np.cumsum(np.concatenate([controls[..., :3], np.zeros((n, k, 1))], -1), axis=1) + np.append(start, 0.0)
    states[..., 3] = rng.uniform(-np.pi, np.pi, (n, k)).astype(np.float32)  # (J reads the yaw for P's heading bin alone)
    dis = rng.uniform(0.0, 1.0, (n, k))
    masses = rng.dirichlet(np.ones(nx * ny * yaws)).reshape(nx, ny, yaws)
    to_go = rng.uniform(0.0, 8.0, (nx * subdivision, ny * subdivision))
    origin, voxel = np.array([-2.5, -2.0, 0.0]), 0.25
    occ = (rng.random((22, 18, 8)) < 0.15).astype(np.uint8)
    centres = origin + voxel * (np.stack(np.meshgrid(*(np.arange(m) for m in occ.shape), indexing="ij"), -1) + 0.5)
    occ[np.linalg.norm(centres - start, axis=-1) < 0.45] = 0  # free space around the start
    want, want_hits = _reference_costs(start, states, controls, dis, masses, lo, cell, search_lo, search_hi, occ, origin, voxel, to_go, cfg)

    costs = wp.empty(n, dtype=float, device=device)
    hits = wp.empty(n, dtype=int, device=device)
    belief = GridBelief(lo, lo + cell * np.array([nx, ny]), (nx, ny), masses if yaws > 1 else masses[..., 0], yaws=yaws)
    occupancy = Occupancy(wp.array(occ, dtype=wp.uint8, device=device), origin, voxel, 0.25)
    params = rollout_cost_parameters(cfg, belief, occupancy, search_lo, search_hi)
    assert params.variant == (mk.J_BEST_PREFIX if best_prefix else mk.J_PAPER)
    wp.launch(
        mk.rollout_costs,
        dim=n,
        inputs=[
            wp.array([*start[:3], masses.max()], dtype=float, device=device),
            wp.array(states.astype(np.float32), dtype=wp.vec4, device=device),
            wp.array(controls.astype(np.float32), dtype=wp.vec4, device=device),
            wp.array(dis.reshape(-1).astype(np.float32), dtype=float, device=device),
            wp.array(masses.reshape(-1).astype(np.float32), dtype=float, device=device),
            occupancy.grid,
            wp.array(to_go.astype(np.float32), dtype=float, device=device),
            params,
        ],
        outputs=[costs, hits],
        device=device,
    )
    assert want_hits.sum() > 0 and (want_hits == 0).sum() > 0  # both cases are exercised
    np.testing.assert_array_equal(hits.numpy(), want_hits)
    np.testing.assert_allclose(costs.numpy(), want, rtol=2e-4, atol=1e-3)


@wp.func
def _sluggish_step_warp(s: wp.vec4, u: wp.vec4) -> wp.vec4:
    """The Sluggish model's F in Warp: the blimp's F of half the control."""
    return blimp_step_warp(s, 0.5 * u)


def test_a_motion_model_with_its_own_step_is_rolled_out_by_it(room, one_device):
    """The device rolls out a motion model's Warp F (the blimp's, or a new model's own); a model whose NumPy step()
    has no Warp form is rolled out on the host by it; either way the step reports (and scores) its F's states."""
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class Sluggish(BlimpModel):  # moves half of every control; no Warp form of that F
        def step(self, states, controls):
            return super().step(states, 0.5 * np.asarray(controls))

    @dataclass(frozen=True)
    class SluggishOnDevice(Sluggish):  # the same F with its Warp form: one new class
        warp_step = _sluggish_step_warp

    assert Sluggish.warp_step is None and SluggishOnDevice.warp_step is _sluggish_step_warp
    config = MPCConfig(num_samples=12, horizon=3)
    mpc, renderer, extractor, lo, hi = _planner(room, one_device, config)
    assert mpc.device_rollout
    own = MonteCarloMPC(renderer, extractor, mpc.occupancy, lo, hi, config, motion=Sluggish(), seed=0)
    assert not own.device_rollout
    on_device = MonteCarloMPC(renderer, extractor, mpc.occupancy, lo, hi, config, motion=SluggishOnDevice(), seed=0)
    assert on_device.device_rollout
    goal_desc = extractor.describe(renderer.render(np.array([[-1.0, 0.5, 1.2, 0.3]])).rgb)
    belief = GridBelief.uniform(lo, hi, 0.5)
    state = np.array([-2.0, -0.5, 1.2, 1.6])
    plans = []
    for planner in (mpc, own, on_device):
        plans.append(planner.plan(state, belief, goal_desc))
        np.testing.assert_allclose(plans[-1].states, planner.motion.rollout(state, plans[-1].controls), atol=2e-5)
    np.testing.assert_array_equal(plans[1].controls, plans[2].controls)  # the same seed: the same sequences
    np.testing.assert_allclose(plans[2].states, plans[1].states, atol=2e-5)  # the same F on the device and on the host
    np.testing.assert_allclose(plans[2].dissimilarity, plans[1].dissimilarity, atol=1e-3)
