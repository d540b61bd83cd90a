"""Does the OC loop settle on the cases whose plain OC 2-cycles (issue 12)? Small versions of
the paper's weak_c cases and the cantilevers, run to ``--max-steps``: how each ended, U, the
last max changes and U values, and how many steps the oscillation damping acted on.

Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_oscillation.py [--max-steps 200] [--fixed-moves]
     [--chi-test-only] [--scenes cycling|paper-small] [--set NAME=VALUE ...]
``--fixed-moves`` sets optimization.adapt_move = false (α damping alone); ``--chi-test-only`` sets
optimization.objective_tol = 0 (no "objective-settled" stop: the χ test alone). Plain OC for comparison:
the same with the optimiser of commit 0b37570 (`git checkout 0b37570 -- deto_newton/optimize.py`,
then restore it).
``--scenes paper-small`` runs the paper's weak, weak_c and weak_t settlement and beam cases at 30 × 10 / 30 × 11
instead (and the two 24 × 8 settlement runs of tests/test_oscillation.py), printing also the best U_tot of the history
and how many updates were redone; ``--set NAME=VALUE`` (repeatable) overrides a scene key for every run (e.g.
``--set warm_path=False``).
"""
import argparse
import time

import deto_newton as dn
from _cases import literal_assignments

SCENES = {
    "cycling": (("three_support_settlement", "weak_c", 30, 10), ("doubly_fixed_beam", "weak_c", 30, 11),
                ("three_support_settlement", "weak_c", 24, 8),
                ("cantilever", "lin", 20, 7), ("cantilever", "lin", 24, 9), ("cantilever", "lin", 30, 11)),
    "paper-small": tuple((case, m, 30, ny) for case, ny in (("three_support_settlement", 10), ("doubly_fixed_beam", 11))
                         for m in ("weak", "weak_c", "weak_t"))
                   + (("three_support_settlement", "weak_t", 24, 8), ("three_support_settlement", "weak_c", 24, 8)),
}


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--max-steps", type=int, default=200)
    parser.add_argument("--fixed-moves", action="store_true", help="optimization.adapt_move = false")
    parser.add_argument("--chi-test-only", action="store_true", help="optimization.objective_tol = 0")
    parser.add_argument("--scenes", choices=tuple(SCENES), default="cycling")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="a scene override for every run (a Python literal), repeatable")
    args = parser.parse_args()
    overrides = literal_assignments(args.set)
    for case, material, nelx, nely in SCENES[args.scenes]:
        chi_test_only = {"objective_tol": 0.0} if args.chi_test_only else {}
        scene = dn.load_case(case, material=material, nelx=nelx, nely=nely, adapt_move=not args.fixed_moves,
                             **chi_test_only, **overrides)
        t0 = time.perf_counter()
        opt = dn.optimize(scene, progress=False, max_steps=args.max_steps)
        h = opt.history
        changes = " ".join(f"{r['max_change']:.3f}" for r in h[-5:])
        energies = " ".join(f"{r['energy']:.5g}" for r in h[-6:])
        damped = sum(bool(r.get("oscillating")) for r in h)
        adapted = next((r["step"] for r in h if r.get("narrowed")), None)
        print(f"{case} {material} {nelx}x{nely}: {opt.reason} after {len(h)} steps, U {h[-1]['energy']:.6g} kN·mm "
              f"(the final design: {opt.equilibrium.energy:.6g}), "
              f"last max changes {changes}, last U {energies}, damped steps {damped}, "
              f"limits adapted from step {adapted}, narrowed at the end {h[-1].get('narrowed', 0)}, "
              f"best U_tot of the history {max(r['objective'] for r in h):.6g}, "
              f"updates redone {sum(r.get('retreats', 0) for r in h)}, "
              f"{time.perf_counter() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()
