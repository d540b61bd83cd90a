"""The main job with CHOLMOD's simplicial LDLᵀ (today's rule at its size) against supernodal LLᵀ.

``solvers.linalg.SIMPLICIAL_MAX_DOFS`` (10,000 rows) makes the paper's lattices (2,685 particles,
5,370 rows) simplicial. This runs the main job (three_support_top, weak, default settings) and its
full-load continuation with that limit and with every factor supernodal (the limit set to 0 in
the child process), alternately, ``--rounds`` times, each run in a fresh interpreter. Prints each
run's seconds, steps, final U, reaction and certificate, and per round the supernodal / simplicial
time ratio and the path / continuation ratio of each mode (issue 10's target: 2).

Changing the limit moves the round-off of every paper case's factorisations, so a default change
needs the ten paper runs (benchmarks/bench_paper_runs.py) with it, not only this job.

Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_factor_mode.py [--rounds 2]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

MODES = ("simplicial", "supernodal")  # the limit as it is, and 0 (every factor supernodal)
PROTOCOLS = ("path", "continuation")


def child(mode: str, protocol: str) -> None:
    import deto_newton as dn
    import solvers.linalg as linalg

    if mode == "supernodal":
        linalg.SIMPLICIAL_MAX_DOFS = 0
    scene = dn.load_case("three_support_top", material="weak")
    t0 = time.perf_counter()
    result = dn.optimize(scene, progress=False, protocol=protocol)
    seconds = time.perf_counter() - t0
    final = result.equilibrium
    print(json.dumps({"seconds": seconds, "steps": len(result.history), "reason": result.reason,
                      "energy": final.energy, "reaction": final.reaction, "stable": final.stable}))


def run(mode: str, protocol: str) -> dict:
    out = subprocess.run([sys.executable, __file__, "--child", mode, protocol], check=True, capture_output=True,
                         text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--child", nargs=2, metavar=("MODE", "PROTOCOL"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(*args.child)
        return
    print(f"{'round':>5} {'factor':>10} {'protocol':>12} {'seconds':>8} {'steps':>5} {'reason':>10} "
          f"{'U (kN·mm)':>12} {'R (kN)':>9} {'stable':>6}")
    for round_ in range(1, args.rounds + 1):
        rows = {}
        for mode in MODES:
            for protocol in PROTOCOLS:
                r = rows[mode, protocol] = run(mode, protocol)
                print(f"{round_:>5} {mode:>10} {protocol:>12} {r['seconds']:>8.2f} {r['steps']:>5} {r['reason']:>10} "
                      f"{r['energy']:>12.9f} {r['reaction']:>9.6f} {str(r['stable']):>6}", flush=True)
        for protocol in PROTOCOLS:
            ratio = rows["supernodal", protocol]["seconds"] / rows["simplicial", protocol]["seconds"]
            print(f"      {protocol}: supernodal / simplicial time {ratio:.2f}")
        for mode in MODES:
            ratio = rows[mode, "path"]["seconds"] / rows[mode, "continuation"]["seconds"]
            print(f"      {mode}: path / continuation time {ratio:.2f}")


if __name__ == "__main__":
    main()
