"""The smallest-eigenpair estimate of a stable state: stopped at its Lanczos residual against the full Krylov space.

For each (case, material) the paper uses, at the case's size or ``--nelx/--nely``, with uniform
χ = the case's volume fraction (or ``--design FILE``: a design.npz's χ on three_support_top,
weak): the state of one cold analysis (full-load continuation), the certificate's factor of
K + tol·I (``certify``'s own, without its estimate), and on that one factor, one after the other, shift-invert Lanczos with the stop
(``solvers.stability.STOP_RESIDUAL``, what ``certify`` does on a stable state) and without it
(all KRYLOV_STEPS). Prints the solves and seconds of each, the ratio of the seconds, the two
Ritz values and their relative difference, and the seconds of one numeric factorisation for scale.

Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_certificate.py [--nelx 300 --nely 100]
     [--design runs/three_support_top-weak/design.npz]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

PAPER_RUNS = (("three_support_top", ("lin", "weak")),
              ("three_support_settlement", ("lin", "weak", "weak_c", "weak_t")),
              ("doubly_fixed_beam", ("lin", "weak", "weak_c", "weak_t")))


def measure(scene, chi) -> dict:
    """One row: the two estimates on one factor of the state of a cold analysis."""
    import deto_newton as dn
    from solvers import stability
    from solvers.assembly import Workspace
    from solvers.linalg import Cholmod

    analysis = dn.analyze(scene, chi, protocol="continuation")
    problem = dn.equilibrium_problem(scene, chi)
    u = analysis.displacements.ravel()
    workspace, llt = Workspace(problem), Cholmod()
    tolerance = stability.certify(problem, u, workspace=workspace, llt=llt, estimate_eigenvalue=False).tolerance
    matrix, diagonal = stability.true_tangent(workspace, problem, u)
    scale = float(np.max(np.abs(diagonal)))
    t0 = time.perf_counter()
    llt.factorize(matrix, shift=tolerance)  # numeric only, for scale
    row = {"particles": problem.n_particles, "stable": analysis.stable, "factorisation_s": time.perf_counter() - t0}
    for name, stop in (("stopped", stability.STOP_RESIDUAL * scale), ("full", None)):
        solves, t0 = llt.solves, time.perf_counter()
        value, _ = stability._shift_invert(matrix, llt, tolerance, stop_residual=stop)
        row[name] = (llt.solves - solves, time.perf_counter() - t0, value)
    return row


def main():
    import deto_newton as dn
    from _cases import lattice_size

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--nelx", type=int)
    parser.add_argument("--nely", type=int)
    parser.add_argument("--design", help="a design.npz whose χ is analysed on three_support_top, weak (its own size)")
    args = parser.parse_args()
    if args.design:
        chi = np.load(args.design)["chi"]
        runs = [("three_support_top", "weak", dn.load_case("three_support_top", material="weak"), chi)]
    else:
        size = lattice_size(args.nelx, args.nely)
        runs = [(case, material, dn.load_case(case, material=material, **size), None)
                for case, materials in PAPER_RUNS for material in materials]
    print(f"{'case':<26} {'material':<8} {'particles':>9} {'fac s':>8} {'solves':>7} {'stopped s':>10} "
          f"{'full s':>8} {'ratio':>6} {'λ stopped (kN/mm)':>18} {'λ full':>13} {'rel. diff':>9}")
    for case, material, scene, chi in runs:
        row = measure(scene, chi)
        (n_stop, s_stop, v_stop), (n_full, s_full, v_full) = row["stopped"], row["full"]
        print(f"{case:<26} {material:<8} {row['particles']:>9,} {row['factorisation_s']:>8.4f} "
              f"{f'{n_stop}/{n_full}':>7} {s_stop:>10.4f} {s_full:>8.4f} {s_full / s_stop:>6.2f} "
              f"{v_stop:>18.6e} {v_full:>13.6e} {(v_stop - v_full) / abs(v_full):>9.1e}"
              + ("" if row["stable"] else "  (not stable: certify would not stop)"), flush=True)


if __name__ == "__main__":
    main()
