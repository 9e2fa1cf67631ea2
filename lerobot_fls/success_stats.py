"""Success-rate statistics: Wilson score intervals, Newcombe's interval of a difference, Fisher's test.

A rate is k successes out of n episodes. ``wilson_interval`` is the Wilson score interval of k/n;
``rate_difference`` compares two rates a - b with Newcombe's hybrid score interval (method 10 of
Newcombe 1998, built from the two Wilson intervals) and Fisher's exact two-sided p-value of the 2x2
table. All intervals are at ``confidence`` (default 95 %).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from scipy.stats import binomtest, fisher_exact

CONFIDENCE = 0.95


class Rate(NamedTuple):
    """k of n with its Wilson interval [low, high]."""

    k: int
    n: int
    low: float
    high: float

    @property
    def value(self) -> float:
        return self.k / self.n


class RateDifference(NamedTuple):
    """Rate a minus rate b, Newcombe's interval [low, high] of it, and Fisher's exact p-value."""

    a: Rate
    b: Rate
    low: float
    high: float
    p_value: float

    @property
    def value(self) -> float:
        return self.a.value - self.b.value


def _check_counts(k: int, n: int) -> None:
    if n <= 0:
        raise ValueError(f"a rate needs at least one episode, got n = {n}")
    if not 0 <= k <= n:
        raise ValueError(f"successes must lie in [0, n = {n}], got k = {k}")


def wilson_interval(k: int, n: int, confidence: float = CONFIDENCE) -> Rate:
    """k/n with the Wilson score interval at ``confidence``."""
    _check_counts(k, n)
    interval = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    return Rate(k, n, float(interval.low), float(interval.high))


def rate_difference(k_a: int, n_a: int, k_b: int, n_b: int, confidence: float = CONFIDENCE) -> RateDifference:
    """k_a/n_a - k_b/n_b with Newcombe's hybrid score interval and Fisher's exact two-sided p-value."""
    a, b = wilson_interval(k_a, n_a, confidence), wilson_interval(k_b, n_b, confidence)
    d = a.value - b.value
    low = d - math.sqrt((a.value - a.low) ** 2 + (b.high - b.value) ** 2)
    high = d + math.sqrt((a.high - a.value) ** 2 + (b.value - b.low) ** 2)
    _, p_value = fisher_exact([[k_a, n_a - k_a], [k_b, n_b - k_b]], alternative="two-sided")
    return RateDifference(a, b, low, high, float(p_value))
