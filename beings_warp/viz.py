"""Rerun logging of a navigation episode: imported only when a viewer or a recording is asked for.

Entities, on the "step" timeline:
    world/splats              splat centres with their colours (subsampled), static
    world/robot               the robot pose (Transform3D) with its camera frustum (Pinhole)
    world/trajectory          the path so far
    world/rollouts            every predicted rollout, coloured by weight; world/rollouts/best highlighted
    world/belief              the belief as a heat map on the floor (GridMap)
    images/observation, images/goal, images/predicted   what the robot sees, wants, imagines
    scalars/D, scalars/best_J, scalars/belief_entropy, scalars/step_seconds
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from beings_warp.render.camera import world_from_camera


class EpisodeLogger:
    """Streams one episode to a live viewer (spawn=True) and/or an .rrd file. task None with a `goal_image`: a run
    to a photo without a task (`sim.run_goal_image`)."""

    def __init__(self, field, task: str | None, save: Path | None = None, spawn: bool = False, max_splats: int = 60_000, goal_image=None) -> None:
        try:
            import rerun as rr
        except ImportError:
            raise ValueError("the Rerun viewer needs rerun-sdk: pip install 'beings-warp[viewer]'") from None
        self.rr = rr
        rr.init("beings-warp", recording_id=f"{field.name}-{task or 'goal-image'}", spawn=spawn)
        if save is not None:
            save = Path(save)
            save.parent.mkdir(parents=True, exist_ok=True)
            rr.save(str(save))
        self.field, self.task = field, task
        self.trajectory: list[np.ndarray] = []
        self._send_blueprint()
        rr.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        splats = field.splats(task).scene
        rng = np.random.default_rng(0)
        idx = rng.choice(splats.num_gaussians, size=min(max_splats, splats.num_gaussians), replace=False)
        colours = np.clip(splats.sh[idx, 0] * 0.28209479177387814 + 0.5, 0, 1)
        rr.log("world/splats", rr.Points3D(splats.means[idx], colors=colours, radii=0.015), static=True)
        goal = field.goal_image(task) if goal_image is None else np.asarray(goal_image)
        rr.log("images/goal", rr.Image((goal * 255).astype(np.uint8)), static=True)

    def _send_blueprint(self) -> None:
        try:
            import rerun.blueprint as rrb
        except ImportError:  # pragma: no cover
            return
        bp = rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial3DView(origin="world", name="field"),
                rrb.Vertical(
                    rrb.Horizontal(
                        rrb.Spatial2DView(origin="images/observation", name="observation"),
                        rrb.Spatial2DView(origin="images/goal", name="goal"),
                    ),
                    rrb.Spatial2DView(origin="images/predicted", name="predicted views"),
                    rrb.TimeSeriesView(origin="scalars", name="D, J, entropy, time"),
                ),
                column_shares=[3, 2],
            ),
            collapse_panels=True,
        )
        self.rr.send_blueprint(bp)

    def log_step(self, step: int, robot, nav, info) -> None:
        rr = self.rr
        rr.set_time("step", sequence=step)
        pose = np.asarray(robot.pose)
        wfc = world_from_camera(pose)[0]
        rr.log("world/robot", rr.Transform3D(translation=wfc[:3, 3], mat3x3=wfc[:3, :3]))
        cam = self.field.camera
        rr.log("world/robot/camera", rr.Pinhole(focal_length=[cam.fx, cam.fy], principal_point=[cam.cx, cam.cy], width=cam.width, height=cam.height, image_plane_distance=0.3))
        self.trajectory.append(pose[:3].copy())
        rr.log("world/trajectory", rr.LineStrips3D([np.array(self.trajectory)], colors=[[255, 255, 255]], radii=0.02))
        if robot.last_image is not None:
            rr.log("images/observation", rr.Image((np.asarray(robot.last_image) * 255).astype(np.uint8)))
        rr.log("scalars/D", rr.Scalars(info.dissimilarity))
        rr.log("scalars/belief_entropy", rr.Scalars(nav.belief.entropy()))
        rr.log("scalars/step_seconds", rr.Scalars(info.seconds))
        self._log_belief(nav.belief)
        plan = info.plan
        if plan is None:
            return
        rr.log("scalars/best_J", rr.Scalars(float(plan.costs.min())))
        start = np.broadcast_to(pose[:3], (plan.states.shape[0], 1, 3))
        strips = np.concatenate([start, plan.states[..., :3]], axis=1)
        w = plan.weights / max(plan.weights.max(), 1e-12)
        colours = np.stack([255 * w, 80 + 100 * w, 255 * (1 - w)], axis=1).astype(np.uint8)
        rr.log("world/rollouts", rr.LineStrips3D(list(strips), colors=colours, radii=0.006))
        rr.log("world/rollouts/best", rr.LineStrips3D([strips[plan.best]], colors=[[255, 220, 0]], radii=0.02))
        views = getattr(nav.mpc, "last_views", None)
        if views is not None:
            k = plan.states.shape[1]
            pick = [plan.best * k + t for t in range(k)]
            strip = np.concatenate([views[i] for i in pick], axis=1)
            rr.log("images/predicted", rr.Image((strip * 255).astype(np.uint8)))

    def _log_belief(self, belief) -> None:
        rr = self.rr
        m = belief.masses if belief.dims == 2 else belief.masses.sum(axis=2)
        img = (255 * m / max(m.max(), 1e-12)).astype(np.uint8).T  # rows along y, columns along x
        rr.log(
            "world/belief",
            rr.GridMap(
                data=np.ascontiguousarray(img).tobytes(),
                format=rr.components.ImageFormat(width=img.shape[1], height=img.shape[0], color_model="L", channel_datatype="U8"),
                cell_size=float(belief.cell_size[0]),
                translation=[float(belief.lo[0]), float(belief.lo[1]), 0.02],
                colormap=rr.components.Colormap.Viridis,
                opacity=0.6,
            ),
        )
