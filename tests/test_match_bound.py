"""The floor the README's bound table rests on (``benchmarks/match_bound.py``) against brute force."""

from __future__ import annotations

import importlib
import itertools
import sys
from pathlib import Path

import numpy as np
import pytest

# imported by its name from the benchmarks folder, as the script itself sees it: numba's cache
# records the module of a compiled function, and one loaded under no importable name
# ("<dynamic>") would leave the benchmark a cache entry it cannot load
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
match_bound = importlib.import_module("match_bound")


def legal(path, frames, max_skip, budget, max_freeze, window) -> bool:
    """Repeats, jumps and stutters within the limits."""
    jumps, run = 0, 0
    for a, b in zip(path, path[1:]):
        if a == b:
            run += 1
            if run > max_freeze:
                return False
            continue
        run = 0
        if not (1 <= b - a <= max_skip and frames[b] - frames[a] == b - a):
            jumps += 1
            if jumps > budget or 0 < frames[a] - frames[b] <= window:
                return False
    return True


@pytest.mark.parametrize("seed", range(4))
def test_best_path_is_the_least_price_within_the_limits(seed):
    rng = np.random.default_rng(seed)
    n_t, n_s = 6, 6
    price = rng.random((n_t, n_s))
    frames = np.array([1, 2, 3, 10, 11, 12], np.int64)  # two clips
    rows = np.arange(n_t)
    for budget, window in ((0, 0), (1, 10), (2, 10), (2, 0)):
        want = min(price[rows, list(p)].sum() for p in itertools.product(range(n_s), repeat=n_t)
                   if legal(p, frames, 2, budget, 1, window))
        path = match_bound.best_path(price, frames, 2, budget, 1, window)
        assert legal(list(path), frames, 2, budget, 1, window), (budget, window)
        assert price[rows, path].sum() == pytest.approx(want), (budget, window)
