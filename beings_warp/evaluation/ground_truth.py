"""Ground truth of one task, computed from the manifest's geometry (never from the splats).

- Collisions: a robot (ball of radius r) collides where it leaves the room
  shrunk by r or comes within r of a box.
- Shortest collision-free path: Dijkstra-equivalent relaxation on a 3D grid of
  free cells (26-neighbour, edge cost = Euclidean step), then string pulling
  (greedy line-of-sight shortcuts checked against the true geometry), so the
  length is close to the continuous optimum. C* = 50 x length.
- Semantic render: per-ray object labels by exact ray casting of the room,
  the pictures on its walls, and the boxes.
- Semantic grid map: top-down cells (0.2 m), each labelled with the tallest box
  over it, or the wall / picture it borders, or the floor.
- "Goal in view" (success): the goal image's target points are the surface
  points its pixels see (a 40 x 30 grid of rays from the goal pose, through the
  camera the goal image was taken with: `goal_camera`, default the robot's). A target
  point counts as seen from a pose when it projects inside the image, nothing
  lies in front of it, and its distance is within a factor 1.5 of its distance
  from the goal pose (the same scale). view_overlap = share of target points
  seen; the goal is in view when view_overlap >= 0.5 (GOAL_IN_VIEW_OVERLAP).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from beings_warp.render.camera import Camera, world_from_camera
from beings_warp.scene.manifest import WALLS, Manifest, object_table

GOAL_IN_VIEW_OVERLAP = 0.5
SCALE_RATIO = 1.5
TARGET_GRID = (40, 30)
OCCLUSION_TOLERANCE = 0.05  # metres
MOVE_COST_PER_METRE = 50.0


@dataclass
class ShortestPath:
    length: float  # metres
    waypoints: np.ndarray  # (P, 3), start first, goal last

    @property
    def cost(self) -> float:
        """C* = 50 x length (no collisions on the shortest path)."""
        return MOVE_COST_PER_METRE * self.length


@dataclass
class SemanticMap:
    """Top-down grid: labels[i, j] is the object at cell centre (origin + (i + 1/2, j + 1/2) cell)."""

    labels: np.ndarray  # (nx, ny) int32 into names
    names: tuple[str, ...]
    classes: tuple[str, ...]
    origin: tuple[float, float]
    cell: float


@dataclass
class GroundTruth:
    """Geometry of one task: the room, the boxes standing in it, and the goal's target points."""

    manifest: Manifest
    task: str
    camera: Camera  # the robot's: what a pose sees
    goal_camera: Camera | None = None  # the goal image's, where another camera took it (default: the robot's)
    box_lo: np.ndarray = field(init=False)  # (B, 3)
    box_hi: np.ndarray = field(init=False)
    names: tuple[str, ...] = field(init=False)
    classes: tuple[str, ...] = field(init=False)
    _paths: dict = field(default_factory=dict, init=False, repr=False)  # shortest_path's results

    def __post_init__(self) -> None:
        m = self.manifest
        boxes = m.task_boxes(self.task)
        bounds = [b.bounds(m.room_min[2]) for b in boxes]
        self.box_lo = np.array([b[0] for b in bounds]).reshape(-1, 3)
        self.box_hi = np.array([b[1] for b in bounds]).reshape(-1, 3)
        table = object_table(m, boxes)
        self.names = tuple(n for n, _ in table)
        self.classes = tuple(c for _, c in table)
        self._first_box = len(table) - len(boxes)
        self._pictures = self._picture_rects()
        t = m.tasks[self.task]
        self.start = np.array(t.start)
        self.goal = np.array(t.goal)
        self._targets, self._target_dist = self.target_points(self.goal)

    @property
    def goal_view(self) -> Camera:
        """The camera the goal image was taken with."""
        return self.camera if self.goal_camera is None else self.goal_camera

    @property
    def radius(self) -> float:
        return self.manifest.robot_radius

    @property
    def num_obstacles(self) -> int:
        return len(self.manifest.tasks[self.task].obstacles)

    # ------------------------------------------------------------ collisions
    def clearance(self, points) -> np.ndarray:
        """Distance from each point (N, 3) to the nearest wall, floor, ceiling or box surface (<= 0 inside a box)."""
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        lo, hi = np.array(self.manifest.room_min), np.array(self.manifest.room_max)
        d = np.minimum(p - lo, hi - p).min(axis=1)
        if len(self.box_lo):
            q = np.clip(p[:, None, :], self.box_lo[None], self.box_hi[None])
            outside = np.linalg.norm(p[:, None, :] - q, axis=2)
            inside = np.minimum(p[:, None, :] - self.box_lo[None], self.box_hi[None] - p[:, None, :]).min(axis=2)
            dist_box = np.where(outside > 0, outside, -inside)
            d = np.minimum(d, dist_box.min(axis=1))
        return d

    def collides(self, points, radius: float | None = None) -> np.ndarray:
        """Whether a ball of `radius` (default: the robot's) at each point meets the room's boundary or a box."""
        r = self.radius if radius is None else radius
        return self.clearance(points) < r

    def segment_collides(self, a, b, radius: float | None = None, step: float = 0.02) -> bool:
        """Whether the robot collides anywhere on the straight segment a -> b (sampled every `step` m)."""
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / step)) + 1)
        pts = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
        return bool(self.collides(pts, radius).any())

    # --------------------------------------------------------- shortest path
    def shortest_path(self, start=None, goal=None, cell: float = 0.1) -> ShortestPath:
        """Shortest collision-free path between two positions (default: the task's start and goal); kept per (start,
        goal, cell), so the episodes of one instance (every row of a table) search it once."""
        start = self.start[:3] if start is None else np.asarray(start, float)[:3]
        goal = self.goal[:3] if goal is None else np.asarray(goal, float)[:3]
        key = (tuple(start.tolist()), tuple(goal.tolist()), float(cell))
        if key not in self._paths:
            path = self._search_path(start, goal, cell)
            path.waypoints.setflags(write=False)  # (shared by every caller)
            self._paths[key] = path
        return self._paths[key]

    def _search_path(self, start: np.ndarray, goal: np.ndarray, cell: float) -> ShortestPath:
        for name, p in (("start", start), ("goal", goal)):
            if self.collides(p[None])[0]:
                raise ValueError(f"{self.manifest.path}: {self.task} {name} {p.tolist()} is not in free space")
        lo, hi = np.array(self.manifest.room_min), np.array(self.manifest.room_max)
        shape = np.maximum(1, np.floor((hi - lo) / cell).astype(int))
        axes = [lo[k] + (np.arange(shape[k]) + 0.5) * (hi[k] - lo[k]) / shape[k] for k in range(3)]
        steps = (hi - lo) / shape
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
        free = ~self.collides(grid.reshape(-1, 3)).reshape(tuple(shape))

        def nearest_free(p):
            idx = np.argwhere(free)
            centres = grid[free]
            return tuple(idx[np.argmin(np.linalg.norm(centres - p, axis=1))])

        s_idx, g_idx = nearest_free(start), nearest_free(goal)
        dist = np.full(free.shape, np.inf)
        dist[g_idx] = 0.0
        offsets = [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)]
        weights = [float(np.linalg.norm(np.array(o) * steps)) for o in offsets]
        while True:  # Bellman-Ford sweeps over the whole grid; exact grid distances on convergence
            new = dist.copy()
            for (i, j, k), w in zip(offsets, weights):
                src = tuple(slice(max(0, -o), s - max(0, o)) for o, s in zip((i, j, k), free.shape))
                dst = tuple(slice(max(0, o), s - max(0, -o)) for o, s in zip((i, j, k), free.shape))
                np.minimum(new[dst], dist[src] + w, out=new[dst])
            new[~free] = np.inf
            if np.array_equal(new, dist):
                break
            dist = new
        if not np.isfinite(dist[s_idx]):
            raise ValueError(f"{self.manifest.path}: no collision-free path from {self.task} start to goal")
        # descend the distance field from the start
        path = [s_idx]
        cur = s_idx
        while cur != g_idx:
            best, best_d = None, dist[cur]
            for o, w in zip(offsets, weights):
                nb = tuple(c + d for c, d in zip(cur, o))
                if all(0 <= nb[a] < free.shape[a] for a in range(3)) and dist[nb] + w <= best_d + 1e-9:
                    if best is None or dist[nb] < dist[best]:
                        best = nb
            cur = best
            path.append(cur)
        pts = np.array([start] + [grid[p] for p in path] + [goal])
        # string pulling: from each kept point, jump to the farthest point still in line of sight
        keep = [0]
        i = 0
        while i < len(pts) - 1:
            j = len(pts) - 1
            while j > i + 1 and self.segment_collides(pts[i], pts[j]):
                j -= 1
            keep.append(j)
            i = j
        waypoints = pts[keep]
        length = float(np.linalg.norm(np.diff(waypoints, axis=0), axis=1).sum())
        return ShortestPath(length, waypoints)

    # ------------------------------------------------------------ ray casting
    def _picture_rects(self) -> list[tuple[str, int, float, float, float, float, int]]:
        """(wall, along-axis, lo, hi, zlo, zhi, label) of each picture."""
        rects = []
        for k, p in enumerate(self.manifest.pictures):
            axis = 1 if p.wall in ("px", "nx") else 0
            rects.append(
                (p.wall, axis, p.centre[0] - p.size[0] / 2, p.centre[0] + p.size[0] / 2, p.centre[1] - p.size[1] / 2, p.centre[1] + p.size[1] / 2, 6 + k)
            )
        return rects

    def raycast(self, origins, dirs) -> tuple[np.ndarray, np.ndarray]:
        """Nearest hit of rays (N, 3) from inside the room: distance t (along unit dirs) and object label."""
        o = np.atleast_2d(np.asarray(origins, float))
        d = np.atleast_2d(np.asarray(dirs, float))
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        o = np.broadcast_to(o, d.shape)
        lo, hi = np.array(self.manifest.room_min), np.array(self.manifest.room_max)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            t_wall = np.where(d > 0, (hi - o) * inv, np.where(d < 0, (lo - o) * inv, np.inf))  # (N, 3)
        axis = np.argmin(t_wall, axis=1)
        t = t_wall[np.arange(len(d)), axis]
        positive = d[np.arange(len(d)), axis] > 0
        # labels: floor 0, ceiling 1, walls px py nx ny 2..5
        label = np.where(axis == 2, np.where(positive, 1, 0), 0)
        wall_label = {("x", True): 2, ("y", True): 3, ("x", False): 4, ("y", False): 5}
        for ax, name in ((0, "x"), (1, "y")):
            for pos in (True, False):
                sel = (axis == ax) & (positive == pos)
                label[sel] = wall_label[(name, pos)]
        hit = o + t[:, None] * d
        for wall, ax_along, a0, a1, z0, z1, lab in self._pictures:
            wl = 2 + WALLS.index(wall)
            sel = (label == wl) & (hit[:, ax_along] >= a0) & (hit[:, ax_along] <= a1) & (hit[:, 2] >= z0) & (hit[:, 2] <= z1)
            label[sel] = lab
        if len(self.box_lo):
            with np.errstate(divide="ignore", invalid="ignore"):
                t1 = (self.box_lo[None] - o[:, None]) * inv[:, None]
                t2 = (self.box_hi[None] - o[:, None]) * inv[:, None]
            tn = np.nan_to_num(np.minimum(t1, t2), nan=-np.inf).max(axis=2)
            tf = np.nan_to_num(np.maximum(t1, t2), nan=np.inf).min(axis=2)
            ok = (tn <= tf) & (tf > 0)
            tb = np.where(ok, np.maximum(tn, 0.0), np.inf)
            b = np.argmin(tb, axis=1)
            tbest = tb[np.arange(len(d)), b]
            closer = tbest < t
            t = np.where(closer, tbest, t)
            label = np.where(closer, self._first_box + b, label)
        return t, label.astype(np.int32)

    def _pixel_rays(self, pose, grid: tuple[int, int], camera: Camera | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Ray origin and unit directions (N, 3) through a grid of pixel centres of `camera` (default: the robot's) at pose."""
        cam = self.camera if camera is None else camera
        nx, ny = grid
        u = (np.arange(nx) + 0.5) * cam.width / nx
        v = (np.arange(ny) + 0.5) * cam.height / ny
        uu, vv = (x.ravel() for x in np.meshgrid(u, v))
        rays_cam = np.stack([(uu - cam.cx) / cam.fx, (vv - cam.cy) / cam.fy, np.ones_like(uu)], 1)
        wfc = world_from_camera(pose)[0]
        dirs = rays_cam @ wfc[:3, :3].T
        return wfc[:3, 3], dirs / np.linalg.norm(dirs, axis=1, keepdims=True)

    def semantic_render(self, pose, width: int | None = None, height: int | None = None, camera: Camera | None = None) -> np.ndarray:
        """(H, W) object labels seen from a pose through `camera` (default: the robot's), at its resolution unless given."""
        cam = self.camera if camera is None else camera
        w, h = width or cam.width, height or cam.height
        o, d = self._pixel_rays(pose, (w, h), cam)
        return self.raycast(o, d)[1].reshape(h, w)

    def target_points(self, pose) -> tuple[np.ndarray, np.ndarray]:
        """Surface points seen through a TARGET_GRID of pixels of the goal image's camera from a pose, and their distances."""
        o, d = self._pixel_rays(pose, TARGET_GRID, self.goal_view)
        t, _ = self.raycast(o, d)
        return o + t[:, None] * d, t

    # ---------------------------------------------------------- goal in view
    def view_overlap(self, poses) -> np.ndarray:
        """Share of the goal's target points seen from each pose (V, 4), at the same scale and unoccluded."""
        poses = np.atleast_2d(np.asarray(poses, float))
        cam = self.camera
        out = np.zeros(len(poses))
        x = self._targets
        for i, pose in enumerate(poses):
            wfc = world_from_camera(pose)[0]
            pc = (x - wfc[:3, 3]) @ wfc[:3, :3]  # camera frame
            z = pc[:, 2]
            with np.errstate(divide="ignore", invalid="ignore"):
                u = cam.fx * pc[:, 0] / z + cam.cx
                v = cam.fy * pc[:, 1] / z + cam.cy
            dist = np.linalg.norm(x - wfc[:3, 3], axis=1)
            seen = (z > 0.05) & (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
            ratio = dist / self._target_dist
            seen &= (ratio <= SCALE_RATIO) & (ratio >= 1.0 / SCALE_RATIO)
            if seen.any():
                t, _ = self.raycast(wfc[:3, 3], x[seen] - wfc[:3, 3])
                unoccluded = t >= dist[seen] - OCCLUSION_TOLERANCE
                seen[np.flatnonzero(seen)[~unoccluded]] = False
            out[i] = seen.mean()
        return out

    def goal_in_view(self, poses) -> np.ndarray:
        """view_overlap >= GOAL_IN_VIEW_OVERLAP for each pose."""
        return self.view_overlap(poses) >= GOAL_IN_VIEW_OVERLAP

    def navigation_error(self, pose) -> float:
        """NE: Euclidean distance (m) from a pose's position to the goal position."""
        return float(np.linalg.norm(np.asarray(pose, float)[:3] - self.goal[:3]))

    # ----------------------------------------------------------- semantic map
    def semantic_map(self, cell: float = 0.2) -> SemanticMap:
        """Top-down labels: tallest box over the cell, else the wall or picture the cell borders, else floor."""
        m = self.manifest
        lo, hi = np.array(m.room_min[:2]), np.array(m.room_max[:2])
        n = np.maximum(1, np.round((hi - lo) / cell).astype(int))
        cx = lo[0] + (np.arange(n[0]) + 0.5) * cell
        cy = lo[1] + (np.arange(n[1]) + 0.5) * cell
        gx, gy = np.meshgrid(cx, cy, indexing="ij")
        labels = np.zeros(tuple(n), dtype=np.int32)  # floor
        ring = {"px": gx > hi[0] - cell, "nx": gx < lo[0] + cell, "py": gy > hi[1] - cell, "ny": gy < lo[1] + cell}
        for k, w in enumerate(WALLS):
            labels[ring[w]] = 2 + k
        for wall, ax_along, a0, a1, _, _, lab in self._pictures:
            along = gy if ax_along == 1 else gx
            labels[ring[wall] & (along >= a0) & (along <= a1)] = lab
        heights = np.full(tuple(n), -np.inf)
        for b in range(len(self.box_lo)):
            over = (gx >= self.box_lo[b, 0]) & (gx <= self.box_hi[b, 0]) & (gy >= self.box_lo[b, 1]) & (gy <= self.box_hi[b, 1])
            taller = over & (self.box_hi[b, 2] > heights)
            labels[taller] = self._first_box + b
            heights[taller] = self.box_hi[b, 2]
        return SemanticMap(labels, self.names, self.classes, (float(lo[0]), float(lo[1])), cell)
