"""The scene: 3DGS splats (GaussianScene, PLY in and out, SH), scene manifests and the splats built from them, the
level of detail, and the occupancy the planner reads."""
