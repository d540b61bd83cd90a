"""One progress line per run of a study, on stderr (or any stream; None: silent)."""
from __future__ import annotations


def progress(log, line: str) -> None:
    """Write ``study: line`` to ``log`` and flush, unless ``log`` is None."""
    if log is not None:
        print(f"study: {line}", file=log, flush=True)
