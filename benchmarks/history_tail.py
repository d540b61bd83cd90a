"""How an OC run ended, from its checkpoint's history: the ranges over its last steps of U_tot,
max change and held particles, the snaps per step, the steps from which its limits adapted
and its sensitivities were averaged, and those at which the stagnation rule halved its move
limit (history column ``move_cap``; the README's tables of the runs that do not converge); and
from its last design: how many particles are grey (0.1 < χ < 0.9), how many the last update
moves by 0.05 or more, and of those it moves by 0.005 or more how many turn back against the
update before (the checkpoint's ``kept``: a cycle turns particles back, a creep does not).

Run: .venv/bin/python benchmarks/history_tail.py CHECKPOINT [CHECKPOINT ...] [--last 30]
"""
import argparse
import json

import numpy as np


def first_step(history: list[dict], column: str):
    """The first step whose ``column`` is set (non-zero / true), or None."""
    return next((r["step"] for r in history if r.get(column)), None)


def halvings(history: list[dict]) -> list[int]:
    """The steps whose update used a smaller ``move_cap`` than the step before (optimize._move_cap)."""
    return [now["step"] for before, now in zip(history, history[1:])
            if now.get("move_cap") is not None and before.get("move_cap") is not None
            and now["move_cap"] < before["move_cap"]]


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoints", nargs="+")
    parser.add_argument("--last", type=int, default=30, help="how many of the last steps the ranges cover")
    args = parser.parse_args()
    for path in args.checkpoints:
        data = np.load(path)
        history = json.loads(str(data["history"]))
        chi = data["chi"]
        change = np.abs(chi - data["analysed_chi"]) if "analysed_chi" in data else np.zeros(chi.shape)
        moved, moving = change >= 0.05, change >= 0.005
        turned = moving & (data["kept"] < 0) if "kept" in data and data["kept"].shape == chi.shape else None
        tail = history[-args.last:]

        def span(column, fmt):
            values = [r.get(column) or 0 for r in tail]
            return f"{fmt.format(min(values))}–{fmt.format(max(values))}"

        print(f"{path}: {len(history)} steps; limits adapted from step {first_step(history, 'narrowed')}, "
              f"sensitivities averaged from step {first_step(history, 'averaged')}, "
              f"move limit halved at steps {halvings(history) or 'none'}; over the last {len(tail)}: "
              f"U_tot {span('objective', '{:.4g}')} kN·mm, max change {span('max_change', '{:.3f}')}, "
              f"held {span('held', '{:d}')}, snaps {span('snaps', '{:d}')}; last U_tot {history[-1]['objective']:.6g}; "
              f"{np.count_nonzero((chi > 0.1) & (chi < 0.9))} of {chi.size} particles grey, "
              f"{np.count_nonzero(moved)} moved by 0.05 or more (median χ {np.median(chi[moved]) if moved.any() else 0:.2f}); "
              f"{np.count_nonzero(moving)} by 0.005 or more, "
              f"{'?' if turned is None else np.count_nonzero(turned)} of them turned back")


if __name__ == "__main__":
    main()
