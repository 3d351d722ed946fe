"""Whether a changed map still joins a task's start and goal in the planner's occupancy, and which change breaks it.

    python tools/map_connectivity.py --split dev --instances 5 --task hard

For instance i of the split, the changes `map_changes.draw_changes(field, task, seed=i)` (what `beings eval
--map-changes 1.0` draws for trial i) are applied to the map in parts: none (the map is the world), the floaters
alone, every change but the floaters, and all of them. Each map's occupancy (the manifest's [occupancy] rule, and
the same with the floater filter `min_neighbours = 4`) gives the free-space grid's path length from start to goal
(`FreeSpaceGrid.distances`, metres weighted by the clearance price; inf: no way).
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from beings_warp.evaluation.catalog import load
from beings_warp.evaluation.map_changes import draw_changes, map_scene
from beings_warp.navigation.free_space import FreeSpaceGrid
from beings_warp.scene.occupancy import Occupancy


def path_length(field, task: str, splats, min_neighbours: int | None, device: str) -> float:
    """The free-space grid's start-to-goal distance through the occupancy of `splats` (inf where none joins them)."""
    m = field.manifest
    cfg = m.occupancy if min_neighbours is None else replace(m.occupancy, min_neighbours=min_neighbours)
    occupancy = Occupancy.from_splats(splats, m.robot_radius, 0.1, device=device, config=replace(cfg, bound="splats"))
    grid = FreeSpaceGrid(occupancy, np.array(m.search_min), np.array(m.search_max))
    t = field.task(task)
    distances = grid.distances(np.asarray(t.goal, dtype=np.float64)[:2])
    return float(distances[grid.nearest_free(grid.index(np.asarray(t.start, dtype=np.float64)[:2]))])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--split", default="dev", choices=["dev", "test"])
    ap.add_argument("--instances", type=int, default=5)
    ap.add_argument("--task", default="hard")
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    print("instance | map = world | floaters only | all but floaters | all changes   (path m: manifest rule / with min_neighbours = 4)")
    for i in range(args.instances):
        field = load(f"{args.split}-{i:03d}")
        changes = draw_changes(field, args.task, i)
        parts = {"map = world": None, "floaters only": replace(changes, moved=(), added=(), missing=()),
                 "all but floaters": replace(changes, floaters=0), "all changes": changes}
        cells = []
        for part in parts.values():
            splats = field.splats(args.task).scene if part is None else map_scene(field, args.task, part)
            cells.append(" / ".join(f"{path_length(field, args.task, splats, mn, args.device):.1f}" for mn in (None, 4)))
        print(f"{field.name} | " + " | ".join(cells) + f"   ({changes.describe()})", flush=True)


if __name__ == "__main__":
    main()
