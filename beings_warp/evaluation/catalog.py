"""Built-in and user scenes by name: manifests, their splats (built and cached), tasks and ground truth.

    import beings_warp.evaluation.catalog as scenes
    field = scenes.load("test-field")
    task = field.task("hard")
    splats = field.splats("hard")            # LabelledSplats: GaussianScene + per-splat labels
    gt = field.ground_truth("hard")          # collisions, shortest path, semantic map, goal in view
    goal = field.goal_image("hard")          # (H, W, 3) float RGB rendered from the goal pose

Scenes are found in the package's scenes/ folder, then in the folders of
$BEINGS_SCENES_PATH (colon-separated), then in the generated rooms' folder
(`rooms.default_folder()`: rooms such as dev-003 from `beings scene generate`);
a path to a .toml file works too.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from beings_warp.evaluation.ground_truth import GroundTruth
from beings_warp.render.camera import Camera
from beings_warp.scene.builder import LabelledSplats, build_cached
from beings_warp.scene.gaussians import GaussianScene
from beings_warp.scene.manifest import Manifest, ManifestError, Task, load_manifest
from beings_warp.scene.occupancy import Occupancy
from beings_warp.scene.rooms import ROOM_NAME, default_folder

if TYPE_CHECKING:
    from beings_warp.render.renderer import RenderConfig

DEFAULT_SCENE = "test-field"


def scene_dirs() -> list[Path]:
    """Folders searched for <name>.toml, in order."""
    package = Path(__file__).resolve().parents[1]  # beings_warp/: scene_data/ where installed, ../scenes/ in a checkout
    dirs = [package / "scene_data", package.parent / "scenes"]
    dirs += [Path(p) for p in os.environ.get("BEINGS_SCENES_PATH", "").split(os.pathsep) if p]
    dirs.append(default_folder())  # generated rooms (beings scene generate)
    return [d for d in dirs if d.is_dir()]


def list_scenes() -> list[str]:
    names: list[str] = []
    for d in scene_dirs():
        names += [p.stem for p in sorted(d.glob("*.toml")) if p.stem not in names]
    return names


def manifest_path(name_or_path: str | os.PathLike) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml":
        if not p.is_file():
            raise ManifestError(f"{p}: no such scene manifest")
        return p
    for d in scene_dirs():
        if (d / f"{name_or_path}.toml").is_file():
            return d / f"{name_or_path}.toml"
    if p.suffix.lower() == ".ply":  # a splat file is not a scene: the episode needs its tasks and ground truth
        raise ManifestError(f"{p}: a PLY is not a scene manifest; make one with `beings scene import {p} --out {p.with_suffix('.toml').name}` "
                            f"(README, \"Your own scene\") and pass that, or name a known scene ({', '.join(list_scenes()) or 'none'})")
    room = ROOM_NAME.match(str(name_or_path))
    if room:  # a room of the generated family that is not there yet
        split, index = room.group(1), int(room.group(2))
        raise ManifestError(f"unknown scene {str(name_or_path)!r}: a generated room not in {default_folder()} or $BEINGS_SCENES_PATH; make it with "
                            f"`beings scene generate --split {split} --start {index} --count 1` (or rooms.ensure_rooms({split!r}, [{index}]))")
    raise ManifestError(f"unknown scene {str(name_or_path)!r} (known: {', '.join(list_scenes()) or 'none'})")

WORLDS_KEPT = 4  # changed worlds a FieldScene keeps (each holds its splats)


@dataclass
class FieldScene:
    """A loaded scene: its manifest, camera, tasks, and lazily built splats and ground truth."""

    manifest: Manifest
    spacing: float | None = None  # splat spacing override (coarser = fewer splats, for tests)
    # the capture's cameras in the world frame, which carve free space into the occupancy (Occupancy.from_splats'
    # camera_centres: positions (C, 3), poses (C, 4) or world-from-camera (C, 4, 4)); None: the manifest's [ply] cameras
    capture_cameras: np.ndarray | None = None
    _splats: dict = field(default_factory=dict, repr=False)
    _truth: dict = field(default_factory=dict, repr=False)
    _worlds: dict = field(default_factory=dict, repr=False)

    @property
    def name(self) -> str:
        return self.manifest.name

    @cached_property
    def camera(self) -> Camera:
        c = self.manifest.camera
        return Camera.from_fov(c.width, c.height, c.fov)

    @property
    def render_config(self) -> RenderConfig:
        """The RenderConfig of the scene's camera: the manifest's [camera] near and far (metres in the world frame;
        splats at camera depth z <= near or z > far are culled), the rest the defaults."""
        from beings_warp.render.renderer import RenderConfig

        c = self.manifest.camera
        return RenderConfig(near=c.near, far=c.far)

    @property
    def tasks(self) -> dict[str, Task]:
        return self.manifest.tasks

    def task(self, name: str) -> Task:
        if name not in self.manifest.tasks:
            raise ManifestError(f"{self.manifest.path}: no task {name!r} (tasks: {', '.join(self.manifest.tasks)})")
        return self.manifest.tasks[name]

    def splats(self, task: str | None = None, rebuild: bool = False) -> LabelledSplats:
        """The room's splats with the permanent boxes and, for a task, its obstacles (built once, then cached)."""
        m = self.manifest
        key = task or ""
        if key in self._splats and not rebuild:
            return self._splats[key]
        if m.ply_path is not None:
            world_from_ply = None if m.world_from_ply is None else np.asarray(m.world_from_ply)
            scene = GaussianScene.from_ply(m.ply_path, world_from_ply=world_from_ply)
            built = LabelledSplats(scene, np.full(scene.num_gaussians, -1, dtype=np.int32), (), ())
        else:
            boxes = m.task_boxes(self.task(task).name) if task else m.boxes
            built, _, _ = build_cached(m, boxes, self.spacing, rebuild=rebuild)
        self._splats[key] = built
        return built

    def occupancy(self, task: str | None = None, radius: float | None = None, voxel: float = 0.1, device: str | None = None,
                  scene: GaussianScene | None = None) -> Occupancy:
        """The planner's occupancy of the task's splats (or of `scene`, e.g. a map that is not the world: map_changes.py)
        by the manifest's [occupancy] table: bounded by the room box
        (bound "room", or "auto" for a trained PLY: its splats do not bound the room) or by the splats' box + margin
        (bound "splats", or "auto" for a built room: its walls are splats), carved by `capture_cameras` or else the
        cameras the manifest's [ply] cameras names (`capture.world_cameras`)."""
        m = self.manifest
        cfg = m.occupancy
        room_min, room_max = getattr(m, "room_min", None), getattr(m, "room_max", None)
        has_room = room_min is not None and room_max is not None
        use_room = cfg.bound == "room" or (cfg.bound == "auto" and m.ply_path is not None and has_room)
        if use_room and not has_room:
            raise ManifestError(f"{m.path}: occupancy.bound: 'room' needs a [room] box (min, max)")
        bound = "room" if use_room else "splats"
        cameras = self.capture_cameras
        if cameras is None and getattr(m, "ply_cameras", None) is not None:
            from beings_warp.scene.capture import world_cameras

            cameras = world_cameras(m)
        return Occupancy.from_splats(
            self.splats(task).scene if scene is None else scene, m.robot_radius if radius is None else radius, voxel, device=device,
            config=replace(cfg, bound=bound), room=(room_min, room_max) if use_room else None, camera_centres=cameras,
        )

    def ground_truth(self, task: str, goal_camera: Camera | None = None) -> GroundTruth:
        """The task's GroundTruth; its goal target points through `goal_camera` where another camera took the goal."""
        key = task if goal_camera is None else (task, goal_camera)
        if key not in self._truth:
            self._truth[key] = GroundTruth(self.manifest, self.task(task).name, self.camera, goal_camera)
        return self._truth[key]

    def changed_world(self, task: str, changes) -> FieldScene:
        """The FieldScene of the task's world after `changes` (map_changes.MapChanges: the same camera, spacing and tasks,
        the task's boxes changed), made once per change and kept (the last WORLDS_KEPT), so every episode of one
        changed instance shares its splats and ground truth (its shortest path searched once)."""
        from beings_warp.evaluation.map_changes import world_manifest

        key = (task, changes)
        if key not in self._worlds:
            if len(self._worlds) >= WORLDS_KEPT:
                self._worlds.pop(next(iter(self._worlds)))
            self._worlds[key] = FieldScene(world_manifest(self.manifest, task, changes), spacing=self.spacing)
        return self._worlds[key]

    def goal_image(self, task: str, device: str | None = None, camera: Camera | None = None) -> np.ndarray:
        """The task's goal image: the view from the goal pose, (H, W, 3) float RGB in [0, 1], through `camera`
        (default: the scene's)."""
        return self.render(task, self.task(task).goal, device=device, camera=camera)

    def render(self, task: str | None, poses, device: str | None = None, camera: Camera | None = None) -> np.ndarray:
        """RGB views (H, W, 3) for one pose or (V, H, W, 3) for (V, 4) poses, with the task's obstacles, through
        `camera` (default: the scene's, `camera`) and `render_config` (the manifest's near and far)."""
        from beings_warp.render.renderer import Renderer

        poses = np.asarray(poses, dtype=np.float64)
        cam = self.camera if camera is None else camera
        rgb = Renderer(self.splats(task).scene, cam, device=device, config=self.render_config).render(np.atleast_2d(poses)).rgb.numpy()
        return rgb[0] if poses.ndim == 1 else rgb


def load(name_or_path: str | os.PathLike = DEFAULT_SCENE, spacing: float | None = None) -> FieldScene:
    """Load a scene by name (built-in or on $BEINGS_SCENES_PATH) or by manifest path."""
    return FieldScene(load_manifest(manifest_path(name_or_path)), spacing)
