"""The paper's ten optimisation runs (issue 10, "The paper's own cases fail today"), default settings.

Run: OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_paper_runs.py
     [--out DIR] [--only CASE:MATERIAL ...] [--max-steps N] [--protocol path|continuation] [--cold | --warm]
     [--set NAME=VALUE ...]

Each run uses its case file's optimization.warm_path (since e8b3d21 false for three_support_settlement
and doubly_fixed_beam) unless ``--cold`` (false: every OC step's design loaded from rest on its
own quasi-static path) or ``--warm`` (true) says otherwise; runs from rest have folders and table rows
marked "cold". ``--set NAME=VALUE`` (repeatable, a Python
literal) overrides a scene key for every run, e.g. ``--set solver.newton.nudge_true_tangent=True``; give
such runs their own ``--out`` (the table keys rows by their settings, the folders do not).

Each run checkpoints into DIR/CASE-MATERIAL[-PROTOCOL]/checkpoint.npz after every step, so an
interrupted benchmark resumes where it stopped; each finished run's row is written (atomically)
to DIR/table.csv and a run already in it (same protocol and step cap) is skipped — delete the row
or the folder to redo it. Prints one row per run and a markdown table at the end.
"""
import argparse
import time
from pathlib import Path

import numpy as np

import deto_newton as dn
from deto_newton.output import read_history_csv, write_history_csv
from _cases import literal_assignments

RUNS = [("three_support_top", m) for m in ("lin", "weak")] + [
    (case, m) for case in ("three_support_settlement", "doubly_fixed_beam") for m in ("lin", "weak", "weak_c", "weak_t")]
HEADER = ("case", "material", "protocol", "steps", "reason", "U (kN·mm)", "last step's U_tot", "reaction (kN)",
          "λ reached", "stable", "snaps", "non-pure steps", "retreats", "wall (s)", "slowest step (#, s, it)")


def scene_of(case: str, material: str, overrides: dict, warm_path: bool | None) -> dn.Scene:
    """The run's scene: the case with ``overrides``, and ``warm_path`` (--warm / --cold) over both
    where given (None: the case file's, or --set's)."""
    scene = dn.load_case(case, material=material, **overrides)
    return scene if warm_path is None else scene.with_overrides(warm_path=warm_path)


def run(scene: dn.Scene, case: str, material: str, out: Path, max_steps: int | None, protocol: str | None) -> dict:
    cold = not scene.optimization.warm_path
    folder = out / "-".join([case, material] + ([protocol] if protocol else []) + (["cold"] if cold else []))
    folder.mkdir(parents=True, exist_ok=True)
    options = {"protocol": protocol} if protocol else {}
    checkpoint = folder / "checkpoint.npz"
    done_before = int(np.load(checkpoint)["step"]) if checkpoint.exists() else 0
    t0 = time.perf_counter()
    opt = dn.optimize(scene, checkpoint=checkpoint, resume=True, progress=False, max_steps=max_steps, **options)
    called = time.perf_counter() - t0
    history, eq = opt.history, opt.equilibrium
    loop_s = sum(r["seconds"] for r in history)  # persists across resumes (checkpointed)
    new_s = sum(r["seconds"] for r in history[done_before:])
    slowest = max(history, key=lambda r: r["seconds"]) if history else None
    pure = opt.stats["protocol"]
    return {
        "case": case, "material": material, "protocol": pure + (" (cold)" if cold else ""), "steps": len(history), "reason": opt.reason,
        "U": eq.energy if eq is not None else None, "reaction": eq.reaction if eq is not None else None,
        "last_step_U": history[-1]["energy"] if history else None,  # the state the last sensitivities came from
        "load_factor": float(eq.stats.get("load_factor", 1.0 if eq.converged else 0.0)) if eq is not None else None,
        "stable": eq.stable if eq is not None else None,
        "snaps": sum(int(r.get("snaps") or 0) for r in history),
        "impure_steps": sum(r.get("protocol") not in (pure, "linear") for r in history),
        "retreats": sum(int(r.get("retreats") or 0) for r in history),  # updates redone with half the move
        "wall_s": loop_s + max(called - new_s, 0.0),  # all steps (any session) + this call's overhead and final analysis
        "slowest_step": slowest["step"] if slowest else None, "slowest_s": slowest["seconds"] if slowest else None,
        "slowest_iterations": slowest["iterations"] if slowest else None,
        "max_steps_cap": max_steps if max_steps is not None else scene.optimization.max_steps,
    }


def cells(row: dict) -> list[str]:
    def f(v, fmt):
        return "–" if v is None or v == "" else format(v, fmt)
    slow = "–" if row["slowest_step"] in (None, "") else \
        f"{row['slowest_step']}, {row['slowest_s']:.1f}, {row['slowest_iterations']}"
    reason = row["reason"] + (f" at step {row['steps'] + 1}" if row["reason"] == "equilibrium-failed" else "")
    return [row["case"], row["material"], row["protocol"], str(row["steps"]), reason, f(row["U"], ".6g"),
            f(row.get("last_step_U"), ".6g"),  # rows written before the column existed have none
            f(row["reaction"], ".5g"), f(row["load_factor"], ".4g"), str(row["stable"]), str(row["snaps"]),
            str(row["impure_steps"]), str(row.get("retreats", "–")), f(row["wall_s"], ".1f"), slow]


def _key(row: dict) -> tuple:
    """A table row's run: case, material, protocol option, step cap, cold (rows written before
    --cold existed are warm), settings (--set; none before it existed)."""
    return (row["case"], row["material"], row.get("protocol_option"), row["max_steps_cap"], bool(row.get("cold")),
            row.get("settings") or "")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("/tmp/paper_runs/out"))
    parser.add_argument("--only", action="append", metavar="CASE:MATERIAL", help="repeatable; default: all ten runs")
    parser.add_argument("--max-steps", type=int)
    parser.add_argument("--protocol", choices=("path", "continuation"))
    chosen = parser.add_mutually_exclusive_group()
    chosen.add_argument("--cold", action="store_true", help="optimization.warm_path = false for every run")
    chosen.add_argument("--warm", action="store_true", help="optimization.warm_path = true for every run")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="a scene override for every run (a Python literal), repeatable")
    args = parser.parse_args()
    overrides = literal_assignments(args.set)
    settings = "; ".join(f"{name}={value!r}" for name, value in sorted(overrides.items()))
    runs = [tuple(s.split(":", 1)) for s in args.only] if args.only else RUNS
    forced = False if args.cold else (True if args.warm else None)
    scenes = {(case, material): scene_of(case, material, overrides, forced) for case, material in runs}
    cold = {run_id: not scene.optimization.warm_path for run_id, scene in scenes.items()}
    args.out.mkdir(parents=True, exist_ok=True)
    table_path = args.out / "table.csv"
    table = read_history_csv(table_path) if table_path.exists() else []
    print(f"deto_newton from {Path(dn.__file__).parent}")
    for case, material in runs:
        cap = args.max_steps if args.max_steps is not None else dn.load_case(case, material=material).optimization.max_steps
        key = (case, material, args.protocol, cap, cold[case, material], settings)
        done = [r for r in table if _key(r) == key]
        if done:
            row = done[-1]
        else:
            row = {**run(scenes[case, material], case, material, args.out, args.max_steps, args.protocol),
                   "protocol_option": args.protocol, "cold": cold[case, material], "settings": settings}
            table = [r for r in table if _key(r) != key]
            table.append(row)
            write_history_csv(table_path, table)
        print(" | ".join(cells(row)), flush=True)
    print("\n| " + " | ".join(HEADER) + " |\n|" + "---|" * len(HEADER))
    for case, material in runs:
        for row in table:
            run_case, run_material, protocol, _, run_cold, run_settings = _key(row)  # every step cap
            if (run_case, run_material, protocol, run_cold, run_settings) == (case, material, args.protocol,
                                                                               cold[case, material], settings):
                print("| " + " | ".join(cells(row)) + " |")


if __name__ == "__main__":
    main()
