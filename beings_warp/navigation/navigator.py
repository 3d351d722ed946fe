"""The BEINGS navigator: observe, update the belief, plan, act (BEINGS, Alg. 1).

For a real robot:

    nav = Navigator(scene, goal_image, camera, search_lo, search_hi, NavigatorConfig(), device="cuda")
    while not nav.reached:
        u = nav.step(image, pose)      # image: the robot's camera frame; pose: (x, y, z, yaw)
        robot.apply(u)                 # u = (vx, vy, vz, omega) per step, body frame

Each step: D(I_g, I) of the observation (q = 1 - D, kernels/mpc.py
`q_from_dissimilarity_np`); while D >= epsilon the belief is revised at the
robot's cell and heading bin with q and the Monte Carlo MPC plans (the search
stage). A commanded move that did not happen (`blocked_move`) marks its way
blocked for the planner, so no blocked move is repeated. Once D < epsilon the last mile begins (last_mile.py): the
goal pose estimated in the rendered domain near the robot and driven to; then the goal is reached
and the control is zero.

Arrival check (ours, `verify_arrival`): the similarity prior has already
rendered the map at every cell and heading. If the last mile ends where rendered D
exceeds a rival view's D by `arrival_slack`, the robot sits at a place
that the map says is not the goal: it drives (stage "approach", a
free-space path) to the rival's pose and runs the last mile again from there, at
most `arrival_retries` times. The rival (`best_view_elsewhere`, best_view.py):
the least D on a local grid around the prior's `best_view.candidates` best cells
farther than `best_view.apart` from the robot, against the least D on the same
grid around the robot (with 0 candidates: the prior's best sample D*, wherever it
lies, against the last mile's D). Before an arrival is rejected, both ends are
localised (`arrival_localised`): the last mile's CEM around the robot and around
the rival, rendered only; the arrival stands where E here is within
`arrival_margin` of E there.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import warp as wp

from beings_warp.checks import (
    check_box,
    check_int,
    check_number,
    check_pose_in_frame,
    pose_frame_box,
)
from beings_warp.device import DeviceDefaults, resolve_device
from beings_warp.kernels.mpc import q_from_dissimilarity_np
from beings_warp.navigation.belief import GridBelief
from beings_warp.navigation.best_view import BestViewConfig, cells_apart, local_offsets, refine_best_view, top_cells
from beings_warp.navigation.last_mile import LastMile, LastMileConfig
from beings_warp.navigation.map_repair import SeeThroughConfig, SeeThroughRepair
from beings_warp.navigation.motion import BlimpModel
from beings_warp.navigation.mpc import MonteCarloMPC, MPCConfig, PlanResult, check_rollout_fits
from beings_warp.navigation.priors import cell_heading_poses
from beings_warp.navigation.similarity import (
    VladConfig,
    describe_poses,
    describe_poses_cached,
    dissimilarity,
    fit_or_load_vocabulary,
    supersample_extra,
    vocabulary_cache_path,
)
from beings_warp.render.camera import Camera, as_poses
from beings_warp.render.renderer import RenderConfig, Renderer
from beings_warp.scene.gaussians import GaussianScene
from beings_warp.scene.occupancy import BlockedError, Occupancy


def view_supersample(wanted: int, camera: Camera, view: Camera) -> int:
    """The supersampling of the navigator's views: `wanted`, but no more than the camera's pixels per view pixel
    (min(W / w, H / h), rounded down, at least 1): a camera image resized to the views' size by area averages that
    many of its pixels a side, and a camera no larger than the views averages none."""
    return max(1, min(int(wanted), camera.width // view.width, camera.height // view.height))


def search_box(search_lo, search_hi) -> tuple[np.ndarray, np.ndarray]:
    """The search box's corners (x, y, z) as float64, checked: three finite numbers each, lo < hi on every axis."""
    return check_box("search box", search_lo, search_hi)


@dataclass(frozen=True)
class NavigatorConfig:
    mpc: MPCConfig = field(default_factory=MPCConfig)
    vlad: VladConfig = field(default_factory=VladConfig)
    last_mile: LastMileConfig = field(default_factory=LastMileConfig)
    best_view: BestViewConfig = field(default_factory=BestViewConfig)  # the map's best view D*, refined for the arrival check
    # ours, off: the robot's depth drops the map's obstacle splats it sees through (map_repair.py); step then takes depth
    see_through: SeeThroughConfig = field(default_factory=SeeThroughConfig)
    view_width: int = 64  # predicted views and descriptors are computed at this size
    view_height: int = 48
    # RenderConfig.supersample of the views rendered for the vocabulary, the prior, the last mile and the best view
    # (ours: averaged over each pixel's area, as the camera's frames and the goal photo are when resized to the views'
    # size; at most the camera's pixels per view pixel, `view_supersample`) and of the MPC's rollout views
    view_supersample: int = 2
    prediction_supersample: int = 1
    epsilon: float = 0.3  # the goal is reached when D(I_g, I) < epsilon
    belief_cell: float = 0.5  # metres
    belief_dims: int = 2  # 2: over x, y; 3: x, y, z
    # heading bins of the belief (ours: an observation searches the robot's cell looking its way, and J's P reads the
    # state's cell and heading; V the masses summed over heading); 1: the belief over cells alone, the paper's
    belief_yaws: int = 8
    bayes_update: bool = True  # False: the belief is never revised (it stays its prior): the "BEINGS fixed prior" row
    similarity_prior: bool = True  # ours: start the belief from D of rendered views at every cell (False: uniform, the paper's)
    prior_yaws: int = 8  # headings rendered per cell for the similarity prior
    prior_temperature: float = 0.025  # P(cell, heading bin) ~ exp(-(D of the bin - min D) / temperature) (`similarity_prior_masses`)
    robot_radius: float = 0.25
    occupancy_voxel: float = 0.1
    prediction_voxel: float | None = None  # render the MPC's rollout views from the scene merged per voxel of this size (lod.py)
    # or with the screen-space level of detail: each cell from the coarsest merge projecting to <= this many pixels
    prediction_lod: float | None = None
    # RenderConfig.saturate_below and merge_large for the rollout views alone (scenes of many faint, large splats:
    # docs/performance.md, "Scenes of large splats"); None: off, the rollouts drawn by the published rule
    prediction_saturate: float | None = None
    prediction_merge_large: float | None = None
    cpu_threads: int | None = None  # threads the CPU renderer splits views over (None: the core count, at most 8)
    tile_size: int | None = None  # rasteriser tile side for the navigator's views; None: the device's (DeviceDefaults)
    compositor: str = "auto"  # RenderConfig.compositor for the navigator's views
    fast_math: bool | None = None  # RenderConfig.fast_math for its views (None: on GPUs; the vocabulary is fitted exactly)
    # clipping planes of every view the navigator renders, metres in the scene's world frame: splats at camera depth
    # z <= near or z > far are culled (RenderConfig.near, far). None: RenderConfig's (0.2, 1000); run_episode and
    # run_goal_image give the scene manifest's [camera] near and far
    near: float | None = None
    far: float | None = None
    verify_arrival: bool = True  # ours: reject an arrival whose rendered D exceeds the best view elsewhere by arrival_slack
    arrival_slack: float = 0.05  # set on the dev split with the localising last mile (docs/results.md, "What was tuned on what")
    arrival_retries: int = 1  # approaches to the best view after a rejected arrival
    # ours: an arrival that D rejects stands where E, localised by the last mile's CEM around the robot, is within this
    # margin of E localised the same way around the rival view (both rendered only; `arrival_localised`); None: D alone
    # decides. Set on the dev split's rejected arrivals and the object capture (docs/results.md, "What was tuned on what")
    arrival_margin: float | None = 0.01
    # ours: a commanded translation that covered less than this share of its length along its direction did not
    # happen; its far end becomes an obstacle for the planner (`blocked_move`, MonteCarloMPC.mark_blocked); 0: never
    blocked_fraction: float = 0.5
    # ours: a blocked move also marks the disc of this radius (metres, x-y, at the robot's height +- one voxel) centred
    # this far along the move past where the robot stopped (`blocked_footprint`): the obstacle's inflated footprint
    # there, where the way alone marks a line one voxel wide; 0 (the default): the way alone
    blocked_radius: float = 0.0
    seed: int = 0

    @classmethod
    def paper(cls, **overrides) -> "NavigatorConfig":
        """The paper's method as written: uniform prior over cells (no heading bins), J without the cost-to-go, no
        blocked-move rule, stop at D < epsilon."""
        base = {"mpc": MPCConfig.paper(), "similarity_prior": False, "last_mile": LastMileConfig(enabled=False), "verify_arrival": False,
                "belief_yaws": 1, "blocked_fraction": 0.0}
        return cls(**(base | overrides))

    def __post_init__(self) -> None:
        check_int("NavigatorConfig", "view_width", self.view_width, 16)  # (the views' size: at least 16x16)
        check_int("NavigatorConfig", "view_height", self.view_height, 16)
        if self.prediction_voxel is not None and not self.prediction_voxel > 0:
            raise ValueError(f"NavigatorConfig.prediction_voxel must be > 0 (or None), got {self.prediction_voxel}")
        if self.prediction_lod is not None and not 0 < self.prediction_lod < 1e3:
            raise ValueError(f"NavigatorConfig.prediction_lod must be a number of pixels in (0, 1000) (or None), got {self.prediction_lod}")
        if self.prediction_voxel is not None and self.prediction_lod is not None:
            raise ValueError("NavigatorConfig: give prediction_voxel or prediction_lod, not both")
        check_int("NavigatorConfig", "seed", self.seed, 0)
        check_int("NavigatorConfig", "prior_yaws", self.prior_yaws, 1)
        check_int("NavigatorConfig", "belief_yaws", self.belief_yaws, 1)
        check_int("NavigatorConfig", "arrival_retries", self.arrival_retries, 0)
        for name in ("view_supersample", "prediction_supersample"):
            check_int("NavigatorConfig", name, getattr(self, name), 1)
        if self.belief_dims not in (2, 3):
            raise ValueError(f"NavigatorConfig.belief_dims must be 2 (x, y) or 3 (x, y, z), got {self.belief_dims!r}")
        if self.cpu_threads is not None:
            check_int("NavigatorConfig", "cpu_threads", self.cpu_threads, 1)
        for name in ("belief_cell", "prior_temperature", "occupancy_voxel"):
            check_number("NavigatorConfig", name, getattr(self, name), 0.0, open_low=True)
        check_number("NavigatorConfig", "robot_radius", self.robot_radius, 0.0)
        check_number("NavigatorConfig", "arrival_slack", self.arrival_slack, 0.0)
        if self.arrival_margin is not None:
            check_number("NavigatorConfig", "arrival_margin", self.arrival_margin, 0.0)
        check_number("NavigatorConfig", "blocked_fraction", self.blocked_fraction, 0.0, 1.0)
        check_number("NavigatorConfig", "blocked_radius", self.blocked_radius, 0.0)
        if not 0.0 < self.epsilon < 1.0:
            raise ValueError(f"NavigatorConfig.epsilon must lie in (0, 1), got {self.epsilon}")
        if not (self.fast_math is None or isinstance(self.fast_math, bool)):
            raise ValueError(f"NavigatorConfig.fast_math must be True, False or None (None: on GPUs only), got {self.fast_math!r}")
        for name in ("near", "far"):
            if getattr(self, name) is not None:
                check_number("NavigatorConfig", name, getattr(self, name), 0.0, open_low=True)
        near, far = self.clip
        if not near < far:
            raise ValueError(f"NavigatorConfig: need near < far, got near={near}, far={far} (None: {RenderConfig.near}, {RenderConfig.far})")

    @property
    def clip(self) -> tuple[float, float]:
        """(near, far) of the navigator's views, metres: the fields, RenderConfig's defaults where None."""
        return (RenderConfig.near if self.near is None else float(self.near), RenderConfig.far if self.far is None else float(self.far))


# The command line's rollout views (pixels of the screen-space LOD) on any device: on the test field a 32 x 5
# step in ~0.2 s on 2 CPU cores and a 64 x 8 step in 7.7 ms on an H100 (39.8 ms from the splats as given),
# 30 of 30 episodes reached on the CPU (BENCHMARKS.md, RESULTS.md).
PREDICTION_LOD = 2.0


def prediction_for(voxel: float | None = None, lod: float | None = None) -> dict:
    """The command line's rule for the MPC's rollout views, as NavigatorConfig fields: a voxel (m) merges the
    splats per voxel, a lod (pixels) draws the screen-space level of detail, 0 means the splats as given;
    neither given: the LOD at PREDICTION_LOD."""
    if voxel and lod:
        raise ValueError(f"give a prediction voxel or a prediction LOD, not both (got {voxel} m and {lod} px)")
    if voxel is None and lod is None:
        return {"prediction_voxel": None, "prediction_lod": PREDICTION_LOD}
    return {"prediction_voxel": float(voxel) if voxel else None, "prediction_lod": float(lod) if lod else None}


# The shortest commanded translation (m) the blocked-move rule judges: below it, odometry noise could pass for a block
MIN_BLOCKED_MOVE = 0.05


def arrival_localised(least_e_near, here, rival, margin: float) -> bool:
    """Whether an arrival at `here` stands against the `rival` view once both are localised: E_here <= E_rival +
    margin, each E = min E of the poses the goal-pose CEM tries around it (`least_e_near(pose) -> float`). D's grids
    compare poses as close to each side's minimum as their spacing lands them; E after the CEM compares the minima."""
    return least_e_near(here) <= least_e_near(rival) + margin


def blocked_move(start, control, reached, motion, fraction: float = 0.5) -> np.ndarray | None:
    """The far end (x, y, z) of a commanded move that did not happen, else None: from pose `start` the control
    commands e = F(start, u) (the motion model's F), a translation of length L = |e - start| (x, y, z); the robot
    then stood at `reached`. The move was blocked where L >= MIN_BLOCKED_MOVE and the displacement along its
    direction, (reached - start) . (e - start) / L, is below fraction * L."""
    start = np.asarray(start, dtype=np.float64)
    end = np.asarray(motion.step(start, np.asarray(control, dtype=np.float64)), dtype=np.float64)[:3]
    move = end - start[:3]
    length = float(np.linalg.norm(move))
    if fraction <= 0.0 or length < MIN_BLOCKED_MOVE:
        return None
    along = float(np.dot(np.asarray(reached, dtype=np.float64)[:3] - start[:3], move)) / length
    return end if along < fraction * length else None


def blocked_footprint(stopped, end, radius: float, voxel: float) -> np.ndarray:
    """Points (P, 3) of a blocked move's obstacle footprint: with d the unit x-y direction from where the robot
    stopped, p, to the move's far end e, the x-y disc |q - c| <= radius about c = p + min(radius, |e - p|_xy) d on a
    grid of `voxel`, at p's height and one voxel above and below. Empty where radius is 0 or the move has no x-y part."""
    stopped, end = np.asarray(stopped, dtype=np.float64)[:3], np.asarray(end, dtype=np.float64)[:3]
    gap = end[:2] - stopped[:2]
    length = float(np.hypot(*gap))
    if radius <= 0.0 or length == 0.0:
        return np.zeros((0, 3))
    centre = stopped[:2] + min(radius, length) * gap / length
    n = int(np.floor(radius / voxel))
    offsets = voxel * np.arange(-n, n + 1)
    dx, dy = np.meshgrid(offsets, offsets, indexing="ij")
    keep = np.hypot(dx, dy) <= radius + 1e-9
    xy = centre + np.stack([dx[keep], dy[keep]], axis=1)
    return np.concatenate([np.column_stack([xy, np.full(len(xy), stopped[2] + dz)]) for dz in (-voxel, 0.0, voxel)])


def similarity_prior_masses(dis: np.ndarray, free: np.ndarray, temperature: float, yaws: int = 1) -> np.ndarray:
    """The similarity prior over (cell, heading bin), (M, yaws), from D of the views rendered at every cell centre
    and H headings -pi + h 2 pi / H, dis (M, H), and which cells are free (M,):

        D(c, b) = min D(c, h) over the rendered headings h in bin b (`belief.heading_bin`; one midway between
                  two bin centres in the counterclockwise one), or, where none falls in b, D at the rendered
                  heading nearest b's centre,
        P(c, b) ~ exp(-(D(c, b) - min D) / temperature) on free cells, 0 on the others, normalised.

    With yaws = 1, D(c) = min over headings of D(c, h) (the prior over cells). Where every free cell's exp
    underflows (the map's best view lies in an occupied cell), the shift is the least D over free cells instead."""
    m, h = dis.shape
    rendered = -np.pi + 2.0 * np.pi * np.arange(h) / h
    # heading_bin of the rendered headings in integers, floor(i yaws / h + 1/2) mod yaws: one midway between two bin
    # centres goes to the counterclockwise one, whatever the rounding of its angle
    bins = ((2 * np.arange(h) * yaws + h) // (2 * h)) % yaws
    centres = -np.pi + 2.0 * np.pi * np.arange(yaws) / yaws
    d = np.empty((m, yaws), dtype=dis.dtype)
    for b in range(yaws):
        inside = bins == b
        if inside.any():
            d[:, b] = dis[:, inside].min(axis=1)
        else:
            d[:, b] = dis[:, int(np.argmin(np.abs(np.angle(np.exp(1j * (rendered - centres[b]))))))]
    free_bins = np.repeat(np.asarray(free, bool)[:, None], yaws, axis=1)
    p = np.exp(-(d - d.min()) / temperature)
    p[~free_bins] = 0.0
    if not p.sum() > 0:
        p = np.where(free_bins, np.exp(-(d - d[free_bins].min()) / temperature), 0.0)
    return p / p.sum()


def as_rgb_image(image, what: str = "image") -> np.ndarray:
    """An image of any layout (path, HxW grey, HxWx3 RGB, HxWx4 RGBA; uint8/uint16/float) -> float RGB in [0, 1]."""
    import cv2

    if isinstance(image, (str, os.PathLike)):
        path = Path(image)
        if not path.is_file():
            raise ValueError(f"{what} {path}: no such file")
        from beings_warp.render.images import truncated_image

        try:
            problem = truncated_image(path.read_bytes())
        except OSError as exc:
            raise ValueError(f"{what} {path}: cannot read ({exc.strerror or exc})") from None
        if problem:
            raise ValueError(f"{what} {path}: {problem}; copy or export the file again")
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ValueError(f"{what} {path}: unreadable (not an image OpenCV can decode)")
        if img.ndim == 3:
            img = img[..., ::-1] if img.shape[2] == 3 else img[..., [2, 1, 0, 3]]
        image = img
    img = np.asarray(image)
    if img.size == 0:
        raise ValueError(f"{what}: empty image (shape {img.shape})")
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[..., 0]
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ValueError(f"{what}: expected H x W, H x W x 3 or H x W x 4, got shape {img.shape}")
    img = img[..., :3]
    if img.dtype == np.uint8:
        img = img.astype(np.float32) / 255.0
    elif img.dtype == np.uint16:
        img = img.astype(np.float32) / 65535.0
    else:
        img = img.astype(np.float32)
        if not np.isfinite(img).all():
            raise ValueError(f"{what}: contains NaN or infinite values")
        if img.min() < -1e-3 or img.max() > 1.0 + 1e-3:
            raise ValueError(f"{what}: float images must lie in [0, 1], got {img.min():.3g}..{img.max():.3g}")
    if img.shape[0] < 8 or img.shape[1] < 8:
        raise ValueError(f"{what}: {img.shape[1]}x{img.shape[0]} is too small (at least 8x8)")
    return np.clip(img, 0.0, 1.0)


# How far an image's width / height may lie from the camera's before the resize to the prediction size would
# stretch it (a crop to the same aspect passes: 2 % covers an odd pixel row or column of rounding)
ASPECT_TOLERANCE = 0.02


def camera_image(image, camera: Camera, what: str = "image") -> np.ndarray:
    """`as_rgb_image`, refused where its aspect ratio W / H is not the camera's: the image is compared with views
    rendered through `camera` after both are resized to the prediction size, so another aspect would be stretched."""
    img = as_rgb_image(image, what)
    h, w = img.shape[:2]
    if abs((w / h) / (camera.width / camera.height) - 1.0) > ASPECT_TOLERANCE:
        name = f"{what} {image}" if isinstance(image, (str, os.PathLike)) else what
        raise ValueError(
            f"{name}: {w}x{h} (aspect {w / h:.3f}) does not have the camera's aspect ({camera.width}x{camera.height}, "
            f"{camera.width / camera.height:.3f}); the views it is compared with would be stretched: crop it to the "
            "camera's aspect, or give the camera it was taken with"
        )
    return img


@dataclass
class StepInfo:
    dissimilarity: float
    reached: bool
    plan: PlanResult | None
    seconds: float
    stage: str = "search"  # "search" (MPC), "last_mile" (to the estimated goal pose), "approach" (to the map's best view) or "reached"
    control: np.ndarray | None = None


class Navigator:
    """Image-goal navigation over a 3DGS scene prior. Holds the belief and the MPC's control distribution."""

    def __init__(
        self,
        scene: GaussianScene,
        goal_image,
        camera: Camera,
        search_lo,
        search_hi,
        config: NavigatorConfig = NavigatorConfig(),
        device: str | None = None,
        motion=None,
        extractor=None,
        occupancy: Occupancy | None = None,
    ) -> None:
        """`extractor`: the descriptor for D in place of the VLAD fitted on the scene, an object with
        describe(rgb: wp.array (V, H, W, 3)) -> wp.array (V, C) of unit rows on `device` (e.g. a TorchExtractor).
        `occupancy`: the planner's obstacles (e.g. a scene manifest's, `FieldScene.occupancy`); None: built from the
        splats by `Occupancy.from_splats`' defaults. A search box without a free voxel, or a first pose in occupied
        space, raises BlockedError (a ValueError naming the pose, the voxel and the thresholds)."""
        self.config = config
        self.search_lo, self.search_hi = search_box(search_lo, search_hi)
        self.pose_box = pose_frame_box(scene, self.search_lo, self.search_hi)  # where the robot's poses may lie
        self.device = resolve_device(device)
        self.camera = camera
        self.view_camera = camera.scaled(config.view_width, config.view_height)
        if config.mpc.monte_carlo:  # refused before the occupancy, the renderers and the vocabulary are built
            check_rollout_fits(config.mpc.num_samples, config.mpc.horizon, self.view_camera, self.device, config.vlad if extractor is None else None)
        self.motion = motion or BlimpModel()
        if occupancy is None:
            occupancy = Occupancy.from_splats(scene, config.robot_radius, config.occupancy_voxel, device=str(self.device))
        occupancy.check_free_space(self.search_lo, self.search_hi, "search box")  # before the vocabulary is fitted
        self.occupancy = occupancy
        # The scene as given renders the vocabulary, the prior and the last mile (a few thousand views once,
        # a dozen per step); the MPC's N x K rollout views per step may come from a merged copy.
        tile_size = config.tile_size or DeviceDefaults.for_device(self.device).tile_size
        near, far = config.clip
        render_config = RenderConfig(near=near, far=far, tile_size=tile_size, compositor=config.compositor, fast_math=config.fast_math,
                                     supersample=view_supersample(config.view_supersample, camera, self.view_camera))
        self.renderer = Renderer(scene, self.view_camera, str(self.device), render_config, cpu_threads=config.cpu_threads)
        self.rollout_renderer = self.renderer
        rollout_config = replace(render_config, saturate_below=config.prediction_saturate, merge_large=config.prediction_merge_large,
                                 supersample=config.prediction_supersample)
        if config.prediction_voxel is not None:
            from beings_warp.scene.lod import merge_voxels

            merged = merge_voxels(scene, config.prediction_voxel)
            self.rollout_renderer = Renderer(merged, self.view_camera, str(self.device), rollout_config, cpu_threads=config.cpu_threads)
        elif config.prediction_lod is not None:
            lod_config = replace(rollout_config, lod_pixels=float(config.prediction_lod))
            self.rollout_renderer = Renderer(scene, self.view_camera, str(self.device), lod_config, cpu_threads=config.cpu_threads)
        elif rollout_config != render_config:
            self.rollout_renderer = Renderer(scene, self.view_camera, str(self.device), rollout_config, cpu_threads=config.cpu_threads)
        rng_lo, rng_hi = self.search_lo, self.search_hi

        def sample_poses(n: int, seed: int) -> np.ndarray:
            rng = np.random.default_rng(seed)
            return np.concatenate([rng.uniform(rng_lo, rng_hi, (n, 3)), rng.uniform(-np.pi, np.pi, (n, 1))], axis=1)

        if extractor is None:
            # fitted on exact renders (RenderConfig.fast_math=False): k-means is chaotic in its inputs' last bits (an
            # H100 with fast math fitted a 64-view vocabulary whose prior peaked 1.2 m from the goal, 0.08 m exact, the
            # prior's views themselves fast either way); a one-off set-up cost, and the cache (shared by every device
            # and build) then holds an exact build's vocabulary
            fit_renderer = self.renderer
            cached = vocabulary_cache_path(scene, self.view_camera, config.vlad, supersample_extra(render_config.supersample), clip=config.clip).is_file()
            if self.renderer.fast_math and not cached:  # (else loaded)
                fit_renderer = Renderer(scene, self.view_camera, str(self.device), replace(render_config, fast_math=False), cpu_threads=config.cpu_threads)
            self.extractor = fit_or_load_vocabulary(fit_renderer, sample_poses, config.vlad)
            del fit_renderer
        else:
            if not callable(getattr(extractor, "describe", None)):
                raise ValueError(f"extractor: a {type(extractor).__name__} has no describe(rgb) method")
            on = getattr(extractor, "device", self.device)
            if str(on) != str(self.device):
                raise ValueError(f"extractor runs on {on}, the navigator on {self.device}: give both the same device")
            self.extractor = extractor
        self.goal_image = camera_image(goal_image, camera, "goal image")
        self.goal_descriptor = self.describe_images(self.goal_image[None])
        self.belief = GridBelief.uniform(self.search_lo, self.search_hi, config.belief_cell, config.belief_dims, config.belief_yaws)
        self.best_view: tuple[np.ndarray, float] | None = None  # (pose, D) of the map's best view, once rendered
        self._prior_samples: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # the prior's (poses, D (M, yaws), free)
        self.approach_target: np.ndarray | None = None  # the view a rejected arrival drives to (_arrival_rejected)
        if config.similarity_prior:
            self.belief.masses = self.similarity_prior().reshape(self.belief.heading_masses.shape)
        self.mpc = MonteCarloMPC(
            self.rollout_renderer, self.extractor, self.occupancy, self.search_lo, self.search_hi, config.mpc, self.motion, config.seed
        )
        self.last_mile = LastMile(
            self.renderer, self.extractor, self.occupancy, self.motion, self.goal_descriptor, self.search_lo, self.search_hi, config.last_mile,
            goal_image=self.goal_image, seed=config.seed,
        )
        self.repair = SeeThroughRepair(self.occupancy, config.see_through) if config.see_through.enabled else None
        self.stage = "search"
        self.reached = False
        self.history: list[StepInfo] = []
        self.rejected_arrivals = 0
        self._follower = None  # built on the first approach
        self._last_move: tuple[np.ndarray, np.ndarray] | None = None  # (pose, control) of the last step
        self.blocked_moves: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (pose, control, far end) of each blocked move

    def similarity_prior(self) -> np.ndarray:
        """Belief masses (M, belief_yaws) from the scene prior: render every cell centre at `prior_yaws` headings
        (mid height), then `similarity_prior_masses` (zero where the robot cannot be); also the map's best view."""
        cfg = self.config
        yaws = cfg.prior_yaws
        poses = cell_heading_poses(self.belief, self.search_lo, self.search_hi, yaws)
        centres = poses[::yaws, :3]
        free = ~self.occupancy.occupied(centres)
        if not free.any():  # p / p.sum() would be NaN
            raise BlockedError(
                f"search box: none of the belief's {len(centres)} cell centres (z = {centres[0, 2]:.2f}) is free: the similarity "
                f"prior has no cell to put mass in (the first: {self.occupancy.explain(centres[0])}). {self.occupancy.rule()}",
                point=centres[0],
            )
        # The views do not depend on the goal: their descriptors are cached per scene, so a new goal costs one product.
        desc = describe_poses_cached(self.renderer, self.extractor, poses)
        dis = self._goal_dissimilarities(desc)
        p = similarity_prior_masses(dis.reshape(len(centres), yaws), free, cfg.prior_temperature, cfg.belief_yaws)
        per_pose = np.where(np.repeat(free, yaws), dis, np.inf)
        best = int(np.argmin(per_pose))
        self.best_view = (poses[best].copy(), float(per_pose[best]))
        self._prior_samples = (poses, dis.reshape(len(centres), yaws), free)
        return p

    def best_view_elsewhere(self, here: np.ndarray) -> tuple[np.ndarray, float] | None:
        """(pose, D_else) of the arrival check (best_view.py): the least-D pose and its D on the local grid around the
        best sample of each of the prior's `best_view.candidates` best cells farther than `best_view.apart` from
        `here`. None where the prior was not rendered, the check is off (K = 0) or no free cell lies that far."""
        cfg = self.config
        if self._prior_samples is None or cfg.best_view.candidates == 0:
            return None
        poses, dis, free = self._prior_samples
        cells = poses.reshape(len(dis), dis.shape[1], 4)
        apart = free & cells_apart(cells[:, 0, :2], here, cfg.best_view.apart)
        if not apart.any():
            return None
        picks = top_cells(dis, apart, cfg.best_view.candidates)
        return self._refined(cells[picks[:, 0], picks[:, 1]])

    def least_d_around(self, here: np.ndarray) -> float:
        """D_here of the arrival check: the least D on the local grid around `here` (inf where none of its poses is
        free and inside the search box)."""
        refined = self._refined(np.asarray(here, dtype=np.float64).reshape(1, 4))
        return np.inf if refined is None else refined[1]

    def _refined(self, samples: np.ndarray) -> tuple[np.ndarray, float] | None:
        """`refine_best_view` of `samples` on the local grid G of the prior's cell and heading spacing; None where no
        pose of it is free and inside the search box."""
        offsets = local_offsets(self.config.belief_cell, 2.0 * np.pi / self.config.prior_yaws, self.config.best_view)
        try:
            return refine_best_view(lambda p: describe_poses(self.renderer, self.extractor, p), self._goal_dissimilarities, samples,
                                    offsets, self.occupancy.occupied, self.search_lo, self.search_hi)
        except ValueError:
            return None

    def _goal_dissimilarities(self, descriptors: np.ndarray) -> np.ndarray:
        """D(I_g, .) of (P, dim) view descriptors."""
        return dissimilarity(self.goal_descriptor, wp.array(descriptors, dtype=float, device=self.device)).numpy()

    def describe_images(self, images: np.ndarray) -> wp.array:
        """VLAD descriptors of camera images (V, H, W, 3) after resizing to the prediction size."""
        import cv2

        w, h = self.config.view_width, self.config.view_height
        small = np.stack([cv2.resize(im, (w, h), interpolation=cv2.INTER_AREA) for im in images]).astype(np.float32)
        return self.extractor.describe(wp.array(small, dtype=float, device=self.device))

    def dissimilarity(self, image) -> float:
        """D(I_g, I) of one camera image."""
        img = camera_image(image, self.camera, "observation")
        return float(dissimilarity(self.goal_descriptor, self.describe_images(img[None])).numpy()[0])

    @property
    def wants_depth(self) -> bool:
        """Whether `step` needs the robot's depth image (`see_through` on)."""
        return self.repair is not None

    def step(self, image, pose, depth=None) -> np.ndarray:
        """One control step from the robot's image and pose -> control (vx, vy, vz, omega); zero once reached.
        With `see_through` on, `depth` ((H, W) camera depth in metres at the camera's size, 0: no surface) first
        drops the map's obstacle splats it sees through (map_repair.py). Where the last step's commanded move did
        not happen (`blocked_move`), its way is marked blocked for the planner (MonteCarloMPC.mark_blocked)."""
        t0 = time.perf_counter()
        pose = as_poses(pose)[0]
        check_pose_in_frame(pose, self.pose_box)
        if not self.history:
            self.occupancy.check_free(pose, "start pose")  # every rollout from an occupied voxel would collide
        if self.repair is not None:
            if depth is None:
                raise ValueError("Navigator: see_through is on and needs the robot's depth image: step(image, pose, depth)")
            repaired = self.repair.observe(depth, pose, self.camera)
            if repaired is not None:
                self._use_occupancy(repaired)
        self._note_blocked_move(pose)
        u = self._step(image, pose, t0)
        self._last_move = (pose.copy(), np.array(u, dtype=np.float64))
        return u

    def _use_occupancy(self, occupancy: Occupancy) -> None:
        """Plan, descend and approach against `occupancy` from now on (the repaired map)."""
        self.occupancy = occupancy
        self.last_mile.occupancy = occupancy
        self.mpc.replace_occupancy(occupancy)
        self._follower = None  # its free-space grid is rebuilt on the next approach

    def _note_blocked_move(self, pose: np.ndarray) -> None:
        """Mark the last commanded move's way blocked for the MPC where it did not happen: the voxels on the segment
        from where the robot stands to the move's far end, and the far end's cell in V."""
        if self._last_move is None:
            return
        start, control = self._last_move
        end = blocked_move(start, control, pose, self.motion, self.config.blocked_fraction)
        if end is None:
            return
        self.blocked_moves.append((start, control, end))
        gap = float(np.linalg.norm(end - pose[:3]))
        steps = max(2, int(np.ceil(gap / (0.5 * self.occupancy.voxel))) + 1)
        points = pose[:3] + np.linspace(0.0, 1.0, steps)[1:, None] * (end - pose[:3])
        around = end + self.occupancy.voxel * np.array([[a, b, c] for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)])
        disc = blocked_footprint(pose[:3], end, self.config.blocked_radius, self.occupancy.voxel)
        self.mpc.mark_blocked(np.concatenate([points[:-1], around[np.any(around != end, axis=1)], disc, end[None]]), pose)

    def _step(self, image, pose: np.ndarray, t0: float) -> np.ndarray:
        d = self.dissimilarity(image)
        if self.stage == "search" and d < self.config.epsilon:
            self.stage = "last_mile" if self.config.last_mile.enabled else "reached"
        if self.stage == "approach":
            u = self._approach_control(pose)
            if u is not None:
                self.history.append(StepInfo(d, False, None, time.perf_counter() - t0, "approach", u))
                return u
            self.stage = "last_mile"
            self.last_mile.restart()
        if self.stage == "last_mile":
            u = self.last_mile.step(pose)
            if u is not None:
                self.history.append(StepInfo(d, False, None, time.perf_counter() - t0, "last_mile", u))
                return u
            self.stage = "reached"
            if self._arrival_rejected(pose):
                self.rejected_arrivals += 1
                self.stage = "approach"
                u = self._approach_control(pose)
                if u is not None:
                    self.history.append(StepInfo(d, False, None, time.perf_counter() - t0, "approach", u))
                    return u
                self.stage = "reached"  # already at the best view: nothing better to go to
        if self.stage == "reached":
            self.reached = True
            self.history.append(StepInfo(d, True, None, time.perf_counter() - t0, "reached", np.zeros(4)))
            return np.zeros(4)
        if self.config.bayes_update:
            self.belief.update(pose[: self.belief.dims] if self.belief.dims == 3 else pose[:2], q_from_dissimilarity_np(d), yaw=float(pose[3]))
        plan = self.mpc.plan(pose, self.belief, self.goal_descriptor)
        self.history.append(StepInfo(d, False, plan, time.perf_counter() - t0, "search", plan.control))
        return plan.control

    def _arrival_rejected(self, pose: np.ndarray) -> bool:
        """Whether the last mile ended at `pose` far worse (rendered D) than the best view elsewhere and a retry is
        left; where it is, that view becomes the approach's target. With `best_view.candidates` = 0 the rival is the
        prior's best sample wherever it lies and D here the last mile's; else the refined best view farther than
        `best_view.apart` against the refined D around `pose` (`best_view_elsewhere`)."""
        cfg = self.config
        here = self.last_mile.last_dissimilarity
        if not cfg.verify_arrival or self.best_view is None or self.rejected_arrivals >= cfg.arrival_retries or here is None:
            return False
        d_here = float(here[0])
        target, d_best = self.best_view
        if cfg.best_view.candidates > 0:
            rival = self.best_view_elsewhere(pose)
            if rival is None:
                return False
            target, d_best = rival
            if d_here > d_best + cfg.arrival_slack:  # (the grid around the robot can only lower D here)
                d_here = min(d_here, self.least_d_around(pose))
        if d_here <= d_best + cfg.arrival_slack:
            return False
        if cfg.arrival_margin is not None and arrival_localised(self.last_mile.least_objective_near, pose, target, cfg.arrival_margin):
            return False
        self.approach_target = np.asarray(target, dtype=np.float64).copy()
        return True

    def _approach_control(self, pose: np.ndarray) -> np.ndarray | None:
        """The next control toward the rejected arrival's rival view along a free-space path; None once there."""
        from beings_warp.navigation.free_space import FreeSpaceGrid, WaypointFollower

        if self._follower is None:
            grid = FreeSpaceGrid(self.occupancy, self.search_lo, self.search_hi)
            self._follower = WaypointFollower(grid, self.motion)
        target = self.approach_target
        return self._follower.control(pose, target, final_yaw=float(target[3]))

    @property
    def last_plan(self) -> PlanResult | None:
        return self.history[-1].plan if self.history else None
