"""What a Newton solve tells the outside while it runs: iteration records, notes, failures."""
from __future__ import annotations

import sys
from dataclasses import dataclass


@dataclass(frozen=True)
class IterationRecord:
    """What the monitor sees after each Newton iteration."""

    increment: int  # 1-based increment attempt
    iteration: int  # iteration within the increment
    load_factor: float
    relative_residual: float  # max|r_f| / force scale, after the step
    residual_norm: float  # max|r_f|, kN, after the step
    step_norm: float  # largest nodal step actually taken, mm
    line_search: float  # step fraction α of the (capped) Newton step
    tangent: str  # "true", "nudged", "partial", "projected", "shifted" or "chord"
    projection: float  # τ of the tangent (0: true, 1: fully projected)
    energy: float  # Π after the step, kN·mm
    backtracks: int
    ms_assembly: float
    ms_factorisation: float
    ms_solve: float

    def line(self) -> str:
        return (f"newton inc {self.increment:3d} it {self.iteration:3d} lambda {self.load_factor:.4f} "
                f"rres {self.relative_residual:9.3e} step {self.step_norm:9.3e} ls {self.line_search:6.3f} "
                f"{self.tangent:9s} tau {self.projection:7.1e} asm {self.ms_assembly:7.2f} "
                f"fac {self.ms_factorisation:8.2f} sol {self.ms_solve:7.2f} ms")


class Failure(Exception):
    """An increment (or the solve) could not go on; ``reason`` is a result reason code."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail


class Monitor:
    """Callback and one log line per iteration (ASE-style observers)."""

    def __init__(self, callback, log):
        self.callback = callback
        if log is True:
            self.write = lambda line: print(line, file=sys.stdout, flush=True)
        elif callable(log):
            self.write = log
        else:
            self.write = None

    def record(self, record: IterationRecord) -> bool:
        """Log ``record``; True when the callback asks to stop."""
        if self.write is not None:
            self.write(record.line())
        return bool(self.callback(record)) if self.callback is not None else False

    def note(self, text: str):
        if self.write is not None:
            self.write(f"newton: {text}")


def dof_text(dof: dict | None) -> str:
    """'particle 12 (y)' for a solvers.linalg.describe_dof record."""
    if not dof or dof.get("particle") is None:
        return "an unidentified DOF"
    return f"particle {dof['particle']} ({dof['direction']})"
