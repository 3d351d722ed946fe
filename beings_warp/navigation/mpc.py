"""Monte Carlo MPC with sequential importance resampling (BEINGS, Sec. IV-B).

Each step, with N control sequences U^n of horizon K:

1. perturb: each control is redrawn from the motion model's distribution with
   probability `noise` (noise against degeneracy; sequence 0, the previous
   best shifted, is kept as it is); with `straight_lines`, the last
   2 x (movable axes) sequences are replaced by "hold +-b_a for K steps" on
   each axis a (ours: uniform sampling of one axis per step rarely draws a
   long straight move, which a long way to the goal needs);
2. roll every sequence through F to states s_1..s_K (N x K poses);
3. render the N*K predicted views in ONE batched call, describe them and get
   D(I_g, render(s)) on the device;
4. J^n = min_t [sum_{tau <= t} C(s_tau, u_tau) / (P(s_tau) Q(s_tau)) + w_D D(I_t, I_g) + w_P (1 - P(s_t)) + w_G V(s_t)]
   on the device (kernels/mpc.py `rollout_costs`, its parameters from
   `rollout_cost_parameters`): the best stopping point of each rollout;
   MPCConfig.as_paper() gives the paper's J (t = K only, w_P = w_G = 0, P in L);
   V is the belief's cost-to-go (beings_warp/cost_to_go.py);
5. weights w^n = exp(-(J^n - min J) / temperature), normalised (`importance_weights`);
6. act: the first control of the lowest-cost sequence;
7. resample N sequences by systematic resampling of w (`systematic_resample`),
   shift each by one step and append a fresh control.

The rollouts (step 2: the kernel kernels/mpc.py `rollout_states` builds around
the motion model's Warp F, `motion.warp_step`, with the view matrices; a model
without one is rolled out on the host), the renders, D and J run on the
device from one upload of the step's inputs (the controls, the robot's state,
the belief's masses and V), and J, D, the collisions and the states come back
in copies enqueued behind them. On a GPU all of it is enqueued without a host sync (the renderer's
sync-free mode, its buffers sized from the previous step); while the device
works the host draws the random numbers of this step's resampling and the
next step's perturbation, then waits once. `MonteCarloMPC.cuda_graph` (on by
default there) replays the device work as one captured CUDA graph.

Ablations (the paper's, Sec. V, "Ablation Study"): `use_belief=False` ("w/o
Bayes") leaves the belief out of J (no P, no V), so the MC-MPC samples and
resamples by image similarity and C alone; `monte_carlo=False` ("w/o MC")
scores a fixed set of one-step motion primitives with the belief in J (P and
V), no sampling or resampling; `random=True` (both off) applies random
admissible controls.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
import warp as wp

from beings_warp.checks import (
    check_box,
    check_int,
    check_number,
    check_pose_in_frame,
    pose_frame_box,
)
from beings_warp.kernels import mpc as mk
from beings_warp.navigation.belief import GridBelief
from beings_warp.navigation.cost_to_go import CostToGo, to_go_subdivision
from beings_warp.navigation.motion import BlimpModel
from beings_warp.navigation.similarity import VladConfig, dissimilarity
from beings_warp.render.camera import Camera, as_poses
from beings_warp.render.renderer import VIEW_BYTES_PER_PIXEL, RenderResult, check_fits
from beings_warp.scene.occupancy import Occupancy


@dataclass
class _CapturedStep:
    """The step's device work (`MonteCarloMPC._enqueue`) captured as one CUDA graph for the inputs, goal and
    renderer buffers named by `key`, with the arrays it writes (D and the views); graph None: these inputs
    render in counted passes, which sync, so they run eagerly."""

    key: tuple
    graph: object | None = None
    dis: wp.array | None = None
    views: RenderResult | None = None


@dataclass(frozen=True)
class MPCConfig:
    num_samples: int = 64  # N control sequences
    horizon: int = 8  # K steps
    temperature: float = 10.0  # of the weights exp(-(J - min J) / temperature)
    noise: float = 0.25  # probability that a control is redrawn before scoring
    terminal_weight: float = 500.0  # w_D on D(I_K, I_g): 0.1 less D is worth 1 m of travel
    belief_weight: float = 0.0  # w_P on 1 - P(s_K) / max P: > 0 leaves searched cells (ours; 0 = the paper's J)
    goal_weight: float = 300.0  # w_G on V(s_K), the belief's expected free-space distance to the goal (ours; 0 = the paper's J)
    to_go_cell: float = 0.1  # metres: V's path cells, at most this (the belief's cells cut s x s, cost_to_go.to_go_subdivision)
    to_go_clearance: float = 0.0  # metres: V's moves within this of a blocked path cell cost to_go_clearance_factor x (0: off)
    to_go_clearance_factor: float = 3.0
    move_cost: float = 50.0  # C per metre moved
    collision_cost: float = 1000.0  # C per collision or step outside the search bounds
    q_min: float = 0.05  # floor on Q = 1 - D in the denominator
    belief_floor: float = 1.0  # floor on P / max P in L: 1 takes P out of L (ours: the belief acts through V); 1e-6 = the paper's L
    collision_checks: int = 4  # occupancy lookups per predicted step
    best_prefix: bool = True  # ours: J = min over t of (L up to t + terminal terms at s_t); False: terminal terms at s_K only
    straight_lines: bool = True  # ours: also score the 2 x (movable axes) sequences that hold one control at its bound
    monte_carlo: bool = True  # False: one-step primitives only, no sampling or resampling (the paper's "w/o MC" ablation)
    # False: no belief in J at all (no P, no V: L = C / Q, T = w_D D), the sampling and resampling kept (the paper's "w/o Bayes")
    use_belief: bool = True
    random: bool = False  # True: random controls (the paper's "both off" ablation)

    def as_paper(self) -> MPCConfig:
        """This config with the paper's J = w_D D(I_K, I_g) + sum_t C / (P Q): no V (w_G = 0), P back in L
        (floor 1e-6), the terminal terms at s_K only, no straight lines; N, K, w_D (so D counts against
        metres) and the rest kept."""
        return replace(self, goal_weight=0.0, belief_floor=1e-6, straight_lines=False, best_prefix=False)

    @classmethod
    def paper(cls, **overrides) -> "MPCConfig":
        """The default config with the paper's J (`as_paper`), then `overrides`."""
        return replace(cls().as_paper(), **overrides)

    def __post_init__(self) -> None:
        for name in ("num_samples", "horizon", "collision_checks"):
            check_int("MPCConfig", name, getattr(self, name), 1)
        check_number("MPCConfig", "temperature", self.temperature, 0.0, open_low=True)
        check_number("MPCConfig", "to_go_cell", self.to_go_cell, 0.0, open_low=True)
        check_number("MPCConfig", "to_go_clearance", self.to_go_clearance, 0.0)
        check_number("MPCConfig", "to_go_clearance_factor", self.to_go_clearance_factor, 1.0)
        for name in ("terminal_weight", "belief_weight", "goal_weight", "move_cost", "collision_cost"):
            check_number("MPCConfig", name, getattr(self, name), 0.0)  # (a negative weight rewards what J penalises)
        check_number("MPCConfig", "q_min", self.q_min, 0.0, 1.0, open_low=True)
        check_number("MPCConfig", "belief_floor", self.belief_floor, 0.0, 1.0, open_low=True)
        check_number("MPCConfig", "noise", self.noise, 0.0, 1.0)


def importance_weights(costs: np.ndarray, temperature: float) -> np.ndarray:
    """The rollouts' normalised importance weights w^n = exp(-(J^n - min J) / T) / sum_m exp(-(J^m - min J) / T).

    The paper's w^n = e^{-J^n}, with a temperature T (J's units are C's, hundreds) and the shift by min J, which
    leaves the normalised weights unchanged and keeps the largest exp at 1 in floating point (as MPPI does).
    """
    w = np.exp(-(costs - costs.min()) / temperature)
    return w / w.sum()


def systematic_resample(weights: np.ndarray, rng: np.random.Generator | None, n: int | None = None, offset: float | None = None) -> np.ndarray:
    """Indices drawn by systematic resampling: one uniform offset o (drawn from rng, or given in [0, 1)), the n
    evenly spaced positions (o + j) / n, j = 0..n-1, looked up on the CDF of the normalised weights."""
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 1 or len(w) == 0 or np.any(w < 0) or not np.isfinite(w).all() or w.sum() <= 0:
        raise ValueError("weights must be a non-empty vector of finite, non-negative numbers with a positive sum")
    n = len(w) if n is None else n
    cdf = np.cumsum(w / w.sum())
    cdf[-1] = 1.0
    if offset is None:
        offset = rng.random()
    if not 0.0 <= offset < 1.0:
        raise ValueError(f"systematic_resample: offset must lie in [0, 1), got {offset}")
    positions = (offset + np.arange(n)) / n
    return np.searchsorted(cdf, positions, side="right").clip(0, len(w) - 1)


def rollout_cost_parameters(config: MPCConfig, belief: GridBelief, occupancy: Occupancy, search_lo: np.ndarray, search_hi: np.ndarray) -> mk.RolloutCost:
    """The parameters of J (kernels/mpc.py `rollout_costs`) from the MPC's config, the belief's grid, the
    occupancy's frame and the search box; the variant J_BEST_PREFIX where config.best_prefix, else J_PAPER."""
    cost = mk.RolloutCost()
    cost.belief_lo = wp.vec3(*np.append(belief.lo, 0.0)[:3])
    cost.belief_cell = wp.vec3(*np.append(belief.cell_size, 1.0)[:3])
    path_cell = np.asarray(belief.cell_size, dtype=np.float64)[:2] / to_go_subdivision(belief.cell_size, config.to_go_cell)
    cost.to_go_cell = wp.vec3(*path_cell, 1.0)
    cost.belief_nx, cost.belief_ny, cost.belief_nz = tuple(belief.shape) + (1,) * (3 - belief.dims)
    cost.belief_yaws = belief.yaws
    cost.search_lo, cost.search_hi = wp.vec3(*search_lo), wp.vec3(*search_hi)
    cost.occupancy_origin, cost.voxel = wp.vec3(*occupancy.origin), float(occupancy.voxel)
    cost.move_cost, cost.collision_cost = config.move_cost, config.collision_cost
    cost.terminal_weight, cost.q_min, cost.collision_checks = config.terminal_weight, config.q_min, config.collision_checks
    if config.use_belief:
        cost.belief_weight, cost.belief_floor, cost.goal_weight = config.belief_weight, config.belief_floor, config.goal_weight
    else:  # "w/o Bayes": P / max P floored at 1 leaves L, and T has no w_P or w_G term
        cost.belief_weight, cost.belief_floor, cost.goal_weight = 0.0, 1.0, 0.0
    cost.variant = mk.J_BEST_PREFIX if config.best_prefix else mk.J_PAPER
    return cost


@dataclass
class PlanResult:
    """What one MPC step considered and chose."""

    control: np.ndarray  # (4,) the applied control
    states: np.ndarray  # (N, K, 4) predicted states
    controls: np.ndarray  # (N, K, 4) the scored sequences
    costs: np.ndarray  # (N,) J
    weights: np.ndarray  # (N,) normalised
    dissimilarity: np.ndarray  # (N, K) D of every predicted view
    collisions: np.ndarray  # (N,) predicted collisions
    best: int
    timings: dict[str, float] = field(default_factory=dict)


def view_descriptor_bytes(camera: Camera, vlad: VladConfig | None) -> int:
    """Bytes one view's descriptor takes while it is computed: VLAD (`VladExtractor.describe`) keeps per pixel the
    gradient magnitude, orientation bin and fraction (3 x 4 bytes) and per window of the P = rows x columns
    grid its patch descriptor (local_dim floats), word, cell energies (cells^2 floats) and colours (cells^2 vec3),
    then the VLAD row (K local_dim floats); another extractor (vlad None) a float32 copy of the image (H W 3)."""
    pixels = int(camera.width) * int(camera.height)
    if vlad is None:
        return 12 * pixels
    windows = max(0, (camera.height - vlad.patch) // vlad.stride + 1) * max(0, (camera.width - vlad.patch) // vlad.stride + 1)
    cells = vlad.cells * vlad.cells
    return 12 * pixels + windows * 4 * (vlad.local_dim + 1 + 4 * cells) + 4 * vlad.words * (vlad.local_dim + 1)


def check_rollout_fits(num_samples: int, horizon: int, camera: Camera, device, vlad: VladConfig | None) -> None:
    """Refuse, before allocating, a step whose N x K predicted views (rendered, VIEW_BYTES_PER_PIXEL a pixel, and
    described, `view_descriptor_bytes`) cannot fit in the device's memory (renderer.check_fits): one ValueError
    naming N, K and the limit."""
    views = int(num_samples) * int(horizon)
    per_view = int(camera.width) * int(camera.height) * VIEW_BYTES_PER_PIXEL + view_descriptor_bytes(camera, vlad)
    check_fits(f"a rollout batch of N={num_samples} x K={horizon} = {views:,} views of {camera.width}x{camera.height}", views * per_view, device,
               "lower --samples (MPCConfig.num_samples) or --horizon")


class MonteCarloMPC:
    """The planner. `plan(state, belief, goal_descriptor)` -> PlanResult; holds the control distribution."""

    def __init__(self, renderer, extractor, occupancy, search_lo, search_hi, config: MPCConfig = MPCConfig(), motion=None, seed: int = 0):
        self.renderer = renderer
        self.extractor = extractor
        self.occupancy = occupancy
        self.config = config
        self.motion = motion or BlimpModel()
        self.search_lo, self.search_hi = check_box("MonteCarloMPC", search_lo, search_hi)
        self.pose_box = pose_frame_box(renderer.scene, self.search_lo, self.search_hi)  # where `plan`'s states may lie
        self.rng = np.random.default_rng(seed)
        self.device = renderer.device
        self.sequences: np.ndarray | None = None
        self.keep_views = False  # keep the last step's predicted views on the host (for viewers)
        self.sync_timings = False  # synchronise the device between stages so timings are per stage (benchmarks)
        # render without the renderer's count sync (Renderer.render(sync=False)): a GPU step then enqueues
        # everything and syncs once, when J is read; CPU kernels run synchronously anyway
        self.sync_free = not self.device.is_cpu
        # replay the step's uploads-to-J work as one captured CUDA graph (needs sync_free; recaptured when the
        # inputs' shapes, the goal or the renderer's buffers change, or a reserve was short): on by default on
        # GPUs (H100, N = 64, K = 8 with the 2 px LOD: 5.7 ms a step against 6.6 eager, tools/gpu_profile.py)
        self.cuda_graph = self.device.is_cuda
        self._draws: dict | None = None  # random numbers drawn while the device worked, for the next perturbation
        self._inputs: dict | None = None
        self._graph: _CapturedStep | None = None
        self.last_views: np.ndarray | None = None
        self.cost_to_go: CostToGo | None = None  # built on the first plan with goal_weight != 0 (and the belief used)
        self.blocked_cells: list[tuple[np.ndarray, np.ndarray]] = []  # (far end, robot) of each blocked move (`mark_blocked`)
        self._blocked_marks: list[tuple[np.ndarray, np.ndarray]] = []  # (points, robot) of each `mark_blocked`, to mark again
        self._own_occupancy = False  # whether self.occupancy is this planner's copy (made by `mark_blocked`)
        self.last_cost_to_go: np.ndarray | None = None  # V on the path grid (cost_to_go.py), last step
        n = config.num_samples if config.monte_carlo else len(self.primitives())
        check_rollout_fits(n, config.horizon, renderer.camera, self.device, getattr(extractor, "config", None) if hasattr(extractor, "vocabulary") else None)
        self._costs = wp.empty(n, dtype=float, device=self.device)
        self._collisions = wp.empty(n, dtype=int, device=self.device)

    @property
    def device_rollout(self) -> bool:
        """Whether the device rolls the controls out (the motion model has a Warp F, `warp_step`); else the host
        does, with the model's NumPy F."""
        return self.motion.warp_step is not None

    def primitives(self) -> np.ndarray:
        """One-step motion primitives: +- the bound on each movable axis, and standing still."""
        b = self.motion.bounds
        prims = [np.zeros(4)]
        for a in self.motion.axes:
            for sgn in (1.0, -1.0):
                u = np.zeros(4)
                u[a] = sgn * b[a]
                prims.append(u)
        return np.array(prims)

    def reset(self) -> None:
        self.sequences = None
        self._draws = None

    def mark_blocked(self, points, robot) -> None:
        """Obstacles found by a move that did not happen (the navigator's blocked-move rule): the voxels holding
        `points` (P, 3) become occupied for this planner's collision check, in its own copy of the occupancy (made
        on the first mark: the one it was given is shared, e.g. with the last mile and the baselines), and the x-y
        cell of the last point (the move's far end) becomes blocked in V; the robot's own voxel and x-y cell
        (`robot`, (>= 3,)) are left as they are. The captured CUDA graph, which read the old grid, is dropped."""
        points = np.atleast_2d(np.asarray(points, dtype=np.float64))[:, :3]
        robot = np.asarray(robot, dtype=np.float64)[:3]
        self._blocked_marks.append((points.copy(), robot.copy()))
        occ = self.occupancy
        if not self._own_occupancy:
            occ = replace(occ)  # (a new object: its host mirror is not shared either)
            self._own_occupancy = True
        grid = occ.host_grid().copy()
        ijk = np.floor((points - occ.origin) / occ.voxel).astype(int)
        keep = np.all((ijk >= 0) & (ijk < np.array(grid.shape)), axis=1) & np.any(ijk != np.floor((robot - occ.origin) / occ.voxel).astype(int), axis=1)
        grid[tuple(ijk[keep].T)] = 1
        occ.grid = wp.array(grid, dtype=wp.uint8, device=occ.grid.device)
        occ._host = grid
        self.occupancy = occ
        self._graph = None
        self.blocked_cells.append((points[-1, :2].copy(), robot[:2].copy()))
        if self.cost_to_go is not None:
            self.cost_to_go.block(points[-1, :2], keep=robot[:2])

    def replace_occupancy(self, occupancy) -> None:
        """Plan against `occupancy` from now on (e.g. the map repaired, map_repair.py): the blocked moves' marks are
        made again in this planner's copy of it, V is rebuilt on the next plan and the captured CUDA graph dropped."""
        marks = self._blocked_marks
        self.occupancy, self._own_occupancy, self._graph, self.cost_to_go = occupancy, False, None, None
        self.blocked_cells, self._blocked_marks = [], []
        for points, robot in marks:
            self.mark_blocked(points, robot)

    def _draw_ahead(self) -> dict:
        """The random numbers of this step's resampling (the systematic offset, the appended controls) and of
        the next step's perturbation (which controls are redrawn, and their fresh values), in this order."""
        cfg, rng = self.config, self.rng
        n, k = cfg.num_samples, cfg.horizon
        return {"offset": rng.random(), "append": self.motion.sample(rng, (n, 1)),
                "redraw": rng.random((n, k)) < cfg.noise, "fresh": self.motion.sample(rng, (n, k))}

    def _candidates(self) -> np.ndarray:
        cfg = self.config
        if not cfg.monte_carlo:
            return self.primitives()[:, None, :]
        if self.sequences is None:
            u = self.motion.sample(self.rng, (cfg.num_samples, cfg.horizon))
        else:
            u = self.sequences.copy()
            draws = self._draws if self._draws is not None else self._draw_ahead()
            redraw = draws["redraw"].copy()
            redraw[0] = False  # keep the shifted best sequence
            u[redraw] = draws["fresh"][redraw]
        if cfg.straight_lines:
            lines = self.primitives()[1:]  # +-b_a on each movable axis
            m = min(len(lines), cfg.num_samples - 1)
            u[cfg.num_samples - m :] = lines[:m, None, :]
        return u

    def _upload(self, state, states, controls, belief: GridBelief) -> dict:
        """This step's inputs in device buffers that persist while N, K and the belief grid stay the same
        (a captured CUDA graph reads them there): the robot's state, the states (None: the device rolls the
        controls out), controls, the masses per (cell, heading bin), V (from the masses per cell), and step =
        (robot x, y, z, largest mass)."""
        cfg = self.config
        n, k = controls.shape[:2]
        if cfg.goal_weight != 0.0 and cfg.use_belief:
            if self.cost_to_go is None or self.cost_to_go.belief_shape != tuple(belief.shape[:2]):
                s = to_go_subdivision(belief.cell_size, cfg.to_go_cell)
                self.cost_to_go = CostToGo(belief, self.occupancy, (self.search_lo[2], self.search_hi[2]), subdivision=s,
                                           clearance=cfg.to_go_clearance, clearance_factor=cfg.to_go_clearance_factor)
                self.cost_to_go.block_moves(self.blocked_cells)  # (one recomputation for all of them)
            self.last_cost_to_go = self.cost_to_go.values(belief)
            to_go = self.last_cost_to_go.astype(np.float32)
        else:
            to_go = np.zeros((1, 1), np.float32)
        key = (n, k, tuple(belief.shape), belief.yaws, to_go.shape)
        b = self._inputs
        if b is None or b["key"] != key:
            b = self._inputs = self._input_buffers(key, belief.heading_masses.size, to_go.shape)
            self._graph = None
        host = b["host"]  # numpy views of one staging buffer (pinned on a GPU): one copy to the device a step
        host["start"][:] = state
        if states is not None:
            host["states"][:] = states.reshape(-1)
        host["controls"][:] = controls.reshape(-1)
        host["masses"][:] = belief.heading_masses.reshape(-1)
        host["to_go"][:] = to_go.reshape(-1)
        host["step"][:] = (*state[:3], belief.heading_masses.max())
        wp.copy(b["device"], b["staging"])
        return b

    def _input_buffers(self, key: tuple, num_masses: int, to_go_shape: tuple) -> dict:
        """One float32 device buffer holding the step's inputs back to back, typed views into it (what the
        kernels and a captured graph read), a host staging buffer with numpy views of the same layout; the
        device's view matrices; and host mirrors (pinned on a GPU) that the step's results are copied into."""
        d = self.device
        n, k = key[:2]
        layout = [("start", wp.vec4, (1,), 4), ("states", wp.vec4, (n, k), 4), ("controls", wp.vec4, (n, k), 4),
                  ("masses", float, (num_masses,), 1), ("to_go", float, to_go_shape, 1), ("step", float, (4,), 1)]
        total = sum(int(np.prod(shape)) * width for _, _, shape, width in layout)
        device_buf = wp.zeros(total, dtype=float, device=d)
        staging = wp.zeros(total, dtype=float, device="cpu", pinned=d.is_cuda)
        flat = staging.numpy()
        b = {"key": key, "device": device_buf, "staging": staging, "host": {}}
        offset = 0
        for name, dtype, shape, width in layout:
            count = int(np.prod(shape)) * width
            b[name] = wp.array(ptr=device_buf.ptr + 4 * offset, dtype=dtype, shape=shape, device=d)
            b["host"][name] = flat[offset : offset + count]
            offset += count
        b["viewmats"] = wp.empty(n * k, dtype=wp.mat44, device=d)
        pinned = d.is_cuda
        b["out"] = {"costs": wp.empty(n, dtype=float, device="cpu", pinned=pinned),
                    "collisions": wp.empty(n, dtype=int, device="cpu", pinned=pinned),
                    "dissimilarity": wp.empty(n * k, dtype=float, device="cpu", pinned=pinned),
                    "states": wp.empty((n, k), dtype=wp.vec4, device="cpu", pinned=pinned)}
        return b

    def _enqueue(self, b: dict, belief: GridBelief, goal_descriptor: wp.array, sync: bool):
        """Roll the controls out (or take the uploaded states), render and describe the predicted views, launch the
        cost kernel into self._costs and copy J, the collisions, D and the states back to b["out"]; (D, views)."""
        cfg, d, occ = self.config, self.device, self.occupancy
        n = b["key"][0]
        if self.device_rollout:
            wp.launch(mk.rollout_states(self.motion.warp_step), dim=n, inputs=[b["start"], b["controls"]],
                      outputs=[b["states"], b["viewmats"]], device=d)
        else:  # the host rolled the controls out with the model's NumPy F (uploaded into b["states"])
            wp.launch(mk.state_view_matrices, dim=n, inputs=[b["states"]], outputs=[b["viewmats"]], device=d)
        views = self.renderer.render(b["viewmats"], sync=sync)
        dis = dissimilarity(goal_descriptor, self.extractor.describe(views.rgb))
        cost = rollout_cost_parameters(cfg, belief, occ, self.search_lo, self.search_hi)
        wp.launch(mk.rollout_costs, dim=n, inputs=[b["step"], b["states"], b["controls"], dis, b["masses"], occ.grid, b["to_go"], cost],
                  outputs=[self._costs[:n], self._collisions[:n]], device=d)
        out = b["out"]  # copied back behind the work, without waiting: plan() waits once
        for dest, src in ((out["costs"], self._costs[:n]), (out["collisions"], self._collisions[:n]), (out["dissimilarity"], dis),
                          (out["states"], b["states"])):
            wp.copy(dest, src)
        return dis, views

    def _score(self, state, states, controls, belief: GridBelief, goal_descriptor: wp.array, sync: bool, timings: dict, t1: float):
        """Upload the step's inputs, render and describe the N x K predicted views and launch the cost
        kernel (replaying the captured CUDA graph of all that when `cuda_graph` is on); (D, views, when
        the cost stage began)."""
        b = self._upload(state, states, controls, belief)
        if self.cuda_graph and not sync and self.device.is_cuda:
            dis, views = self._replay(b, belief, goal_descriptor)
        else:
            dis, views = self._enqueue(b, belief, goal_descriptor, sync)
        if self.sync_timings:
            wp.synchronize_device(self.device)
        timings["render_describe"] = time.perf_counter() - t1
        return dis, views, time.perf_counter()

    def _replay(self, b: dict, belief: GridBelief, goal_descriptor: wp.array):
        """Launch the captured graph of `_enqueue`, capturing it first (after one counted render, which sizes
        the renderer's reserve) when there is none for these inputs, this goal and the renderer's buffers. Where
        the views need more than one render pass (each counted, so each syncs), nothing is captured and the
        step runs eagerly."""
        key = (id(b["viewmats"]), goal_descriptor.ptr, self.renderer.buffers_generation)
        if self._graph is None or self._graph.key != key:
            self._enqueue(b, belief, goal_descriptor, True)  # loads every kernel and counts: sizes the reserve
            dis, views = self._enqueue(b, belief, goal_descriptor, False)  # grows the renderer's buffers to it, outside the capture
            key = (id(b["viewmats"]), goal_descriptor.ptr, self.renderer.buffers_generation)
            if not views.pending:  # the views took counted sub-batches (memory, max_pairs), which sync: no graph for them
                self._graph = _CapturedStep(key)
                return dis, views
            with wp.ScopedCapture(self.device) as capture:
                dis, views = self._enqueue(b, belief, goal_descriptor, False)
            if self.renderer.buffers_generation != key[2]:
                raise RuntimeError("the renderer reallocated its buffers while the MPC step was being captured")
            self._graph = _CapturedStep(key, capture.graph, dis, views)
        step = self._graph
        if step.graph is None:
            return self._enqueue(b, belief, goal_descriptor, False)
        wp.capture_launch(step.graph)
        v = step.views
        return step.dis, RenderResult(v.rgb, v.alpha, v.depth, -1, -1, list(v.pending))

    def _resample(self, controls: np.ndarray, costs: np.ndarray) -> tuple[np.ndarray, int]:
        """Steps 5 and 7: the weights w and the best sequence of J; with Monte Carlo on, the next sequences
        (systematic resampling with the offset drawn ahead, the best kept first, shifted, the drawn controls
        appended). (w, best)."""
        w = importance_weights(costs, self.config.temperature)
        best = int(np.argmin(costs))
        if self.config.monte_carlo:
            idx = systematic_resample(w, None, offset=self._draws["offset"])
            nxt = controls[idx]
            nxt[0] = controls[best]
            self.sequences = np.concatenate([nxt[:, 1:], self._draws["append"]], axis=1)
        return w, best

    def plan(self, state, belief: GridBelief, goal_descriptor: wp.array) -> PlanResult:
        """One control step from `state` (x, y, z, yaw in the scene's frame) against the belief b and the goal's
        descriptor: sample, roll out, render and describe, cost J, resample; the best first control. Refuses a
        state that is not finite or lies outside the scene's and the search box's frame (`check_pose_in_frame`)."""
        cfg = self.config
        state = as_poses(state)[0]  # (x, y, z, yaw), finite
        check_pose_in_frame(state, self.pose_box)
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        if cfg.random:
            u = self.motion.sample(self.rng, (1,))[0]
            return PlanResult(u, self.motion.rollout(state, u[None, None]), u[None, None], np.zeros(1), np.ones(1), np.zeros((1, 1)), np.zeros(1, int), 0, timings)
        controls = self._candidates()
        n, k = controls.shape[:2]
        states = None if self.device_rollout else self.motion.rollout(state, controls)  # else on the device
        timings["sample"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        dis, views, t2 = self._score(state, states, controls, belief, goal_descriptor, not self.sync_free, timings, t1)
        if cfg.monte_carlo:
            self._draws = self._draw_ahead()  # while the device works
        wp.synchronize_device(self.device)  # the step's one wait: J, D, collisions and states are back in b["out"]
        if not views.check():  # the sync-free render's buffers were too small: score again, counted
            self._graph = None
            dis, views, t2 = self._score(state, states, controls, belief, goal_descriptor, True, timings, time.perf_counter())
            wp.synchronize_device(self.device)
        out = self._inputs["out"]
        costs = out["costs"].numpy().astype(np.float64)
        if self.keep_views:
            self.last_views = views.rgb.numpy()
        timings["cost"] = time.perf_counter() - t2
        t3 = time.perf_counter()
        w, best = self._resample(controls, costs)
        timings["resample"] = time.perf_counter() - t3
        return PlanResult(
            control=controls[best, 0].copy(),
            states=out["states"].numpy().astype(np.float64),
            controls=controls,
            costs=costs,
            weights=w,
            dissimilarity=out["dissimilarity"].numpy().astype(np.float64).reshape(n, k),
            collisions=out["collisions"].numpy().copy(),
            best=best,
            timings=timings,
        )
