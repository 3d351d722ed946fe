"""Scene manifests: a room, its materials, pictures, boxes, obstacles, camera and tasks, in TOML.

A manifest describes a room geometrically, so that both the splats (built from
its surfaces) and the ground truth (collisions, shortest paths, semantic maps,
"goal in view") come from one description. A manifest may instead wrap a
user's trained PLY (`[ply] path`, `world_from_ply`, optionally `cameras`: its
camera poses), with boxes for the obstacles that ground truth needs; such a
manifest may leave out [room] and [search], which then come from its splats
(`capture.default_boxes`). `beings scene import` writes one for a capture.
[camera] near and far are metres in the world frame (0.2 and 1000).

World frame: metres, z up, the room's floor at z = room.min[2]. Poses are
(x, y, z, yaw). Every field is checked on load; an unknown key, a wrong type,
a pose outside the room or inside a box raises ManifestError naming the file,
the field and the value.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from beings_warp.render.camera import MAX_CAMERA_PIXELS
from beings_warp.scene.occupancy import OccupancyConfig

WALLS = ("px", "py", "nx", "ny")  # the walls at x = max, y = max, x = min, y = min
MAX_ROOM_SIDE = 1000.0  # metres: the longest room side a manifest may give (the occupancy and belief grids span it)
MIN_SPLAT_SPACING = 0.001  # metres: the finest splat_spacing (a scene's or a material's) a manifest may ask for


class ManifestError(ValueError):
    """A scene manifest that cannot be used; the message names file, field and value."""


@dataclass(frozen=True)
class Material:
    """A surface's look: a texture asset (grey or colour) times a tint, repeated every `tile` metres, or a colour."""

    colour: tuple[float, float, float] = (0.7, 0.7, 0.7)
    texture: str | None = None
    tile: float = 1.0
    spacing: float | None = None  # splat spacing for this surface (default: the scene's)


@dataclass(frozen=True)
class Picture:
    """An image hung flat on a wall: centre = (position along the wall, height), size = (width, height) in metres."""

    image: str
    wall: str
    centre: tuple[float, float]
    size: tuple[float, float]
    id: str = ""


@dataclass(frozen=True)
class Box:
    """An axis-aligned box standing on the floor: centre (x, y), size (sx, sy, sz)."""

    id: str
    cls: str
    centre: tuple[float, float]
    size: tuple[float, float, float]
    material: Material = Material()

    def bounds(self, floor_z: float) -> tuple[np.ndarray, np.ndarray]:
        c = np.array([self.centre[0], self.centre[1], floor_z + self.size[2] / 2])
        h = np.array(self.size) / 2
        return c - h, c + h


@dataclass(frozen=True)
class Task:
    """A navigation task: start and goal poses (x, y, z, yaw) and the obstacles it places."""

    name: str
    start: tuple[float, float, float, float]
    goal: tuple[float, float, float, float]
    obstacles: tuple[str, ...] = ()
    description: str = ""


@dataclass(frozen=True)
class CameraSpec:
    width: int = 320
    height: int = 240
    fov: float = 90.0
    near: float = 0.2  # clipping planes, metres in the world frame (metric after world_from_ply, whatever the PLY's units)
    far: float = 1000.0


@dataclass(frozen=True)
class Manifest:
    """One scene, as loaded and validated from its TOML file."""

    name: str
    path: Path
    room_min: tuple[float, float, float]
    room_max: tuple[float, float, float]
    floor: Material
    ceiling: Material
    walls: dict[str, Material]
    pictures: tuple[Picture, ...]
    boxes: tuple[Box, ...]  # present in every task
    obstacles: tuple[Box, ...]  # present only in the tasks that list them
    search_min: tuple[float, float, float]
    search_max: tuple[float, float, float]
    search_cell: float
    robot_radius: float
    camera: CameraSpec
    tasks: dict[str, Task]
    description: str = ""
    seed: int = 0
    splat_spacing: float = 0.04
    ply_path: Path | None = None
    world_from_ply: tuple | None = None
    ply_cameras: Path | None = None  # [ply] cameras: the capture's camera poses (capture.read_cameras), in the PLY frame
    text: str = field(default="", repr=False)  # the file's text, for cache keys
    occupancy: OccupancyConfig = field(default_factory=OccupancyConfig)  # [occupancy]: the planner's obstacles and bound

    def obstacle(self, obstacle_id: str) -> Box:
        for b in self.obstacles:
            if b.id == obstacle_id:
                return b
        raise KeyError(obstacle_id)

    def task_boxes(self, task: str) -> tuple[Box, ...]:
        """Every box standing in the room during `task`: the permanent ones and the task's obstacles."""
        return self.boxes + tuple(self.obstacle(o) for o in self.tasks[task].obstacles)


# --------------------------------------------------------------------- parsing
class _Reader:
    """Typed access to one TOML table, with errors that name the file and the dotted field."""

    def __init__(self, src: str, table: dict, where: str) -> None:
        self.src, self.table, self.where = src, table, where
        self.used: set[str] = set()

    def _name(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def fail(self, key: str, msg: str):
        raise ManifestError(f"{self.src}: {self._name(key)}: {msg}")

    def has(self, key: str) -> bool:
        return key in self.table

    def get(self, key: str, default=None, required: bool = False):
        self.used.add(key)
        if key not in self.table:
            if required:
                raise ManifestError(f"{self.src}: missing field {self._name(key)}")
            return default
        return self.table[key]

    def number(self, key: str, default=None, required=False, positive=False) -> float:
        v = self.get(key, default, required)
        if v is None:
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            self.fail(key, f"expected a finite number, got {v!r}")
        if positive and v <= 0:
            self.fail(key, f"must be > 0, got {v!r}")
        return float(v)

    def integer(self, key: str, default=None, required=False, positive=False) -> int:
        v = self.get(key, default, required)
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(key, f"expected an integer, got {v!r}")
        if positive and v <= 0:
            self.fail(key, f"must be > 0, got {v!r}")
        return v

    def string(self, key: str, default=None, required=False, choices=None) -> str:
        v = self.get(key, default, required)
        if v is None:
            return v
        if not isinstance(v, str):
            self.fail(key, f"expected a string, got {v!r}")
        if choices is not None and v not in choices:
            self.fail(key, f"expected one of {list(choices)}, got {v!r}")
        return v

    def vector(self, key: str, n: int, default=None, required=False, lo=None, hi=None) -> tuple[float, ...]:
        v = self.get(key, default, required)
        if v is None:
            return v
        if (
            not isinstance(v, (list, tuple))
            or len(v) != n
            or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) for x in v)
        ):
            self.fail(key, f"expected {n} finite numbers, got {v!r}")
        if lo is not None and any(x < lo for x in v) or hi is not None and any(x > hi for x in v):
            self.fail(key, f"values must lie in [{lo}, {hi}], got {v!r}")
        return tuple(float(x) for x in v)

    def sub(self, key: str, required=False) -> "_Reader":
        v = self.get(key, {} if not required else None, required)
        if not isinstance(v, dict):
            self.fail(key, f"expected a table, got {v!r}")
        return _Reader(self.src, v, self._name(key))

    def subs(self, key: str) -> list["_Reader"]:
        v = self.get(key, [])
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            self.fail(key, f"expected an array of tables ([[{key}]]), got {v!r}")
        return [_Reader(self.src, x, f"{self._name(key)}[{i}]") for i, x in enumerate(v)]

    def done(self) -> None:
        unknown = sorted(set(self.table) - self.used)
        if unknown:
            where = f"in [{self.where}]" if self.where else "at the top level"
            raise ManifestError(f"{self.src}: unknown key(s) {unknown} {where}")


def _spacing(r: _Reader, key: str, default: float | None) -> float | None:
    """A splat spacing (m), at least MIN_SPLAT_SPACING."""
    v = r.number(key, default, positive=True)
    if v is not None and v < MIN_SPLAT_SPACING:
        r.fail(key, f"must be at least {MIN_SPLAT_SPACING} m (a millimetre; the build's memory check bounds coarser ones), got {v!r}")
    return v


def _material(r: _Reader, assets: Path) -> Material:
    m = Material(
        colour=r.vector("colour", 3, (0.7, 0.7, 0.7), lo=0.0, hi=1.0),
        texture=r.string("texture"),
        tile=r.number("tile", 1.0, positive=True),
        spacing=_spacing(r, "spacing", None),
    )
    if m.texture is not None and not (assets / f"{m.texture}.jpg").is_file() and not (assets / f"{m.texture}.png").is_file():
        r.fail("texture", f"no asset {m.texture!r} in {assets}")
    r.done()
    return m


def _box(r: _Reader, assets: Path, default_cls: str) -> Box:
    b = Box(
        id=r.string("id", required=True),
        cls=r.string("class", default_cls),
        centre=r.vector("centre", 2, required=True),
        size=r.vector("size", 3, required=True, lo=1e-3),
        material=_material(r.sub("material"), assets),
    )
    r.done()
    return b


def _string_list(r: _Reader, key: str) -> tuple[str, ...]:
    v = r.get(key, [])
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        r.fail(key, f"expected a list of ids such as [\"m1\"], got {v!r}")
    return tuple(v)


def _pose(r: _Reader, key: str) -> tuple[float, float, float, float]:
    return r.vector(key, 4, required=True)


def _occupancy(r: _Reader, built: bool) -> OccupancyConfig:
    """The [occupancy] table over its defaults: `OccupancyConfig()` for a trained PLY, `OccupancyConfig.exact()` for
    a built room (its splats are its surfaces: no floaters or oversized splats to filter). max_sigma may be inf."""
    base = OccupancyConfig.exact() if built else OccupancyConfig()
    max_sigma = r.get("max_sigma", base.max_sigma)
    if isinstance(max_sigma, bool) or not isinstance(max_sigma, (int, float)) or not max_sigma > 0:
        r.fail("max_sigma", f"expected a number > 0 (metres; inf: no limit), got {max_sigma!r}")
    values = {
        "min_opacity": r.number("min_opacity", base.min_opacity),
        "sigmas": r.number("sigmas", base.sigmas),
        "max_sigma": float(max_sigma),
        "min_neighbours": r.integer("min_neighbours", base.min_neighbours),
        "isolation_sigmas": r.number("isolation_sigmas", base.isolation_sigmas),
        "isolation_distance": r.number("isolation_distance", base.isolation_distance),
        "margin": r.number("margin", base.margin),
        "bound": r.string("bound", base.bound, choices=("auto", "room", "splats")),
        "carve_rays": r.integer("carve_rays", base.carve_rays, positive=True),
    }
    r.done()
    try:
        return OccupancyConfig(**values)
    except ValueError as exc:
        raise ManifestError(f"{r.src}: occupancy: {exc}") from None


def _splat_boxes(src: str, folder: Path, ply_path: str | None, world_from_ply, robot_radius: float, room, search):
    """The [room] and [search] boxes a [ply] manifest leaves out, from its splats in the world frame
    (`capture.default_boxes`: the opaque splats' 1st..99th percentiles; the room less the robot radius at 0.8..1.6 m)."""
    from beings_warp.scene.capture import default_boxes
    from beings_warp.scene.gaussians import GaussianScene, SceneError

    missing = " and ".join(t for t, given in (("[room]", room is not None), ("[search]", search is not None)) if not given)
    if not ply_path:
        raise ManifestError(f"{src}: ply.path: missing, and {missing} left out would come from its splats")
    try:
        scene = GaussianScene.from_ply(folder / ply_path)  # in its own frame: default_boxes moves only the means
        return default_boxes(scene, np.eye(4) if world_from_ply is None else np.asarray(world_from_ply), robot_radius, room, search)
    except SceneError as exc:
        raise ManifestError(f"{src}: ply: {missing} left out come from the splats, which cannot be used: {exc}") from None


def load_manifest(path: str | Path) -> Manifest:
    """Read and validate a scene manifest (TOML)."""
    path = Path(path)
    src = str(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ManifestError(f"{src}: cannot read ({exc.strerror or exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ManifestError(f"{src}: not valid TOML ({exc})") from None
    assets = path.parent / "assets"
    top = _Reader(src, data, "")
    name = top.string("name", required=True)
    has_ply = top.has("ply")  # a trained PLY's [room] and [search] may be left out: then they come from its splats
    room_given = top.has("room") or not has_ply
    room = top.sub("room", required=not has_ply)
    room_min = room.vector("min", 3, required=room_given)
    room_max = room.vector("max", 3, required=room_given)
    if room_given and any(a >= b for a, b in zip(room_min, room_max)):
        room.fail("max", f"must exceed room.min {list(room_min)} on every axis, got {list(room_max)}")
    if room_given and max(b - a for a, b in zip(room_min, room_max)) > MAX_ROOM_SIDE:
        room.fail("max", f"a room side of {max(b - a for a, b in zip(room_min, room_max)):g} m (room.min {list(room_min)}, room.max {list(room_max)}) "
                         f"is longer than the {MAX_ROOM_SIDE:g} m a manifest may give")
    floor = _material(room.sub("floor"), assets)
    ceiling = _material(room.sub("ceiling"), assets)
    walls = {w: _material(room.sub(f"wall_{w}"), assets) for w in WALLS}
    room.done()

    pictures = []
    for r in top.subs("pictures"):
        p = Picture(
            image=r.string("image", required=True),
            wall=r.string("wall", required=True, choices=WALLS),
            centre=r.vector("centre", 2, required=True),
            size=r.vector("size", 2, required=True, lo=1e-3),
            id=r.string("id", ""),
        )
        if not (assets / f"{p.image}.jpg").is_file() and not (assets / f"{p.image}.png").is_file():
            r.fail("image", f"no asset {p.image!r} in {assets}")
        r.done()
        pictures.append(p)
    boxes = tuple(_box(r, assets, "furniture") for r in top.subs("boxes"))
    obstacles = tuple(_box(r, assets, "obstacle") for r in top.subs("obstacles"))
    ids = [b.id for b in boxes + obstacles]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise ManifestError(f"{src}: box/obstacle ids must be unique, repeated: {dup}")

    search_given = top.has("search") or not has_ply
    search = top.sub("search", required=not has_ply)
    search_min = search.vector("min", 3, required=search_given)
    search_max = search.vector("max", 3, required=search_given)
    search_cell = search.number("cell", 0.5, positive=True)
    search.done()
    robot = top.sub("robot")
    robot_radius = robot.number("radius", 0.25, positive=True)
    robot.done()
    cam = top.sub("camera")
    camera = CameraSpec(cam.integer("width", 320, positive=True), cam.integer("height", 240, positive=True), cam.number("fov", 90.0, positive=True),
                        cam.number("near", 0.2, positive=True), cam.number("far", 1000.0, positive=True))
    if not camera.fov < 180:
        cam.fail("fov", f"must be below 180 degrees, got {camera.fov}")
    if camera.width * camera.height > MAX_CAMERA_PIXELS:
        cam.fail("width", f"{camera.width}x{camera.height} is {camera.width * camera.height:,} pixels, more than the {MAX_CAMERA_PIXELS:,} a camera may have")
    if not camera.near < camera.far:
        cam.fail("far", f"must exceed camera.near ({camera.near}), got {camera.far}")
    cam.done()
    ply = top.sub("ply")
    ply_path = ply.string("path")
    ply_cameras = ply.string("cameras")
    if ply_cameras and not (path.parent / ply_cameras).exists():
        ply.fail("cameras", f"no such file or folder {str(path.parent / ply_cameras)!r}")
    world_from_ply = ply.get("world_from_ply")
    if world_from_ply is not None:
        arr = np.asarray(world_from_ply, dtype=object)
        if arr.shape != (4, 4):
            ply.fail("world_from_ply", f"expected a 4x4 array of numbers, got {world_from_ply!r}")
        world_from_ply = tuple(tuple(float(x) for x in row) for row in world_from_ply)
    ply.done()
    if not (room_given and search_given):
        room_min, room_max, search_min, search_max = _splat_boxes(
            src, path.parent, ply_path, world_from_ply, robot_radius,
            (room_min, room_max) if room_given else None, (search_min, search_max) if search_given else None,
        )
    occupancy = _occupancy(top.sub("occupancy"), built=ply_path is None)

    tasks: dict[str, Task] = {}
    task_tables = top.sub("tasks")
    for tname in list(task_tables.table):
        r = task_tables.sub(tname)
        t = Task(
            name=tname,
            start=_pose(r, "start"),
            goal=_pose(r, "goal"),
            obstacles=_string_list(r, "obstacles"),
            description=r.string("description", ""),
        )
        r.done()
        tasks[tname] = t
    task_tables.done()
    manifest = Manifest(
        name=name,
        path=path,
        room_min=room_min,
        room_max=room_max,
        floor=floor,
        ceiling=ceiling,
        walls=walls,
        pictures=tuple(pictures),
        boxes=boxes,
        obstacles=obstacles,
        search_min=search_min,
        search_max=search_max,
        search_cell=search_cell,
        robot_radius=robot_radius,
        camera=camera,
        tasks=tasks,
        description=top.string("description", ""),
        seed=top.integer("seed", 0),
        splat_spacing=_spacing(top, "splat_spacing", 0.04),
        ply_path=(path.parent / ply_path) if ply_path else None,
        world_from_ply=world_from_ply,
        ply_cameras=(path.parent / ply_cameras) if ply_cameras else None,
        text=text,
        occupancy=occupancy,
    )
    top.done()
    _check_geometry(manifest)
    return manifest


def _inside_box(p: np.ndarray, lo: np.ndarray, hi: np.ndarray, margin: float) -> bool:
    """Whether the ball of radius margin around p meets the box [lo, hi]."""
    q = np.clip(p, lo, hi)
    return bool(np.linalg.norm(p - q) < margin)


def _check_geometry(m: Manifest) -> None:
    src = str(m.path)
    lo, hi = np.array(m.room_min), np.array(m.room_max)
    slo, shi = np.array(m.search_min), np.array(m.search_max)
    if np.any(slo >= shi) or np.any(slo < lo) or np.any(shi > hi):
        raise ManifestError(f"{src}: search: bounds {list(m.search_min)}..{list(m.search_max)} must be a box inside the room")
    for b in m.boxes + m.obstacles:
        blo, bhi = b.bounds(m.room_min[2])
        if np.any(blo < lo - 1e-9) or np.any(bhi > hi + 1e-9):
            raise ManifestError(f"{src}: box {b.id!r}: extends outside the room ({blo.round(3).tolist()}..{bhi.round(3).tolist()})")
    for p in m.pictures:
        along = (lo[1], hi[1]) if p.wall in ("px", "nx") else (lo[0], hi[0])
        if not (along[0] <= p.centre[0] - p.size[0] / 2 and p.centre[0] + p.size[0] / 2 <= along[1]) or not (
            lo[2] <= p.centre[1] - p.size[1] / 2 and p.centre[1] + p.size[1] / 2 <= hi[2]
        ):
            raise ManifestError(f"{src}: picture {p.image!r} on wall {p.wall}: does not fit on the wall (centre {p.centre}, size {p.size})")
    obstacle_ids = {b.id for b in m.obstacles}
    for t in m.tasks.values():
        for o in t.obstacles:
            if o not in obstacle_ids:
                raise ManifestError(f"{src}: tasks.{t.name}.obstacles: unknown obstacle {o!r} (known: {sorted(obstacle_ids)})")
        for which in ("start", "goal"):
            pose = np.array(getattr(t, which))
            pos = pose[:3]
            if np.any(pos < lo + m.robot_radius) or np.any(pos > hi - m.robot_radius):
                raise ManifestError(
                    f"{src}: tasks.{t.name}.{which}: position {pos.tolist()} is outside the room "
                    f"{list(m.room_min)}..{list(m.room_max)} (less the robot radius {m.robot_radius} m)"
                )
            for b in m.boxes + tuple(m.obstacle(o) for o in t.obstacles):
                blo, bhi = b.bounds(m.room_min[2])
                if _inside_box(pos, blo, bhi, m.robot_radius):
                    raise ManifestError(
                        f"{src}: tasks.{t.name}.{which}: position {pos.tolist()} is inside box {b.id!r} "
                        f"(or within the robot radius {m.robot_radius} m of it)"
                    )


def object_table(manifest: Manifest, boxes: tuple[Box, ...]) -> list[tuple[str, str]]:
    """(name, class) of every labelled object, in label order: floor, ceiling, the four walls,
    the pictures, then `boxes`. Splat labels and ground-truth maps index this list."""
    table = [("floor", "floor"), ("ceiling", "ceiling")] + [(f"wall_{w}", "wall") for w in WALLS]
    table += [(p.id or f"picture_{p.image}", "picture") for p in manifest.pictures]
    table += [(b.id, b.cls) for b in boxes]
    return table
