"""Timing helpers for bench/dynamics_peers.py: per-call cost of a Python-bound function.

A measurement runs `calls` back-to-back calls for each of many states (the state is set up
outside the timed region) and divides the total time by the number of calls; `repeats` such
measurements give a median. The same loop around a no-op of the same arity gives the Python
call overhead, which the caller subtracts.
"""

from __future__ import annotations

import gc
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Timing:
    """Per-call times in microseconds: median over repeats, and every repeat's mean."""

    median_us: float
    repeats_us: tuple[float, ...]


def time_per_call(
    states: Sequence,
    setup: Callable[[object], Callable[[], object]],
    calls: int,
    repeats: int,
) -> Timing:
    """Mean time of one call, median over `repeats`.

    For each state, `setup(state)` runs untimed and returns the zero-argument callable to time
    (it may prepare data, e.g. run prerequisite stages); that callable then runs `calls` times
    in a row under one timer. Garbage collection is off while timing.
    """
    means = []
    gc_was_on = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeats):
            total_ns = 0
            for state in states:
                fn = setup(state)
                fn()  # warm: first call after a setup may touch cold memory
                t0 = time.perf_counter_ns()
                for _ in range(calls):
                    fn()
                total_ns += time.perf_counter_ns() - t0
            means.append(total_ns / (len(states) * calls) / 1e3)
    finally:
        if gc_was_on:
            gc.enable()
    return Timing(statistics.median(means), tuple(means))
