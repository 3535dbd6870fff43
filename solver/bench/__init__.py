"""``cstr bench``: the thesis' evaluation tables (Chapter 4) measured beside the peers.

The suites live in their own modules and are imported when they run
(:mod:`cstr.solver.bench.runner`); the published figures are in
:mod:`cstr.solver.bench.thesis`, the scenario builders shared with
``benchmarks/`` in :mod:`cstr.solver.bench.scenarios`.
"""

__all__: list[str] = []
