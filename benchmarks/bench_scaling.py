"""How the cost grows with N (issue 13): one table over lattice sizes, with fitted exponents.

For three_support_top (weak, χ = f = 0.3, the main job's protocol) at each size, in a child
process of its own:

- one numeric CHOLMOD factorisation of the tangent at the first step's state (median of 3) and
  nnz of its factor;
- one analysis with the full-load continuation from rest (certificate included);
- the first two optimisation steps of the main job's loop, each with its sensitivities, filter
  and OC update: step 1 is the uniform design's quasi-static path from rest (every level
  solved and certified), step 2 the first warm-started step (the updated design, its last
  level first from step 1's level states), which is what nearly every later step costs;
- the child's peak resident memory over all of it (Linux VmHWM).

The loop is stopped after step 2, so the final design's own path from rest (which costs about
as much as step 1) is not run. Every time is also given in factorisation-times of its own
size. Exponents b are least-squares slopes of log(value) = a + b·log(N) over all sizes and,
separately, between the two largest (the small sizes snap on the path, the large ones do not).

Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_scaling.py [--sizes 90x30 180x60 ...]
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

SIZES = ["90x30", "180x60", "300x100", "520x173", "900x300", "1732x577"]
STEPS = 2  # step 1: the path from rest; step 2: the first warm-started step
COLUMNS = (  # (key, header, format)
    ("factorisation_s", "fac s", "{:.4f}"),
    ("nnz_L", "nnz(L)", "{:,.0f}"),
    ("continuation_s", "contin. s", "{:.2f}"),
    ("path_s", "step 1 s", "{:.2f}"),
    ("warm_s", "step 2 s", "{:.2f}"),
    ("peak_MiB", "peak MiB", "{:,.0f}"),
)


class _Enough(Exception):
    """Raised from the optimiser's callback once the measured steps are done."""


def measure(size: str, queue) -> None:
    """In a child process: one size's row, put on ``queue``."""
    import deto_newton as dn
    from bench_memory import peak_memory_mib
    from bench_newton import one_factorisation_seconds
    from solvers import assembly
    from solvers.linalg import load_cholmod
    from solvers.newton.model import Model

    cholmod = load_cholmod()

    nelx, nely = (int(v) for v in size.split("x"))
    scene = dn.load_case("three_support_top", material="weak", nelx=nelx, nely=nely)
    steps = []

    def keep(step):
        steps.append(step)
        if len(steps) == STEPS:
            raise _Enough

    try:
        dn.optimize(scene, progress=False, max_steps=STEPS, callback=keep)
    except _Enough:
        pass
    first = steps[0]
    problem = dn.equilibrium_problem(scene, first.chi)
    fac_s = one_factorisation_seconds(problem, first.equilibrium)
    model = Model(problem, assembly.TangentAssembler(problem.bonds, problem.n_particles, problem.free_dofs), "lower")
    matrix = model.tangent(model.point(first.equilibrium.displacements.ravel().copy()), 0.0)[0]
    nnz_l = int(cholmod.cholesky(matrix, mode="supernodal").L().nnz)
    del model, matrix
    continuation = dn.analyze(scene, None, protocol="continuation")
    queue.put({
        "size": size, "particles": problem.n_particles, "factorisation_s": fac_s, "nnz_L": nnz_l,
        "continuation_s": continuation.seconds, "continuation_stable": continuation.stable,
        "path_s": first["seconds"], "path_iterations": first["iterations"], "path_levels": first["levels"],
        "path_factorisations": first["factorisations"], "path_snaps": first["snaps"], "path_stable": first["stable"],
        "warm_s": steps[1]["seconds"], "warm_iterations": steps[1]["iterations"], "warm_levels": steps[1]["levels"],
        "warm_factorisations": steps[1]["factorisations"], "warm_stable": steps[1]["stable"],
        "peak_MiB": peak_memory_mib(),
    })


def slope(n: np.ndarray, values: np.ndarray) -> float:
    """b of the least-squares fit log(values) = a + b·log(n)."""
    return float(np.polyfit(np.log(n), np.log(values), 1)[0])


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", nargs="+", default=SIZES)
    args = parser.parse_args()
    context = mp.get_context("spawn")
    rows = []
    header = f"{'size':>9} {'particles':>10} " + " ".join(f"{h:>12}" for _, h, _ in COLUMNS)
    print("three_support_top, weak, χ = 0.3; steps 1 and 2 of the main job's loop (path protocol)")
    print(header + f" {'fac-times: contin.':>18} {'step 1':>7} {'step 2':>7}", flush=True)
    for size in args.sizes:
        queue = context.Queue()
        child = context.Process(target=measure, args=(size, queue))
        child.start()
        row = queue.get()
        child.join()
        rows.append(row)
        fac = row["factorisation_s"]
        print(f"{row['size']:>9} {row['particles']:>10,} "
              + " ".join(f"{fmt.format(row[key]):>12}" for key, _, fmt in COLUMNS)
              + f" {row['continuation_s'] / fac:>18.1f} {row['path_s'] / fac:>7.1f} {row['warm_s'] / fac:>7.1f}",
              flush=True)
        print(f"{'':>21}step 1: {row['path_levels']} levels, {row['path_iterations']} iterations, "
              f"{row['path_factorisations']} factorisations, {row['path_snaps']} snaps, stable {row['path_stable']}; "
              f"step 2: {row['warm_levels']} level(s), {row['warm_iterations']} iterations, "
              f"{row['warm_factorisations']} factorisations, stable {row['warm_stable']}; "
              f"continuation stable {row['continuation_stable']}", flush=True)
    if len(rows) >= 2:
        n = np.array([r["particles"] for r in rows], dtype=float)
        print("\nfitted exponents b (value ∝ N^b): over all sizes / between the two largest")
        for key, name, _ in COLUMNS:
            values = np.array([r[key] for r in rows], dtype=float)
            print(f"  {name:<10} {slope(n, values):5.2f} / {slope(n[-2:], values[-2:]):5.2f}")


if __name__ == "__main__":
    main()
