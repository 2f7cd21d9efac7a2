"""Wall time per phase of a training iteration, for the breakdown in metrics.jsonl.

    times = PhaseTimes()
    with times.active():                # this thread's phases now go to `times`
        with phase("ppo/epochs"):       # anywhere below, e.g. in the discriminators
            ...
    times.pop()  # {"perf/time/ppo/epochs_s": seconds, ...} summed since the last pop

``phase`` records into the PhaseTimes active in the calling thread, and costs two clock reads
where none is active (evaluation, tests). Phases nest: an inner phase's time is also in its
outer phase's, so the breakdown's rows are not meant to add up across levels (the names say
the level: ``collect/policy`` is part of ``collect``).
"""

from __future__ import annotations

import threading
import time
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager

_local = threading.local()


class PhaseTimes:
    """Seconds per phase name, summed until :meth:`pop`."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)

    def add(self, name: str, seconds: float) -> None:
        self.seconds[name] += seconds

    @contextmanager
    def active(self) -> Iterator[PhaseTimes]:
        """Make this the calling thread's recorder for :func:`phase` within the block."""
        before = getattr(_local, "times", None)
        _local.times = self
        try:
            yield self
        finally:
            _local.times = before

    def pop(self, prefix: str = "perf/time/") -> dict[str, float]:
        """The sums as metrics (``<prefix><name>_s``), then reset to zero."""
        out = {f"{prefix}{name}_s": s for name, s in self.seconds.items()}
        self.seconds.clear()
        return out

    def merge(self, other: PhaseTimes) -> None:
        """Add another recorder's sums (a background thread's) into this one."""
        for name, s in other.seconds.items():
            self.seconds[name] += s


@contextmanager
def phase(name: str) -> Iterator[None]:
    """Time the block into the calling thread's active PhaseTimes (if any)."""
    t = time.perf_counter()
    try:
        yield
    finally:
        times = getattr(_local, "times", None)
        if times is not None:
            times.add(name, time.perf_counter() - t)
