"""The map is not the world: a task whose world changed after its 3DGS map was made.

    changes = draw_changes(field, "hard", seed=3)
    world = world_field(field, "hard", changes)   # the robot observes and collides here (and the ground truth)
    scene = map_scene(field, "hard", changes)     # the navigator renders and plans with this

Four kinds of change, each drawn from the seed:

- moved: a box of the map (furniture or an obstacle, never a partition) stands elsewhere in the world, 0.6-1.5 m
  away on the floor;
- added: an obstacle (0.5 x 0.5 x 1.5 m, like the test field's) stands in the world on the task's shortest path, at
  least 1 m from the start and the goal; the map lacks it;
- missing: an x-y rectangle of the map (1-2 m a side, every height) lost its splats, as a capture that never
  looked there;
- floaters: translucent Gaussians (sigma 0.05-0.2 m, opacity 0.2-0.7) hang in the map's free space where the
  world has nothing.

A draw is kept only if the world's start and goal stay free and a collision-free path joins them (the world's
ground truth); else the next draw of the same seed (at most `MAX_DRAWS`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from beings_warp.scene.gaussians import GaussianScene
from beings_warp.scene.manifest import Box, Material

SH_C0 = 0.28209479177387814  # the degree-0 SH basis value: colour = 0.5 + SH_C0 * dc
MAX_DRAWS = 50
KINDS = ("moved", "added", "missing", "floaters")
ADDED_SIZE = (0.5, 0.5, 1.5)


@dataclass(frozen=True)
class MapChanges:
    """How one task's world differs from its map."""

    moved: tuple[tuple[str, float, float], ...] = ()  # (box id, x, y): the box's centre in the world
    added: tuple[tuple[float, float], ...] = ()  # centres of obstacles the world has and the map lacks
    missing: tuple[tuple[float, float, float, float], ...] = ()  # (x0, y0, x1, y1): map regions without splats
    floaters: int = 0  # translucent Gaussians in the map's free space
    seed: int = 0

    def describe(self) -> str:
        parts = [f"moved {b} to ({x:.2f}, {y:.2f})" for b, x, y in self.moved]
        parts += [f"added an obstacle at ({x:.2f}, {y:.2f})" for x, y in self.added]
        parts += [f"map lacks x {a:.2f}..{c:.2f}, y {b:.2f}..{d:.2f}" for a, b, c, d in self.missing]
        parts += [f"{self.floaters} floaters in the map"] if self.floaters else []
        return "; ".join(parts) or "none"

    @property
    def empty(self) -> bool:
        return not (self.moved or self.added or self.missing or self.floaters)


def world_manifest(manifest, task: str, changes: MapChanges):
    """The manifest of the changed world: moved boxes renamed '<id>-moved' at their new centres, added obstacles in
    the task's list, and the changes in the text (so the built splats' cache key differs from the map's)."""
    moved = {b: (x, y) for b, x, y in changes.moved}

    def place(box: Box) -> Box:
        if box.id not in moved:
            return box
        return replace(box, id=f"{box.id}-moved", centre=moved[box.id])

    added = tuple(Box(f"added{i}", "obstacle", (x, y), ADDED_SIZE, Material(colour=(0.55, 0.55, 0.6))) for i, (x, y) in enumerate(changes.added))
    obstacles = tuple(place(b) for b in manifest.obstacles) + added
    t = manifest.tasks[task]
    ids = tuple(f"{o}-moved" if o in moved else o for o in t.obstacles) + tuple(b.id for b in added)
    tasks = dict(manifest.tasks)
    tasks[task] = replace(t, obstacles=ids)
    text = manifest.text + f"\n# world of task {task} after mapping: {changes.describe()}\n"
    return replace(manifest, boxes=tuple(place(b) for b in manifest.boxes), obstacles=obstacles, tasks=tasks, text=text)


def world_field(field, task: str, changes: MapChanges):
    """The FieldScene of the changed world (same camera, spacing and tasks; the task's boxes changed), kept by `field`
    (FieldScene.changed_world): one per change, however many episodes run in it."""
    return field.changed_world(task, changes)


def map_scene(field, task: str, changes: MapChanges) -> GaussianScene:
    """The robot's map: the task's splats as mapped (before the changes), less the missing regions, plus floaters."""
    scene = field.splats(task).scene
    keep = np.ones(scene.num_gaussians, bool)
    for x0, y0, x1, y1 in changes.missing:
        m = scene.means
        keep &= ~((m[:, 0] >= x0) & (m[:, 0] <= x1) & (m[:, 1] >= y0) & (m[:, 1] <= y1))
    parts = [scene.subset(keep) if not keep.all() else scene]
    if changes.floaters:
        t = field.task(task)
        parts.append(floaters(field, changes.floaters, np.random.default_rng([changes.seed, 7919]), keep_clear=(t.start[:3], t.goal[:3])))
    return parts[0] if len(parts) == 1 else GaussianScene.concatenate(parts, source=f"<{field.name} map, {changes.describe()}>")


def floaters(field, count: int, rng: np.random.Generator, keep_clear=(), clearance: float = 1.0) -> GaussianScene:
    """`count` translucent, roughly round Gaussians uniform over the search box (sigma 0.05-0.2 m, opacity 0.2-0.7,
    a random grey-ish colour), none within `clearance` m of the points `keep_clear` (the task's start and goal):
    the blobs an under-constrained capture leaves in free space."""
    m = field.manifest
    lo, hi = np.array(m.search_min), np.array(m.search_max)
    means = np.empty((0, 3))
    while len(means) < count:
        p = rng.uniform(lo, hi, (count, 3))
        for c in keep_clear:
            p = p[np.linalg.norm(p - np.asarray(c, float), axis=1) >= clearance]
        means = np.concatenate([means, p])[:count]
    sigma = rng.uniform(0.05, 0.2, (count, 1)) * rng.uniform(0.7, 1.3, (count, 3))
    quats = rng.normal(size=(count, 4))
    rgb = np.clip(rng.uniform(0.3, 0.8, (count, 1)) + rng.normal(0, 0.08, (count, 3)), 0.02, 0.98)
    return GaussianScene.from_arrays(means, sigma, quats / np.linalg.norm(quats, axis=1, keepdims=True), rng.uniform(0.2, 0.7, count),
                                     ((rgb - 0.5) / SH_C0)[:, None, :], source="<floaters>")


def valid_changes(field, task: str, changes: MapChanges) -> bool:
    """The changed world keeps its start and goal free and joined by a collision-free path."""
    world = world_field(field, task, changes)
    truth = world.ground_truth(task)
    t = world.task(task)
    if truth.collides(np.array([t.start[:3], t.goal[:3]])).any():
        return False
    try:
        path = truth.shortest_path()
    except ValueError:
        return False
    return bool(np.isfinite(path.length))


def check_kinds(kinds, what: str = "map changes") -> tuple[str, ...]:
    """`kinds` as a tuple of known change kinds (KINDS), at least one; ValueError naming the unknown ones."""
    kinds = tuple(kinds)
    unknown = sorted(set(kinds) - set(KINDS))
    if unknown or not kinds:
        raise ValueError(f"{what}: unknown kind(s) {unknown} (known: {', '.join(KINDS)})" if unknown else f"{what}: give at least one of {', '.join(KINDS)}")
    return kinds


def only_kinds(changes: MapChanges, kinds, field=None, task: str | None = None) -> MapChanges:
    """The same draw with the changes of `kinds` alone (the others dropped): what each kind costs, change for change.
    With `field` and `task`, a subset whose world blocks the start or goal or joins them by no path (an obstacle added
    where the moved box had left room) is one ValueError naming them; dropping the moved box's move alone, the missing
    regions or the floaters never does that, keeping the added obstacle without the move can."""
    kinds = check_kinds(kinds)
    kept = replace(changes, moved=changes.moved if "moved" in kinds else (), added=changes.added if "added" in kinds else (),
                   missing=changes.missing if "missing" in kinds else (), floaters=changes.floaters if "floaters" in kinds else 0)
    if field is not None and kept != changes and not valid_changes(field, task, kept):
        raise ValueError(f"{field.name} {task}: the map changes of seed {changes.seed} with only {', '.join(kinds)} ({kept.describe()}) leave the start "
                         "or goal blocked or no path between them")
    return kept


def draw_changes(field, task: str, seed: int, kinds: tuple[str, ...] = KINDS) -> MapChanges:
    """One change of each of `kinds` for the task, drawn from `seed` (module docstring); none left out silently: a
    kind that cannot be placed in MAX_DRAWS draws raises ValueError naming the scene and task."""
    kinds = check_kinds(kinds)
    m = field.manifest
    t = field.task(task)
    start, goal = np.array(t.start[:2]), np.array(t.goal[:2])
    lo, hi = np.array(m.search_min[:2]), np.array(m.search_max[:2])
    movable = [b for b in m.task_boxes(task) if b.cls != "partition"]
    path = field.ground_truth(task).shortest_path().waypoints[:, :2]
    rng = np.random.default_rng(seed)
    for _ in range(MAX_DRAWS):
        moved, added, missing = (), (), ()
        if "moved" in kinds and movable:
            b = movable[int(rng.integers(len(movable)))]
            angle, dist = rng.uniform(-np.pi, np.pi), rng.uniform(0.6, 1.5)
            c = np.clip(np.array(b.centre) + dist * np.array([np.cos(angle), np.sin(angle)]), lo, hi)
            moved = ((b.id, float(c[0]), float(c[1])),)
        if "added" in kinds:
            far = [p for p in _resample(path, 0.25) if min(np.linalg.norm(p - start), np.linalg.norm(p - goal)) >= 1.0]
            if far:
                p = far[int(rng.integers(len(far)))] + rng.normal(0, 0.1, 2)
                added = ((float(p[0]), float(p[1])),)
        if "missing" in kinds:
            size = rng.uniform(1.0, 2.0, 2)
            corner = rng.uniform(lo, np.maximum(lo, hi - size))
            missing = ((float(corner[0]), float(corner[1]), float(corner[0] + size[0]), float(corner[1] + size[1])),)
        changes = MapChanges(moved, added, missing, 60 if "floaters" in kinds else 0, seed)
        if valid_changes(field, task, changes):
            return changes
    raise ValueError(f"{m.path}: task {task}: no valid map change in {MAX_DRAWS} draws of seed {seed} (kinds {', '.join(kinds)})")


def _resample(path: np.ndarray, step: float) -> np.ndarray:
    """Points every `step` m along a polyline (its vertices kept)."""
    out = [path[0]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        out += [a + (b - a) * (i / n) for i in range(1, n + 1)]
    return np.asarray(out)
