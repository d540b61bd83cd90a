"""The stored results of `deto paper --quick` that tests/test_paper.py compares against.

Regenerate (after a change that is meant to move them, saying so in the commit):

    .venv/bin/deto paper --quick --out runs/paper-quick
    .venv/bin/python tests/paper_reference.py runs/paper-quick

which writes tests/data/paper_quick.npz: every optimisation's final design χ, U_tot and
reaction, and every evaluation's force–displacement curve.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from deto_newton.output import read_design_npz, read_json
from deto_newton.paper import PLANS, paper_tasks

STORED = Path(__file__).parent / "data" / "paper_quick.npz"


def snapshot(root: Path) -> dict[str, np.ndarray]:
    """{TASK/quantity: array} of a finished quick paper sweep in ``root``."""
    arrays = {}
    for task in paper_tasks(PLANS["quick"]):
        folder = Path(root) / task.name
        if task.kind == "optimize":
            arrays[f"{task.name}/chi"] = read_design_npz(folder / "design.npz")["chi"]
            final = read_json(folder / "summary.json")["final"]
            arrays[f"{task.name}/energy_reaction"] = np.array([final["energy_kN_mm"], final["reaction_kN"]])
        else:
            curve = read_json(folder / "evaluation.json")["curve"]
            arrays[f"{task.name}/curve"] = np.array([curve["displacement_mm"], curve["reaction_kN"]])
    return arrays


if __name__ == "__main__":
    np.savez_compressed(STORED, **snapshot(Path(sys.argv[1])))
    print(f"wrote {STORED}")
