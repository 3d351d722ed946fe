"""A simulated robot in a scene's task, and one navigation episode end to end.

The robot applies controls with the motion model, collides against the
scene's ground truth (the motion stops at the last free point and the
collision is counted), and observes by rendering the full-resolution camera
view from the splats, optionally through a camera-gap model so that the
planner's predictions and the observations differ as on a real robot.

Without a task (`run_goal_image`: a goal photo and a start pose, no ground
truth), the robot collides against the planner's occupancy instead
(`OccupancyCollider`) and the run ends at the navigator's own arrival or the
step limit.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np

import beings_warp.evaluation.metrics as metrics
from beings_warp.checks import check_int, check_number
from beings_warp.evaluation.ground_truth import GroundTruth
from beings_warp.navigation.motion import BlimpModel
from beings_warp.navigation.navigator import Navigator, NavigatorConfig
from beings_warp.render.camera import Camera
from beings_warp.render.renderer import Renderer
from beings_warp.scene.occupancy import Occupancy


@dataclass(frozen=True)
class CameraGap:
    """Differences between the real camera and the splat render: gain, blur, noise, resolution."""

    exposure: float = 1.0  # multiplies the image
    blur_sigma: float = 0.0  # Gaussian blur, pixels
    noise_std: float = 0.0  # additive Gaussian noise
    downscale: int = 1  # render at 1/downscale and upscale back

    def __post_init__(self) -> None:
        for name in ("exposure", "blur_sigma", "noise_std"):
            check_number("CameraGap", name, getattr(self, name), 0.0)
        check_int("CameraGap", "downscale", self.downscale, 1)

    @classmethod
    def realistic(cls) -> "CameraGap":
        return cls(exposure=0.9, blur_sigma=0.8, noise_std=0.02, downscale=2)

    def apply(self, rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        import cv2

        img = np.asarray(rgb, dtype=np.float32) * self.exposure
        if self.blur_sigma > 0:
            img = cv2.GaussianBlur(img, (0, 0), self.blur_sigma)
        if self.noise_std > 0:
            img = img + rng.normal(0.0, self.noise_std, img.shape).astype(np.float32)
        return np.clip(img, 0.0, 1.0)


@dataclass(frozen=True)
class ActuationNoise:
    """What a commanded move really does: every move that is not a stop lands off its target by
    (dx, dy, dz) ~ N(0, translation_std^2) each (metres, world frame) and dyaw ~ N(0, yaw_std^2) (radians);
    the collision check then runs on the noisy move, as on a robot whose motors slip."""

    translation_std: float = 0.0
    yaw_std: float = 0.0
    vertical_std: float = 0.0

    def __post_init__(self) -> None:
        for name in ("translation_std", "yaw_std", "vertical_std"):
            check_number("ActuationNoise", name, getattr(self, name), 0.0)

    @classmethod
    def realistic(cls) -> "ActuationNoise":
        """3 cm and 2 degrees a move (1 cm in height)."""
        return cls(translation_std=0.03, yaw_std=float(np.radians(2.0)), vertical_std=0.01)

    def apply(self, pose: np.ndarray, target: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """`target` (x, y, z, yaw) perturbed, unless it equals `pose` (a stop) or the noise is off."""
        if not (self.translation_std or self.yaw_std or self.vertical_std) or np.allclose(target, pose):
            return target
        out = np.array(target, dtype=np.float64)
        out[:2] += rng.normal(0.0, self.translation_std, 2) if self.translation_std else 0.0
        out[2] += rng.normal(0.0, self.vertical_std) if self.vertical_std else 0.0
        out[3] += rng.normal(0.0, self.yaw_std) if self.yaw_std else 0.0
        return out


class OccupancyCollider:
    """Collisions from the planner's occupancy, for a robot without ground truth: the robot (a ball of the
    occupancy's radius) collides where its centre lies in an occupied voxel (GroundTruth's two queries)."""

    def __init__(self, occupancy: Occupancy) -> None:
        self.occupancy = occupancy

    def collides(self, points) -> np.ndarray:
        return self.occupancy.occupied(points)

    def segment_collides(self, a, b, step: float = 0.02) -> bool:
        """Whether any point of the segment a -> b (sampled every `step` m) lies in an occupied voxel."""
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / step)) + 1)
        return bool(self.collides(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)).any())


class SimulatedRobot:
    """A robot in a FieldScene task: pose, controls, real collisions and rendered observations. Without a task
    (task None), give its `start` pose and a `collider` (e.g. an OccupancyCollider): no ground truth is used."""

    def __init__(self, field, task: str | None, device: str | None = None, camera_gap: CameraGap = CameraGap(), motion=None, seed: int = 0,
                 start=None, collider=None, actuation: ActuationNoise = ActuationNoise()):
        self.field = field
        if task is None and (start is None or collider is None):
            raise ValueError("SimulatedRobot without a task needs its start pose and a collider (e.g. OccupancyCollider(field.occupancy()))")
        self.task = None if task is None else field.task(task)
        self.truth: GroundTruth = field.ground_truth(task) if collider is None else collider
        self.motion = motion or BlimpModel()
        self.gap = camera_gap
        cam = field.camera
        if camera_gap.downscale > 1:
            cam = cam.scaled(cam.width // camera_gap.downscale, cam.height // camera_gap.downscale)
        self.renderer = Renderer(field.splats(task).scene, cam, device=device, config=field.render_config)  # the manifest's near, far
        self.rng = np.random.default_rng(seed)
        self.actuation = actuation
        self.actuation_rng = np.random.default_rng([seed, 1])  # its own stream: the camera gap's noise is the same with or without it
        self.pose = np.array(self.task.start if start is None else start, dtype=np.float64)
        self.collisions = 0
        self.distance = 0.0
        self.last_image: np.ndarray | None = None
        self.last_depth: np.ndarray | None = None  # (H, W) camera depth (m) of the last observation, the camera's size; 0: no surface

    def observe(self) -> np.ndarray:
        """The camera image at the robot's pose (through the camera gap); its render's depth goes to `last_depth`."""
        import cv2

        out = self.renderer.render(self.pose[None])
        rgb, depth = out.rgb.numpy()[0], out.depth.numpy()[0]
        if self.gap.downscale > 1:
            size = (self.field.camera.width, self.field.camera.height)
            rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_LINEAR)
            depth = cv2.resize(depth, size, interpolation=cv2.INTER_NEAREST)  # no depths blended across edges
        self.last_image = self.gap.apply(rgb, self.rng)
        self.last_depth = depth
        return self.last_image

    def apply(self, control: np.ndarray) -> bool:
        """Move by one control; on a collision stop at the last free point. Returns whether it collided."""
        target = self.actuation.apply(self.pose, self.motion.step(self.pose, self.motion.project(control)), self.actuation_rng)
        a, b = self.pose[:3], target[:3]
        collided = self.truth.segment_collides(a, b)
        if collided:
            ts = np.linspace(0.0, 1.0, 41)
            free = ~self.truth.collides(a + ts[:, None] * (b - a))
            last = 0
            while last + 1 < len(ts) and free[last + 1]:
                last += 1
            target[:3] = a + ts[last] * (b - a)
            self.collisions += 1
        self.distance += float(np.linalg.norm(target[:3] - a))
        self.pose = target
        return collided


def with_scene_clip(config: NavigatorConfig, field) -> NavigatorConfig:
    """`config` with the scene manifest's [camera] near and far (metres) where it leaves them None, so that the
    navigator's views clip where the robot's observations and the goal images do."""
    c = field.manifest.camera
    return replace(config, near=c.near if config.near is None else config.near, far=c.far if config.far is None else config.far)


@dataclass
class EpisodeRecord:
    """One episode: per step poses, controls, D and timings; and its outcome."""

    scene: str
    task: str
    seed: int
    method: str = "3DGS+BEINGS"
    extractor: str | None = None  # the learned descriptor's file where one replaced the VLAD (`beings run --extractor`)
    poses: list = field(default_factory=list)  # pose before each step, and the final pose
    controls: list = field(default_factory=list)
    dissimilarity: list = field(default_factory=list)
    stages: list = field(default_factory=list)  # "search", "last_mile" or "reached" per step
    step_seconds: list = field(default_factory=list)
    collisions: int = 0
    distance: float = 0.0
    steps: int = 0
    step_limit: int = 0  # the steps it was allowed (metrics.step_limit: max_steps, or more where the shortest path is long)
    reached: bool = False  # the navigator declared arrival (D < epsilon, then the last mile)
    success: bool = False  # the goal is in view (ground truth) at the end
    shortest_cost: float = 0.0
    navigation_error: float = 0.0
    config: dict = field(default_factory=dict)
    actuation: dict = field(default_factory=dict)  # the ActuationNoise of the robot's moves
    map_changes: str | None = None  # how the world differed from the map (MapChanges.describe), None: the map is the world
    goal_camera: list | None = None  # [width, height, horizontal fov in degrees] of the goal image's camera; None: the robot's
    complete: bool = False  # the episode ran to its end (False: a record written while it ran, or cut short)

    @property
    def path_cost(self) -> float:
        """C = 50 x distance + 1000 x collisions."""
        return metrics.path_cost(self.distance, self.collisions)

    @property
    def spc(self) -> float:
        """Success weighted by path cost: S * C* / max(C, C*)."""
        return metrics.spc(self.success, self.path_cost, self.shortest_cost)

    def to_dict(self) -> dict:
        d = asdict(self)
        d.update(path_cost=self.path_cost, spc=self.spc)
        return d


def check_goal_camera(goal: Camera, robot: Camera) -> None:
    """The goal image's camera must have the robot's aspect (the navigator compares the two images resized to one
    size) within 2 %, and a horizontal field of view no wider than the robot's (+0.5 degree): at the goal pose the
    robot must see what the goal image shows. One ValueError naming both otherwise."""
    ga, ra = goal.width / goal.height, robot.width / robot.height
    if abs(ga / ra - 1.0) > 0.02 or goal.fov_x_deg > robot.fov_x_deg + 0.5:
        raise ValueError(f"goal camera {goal.width}x{goal.height}, fov {goal.fov_x_deg:.1f} deg: needs the robot camera's aspect "
                         f"({robot.width}x{robot.height}) and a field of view no wider than its {robot.fov_x_deg:.1f} deg")


def run_episode(
    field,
    task: str,
    config: NavigatorConfig = NavigatorConfig(),
    device: str | None = None,
    seed: int = 0,
    max_steps: int = 50,
    camera_gap: CameraGap = CameraGap.realistic(),
    on_step=None,
    keep_views: bool = False,
    method: str = "3DGS+BEINGS",
    on_record=None,
    extractor=None,
    actuation: ActuationNoise = ActuationNoise(),
    map_changes=None,
    step_budget: float = 0.0,
    goal_camera: Camera | None = None,
) -> EpisodeRecord:
    """Run one episode of `task`; on_step(step, robot, controller, info) is called after every step.

    method names a row of the paper's table (beings_warp.baselines.methods.METHODS); keep_views copies
    each step's predicted views to the host (nav.mpc.last_views) for viewers; on_record(record) is called
    with the record so far after every step (its outcome filled in as the robot stands, `complete` False) and
    once more at the end (`complete` True), so a caller can keep it on disk while the episode runs. extractor
    replaces the VLAD (Navigator's `extractor`); its `source`, where it has one, goes into the record. The
    navigator's near and far are the manifest's [camera] ones where config leaves them None (`with_scene_clip`).
    actuation perturbs every move the robot makes (`ActuationNoise`). map_changes (map_changes.MapChanges): the world
    differs from the map: the robot observes, collides and is judged in the changed world (`map_changes.world_field`),
    takes the goal image there, and the navigator renders and plans with the map (`map_changes.map_scene`).
    step_budget > 0 allows max(max_steps, ceil(step_budget x the least steps along the shortest path)) steps
    (`metrics.step_limit`, recorded as `step_limit`); 0: max_steps. goal_camera: the goal image taken by another camera
    than the robot's (its size and field of view; the robot's aspect, a field of view no wider than the robot's), and
    success judged by the target points that camera sees (`GroundTruth.goal_camera`).
    """
    import beings_warp.baselines.methods as methods

    config = with_scene_clip(replace(methods.navigator_config(method, config), seed=seed), field)
    world, map_splats = field, field.splats(task).scene
    if map_changes is not None and not map_changes.empty:
        from beings_warp.evaluation.map_changes import map_scene, world_field

        world, map_splats = world_field(field, task, map_changes), map_scene(field, task, map_changes)
    occupancy = field.occupancy(task, config.robot_radius, config.occupancy_voxel, device=device, scene=map_splats)  # the manifest's [occupancy]
    for which in ("start", "goal"):
        occupancy.check_free(getattr(field.task(task), which), f"{field.name} {task} {which}")
    if goal_camera is not None:
        check_goal_camera(goal_camera, field.camera)
    robot = SimulatedRobot(world, task, device=device, camera_gap=camera_gap, seed=seed + 1, actuation=actuation)
    goal = world.goal_image(task, device=device, camera=goal_camera)
    m = field.manifest
    nav = Navigator(map_splats, goal, field.camera, m.search_min, m.search_max, config, device=device, motion=robot.motion, extractor=extractor,
                    occupancy=occupancy)
    nav.mpc.keep_views = keep_views
    nav = methods.build(method, nav, field, task, seed, goal_camera=goal_camera)
    truth = robot.truth if goal_camera is None else world.ground_truth(task, goal_camera)
    shortest = robot.truth.shortest_path()  # (the path is the geometry's, whichever camera took the goal: searched once)
    limit = max_steps
    if step_budget > 0:  # more steps where the shortest path is long (metrics.step_limit)
        b, t = robot.motion.bounds, field.task(task)
        least = metrics.least_steps(shortest.waypoints, t.start[3], t.goal[3], float(b[:3].max()), float(b[3]) if b[3] > 0 else math.inf)
        limit = metrics.step_limit(max_steps, step_budget, least)
    rec = EpisodeRecord(field.name, task, seed, shortest_cost=shortest.cost, step_limit=limit, config=asdict(config), method=method,
                        extractor=None if extractor is None else str(getattr(extractor, "source", type(extractor).__name__)),
                        actuation=asdict(actuation), map_changes=None if map_changes is None else map_changes.describe(),
                        goal_camera=None if goal_camera is None else [goal_camera.width, goal_camera.height, round(goal_camera.fov_x_deg, 6)])
    for step in range(limit + 1):
        t0 = time.perf_counter()
        image = robot.observe()
        if getattr(nav, "wants_depth", False):  # a baseline exploring the grid it observes, or see_through: its own depth too
            control = nav.step(image, robot.pose, depth=robot.last_depth)
        else:
            control = nav.step(image, robot.pose)
        info = nav.history[-1]
        rec.poses.append(robot.pose.tolist())
        rec.dissimilarity.append(info.dissimilarity)
        rec.stages.append(info.stage)
        if nav.reached or step == limit:
            rec.step_seconds.append(time.perf_counter() - t0)
            if on_step:
                on_step(step, robot, nav, info)
            break
        robot.apply(control)
        rec.controls.append(control.tolist())
        rec.step_seconds.append(time.perf_counter() - t0)
        rec.steps = step + 1
        if on_step:
            on_step(step, robot, nav, info)
        if on_record:
            on_record(_outcome(rec, robot, nav, truth))
    rec = _outcome(rec, robot, nav, truth)
    rec.complete = True
    if on_record:
        on_record(rec)
    return rec


def _outcome(rec: EpisodeRecord, robot: SimulatedRobot, nav, truth: GroundTruth) -> EpisodeRecord:
    """The record's outcome fields as the robot stands now."""
    rec.collisions = robot.collisions
    rec.distance = robot.distance
    rec.reached = nav.reached
    rec.success = bool(truth.goal_in_view(robot.pose)[0])
    rec.navigation_error = truth.navigation_error(robot.pose)
    return rec


@dataclass
class GoalRunRecord:
    """A run to a goal photo with the map alone (`run_goal_image`): per step the pose, control, D, stage, the
    belief's entropy (nats) and peak (its most probable cell's centre); the belief's grid with its first and last
    masses; collisions against the planner's occupancy; no ground truth, so no success or navigation error."""

    scene: str
    goal_image: str  # the photo's path, or "<array H x W>"
    start: list
    seed: int
    method: str = "3DGS+BEINGS"
    extractor: str | None = None
    poses: list = field(default_factory=list)  # pose at each step (the last: where the run ended)
    controls: list = field(default_factory=list)
    dissimilarity: list = field(default_factory=list)
    stages: list = field(default_factory=list)
    step_seconds: list = field(default_factory=list)
    belief_entropy: list = field(default_factory=list)
    belief_peak: list = field(default_factory=list)
    belief: dict = field(default_factory=dict)  # lo, hi, shape (cells), prior and final masses (flat, cell-major)
    collisions: int = 0  # moves that met the planner's occupancy (the robot stopped at the last free point)
    distance: float = 0.0
    steps: int = 0
    step_limit: int = 0  # the steps it was allowed (max_steps)
    reached: bool = False  # the navigator declared arrival (D < epsilon, then the last mile)
    occupancy: str = ""  # the occupancy's rule (thresholds, counts, bound)
    config: dict = field(default_factory=dict)
    complete: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


def run_goal_image(
    field,
    goal_image,
    start,
    config: NavigatorConfig | None = None,
    device: str | None = None,
    seed: int = 0,
    max_steps: int = 50,
    camera_gap: CameraGap | None = None,
    on_step=None,
    keep_views: bool = False,
    on_record=None,
    extractor=None,
    occupancy: Occupancy | None = None,
) -> GoalRunRecord:
    """Navigate a FieldScene's splats to where `goal_image` (a path or an array with the camera's aspect) was
    taken, from `start` (x, y, z, yaw), with the map alone: no task and no ground truth. The robot is simulated
    by rendering the splats at its pose (through `camera_gap`, by default `CameraGap.realistic()`; config by
    default `NavigatorConfig()`) and collides against the planner's occupancy
    (`field.occupancy()` unless given); the run ends at the navigator's own arrival or after `max_steps`. Every
    view (the robot's, the navigator's) clips at the manifest's [camera] near and far unless config gives them.
    on_step(step, robot, nav, info) after every step; on_record(record) after every step and at the end."""
    config = with_scene_clip(replace(config or NavigatorConfig(), seed=seed), field)
    camera_gap = CameraGap.realistic() if camera_gap is None else camera_gap
    start = np.asarray(start, dtype=np.float64).ravel()
    if start.shape != (4,) or not np.isfinite(start).all():
        raise ValueError(f"start pose: expected 4 finite numbers x y z yaw, got {start.tolist()}")
    if occupancy is None:
        occupancy = field.occupancy(None, config.robot_radius, config.occupancy_voxel, device=device)
    occupancy.check_free(start, "start pose")
    robot = SimulatedRobot(field, None, device=device, camera_gap=camera_gap, seed=seed + 1, start=start, collider=OccupancyCollider(occupancy))
    m = field.manifest
    nav = Navigator(field.splats(None).scene, goal_image, field.camera, m.search_min, m.search_max, config, device=device, motion=robot.motion,
                    extractor=extractor, occupancy=occupancy)
    nav.mpc.keep_views = keep_views
    b = nav.belief
    name = str(goal_image) if not hasattr(goal_image, "shape") else f"<array {goal_image.shape[0]} x {goal_image.shape[1]}>"
    rec = GoalRunRecord(field.name, name, start.tolist(), seed, step_limit=max_steps, config=asdict(config), occupancy=occupancy.rule(),
                        extractor=None if extractor is None else str(getattr(extractor, "source", type(extractor).__name__)),
                        belief={"lo": b.lo.tolist(), "hi": b.hi.tolist(), "shape": list(b.shape), "prior": b.masses.ravel().tolist()})
    for step in range(max_steps + 1):
        t0 = time.perf_counter()
        image = robot.observe()
        control = nav.step(image, robot.pose, depth=robot.last_depth) if nav.wants_depth else nav.step(image, robot.pose)
        info = nav.history[-1]
        rec.poses.append(robot.pose.tolist())
        rec.dissimilarity.append(info.dissimilarity)
        rec.stages.append(info.stage)
        rec.belief_entropy.append(nav.belief.entropy())
        rec.belief_peak.append(nav.belief.argmax_position().tolist())
        done = nav.reached or step == max_steps
        if not done:
            robot.apply(control)
            rec.controls.append(control.tolist())
            rec.steps = step + 1
        rec.step_seconds.append(time.perf_counter() - t0)
        rec.collisions, rec.distance, rec.reached = robot.collisions, robot.distance, nav.reached
        if on_step:
            on_step(step, robot, nav, info)
        if done:
            break
        if on_record:
            on_record(rec)
    rec.belief["final"] = nav.belief.masses.ravel().tolist()
    rec.complete = True
    if on_record:
        on_record(rec)
    return rec
