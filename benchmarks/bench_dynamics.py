"""Damped dynamics (quick-min, FIRE) against sparse Newton: cost per step, and accuracy per second.

1. Seconds per step of each damped solver at N = 2,685 (90 × 30) and ~25,000 (274 × 92),
   with bond forces accumulated by the sparse incidence matrix (the default) or np.bincount;
   and the gather and scatter of one force evaluation, the stacked products the solvers use
   (solvers.bonds.BondGeometry: one product each way for both components) against the
   per-component incidence products they used before (two each way, on strided halves of u
   and g), timed alternately in the same run.
2. The default case three_support_top (90 × 30, weak k0 = 100, a = 400, χ = 0.3, imposed
   −0.4 mm) with the paper's parameters (dt 0.02 µs, dmax 0.02 mm, m 1 mg, etol 1e-8,
   rate 1e-4 mm/µs): the energy error each damped solver reaches and its time, beside the
   time of the loosest Newton tolerance that reaches the same or a better error.

The full paper-parameter quick-min run needs 0.4 / 1e-4 / 0.02 = 200,000 steps just to
ramp (~30 s here). ``--quick`` (or ``--steps-limit N``) caps the damped runs; a capped run
stops with "max-steps" and is reported as such, with the full-run time extrapolated.

Run: .venv/bin/python benchmarks/bench_dynamics.py [--quick] [--steps-limit N] [--sizes 90x30 274x92]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import scipy.sparse as sp

from _cases import three_support_top_problem
from solvers import fire, newton, quickmin

DAMPED = {"quickmin": quickmin, "fire": fire}
PAPER = dict(dt=0.02, dmax=0.02, mass=1.0, etol=1e-8, rate=1e-4, average=10)
NEWTON_RTOLS = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-12)


def seconds_per_step(problem, solver, accumulate: str, steps: int, repeats: int = 3) -> float:
    """Best of ``repeats`` runs of ``steps`` ramp steps (the energy is not evaluated while ramping)."""
    best = np.inf
    for _ in range(repeats):
        res = DAMPED[solver].solve(problem, max_steps=steps, accumulate=accumulate, **PAPER)
        best = min(best, res.seconds / max(res.iterations, 1))
    return best


def per_step_table(sizes):
    print("== seconds per step (ramp phase, paper parameters; best of 3) ==")
    print(f"{'size':>8} {'particles':>9} {'bonds':>7} {'solver':>9} {'sparse us':>10} {'bincount us':>12} "
          f"{'faster':>9}")
    for size in sizes:
        nelx, nely = (int(v) for v in size.split("x"))
        problem, _ = three_support_top_problem(nelx, nely)
        steps = max(100, int(3e6 / problem.n_particles))
        for solver in DAMPED:
            t = {acc: seconds_per_step(problem, solver, acc, steps) for acc in ("sparse", "bincount")}
            faster = min(t, key=t.get)
            print(f"{size:>8} {problem.n_particles:>9} {len(problem.bonds):>7} {solver:>9} "
                  f"{t['sparse'] * 1e6:>10.1f} {t['bincount'] * 1e6:>12.1f} {faster:>9}")
    print()
    print("== gather + scatter of one force evaluation (best of 7 alternating rounds) ==")
    print(f"{'size':>8} {'particles':>9} {'stacked us':>11} {'per-component us':>17} {'ratio':>6} {'same':>5}")
    for size in sizes:
        nelx, nely = (int(v) for v in size.split("x"))
        problem, _ = three_support_top_problem(nelx, nely)
        stacked, per_component = gather_scatter_pair(problem)
        same = np.array_equal(stacked(), per_component())
        best = {stacked: np.inf, per_component: np.inf}
        repeats = max(20, int(2e7 / len(problem.bonds) / 10))
        for _ in range(7):
            for f in best:
                t0 = time.perf_counter()
                for _ in range(repeats):
                    f()
                best[f] = min(best[f], (time.perf_counter() - t0) / repeats)
        print(f"{size:>8} {problem.n_particles:>9} {best[stacked] * 1e6:>11.1f} {best[per_component] * 1e6:>17.1f} "
              f"{best[per_component] / best[stacked]:>6.2f} {str(same):>5}")
    print()


def gather_scatter_pair(problem):
    """Two functions from one random state u: bond vectors d0 + (u_j − u_i) gathered and scattered
    back to the particles, by the stacked products and by per-component incidence products."""
    from solvers.bonds import BondGeometry

    geometry = BondGeometry(problem, incidence=True)
    n, m = problem.n_particles, len(geometry.i)
    bonds = np.arange(m)
    incidence = sp.csr_matrix((np.r_[np.ones(m), -np.ones(m)], (np.r_[geometry.j, geometry.i], np.r_[bonds, bonds])),
                              shape=(n, m))
    incidence_t = incidence.T.tocsr()
    u = 1e-3 * np.random.default_rng(0).standard_normal(problem.n_dofs)

    def stacked():
        vectors = geometry.gather @ u
        vectors += geometry.d0
        return geometry.spread @ vectors

    def per_component():
        vx, vy = incidence_t @ u[0::2], incidence_t @ u[1::2]
        vx += geometry.d0x
        vy += geometry.d0y
        g = np.empty(problem.n_dofs)
        g[0::2] = incidence @ vx
        g[1::2] = incidence @ vy
        return g

    return stacked, per_component


def cold_newton(problem, **options):
    """Newton from scratch (its own pattern and symbolic analysis), and its seconds."""
    t0 = time.perf_counter()
    res = newton.solve(problem, **options)
    return res, time.perf_counter() - t0


def accuracy_table(steps_limit: int | None):
    problem, _ = three_support_top_problem()  # 90 × 30, weak, χ = 0.3, −0.4 mm
    print(f"== three_support_top 90x30 (N = {problem.n_particles}), weak, chi 0.3, imposed -0.4 mm ==")
    ref, ref_seconds = cold_newton(problem, rtol=1e-12)
    assert ref.converged, ref.reason
    print(f"reference: Newton rtol 1e-12, {ref.reason} ({ref.stats.get('criterion')}), U = {ref.energy:.10e} kN·mm, "
          f"reaction {ref.reaction:.8e} kN, {ref_seconds:.3f} s")
    newton_runs = []
    for rtol in NEWTON_RTOLS:
        res, seconds = cold_newton(problem, rtol=rtol)
        newton_runs.append((rtol, res, seconds, abs(res.energy - ref.energy) / ref.energy))
    print("Newton by rtol (cold: pattern analysis included):")
    for rtol, res, seconds, error in newton_runs:
        print(f"  rtol {rtol:.0e}: {res.reason:10s} energy error {error:.2e}  "
              f"iterations {res.iterations}  {seconds:.3f} s")
    print()
    print("damped dynamics with the paper's parameters (dt 0.02, dmax 0.02, m 1, etol 1e-8, rate 1e-4):")
    header = (f"{'solver':>9} {'reason':>10} {'steps':>8} {'sim us':>8} {'seconds':>8} {'energy err':>10} "
              f"{'reaction err':>12} | {'Newton rtol':>11} {'Newton s':>8} {'time ratio':>10}")
    print(header)
    for name, solver in DAMPED.items():
        res = solver.solve(problem, max_steps=steps_limit, **PAPER)
        error = abs(res.energy - ref.energy) / ref.energy
        reaction_error = abs(res.reaction / ref.reaction - 1)
        seconds = res.seconds
        match = next(((rtol, s) for rtol, r, s, e in newton_runs if r.converged and e <= error), None)
        rtol_text, newton_s, ratio = ("-", np.nan, np.nan) if match is None else (f"{match[0]:.0e}", match[1],
                                                                                   seconds / match[1])
        print(f"{name:>9} {res.reason:>10} {res.iterations:>8} {res.stats['simulated_time_us']:>8.1f} "
              f"{seconds:>8.2f} {error:>10.2e} {reaction_error:>12.2e} | {rtol_text:>11} {newton_s:>8.3f} "
              f"{ratio:>9.0f}x")
        if res.reason == "max-steps":  # the ramp alone needs at least seconds / load factor
            full = res.seconds / max(res.stats["load_factor"], 1e-12)
            print(f"{'':>9} capped at {steps_limit} steps: NOT converged (load factor "
                  f"{res.stats['load_factor']:.3f}), the errors and ratio above are meaningless; "
                  f"the ramp alone would take >= {full:.0f} s")
    default_newton = next(s for rtol, r, s, e in newton_runs if rtol == 1e-10)
    print(f"(Newton at its default rtol 1e-10: {default_newton:.3f} s)")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", nargs="+", default=["90x30", "274x92"])
    parser.add_argument("--steps-limit", type=int, default=None, help="cap on damped-dynamics steps in part 2")
    parser.add_argument("--quick", action="store_true", help="same as --steps-limit 20000")
    parser.add_argument("--skip-per-step", action="store_true")
    args = parser.parse_args()
    steps_limit = 20_000 if args.quick and args.steps_limit is None else args.steps_limit
    if not args.skip_per_step:
        per_step_table(args.sizes)
    accuracy_table(steps_limit)


if __name__ == "__main__":
    main()
