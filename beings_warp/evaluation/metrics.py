"""The paper's metrics (BEINGS, Sec. V), each defined once.

An episode gives: success S (the scene's goal-in-view test at the final pose,
reached within the step limit, `step_limit`), its steps, its path cost
C = 50 x distance + 1000 x collisions, the shortest collision-free path cost
C*, and the navigation error (final distance to the goal pose).

A row of trials adds the statistics the paper does not give: SR's 95 % Wilson
score interval, the mean and median steps over the successes, and paired
comparisons of two methods on the same instances (wins, losses and ties of
SPC, and the two-sided sign test of wins against losses).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import median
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


def least_steps(waypoints, start_yaw: float, goal_yaw: float, max_translation: float, max_rotation: float) -> int:
    """The steps a robot of one axis a step (at most max_translation m or max_rotation rad) takes along the shortest
    path's waypoints (P, 3) if it turns to each horizontal leg and drives it:

        ceil(sum |leg_xy| / b_t + |z_goal - z_start| / b_t + (|h_1 - yaw_s| + sum |h_{k+1} - h_k| + |yaw_g - h_L|) / b_r)

    h_k the leg headings (legs shorter than 1 mm have none), angle differences wrapped to [-pi, pi]."""
    w = [tuple(map(float, p)) for p in waypoints]
    legs = [(b[0] - a[0], b[1] - a[1]) for a, b in zip(w[:-1], w[1:])]
    legs = [leg for leg in legs if math.hypot(*leg) >= 1e-3]
    headings = [start_yaw] + [math.atan2(dy, dx) for dx, dy in legs] + [goal_yaw]
    turn = sum(abs(math.remainder(b - a, 2 * math.pi)) for a, b in zip(headings[:-1], headings[1:]))
    travel = sum(math.hypot(*leg) for leg in legs) + (abs(w[-1][2] - w[0][2]) if w else 0.0)
    return math.ceil(travel / max_translation + turn / max_rotation - 1e-9)


def step_limit(max_steps: int, step_budget: float, least: int) -> int:
    """An episode's step limit: max(max_steps, ceil(step_budget x least)), least the instance's `least_steps`; a budget
    of 0 leaves max_steps alone. On the paper's room (paths to 10 m) a budget of 2 is 50 steps; in a 14 m room's long
    paths it grows with them."""
    return max(int(max_steps), math.ceil(step_budget * least - 1e-9)) if step_budget > 0 else int(max_steps)


def success_rate(successes: Iterable[bool]) -> float:
    """SR in percent: 100 x successes / trials."""
    s = list(successes)
    return 100.0 * sum(bool(x) for x in s) / len(s) if s else float("nan")


def fewest_steps(steps: Iterable[int], successes: Iterable[bool]) -> float:
    """NS: the fewest steps among the successful trials (as the paper reports it); NaN when none succeeded."""
    ok = [n for n, s in zip(steps, successes) if s]
    return float(min(ok)) if ok else float("nan")


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a success rate, in percent: with p = k / n,

        (p + z^2 / 2n -+ z sqrt(p (1 - p) / n + z^2 / 4n^2)) / (1 + z^2 / n),

    z = 1.96 for 95 %; (NaN, NaN) for no trials."""
    if trials <= 0:
        return float("nan"), float("nan")
    n, p = float(trials), successes / trials
    centre = p + z * z / (2 * n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    scale = 1 + z * z / n
    return 100.0 * max(0.0, (centre - half) / scale), 100.0 * min(1.0, (centre + half) / scale)


def sign_test(wins: int, losses: int) -> float:
    """Two-sided exact sign test: P(a split at least as uneven as wins : losses | no difference), i.e.
    min(1, 2 sum_{i <= min(w, l)} C(w + l, i) / 2^(w + l)); 1 when there are no untied pairs."""
    n = wins + losses
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(wins, losses) + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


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
    mean_steps: float  # over all trials
    sr_low: float = float("nan")  # SR's 95 % Wilson interval, %
    sr_high: float = float("nan")
    steps_success_mean: float = float("nan")  # steps over the successful trials
    steps_success_median: float = float("nan")


def summarise(episodes: Iterable[Mapping]) -> Summary:
    """Episodes as dicts with success, steps, spc, navigation_error, collisions -> Summary."""
    eps = list(episodes)
    succ = [bool(e["success"]) for e in eps]
    spcs = [float(e["spc"]) for e in eps]
    ne_mean, ne_std = mean_std(e["navigation_error"] for e in eps)
    sr_low, sr_high = wilson_interval(sum(succ), len(succ))
    ok_steps = [int(e["steps"]) for e, s in zip(eps, succ) if s]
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
        sr_low=sr_low,
        sr_high=sr_high,
        steps_success_mean=mean_std(ok_steps)[0],
        steps_success_median=float(median(ok_steps)) if ok_steps else float("nan"),
    )


@dataclass(frozen=True)
class PairedComparison:
    """Method A against method B on the instances both ran: per instance SPC_A - SPC_B beyond `tie` is a win
    (A higher) or a loss; the sign test's p of wins against losses (ties left out)."""

    pairs: int
    wins: int
    losses: int
    ties: int
    p_value: float


def paired_comparison(a: Mapping, b: Mapping, tie: float = 1e-9) -> PairedComparison:
    """a, b: instance key -> SPC (a failure 0) of two methods; compared on the keys both have."""
    keys = sorted(set(a) & set(b))
    diff = [float(a[k]) - float(b[k]) for k in keys]
    wins = sum(d > tie for d in diff)
    losses = sum(d < -tie for d in diff)
    return PairedComparison(len(keys), wins, losses, len(keys) - wins - losses, sign_test(wins, losses))
