"""Replay a changed-map episode's poses through the map repair (map_repair.py) and report what it drops.

    python tools/see_through_replay.py results/dev-probes/mapchange-only-floaters/episodes.jsonl --scene dev-000 --task hard

For the episode of that scene and task in the file (its map changes drawn again as `beings eval --map-changes 1.0`
drew them for trial i = the instance, keeping the kinds the sweep kept), the robot is placed in the changed world at
every recorded pose and its depth image fed to a `SeeThroughRepair` of the map's occupancy. Printed: the map's
floaters among the obstacle splats (those of opacity below 0.75: every built surface has 0.98), how many the depth
dropped, how many other splats it dropped, and the free-space grid's path length from start to goal through the
map before and after (inf: no way).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from beings_warp.evaluation.catalog import load
from beings_warp.evaluation.map_changes import KINDS, draw_changes, map_scene, only_kinds, world_field
from beings_warp.evaluation.sim import CameraGap, SimulatedRobot
from beings_warp.navigation.free_space import FreeSpaceGrid
from beings_warp.navigation.map_repair import SeeThroughConfig, SeeThroughRepair


def path_length(field, task: str, occupancy) -> float:
    m, t = field.manifest, field.task(task)
    grid = FreeSpaceGrid(occupancy, np.array(m.search_min), np.array(m.search_max))
    dist = grid.distances(np.asarray(t.goal, dtype=np.float64)[:2])
    return float(dist[grid.nearest_free(grid.index(np.asarray(t.start, dtype=np.float64)[:2]))])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("episodes", type=Path)
    ap.add_argument("--scene", required=True)
    ap.add_argument("--task", default="hard")
    ap.add_argument("--hit-sigmas", type=float, default=SeeThroughConfig.hit_sigmas)
    args = ap.parse_args()
    rows = [json.loads(line) for line in args.episodes.read_text().splitlines() if line.strip()]
    ep = next(r for r in rows if r.get("scene") == args.scene and r.get("task") == args.task and not r.get("failed"))
    meta = json.loads((args.episodes.parent / "sweep.json").read_text())
    field = load(args.scene)
    changes = only_kinds(draw_changes(field, args.task, int(ep["seed"])), meta.get("map_change_kinds") or KINDS)
    occupancy = field.occupancy(args.task, device="cpu", scene=map_scene(field, args.task, changes))
    robot = SimulatedRobot(world_field(field, args.task, changes), args.task, device="cpu", camera_gap=CameraGap())
    repair = SeeThroughRepair(occupancy, SeeThroughConfig(enabled=True, hit_sigmas=args.hit_sigmas))
    for pose in ep["poses"]:
        robot.pose = np.asarray(pose, dtype=np.float64)
        robot.observe()
        repair.observe(robot.last_depth, robot.pose, field.camera)
    floaters = occupancy.obstacle_opacity < 0.75
    print(f"{args.scene} {args.task}, {len(ep['poses'])} poses ({changes.describe()}): floaters among the obstacles {int(floaters.sum())}, "
          f"dropped {int((repair.dropped & floaters).sum())}; other splats dropped {int((repair.dropped & ~floaters).sum())}; "
          f"path start -> goal {path_length(field, args.task, occupancy):.1f} m before, {path_length(field, args.task, occupancy.without(repair.dropped)):.1f} m after")


if __name__ == "__main__":
    main()
