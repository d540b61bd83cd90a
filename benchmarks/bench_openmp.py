"""CHOLMOD's OpenMP threads on and off: one factorisation, one analysis, side by side (not a timed test).

CHOLMOD 3.0 opens OpenMP regions of 4 threads (its compile-time CHOLMOD_OMP_NUM_THREADS) inside
every supernodal factorisation; ``solvers.linalg.load_cholmod`` sets OMP_THREAD_LIMIT=1 unless
the environment has a value. Each row runs twice, in fresh interpreters one after the other:
with OMP_THREAD_LIMIT=4 (CHOLMOD's own count, the behaviour before load_cholmod) and with the
default; it prints the workload's seconds and the user and system seconds of each child, the
ratio of the workload's seconds, and whether the two gave the same energy to the last bit. Workloads (three_support_top, weak, χ = 0.3):

- ``factor``: one numeric factorisation of the tangent at rest, median of 3 (bench_newton's);
- ``continuation``: one cold analysis, the full-load continuation;
- ``path``: one cold analysis on the quasi-static path (the definition, README).

Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_openmp.py
     [--rows factor:520x173 continuation:300x100 path:180x60 path:90x30]
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from types import SimpleNamespace

HERE = os.path.dirname(os.path.abspath(__file__))
ROWS = ["factor:300x100", "factor:520x173", "continuation:300x100", "path:90x30", "path:180x60"]
LIMITS = ("4", "1")  # CHOLMOD's own thread count, then load_cholmod's default
WORKLOADS = ("factor", "continuation", "path")  # the last two are Newton protocols


def child(workload: str, size: str) -> dict:
    """In the child: the workload's seconds and energy (kN·mm; a factorisation reports none)."""
    sys.path.insert(0, HERE)
    import numpy as np

    import deto_newton as dn
    from bench_newton import one_factorisation_seconds

    nelx, nely = (int(v) for v in size.split("x"))
    scene = dn.load_case("three_support_top", material="weak", nelx=nelx, nely=nely)
    if workload == "factor":
        problem = dn.equilibrium_problem(scene, None)
        at_rest = SimpleNamespace(displacements=np.zeros(problem.n_dofs))
        return {"seconds": one_factorisation_seconds(problem, at_rest), "energy": None}
    t0 = time.perf_counter()
    result = dn.analyze(scene, None, protocol=workload)
    return {"seconds": time.perf_counter() - t0, "energy": result.energy.hex(), "converged": result.converged}


def run_child(workload: str, size: str, limit: str) -> dict:
    """One child process with OMP_THREAD_LIMIT=limit: its own figures and its CPU seconds."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    env = {**os.environ, "OMP_THREAD_LIMIT": limit}
    out = subprocess.run([sys.executable, __file__, "--child", workload, size], env=env, check=True,
                         capture_output=True, text=True).stdout
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    row = json.loads(out.strip().splitlines()[-1])
    row.update(user=after.ru_utime - before.ru_utime, system=after.ru_stime - before.ru_stime)
    return row


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rows", nargs="+", default=ROWS, metavar="WORKLOAD:NELXxNELY")
    parser.add_argument("--child", nargs=2, metavar=("WORKLOAD", "SIZE"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(child(*args.child)))
        return
    print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}; "
          f"each row: OMP_THREAD_LIMIT={LIMITS[0]} (CHOLMOD's threads), then {LIMITS[1]} (the default)")
    print(f"{'workload':>13s} {'size':>8s} | {'s (4)':>8s} {'user':>7s} {'sys':>7s} | {'s (1)':>8s} {'user':>7s} "
          f"{'sys':>7s} | {'ratio':>6s}  same energy")
    rows = [spec.split(":") for spec in args.rows]
    for spec, row in zip(args.rows, rows):
        if len(row) != 2 or row[0] not in WORKLOADS:
            parser.error(f"--rows {spec!r}: must be WORKLOAD:NELXxNELY with WORKLOAD one of {', '.join(WORKLOADS)}")
    for workload, size in rows:
        threaded, serial = (run_child(workload, size, limit) for limit in LIMITS)
        same = "-" if threaded["energy"] is None else ("yes" if threaded["energy"] == serial["energy"] else "NO")
        print(f"{workload:>13s} {size:>8s} | {threaded['seconds']:8.3f} {threaded['user']:7.1f} {threaded['system']:7.1f} "
              f"| {serial['seconds']:8.3f} {serial['user']:7.1f} {serial['system']:7.1f} "
              f"| {threaded['seconds'] / serial['seconds']:6.2f}  {same}", flush=True)


if __name__ == "__main__":
    main()
