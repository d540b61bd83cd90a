"""Seconds per optimisation step and total time of the main job (three_support_top, weak, Newton),
and every step's cost in times of one CHOLMOD factorisation of the same lattice, measured in the
same run.

Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_optimize.py [--case three_support_top]
     [--material weak] [--nelx N --nely N] [--max-steps N] [--no-warm-start] [--protocol path|continuation]
     [--per-step] [--progress] [--set NAME=VALUE ...]

``--set`` (repeatable, a Python literal) overrides a scene key, e.g. ``--set optimization.warm_path=True``
for doubly_fixed_beam with the main job's warm-started steps (its case file loads every design from rest).

Steps are grouped by how many of the path's load levels they solved: 1 where the warm last level
was certified stable (solver.newton.warm_final_first), all of them otherwise (the first step,
loaded from rest, and a step whose last level alone failed or was unstable). The final analysis
is the final design's own path from rest.
"""
import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import deto_newton as dn  # noqa: E402
from _cases import lattice_size, literal_assignments  # noqa: E402
from bench_newton import one_factorisation_seconds  # noqa: E402
from deto_newton.scene import equilibrium_problem  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--case", default="three_support_top")
    parser.add_argument("--material", default="weak")
    parser.add_argument("--nelx", type=int)
    parser.add_argument("--nely", type=int)
    parser.add_argument("--max-steps", type=int)
    parser.add_argument("--no-warm-start", action="store_true")
    parser.add_argument("--protocol", choices=("path", "continuation"), help="Newton's protocol (default: path)")
    parser.add_argument("--per-step", action="store_true", help="also print every step's row")
    parser.add_argument("--progress", action="store_true", help="the optimiser's line per step while it runs")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="a scene override (a Python literal), repeatable")
    args = parser.parse_args()
    options = {"protocol": args.protocol} if args.protocol else {}
    sizes = lattice_size(args.nelx, args.nely)
    scene = dn.load_case(args.case, material=args.material, **sizes, **literal_assignments(args.set))
    t0 = time.perf_counter()
    opt = dn.optimize(scene, progress=args.progress, max_steps=args.max_steps, warm_start=not args.no_warm_start, **options)
    total = time.perf_counter() - t0
    history = opt.history
    step_s = np.array([r["seconds"] for r in history])
    eq = opt.equilibrium
    fac_s = one_factorisation_seconds(equilibrium_problem(scene, opt.chi), eq)
    print(f"{scene.name}, {args.material}, {scene.lattice.n_particles} particles, protocol {opt.stats['protocol']}, "
          f"warm start {'off' if args.no_warm_start else 'on'}, OC steps warm-started on the previous design's "
          f"path levels: {bool(opt.stats.get('warm_path'))}")
    print(f"  stopped: {opt.reason} after {len(history)} steps; final U_tot = {eq.energy:.6e} kN·mm, reaction "
          f"{eq.reaction:.4f} kN, stable {eq.stable}, {len(eq.events)} snap(s) on its path; "
          f"{sum(r['snaps'] for r in history)} snaps over all steps")
    final_s = total - float(np.sum(step_s))
    print(f"  total {total:.1f} s: OC steps {np.sum(step_s):.1f} s, the final design's analysis and the rest "
          f"{final_s:.1f} s; one factorisation {fac_s:.4f} s (the final state's tangent, median of 3)")
    print(f"  per step: mean {np.mean(step_s):.3f} s = {np.mean(step_s) / fac_s:.1f} factorisation-times, "
          f"median {np.median(step_s):.3f} s; the final analysis {final_s / fac_s:.0f} factorisation-times")
    levels = np.array([r.get("levels", 0) for r in history])
    for label, mask in (("the last level alone", levels == 1), ("every level", levels > 1),
                        ("continuation (no levels)", levels == 0)):
        if np.any(mask):
            print(f"  {int(np.sum(mask)):4d} steps solving {label}: mean {np.mean(step_s[mask]):.3f} s "
                  f"= {np.mean(step_s[mask]) / fac_s:.1f} factorisation-times, "
                  f"{np.mean([history[i]['iterations'] for i in np.flatnonzero(mask)]):.0f} Newton iterations")
    if args.per_step:
        print(f"  {'step':>4} {'s':>8} {'fac-times':>9} {'levels':>6} {'iterations':>10} {'factorisations':>14} {'snaps':>5}")
        for r, seconds in zip(history, step_s):
            print(f"  {r['step']:4d} {seconds:8.2f} {seconds / fac_s:9.1f} {r.get('levels', 0):6d} {r['iterations']:10d} "
                  f"{r['factorisations']:14d} {r['snaps']:5d}")
    k = int(np.argmax(step_s))
    slowest = history[k]
    why = "its design loaded from rest" if k == 0 else (
        "every level solved" if levels[k] > 1 else "the last level alone")
    print(f"  slowest step {k + 1}: {step_s[k]:.2f} s = {step_s[k] / fac_s:.0f} factorisation-times, {why}: "
          f"{slowest['iterations']} iterations, {slowest['factorisations']} factorisations, {slowest['snaps']} snaps")


if __name__ == "__main__":
    main()
