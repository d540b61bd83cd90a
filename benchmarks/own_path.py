"""A checkpoint's design loaded from rest on its own quasi-static path, against the state the
optimiser's warm path gave it (issue 10, "Which equilibrium"; issue 12, branch-jumping objective).

Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/own_path.py CHECKPOINT CASE MATERIAL [--design analysed|next]

CHECKPOINT is a ``checkpoint.npz`` written by ``deto run`` or ``bench_paper_runs.py``.
``--design analysed`` (default) takes the last analysed design and prints the U_tot its step
recorded next to its own path's; ``--design next`` takes the design to analyse next (for a
finished run: the final design). Default solver settings, the FIRE fallback included; prints the
reason, the load factor reached, U, stability, snaps, iterations and the fallback's record.
"""
import argparse
import json
import time

import numpy as np

import deto_newton as dn
from deto_newton.analysis import analyze_problem
from deto_newton.scene import equilibrium_problem


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint")
    parser.add_argument("case")
    parser.add_argument("material")
    parser.add_argument("--design", choices=("analysed", "next"), default="analysed")
    args = parser.parse_args()
    scene = dn.load_case(args.case, material=args.material)
    with np.load(args.checkpoint) as saved:
        history = json.loads(str(saved["history"]))
        chi = saved["analysed_chi" if args.design == "analysed" else "chi"].copy()
    if args.design == "analysed":
        print(f"step {history[-1]['step']}: its warm path gave U_tot {history[-1]['objective']:.6g} kN·mm")
    t0 = time.perf_counter()
    res = analyze_problem(equilibrium_problem(scene, chi), scene, solver="newton")
    print(f"own path from rest: {res.reason}, load factor {res.stats.get('load_factor')}, U {res.energy:.6g} kN·mm, "
          f"stable {res.stable}, snaps {len(res.events)}, iterations {res.iterations}, "
          f"fallback {res.stats.get('fallback')}, {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
