"""A larger budget for a warm path's last-level attempt: does it reach the state the step's whole path does?

Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/warm_final_budget.py CASE MATERIAL
     [--steps 40] [--budget 400] [--nelx N --nely N]

Optimises CASE under MATERIAL for ``--steps`` OC steps with the default solver. For every step
after the first that solved its whole path (its warm last level ran out of
``warm_final_iterations``), the same design is analysed again from the previous step's level
states with ``warm_final_iterations = --budget``, and prints both states' U, the iterations, and
the largest κ-weighted change of a bond's elongation (mm) between the warm start, the whole
path's state and the larger budget's (quasistatic._jumped's measure).
"""
import argparse
import time

import numpy as np

import deto_newton as dn
from deto_newton.analysis import analyze_problem
from deto_newton.scene import equilibrium_problem
from solvers.bonds import bond_state
from _cases import lattice_size


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("case")
    parser.add_argument("material")
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--budget", type=int, default=400)
    parser.add_argument("--nelx", type=int)
    parser.add_argument("--nely", type=int)
    args = parser.parse_args()
    scene = dn.load_case(args.case, material=args.material, **lattice_size(args.nelx, args.nely))
    steps = []
    started = time.perf_counter()
    dn.optimize(scene, progress=False, max_steps=args.steps, callback=steps.append)
    whole = [k for k in range(1, len(steps)) if int(steps[k]["levels"]) > 1]
    print(f"{args.case} {args.material}: {len(steps)} OC steps in {time.perf_counter() - started:.0f} s; "
          f"steps after the first that solved their whole path: {[k + 1 for k in whole]}", flush=True)
    for k in whole:
        step, warm = steps[k], steps[k - 1].equilibrium.stats["path_states"]
        if warm is None or not np.isfinite(warm[-1]).all():
            continue
        problem = equilibrium_problem(scene, step.chi)
        started = time.perf_counter()
        larger = analyze_problem(problem, scene, warm_path=warm, estimate_eigenvalue=False, fallback=None,
                                 warm_final_iterations=args.budget)
        seconds = time.perf_counter() - started
        weights = problem.kappa / problem.kappa.max()
        moved = lambda a, b: float(np.max(weights * np.abs(a - b)))
        start = bond_state(problem, warm[-1]).delta
        alone = larger.stats.get("warm_start") == "path, last level only"
        print(f"step {k + 1}: whole path U {step.equilibrium.energy:.6f} kN·mm, {step.equilibrium.iterations} "
              f"iterations, {len(step.equilibrium.events)} snaps | budget {args.budget}: "
              f"{'last level alone' if alone else larger.stats.get('warm_start')}, U {larger.energy:.6f}, "
              f"{larger.iterations} iterations, {seconds:.1f} s | weighted move from the warm start: whole path "
              f"{moved(step.equilibrium.elongations, start):.3e}, budget {moved(larger.elongations, start):.3e}; "
              f"between them {moved(larger.elongations, step.equilibrium.elongations):.3e} mm", flush=True)


if __name__ == "__main__":
    main()
