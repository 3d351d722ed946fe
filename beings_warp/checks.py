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
