"""The `beings` command line (tyro): one dataclass per subcommand, each with a `main()`.

    beings render --scene room.ply --pose 0 0 1.2 0.5 --out view.png
"""

from __future__ import annotations

import os
import sys
import time
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Union

import numpy as np

from beings_warp.atomic import write_text

if TYPE_CHECKING:
    import warp as wp

    from beings_warp.navigation.navigator import NavigatorConfig

try:  # tyro is only needed to parse the command line; the dataclasses work without it
    from tyro.conf import Positional
    from tyro.conf import subcommand as _subcommand
except ImportError:  # pragma: no cover - where tyro is absent (the GPU machine)
    from typing import (
        Optional as Positional,  # any one-argument alias keeps the annotations valid
    )

    def _subcommand(name):  # type: ignore[no-redef]
        return name


class CliError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


def error_line(exc: BaseException) -> str:
    """The one line `beings` prints for an error: the message of a user error (CliError, ValueError and its
    ManifestError / SceneError, OSError) as it is; any other (KeyError, RuntimeError, MemoryError, Warp's errors, ...)
    with its type and a pointer to --debug. Line breaks inside the message become spaces."""
    text = " ".join(part.strip() for part in str(exc).splitlines() if part.strip())
    if isinstance(exc, CliError | ValueError | OSError) and text:
        return text
    if isinstance(exc, MemoryError):
        return f"out of memory (MemoryError{': ' + text if text else ''}); try a smaller --samples, image or scene, or a coarser --spacing; --debug for the traceback"
    return f"{type(exc).__name__}{': ' + text if text else ''} (an internal error: --debug for the traceback)"


def _remove_unstarted(out: Path, made: list[Path]) -> None:
    """Remove what a failed `beings eval` start wrote into the folder it made (sweep.json, an empty episodes.jsonl),
    then the folders it made (`made`, deepest first) where nothing else is in them; a folder with episode lines stays."""
    episodes = out / "episodes.jsonl"
    if episodes.is_file() and episodes.stat().st_size > 0:
        return
    for name in ("sweep.json", "episodes.jsonl"):
        (out / name).unlink(missing_ok=True)
    for folder in made:
        try:
            folder.rmdir()
        except OSError:  # something else is in it: not ours to remove
            return


def _check_output(flag: str, path: Path | None, folder: bool = False) -> None:
    """Fail before any work where `path` (a file; with folder, a folder) cannot be written: its folder made now
    (the command would make it anyway), refused where a file stands in the way or the folder is read-only."""
    if path is None:
        return
    target = Path(path) if folder else Path(path).parent
    blocking = next((p for p in (target, *target.parents) if p.exists()), None)
    if blocking is not None and not blocking.is_dir():
        raise CliError(f"{flag} {path}: {blocking} is a file, not a folder")
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CliError(f"{flag} {path}: cannot make the folder {target} ({exc.strerror or exc})") from None
    if not folder and Path(path).is_dir():
        raise CliError(f"{flag} {path}: is a folder, not a file")
    if not os.access(target, os.W_OK):
        raise CliError(f"{flag} {path}: the folder {target} is not writable")


def _check_prediction(voxel: float | None, lod: float | None) -> None:
    if voxel is not None and voxel != 0 and not 0.01 <= voxel <= 1.0:
        raise CliError(f"--prediction-voxel must be 0 (off) or lie in [0.01, 1] m, got {voxel}")
    if lod is not None and lod != 0 and not 0.1 <= lod <= 64.0:
        raise CliError(f"--prediction-lod must be 0 (off) or lie in [0.1, 64] pixels, got {lod}")
    if voxel and lod:
        raise CliError(f"give --prediction-voxel or --prediction-lod, not both (got {voxel} and {lod})")


def _view_matrix(scene, camera, pose, look_at) -> tuple[np.ndarray, str]:
    """The camera-from-world matrix (4, 4) of `beings render` and `beings scene render`, and what it is: the pose
    (x y z yaw), or with no pose a camera framing the box of the splats' central 98 % (`framing_view`); with
    look_at, from that position toward the point."""
    from beings_warp.render.camera import framing_view, invert_rigid, look_at_upright, robust_box, world_from_camera

    def fmt(p) -> str:
        return "(" + " ".join(f"{v:.2f}" for v in p) + ")"

    if pose is None:
        lo, hi = robust_box(scene.means)
        wfc = framing_view(lo, hi, camera)
        what = f"framing the scene's box {fmt(lo)}..{fmt(hi)} from {fmt(wfc[:3, 3])}"
    else:
        wfc = world_from_camera(np.asarray(pose, dtype=np.float64)[None])[0]
        what = f"from pose {fmt(pose)}"
    if look_at is not None:
        target = np.asarray(look_at, dtype=np.float64)
        if not np.all(np.isfinite(target)):
            raise CliError(f"--look-at must be 3 finite numbers x y z, got {look_at}")
        if np.linalg.norm(target - wfc[:3, 3]) < 1e-6:
            raise CliError(f"--look-at {fmt(target)} is the camera's own position: give a point to look at")
        wfc = look_at_upright(wfc[:3, 3], target)
        what += f" looking at {fmt(target)}"
    return invert_rigid(wfc), what


def _step_line(step: int, robot, info) -> str:
    """A run's progress line: D, the pose and the control (or the stage) of one step."""
    p = robot.pose
    u = "reached" if info.stage == "reached" else "u=(" + " ".join(f"{c:+.2f}" for c in info.control) + ")"
    if info.stage in ("last_mile", "approach"):
        u += "  " + info.stage.replace("_", " ") + ("" if info.stage == "last_mile" else " to the best view")
    return f"step {step:2d}  D={info.dissimilarity:.3f}  pose=({p[0]:+.2f} {p[1]:+.2f} {p[2]:.2f} {p[3]:+.2f})  {u}  {info.seconds:.2f} s"


@dataclass
class RenderCommand:
    """Render the view from one pose of a 3DGS scene to an image file."""

    scene: Path | None = None
    """3DGS PLY file (Inria / splatfacto / gsplat layout), or a scene manifest (.toml or a scene's name) in its world frame. Default: the test field."""
    pose: tuple[float, float, float, float] | None = None
    """Camera pose x y z yaw (metres, radians; yaw 0 looks along +x, z up). Default: a camera framing the whole scene."""
    look_at: tuple[float, float, float] | None = None
    """Look from the pose's position (or the framing camera's) at this point x y z, instead of along the yaw."""
    width: int = 320
    """Image width in pixels."""
    height: int = 240
    """Image height in pixels."""
    fov: float = 90.0
    """Horizontal field of view in degrees."""
    out: Path = Path("render.png")
    """Output image (.png, .jpg, ...)."""
    depth_out: Path | None = None
    """Optional 16-bit depth image in millimetres (.png, .tif or .tiff)."""
    device: str = "auto"
    """Warp device: auto (CUDA when present), cpu, cuda, cuda:N."""

    def main(self, say) -> None:
        from beings_warp.device import resolve_device
        from beings_warp.evaluation.catalog import DEFAULT_SCENE
        from beings_warp.evaluation.catalog import load as load_scene
        from beings_warp.render.camera import Camera
        from beings_warp.render.images import (
            check_image_path,
            save_depth_mm,
            save_image,
        )
        from beings_warp.render.renderer import RenderConfig, Renderer
        from beings_warp.scene.gaussians import GaussianScene

        if self.width <= 0 or self.height <= 0:
            raise CliError(f"--width and --height must be positive, got {self.width}x{self.height}")
        if not 0.0 < self.fov < 180.0:
            raise CliError(f"--fov must lie in (0, 180) degrees, got {self.fov}")
        if self.pose is not None and not np.all(np.isfinite(self.pose)):
            raise CliError(f"--pose must be finite numbers, got {self.pose}")
        for flag, path in (("--out", self.out), ("--depth-out", self.depth_out)):
            if path is not None:
                check_image_path(path, depth=flag == "--depth-out")
                _check_output(flag, path)
        device = resolve_device(self.device)
        t0 = time.perf_counter()
        from beings_warp.evaluation.catalog import list_scenes

        manifest = self.scene is not None and (self.scene.suffix == ".toml" or (not self.scene.exists() and str(self.scene) in list_scenes()))
        render_config = RenderConfig()  # a bare PLY: the renderer's near and far
        if self.scene is None or manifest:
            field = load_scene(DEFAULT_SCENE if self.scene is None else self.scene)
            scene = field.splats().scene
            render_config = field.render_config  # a scene: its manifest's [camera] near and far
            if manifest:
                m = field.manifest
                frame = "world_from_ply" if m.world_from_ply is not None else "no world_from_ply: the PLY's own"
                what = f"its PLY {m.ply_path} in the manifest's world frame ({frame})" if m.ply_path is not None else "its built splats"
                say(f"{self.scene}: a scene manifest: rendering {what}, clipped to {m.camera.near:g}..{m.camera.far:g} m")
        else:
            scene = GaussianScene.from_ply(self.scene)
        say(f"scene: {scene}  ({time.perf_counter() - t0:.2f} s)")
        camera = Camera.from_fov(self.width, self.height, self.fov)
        view, what = _view_matrix(scene, camera, self.pose, self.look_at)
        renderer = Renderer(scene, camera, device=device, config=render_config)
        say(f"rendering {self.width}x{self.height} on {renderer.device} {what} (first use compiles kernels)")
        t1 = time.perf_counter()
        out = renderer.render(view[None] if self.pose is None or self.look_at is not None else np.asarray(self.pose)[None])
        rgb, alpha, depth = out.numpy()
        say(f"rendered in {time.perf_counter() - t1:.2f} s: {out.num_records} splats in view, coverage {alpha.mean():.0%}")
        save_image(self.out, rgb[0])
        say(f"wrote {self.out}")
        if self.depth_out is not None:
            save_depth_mm(self.depth_out, depth[0])
            say(f"wrote {self.depth_out}")


@dataclass
class SceneList:
    """List the scenes: built-in ones and those on $BEINGS_SCENES_PATH."""

    def main(self, say) -> None:
        from beings_warp.evaluation.catalog import list_scenes, load

        for name in list_scenes():
            field = load(name)
            print(f"{name:16s} {len(field.tasks)} tasks  {field.manifest.description}")


@dataclass
class SceneInfo:
    """Describe a scene: room, splats, tasks with start, goal, obstacles, shortest path and goal visibility."""

    name: Positional[str] = "test-field"
    """Scene name or manifest path."""

    def main(self, say) -> None:
        from beings_warp.evaluation.catalog import load

        field = load(self.name)
        m = field.manifest
        size = np.array(m.room_max) - np.array(m.room_min)
        print(f"{m.name}: {m.description}")
        print(f"  manifest   {m.path}")
        print(f"  room       {size[0]:g} x {size[1]:g} x {size[2]:g} m, {len(m.pictures)} pictures, {len(m.boxes)} furniture boxes, {len(m.obstacles)} obstacles")
        print(f"  search     {list(m.search_min)}..{list(m.search_max)}, belief cell {m.search_cell} m; robot radius {m.robot_radius} m")
        print(f"  camera     {m.camera.width}x{m.camera.height}, {m.camera.fov:g} deg horizontal, clipped to {m.camera.near:g}..{m.camera.far:g} m")
        if m.ply_path is not None:
            print(f"  ply        {m.ply_path}" + (f", cameras {m.ply_cameras}" if m.ply_cameras is not None else ""))
        say("building or loading the splats (cached after the first time)...")
        print(f"  {'task':8s} {'splats':>8s} {'obstacles':>10s} {'start (x y z yaw)':>24s} {'goal (x y z yaw)':>24s} {'path m':>7s} {'C*':>6s} {'overlap@start':>13s}")
        for name, task in field.tasks.items():
            gt = field.ground_truth(name)
            path = gt.shortest_path()
            n = field.splats(name).scene.num_gaussians
            fmt = lambda p: " ".join(f"{v:5.2f}" for v in p)  # noqa: E731
            print(
                f"  {name:8s} {n:8d} {len(task.obstacles):10d} {fmt(task.start):>24s} {fmt(task.goal):>24s} "
                f"{path.length:7.2f} {path.cost:6.0f} {gt.view_overlap(task.start)[0]:13.2f}"
            )
            if task.description:
                print(f"           {task.description}")


@dataclass
class SceneBuild:
    """Build (or rebuild) a scene's splats for every task and cache them."""

    name: Positional[str] = "test-field"
    """Scene name or manifest path."""
    rebuild: bool = False
    """Ignore the cache and build again."""

    def main(self, say) -> None:
        from beings_warp.evaluation.catalog import load
        from beings_warp.scene.builder import build_cached

        field = load(self.name)
        m = field.manifest
        if m.ply_path is not None:
            scene = field.splats().scene
            print(f"{m.name}: wraps {m.ply_path} ({scene.num_gaussians} Gaussians); nothing to build")
            return
        for task in [None, *field.tasks]:
            boxes = m.task_boxes(task) if task else m.boxes
            t0 = time.perf_counter()
            built, path, cached = build_cached(m, boxes, rebuild=self.rebuild)
            what = "cached" if cached else f"built in {time.perf_counter() - t0:.2f} s"
            print(f"{m.name} [{task or 'no task'}]: {built.scene.num_gaussians} splats, {what}: {path}")


@dataclass
class SceneRender:
    """Render a task's goal image (default), its start view, any pose, or the whole scene, with the task's obstacles."""

    name: Positional[str] = "test-field"
    """Scene name or manifest path."""
    task: str | None = None
    """The task whose obstacles and poses are used (default: easy, else the scene's first; none where it has no tasks)."""
    view: str | None = None
    """goal, start, frame (a camera that sees the whole scene) or 'x y z yaw' (default: goal; frame without tasks)."""
    look_at: tuple[float, float, float] | None = None
    """Look from the view's position at this point x y z, instead of along its yaw."""
    out: Path = Path("goal.png")
    """Output image (.png, .jpg, ...)."""
    device: str = "auto"
    """Warp device: auto (CUDA when present), cpu, cuda, cuda:N."""

    def main(self, say) -> None:
        from beings_warp.device import resolve_device
        from beings_warp.evaluation.catalog import load
        from beings_warp.render.images import check_image_path, save_image

        check_image_path(self.out)
        device = resolve_device(self.device)
        field = load(self.name)
        name = self.task if self.task is not None else "easy" if "easy" in field.tasks else next(iter(field.tasks), None)
        task = None if name is None else field.task(name)
        view = self.view or ("goal" if task is not None else "frame")
        if view in ("goal", "start"):
            if task is None:
                raise CliError(f"{field.name} has no tasks, so no {view} view: give --view frame or --view 'x y z yaw'")
            pose = getattr(task, view)
        elif view == "frame":
            pose = None
        else:
            try:
                pose = tuple(float(v) for v in view.split())
            except ValueError:
                pose = ()
            if len(pose) != 4:
                raise CliError(f"--view must be goal, start, frame or 'x y z yaw', got {view!r}")
            if not all(np.isfinite(pose)):
                raise CliError(f"--view must be finite numbers, got {view!r}")
        _check_output("--out", self.out)  # after the scene, task and view pass: a refused one leaves no folder
        if pose is not None and self.look_at is None:
            rgb = field.render(name, pose, device=str(device))
            what = f"{view} view at {pose}"
        else:
            from beings_warp.render.renderer import Renderer

            scene = field.splats(name).scene
            matrix, what = _view_matrix(scene, field.camera, pose, self.look_at)
            rgb = Renderer(scene, field.camera, device=str(device), config=field.render_config).render(matrix[None]).rgb.numpy()[0]
        save_image(self.out, rgb)
        say(f"wrote {self.out} ({field.name} {name or 'no task'}, {what})")


@dataclass
class SceneImport:
    """Write a scene manifest for a trained 3DGS capture: its up axis, floor, metric scale, room and search boxes
    (found from its camera poses or its splats), and a top-down picture of them beside it (the manifest's name, .png)."""

    ply: Positional[Path]
    """The capture's 3DGS PLY (Inria / splatfacto / gsplat layout), in its trainer's frame and units."""
    cameras: Path | None = None
    """Its camera poses, in the PLY's frame: the Inria code's cameras.json, nerfstudio's transforms.json, or a COLMAP model
    folder (sparse/0 with images.txt + cameras.txt, or .bin). They give the up axis, the floor below them and the search heights."""
    scale: float | None = None
    """Metres per PLY unit."""
    camera_height: float | None = None
    """The cameras' median height above the floor in metres (sets the scale; needs --cameras)."""
    up: str | None = None
    """The PLY axis that points up (+x, -x, +y, -y, +z, -z), where it cannot be found (a capture with no floor): a
    prior that the floor plane refines."""
    out: Path | None = None
    """The manifest to write (.toml). Default: beside the PLY, with its name."""
    name: str | None = None
    """The scene's name in the manifest. Default: the manifest file's name."""
    force: bool = False
    """Overwrite an existing manifest (it may hold your edits)."""
    device: str = "auto"
    """Warp device for the free-space check's voxels: auto (CUDA when present), cpu, cuda, cuda:N."""

    def main(self, say) -> None:
        from beings_warp.device import resolve_device
        from beings_warp.scene.capture import ImportConfig, import_capture

        out = self.out if self.out is not None else self.ply.with_suffix(".toml")
        if out.suffix != ".toml":
            raise CliError(f"--out {out}: a manifest is a .toml file")
        if out.exists() and not self.force:
            raise CliError(f"--out {out}: exists (it may hold your edits); pass --force to overwrite it")
        if out.with_suffix(".png").exists() and not self.force:
            raise CliError(f"--out {out}: its picture {out.with_suffix('.png')} exists; pass --force to overwrite it, or another --out")
        if not self.ply.is_file():
            raise CliError(f"{self.ply}: no such file")
        if self.cameras is not None and not self.cameras.exists():
            raise CliError(f"--cameras {self.cameras}: no such file or folder")
        if self.camera_height is not None and self.cameras is None:
            raise CliError("--camera-height needs --cameras: the cameras' heights above the floor set the scale")
        config = ImportConfig(scale=self.scale, camera_height=self.camera_height, up=self.up, name=self.name,
                              device=str(resolve_device(self.device)))
        _check_output("--out", out)
        result = import_capture(self.ply, out, self.cameras, config)
        for line in result.warnings:
            say(f"warning: {line}")
        for line in result.summary():
            print(line)


@dataclass
class SceneGenerate:
    """Generate rooms of the seeded room family (rooms of 6-14 m, one to three sub-rooms, obstacles, furniture,
    pictures with repeats) with their easy, medium and hard tasks: <split>-<index>.toml manifests and a top-down
    picture of each (walls, partitions, obstacles, furniture, pictures, each task's start, goal and shortest path)."""

    split: str = "dev"
    """dev (for tuning) or test (held out): the split whose seeds are used (dev 100000 + index, test 200000 + index)."""
    count: int = 1
    """How many rooms: indices start .. start + count - 1."""
    start: int = 0
    """The first room's index."""
    out: Path | None = None
    """The folder to write to. Default: the generated rooms' folder, where scene names such as dev-003 are found."""
    force: bool = False
    """Overwrite existing manifests and pictures."""

    def main(self, say) -> None:
        from beings_warp.scene.rooms import SPLIT_BASES, SPLIT_SIZE, default_folder, room_name, write_room

        if self.split not in dict(SPLIT_BASES):
            raise CliError(f"--split must be one of {', '.join(dict(SPLIT_BASES))}, got {self.split!r}")
        if self.count < 1:
            raise CliError(f"--count must be >= 1, got {self.count}")
        if not 0 <= self.start or self.start + self.count > SPLIT_SIZE:
            raise CliError(f"--start and --count must give indices in [0, {SPLIT_SIZE}), got {self.start}..{self.start + self.count - 1}")
        out = self.out if self.out is not None else default_folder()
        names = [room_name(self.split, i) for i in range(self.start, self.start + self.count)]
        existing = [p for n in names for p in (out / f"{n}.toml", out / f"{n}.png") if p.exists()]
        if existing and not self.force:
            more = f" and {len(existing) - 1} more" if len(existing) > 1 else ""
            raise CliError(f"--out {out}: {existing[0]}{more} exist (a manifest may hold your edits); pass --force to overwrite them")
        _check_output("--out", out, folder=True)
        for index in range(self.start, self.start + self.count):
            t0 = time.perf_counter()
            room = write_room(self.split, index, out)
            lengths = ", ".join(f"{k} {p.length:.1f} m" for k, p in room.paths.items())
            print(f"{out / room.name}.toml (+ .png): {room.manifest.description}; paths {lengths} ({time.perf_counter() - t0:.1f} s)")


@dataclass
class SceneCommand:
    """Scenes: list, info, build, render, import, generate."""

    action: Union[
        Annotated[SceneList, _subcommand("list")],
        Annotated[SceneInfo, _subcommand("info")],
        Annotated[SceneBuild, _subcommand("build")],
        Annotated[SceneRender, _subcommand("render")],
        Annotated[SceneImport, _subcommand("import")],
        Annotated[SceneGenerate, _subcommand("generate")],
    ]

    def main(self, say) -> None:
        self.action.main(say)


@dataclass
class RunCommand:
    """Run one BEINGS navigation episode on a scene's task (or to a goal photo from a start pose), with a progress line
    per step and a summary."""

    scene: str = "test-field"
    """Scene name or manifest path."""
    task: str | None = None
    """The scene's task: its start pose and goal image (`beings scene info` lists them); default easy."""
    goal_image: Path | None = None
    """A goal photo (the scene camera's aspect): drive to where it was taken with the map alone, no task or ground truth (needs --start)."""
    start: tuple[float, float, float, float] | None = None
    """The robot's start pose x y z yaw for --goal-image (metres, radians, the scene's world frame)."""
    device: str = "auto"
    """Warp device: auto (CUDA when present), cpu, cuda, cuda:N."""
    seed: int = 0
    """Seeds the controller's sampling and the simulated robot's noise: the same seed gives the same episode on the CPU."""
    method: str = "3DGS+BEINGS"
    """A row of the paper's table (see `beings eval --help`); the default is BEINGS."""
    samples: int | None = None
    """N control sequences a step (default: the device's, beings_warp.device.DeviceDefaults: 32 on CPU, 64 on CUDA)."""
    horizon: int | None = None
    """K controls per sequence (default: the device's: 5 on CPU, 8 on CUDA)."""
    max_steps: int = 50
    """Control steps before the episode counts as failed."""
    viewer: bool = False
    """Stream to a live Rerun viewer (needs rerun-sdk)."""
    save: Path | None = None
    """Write a Rerun recording (.rrd)."""
    json: Path | None = None
    """Write the episode record as JSON (rewritten after every step: `complete` is false until the episode ends)."""
    camera_gap: bool = True
    """Observe through the camera-gap model (blur, noise, exposure, lower resolution)."""
    spacing: float | None = None
    """Build the scene's splats at this spacing (m) instead of the manifest's (coarser = faster on CPU)."""
    prediction_voxel: float | None = None
    """Render the MPC's rollout views from the splats merged per voxel of this size (m); 0: the splats as given."""
    prediction_lod: float | None = None
    """Rollout views at the screen-space LOD: each 0.24 m cell from the coarsest merge spanning <= this many px; 0: off. Default (neither): 2 px."""
    extractor: Path | None = None
    """A learned descriptor for D in place of the VLAD: a torch.export .pt2 file (dynamic batch, 3 x 48 x 64 views) or TorchScript. Loading either runs code stored in the file (pickled objects, TorchScript): use only files from a trusted source."""
    exact_math: bool = False
    """Build the renderer's kernels exactly on a GPU too (NavigatorConfig.fast_math=False; the default there is fast math)."""
    prediction_saturate: float | None = None
    """Rollout views stop a pixel once its transmittance falls below this (RenderConfig.saturate_below; for scenes of many
    faint, large splats: docs/performance.md). Default: off."""
    prediction_merge_large: float | None = None
    """Rollout views from the scene with its translucent splats merged per voxel of this many times their size
    (RenderConfig.merge_large). Default: off."""

    def navigator_config(self, device: wp.Device) -> NavigatorConfig:
        """The NavigatorConfig this command runs on `device` (a Warp device): N and K as given, else the device's
        (DeviceDefaults), the rollout views' merge or LOD (`prediction_for`) and the kernels' math."""
        from beings_warp.device import DeviceDefaults
        from beings_warp.navigation.mpc import MPCConfig
        from beings_warp.navigation.navigator import NavigatorConfig, prediction_for

        defaults = DeviceDefaults.for_device(device)
        n = defaults.samples if self.samples is None else self.samples
        k = defaults.horizon if self.horizon is None else self.horizon
        return NavigatorConfig(mpc=MPCConfig(num_samples=n, horizon=k), fast_math=False if self.exact_math else None,
                               prediction_saturate=self.prediction_saturate, prediction_merge_large=self.prediction_merge_large,
                               **prediction_for(self.prediction_voxel, self.prediction_lod))

    def main(self, say) -> None:
        import json as _json

        from beings_warp.device import resolve_device
        from beings_warp.evaluation.catalog import load
        from beings_warp.evaluation.sim import CameraGap, run_episode

        device = resolve_device(self.device)
        if any(v is not None and v <= 0 for v in (self.samples, self.horizon)) or self.max_steps <= 0:
            raise CliError(f"--samples, --horizon and --max-steps must be positive, got {self.samples}, {self.horizon}, {self.max_steps}")
        if self.seed < 0:
            raise CliError(f"--seed must be a non-negative integer, got {self.seed}")
        if self.save is not None and self.save.suffix != ".rrd":
            raise CliError(f"--save writes a Rerun recording: give it a .rrd path, got {self.save} (the record as JSON is --json)")
        _check_output("--json", self.json)
        _check_output("--save", self.save)
        extractor = None
        if self.extractor is not None:
            from beings_warp.navigation.similarity import TorchExtractor

            try:
                extractor = TorchExtractor.load(self.extractor, str(device))
            except ValueError as exc:
                raise CliError(f"--extractor: {exc}") from None
        if self.spacing is not None and not 0.005 <= self.spacing <= 1.0:
            raise CliError(f"--spacing must lie in [0.005, 1] m, got {self.spacing}")
        import beings_warp.baselines.methods as methods

        methods.check([self.method])
        if self.goal_image is not None or self.start is not None:
            self._run_goal_image(say, device, extractor)
            return
        task = self.task or "easy"
        field = load(self.scene, spacing=self.spacing)
        field.task(task)
        _check_prediction(self.prediction_voxel, self.prediction_lod)
        config = self.navigator_config(device)
        n, k = config.mpc.num_samples, config.mpc.horizon
        logger = None
        if self.viewer or self.save is not None:
            from beings_warp.viz import EpisodeLogger

            logger = EpisodeLogger(field, task, save=self.save, spawn=self.viewer)
        v, lod = config.prediction_voxel, config.prediction_lod
        merged = f", rollouts from splats merged per {v} m" if v else f", rollouts with the {lod} px level of detail" if lod else ""
        say(
            f"{field.name} / {task} on {device}: {self.method}, N={n} rollouts x K={k} steps, "
            f"predicted views {config.view_width}x{config.view_height}{merged}, seed {self.seed}"
            + (f", D from {self.extractor}" if extractor is not None else "")
        )
        say("preparing: splats, vocabulary (cached after the first run), occupancy ...")

        def on_step(step, robot, nav, info):
            if logger is not None:
                logger.log_step(step, robot, nav, info)
            say(_step_line(step, robot, info))

        def keep_record(rec) -> None:  # --json: the record so far after every step (its folder made by _check_output)
            write_text(self.json, _json.dumps(rec.to_dict(), indent=1))

        gap = CameraGap.realistic() if self.camera_gap else CameraGap()
        rec = run_episode(
            field, task, config, device=str(device), seed=self.seed, max_steps=self.max_steps, camera_gap=gap, on_step=on_step, keep_views=logger is not None,
            method=self.method, on_record=keep_record if self.json is not None else None, extractor=extractor,
        )
        per_step = np.mean(rec.step_seconds) if rec.step_seconds else 0.0
        print(
            f"{field.name} {task} seed {self.seed}: {'SUCCESS' if rec.success else 'FAILURE'}  steps {rec.steps}  "
            f"collisions {rec.collisions}  cost {rec.path_cost:.0f} (C* {rec.shortest_cost:.0f})  SPC {rec.spc:.2f}  "
            f"NE {rec.navigation_error:.2f} m  {per_step:.2f} s/step on {device}"
        )
        self._say_written(say)

    def _say_written(self, say) -> None:
        """Name the record and recording files the run wrote."""
        for path in (self.json, self.save):
            if path is not None:
                say(f"wrote {path}")

    def _run_goal_image(self, say, device, extractor) -> None:
        """`--goal-image` with `--start`: sim.run_goal_image, the robot simulated over the scene's splats."""
        import json as _json

        from beings_warp.evaluation.catalog import load
        from beings_warp.evaluation.sim import CameraGap, run_goal_image
        from beings_warp.navigation.navigator import as_rgb_image, camera_image

        if self.goal_image is None or self.start is None:
            raise CliError("--goal-image and --start go together: the photo to drive to, and the robot's start pose x y z yaw")
        if self.task is not None:
            raise CliError(f"--goal-image takes the place of a task's goal and start: give --start, not --task {self.task}")
        if self.method != "3DGS+BEINGS":
            raise CliError(f"--goal-image runs 3DGS+BEINGS only (the baselines need a task's ground truth), got --method {self.method}")
        if not np.all(np.isfinite(self.start)):
            raise CliError(f"--start must be 4 finite numbers x y z yaw, got {self.start}")
        as_rgb_image(self.goal_image, "--goal-image")  # unreadable or truncated: one error naming the file, before any work
        field = load(self.scene, spacing=self.spacing)
        goal = camera_image(self.goal_image, field.camera, "--goal-image")
        _check_prediction(self.prediction_voxel, self.prediction_lod)
        config = self.navigator_config(device)
        logger = None
        if self.viewer or self.save is not None:
            from beings_warp.viz import EpisodeLogger

            logger = EpisodeLogger(field, None, save=self.save, spawn=self.viewer, goal_image=goal)
        start = " ".join(f"{v:g}" for v in self.start)
        say(f"{field.name} / goal image {self.goal_image} from ({start}) on {device}: {self.method} with the map alone (no ground truth), "
            f"N={config.mpc.num_samples} rollouts x K={config.mpc.horizon} steps, seed {self.seed}"
            + (f", D from {self.extractor}" if extractor is not None else ""))
        say("preparing: splats, occupancy, vocabulary (cached after the first run), prior ...")

        def on_step(step, robot, nav, info):
            if logger is not None:
                logger.log_step(step, robot, nav, info)
            say(_step_line(step, robot, info))

        def keep_record(rec) -> None:
            write_text(self.json, _json.dumps(rec.to_dict(), indent=1))

        gap = CameraGap.realistic() if self.camera_gap else CameraGap()
        rec = run_goal_image(
            field, str(self.goal_image), self.start, config, device=str(device), seed=self.seed, max_steps=self.max_steps, camera_gap=gap,
            on_step=on_step, keep_views=logger is not None, on_record=keep_record if self.json is not None else None, extractor=extractor,
        )
        per_step = np.mean(rec.step_seconds) if rec.step_seconds else 0.0
        end = rec.poses[-1]
        print(
            f"{field.name} goal image {self.goal_image.name} seed {self.seed}: {'REACHED' if rec.reached else 'NOT REACHED'} (the navigator's "
            f"arrival)  steps {rec.steps}  collisions {rec.collisions} (the map's occupancy)  distance {rec.distance:.2f} m  "
            f"D {rec.dissimilarity[-1]:.3f}  at ({' '.join(f'{v:.2f}' for v in end)})  {per_step:.2f} s/step on {device}"
        )
        self._say_written(say)


def _overrides(pairs: tuple[str, ...]) -> dict:
    """--set NAME=VALUE ... as a dict; a pair without '=' or an empty name: one CliError."""
    out = {}
    for pair in pairs:
        name, eq, value = pair.partition("=")
        if not eq or not name.strip() or not value.strip():
            raise CliError(f"--set: expected NAME=VALUE (e.g. mpc.goal_weight=600), got {pair!r}")
        out[name.strip()] = value.strip()
    return out


@dataclass
class EvalCommand:
    """Run the paper's benchmark: methods x tasks x trials, resumable; writes the table (Markdown, CSV) and plots."""

    scene: str = "test-field"
    """Scene name or manifest path."""
    tasks: tuple[str, ...] = ("easy", "medium", "hard")
    """The scene's tasks to run."""
    methods: tuple[str, ...] = ()
    """Rows of the table (default: all): VPR+Directly, VPR+FB, Semantic+Directly, Semantic+FB, Semantic+Stubborn,
    Semantic+Uniformly, 3DGS+Directly, 3DGS+BEINGS, "BEINGS w/o Bayes", "BEINGS w/o MC", Random, "BEINGS (paper's J)", "BEINGS fixed prior", then the
    helped baselines "<row>+planner" (paths through the map and the rendered last mile, e.g. "3DGS+Directly+planner")."""
    trials: int = 50
    """Episodes per method and task (seeds 0 .. trials - 1)."""
    split: str | None = None
    """Run the room family's split (dev: for tuning; test: held out) instead of --scene: trial i is instance i, its own
    room, start and goal per difficulty (beings scene generate draws them)."""
    instances: int | None = None
    """With --split: the split's first N instances per difficulty (in place of --trials)."""
    actuation_noise: bool = True
    """Every move lands a few cm and degrees off its target (3 cm, 2 degrees a move)."""
    map_changes: float = 0.0
    """Share of the trials whose world differs from the robot's map (an object moved, one added on the path, a region
    missing from the map, floaters in it), spread evenly over the seeds; 0: the map is the world."""
    map_change_kinds: tuple[str, ...] = ("moved", "added", "missing", "floaters")
    """Which of a changed trial's drawn changes its world keeps (the same draw, the others dropped): what each kind
    costs."""
    set: tuple[str, ...] = ()
    """NavigatorConfig fields for every episode, NAME=VALUE with dotted names (mpc.goal_weight=600 epsilon=0.25): how
    a parameter is tuned on the dev split; each row records them."""
    device: str = "auto"
    """Warp device: auto (CUDA when present), cpu, cuda, cuda:N."""
    workers: int = 0
    """Parallel episode processes (0: one per CPU core on cpu, one on a GPU; with --backend ray: one per CPU or GPU of the cluster)."""
    backend: str = "pool"
    """Where the episodes run: pool (worker processes of this machine) or ray (one Ray actor per worker, each holding its
    scene, renderer and caches; a local Ray started with this machine's CPUs, or the cluster at --address; needs
    pip install 'beings-warp[ray]'). A worker lost mid-episode (e.g. to the out-of-memory killer) is retried once, then
    its episode recorded as failed; a rerun with the same --out runs it again."""
    address: str | None = None
    """With --backend ray: HOST:PORT of a running Ray cluster's head (its nodes need beings-warp installed), instead of a local Ray."""
    out: Path = Path("eval")
    """Folder for episodes.jsonl (one line per finished episode; a rerun resumes), table.md/.csv and plots."""
    samples: int | None = None
    """N rollouts (default: the device's, as `beings run`)."""
    horizon: int | None = None
    """K steps (default: the device's, as `beings run`)."""
    max_steps: int = 50
    """Control steps before an episode counts as failed (at least; see --step-budget)."""
    step_budget: float = 2.0
    """An episode may take max(--max-steps, ceil(this x the least steps along its shortest path)): 50 in the paper's
    room, more on a large room's long paths; 0: --max-steps alone."""
    spacing: float | None = None
    """Build the scene's splats at this spacing (m) instead of the manifest's (coarser = faster on CPU)."""
    prediction_voxel: float | None = None
    """Render the MPC's rollout views from the splats merged per voxel of this size (m); 0: the splats as given."""
    prediction_lod: float | None = None
    """Or with the screen-space level of detail at this many pixels; 0: off. Default (neither): 2 px."""
    extractor: Path | None = None
    """A learned descriptor for D in place of the VLAD, for every method: as `beings run --extractor`."""
    exact_math: bool = False
    """Build the renderer's kernels exactly on a GPU too, as `beings run --exact-math`."""
    goal_camera: tuple[int, int, float] | None = None
    """The goal image taken by another camera than the robot's: WIDTH HEIGHT FOV (degrees), the robot camera's aspect
    and a field of view no wider than its; success is judged by what that camera saw."""

    def main(self, say) -> None:
        import beings_warp.baselines.methods as registry
        from beings_warp.device import resolve_device
        from beings_warp.evaluation.evaluate import EpisodeLineWarning, SweepConfig, check_sweep, sweep_lock

        if self.spacing is not None and not 0.005 <= self.spacing <= 1.0:
            raise CliError(f"--spacing must lie in [0.005, 1] m, got {self.spacing}")
        if self.workers < 0:
            raise CliError(f"--workers must be >= 0, got {self.workers}")
        self._check_backend()
        _check_prediction(self.prediction_voxel, self.prediction_lod)
        for t in self.tasks:
            if t not in ("easy", "medium", "hard") and self.split is not None:
                raise CliError(f"--tasks: a split's instances have the tasks easy, medium and hard, got {t!r}")
        if self.instances is not None and self.split is None:
            raise CliError("--instances counts a split's instances: give --split dev or --split test (or --trials for a scene)")
        if self.split is not None and self.split not in ("dev", "test"):
            raise CliError(f"--split must be dev or test, got {self.split!r}")
        trials = self.instances if self.instances is not None else self.trials
        cfg = SweepConfig(
            scene=self.scene, split=self.split, tasks=list(self.tasks), methods=list(self.methods or registry.METHODS), trials=trials,
            device=self.device, samples=self.samples, horizon=self.horizon, max_steps=self.max_steps, step_budget=self.step_budget,
            spacing=self.spacing,
            prediction_voxel=self.prediction_voxel, prediction_lod=self.prediction_lod,
            extractor=None if self.extractor is None else str(self.extractor), exact_math=self.exact_math,
            actuation_noise=self.actuation_noise, map_changes=self.map_changes,
            map_change_kinds=tuple(self.map_change_kinds), overrides=_overrides(self.set),
            goal_camera=None if self.goal_camera is None else (int(self.goal_camera[0]), int(self.goal_camera[1]), float(self.goal_camera[2])),
        )
        check_sweep(cfg)  # the scene's manifest and tasks here, before any folder or worker (a worker that cannot start is restarted)
        device = resolve_device(self.device)
        if self.extractor is not None:  # refused in one line before any folder or episode (the workers load it again)
            from beings_warp.navigation.similarity import TorchExtractor

            try:
                TorchExtractor.load(self.extractor, str(device))
            except ValueError as exc:
                raise CliError(f"--extractor: {exc}") from None
        made = [p for p in (self.out, *self.out.parents) if not p.exists()]  # deepest first
        _check_output("--out", self.out, folder=True)  # after the options' checks: a refused option leaves no empty folder
        workers = self.workers or (0 if self.backend == "ray" else (os.cpu_count() or 1) if device.is_cpu else 1)  # (ray: the cluster's)
        try:
            with sweep_lock(self.out, say), warnings.catch_warnings():  # one eval a folder
                warnings.simplefilter("ignore", EpisodeLineWarning)  # (each malformed line is said once, in _run_sweep)
                self._run_sweep(say, cfg, device, workers)
        except BaseException:
            if made:
                _remove_unstarted(self.out, made)  # a start that failed leaves no folder behind
            raise

    def _check_backend(self) -> None:
        """--backend and --address: one line each where they cannot work, before any folder."""
        from beings_warp.evaluation.backends import BACKENDS, check_address

        if self.backend not in BACKENDS:
            raise CliError(f"--backend must be one of {', '.join(BACKENDS)}, got {self.backend!r}")
        if self.address is not None and self.backend != "ray":
            raise CliError(f"--address {self.address} names a Ray cluster: give --backend ray with it")
        if self.backend == "ray":
            try:
                import ray  # noqa: F401
            except ImportError:
                raise CliError("--backend ray needs Ray: pip install 'beings-warp[ray]'") from None
            if self.address is not None:
                try:
                    check_address(self.address)
                except ValueError as exc:
                    raise CliError(str(exc)) from None

    def _run_sweep(self, say, cfg, device, workers: int) -> None:
        """The sweep of `cfg` into --out (locked by main): resume check, progress, the episodes, the reports."""
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        from beings_warp.evaluation.evaluate import Sweep, check_resumable, finished, read_episodes, table_markdown, write_reports

        rows = read_episodes(self.out, on_bad=lambda msg: say(f"warning: {msg}"))  # each malformed line said once, then skipped
        check_resumable(cfg, self.out, device.is_cpu)  # before the first line of output
        sweep = Sweep(cfg, self.out)
        todo = len(sweep.jobs())
        done_before = len(finished(rows))
        where = f"the {cfg.split} split's first {cfg.trials} instances" if cfg.split else f"{cfg.trials} trials"
        say(f"{len(cfg.methods)} methods x {len(cfg.tasks)} tasks x {where} on {device}: {todo} episodes to run"
            f"{f', {done_before} already in {self.out}' if done_before else ''}; "
            + (f"{workers} worker(s){' on Ray' if self.backend == 'ray' else ''}" if workers else f"a Ray worker per {'CPU' if device.is_cpu else 'GPU'} of the cluster"))
        with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn()) as bar:
            job = bar.add_task("episodes", total=todo)

            lost = []

            def on_result(row, _total):
                bar.advance(job)
                if row.get("failed"):
                    lost.append(row)
                    bar.console.print(f"{row['method']:20s} {row['task']:6s} {row['scene'] + ' ' if cfg.split else ''}seed {row['seed']:2d}: "
                                      f"FAILED after {row['attempts']} attempt(s): {row['error']}")
                    return
                bar.console.print(
                    f"{row['method']:20s} {row['task']:6s} {row['scene'] + ' ' if cfg.split else ''}seed {row['seed']:2d}: "
                    f"{'SUCCESS' if row['success'] else 'failure'}  "
                    f"steps {row['steps']:2d}  SPC {row['spc']:.2f}  NE {row['navigation_error']:.2f} m  {row['wall_seconds']:.0f} s"
                )

            sweep.run(workers=workers, on_result=on_result, backend=self.backend, address=self.address)
        if lost:
            say(f"{len(lost)} episode(s) failed (no row in the tables); a rerun with the same --out runs them again")
        written = write_reports(self.out)
        print(table_markdown(read_episodes(self.out)))
        say("wrote " + ", ".join(str(p) for p in written.values()))


@dataclass
class BenchCommand:
    """Speed benchmark in one run: render throughput (ours, gsplat, one call per view), the floor (CUDA), MPC steps, episode wall times."""

    device: str = "auto"
    """Warp device: auto (CUDA when present), cpu, cuda, cuda:N."""
    out: Path | None = None
    """Write every figure, the card and the versions as JSON here."""
    views: tuple[int, ...] | None = None
    """Batch sizes (default 64 256 512 1024 2048 on a GPU, 16 64 on a CPU)."""
    resolutions: tuple[str, ...] | None = None
    """64x48, 96x72, 160x120, 320x240 (default the first three on a GPU, 64x48 on a CPU)."""
    scenes: tuple[str, ...] | None = None
    """field (the test field, Hard) and room1m (the demo room at about 1M splats); default both on a GPU, field on a CPU."""
    samples: tuple[int, ...] | None = None
    """MPC N (default 32 64 128 256 on a GPU, 32 on a CPU)."""
    horizons: tuple[int, ...] | None = None
    """MPC K (default 5 8 10 on a GPU, 5 on a CPU)."""
    tasks: tuple[str, ...] = ("easy", "medium", "hard")
    """Tasks whose episode is timed (none: pass --tasks with no value)."""
    repeats: int = 5
    """Timed calls per figure (their median), after one warm-up call."""
    loop_views: int = 16
    """Views timed one call at a time (scaled to the batch)."""
    gsplat: bool = True
    """Compare with gsplat's rasterization() where it is installed (CUDA only)."""
    tile_size: int | None = None
    """Our rasteriser's tile side in pixels (default: the navigator's on the device, DeviceDefaults)."""
    compositor: str = "auto"
    """The renderer's compositor (RenderConfig.compositor; auto: the device's default)."""
    prediction_voxel: float | None = None
    """MPC rollouts from splats merged per voxel (m); 0: off."""
    prediction_lod: float | None = None
    """MPC rollouts with the screen-space LOD (pixels); 0: off. Default (neither) as `beings run`: 2 px."""
    render_lods: tuple[float, ...] | None = None
    """Also render each batch at these screen-space LODs (px), compared with the splats as given (GPU: 0.5 1; CPU: none; none: --render-lods alone)."""
    exact_math: bool = False
    """Build our kernels exactly on a GPU too (RenderConfig.fast_math=False; the default there is fast math, as gsplat's build)."""

    def main(self, say) -> None:
        import beings_warp.evaluation.bench as bench

        _check_prediction(self.prediction_voxel, self.prediction_lod)
        _check_output("--out", self.out)
        cfg = bench.BenchConfig(
            device=self.device, views=self.views, resolutions=self.resolutions, scenes=self.scenes, samples=self.samples,
            horizons=self.horizons, tasks=tuple(self.tasks), repeats=self.repeats, loop_views=self.loop_views, gsplat=self.gsplat,
            tile_size=self.tile_size, compositor=self.compositor, prediction_voxel=self.prediction_voxel,
            prediction_lod=self.prediction_lod, render_lods=None if self.render_lods is None else tuple(self.render_lods),
            exact_math=self.exact_math,
        )
        result = bench.run(cfg, say, self.out)
        if self.out is not None:
            say(f"wrote {self.out}")
        print(bench.markdown(result))


@dataclass
class DevicesCommand:
    """List the Warp devices this machine offers, and versions."""

    def main(self, say) -> None:
        import warp as wp

        from beings_warp.device import resolve_device

        default = resolve_device("auto")
        print(f"beings-warp {__import__('beings_warp').__version__}, warp-lang {wp.__version__}")
        for d in wp.get_devices():
            print(f"{d.alias:8s} {d.name}{'   (default)' if d == default else ''}")


COMMANDS = {
    "run": RunCommand, "eval": EvalCommand, "bench": BenchCommand, "render": RenderCommand, "scene": SceneCommand, "devices": DevicesCommand,
}  # fmt: skip


def parse(argv: list[str] | None = None):
    """The command object (one of COMMANDS' dataclasses) of a command line, e.g. parse(["run", "--samples", "64"])."""
    import tyro  # imported here so the library core runs where tyro is not installed

    return tyro.cli(
        Union[tuple(Annotated[cls, tyro.conf.subcommand(name)] for name, cls in COMMANDS.items())],  # noqa: UP007
        args=argv,
        config=(tyro.conf.OmitSubcommandPrefixes,),
        prog="beings",
        description="BEINGS image-goal navigation with 3D Gaussian Splatting in NVIDIA Warp. "
        "Global flag: --debug (anywhere on the line) prints an error's traceback before its one line.",
    )


DEBUG_FLAG = "--debug"  # a global flag, anywhere on the command line: an error prints its traceback too


def main(argv: list[str] | None = None) -> int:
    """Run a command line; every error becomes one line on stderr and exit status 2 (`error_line`; with --debug the
    traceback first), Ctrl-C one line and 130."""
    args = list(sys.argv[1:] if argv is None else argv)
    debug = DEBUG_FLAG in args
    command = parse([a for a in args if a != DEBUG_FLAG])
    say = lambda msg: print(msg, file=sys.stderr, flush=True)
    try:
        command.main(say)
    except KeyboardInterrupt:
        if debug:
            traceback.print_exc()
        print("beings: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - every error a command meets: one line (the traceback with --debug)
        if debug:
            traceback.print_exc()
        print(f"beings: error: {error_line(exc)}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
