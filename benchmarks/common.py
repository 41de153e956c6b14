"""What every benchmark shares: percentiles, resident memory, and the one JSON line
each prints (floats rounded to two decimals)."""

from __future__ import annotations

import json
import os
import resource
import statistics
import sys
from pathlib import Path


def percentile(values: list[float], q: float) -> float:
    """The ``q``-th percentile (1..99) of ``values``, by the inclusive method."""
    return statistics.quantiles(values, n=100, method="inclusive")[int(q) - 1]


def resident_bytes() -> int:
    """The process's resident memory now (Linux), else its peak so far."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return peak if sys.platform == "darwin" else peak * 1024


def round_floats(value: object) -> object:
    if isinstance(value, float):
        return round(value, 2)
    if isinstance(value, dict):
        return {k: round_floats(v) for k, v in value.items()}
    return value


def emit(report: dict[str, object]) -> None:
    """Print ``report`` as the benchmark's one JSON line."""
    print(json.dumps(round_floats(report)))
