"""Replay the equilibrium analysis of the OC step after a checkpoint, with Newton's notes.

Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/replay_step.py CHECKPOINT CASE MATERIAL
     [--option NAME=VALUE ...] [--iterations FIRST:LAST] [--report-from LAMBDA] [--nelx N --nely N]

CHECKPOINT is a ``checkpoint.npz`` written by ``deto run`` or ``bench_paper_runs.py`` (the
design to analyse next and the last path's states, the warm path). Prints every Newton note
with the time and iteration count at which it came (the tangent's factorisation notes only
counted), the iteration lines FIRST..LAST, and, at the first level that runs out of
``max_increment_iterations`` (from ``--report-from`` on), the free DOFs with the largest residuals there (with χ and the
particle's position): where a level crawls and what holds it back. The FIRE fallback is off,
so a failure is Newton's own.
"""
import argparse
import time

import numpy as np

import deto_newton as dn
import solvers.newton.iteration as iteration
from deto_newton.analysis import analyze_problem
from deto_newton.scene import equilibrium_problem
from _cases import lattice_size, literal_assignments

RESIDUAL_ROWS = 8


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint")
    parser.add_argument("case")
    parser.add_argument("material")
    parser.add_argument("--nelx", type=int, help="the lattice size the run used, if not the case's")
    parser.add_argument("--nely", type=int)
    parser.add_argument("--option", action="append", default=[], metavar="NAME=VALUE",
                        help="a Newton option (the value is a Python literal)")
    parser.add_argument("--iterations", default="0:0", metavar="FIRST:LAST",
                        help="iteration lines to print (LAST = -1: to the end; default none)")
    parser.add_argument("--report-from", type=float, default=0.0, metavar="LAMBDA",
                        help="the residual report at the first level from this load factor on that runs out")
    args = parser.parse_args()
    options = literal_assignments(args.option)
    first, last = (int(x) for x in args.iterations.split(":"))
    scene = dn.load_case(args.case, material=args.material, **lattice_size(args.nelx, args.nely))
    with np.load(args.checkpoint) as saved:
        step, chi = int(saved["step"]), saved["chi"].copy()
        warm = saved["path_states"].copy() if "path_states" in saved else None
    problem = equilibrium_problem(scene, chi)
    print(f"step {step + 1} of {args.case} {args.material}: {problem.n_particles} particles, "
          f"warm path {None if warm is None else warm.shape}")

    seen = {"iterations": 0, "tangent_notes": 0, "reported": False, "point": None, "model": None}
    original_line_search = iteration.line_search

    def line_search(model, point, *rest, **keywords):  # keeps the last iterate for the residual report
        trial, alpha, backtracks = original_line_search(model, point, *rest, **keywords)
        seen["point"], seen["model"] = (trial if trial is not None else point), model
        return trial, alpha, backtracks

    iteration.line_search = line_search
    started = time.perf_counter()

    def log(line: str):
        if not line.startswith("newton:"):
            seen["iterations"] += 1
            if first <= seen["iterations"] and (last < 0 or seen["iterations"] <= last):
                print(line)
            return
        if "tangent (tau" in line:
            seen["tangent_notes"] += 1
            return
        print(f"[{time.perf_counter() - started:7.1f} s, iteration {seen['iterations']:6d}] {line}")
        level_failed = "failed (max-increment" in line and "load factor " in line
        failed_at = float(line.split("load factor ", 1)[1].split()[0]) if level_failed else None
        if failed_at is not None and failed_at >= args.report_from and not seen["reported"] \
                and seen["point"] is not None:
            seen["reported"] = True
            _report_residual(seen["model"], seen["point"], chi, problem)

    result = analyze_problem(problem, scene, warm_path=warm, estimate_eigenvalue=False, log=log,
                             fallback=None, **options)
    print(f"{result.reason}: U {result.energy:.9g} kN·mm, reaction {result.reaction:.6g} kN, "
          f"load factor {result.stats.get('load_factor')}, {len(result.events)} event(s), "
          f"{result.iterations} iterations, {result.factorisations} factorisations "
          f"({seen['tangent_notes']} tangent notes), L-BFGS {result.stats.get('lbfgs_iterations', 0)}, "
          f"{result.stats.get('accepted_solves', 0)} accepted at the acceptable residual, "
          f"{time.perf_counter() - started:.1f} s")


def _report_residual(model, point, chi, problem):
    residual = np.zeros(problem.n_dofs)
    residual[model.free] = model.residual(point)[model.free]
    scale = model.force_scale(point)
    print(f"    last iterate: max|r_f| {np.max(np.abs(residual)):.3e} kN, force scale {scale:.4g} kN "
          f"(relative {np.max(np.abs(residual)) / scale:.3e}); largest residuals:")
    for dof in np.argsort(-np.abs(residual))[:RESIDUAL_ROWS]:
        i = int(dof) // 2
        x, y = problem.positions[i]
        print(f"      particle {i:5d} ({'xy'[dof % 2]}) r {residual[dof]:+.3e} kN, χ {chi[i]:.3g}, at ({x:.1f}, {y:.1f}) mm")


if __name__ == "__main__":
    main()
