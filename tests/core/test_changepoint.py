"""Change detection (core/changepoint.py): the partition is optimal, the boundary
refinement finds the switch, the per-sample costs are the criteria in threshold units."""

from __future__ import annotations

import itertools
from types import SimpleNamespace
from typing import Any, cast

import numpy as np
import pytest

from cgi_infer.core.changepoint import (
    COST_CAP,
    optimal_partition,
    refine_boundary,
    sample_costs,
)
from cgi_infer.core.errors import CoreError
from cgi_infer.core.thresholds import Thresholds


def _brute_force(cost: np.ndarray, origin: np.ndarray, penalty: float,
                 min_windows: int) -> tuple[float, list[int]]:
    """Every partition of the K windows, its cost as optimal_partition defines it."""
    k = cost.shape[1]
    best: tuple[float, list[int]] = (np.inf, [])
    for r in range(k):
        for cuts in itertools.combinations(range(1, k), r):
            bounds = [0, *cuts, k]
            total = 0.0
            for a, b in itertools.pairwise(bounds):
                if b - a < min_windows:
                    total = np.inf
                    break
                inside = (origin >= a) & (origin < b)
                if not inside.any():
                    total = np.inf
                    break
                total += float(cost[inside, a:b].sum(axis=1).min()) + penalty
            if total < best[0] - 1e-9:
                best = (total, list(cuts))
    return best


def _partition_cost(cost: np.ndarray, origin: np.ndarray, penalty: float,
                    cuts: list[int]) -> float:
    bounds = [0, *cuts, cost.shape[1]]
    total = 0.0
    for a, b in itertools.pairwise(bounds):
        inside = (origin >= a) & (origin < b)
        total += float(cost[inside, a:b].sum(axis=1).min()) + penalty
    return total


def test_two_models_one_switch_is_found() -> None:
    # model A explains windows 0-5, model B windows 6-9; each candidate made on its window
    k = 10
    a = np.where(np.arange(k) < 6, 0.1, 5.0)
    b = np.where(np.arange(k) < 6, 5.0, 0.1)
    cost = np.vstack([np.tile(a, (k, 1)), np.tile(b, (k, 1))])
    origin = np.tile(np.arange(k), 2)
    assert optimal_partition(cost, origin, 1.0, 1) == [6]
    # a penalty larger than the gain (4 windows x 4.9) keeps one piece
    assert optimal_partition(cost, origin, 30.0, 1) == []
    # the minimum piece length is respected: 6 | 4 allowed with 4, not with 5
    assert optimal_partition(cost, origin, 1.0, 4) == [6]
    assert optimal_partition(cost, origin, 1.0, 5) == [5]  # the best 5 | 5


def test_a_candidate_only_explains_a_piece_holding_its_origin() -> None:
    # the only candidate that explains windows 0-4 was made on window 7: it may not
    # explain a piece [0, 5), so no split at 5 is worth making
    k = 10
    good = np.full(k, 0.0)
    bad = np.full(k, 3.0)
    cost = np.vstack([good, bad])
    origin = np.array([7, 2])
    assert optimal_partition(cost, origin, 1.0, 1) == []  # one piece: candidate 0 inside
    cost2 = np.vstack([np.where(np.arange(k) < 5, 0.0, 9.0), np.where(np.arange(k) < 5, 9.0, 0.0)])
    assert optimal_partition(cost2, np.array([2, 7]), 1.0, 1) == [5]
    assert optimal_partition(cost2, np.array([7, 2]), 1.0, 1) != [5]


@pytest.mark.parametrize("seed", range(12))
def test_partition_is_the_optimum_of_every_partition(seed: int) -> None:
    rng = np.random.default_rng(seed)
    k = int(rng.integers(3, 8))
    n_models = int(rng.integers(1, 4))
    cost = rng.uniform(0.0, 5.0, size=(n_models * k, k))
    origin = np.tile(np.arange(k), n_models)
    penalty = float(rng.uniform(0.0, 6.0))
    min_windows = int(rng.integers(1, 3))
    best, _ = _brute_force(cost, origin, penalty, min_windows)
    cuts = optimal_partition(cost, origin, penalty, min_windows)
    assert _partition_cost(cost, origin, penalty, cuts) == pytest.approx(best)
    assert all(b - a >= min_windows for a, b in itertools.pairwise([0, *cuts, k]))


def test_partition_checks_its_input() -> None:
    with pytest.raises(CoreError):
        optimal_partition(np.zeros((4, 3)), np.zeros(3, dtype=np.intp), 1.0, 1)
    with pytest.raises(CoreError):
        optimal_partition(np.zeros((2, 3)), np.array([0, 3]), 1.0, 1)


def test_refine_boundary_finds_the_switch() -> None:
    n, switch = 200, 123
    rng = np.random.default_rng(0)
    left = np.where(np.arange(n) < switch, 0.0, 4.0) + 0.1 * rng.random(n)
    right = np.where(np.arange(n) < switch, 4.0, 0.0) + 0.1 * rng.random(n)
    assert abs(refine_boundary(left, right, 50, 180) - switch) <= 1
    # confined to the range it is given
    assert refine_boundary(left, right, 20, 100) == 100


def test_refine_boundary_takes_the_stop_where_the_costs_are_flat() -> None:
    # both models explain the samples over 90-130 (flat costs): the boundary is the
    # stop there; between stops (local speed minima) the costs decide
    n = 200
    idx = np.arange(n)
    left = np.where(idx < 130, 0.0, 4.0)
    right = np.where(idx < 90, 4.0, 0.0)
    speed = 0.2 + 0.1 * np.abs(np.sin(idx / 7.0))
    speed[111] = 0.0  # the hand stops here
    assert refine_boundary(left, right, 40, 180, speed) == 111
    # of two rests, one outside the flat stretch loses to the costs
    speed2 = speed.copy()
    speed2[111] = 0.2
    speed2[60] = 0.001
    speed2[100] = 0.0015
    assert refine_boundary(left, right, 40, 180, speed2) == 100


def test_refine_boundary_takes_a_rest_over_a_slow_down() -> None:
    # the switch is a rest (at 80); a slow-down at 100 inside the right piece's motion is
    # where the costs would put it (the right model pays more on 80-100, as a model with
    # tight thresholds does): the rest wins
    n = 200
    idx = np.arange(n)
    left = np.where(idx < 80, 0.0, 4.0)
    right = np.where(idx < 80, 4.0, np.where(idx < 100, 6.0, 0.0))
    speed = 0.2 + 0.1 * np.abs(np.sin(idx / 7.0))
    speed[80] = 0.004
    speed[100] = 0.03
    assert refine_boundary(left, right, 40, 180, speed) == 80
    # without the rest, the slow-down the costs prefer
    speed[80] = 0.2
    assert refine_boundary(left, right, 40, 180, speed) == 100


def _candidate(kin: np.ndarray, f: np.ndarray | None, m: np.ndarray | None,
               success: bool = True) -> Any:
    criteria = None if f is None else SimpleNamespace(f_error=f, n_error=m)
    return cast(Any, SimpleNamespace(kinematic_error=kin, criteria=criteria,
                                     fit=SimpleNamespace(success=success)))


def test_sample_costs_are_the_criteria_in_threshold_units() -> None:
    th = Thresholds(position=0.002, force=0.5, moment=0.1)
    kin = np.array([0.0, 0.002, 0.004, 1.0])
    f = np.array([0.0, 0.5, 0.0, 0.0])
    m = np.array([0.0, 0.1, 0.3, 0.0])
    c = _candidate(kin, f, m)
    got = sample_costs(c, th, "force")
    assert got == pytest.approx([0.0, 3.0, 4.0 + 9.0, COST_CAP])
    # kinematics only: the position criterion alone
    assert sample_costs(c, th, "kinematics") == pytest.approx([0.0, 1.0, 4.0, COST_CAP])
    # a fit that did not converge costs the cap on every criterion
    bad = _candidate(kin, f, m, success=False)
    assert sample_costs(bad, th, "force") == pytest.approx(np.full(4, 3 * COST_CAP))
