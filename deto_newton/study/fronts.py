"""Pareto fronts of error against time, and the time each solver needs to reach an accuracy."""
from __future__ import annotations

import math

ERRORS = {  # CSV column -> what it measures
    "energy_error": "relative error in U against the quasi-static reference",
    "own_energy_error": "relative error in U against the exact equilibrium of the run's own branch",
}


def _finite(row: dict, key: str) -> bool:
    value = row.get(key)
    return value is not None and math.isfinite(value)


def pareto_front(rows: list[dict], error: str) -> list[dict]:
    """The runs no other run beats in both time and ``error``, fastest first."""
    front, best = [], math.inf
    for row in sorted((r for r in rows if _finite(r, error)), key=lambda r: (r["seconds"], r[error])):
        if row[error] < best:
            front.append(row)
            best = row[error]
    return front


def time_to_reach(rows: list[dict], error: str, level: float) -> float | None:
    """The shortest wall time of a converged run with ``error`` <= ``level`` (None: no run did)."""
    times = [r["seconds"] for r in rows if r["converged"] and _finite(r, error) and r[error] <= level]
    return min(times) if times else None


def times_to_reach(rows: list[dict], error: str, levels, baseline: str = "newton") -> list[dict]:
    """Per accuracy level, each solver's time to reach it (``baseline`` first; None: not reached)."""
    solvers = sorted({r["solver"] for r in rows}, key=lambda s: (s != baseline, s))
    return [{"level": level, "times": {s: time_to_reach([r for r in rows if r["solver"] == s], error, level)
                                       for s in solvers}} for level in levels]


def reaches_before(rows: list[dict], error: str, fast_level: float, slow_level: float,
                   baseline: str = "newton") -> bool:
    """True when ``baseline`` reaches ``fast_level`` sooner than any other solver reaches ``slow_level``."""
    base = time_to_reach([r for r in rows if r["solver"] == baseline], error, fast_level)
    if base is None:
        return False
    others = [time_to_reach([r for r in rows if r["solver"] == s], error, slow_level)
              for s in {r["solver"] for r in rows} - {baseline}]
    return all(t is None or base < t for t in others)
