"""The paper's metrics (BEINGS, Sec. V), each defined once.

An episode gives: success S (the scene's goal-in-view test at the final pose,
reached within the step budget), its steps, its path cost
C = 50 x distance + 1000 x collisions, the shortest collision-free path cost
C*, and the navigation error (final distance to the goal pose).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Mapping

from beings_warp.evaluation.ground_truth import (
    MOVE_COST_PER_METRE,  # 50 per metre, shared with C* of the shortest path
)

COLLISION_COST = 1000.0


def path_cost(distance: float, collisions: int) -> float:
    """C = 50 x distance moved (m) + 1000 x collisions."""
    return MOVE_COST_PER_METRE * distance + COLLISION_COST * collisions


def spc(success: bool, cost: float, shortest_cost: float) -> float:
    """Success weighted by path cost: S * C* / max(C, C*) (SPL with costs for lengths)."""
    if not success:
        return 0.0
    return shortest_cost / max(cost, shortest_cost, 1e-12)


def success_rate(successes: Iterable[bool]) -> float:
    """SR in percent: 100 x successes / trials."""
    s = list(successes)
    return 100.0 * sum(bool(x) for x in s) / len(s) if s else float("nan")


def fewest_steps(steps: Iterable[int], successes: Iterable[bool]) -> float:
    """NS: the fewest steps among the successful trials (as the paper reports it); NaN when none succeeded."""
    ok = [n for n, s in zip(steps, successes) if s]
    return float(min(ok)) if ok else float("nan")


def mean_std(values: Iterable[float]) -> tuple[float, float]:
    """Mean and population standard deviation; (NaN, NaN) for no values."""
    v = [float(x) for x in values]
    if not v:
        return float("nan"), float("nan")
    m = sum(v) / len(v)
    return m, math.sqrt(sum((x - m) ** 2 for x in v) / len(v))


@dataclass(frozen=True)
class Summary:
    """One row of the table: a method on a task over its trials."""

    trials: int
    sr: float  # %
    ns: float  # fewest steps among successes
    spc_all: float  # mean SPC over all trials (failures count 0)
    spc_success: float  # mean SPC over successful trials (the only reading consistent with the paper's table)
    ne_mean: float  # m
    ne_std: float
    collisions: float  # mean per trial
    mean_steps: float


def summarise(episodes: Iterable[Mapping]) -> Summary:
    """Episodes as dicts with success, steps, spc, navigation_error, collisions -> Summary."""
    eps = list(episodes)
    succ = [bool(e["success"]) for e in eps]
    spcs = [float(e["spc"]) for e in eps]
    ne_mean, ne_std = mean_std(e["navigation_error"] for e in eps)
    return Summary(
        trials=len(eps),
        sr=success_rate(succ),
        ns=fewest_steps([int(e["steps"]) for e in eps], succ),
        spc_all=mean_std(spcs)[0],
        spc_success=mean_std(s for s, ok in zip(spcs, succ) if ok)[0],
        ne_mean=ne_mean,
        ne_std=ne_std,
        collisions=mean_std(e["collisions"] for e in eps)[0],
        mean_steps=mean_std(e["steps"] for e in eps)[0],
    )
