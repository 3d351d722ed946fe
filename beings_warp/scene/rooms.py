"""A seeded family of rooms with Easy / Medium / Hard tasks (issue 40): manifest text out, then built and cached
like any scene (`catalog.load("dev-003")`, `beings scene build dev-003`).

Seeds: room `index` of split `split` has seed SPLIT_BASES[split] + index (dev 100000 + i, test 200000 + i for
0 <= i < SPLIT_SIZE, so the splits never share a seed); the manifest's `seed` (the splats' jitter) is that seed.
Attempt a of a room draws everything from numpy's default_rng([seed, a]); a layout in which some difficulty
cannot be sampled within the config's tries is drawn again with attempt a + 1, at most max_attempts times (then a
ValueError). The same (split, index, config) gives the same text byte for byte.

Layout (RoomFamilyConfig), all in metres, centred on the origin, floor at z = 0:

- a room sx x sy x height, sides uniform in `size` (0.1 m steps);
- one to max_rooms sub-rooms made by partitions: full-height thin textured boxes of class "partition" across the
  room (a third sub-room: across the larger part, parallel or perpendicular), each with a doorway of door_width
  between its two boxes; a room whose longer side is below small_room has at least two sub-rooms;
- up to max_stubs stub walls (one partition box from a wall near a corner: an alcove behind it);
- furniture of the test field's four kinds against walls, in corners or free, with a kind twice in two corners at
  times (look-alike corners);
- 0-8 obstacles 0.5 x 0.5 x 1.5 m like the field's (a room without partitions has at least
  `TaskRules.hard_obstacles` of them, so that Hard can be sampled);
- pictures on the four walls drawn from the assets with repeats (one picture on two or three walls); one or two
  walls are plain colour (low texture), the others textured.

Tasks: every obstacle stands in every task (each task lists them all). The sampler draws candidates by the rules
of `beings_warp.evaluation.instances` with margins (overlaps view_margin from the 0.5 threshold, lengths
path_margin inside their bounds) and accepts one only when `difficulty_violations` finds nothing on the ground
truth; Medium's candidates straddle an obstacle (or furniture where there is none) on the start-goal line. Each
task's description ends with its shortest path length and C* (GroundTruth.shortest_path().cost).
"""

from __future__ import annotations

import math
import os
import re
import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from beings_warp.atomic import private_sibling, replace_from
from beings_warp.evaluation.ground_truth import GOAL_IN_VIEW_OVERLAP, GroundTruth, ShortestPath
from beings_warp.evaluation.instances import (
    DIFFICULTIES,
    PARTITION,
    TaskRules,
    boxes_between,
    difficulty_violations,
    doorways,
    doorways_crossed,
    goal_view,
    segment_box_distance,
    yaw_poses,
)
from beings_warp.render.camera import Camera
from beings_warp.scene.manifest import WALLS, Box, CameraSpec, Manifest, Material, Picture, Task
from beings_warp.scene.occupancy import OccupancyConfig

SPLIT_BASES = (("dev", 100_000), ("test", 200_000))  # seed = base + index
SPLIT_SIZE = 100_000  # indices per split: 0 <= index < SPLIT_SIZE
ROOM_NAME = re.compile(r"^(dev|test)-(\d{3,})$")
# the test field's furniture: (class, size, material)
FURNITURE = (
    ("cabinet", (0.8, 0.8, 1.2), Material((0.80, 0.15, 0.12))),
    ("shelf", (0.5, 1.6, 1.8), Material((0.25, 0.35, 0.85), "brick", 0.5)),
    ("table", (1.0, 0.6, 0.8), Material((0.15, 0.65, 0.25))),
    ("crate", (0.6, 0.6, 0.6), Material((0.75, 0.55, 0.30), "gravel", 0.6)),
)
OBSTACLE_SIZE = (0.5, 0.5, 1.5)
OBSTACLE_MATERIAL = Material((0.6, 0.6, 0.62), "grass", 0.5)
CEILING_COLOUR = (0.92, 0.92, 0.88)


@dataclass(frozen=True)
class RoomFamilyConfig:
    """The room family's ranges (metres), the generated rooms' splat spacing and the sampler's budgets."""

    size: tuple[float, float] = (6.0, 14.0)  # each side of the room uniform in this range
    height: float = 2.0
    max_rooms: int = 3  # sub-rooms, 1..max_rooms
    small_room: float = 9.0  # a room whose longer side is below this has at least two sub-rooms
    min_subroom: float = 2.5  # the narrowest side of a sub-room
    door_width: float = 1.0
    partition_thickness: float = 0.1
    max_stubs: int = 2  # stub walls that make alcoves
    obstacles: tuple[int, int] = (0, 8)
    furniture: tuple[int, int] = (2, 5)
    pictures: tuple[int, int] = (3, 7)
    plain_walls: tuple[int, int] = (1, 2)  # low-texture walls
    splat_spacing: float = 0.05  # 14 x 14 m with two partitions: about 215k splats
    ceiling_spacing: float = 0.07  # the plain ceiling (coarser shows its splat lattice)
    robot_radius: float = 0.25
    start_height: tuple[float, float] = (1.0, 1.2)
    goal_height: tuple[float, float] = (1.0, 1.2)
    textures: tuple[str, ...] = ("brick", "grass", "gravel")
    images: tuple[str, ...] = ("astronaut", "coffee", "rocket", "chelsea", "hubble")
    camera: tuple[int, int, float] = (320, 240, 90.0)  # width, height, horizontal fov in degrees
    rules: TaskRules = field(default_factory=TaskRules)
    view_margin: float = 0.2  # the sampler keeps view overlaps this far from GOAL_IN_VIEW_OVERLAP
    path_margin: float = 0.2  # and path lengths this far inside their rules
    tries: int = 40  # candidate draws per difficulty and attempt
    path_checks: int = 4  # ground-truth shortest paths per difficulty and attempt
    max_attempts: int = 12  # layouts per room before giving up

    def __post_init__(self) -> None:
        checks = [
            ("size", 3.0 <= self.size[0] <= self.size[1], "must be 3 <= lo <= hi"),
            ("height", self.height > 2 * self.robot_radius + 0.5, "must exceed the robot's diameter + 0.5 m"),
            ("max_rooms", 1 <= self.max_rooms <= 3, "must lie in 1..3"),
            ("min_subroom", self.min_subroom >= 4 * self.robot_radius, "must be at least twice the robot's diameter"),
            ("door_width", 2 * self.robot_radius < self.door_width < self.min_subroom, "must lie between the robot's diameter and min_subroom"),
            ("partition_thickness", 0 < self.partition_thickness <= 0.5, "must lie in (0, 0.5]"),
            ("max_stubs", self.max_stubs >= 0, "must be >= 0"),
            ("splat_spacing", self.splat_spacing > 0 and self.ceiling_spacing > 0, "and ceiling_spacing must be > 0"),
            ("robot_radius", self.robot_radius > 0, "must be > 0"),
            ("textures", len(self.textures) > 0 and len(self.images) > 0, "and images must not be empty"),
            ("tries", self.tries >= 1 and self.path_checks >= 1 and self.max_attempts >= 1, "path_checks and max_attempts must be >= 1"),
            ("view_margin", 0 <= self.view_margin < GOAL_IN_VIEW_OVERLAP and self.path_margin >= 0, "must lie in [0, 0.5), path_margin >= 0"),
        ]
        for name in ("obstacles", "furniture", "pictures", "plain_walls"):
            lo, hi = getattr(self, name)
            checks.append((name, 0 <= lo <= hi, "must be 0 <= lo <= hi"))
        checks.append(("plain_walls", self.plain_walls[1] < len(WALLS), "must leave a textured wall"))
        checks.append(("pictures", self.pictures[0] >= 2, "must be at least 2 (one picture on two walls)"))
        for name, height in (("start_height", self.start_height), ("goal_height", self.goal_height)):
            checks.append((name, self.robot_radius + 0.05 <= height[0] <= height[1] <= self.height - self.robot_radius - 0.05, "must lie inside the room's free height"))
        for name, ok, msg in checks:
            if not ok:
                raise ValueError(f"RoomFamilyConfig.{name}: {msg}, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class GeneratedRoom:
    """One room of the family: its manifest text, the Manifest it loads to (path aside), and each task's shortest path."""

    name: str
    split: str
    index: int
    seed: int
    attempt: int
    text: str
    manifest: Manifest
    paths: dict[str, ShortestPath]
    sub_rooms: int


# ------------------------------------------------------------------- seeds and names
def split_seed(split: str, index: int) -> int:
    """The seed of room `index` of `split`: SPLIT_BASES[split] + index."""
    bases = dict(SPLIT_BASES)
    if split not in bases:
        raise ValueError(f"rooms: split must be one of {list(bases)}, got {split!r}")
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < SPLIT_SIZE:
        raise ValueError(f"rooms: index must be an integer in [0, {SPLIT_SIZE}), got {index!r}")
    return bases[split] + int(index)


def room_name(split: str, index: int) -> str:
    """The scene name of a room: <split>-<index:03d>."""
    split_seed(split, index)
    return f"{split}-{int(index):03d}"


def packaged_assets() -> Path:
    """The built-in scenes' assets folder (scene_data/assets where installed, scenes/assets in a checkout)."""
    package = Path(__file__).resolve().parents[1]
    for d in (package / "scene_data" / "assets", package.parent / "scenes" / "assets"):
        if d.is_dir():
            return d
    raise ValueError(f"rooms: no assets folder in {package / 'scene_data'} or {package.parent / 'scenes'}")


def default_folder() -> Path:
    """Where generated rooms go by default, and where the catalog finds them by name: <cache root>/rooms
    (beside builder.cache_dir(): $BEINGS_CACHE_DIR/rooms, else ~/.cache/beings-warp/rooms)."""
    from beings_warp.scene.builder import cache_dir

    return cache_dir().parent / "rooms"


# ------------------------------------------------------------------- layout
@dataclass
class _Layout:
    """A room being drawn: the parts of its manifest, and keep-out rectangles (doorways) for placement."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    floor: Material
    walls: dict[str, Material]
    partitions: list[Box] = field(default_factory=list)
    furniture: list[Box] = field(default_factory=list)
    obstacles: list[Box] = field(default_factory=list)
    pictures: list[Picture] = field(default_factory=list)
    keepouts: list[tuple[float, float, float, float]] = field(default_factory=list)
    sub_rooms: int = 1

    def boxes(self) -> list[Box]:
        return self.partitions + self.furniture + self.obstacles


def _q(v: float, step: float = 0.01) -> float:
    """v rounded to a multiple of step, then to 3 decimals (the manifest writes it exactly), no negative zero."""
    return round(round(v / step) * step, 3) + 0.0


def _tint(rng: np.random.Generator, lo: float, hi: float) -> tuple[float, float, float]:
    """A colour of grey level uniform in [lo, hi], each channel within 0.15 of it (muted, as rooms are)."""
    grey = float(rng.uniform(lo, hi))
    return tuple(_q(float(np.clip(grey + c, 0.0, 1.0))) for c in rng.uniform(-0.15, 0.15, 3))


def _textured(rng: np.random.Generator, cfg: RoomFamilyConfig, tile: tuple[float, float]) -> Material:
    return Material(_tint(rng, 0.55, 0.85), str(rng.choice(cfg.textures)), _q(float(rng.uniform(*tile))))


def _rect(box: Box) -> tuple[float, float, float, float]:
    return (box.centre[0] - box.size[0] / 2, box.centre[1] - box.size[1] / 2, box.centre[0] + box.size[0] / 2, box.centre[1] + box.size[1] / 2)


def _gap(a, b) -> float:
    """Distance between two rectangles (x0, y0, x1, y1); 0 where they touch or overlap."""
    dx = max(b[0] - a[2], a[0] - b[2], 0.0)
    dy = max(b[1] - a[3], a[1] - b[3], 0.0)
    return math.hypot(dx, dy)


def _fits(lay: _Layout, rect, gap: float, wall_gap: float = 0.0) -> bool:
    lo, hi = lay.lo, lay.hi
    if rect[0] < lo[0] + wall_gap or rect[1] < lo[1] + wall_gap or rect[2] > hi[0] - wall_gap or rect[3] > hi[1] - wall_gap:
        return False
    if any(_gap(rect, _rect(b)) < gap for b in lay.boxes()):
        return False
    return all(_gap(rect, k) > 0 for k in lay.keepouts)


def _box(box_id: str, cls: str, cx: float, cy: float, sx: float, sy: float, sz: float, material: Material) -> Box:
    return Box(box_id, cls, (_q(cx), _q(cy)), (_q(sx), _q(sy), _q(sz)), material)


def _box_between(box_id: str, cls: str, x0: float, y0: float, x1: float, y1: float, sz: float, material: Material) -> Box:
    """A box over the rectangle x0..x1, y0..y1 (ends rounded to 0.01 m; centre and size from them, so that a box
    that meets a wall ends on it)."""
    x0, y0, x1, y1 = (_q(v) for v in (x0, y0, x1, y1))
    return Box(box_id, cls, (_q((x0 + x1) / 2, 0.005), _q((y0 + y1) / 2, 0.005)), (_q(x1 - x0), _q(y1 - y0), _q(sz)), material)


def _partition(lay: _Layout, rng, cfg: RoomFamilyConfig, k: int, axis: int, coord: float, span: tuple[float, float], material: Material) -> None:
    """Two full-height boxes on the plane x (axis 0) or y (axis 1) = coord across span, a doorway between them."""
    t, w = cfg.partition_thickness, cfg.door_width
    a = _q(float(rng.uniform(span[0] + 0.6, span[1] - 0.6 - w)), 0.05)
    for tag, (s0, s1) in (("a", (span[0], a)), ("b", (a + w, span[1]))):
        rect = (coord - t / 2, s0, coord + t / 2, s1) if axis == 0 else (s0, coord - t / 2, s1, coord + t / 2)
        lay.partitions.append(_box_between(f"partition{k}{tag}", PARTITION, *rect, cfg.height, material))
    reach = 1.0  # furniture and obstacles keep this far from a doorway on either side
    lay.keepouts.append((coord - reach, a, coord + reach, a + w) if axis == 0 else (a, coord - reach, a + w, coord + reach))


def _partitions(lay: _Layout, rng, cfg: RoomFamilyConfig) -> None:
    lo, hi = np.array(lay.lo[:2]), np.array(lay.hi[:2])
    size = hi - lo
    t, m = cfg.partition_thickness, cfg.min_subroom
    rooms = int(rng.integers(1, cfg.max_rooms + 1))
    if size.max() < cfg.small_room:
        rooms = max(rooms, min(2, cfg.max_rooms))
    long_axis = 0 if size[0] >= size[1] else 1
    other = 1 - long_axis
    material = _textured(rng, cfg, (0.5, 1.0))
    if rooms < 2 or size[long_axis] < 2 * m + t:
        lay.sub_rooms = 1
        return
    c1 = _q(float(np.clip(lo[long_axis] + rng.uniform(0.35, 0.65) * size[long_axis], lo[long_axis] + m + t / 2, hi[long_axis] - m - t / 2)), 0.05)
    _partition(lay, rng, cfg, 1, long_axis, c1, (lo[other], hi[other]), material)
    lay.sub_rooms = 2
    if rooms < 3:
        return
    parts = [(lo[long_axis], c1 - t / 2), (c1 + t / 2, hi[long_axis])]
    big = max(parts, key=lambda p: p[1] - p[0])
    if big[1] - big[0] >= 2 * m + t and rng.random() < 0.5:  # parallel: three strips
        c2 = _q(float(rng.uniform(big[0] + m + t / 2, big[1] - m - t / 2)), 0.05)
        _partition(lay, rng, cfg, 2, long_axis, c2, (lo[other], hi[other]), material)
        lay.sub_rooms = 3
    elif size[other] >= 2 * m + t and big[1] - big[0] >= 2 * 0.6 + cfg.door_width + 0.2:  # across the larger part
        c2 = _q(float(np.clip(lo[other] + rng.uniform(0.35, 0.65) * size[other], lo[other] + m + t / 2, hi[other] - m - t / 2)), 0.05)
        _partition(lay, rng, cfg, 2, other, c2, (_q(big[0]), _q(big[1])), material)
        lay.sub_rooms = 3


def _stubs(lay: _Layout, rng, cfg: RoomFamilyConfig) -> None:
    """Stub walls from a wall, 1.2-2 m from a corner: an alcove between the stub and the corner."""
    material = lay.partitions[0].material if lay.partitions else _textured(rng, cfg, (0.5, 1.0))
    t = cfg.partition_thickness
    for k in range(int(rng.integers(0, cfg.max_stubs + 1))):
        for _ in range(20):
            wall = str(rng.choice(WALLS))
            length, offset, end = float(rng.uniform(1.0, 1.8)), float(rng.uniform(1.2, 2.0)), int(rng.integers(2))
            if wall in ("px", "nx"):  # across y, reaching in along x
                y = lay.lo[1] + offset if end == 0 else lay.hi[1] - offset
                x0, x1 = (lay.hi[0] - length, lay.hi[0]) if wall == "px" else (lay.lo[0], lay.lo[0] + length)
                box = _box_between(f"stub{k + 1}", PARTITION, x0, y - t / 2, x1, y + t / 2, cfg.height, material)
            else:
                x = lay.lo[0] + offset if end == 0 else lay.hi[0] - offset
                y0, y1 = (lay.hi[1] - length, lay.hi[1]) if wall == "py" else (lay.lo[1], lay.lo[1] + length)
                box = _box_between(f"stub{k + 1}", PARTITION, x - t / 2, y0, x + t / 2, y1, cfg.height, material)
            r = _rect(box)
            axis = 0 if box.size[0] <= box.size[1] else 1
            on_a_plane = any((b.size[axis] <= b.size[1 - axis]) and abs(b.centre[axis] - box.centre[axis]) < 0.3 for b in lay.partitions)
            if not on_a_plane and _fits(lay, (r[0] + 0.01, r[1] + 0.01, r[2] - 0.01, r[3] - 0.01), 1.2):  # a stub in line would make a doorway
                lay.partitions.append(box)
                break


def _wall_spans(lay: _Layout, wall: str) -> tuple[int, float, float, float]:
    """(along axis, wall coordinate, along lo, along hi) of a wall."""
    if wall in ("px", "nx"):
        return 1, lay.hi[0] if wall == "px" else lay.lo[0], lay.lo[1], lay.hi[1]
    return 0, lay.hi[1] if wall == "py" else lay.lo[1], lay.lo[0], lay.hi[0]


def _near_wall(lay: _Layout, rect, wall: str, reach: float) -> tuple[float, float] | None:
    """The along-range of a rectangle within `reach` of a wall, else None."""
    along, coord, _, _ = _wall_spans(lay, wall)
    thin = 1 - along
    d = min(abs(rect[thin] - coord), abs(rect[thin + 2] - coord))
    return (rect[along], rect[along + 2]) if d <= reach else None


def _pictures(lay: _Layout, rng, cfg: RoomFamilyConfig, aspects: dict[str, float]) -> None:
    """Pictures on the walls, clear of partition junctions and of each other: one image on two or three walls."""
    n = int(rng.integers(cfg.pictures[0], cfg.pictures[1] + 1))
    repeated = str(rng.choice(cfg.images))
    n_rep = max(2, min(int(rng.integers(2, 4)), n - 1))  # and at least one other picture where n > 2
    plan = [(repeated, str(w)) for w in rng.permutation(WALLS)[:n_rep]]
    plan += [(str(rng.choice(cfg.images)), str(rng.choice(WALLS))) for _ in range(n - n_rep)]
    for image, wall in plan:
        _, _, a0, a1 = _wall_spans(lay, wall)
        blocked = [s for b in lay.partitions if (s := _near_wall(lay, _rect(b), wall, 0.02)) is not None]
        blocked += [(p.centre[0] - p.size[0] / 2, p.centre[0] + p.size[0] / 2) for p in lay.pictures if p.wall == wall]
        width = float(rng.uniform(1.0, 1.6))
        height = width * aspects[image]
        if height > 1.2:
            width, height = 1.2 / aspects[image], 1.2
        width, height = _q(width), _q(height)
        zc = _q(float(np.clip(rng.uniform(1.0, 1.2), height / 2 + 0.1, cfg.height - height / 2 - 0.1)))
        for _ in range(30):
            c = _q(float(rng.uniform(a0 + 0.3 + width / 2, a1 - 0.3 - width / 2)))
            if all(c + width / 2 + 0.3 <= s0 or c - width / 2 - 0.3 >= s1 for s0, s1 in blocked):
                lay.pictures.append(Picture(image, wall, (c, zc), (width, height), id=f"picture{len(lay.pictures) + 1}_{image}"))
                break


def _covers_picture(lay: _Layout, rect) -> bool:
    for p in lay.pictures:
        span = _near_wall(lay, rect, p.wall, 0.6)
        if span is not None and span[0] < p.centre[0] + p.size[0] / 2 + 0.1 and span[1] > p.centre[0] - p.size[0] / 2 - 0.1:
            return True
    return False


def _furniture(lay: _Layout, rng, cfg: RoomFamilyConfig) -> None:
    """The field's furniture kinds, against walls, in corners or free; at times one kind in two corners."""
    n = int(rng.integers(cfg.furniture[0], cfg.furniture[1] + 1))
    kinds = [int(rng.integers(len(FURNITURE))) for _ in range(n)]
    modes = [str(rng.choice(["wall", "wall", "corner", "free"])) for _ in range(n)]
    if n >= 2 and rng.random() < 0.5:  # look-alike corners: the first kind twice, in two corners
        kinds[1], modes[0], modes[1] = kinds[0], "corner", "corner"
    lo, hi = lay.lo, lay.hi
    for kind, mode in zip(kinds, modes):
        cls, size, material = FURNITURE[kind]
        for _ in range(30):
            sx, sy = size[:2] if rng.random() < 0.5 else size[1::-1]
            if mode == "corner":
                ex, ey = int(rng.integers(2)), int(rng.integers(2))
                cx = lo[0] + 0.02 + sx / 2 if ex == 0 else hi[0] - 0.02 - sx / 2
                cy = lo[1] + 0.02 + sy / 2 if ey == 0 else hi[1] - 0.02 - sy / 2
            elif mode == "wall":
                wall = str(rng.choice(WALLS))
                if wall in ("px", "nx"):
                    sx, sy = min(size[:2]), max(size[:2])
                    cx = hi[0] - 0.02 - sx / 2 if wall == "px" else lo[0] + 0.02 + sx / 2
                    cy = float(rng.uniform(lo[1] + sy / 2 + 0.02, hi[1] - sy / 2 - 0.02))
                else:
                    sx, sy = max(size[:2]), min(size[:2])
                    cy = hi[1] - 0.02 - sy / 2 if wall == "py" else lo[1] + 0.02 + sy / 2
                    cx = float(rng.uniform(lo[0] + sx / 2 + 0.02, hi[0] - sx / 2 - 0.02))
            else:
                cx = float(rng.uniform(lo[0] + 0.8 + sx / 2, hi[0] - 0.8 - sx / 2))
                cy = float(rng.uniform(lo[1] + 0.8 + sy / 2, hi[1] - 0.8 - sy / 2))
            box = _box(f"{cls}{sum(f.cls == cls for f in lay.furniture) + 1}", cls, cx, cy, sx, sy, size[2], material)
            r = _rect(box)
            if _fits(lay, r, 0.8, wall_gap=0.005) and not _covers_picture(lay, r):
                lay.furniture.append(box)
                break


def _obstacles(lay: _Layout, rng, cfg: RoomFamilyConfig) -> None:
    """0.5 x 0.5 x 1.5 m obstacles in free space, 0.8 m clear of walls and other boxes, away from doorways."""
    n = int(rng.integers(cfg.obstacles[0], cfg.obstacles[1] + 1))
    if lay.sub_rooms == 1:
        n = max(n, min(cfg.rules.hard_obstacles, cfg.obstacles[1]))
    sx, sy, sz = OBSTACLE_SIZE
    for k in range(n):
        for _ in range(40):
            cx = float(rng.uniform(lay.lo[0] + 0.8 + sx / 2, lay.hi[0] - 0.8 - sx / 2))
            cy = float(rng.uniform(lay.lo[1] + 0.8 + sy / 2, lay.hi[1] - 0.8 - sy / 2))
            box = _box(f"o{len(lay.obstacles) + 1}", "obstacle", cx, cy, sx, sy, sz, OBSTACLE_MATERIAL)
            if _fits(lay, _rect(box), 0.8):
                lay.obstacles.append(box)
                break


def _layout(rng: np.random.Generator, cfg: RoomFamilyConfig, aspects: dict[str, float]) -> _Layout:
    sx, sy = (_q(float(rng.uniform(*cfg.size)), 0.1) for _ in range(2))
    lo, hi = (_q(-sx / 2), _q(-sy / 2), 0.0), (_q(sx / 2), _q(sy / 2), _q(cfg.height))
    plain = {str(w) for w in rng.permutation(WALLS)[: int(rng.integers(cfg.plain_walls[0], cfg.plain_walls[1] + 1))]}
    walls = {w: Material(_tint(rng, 0.6, 0.9)) if w in plain else _textured(rng, cfg, (0.6, 1.3)) for w in WALLS}
    lay = _Layout(lo, hi, _textured(rng, cfg, (1.0, 1.6)), walls)
    _partitions(lay, rng, cfg)
    _stubs(lay, rng, cfg)
    _pictures(lay, rng, cfg, aspects)
    _furniture(lay, rng, cfg)
    _obstacles(lay, rng, cfg)
    return lay


def _manifest(lay: _Layout, name: str, seed: int, cfg: RoomFamilyConfig, tasks: dict[str, Task], path: Path) -> Manifest:
    lo, hi = lay.lo, lay.hi
    size = f"{hi[0] - lo[0]:.1f} x {hi[1] - lo[1]:.1f} x {hi[2] - lo[2]:g} m"
    doors = sum(1 for b in lay.partitions if b.id.endswith("a"))
    description = (f"generated room {size}: {lay.sub_rooms} sub-room{'s' * (lay.sub_rooms > 1)}, {doors} doorway{'s' * (doors != 1)}, "
                   f"{len(lay.obstacles)} obstacles, {len(lay.furniture)} furniture, {len(lay.pictures)} pictures")
    return Manifest(
        name=name, path=path, room_min=lo, room_max=hi, floor=lay.floor, ceiling=Material(CEILING_COLOUR, spacing=cfg.ceiling_spacing),
        walls=dict(lay.walls), pictures=tuple(lay.pictures), boxes=tuple(lay.partitions + lay.furniture), obstacles=tuple(lay.obstacles),
        search_min=(_q(lo[0] + 0.3), _q(lo[1] + 0.3), 0.3), search_max=(_q(hi[0] - 0.3), _q(hi[1] - 0.3), _q(hi[2] - 0.3)), search_cell=0.5,
        robot_radius=cfg.robot_radius, camera=CameraSpec(cfg.camera[0], cfg.camera[1], float(cfg.camera[2])), tasks=tasks,
        description=description, seed=seed, splat_spacing=cfg.splat_spacing, occupancy=OccupancyConfig.exact(),
    )


# ------------------------------------------------------------------- task sampling
class _Sampler:
    """Draws the three tasks of one layout; each `sample_*` returns (Task, ShortestPath) or None after its budget."""

    def __init__(self, base: Manifest, rng: np.random.Generator, cfg: RoomFamilyConfig) -> None:
        self.base, self.rng, self.cfg = base, rng, cfg
        self.rules = cfg.rules
        c = base.camera
        self.camera = Camera.from_fov(c.width, c.height, c.fov)
        self.obstacle_ids = tuple(b.id for b in base.obstacles)
        mid = tuple((a + b) / 2 for a, b in zip(base.room_min, base.room_max))
        self.gt0 = self.truth("probe", (*mid, 0.0), (*mid, 0.0))  # geometry and views; its task poses are unused
        self.r = base.robot_radius

    def truth(self, name: str, start, goal) -> GroundTruth:
        task = Task(name, tuple(float(v) for v in start), tuple(float(v) for v in goal), self.obstacle_ids)
        return GroundTruth(replace(self.base, tasks={name: task}), name, self.camera)

    def point(self, xy, heights) -> np.ndarray | None:
        """A position (rounded as written) at a height drawn from `heights`, clear of everything by r + 0.1."""
        lo, hi = self.base.room_min, self.base.room_max
        x, y = _q(float(xy[0])), _q(float(xy[1]))
        if not (lo[0] + 0.4 <= x <= hi[0] - 0.4 and lo[1] + 0.4 <= y <= hi[1] - 0.4):
            return None
        p = np.array([x, y, _q(float(self.rng.uniform(*heights)), 0.05)])
        return p if self.gt0.clearance(p[None])[0] >= self.r + 0.1 else None

    def random_point(self, heights) -> np.ndarray | None:
        lo, hi = self.base.room_min, self.base.room_max
        return self.point((self.rng.uniform(lo[0], hi[0]), self.rng.uniform(lo[1], hi[1])), heights)

    def facing_yaws(self, p: np.ndarray, count: int = 16) -> list[float]:
        """Yaws at p (rounded as written) whose view is textured and at a fair distance, with margins."""
        rules = self.rules
        out = []
        first = float(self.rng.uniform(0, 2 * np.pi))
        for k in range(count):
            yaw = _yaw(first + 2 * np.pi * k / count)
            share, dist = goal_view(self.gt0, (*p, yaw))
            if share >= rules.min_textured + 0.1 and rules.goal_distance[0] + 0.2 <= dist <= rules.goal_distance[1] - 0.3:
                out.append(yaw)
        return out

    def goal(self) -> np.ndarray | None:
        for _ in range(10):
            p = self.random_point(self.cfg.goal_height)
            if p is None:
                continue
            yaws = self.facing_yaws(p)
            if yaws:
                return np.array([*p, yaws[int(self.rng.integers(len(yaws)))]])
        return None

    def accept(self, name: str, start, goal, path: ShortestPath | None = None) -> tuple[Task, ShortestPath] | None:
        gt = self.truth(name, start, goal)
        try:
            path = path or gt.shortest_path()
        except ValueError:
            return None
        if difficulty_violations(gt, name, self.rules, path=path):
            return None
        return gt.manifest.tasks[name], path

    def overlaps(self, start, goal) -> np.ndarray:
        return self.truth("probe", start, goal).view_overlap(yaw_poses(start[:3], start[3], self.rules.yaws))

    def sample_easy(self) -> tuple[Task, ShortestPath] | None:
        rng, rules, vm = self.rng, self.rules, self.cfg.view_margin
        for _ in range(self.cfg.tries):
            g = self.goal()
            if g is None:
                continue
            for _ in range(6):
                d, phi = rng.uniform(0.5, rules.easy_distance - 0.2), rng.uniform(0, 2 * np.pi)
                p = self.point(g[:2] + d * np.array([np.cos(phi), np.sin(phi)]), self.cfg.start_height)
                if p is None or np.linalg.norm(p - g[:3]) > rules.easy_distance - 0.05 or self.gt0.segment_collides(p, g[:3], self.r + 0.03):
                    continue
                s = np.array([*p, _yaw(g[3] + np.pi + rng.uniform(-0.8, 0.8))])
                ov = self.overlaps(s, g)
                if ov[0] <= GOAL_IN_VIEW_OVERLAP - vm and ov.max() >= GOAL_IN_VIEW_OVERLAP + vm:
                    return self.accept("easy", s, g)
        return None

    def sample_medium(self) -> tuple[Task, ShortestPath] | None:
        rng, (lo, hi), pm = self.rng, self.rules.medium_path, self.cfg.path_margin
        furniture = [b for b in self.base.boxes if b.cls != PARTITION]
        partitions = [b.bounds(0.0) for b in self.base.boxes if b.cls == PARTITION]
        checks = 0
        for _ in range(self.cfg.tries):
            pool = self.base.obstacles if self.base.obstacles and (not furniture or rng.random() < 0.8) else furniture
            if not pool or checks >= self.cfg.path_checks:
                return None
            b = pool[int(rng.integers(len(pool)))]
            theta, off = rng.uniform(0, 2 * np.pi), rng.uniform(-0.15, 0.15)
            u, n = np.array([np.cos(theta), np.sin(theta)]), np.array([-np.sin(theta), np.cos(theta)])
            c = np.array(b.centre) + off * n
            ps = self.point(c - rng.uniform(1.2, 3.2) * u, self.cfg.start_height)
            pg = self.point(c + rng.uniform(1.2, 3.2) * u, self.cfg.goal_height)
            if ps is None or pg is None or not lo + pm <= np.linalg.norm(pg - ps) <= hi - 0.6:
                continue
            if not boxes_between(self.gt0, ps, pg, self.r - 0.05):
                continue
            if any(segment_box_distance(ps, pg, plo, phi) < self.r + 0.05 for plo, phi in partitions):
                continue
            yaws = self.facing_yaws(pg)
            if not yaws:
                continue
            g = np.array([*pg, yaws[int(rng.integers(len(yaws)))]])
            to_goal = math.atan2(pg[1] - ps[1], pg[0] - ps[0])
            s = np.array([*ps, _yaw(to_goal + rng.uniform(-0.3, 0.3))])
            checks += 1
            gt = self.truth("medium", s, g)
            try:
                path = gt.shortest_path()
            except ValueError:
                continue
            if lo + pm <= path.length <= hi - pm and (got := self.accept("medium", s, g, path)) is not None:
                return got
        return None

    def sample_hard(self) -> tuple[Task, ShortestPath] | None:
        from beings_warp.navigation.grid_paths import GridGraph

        rng, rules, cfg = self.rng, self.rules, self.cfg
        grid, origin, cell = _plan_grid(self.base)
        graph = GridGraph.build(np.where(grid, 1.0, np.inf), cell * np.array([[math.sqrt(2), 1, math.sqrt(2)], [1, 0, 1], [math.sqrt(2), 1, math.sqrt(2)]]), corner_cutting=False)
        doors = doorways(self.base)
        checks = 0
        for _ in range(cfg.tries):
            if checks >= cfg.path_checks:
                return None
            g = self.goal()
            if g is None:
                continue
            gi = np.clip(np.floor((g[:2] - origin) / cell).astype(int), 0, np.array(grid.shape) - 1)
            if not grid[tuple(gi)]:
                continue
            dist = graph.distances(int(gi[0] * grid.shape[1] + gi[1])).reshape(grid.shape)
            far = np.argwhere(np.isfinite(dist) & (dist >= (rules.hard_path + cfg.path_margin) * 1.1))
            if not len(far):
                continue
            for idx in far[rng.permutation(len(far))[:8]]:
                p = self.point(origin + (idx + 0.5) * cell, cfg.start_height)
                if p is None:
                    continue
                s = np.array([*p, _yaw(rng.uniform(0, 2 * np.pi))])
                if self.overlaps(s, g).max() > GOAL_IN_VIEW_OVERLAP - cfg.view_margin:
                    continue
                checks += 1
                gt = self.truth("hard", s, g)
                try:
                    path = gt.shortest_path()
                except ValueError:
                    break
                if path.length <= rules.hard_path + cfg.path_margin:
                    break
                if len(self.obstacle_ids) < rules.hard_obstacles and not doorways_crossed(doors, path.waypoints):
                    break
                got = self.accept("hard", s, g, path)
                if got is not None:
                    return got
                break
        return None


def _yaw(a: float) -> float:
    """An angle wrapped to (-pi, pi] and rounded to 4 decimals (as written)."""
    return round(math.atan2(math.sin(a), math.cos(a)), 4) + 0.0


def _plan_grid(m: Manifest, cell: float = 0.1) -> tuple[np.ndarray, np.ndarray, float]:
    """(free (nx, ny), origin, cell) of the floor plan: cell centres at least the robot radius from the walls and
    from every box too tall to fly over (top above height - 2 r). Obstacles and low furniture are left out, so
    grid distances bound the 3D shortest path from below (up to the grid's 8-neighbour excess)."""
    lo, hi, r = np.array(m.room_min), np.array(m.room_max), m.robot_radius
    n = np.maximum(1, np.floor((hi[:2] - lo[:2]) / cell).astype(int))
    xs, ys = (lo[k] + (np.arange(n[k]) + 0.5) * cell for k in range(2))
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    free = (gx >= lo[0] + r) & (gx <= hi[0] - r) & (gy >= lo[1] + r) & (gy <= hi[1] - r)
    for b in m.boxes + m.obstacles:
        blo, bhi = b.bounds(m.room_min[2])
        if bhi[2] + r <= hi[2] - r:
            continue
        dx = np.maximum(np.maximum(blo[0] - gx, gx - bhi[0]), 0.0)
        dy = np.maximum(np.maximum(blo[1] - gy, gy - bhi[1]), 0.0)
        free &= np.hypot(dx, dy) >= r
    return free, lo[:2], cell


# ------------------------------------------------------------------- text
def _num(v: float) -> str:
    return repr(float(v) + 0.0)


def _vec(v) -> str:
    return "[" + ", ".join(_num(x) for x in v) + "]"


def _material_text(m: Material) -> str:
    parts = []
    if m.texture is not None:
        parts.append(f'texture = "{m.texture}"')
    parts.append(f"colour = {_vec(m.colour)}")
    if m.texture is not None:
        parts.append(f"tile = {_num(m.tile)}")
    if m.spacing is not None:
        parts.append(f"spacing = {_num(m.spacing)}")
    return "{ " + ", ".join(parts) + " }"


def manifest_text(m: Manifest, header: str = "") -> str:
    """The TOML text of a generated room's Manifest (the format load_manifest reads)."""
    out = [header.rstrip("\n"), ""] if header else []
    out += [f'name = "{m.name}"', f'description = "{m.description}"', f"seed = {m.seed}", f"splat_spacing = {_num(m.splat_spacing)}", ""]
    out += ["[room]", f"min = {_vec(m.room_min)}", f"max = {_vec(m.room_max)}", f"floor = {_material_text(m.floor)}", f"ceiling = {_material_text(m.ceiling)}"]
    out += [f"wall_{w} = {_material_text(m.walls[w])}" for w in WALLS]
    out.append("")
    out.append("# pictures: centre = (position along the wall, height), size = (width, height)")
    for p in m.pictures:
        out += ["[[pictures]]", f'id = "{p.id}"', f'image = "{p.image}"', f'wall = "{p.wall}"', f"centre = {_vec(p.centre)}", f"size = {_vec(p.size)}", ""]
    out.append("# partitions (full height, a doorway between each pair) and furniture: in every task")
    for b in m.boxes:
        out += ["[[boxes]]", f'id = "{b.id}"', f'class = "{b.cls}"', f"centre = {_vec(b.centre)}", f"size = {_vec(b.size)}", f"material = {_material_text(b.material)}", ""]
    out.append("# obstacles: every task lists them all")
    for b in m.obstacles:
        out += ["[[obstacles]]", f'id = "{b.id}"', f"centre = {_vec(b.centre)}", f"size = {_vec(b.size)}", f"material = {_material_text(b.material)}", ""]
    out += ["[search]", f"min = {_vec(m.search_min)}", f"max = {_vec(m.search_max)}", f"cell = {_num(m.search_cell)}", ""]
    out += ["[robot]", f"radius = {_num(m.robot_radius)}", ""]
    out += ["[camera]", f"width = {m.camera.width}", f"height = {m.camera.height}", f"fov = {_num(m.camera.fov)}", ""]
    for name, t in m.tasks.items():
        out += [f"[tasks.{name}]", f'description = "{t.description}"', f"start = {_vec(t.start)}", f"goal = {_vec(t.goal)}"]
        out += ["obstacles = [" + ", ".join(f'"{o}"' for o in t.obstacles) + "]", ""]
    return "\n".join(out).rstrip("\n") + "\n"


def _describe(name: str, task: Task, path: ShortestPath, m: Manifest) -> str:
    s, g = np.array(task.start), np.array(task.goal)
    tail = f"shortest path {path.length:.2f} m, C* = {path.cost:.1f}"
    if name == "easy":
        return f"goal {np.linalg.norm(g[:3] - s[:3]):.1f} m away, nothing between; the start faces away, so only turning is needed; {tail}"
    if name == "medium":
        gt = GroundTruth(m, name, Camera.from_fov(m.camera.width, m.camera.height, m.camera.fov))
        return f"{', '.join(boxes_between(gt))} between start and goal: go round or over; {tail}"
    doors = len(doorways_crossed(doorways(m), path.waypoints))
    through = f" through {doors} doorway{'s' * (doors != 1)}" if doors else ""
    return f"a long way past {len(task.obstacles)} obstacles{through}, the goal out of view from the start: turn to find it; {tail}"


def _aspects(cfg: RoomFamilyConfig, assets: Path) -> dict[str, float]:
    """Height / width of each picture asset."""
    import cv2

    out = {}
    for name in cfg.images:
        p = next((assets / f"{name}{ext}" for ext in (".jpg", ".png") if (assets / f"{name}{ext}").is_file()), None)
        img = None if p is None else cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ValueError(f"RoomFamilyConfig.images: no readable asset {name!r} in {assets}")
        out[name] = img.shape[0] / img.shape[1]
    for name in cfg.textures:
        if not any((assets / f"{name}{ext}").is_file() for ext in (".jpg", ".png")):
            raise ValueError(f"RoomFamilyConfig.textures: no asset {name!r} in {assets}")
    return out


def generate_room(split: str, index: int, config: RoomFamilyConfig = RoomFamilyConfig()) -> GeneratedRoom:
    """Room `index` of `split`: a layout and its easy, medium and hard tasks, redrawn (attempt + 1) until every
    difficulty can be sampled; a ValueError after config.max_attempts layouts."""
    seed = split_seed(split, index)
    name = room_name(split, index)
    assets = packaged_assets()
    aspects = _aspects(config, assets)
    path = assets.parent / f"{name}.toml"
    for attempt in range(config.max_attempts):
        rng = np.random.default_rng([seed, attempt])
        lay = _layout(rng, config, aspects)
        base = _manifest(lay, name, seed, config, {}, path)
        sampler = _Sampler(base, rng, config)
        found = {}
        for difficulty in DIFFICULTIES:
            got = getattr(sampler, f"sample_{difficulty}")()
            if got is None:
                break
            found[difficulty] = got
        if len(found) < len(DIFFICULTIES):
            continue
        tasks = {k: t for k, (t, _) in found.items()}
        m = replace(base, tasks=tasks)
        tasks = {k: replace(t, description=_describe(k, t, found[k][1], m)) for k, t in tasks.items()}
        m = replace(base, tasks=tasks)
        header = (
            f"# Room {index} of the {split!r} split of the BEINGS room family (beings_warp/scene/rooms.py): seed {seed}, attempt {attempt}.\n"
            f"# Generated by `beings scene generate --split {split} --start {index} --count 1`; tasks by the rules of\n"
            "# beings_warp/evaluation/instances.py (easy, medium, hard), each with its shortest path and C* in its description."
        )
        text = manifest_text(m, header)
        return GeneratedRoom(name, split, int(index), seed, attempt, text, replace(m, text=text), {k: p for k, (_, p) in found.items()}, lay.sub_rooms)
    raise ValueError(f"rooms: {name} (seed {seed}): no layout with all of {list(DIFFICULTIES)} after {config.max_attempts} attempts")


def room_manifest(split: str, index: int, config: RoomFamilyConfig = RoomFamilyConfig()) -> str:
    """The manifest TOML text of room `index` of `split` (the same text for the same arguments)."""
    return generate_room(split, index, config).text


# ------------------------------------------------------------------- picture
def draw_room(m: Manifest, paths: dict[str, ShortestPath], px_per_m: int = 50, margin: int = 40) -> np.ndarray:
    """Top-down picture, north up, RGB uint8: walls, partitions (dark grey), furniture (its colour), obstacles (grey),
    pictures (orange, named), and each task's start (circle), goal (star), headings and shortest path."""
    import cv2

    from beings_warp.evaluation.figures import TASK_COLOURS, picture_segment

    lo, hi = np.array(m.room_min[:2]), np.array(m.room_max[:2])
    size = ((hi - lo) * px_per_m).astype(int) + 2 * margin
    img = np.full((size[1] + 30, size[0], 3), 255, np.uint8)

    def px(x, y):
        return round(margin + (x - lo[0]) * px_per_m), round(margin + (hi[1] - y) * px_per_m)

    cv2.rectangle(img, px(lo[0], hi[1]), px(hi[0], lo[1]), (60, 60, 60), 3)
    for b in m.boxes + m.obstacles:
        blo, bhi = b.bounds(m.room_min[2])
        colour = (70, 70, 70) if b.cls == PARTITION else (150, 150, 150) if b.cls == "obstacle" else tuple(int(255 * c) for c in b.material.colour[::-1])
        cv2.rectangle(img, px(blo[0], bhi[1]), px(bhi[0], blo[1]), colour, -1)
        if b.cls != PARTITION:
            cv2.putText(img, b.id, px(blo[0], blo[1] - 0.2), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (40, 40, 40), 1, cv2.LINE_AA)
    for p in m.pictures:
        p0, p1 = (px(*end) for end in picture_segment(p, lo, hi))
        cv2.line(img, p0, p1, (0, 140, 255), 7)
        mid = ((p0[0] + p1[0]) // 2, (p0[1] + p1[1]) // 2)
        off = {"px": (-80, 5), "nx": (10, 5), "py": (-30, 22), "ny": (-30, -12)}[p.wall]
        cv2.putText(img, p.image, (mid[0] + off[0], mid[1] + off[1]), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 100, 200), 1, cv2.LINE_AA)
    for k, (name, task) in enumerate(m.tasks.items()):
        colour = TASK_COLOURS.get(name, (0, 0, 0))
        if name in paths:
            pts = np.array([px(x, y) for x, y, _ in paths[name].waypoints], np.int32)
            cv2.polylines(img, [pts], False, colour, 2, cv2.LINE_AA)
        for kind, pose in (("start", task.start), ("goal", task.goal)):
            c = px(pose[0], pose[1])
            tip = px(pose[0] + 0.45 * np.cos(pose[3]), pose[1] + 0.45 * np.sin(pose[3]))
            if kind == "start":
                cv2.circle(img, c, 7, colour, 2, cv2.LINE_AA)
            else:
                cv2.drawMarker(img, c, colour, cv2.MARKER_STAR, 16, 2, cv2.LINE_AA)
            cv2.arrowedLine(img, c, tip, colour, 2, cv2.LINE_AA, tipLength=0.35)
        length = f" {paths[name].length:.1f} m" if name in paths else ""
        cv2.putText(img, f"{name}{length}", (margin + 130 * k, size[1] + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv2.LINE_AA)
    cv2.putText(img, f"{m.name}: o start  * goal  lines: shortest paths  orange: pictures", (margin, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (60, 60, 60), 1, cv2.LINE_AA)
    return np.ascontiguousarray(img[..., ::-1])


# ------------------------------------------------------------------- files
def ensure_assets(folder: Path) -> Path:
    """folder/assets with every built-in asset (copied where missing; files already there are kept)."""
    src = packaged_assets()
    dst = Path(folder) / "assets"
    if dst.resolve() == src.resolve():
        return dst
    dst.mkdir(parents=True, exist_ok=True)
    for f in sorted(src.iterdir()):
        if f.is_file() and not (dst / f.name).exists():
            tmp = private_sibling(dst / f.name)
            shutil.copyfile(f, tmp)
            replace_from(tmp, dst / f.name)
    return dst


def write_room(split: str, index: int, folder: str | os.PathLike | None = None, config: RoomFamilyConfig = RoomFamilyConfig(),
               picture: bool = True) -> GeneratedRoom:
    """Generate room `index` of `split` and write folder/<name>.toml (checked by load_manifest as a draft, then moved
    into place) and, with picture, folder/<name>.png before it; overwrites either. Default folder: default_folder()."""
    from beings_warp.render.images import save_image
    from beings_warp.scene.manifest import load_manifest

    folder = Path(folder) if folder is not None else default_folder()
    folder.mkdir(parents=True, exist_ok=True)
    ensure_assets(folder)
    room = generate_room(split, index, config)
    out = folder / f"{room.name}.toml"
    draft = private_sibling(out, ".part.toml")
    try:
        draft.write_text(room.text)
        load_manifest(draft)
        if picture:
            save_image(out.with_suffix(".png"), draw_room(room.manifest, room.paths))
        replace_from(draft, out)
    finally:
        draft.unlink(missing_ok=True)
    return room


def ensure_rooms(split: str, indices, folder: str | os.PathLike | None = None, config: RoomFamilyConfig = RoomFamilyConfig(),
                 picture: bool = False) -> list[Path]:
    """The manifests of rooms `indices` of `split` in `folder` (default: default_folder()), generating those missing
    (existing ones are kept as they are); their paths, in order."""
    folder = Path(folder) if folder is not None else default_folder()
    ensure_assets(folder)  # the manifests name assets beside them
    out = []
    for index in indices:
        path = folder / f"{room_name(split, index)}.toml"
        if not path.is_file():
            write_room(split, index, folder, config, picture=picture)
        out.append(path)
    return out
