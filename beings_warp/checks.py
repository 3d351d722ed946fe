"""Field checks for the configuration dataclasses (one ValueError naming the class, field and value), and the
check that a robot's pose lies in the scene's frame."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from beings_warp.scene.gaussians import GaussianScene


def check_int(owner: str, name: str, value, minimum: int) -> None:
    """`owner.name` must be an integer (not a bool) >= minimum."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{owner}.{name} must be an integer >= {minimum}, got {value!r}")


def check_number(owner: str, name: str, value, low: float = -math.inf, high: float = math.inf, open_low: bool = False) -> None:
    """`owner.name` must be a finite number in [low, high] ((low, high] with open_low)."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value > low if open_low else value >= low) and value <= high
    if not ok:
        if high == math.inf:
            bounds = f"{'>' if open_low else '>='} {low:g}"
        else:
            bounds = f"in {'(' if open_low else '['}{low:g}, {high:g}]"
        raise ValueError(f"{owner}.{name} must be a finite number {bounds}, got {value!r}")


def check_box(owner: str, lo, hi, names: tuple[str, str] = ("search_lo", "search_hi"), size: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A box's corners (x, y, z; the first `size` of them) as float64, checked: `size` finite numbers each, lo < hi on every axis."""
    try:
        lo_a, hi_a = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    except (TypeError, ValueError):
        lo_a = hi_a = np.zeros(0)
    if lo_a.shape != (size,) or hi_a.shape != (size,) or not (np.all(np.isfinite(lo_a)) and np.all(np.isfinite(hi_a)) and np.all(lo_a < hi_a)):
        a, b = names
        axes = ", ".join("xyz"[:size])
        raise ValueError(f"{owner}: {a} and {b} must be {size} finite numbers ({axes}) each, {a} < {b} on "
                         f"every axis, got {a}={lo!r}, {b}={hi!r}")
    return lo_a, hi_a


def _box_text(lo: np.ndarray, hi: np.ndarray) -> str:
    return ", ".join(f"{axis} {a:.2f}..{b:.2f}" for axis, a, b in zip("xyz", lo, hi))


def pose_frame_box(scene: GaussianScene, search_lo: np.ndarray, search_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The box a robot's positions may lie in: the Gaussian means' box and the search box together, grown by half
    its largest side on every axis. Refuses a search box that misses the means' box (the two in different frames)."""
    g_lo, g_hi = (np.asarray(b, dtype=np.float64) for b in scene.bounds())
    if np.any(search_hi < g_lo) or np.any(search_lo > g_hi):
        raise ValueError(
            f"search box ({_box_text(search_lo, search_hi)}) does not overlap the box of the scene's Gaussians "
            f"({_box_text(g_lo, g_hi)}, {scene.source}): are the two in the same frame?"
        )
    lo, hi = np.minimum(g_lo, search_lo), np.maximum(g_hi, search_hi)
    margin = 0.5 * float(np.max(hi - lo))
    return lo - margin, hi + margin


def check_pose_in_frame(pose: np.ndarray, box: tuple[np.ndarray, np.ndarray]) -> None:
    """Refuse a pose whose position lies outside `pose_frame_box`: one reported in another frame than the scene's,
    whose rollouts would render the room from outside and whose belief update would search no cell."""
    lo, hi = box
    if np.any(pose[:3] < lo) or np.any(pose[:3] > hi):
        x, y, z = pose[:3]
        raise ValueError(
            f"pose ({x:.2f}, {y:.2f}, {z:.2f}) lies outside {_box_text(lo, hi)}, the scene's Gaussians and the "
            "search box grown by half their largest side: is the pose in the scene's frame (x, y, z in metres, z up)?"
        )
