"""Seconds per optimisation step and total time of the main job (three_support_top, weak, Newton).

Run: .venv/bin/python benchmarks/bench_optimize.py [--case three_support_top] [--material weak]
     [--nelx N --nely N] [--max-steps N] [--no-warm-start] [--protocol path|continuation]
"""
import argparse
import time

import numpy as np

import deto_newton as dn


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--case", default="three_support_top")
    parser.add_argument("--material", default="weak")
    parser.add_argument("--nelx", type=int)
    parser.add_argument("--nely", type=int)
    parser.add_argument("--max-steps", type=int)
    parser.add_argument("--no-warm-start", action="store_true")
    parser.add_argument("--protocol", choices=("path", "continuation"), help="Newton's protocol (default: path)")
    args = parser.parse_args()
    options = {"protocol": args.protocol} if args.protocol else {}
    sizes = {k: v for k, v in (("nelx", args.nelx), ("nely", args.nely)) if v}
    scene = dn.load_case(args.case, material=args.material, **sizes)
    t0 = time.perf_counter()
    opt = dn.optimize(scene, progress=False, max_steps=args.max_steps, warm_start=not args.no_warm_start, **options)
    total = time.perf_counter() - t0
    steps = len(opt.history)
    solver_s = np.array([r["solver_seconds"] for r in opt.history])
    step_s = np.array([r["seconds"] for r in opt.history])
    iters = np.array([r["iterations"] for r in opt.history])
    facts = np.array([r["factorisations"] for r in opt.history])
    eq = opt.equilibrium
    print(f"{scene.name}, {args.material}, {scene.lattice.n_particles} particles, protocol {opt.stats['protocol']}, "
          f"warm start {'off' if args.no_warm_start else 'on'}")
    print(f"  stopped: {opt.reason} after {steps} steps; final U_tot = {eq.energy:.6e} kN·mm, reaction "
          f"{eq.reaction:.4f} kN, stable {eq.stable}, {len(eq.events)} snap(s) on its path; "
          f"{sum(r['snaps'] for r in opt.history)} snaps over all steps")
    print(f"  total {total:.2f} s (loop + final analysis), {total / max(steps, 1):.3f} s per step")
    print(f"  per step: median {np.median(step_s) * 1e3:.1f} ms, of which equilibrium "
          f"{np.median(solver_s) * 1e3:.1f} ms; Newton iterations median {np.median(iters):.0f}, "
          f"factorisations median {np.median(facts):.0f}")
    slowest = int(np.argmax(step_s))
    print(f"  slowest step {slowest + 1}: {step_s[slowest]:.2f} s ({iters[slowest]} iterations, "
          f"{facts[slowest]} factorisations); first step {step_s[0]:.2f} s (cold, includes the pattern analysis)")


if __name__ == "__main__":
    main()
