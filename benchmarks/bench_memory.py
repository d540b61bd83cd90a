"""Peak resident memory and time by phase of one large analysis, and what each phase keeps (issue 13).

For three_support_top (weak, χ = 0.3) at each size, in a child process of its own, the phases
run in order: the lattice and its scene (regions, the problem), the sensitivity filter matrix,
the tangent's assembly pattern (solvers.assembly.Workspace), one assembled tangent, CHOLMOD's
symbolic analysis, one numeric factorisation, a Newton analysis with its stability certificate
(``--protocol``, default the full-load continuation: the quasi-static path's 40 levels cost
about 40 times as long and keep one state per level, whose size is printed), and the outputs
(design.npz, an uncompressed checkpoint-sized npz, the design figure). Linux's VmHWM is reset
at the start of each phase (``/proc/self/clear_refs``), so "peak" is that phase's own high-water
mark of the whole process's resident memory, and "held" its resident memory at the end of the
phase (everything kept so far).

Run: OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_memory.py [--sizes 90x30 300x100 ...]
     [--protocol continuation|path]
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

SIZES = ["90x30", "300x100", "900x300", "1732x577"]
MIB = 2**20


def _status_kib(field: str) -> int:
    with open("/proc/self/status", encoding="ascii") as status:
        for line in status:
            if line.startswith(field + ":"):
                return int(line.split()[1])
    raise RuntimeError(f"/proc/self/status has no {field}")


def reset_peak_memory() -> None:
    """Reset the process's VmHWM to its current resident memory (Linux)."""
    with open("/proc/self/clear_refs", "w", encoding="ascii") as clear:
        clear.write("5")


def peak_memory_mib() -> float:
    """The process's resident high-water mark since the last reset, MiB."""
    return _status_kib("VmHWM") / 1024


class Phases:
    """Times each phase and reads its own peak (VmHWM after a reset) and the resident memory after it."""

    def __init__(self):
        self.rows = []

    def run(self, name: str, work):
        reset_peak_memory()
        t0 = time.perf_counter()
        value = work()
        seconds = time.perf_counter() - t0
        self.rows.append({"phase": name, "seconds": seconds, "peak_MiB": peak_memory_mib(),
                          "held_MiB": _status_kib("VmRSS") / 1024})
        return value


def measure(size: str, protocol: str, queue) -> None:
    """In a child process: every phase at one size; puts (rows, facts) on ``queue``."""
    import deto_newton as dn
    from deto_newton.filtering import SensitivityFilter
    from deto_newton.output import write_design_npz
    from deto_newton.plots import plot_design
    from solvers import newton
    from solvers.assembly import Workspace
    from solvers.linalg import load_cholmod
    from solvers.newton.model import Model

    cholmod = load_cholmod()

    nelx, nely = (int(v) for v in size.split("x"))
    phases = Phases()
    scene = phases.run("lattice, regions, problem",
                       lambda: dn.load_case("three_support_top", material="weak", nelx=nelx, nely=nely))
    problem = dn.equilibrium_problem(scene, 0.3)
    o = scene.optimization
    phases.run("filter matrix", lambda: SensitivityFilter.from_lattice(scene.lattice, o.r_min, o.beta))
    def pattern():
        built = Workspace(problem)
        built.assembler.pattern("lower")  # built on first use otherwise
        return built

    workspace = phases.run("assembly pattern", pattern)
    model = Model(problem, workspace.assembler, "lower")
    matrix = phases.run("one tangent", lambda: model.tangent(model.point(np.zeros(problem.n_dofs)), 0.0)[0])
    factor = phases.run("symbolic factor", lambda: cholmod.analyze(matrix, mode="supernodal"))
    phases.run("numeric factor", lambda: factor.cholesky_inplace(matrix))
    nnz_l = int(factor.L().nnz)
    del factor, matrix
    result = phases.run(f"Newton analysis + certificate ({protocol})",
                        lambda: newton.solve(problem, workspace=workspace, protocol=protocol, fallback=None))
    chi = np.full(problem.n_particles, 0.3)
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)

        def outputs():
            write_design_npz(out / "design.npz", chi=chi, displacements=result.displacements)
            write_design_npz(out / "checkpoint.npz", compressed=False, chi=chi, displacements=result.displacements)
            plot_design(out / "design.png", scene.lattice.positions, 0.5 * scene.lattice.diameter_mm, chi)
        phases.run("outputs (design.npz, checkpoint, figure)", outputs)
    states = result.stats.get("path_states")
    queue.put((phases.rows, {"size": size, "particles": problem.n_particles, "free_dofs": len(problem.free_dofs),
                             "nnz_L": nnz_l, "converged": result.converged, "stable": result.stable,
                             "factorisations": result.factorisations,
                             "path_states_MiB": 0.0 if states is None else states.nbytes / MIB}))


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", nargs="+", default=SIZES)
    parser.add_argument("--protocol", choices=("continuation", "path"), default="continuation")
    args = parser.parse_args()
    context = mp.get_context("spawn")
    peaks = []  # (particles, the whole run's peak MiB)
    for size in args.sizes:
        queue = context.Queue()
        child = context.Process(target=measure, args=(size, args.protocol, queue))
        child.start()
        rows, facts = queue.get()
        child.join()
        print(f"\n{facts['size']}: {facts['particles']:,} particles, {facts['free_dofs']:,} free DOFs, "
              f"nnz(L) {facts['nnz_L']:,} ({facts['nnz_L'] * 8 / MIB:,.0f} MiB of values); analysis converged "
              f"{facts['converged']}, stable {facts['stable']}, {facts['factorisations']} factorisations"
              + (f"; path states held {facts['path_states_MiB']:,.0f} MiB" if facts["path_states_MiB"] else ""))
        print(f"  {'phase':<44} {'seconds':>8} {'peak MiB':>9} {'held MiB':>9}")
        for row in rows:
            print(f"  {row['phase']:<44} {row['seconds']:>8.2f} {row['peak_MiB']:>9.0f} {row['held_MiB']:>9.0f}",
                  flush=True)
        peaks.append((facts["particles"], max(row["peak_MiB"] for row in rows)))
    print(f"\nprotocol {args.protocol}; peak = the phase's own high-water mark of the process's resident memory")
    if len(peaks) >= 2:
        (n0, m0), (n1, m1) = peaks[-2], peaks[-1]
        exponent = np.log(m1 / m0) / np.log(n1 / n0)
        total = _meminfo_mib("MemTotal")
        largest = n1 * (total / m1) ** (1.0 / exponent)
        print(f"peak memory ∝ N^{exponent:.2f} between the two largest sizes; this machine's {total / 1024:.1f} GiB "
              f"would be reached at about {largest / 1e6:.1f} million particles")


def _meminfo_mib(field: str) -> float:
    with open("/proc/meminfo", encoding="ascii") as meminfo:
        for line in meminfo:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    raise RuntimeError(f"/proc/meminfo has no {field}")


if __name__ == "__main__":
    main()
