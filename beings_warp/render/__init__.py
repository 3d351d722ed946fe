"""Rendering: pinhole cameras and poses, the batched tile rasteriser (Renderer), image files."""
