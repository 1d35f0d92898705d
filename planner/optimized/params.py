"""Tuning of the optimized planner: the ``[optimized]`` section, defined with the others in
:mod:`planner.params` (defaults: the values that won on ``benchmarks/optimized_bench.py``)."""

from planner.params import OptimizedParams

__all__ = ["OptimizedParams"]
