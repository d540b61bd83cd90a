"""What a long analysis tells the user while it runs: a line every HEARTBEAT_SECONDS of wall time
with its load factor, the solver's iterations (or steps) so far and its residual, written from the
solver's callback. A whole quasi-static path at 10⁵ particles takes minutes (docs/scale.md); the
optimiser's per-step line comes only at its end."""
from __future__ import annotations

import time
from typing import Callable

HEARTBEAT_SECONDS = 15.0  # wall time between two lines of one analysis


class Heartbeat:
    """A solver callback (Newton's IterationRecord, damped dynamics' Progress) that writes one line
    through ``write`` each time ``every_s`` seconds have passed since the analysis began or since
    its last line (default HEARTBEAT_SECONDS). It never asks the solver to stop."""

    def __init__(self, write: Callable[[str], None], label: str, every_s: float | None = None,
                 clock: Callable[[], float] = time.perf_counter):
        self.write = write
        self.label = label
        self.every_s = float(HEARTBEAT_SECONDS if every_s is None else every_s)
        self.clock = clock
        self.started = self.last = clock()
        self.calls = 0  # records seen: Newton iterations, or blocks of damped-dynamics steps

    def __call__(self, record) -> bool:
        self.calls += 1
        now = self.clock()
        if now - self.last >= self.every_s:
            self.last = now
            self.write(f"{self.label}: {now - self.started:.0f} s in, {describe(record, self.calls)}")
        return False


def describe(record, calls: int) -> str:
    """'λ 0.7375, Newton iteration 412, relative residual 1.2e-03' from Newton's record (``calls``
    is the analysis's iteration count so far), or the same from damped dynamics' progress."""
    if hasattr(record, "relative_residual"):
        return (f"λ {record.load_factor:.4f}, Newton iteration {calls}, "
                f"relative residual {record.relative_residual:.1e}")
    return f"λ {record.load_factor:.4f}, {record.solver} step {record.step}, max |F| {record.max_force:.2e} kN"
