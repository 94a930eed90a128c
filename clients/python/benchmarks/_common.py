"""Shared by the benchmarks: the scenarios, a cheap centre-line follower, percentiles, tables."""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
SCENARIOS = HERE.parent / "tests" / "scenarios"
STEER = math.pi / 6

sys.path.insert(0, str(HERE.parent))  # run from a checkout without installing


def follow_state(track, me) -> tuple[float, float]:
    """Centre-line follower from a car's state: steer against the offset and heading error."""
    p = track.project(me.px, me.py)
    err = (me.phi - p.heading + math.pi) % (2 * math.pi) - math.pi
    delta = -0.8 * p.offset - 1.2 * err
    return 0.3, max(-STEER, min(STEER, delta))


def percentile(xs, q: float) -> float:
    xs = sorted(xs)
    if not xs:
        return float("nan")
    k = (len(xs) - 1) * q / 100.0
    lo, hi = math.floor(k), math.ceil(k)
    return xs[lo] + (xs[hi] - xs[lo]) * (k - lo)


def table(headers, rows) -> str:
    cells = [[str(h) for h in headers]] + [[f"{c:.3g}" if isinstance(c, float) else str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    line = lambda r: "| " + " | ".join(c.rjust(w) for c, w in zip(r, widths)) + " |"  # noqa: E731
    return "\n".join([line(cells[0]), "|" + "|".join("-" * (w + 2) for w in widths) + "|"] + [line(r) for r in cells[1:]])


def machine() -> str:
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return f"{os.cpu_count()} cores, load average {load:.2f} at the start"
