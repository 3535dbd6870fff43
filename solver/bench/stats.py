"""Timing helpers of the bench: one timed call, and the summary of a sample of times."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

__all__ = ["timed", "summarize", "ratio"]


def timed(fn: Callable[..., Any], *args: Any) -> tuple[Any, float]:
    """Call ``fn(*args)`` and return its result and the wall-clock time of the call (s).

    Only the call is timed (``time.perf_counter`` around it): building the
    problem, drawing the start and checking the result are not.
    """
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def ratio(numerator: Any, denominator: Any) -> float | None:
    """Ratio of two figures: medians of summaries, means of published ``(mean, spread)``.

    None when either is missing or the denominator is zero.
    """

    def value(x: Any) -> float | None:
        if isinstance(x, dict):
            return x.get("median")
        if isinstance(x, tuple | list):
            return float(x[0])
        return None if x is None else float(x)

    a, b = value(numerator), value(denominator)
    return None if a is None or b is None or b == 0 else a / b


def summarize(times_s: Sequence[float] | np.ndarray) -> dict[str, float | int | None]:
    """Median and spread of a sample of times.

    Args:
        times_s: (N,) times in seconds.

    Returns:
        ``n``, and in milliseconds ``median``, ``mean``, ``p25``, ``p75`` (the
        interquartile range), ``p5``, ``p95``; the figures are None when
        ``N == 0``.
    """
    t = np.asarray(times_s, dtype=float) * 1e3
    if t.size == 0:
        return {
            "n": 0,
            "median": None,
            "mean": None,
            "p25": None,
            "p75": None,
            "p5": None,
            "p95": None,
        }
    p5, p25, p50, p75, p95 = np.percentile(t, [5, 25, 50, 75, 95])
    return {
        "n": int(t.size),
        "median": float(p50),
        "mean": float(t.mean()),
        "p25": float(p25),
        "p75": float(p75),
        "p5": float(p5),
        "p95": float(p95),
    }
