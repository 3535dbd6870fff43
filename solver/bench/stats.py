"""Timing helpers of the bench: one timed call, the loop over starts, the summary of times."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np

__all__ = [
    "Step",
    "Progress",
    "BLOCK",
    "timed",
    "sample_starts",
    "sample_blocks",
    "summarize",
    "ratio",
]

Step = Callable[[int, int], None]
"""A suite's progress callback: ``on_step(done, total)`` in timed starts."""


class Progress:
    """Counts a suite's timed starts and reports the count to its ``on_step``.

    Args:
        total: The number of timed starts the suite plans.
        on_step: Called as ``on_step(done, total)`` by :meth:`report`; None: silent.
    """

    def __init__(self, total: int, on_step: Step | None) -> None:
        self.done, self.total, self.on_step = 0, total, on_step

    def step(self) -> None:
        """One more start timed: count it and report."""
        self.done += 1
        self.report()

    def report(self) -> None:
        """Call ``on_step(done, total)`` (if there is one)."""
        if self.on_step:
            self.on_step(self.done, self.total)


def timed(fn: Callable[..., Any], *args: Any) -> tuple[Any, float]:
    """Call ``fn(*args)`` and return its result and the wall-clock time of the call (s).

    Only the call is timed (``time.perf_counter`` around it): building the
    problem, drawing the start and checking the result are not.
    """
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def sample_starts(
    n: int, warmup: int, max_seconds: float | None, on_sample: Callable[[], None] | None
) -> Iterator[int]:
    """Start indices ``0 .. n-1`` for solvers that take turns start by start.

    The caller times every solver at the start it is given. After that, once
    the start is past the first ``warmup`` (whose times are discarded),
    ``on_sample()`` is called; and once ``max_seconds`` have passed since the
    first start, no further start is given.

    Args:
        n: Starts, warm-up included.
        warmup: Leading starts that are not counted.
        max_seconds: Time budget of the loop (s); None: no limit.
        on_sample: Called after each counted start; None: nothing.
    """
    began = time.perf_counter()
    for k in range(n):
        yield k
        if k >= warmup and on_sample is not None:
            on_sample()
        if max_seconds is not None and time.perf_counter() - began > max_seconds:
            return


BLOCK = 25
"""Starts per block of :func:`sample_blocks`."""


def sample_blocks(
    n: int,
    warmup: int,
    max_seconds: float | None,
    on_sample: Callable[[], None] | None,
    size: int = BLOCK,
) -> Iterator[list[int]]:
    """Blocks of start indices ``0 .. n-1`` for solvers that take turns block by block.

    The caller runs every solver on all starts of a block before the next
    block: the solvers still share the machine's load over the run, while each
    solves ``size`` starts in a row, as in a loop of one solver (the thesis
    averaged 10,000 solves per solver). Taking turns start by start instead
    lets every call find the caches filled by the other solvers: a 0.05 ms
    exact solve after an SLSQP solve takes about twice as long here.

    The first block is the ``warmup`` starts (when there are any), the others
    have ``size`` starts; ``on_sample()`` is called once per counted start of
    a block after the caller is done with it, and no block starts once
    ``max_seconds`` have passed since the first.

    Args:
        n: Starts, warm-up included.
        warmup: Leading starts that are not counted.
        max_seconds: Time budget of the loop (s); None: no limit.
        on_sample: Called after each counted start; None: nothing.
        size: Counted starts per block.
    """
    began = time.perf_counter()
    bounds = ([0, warmup] if warmup > 0 else [0]) + list(range(warmup + size, n, size)) + [n]
    for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
        if lo >= hi:
            continue
        yield list(range(lo, hi))
        if on_sample is not None:
            for _ in range(max(lo, warmup), hi):
                on_sample()
        if max_seconds is not None and time.perf_counter() - began > max_seconds:
            return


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
