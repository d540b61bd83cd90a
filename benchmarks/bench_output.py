"""What writing a large run's files costs (issue 13): one OC step's checkpoint (with the
quasi-static path's level states, the next step's warm path), the final design.npz, the
LAMMPS dump and the design figure, at growing N (χ and states random: the sizes are real).

Run: .venv/bin/python benchmarks/bench_output.py [--sizes 300x100 900x300 1732x577] [--levels 40]
"""
import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from deto_newton.checkpoint import OptimizationState, save_checkpoint
from deto_newton.lattice import build_lattice
from deto_newton.output import write_design_npz, write_dump
from deto_newton.plots import plot_design


def timed(write) -> float:
    t0 = time.perf_counter()
    write()
    return time.perf_counter() - t0


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", nargs="+", default=["300x100", "900x300", "1732x577"])
    parser.add_argument("--levels", type=int, default=40, help="path levels kept in the checkpoint")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    print(f"{'size':>9} {'particles':>9} {'checkpoint s':>12} {'MB':>7} {'design.npz s':>12} {'MB':>6} "
          f"{'dump s':>7} {'MB':>6} {'figure s':>8}")
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        for size in args.sizes:
            nelx, nely = (int(v) for v in size.split("x"))
            lattice = build_lattice(nelx, nely)
            n = lattice.n_particles
            chi, u = rng.random(n), 1e-3 * rng.standard_normal(2 * n)
            state = OptimizationState(step=1, chi=chi, displacements=u, history=[{"step": 1, "energy": 1.0}],
                                      path_states=1e-3 * rng.standard_normal((args.levels, 2 * n)),
                                      analysed_chi=chi, s_hat=chi)
            stress, von_mises = rng.random((n, 3)), rng.random(n)
            times = {
                "checkpoint": timed(lambda: save_checkpoint(out / "checkpoint.npz", state, "fingerprint")),
                "design": timed(lambda: write_design_npz(out / "design.npz", chi=chi, positions=lattice.positions,
                                                         displacements=u.reshape(-1, 2), stress=stress,
                                                         von_mises=von_mises)),
                "dump": timed(lambda: write_dump(out / "dump.txt", step=1, positions_mm=lattice.positions,
                                                 radius_mm=0.5, chi=chi, stress=stress, von_mises=von_mises)),
                "figure": timed(lambda: plot_design(out / "design.png", lattice.positions, 0.5, chi, von_mises)),
            }
            mb = {name: os.path.getsize(out / f) / 1e6 for name, f in
                  (("checkpoint", "checkpoint.npz"), ("design", "design.npz"), ("dump", "dump.txt"))}
            print(f"{size:>9} {n:>9} {times['checkpoint']:>12.2f} {mb['checkpoint']:>7.0f} {times['design']:>12.2f} "
                  f"{mb['design']:>6.0f} {times['dump']:>7.2f} {mb['dump']:>6.0f} {times['figure']:>8.2f}", flush=True)


if __name__ == "__main__":
    main()
