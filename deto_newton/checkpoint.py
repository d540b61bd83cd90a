"""Optimisation checkpoints: the state after each finished step, written atomically."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .output import write_design_npz


@dataclass
class OptimizationState:
    """What the loop needs to continue exactly where it stopped."""

    step: int  # number of finished steps
    chi: np.ndarray  # design to analyse next
    displacements: np.ndarray | None  # (2N,) last equilibrium, the warm start of the next step
    history: list  # one dict per finished step
    path_states: np.ndarray | None = None  # (levels, 2N) last equilibrium's quasi-static path, the next warm path
    analysed_chi: np.ndarray | None = None  # the last analysed design ...
    s_hat: np.ndarray | None = None  # ... and its filtered sensitivities: where a retreat updates from
    move_scale: np.ndarray | None = None  # (N,) each particle's move limit in the last update, / the step's
    kept: np.ndarray | None = None  # (N,) the last update per particle: +1 kept its direction, -1 turned back, 0 either zero


OPTIONAL_ARRAYS = ("path_states", "analysed_chi", "s_hat", "move_scale", "kept")  # saved when set, None when absent from the file


def save_checkpoint(path: Path, state: OptimizationState, fingerprint: str) -> None:
    arrays = {"step": np.array(state.step), "chi": state.chi, "history": np.array(json.dumps(state.history)),
              "fingerprint": np.array(fingerprint)}
    if state.displacements is not None:
        arrays["displacements"] = state.displacements
    for name in OPTIONAL_ARRAYS:
        if getattr(state, name) is not None:
            arrays[name] = getattr(state, name)
    write_design_npz(path, compressed=False, **arrays)


def load_checkpoint(path: Path, fingerprint: str) -> OptimizationState:
    """The saved state; ValueError when it belongs to another scene or set of options."""
    with np.load(path) as data:
        saved = str(data["fingerprint"])
        if saved != fingerprint:
            raise ValueError(
                f"checkpoint {path} was written by a different scene or options; "
                "remove it or run without --resume"
            )
        return OptimizationState(
            step=int(data["step"]), chi=data["chi"].copy(),
            displacements=data["displacements"].copy() if "displacements" in data else None,
            history=json.loads(str(data["history"])),
            **{name: data[name].copy() for name in OPTIONAL_ARRAYS if name in data},
        )
