"""Which fill-reducing ordering CHOLMOD should use, measured (issue 13).

For three_support_top (χ = 0.3, the weak tangent at rest: k0 on every bond) at each size and
each ordering: the symbolic analysis time, one numeric supernodal factorisation (median of
``--repeats``), nnz of the factor L and the peak resident memory of a child process that does
only that (so one ordering's memory does not hide another's). Ratios are against CHOLMOD's
"default" (it tries AMD and, when METIS is compiled in and the fill is poor, METIS, keeping the
better) measured in the same run.

With ``--modes supernodal simplicial`` each ordering is also measured with CHOLMOD's simplicial
factorisation (LDLᵀ, what solvers.linalg.Cholmod(mode="simplicial") runs), against the
supernodal default in the same run.

Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_ordering.py [--sizes 90x30 300x100 ...]
     [--orderings default amd metis nesdis] [--modes supernodal simplicial] [--repeats 3]
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import resource
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from _cases import three_support_top_problem  # noqa: E402

SIZES = ["90x30", "300x100", "520x173", "900x300", "1732x577"]
ORDERINGS = ["default", "amd", "metis", "nesdis"]


def measure(size: str, ordering: str, mode: str, repeats: int, queue) -> None:
    """In a child process: one ordering and factorisation mode at one size; puts a dict on ``queue``."""
    from solvers import assembly
    from solvers.linalg import load_cholmod
    from solvers.newton.model import Model

    cholmod = load_cholmod()

    nelx, nely = (int(v) for v in size.split("x"))
    problem, _ = three_support_top_problem(nelx=nelx, nely=nely, material="weak", chi=0.3)
    assembler = assembly.TangentAssembler(problem.bonds, problem.n_particles, problem.free_dofs)
    model = Model(problem, assembler, "lower")
    matrix = model.tangent(model.point(np.zeros(problem.n_dofs)), 0.0)[0]
    t0 = time.perf_counter()
    factor = cholmod.analyze(matrix, mode=mode, ordering_method=ordering)
    analysis = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        factor.cholesky_inplace(matrix)
        times.append(time.perf_counter() - t0)
    nnz_l = int(factor.L().nnz)
    queue.put({"size": size, "particles": problem.n_particles, "ordering": ordering, "mode": mode,
               "analysis_s": analysis,
               "factorisation_s": float(np.median(times)), "nnz_L": nnz_l,
               "peak_rss_GiB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20})


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", nargs="+", default=SIZES)
    parser.add_argument("--orderings", nargs="+", default=ORDERINGS)
    parser.add_argument("--modes", nargs="+", default=["supernodal"], choices=("supernodal", "simplicial"))
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    context = mp.get_context("spawn")
    print(f"{'size':>9} {'particles':>9} {'ordering':>8} {'mode':>10} {'analysis s':>10} {'factor s':>9} {'nnz(L)':>11} "
          f"{'peak GiB':>8} {'factor / default':>16} {'nnz / default':>13}")
    for size in args.sizes:
        rows = []
        for ordering in args.orderings:
            for mode in args.modes:
                queue = context.Queue()
                child = context.Process(target=measure, args=(size, ordering, mode, args.repeats, queue))
                child.start()
                row = queue.get()
                child.join()
                rows.append(row)
        base = next((r for r in rows if r["ordering"] == "default" and r["mode"] == "supernodal"), rows[0])
        for r in rows:
            print(f"{r['size']:>9} {r['particles']:>9} {r['ordering']:>8} {r['mode']:>10} {r['analysis_s']:>10.3f} "
                  f"{r['factorisation_s']:>9.3f} {r['nnz_L']:>11,} {r['peak_rss_GiB']:>8.2f} "
                  f"{r['factorisation_s'] / base['factorisation_s']:>16.2f} {r['nnz_L'] / base['nnz_L']:>13.2f}",
                  flush=True)
    print(json.dumps({"orderings": args.orderings, "modes": args.modes, "sizes": args.sizes}))


if __name__ == "__main__":
    main()
