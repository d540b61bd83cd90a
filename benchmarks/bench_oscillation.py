"""Does the OC loop settle on the cases whose plain OC 2-cycles (issue 12)? Small versions of
the paper's weak_c cases and the cantilevers, run to ``--max-steps``: how each ended, U, the
last max changes and U values, and how many steps the oscillation damping acted on.

Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_oscillation.py [--max-steps 200] [--fixed-moves]
     [--chi-test-only]
``--fixed-moves`` sets optimization.adapt_move = false (α damping alone); ``--chi-test-only`` sets
optimization.objective_tol = 0 (no "objective-settled" stop: the χ test alone). Plain OC for comparison:
the same with the optimiser of commit 0b37570 (`git checkout 0b37570 -- deto_newton/optimize.py`,
then restore it).
"""
import argparse
import time

import deto_newton as dn

SCENES = (("three_support_settlement", "weak_c", 30, 10), ("doubly_fixed_beam", "weak_c", 30, 11),
          ("three_support_settlement", "weak_c", 24, 8),
          ("cantilever", "lin", 20, 7), ("cantilever", "lin", 24, 9), ("cantilever", "lin", 30, 11))


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--max-steps", type=int, default=200)
    parser.add_argument("--fixed-moves", action="store_true", help="optimization.adapt_move = false")
    parser.add_argument("--chi-test-only", action="store_true", help="optimization.objective_tol = 0")
    args = parser.parse_args()
    for case, material, nelx, nely in SCENES:
        chi_test_only = {"objective_tol": 0.0} if args.chi_test_only else {}
        scene = dn.load_case(case, material=material, nelx=nelx, nely=nely, adapt_move=not args.fixed_moves,
                             **chi_test_only)
        t0 = time.perf_counter()
        opt = dn.optimize(scene, progress=False, max_steps=args.max_steps)
        h = opt.history
        changes = " ".join(f"{r['max_change']:.3f}" for r in h[-5:])
        energies = " ".join(f"{r['energy']:.5g}" for r in h[-6:])
        damped = sum(bool(r.get("oscillating")) for r in h)
        adapted = next((r["step"] for r in h if r.get("narrowed")), None)
        print(f"{case} {material} {nelx}x{nely}: {opt.reason} after {len(h)} steps, U {h[-1]['energy']:.6g} kN·mm, "
              f"last max changes {changes}, last U {energies}, damped steps {damped}, "
              f"limits adapted from step {adapted}, narrowed at the end {h[-1].get('narrowed', 0)}, "
              f"{time.perf_counter() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()
