"""A simulated robot in a scene's task, and one navigation episode end to end.

The robot applies controls with the motion model, collides against the
scene's ground truth (the motion stops at the last free point and the
collision is counted), and observes by rendering the full-resolution camera
view from the splats, optionally through a camera-gap model so that the
planner's predictions and the observations differ as on a real robot.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

import beings_warp.evaluation.metrics as metrics
from beings_warp.checks import check_int, check_number
from beings_warp.evaluation.ground_truth import GroundTruth
from beings_warp.navigation.motion import BlimpModel
from beings_warp.navigation.navigator import Navigator, NavigatorConfig
from beings_warp.render.renderer import Renderer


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


class SimulatedRobot:
    """A robot in a FieldScene task: pose, controls, real collisions and rendered observations."""

    def __init__(self, field, task: str, device: str | None = None, camera_gap: CameraGap = CameraGap(), motion=None, seed: int = 0):
        self.field = field
        self.task = field.task(task)
        self.truth: GroundTruth = field.ground_truth(task)
        self.motion = motion or BlimpModel()
        self.gap = camera_gap
        cam = field.camera
        if camera_gap.downscale > 1:
            cam = cam.scaled(cam.width // camera_gap.downscale, cam.height // camera_gap.downscale)
        self.renderer = Renderer(field.splats(task).scene, cam, device=device)
        self.rng = np.random.default_rng(seed)
        self.pose = np.array(self.task.start, dtype=np.float64)
        self.collisions = 0
        self.distance = 0.0
        self.last_image: np.ndarray | None = None

    def observe(self) -> np.ndarray:
        import cv2

        rgb = self.renderer.render(self.pose[None]).rgb.numpy()[0]
        if self.gap.downscale > 1:
            rgb = cv2.resize(rgb, (self.field.camera.width, self.field.camera.height), interpolation=cv2.INTER_LINEAR)
        self.last_image = self.gap.apply(rgb, self.rng)
        return self.last_image

    def apply(self, control: np.ndarray) -> bool:
        """Move by one control; on a collision stop at the last free point. Returns whether it collided."""
        target = self.motion.step(self.pose, self.motion.project(control))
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
    reached: bool = False  # the navigator declared arrival (D < epsilon, then the last mile)
    success: bool = False  # the goal is in view (ground truth) at the end
    shortest_cost: float = 0.0
    navigation_error: float = 0.0
    config: dict = field(default_factory=dict)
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
) -> EpisodeRecord:
    """Run one episode of `task`; on_step(step, robot, controller, info) is called after every step.

    method names a row of the paper's table (beings_warp.baselines.methods.METHODS); keep_views copies
    each step's predicted views to the host (nav.mpc.last_views) for viewers; on_record(record) is called
    with the record so far after every step (its outcome filled in as the robot stands, `complete` False) and
    once more at the end (`complete` True), so a caller can keep it on disk while the episode runs. extractor
    replaces the VLAD (Navigator's `extractor`); its `source`, where it has one, goes into the record.
    """
    from dataclasses import replace

    import beings_warp.baselines.methods as methods

    config = replace(methods.navigator_config(method, config), seed=seed)
    robot = SimulatedRobot(field, task, device=device, camera_gap=camera_gap, seed=seed + 1)
    goal = field.goal_image(task, device=device)
    m = field.manifest
    nav = Navigator(field.splats(task).scene, goal, field.camera, m.search_min, m.search_max, config, device=device, motion=robot.motion, extractor=extractor)
    nav.mpc.keep_views = keep_views
    nav = methods.build(method, nav, field, task, seed)
    truth = robot.truth
    rec = EpisodeRecord(field.name, task, seed, shortest_cost=truth.shortest_path().cost, config=asdict(config), method=method,
                        extractor=None if extractor is None else str(getattr(extractor, "source", type(extractor).__name__)))
    for step in range(max_steps + 1):
        t0 = time.perf_counter()
        image = robot.observe()
        control = nav.step(image, robot.pose)
        info = nav.history[-1]
        rec.poses.append(robot.pose.tolist())
        rec.dissimilarity.append(info.dissimilarity)
        rec.stages.append(info.stage)
        if nav.reached or step == max_steps:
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
