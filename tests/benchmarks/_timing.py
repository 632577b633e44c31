"""Timing for the benchmark scripts: run a callable N times, keep the wall-clock times.

    from _timing import time_runs
    timing = time_runs(lambda: work(), repeats=5)
    print(f"work  {timing}")              # median 12.3 ms [min 11.9, max 13.0] over 5 runs
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass


@dataclass(frozen=True)
class Timing:
    """Wall-clock seconds of each run (``times_s``), with their median, min and max."""

    times_s: tuple[float, ...]

    @property
    def median_s(self) -> float:
        return statistics.median(self.times_s)

    @property
    def min_s(self) -> float:
        return min(self.times_s)

    @property
    def max_s(self) -> float:
        return max(self.times_s)

    def __str__(self) -> str:
        return (f"median {self.median_s * 1e3:8.1f} ms [min {self.min_s * 1e3:.1f}, "
                f"max {self.max_s * 1e3:.1f}] over {len(self.times_s)} runs")


def time_runs(fn, repeats: int, setup=None) -> Timing:
    """Call ``fn()`` ``repeats`` times (``fn(setup())`` when ``setup`` is given: its time is not
    counted, e.g. a fresh copy of the input per run) and return the wall-clock times."""
    times = []
    for _ in range(int(repeats)):
        args = () if setup is None else (setup(),)
        started = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - started)
    return Timing(tuple(times))
