"""Field checks for the configuration dataclasses: one ValueError naming the class, field and value."""

from __future__ import annotations

import math

import numpy as np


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
