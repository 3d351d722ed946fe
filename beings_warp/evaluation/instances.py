"""The rules a task instance of the room family obeys (Easy / Medium / Hard), checked on the ground truth alone.

A task is named by its difficulty ("easy", "medium", "hard"); `difficulty_violations(gt)` lists every rule its
start and goal break (empty: the instance is valid). With s, g the start and goal positions, L the ground
truth's shortest path length (C* = 50 L), "in view" `GroundTruth.goal_in_view` and the yaw set
Y(s) = {yaw_s + 2 pi k / K, k = 0..K-1} (K = TaskRules.yaws, turning in place at s):

- every task: s and g in free space; the goal faces a textured surface, i.e. of the TARGET_GRID rays from the goal
  pose a share >= min_textured hits a picture or a wall, partition or box with a texture (not the floor or
  ceiling), and their median distance lies in goal_distance (a view of something, neither a close-up nor the void).
- Easy: |s - g| <= easy_distance; the straight segment s -> g is collision-free (nothing between); the goal is
  not in view at the start yaw, and in view at some yaw of Y(s).
- Medium: L in medium_path; the straight segment s -> g, inflated by the robot radius, meets at least one box
  that is not a partition (an obstacle or furniture stands between them).
- Hard: L > hard_path; the goal is in view at no yaw of Y(s); the room holds >= hard_obstacles obstacles or the
  path passes a doorway (crosses a partition's plane inside the gap between its two boxes).

Partitions are boxes of class "partition"; two collinear ones (same thin axis and plane) leave a doorway between them.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from beings_warp.evaluation.ground_truth import GOAL_IN_VIEW_OVERLAP, TARGET_GRID, GroundTruth
from beings_warp.scene.manifest import WALLS, Manifest

DIFFICULTIES = ("easy", "medium", "hard")
PARTITION = "partition"


@dataclass(frozen=True)
class TaskRules:
    """Thresholds of the difficulty rules (metres, shares of target rays)."""

    easy_distance: float = 2.0  # Easy: straight-line start-goal distance at most this
    medium_path: tuple[float, float] = (3.0, 6.0)  # Medium: shortest path length in this range
    hard_path: float = 8.0  # Hard: shortest path longer than this
    hard_obstacles: int = 3  # Hard: at least this many obstacles, or a doorway on the path
    yaws: int = 72  # K: yaws checked when turning in place at the start (every 5 degrees)
    min_textured: float = 0.5  # share of the goal view on pictures and textured surfaces
    goal_distance: tuple[float, float] = (1.0, 4.5)  # median distance of the goal view's surface points

    def __post_init__(self) -> None:
        lo, hi = self.medium_path
        if not (0 < self.easy_distance and 0 <= lo < hi and self.hard_path > 0 and self.hard_obstacles >= 0 and self.yaws >= 1):
            raise ValueError(f"TaskRules: thresholds must be positive with medium_path lo < hi, got {self}")
        if not 0 < self.min_textured <= 1 or not 0 < self.goal_distance[0] < self.goal_distance[1]:
            raise ValueError(f"TaskRules: min_textured must lie in (0, 1] and goal_distance be 0 < lo < hi, got {self}")


@dataclass(frozen=True)
class Doorway:
    """The gap of a partition: the plane x (axis 0) or y (axis 1) = coord, open for along-coordinates lo..hi."""

    axis: int
    coord: float
    lo: float
    hi: float


def yaw_poses(position, yaw: float, steps: int) -> np.ndarray:
    """(K, 4) poses at `position` (x, y, z) turning in place: yaw + 2 pi k / K, k = 0..K-1."""
    p = np.asarray(position, float)[:3]
    yaws = yaw + 2.0 * np.pi * np.arange(steps) / steps
    return np.column_stack([np.tile(p, (steps, 1)), yaws])


def doorways(manifest: Manifest) -> list[Doorway]:
    """The doorways of the room: for partition boxes grouped by thin axis and plane, the gaps between neighbours."""
    groups: dict[tuple[int, float], list[tuple[float, float]]] = {}
    for b in manifest.boxes + manifest.obstacles:
        if b.cls != PARTITION:
            continue
        axis = 0 if b.size[0] <= b.size[1] else 1
        along = 1 - axis
        groups.setdefault((axis, round(b.centre[axis], 6)), []).append((b.centre[along] - b.size[along] / 2, b.centre[along] + b.size[along] / 2))
    out = []
    for (axis, coord), spans in sorted(groups.items()):
        spans.sort()
        for (_, hi), (lo, _) in itertools.pairwise(spans):
            if lo > hi:
                out.append(Doorway(axis, coord, hi, lo))
    return out


def doorways_crossed(doors: list[Doorway], waypoints) -> list[int]:
    """Indices of the doorways a polyline (P, 3) passes: a segment crosses the door's plane inside its gap."""
    w = np.asarray(waypoints, float)
    crossed = []
    for k, d in enumerate(doors):
        s = w[:, d.axis] - d.coord
        for i in range(len(w) - 1):
            if s[i] == s[i + 1] or s[i] * s[i + 1] > 0:
                continue
            t = s[i] / (s[i] - s[i + 1])
            along = w[i, 1 - d.axis] + t * (w[i + 1, 1 - d.axis] - w[i, 1 - d.axis])
            if d.lo <= along <= d.hi:
                crossed.append(k)
                break
    return crossed


def segment_box_distance(a, b, lo, hi, samples: int | None = None) -> float:
    """Least distance between the segment a -> b and the box [lo, hi] (0 where they meet), by dense sampling
    (every 1 cm) then a golden-section refinement of the convex distance along the segment."""
    a, b, lo, hi = (np.asarray(x, float) for x in (a, b, lo, hi))

    def dist(t: np.ndarray) -> np.ndarray:
        p = a + np.asarray(t)[..., None] * (b - a)
        return np.linalg.norm(p - np.clip(p, lo, hi), axis=-1)

    n = samples or max(2, int(np.ceil(np.linalg.norm(b - a) / 0.01)) + 1)
    ts = np.linspace(0.0, 1.0, n)
    k = int(np.argmin(dist(ts)))
    x0, x1 = ts[max(k - 1, 0)], ts[min(k + 1, n - 1)]
    phi = (np.sqrt(5.0) - 1.0) / 2.0
    for _ in range(40):  # the distance to a convex set is convex along a line
        c, d = x1 - phi * (x1 - x0), x0 + phi * (x1 - x0)
        if dist(c) < dist(d):
            x1 = d
        else:
            x0 = c
    return float(min(dist(ts[k]), dist((x0 + x1) / 2)))


def boxes_between(gt: GroundTruth, a=None, b=None, radius: float | None = None) -> list[str]:
    """Ids of the task's boxes other than partitions that the segment a -> b (default start -> goal), inflated by
    `radius` (default the robot's), meets."""
    a = gt.start[:3] if a is None else np.asarray(a, float)[:3]
    b = gt.goal[:3] if b is None else np.asarray(b, float)[:3]
    r = gt.radius if radius is None else radius
    m = gt.manifest
    out = []
    for box in m.task_boxes(gt.task):
        if box.cls == PARTITION:
            continue
        lo, hi = box.bounds(m.room_min[2])
        if segment_box_distance(a, b, lo, hi) < r:
            out.append(box.id)
    return out


def textured_labels(gt: GroundTruth) -> np.ndarray:
    """(L,) bool over the ground truth's labels: pictures, and walls / boxes whose material has a texture."""
    m = gt.manifest
    out = np.zeros(len(gt.names), bool)
    for k, w in enumerate(WALLS):
        out[2 + k] = m.walls[w].texture is not None
    out[6 : 6 + len(m.pictures)] = True
    for k, box in enumerate(m.task_boxes(gt.task)):
        out[6 + len(m.pictures) + k] = box.material.texture is not None
    return out


def goal_view(gt: GroundTruth, pose=None) -> tuple[float, float]:
    """(share of textured surface, median distance in metres) of the TARGET_GRID rays from a pose (default the goal)."""
    pose = gt.goal if pose is None else np.asarray(pose, float)
    labels = gt.semantic_render(pose, *TARGET_GRID).ravel()
    _, dist = gt.target_points(pose)
    return float(textured_labels(gt)[labels].mean()), float(np.median(dist))


def difficulty_violations(gt: GroundTruth, difficulty: str | None = None, rules: TaskRules = TaskRules(), path=None) -> list[str]:
    """Every rule of its difficulty (default: the task's name) that the ground truth's task breaks, as sentences;
    `path` (a ShortestPath) saves recomputing the shortest path."""
    difficulty = gt.task if difficulty is None else difficulty
    if difficulty not in DIFFICULTIES:
        raise ValueError(f"{gt.manifest.path}: task {gt.task!r}: difficulty must be one of {list(DIFFICULTIES)}, got {difficulty!r}")
    out: list[str] = []
    s, g = gt.start, gt.goal
    for name, p in (("start", s), ("goal", g)):
        if gt.collides(p[None, :3])[0]:
            out.append(f"{name} {p[:3].tolist()} is not in free space")
    if out:
        return out
    share, dist = goal_view(gt)
    if share < rules.min_textured:
        out.append(f"the goal view is {share:.2f} textured surface (< {rules.min_textured})")
    if not rules.goal_distance[0] <= dist <= rules.goal_distance[1]:
        out.append(f"the goal view's median distance {dist:.2f} m is outside {list(rules.goal_distance)}")
    turning = gt.view_overlap(yaw_poses(s[:3], s[3], rules.yaws))
    if difficulty == "easy":
        d = float(np.linalg.norm(g[:3] - s[:3]))
        if d > rules.easy_distance:
            out.append(f"easy: start-goal distance {d:.2f} m > {rules.easy_distance} m")
        if gt.segment_collides(s[:3], g[:3]):
            out.append("easy: the straight segment start -> goal is not collision-free")
        if turning[0] >= GOAL_IN_VIEW_OVERLAP:
            out.append(f"easy: the goal is in view at the start yaw (overlap {turning[0]:.2f})")
        if not (turning >= GOAL_IN_VIEW_OVERLAP).any():
            out.append(f"easy: the goal is in view at no yaw after turning at the start (best overlap {turning.max():.2f})")
        return out
    path = path or gt.shortest_path()
    length = path.length
    if difficulty == "medium":
        lo, hi = rules.medium_path
        if not lo <= length <= hi:
            out.append(f"medium: shortest path {length:.2f} m outside [{lo}, {hi}] m")
        if not boxes_between(gt):
            out.append("medium: no obstacle or box meets the start-goal segment inflated by the robot radius")
        return out
    if length <= rules.hard_path:
        out.append(f"hard: shortest path {length:.2f} m <= {rules.hard_path} m")
    if (turning >= GOAL_IN_VIEW_OVERLAP).any():
        out.append(f"hard: the goal is in view from the start at yaw {float(yaw_poses(s[:3], s[3], rules.yaws)[np.argmax(turning), 3]):.3f}")
    if gt.num_obstacles < rules.hard_obstacles and not doorways_crossed(doorways(gt.manifest), path.waypoints):
        out.append(f"hard: {gt.num_obstacles} obstacles (< {rules.hard_obstacles}) and no doorway on the path")
    return out
