"""Benchmark the sparse Newton solver on three_support_top at growing sizes (not a timed test).

For every size and potential: one cold analysis (fresh pattern cache, so it includes the
sparsity pattern, the symbolic analysis and the incremental loading from u = 0), its
iterations, factorisations and increments, and the ratio of its time to ONE numeric CHOLMOD
factorisation of the same matrix measured in the same run. Then a warm-started analysis: χ
perturbed by at most ``--perturb`` (absolute; a smooth random field like an optimality-
criteria step, or independent noise per particle with ``--noise``) and re-solved from the
previous solution (its path states under the default quasi-static "path" protocol, its full-load
displacements with ``--option protocol=continuation``), in factorisation-times.

``--design DIR/design.npz`` analyses a run's design, carried onto each size's lattice
(``deto_newton.resample``), instead of χ = ``--chi`` everywhere. "peak GiB" is the process's
resident high-water mark during the cold analysis (Linux VmHWM, reset before it).

Run:  .venv/bin/python benchmarks/bench_newton.py                      # everything (long)
      .venv/bin/python benchmarks/bench_newton.py --max-n 30000 --potentials weak
      .venv/bin/python benchmarks/bench_newton.py --sizes 90x30 --option protocol=continuation
      .venv/bin/python benchmarks/bench_newton.py --sizes 1732x577 --design runs/three_support_top-weak/design.npz
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from _cases import three_support_top_problem  # noqa: E402  (deto_newton.load_case)
from bench_memory import peak_memory_mib, reset_peak_memory  # noqa: E402

import deto_newton as dn  # noqa: E402
from deto_newton.output import read_design_npz  # noqa: E402
from deto_newton.resample import carried_design  # noqa: E402

from solvers import assembly, newton  # noqa: E402
from solvers.linalg import Cholmod, NotPositiveDefinite  # noqa: E402
from solvers.newton.model import Model  # noqa: E402
from deto_newton.sensitivity import bond_penalty  # noqa: E402

SIZES = ["90x30", "180x60", "300x100", "520x173", "900x300"]
POTENTIALS = ["lin", "weak", "weak_t", "weak_c", "stiff"]


def one_factorisation_seconds(problem, result, repeats: int = 3) -> float:
    """Median time of one numeric CHOLMOD factorisation of the tangent at the solution."""
    assembler = assembly.TangentAssembler(problem.bonds, problem.n_particles, problem.free_dofs)
    model = Model(problem, assembler, "lower")
    point = model.point(result.displacements.ravel().copy())
    backend = Cholmod()
    for tau in (0.0, 1.0):
        matrix = model.tangent(point, tau)[0]
        try:
            backend.factorize(matrix)  # analysis + first factorisation, not timed
        except NotPositiveDefinite:
            continue
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            backend.factorize(matrix)
            times.append(time.perf_counter() - t0)
        return float(np.median(times))
    return float("nan")


def perturbed_chi(lattice, chi: float, amplitude: float, smooth: bool = True, seed: int = 0) -> np.ndarray:
    """χ + a perturbation of at most ``amplitude`` (absolute).

    smooth: a sum of six random plane waves with wavelengths 10–40 D, like the change of χ
    between two optimality-criteria steps (the filter makes it smooth); otherwise independent
    uniform noise per particle, a much harsher test (neighbouring κ differ by up to ~4·amplitude/χ).
    """
    rng = np.random.default_rng(seed)
    x = lattice.positions
    if smooth:
        field = np.zeros(len(x))
        for _ in range(6):
            wavelength = lattice.diameter_mm * rng.uniform(10.0, 40.0)
            angle, phase = rng.uniform(0, np.pi), rng.uniform(0, 2 * np.pi)
            k = 2 * np.pi / wavelength * np.array([np.cos(angle), np.sin(angle)])
            field += np.cos(x @ k + phase)
        field /= np.max(np.abs(field))
    else:
        field = rng.uniform(-1.0, 1.0, len(x))
    return np.clip(chi + amplitude * field, 1e-3, 1.0)


def parse_option(text: str):
    key, _, value = text.partition("=")
    try:
        return key, eval(value, {}, {})  # numbers, None, True/False
    except Exception:
        return key, value


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", nargs="+", default=SIZES, help="nelx x nely, e.g. 90x30 300x100")
    parser.add_argument("--max-n", type=int, default=None, help="skip sizes with more particles than this")
    parser.add_argument("--potentials", nargs="+", default=POTENTIALS)
    parser.add_argument("--chi", type=float, default=0.3)
    parser.add_argument("--design", help="a run's design.npz, carried onto every size (instead of --chi)")
    parser.add_argument("--perturb", type=float, default=0.01, help="amplitude of the χ perturbation (warm)")
    parser.add_argument("--noise", action="store_true", help="perturb χ by independent noise, not a smooth field")
    parser.add_argument("--no-warm", action="store_true")
    parser.add_argument("--option", action="append", default=[], help="newton option key=value (repeatable)")
    parser.add_argument("--log", action="store_true", help="one line per Newton iteration")
    args = parser.parse_args(argv)
    options = dict(parse_option(o) for o in args.option)
    if args.log:
        options["log"] = True

    kind = "noise" if args.noise else "smooth field"
    rtol = options.get("rtol", newton.NewtonOptions().rtol)
    design = read_design_npz(args.design) if args.design else None
    print(f"three_support_top, chi = {args.design or args.chi}, warm: chi perturbed by {args.perturb} ({kind}), "
          f"u = -0.4 mm, rtol = {rtol}"
          f"{', options ' + str({k: v for k, v in options.items() if k != 'log'}) if options else ''}")
    header = (f"{'size':>8} {'N':>7} {'potential':>9} | {'cold s':>7} {'it':>4} {'fac':>4} {'inc':>4} "
              f"{'rres':>8} {'reason':>14} {'stable':>6} {'snaps':>5} | {'1 fac s':>8} {'cold/fac':>8} {'peak GiB':>8} | {'warm s':>7} {'it':>3} "
              f"{'fac':>3} {'warm/fac':>8} {'reason':>10}")
    print(header)
    print("-" * len(header))
    for size in args.sizes:
        nelx, nely = (int(v) for v in size.lower().split("x"))
        n_particles = nelx * nely - nely // 2
        if args.max_n and n_particles > args.max_n:
            continue
        chi = args.chi
        if design is not None:
            sized = dn.load_case("three_support_top", nelx=nelx, nely=nely)
            chi = carried_design(design, sized.lattice.positions, sized.optimization.chi_min)
            print(f"{size:>8}: the design carried onto {n_particles} particles, mean χ {np.mean(chi):.4f} "
                  f"(the file's {np.mean(design['chi']):.4f})")
        for name in args.potentials:
            problem, lattice = three_support_top_problem(nelx, nely, name, chi=chi)
            workspace = assembly.Workspace(problem)  # new: the cold solve includes the symbolic analysis
            reset_peak_memory()
            t0 = time.perf_counter()
            cold = newton.solve(problem, workspace=workspace, **options)
            cold_s = time.perf_counter() - t0
            peak_gib = peak_memory_mib() / 1024
            fac_s = one_factorisation_seconds(problem, cold)
            s = cold.stats
            line = (f"{size:>8} {n_particles:>7} {name:>9} | {cold_s:7.3f} {cold.iterations:4d} "
                    f"{cold.factorisations:4d} {s.get('increments', 0):4d} {s.get('relative_residual', 0):8.1e} "
                    f"{cold.reason:>14} {str(cold.stable):>6} {len(cold.events):5d} | {fac_s:8.4f} {cold_s / fac_s:8.1f} {peak_gib:8.2f} |")
            if not args.no_warm:
                perturbed = perturbed_chi(lattice, chi, args.perturb, smooth=not args.noise, seed=n_particles)
                warm_problem = problem.with_kappa(bond_penalty(perturbed, lattice.bonds, 2.0))
                t0 = time.perf_counter()
                warm_from = ({"warm_path": cold.stats["path_states"]} if cold.protocol == "path"
                             else {"warm_start": cold.displacements})
                warm = newton.solve(warm_problem, workspace=workspace, **warm_from, **options)
                warm_s = time.perf_counter() - t0
                line += (f" {warm_s:7.3f} {warm.iterations:3d} {warm.factorisations:3d} "
                         f"{warm_s / fac_s:8.1f} {warm.reason:>10}")
            print(line, flush=True)


if __name__ == "__main__":
    main()
