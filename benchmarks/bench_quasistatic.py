"""The quasi-static path: what it costs against the full-load continuation, how fine its increments
must be, and how damped dynamics approach it as the ramp slows.

Run: .venv/bin/python benchmarks/bench_quasistatic.py protocols [--rows path "every level" "from rest"]
                                   # the main job: continuation against the path with warm steps, the last
                                   # level first (default) or every level, and every design from rest (~25 min)
     .venv/bin/python benchmarks/bench_quasistatic.py increments [--increments 0.1 0.05 ...] [--design FILE]
                                                                   # path increment convergence (~3 min)
     .venv/bin/python benchmarks/bench_quasistatic.py rates [--solvers fire quickmin] [--slow] [--figure docs/rates.png]
                                                                   # FIRE / quick-min ramp rates (minutes)
     .venv/bin/python benchmarks/bench_quasistatic.py settings      # one path analysis: level_rtol, snap_iterations
     .venv/bin/python benchmarks/bench_quasistatic.py shifts [--option NAME=VALUE]  # a mechanism's shift:
                                                                   # partial against full projection, and shift_cg
     .venv/bin/python benchmarks/bench_quasistatic.py trust         # trust_steps: K + σI against clipped (~5 min)
     .venv/bin/python benchmarks/bench_quasistatic.py warm [--steps 6] [--case C --material M]
                                   # the warm-started steps against each design's path from rest
     .venv/bin/python benchmarks/bench_quasistatic.py leash [--ratios 2 4 8]  # abort_off_branch: increments stopped once off the branch (~3 min per ratio)
     .venv/bin/python benchmarks/bench_quasistatic.py nudge         # the option nudge_true_tangent off and on
     .venv/bin/python benchmarks/bench_quasistatic.py leash-iterations [--values 8 12] [--option NAME=VALUE]
                                                                   # a leashed increment cut after this many
                                                                   # iterations (~5 min)
     .venv/bin/python benchmarks/bench_quasistatic.py nudge-warm-final  # the option nudge_warm_final off and on
     .venv/bin/python benchmarks/bench_quasistatic.py option --name NAME --at VALUE [VALUE ...] [--option NAME=VALUE]
                                                                   # any Newton option on the cold paths and the main job
"increments", "rates" and "settings" use the table's design of issue 10: the main job's final design under the
continuation protocol (made here in ~3 s), weak, u = 0.4 mm. ``increments --design FILE`` (an .npz with a
``chi`` array: a run's design.npz or an optimisation's checkpoint.npz, whose ``chi`` is the design it
analyses next) tables that design of the main job's scene instead, down to increment 0.00625.
"""
from __future__ import annotations

import argparse
import ast
import time

import numpy as np

import deto_newton as dn
from _cases import literal_assignments

INCREMENTS = (0.05, 0.025, 0.0125, 0.00625, 0.003125)
CASE_INCREMENTS = (0.05, 0.025, 0.0125)
RATES = (1e-4, 5e-5, 2.5e-5)
SLOW_RATES = (1.25e-5, 6.25e-6)


def main_job_scene():
    return dn.load_case("three_support_top", material="weak")


def table_design(scene) -> np.ndarray:
    """The main job's final design optimised with the full-load continuation (issue 10's table)."""
    return dn.optimize(scene, progress=False, protocol="continuation").chi


def describe(result) -> str:
    snaps = ", ".join(f"{e.kind} at {e.load_factor:.4f}" for e in result.events) or "none"
    return (f"U {result.energy:.10f} kN·mm  R {result.reaction:.7f} kN  stable {result.stable}  "
            f"{result.reason}  snaps: {snaps}")


PROTOCOLS = {  # label: (Newton protocol, optimization.warm_path, Newton options)
    "continuation": ("continuation", False, {}),
    "path": ("path", True, {}),  # the default: warm-started steps (the last level first), the final design from rest
    "every level": ("path", True, {"warm_final_first": False}),  # warm-started steps, every level solved
    "from rest": ("path", False, {}),  # every design from rest
}


def protocols(labels=None):
    """``labels``: the rows of PROTOCOLS to run (default all; "continuation" always, the ratios' base)."""
    scene = main_job_scene()
    print(f"main job ({scene.lattice.n_particles} particles, weak): the optimisation with each protocol")
    print(f"{'protocol':>13} {'steps':>6} {'reason':>10} {'time s':>8} {'fact.':>6} {'U_final kN·mm':>15} {'R kN':>9} "
          f"{'stable':>6} {'snaps':>5} {'fallback':>8} {'slowest step':>22}")
    times, factorisations = {}, {}
    for label, (protocol, warm_path, options) in PROTOCOLS.items():
        if labels and label not in labels and label != "continuation":
            continue
        t0 = time.perf_counter()
        opt = dn.optimize(scene.with_overrides(warm_path=warm_path), progress=False, protocol=protocol, **options)
        times[label] = time.perf_counter() - t0
        eq, seconds = opt.equilibrium, [r["seconds"] for r in opt.history]
        k = int(np.argmax(seconds))
        slowest = f"{k + 1}: {seconds[k]:.2f} s, {opt.history[k]['iterations']} it"
        fallback = sum("fallback" in str(r["protocol"]) for r in opt.history)
        factorisations[label] = sum(r["factorisations"] for r in opt.history) + eq.factorisations  # the final's too
        print(f"{label:>13} {len(opt.history):>6} {opt.reason:>10} {times[label]:8.1f} {factorisations[label]:6d} "
              f"{eq.energy:15.9f} "
              f"{eq.reaction:9.5f} {str(eq.stable):>6} {sum(r['snaps'] for r in opt.history):>5} {fallback:>8} "
              f"{slowest:>22}", flush=True)
    others = [label for label in times if label != "continuation"]
    print("time / continuation: " + ", ".join(f"{label} {times[label] / times['continuation']:.1f}" for label in others))
    print("factorisations / continuation's (the machine's timing aside): "
          + ", ".join(f"{label} {factorisations[label] / factorisations['continuation']:.1f}" for label in others))


def convergence_table(label: str, analyse, increments) -> None:
    print(f"\n{label}")
    print(f"{'increment':>10} {'U kN·mm':>17} {'R kN':>12} {'rel. change U':>14} {'rel. change R':>14} "
          f"{'snaps':>5} {'stable':>6} {'time s':>7}")
    previous = None
    for h in increments:
        t0 = time.perf_counter()
        res = analyse(h)
        seconds = time.perf_counter() - t0
        change = ("", "") if previous is None else (f"{abs(res.energy / previous.energy - 1):14.2e}",
                                                    f"{abs(res.reaction / previous.reaction - 1):14.2e}")
        print(f"{h:10.6f} {res.energy:17.12f} {res.reaction:12.8f} {change[0]:>14} {change[1]:>14} "
              f"{len(res.events):>5} {str(res.stable):>6} {seconds:7.2f}"
              + ("" if res.converged else f"  {res.reason}"), flush=True)
        previous = res


def increments(design: str | None = None, sizes: list[float] | None = None):
    """``sizes``: the increments of every table (default INCREMENTS for the table's design,
    INCREMENTS[1:4] for ``design``, CASE_INCREMENTS for the cases)."""
    scene = main_job_scene()
    if design is not None:
        with np.load(design) as stored:
            chi = stored["chi"]
        convergence_table(f"the design in {design}, weak",
                          lambda h: dn.analyze(scene, chi=chi, path_increment=h, estimate_eigenvalue=False),
                          sizes or INCREMENTS[1:4])
        return
    chi = table_design(scene)
    convergence_table("the table's design (main job's continuation optimum), weak",
                      lambda h: dn.analyze(scene, chi=chi, path_increment=h, estimate_eigenvalue=False),
                      sizes or INCREMENTS)
    for name in _case_names():
        case = dn.load_case(name)
        convergence_table(f"{name}, {case.material.potential}, initial design (χ = f)",
                          lambda h: dn.analyze(case, path_increment=h, estimate_eigenvalue=False),
                          sizes or CASE_INCREMENTS)


def _case_names():
    import cases

    return cases.names()


def rates(solvers, slow: bool, figure: str | None):
    scene = main_job_scene()
    chi = table_design(scene)
    reference = dn.analyze(scene, chi=chi, path_increment=INCREMENTS[-1], estimate_eigenvalue=False)
    print(f"quasi-static path, increment {INCREMENTS[-1]}: {describe(reference)}")
    rows = []
    for solver in solvers:
        for rate in RATES + (SLOW_RATES if slow else ()):
            t0 = time.perf_counter()
            res = dn.analyze(scene, chi=chi, solver=solver, rate=rate, estimate_eigenvalue=False)
            rows.append((solver, rate, res.energy, res.reaction, time.perf_counter() - t0))
            print(f"{solver:>9} rate {rate:9.3e} mm/µs: {describe(res)}  {rows[-1][-1]:.1f} s", flush=True)
    if figure:
        _plot(figure, rows, reference, solvers)


def _plot(path: str, rows, reference, solvers):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
    for solver in solvers:
        sel = [r for r in rows if r[0] == solver]
        for ax, column in zip(axes, (2, 3)):
            ax.semilogx([r[1] for r in sel], [r[column] for r in sel], "o-", label=solver)
    for ax, value, label in zip(axes, (reference.energy, reference.reaction), ("U (kN·mm)", "reaction (kN)")):
        ax.axhline(value, color="k", lw=0.8, ls="--", label="quasi-static path")
        ax.set_xlabel("ramp rate (mm/µs)")
        ax.set_ylabel(label)
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"figure: {path}")


SETTINGS = (("defaults (every level to rtol)", {}), ("levels before the last to 1e-6", {"level_rtol": 1e-6}),
            ("settles of 1000 Newton iterations", {"snap_iterations": 1000}))


def settings():
    """One cold path analysis of the table's design with each of the path's cost settings changed."""
    scene = main_job_scene()
    chi = table_design(scene)
    print("the table's design, one cold path analysis per setting")
    for label, options in SETTINGS:
        t0 = time.perf_counter()
        res = dn.analyze(scene, chi=chi, **options)
        print(f"{label:>40}: {time.perf_counter() - t0:7.1f} s  {res.iterations:5d} it  {res.factorisations:6d} fact  "
              f"L-BFGS {res.stats.get('lbfgs_iterations', 0):6d} it  {res.protocol}  {describe(res)}", flush=True)


def shifts(options: dict):
    """One cold path analysis with a mechanism's shift on partially projected tangents (the default,
    solvers.newton.tangent.SHIFT_TAUS), on the full projection only, and with CG on the unshifted
    tangent at every shifted factor (``shift_cg``; by default only after L-BFGS), on the table's
    design, the uniform design and the slender column in void of tests/test_newton.py; ``options``
    (``--option``) go to every analysis."""
    from solvers.newton import tangent

    table, uniform, column = _cold_paths()
    analyses = [("the table's design", table), ("uniform χ = 0.3", uniform),
                ("column in void, increment 0.0125", lambda **o: column(path_increment=0.0125, **o)),
                ("column in void, increment 0.025", column)]
    default = tangent.SHIFT_TAUS
    print(f"{'scene':>34} {'shift on':>18} {'time s':>7} {'it':>6} {'fact':>6} {'L-BFGS it':>9}  result")
    rules = (("partial (default)", default, False), ("full projection", (), False),
             ("partial, shift_cg", default, True))
    for label, analyse in analyses:
        for name, taus, cg in rules:
            tangent.SHIFT_TAUS = taus
            t0 = time.perf_counter()
            res = analyse(shift_cg=cg, **options)
            print(f"{label:>34} {name:>18} {time.perf_counter() - t0:7.1f} {res.iterations:6d} "
                  f"{res.factorisations:6d} {res.stats.get('lbfgs_iterations', 0):9d}  {describe(res)}", flush=True)
    tangent.SHIFT_TAUS = default


def trust():
    """Newton steps longer than the cap re-solved on K + σI (``trust_steps=True``, iteration._trust_step)
    against clipped particle by particle (the default), side by side: the column in void, the main
    job's OC step 8 warm-started from step 7's path states (the designs made here with the default
    solver), one cold path of the table's and of the uniform design, and the continuation main job."""
    from solvers import newton
    from deto_newton.analysis import analyze_problem

    scene = main_job_scene()
    island = _column_in_void()
    steps = []
    dn.optimize(scene, progress=False, max_steps=8, callback=lambda report: steps.append(report))
    step8 = dn.equilibrium_problem(scene, steps[-1].chi)
    warm = steps[-2].equilibrium.stats["path_states"]
    table = table_design(scene)
    analyses = [("column in void", lambda **o: newton.solve(island, fallback=None, estimate_eigenvalue=False, **o)),
                ("main job OC step 8, warm path", lambda **o: analyze_problem(step8, scene, warm_path=warm, fallback=None,
                                                                              estimate_eigenvalue=False, **o)),
                ("the table's design", lambda **o: dn.analyze(scene, chi=table, fallback=None, estimate_eigenvalue=False,
                                                             **o)),
                ("uniform χ = 0.3", lambda **o: dn.analyze(scene, chi=0.3, fallback=None, estimate_eigenvalue=False, **o))]
    rules = (("K + σI", True), ("clipped", False))
    print(f"{'analysis':>30} {'capped step':>12} {'time s':>7} {'it':>6} {'fact':>6} {'trust':>6} {'shifted':>7} "
          f"{'L-BFGS it':>9}  result")
    for label, analyse in analyses:
        times = {}
        for name, trust_steps in rules:
            t0 = time.perf_counter()
            res = analyse(trust_steps=trust_steps)
            times[name] = time.perf_counter() - t0
            print(f"{label:>30} {name:>12} {times[name]:7.1f} {res.iterations:6d} {res.factorisations:6d} "
                  f"{res.stats['trust_factorisations']:6d} {res.stats['shifted_steps']:7d} "
                  f"{res.stats.get('lbfgs_iterations', 0):9d}  {describe(res)}", flush=True)
        print(f"{label:>30} {'clipped / K + σI':>12} {times['clipped'] / times['K + σI']:7.2f}", flush=True)
    for name, trust_steps in rules:
        t0 = time.perf_counter()
        opt = dn.optimize(scene, progress=False, protocol="continuation", trust_steps=trust_steps)
        its = sum(int(r["iterations"]) for r in opt.history)
        facs = sum(int(r["factorisations"]) for r in opt.history)
        print(f"{'continuation main job':>30} {name:>12} {time.perf_counter() - t0:7.1f} {its:6d} {facs:6d}  "
              f"{len(opt.history)} steps, U {opt.equilibrium.energy:.10f} kN·mm", flush=True)


def _cold_paths():
    """Cold path analyses, each callable with Newton options: the main job's scene with the table's
    design and with uniform χ = 0.3, and the column in void (no fallback); no eigenvalue estimate."""
    from solvers import newton

    scene = main_job_scene()
    island = _column_in_void()
    table = table_design(scene)
    return (lambda **o: dn.analyze(scene, chi=table, estimate_eigenvalue=False, **o),
            lambda **o: dn.analyze(scene, chi=0.3, estimate_eigenvalue=False, **o),
            lambda **o: newton.solve(island, fallback=None, estimate_eigenvalue=False, **o))


def _long_fall():
    """tests/test_quasistatic.py's long fall: the quick paper plan's three_support_settlement lin
    design (tests/data/settlement_lin_quick_design.npz) under weak material at 30 × 10, no fallback."""
    from pathlib import Path

    chi = np.load(Path(__file__).parents[1] / "tests" / "data" / "settlement_lin_quick_design.npz")["chi"]
    scene = dn.load_case("three_support_settlement", material="weak", nelx=30, nely=10)
    return lambda **o: dn.analyze(scene, chi=chi, fallback=None, estimate_eigenvalue=False, **o)


def _column_in_void():
    """tests/test_newton.py's island_problem(column_half_width=1): 40 × 14 weak, χ_min but a solid
    column two particles wide under the plate and a solid disc floating in the void."""
    from deto_newton.sensitivity import bond_penalty

    scene = dn.load_case("three_support_top", material="weak", nelx=40, nely=14)
    lat = scene.lattice
    x = lat.positions[:, 0]
    chi = np.where(np.linalg.norm(lat.positions - np.array([10.0, 5.0]), axis=1) <= 3.0, 1.0, 1e-3)
    chi[np.abs(x - 0.5 * x.max()) <= 1.0] = 1.0
    problem = dn.equilibrium_problem(scene, 1.0)
    return problem.with_kappa(bond_penalty(chi, lat.bonds, scene.optimization.p))


def warm(steps: int, case: str | None, material: str | None):
    """The first OC steps of the main job (or ``case`` under ``material``): each design's state as the
    optimiser reports it (its path warm-started from the previous design's states) against the
    same design's path from rest (the definition), with the time of each."""
    scene = main_job_scene() if case is None else dn.load_case(case, material=material)
    reported = []
    dn.optimize(scene, progress=False, max_steps=steps,
                callback=lambda report: reported.append((report.chi.copy(), report.equilibrium)))
    print(f"{scene.name} {scene.material.potential}, first {steps} OC steps: the optimiser's warm path against "
          f"each design's path from rest")
    print(f"{'step':>4} {'U warm kN·mm':>14} {'snaps':>5} {'s':>6} {'U from rest':>14} {'snaps':>5} {'s':>6} "
          f"{'rel. difference':>15}")
    for step, (chi, result) in enumerate(reported, start=1):
        t0 = time.perf_counter()
        cold = dn.analyze(scene, chi=chi, estimate_eigenvalue=False)
        seconds = time.perf_counter() - t0
        print(f"{step:>4} {result.energy:14.9f} {len(result.events):>5} {result.seconds:6.1f} {cold.energy:14.9f} "
              f"{len(cold.events):>5} {seconds:6.1f} {abs(result.energy / cold.energy - 1):15.2e}", flush=True)


def _paper_materials() -> dict:
    """Case -> the materials the paper uses for it (deto_newton.paper.plan); lin for the other cases."""
    from deto_newton.paper.plan import BEAM, GRID_MATERIALS, SETTLEMENT, TOP, TOP_MATERIALS

    return {TOP: TOP_MATERIALS, SETTLEMENT: GRID_MATERIALS, BEAM: GRID_MATERIALS,
            **{name: ("lin",) for name in _case_names() if name not in (TOP, SETTLEMENT, BEAM)}}


def _cold_analyses():
    """(label, analyse(**Newton options)) of the cold paths the solver options are compared on: the
    column in void, the uniform and the table's design of the main job, the long fall of the quick
    plan's settlement lin design under weak, and every case's initial design (χ = f) with each
    material the paper uses for it."""
    table, uniform, column = _cold_paths()
    analyses = [("column in void", column), ("main job, uniform χ = 0.3", uniform),
                ("main job, the table's design", table), ("settlement lin quick design, weak", _long_fall())]
    for name, materials in _paper_materials().items():
        analyses += [(f"{name} {material}, χ = f",
                      lambda case=dn.load_case(name, material=material), **o:
                      dn.analyze(case, estimate_eigenvalue=False, **o))
                     for material in materials]
    return analyses


def nudge():
    """The option nudge_true_tangent off (default) and on: the cold paths of :func:`_cold_analyses`,
    then the main job's optimisation."""
    print(f"{'analysis':>40} {'nudge':>5} {'time s':>7} {'it':>6} {'fact.':>6} {'nudged':>6} {'snaps':>5}  U kN·mm, "
          f"relative change of U and R against off")
    for label, analyse in _cold_analyses():
        off = None
        for on in (False, True):
            t0 = time.perf_counter()
            res = analyse(nudge_true_tangent=on)
            seconds = time.perf_counter() - t0
            off = off or res
            print(f"{label:>40} {'on' if on else 'off':>5} {seconds:7.1f} {res.iterations:6d} {res.factorisations:6d} "
                  f"{res.stats['nudged_steps']:6d} {len(res.events):5d}  {_against(res, off)}", flush=True)
    _main_job_with("solver.newton.nudge_true_tangent", [False, True])


def nudge_warm_final():
    """The option nudge_warm_final off and on (the default): the stored warm last level of the main
    job's OC step 8 (tests/data/main_job_step8_warm_final.npz), then the main job's optimisation."""
    from pathlib import Path

    from solvers.newton.options import NewtonOptions
    from solvers.newton.quasistatic import path_levels

    with np.load(Path(__file__).parents[1] / "tests" / "data" / "main_job_step8_warm_final.npz") as saved:
        chi, final = saved["chi"], saved["warm_final"]
    warm = np.full((len(path_levels(NewtonOptions().path_increment)), final.size), np.nan)
    warm[-1] = final
    scene = main_job_scene()
    print(f"main job's OC step 8, its warm last level: {'nudge':>5} {'time s':>7} {'it':>4} {'fact.':>5} {'levels':>6}  U kN·mm")
    for on in (False, True):
        t0 = time.perf_counter()
        res = dn.analyze(scene, chi=chi, warm_path=warm, estimate_eigenvalue=False, nudge_warm_final=on)
        print(f"{'':>42}{'on' if on else 'off':>5} {time.perf_counter() - t0:7.2f} {res.iterations:4d} "
              f"{res.factorisations:5d} {res.stats['levels_solved']:6d}  {res.energy:.12g}", flush=True)
    _main_job_with("solver.newton.nudge_warm_final", [False, True])


def leash(ratios):
    """Cold paths with ``abort_off_branch`` off (each increment converged, then tested for having
    left the branch) and on (the default: stopped once an iterate is LEASH_RATIO predictor steps
    from the predictor; ``ratios``: the values of LEASH_RATIO to run), side by side: the column in
    void, the uniform and the table's design of the main job, and every case's initial design
    (χ = f) with each material the paper uses for it."""
    from solvers.newton import quasistatic

    default = quasistatic.LEASH_RATIO
    print(f"{'analysis':>40} {'leash':>6} {'time s':>7} {'it':>6} {'left-branch':>11} {'snaps':>5}  U kN·mm, "
          f"relative change of U and R against off")
    for label, analyse in _cold_analyses():
        off = None
        for ratio in (None, *ratios):
            quasistatic.LEASH_RATIO = default if ratio is None else ratio
            t0 = time.perf_counter()
            res = analyse(abort_off_branch=ratio is not None)
            seconds = time.perf_counter() - t0
            off = off or res
            left = res.stats["increment_failures"].get("left-branch", 0)
            print(f"{label:>40} {'off' if ratio is None else f'{ratio:g}':>6} {seconds:7.1f} {res.iterations:6d} "
                  f"{left:11d} {len(res.events):5d}  {_against(res, off)}", flush=True)
    quasistatic.LEASH_RATIO = default


def leash_iterations(values, options):
    """Cold paths with the option leash_iterations at 0 (a leashed increment runs up to
    max_increment_iterations) and at each of ``values`` (the default is 12), then the main job's
    optimisation with each: :func:`option_rows`."""
    option_rows("leash_iterations", [0, *[v for v in values if v != 0]], options)


def option_rows(name: str, values, options):
    """The cold paths of :func:`_cold_analyses` with the Newton option ``name`` at each of
    ``values`` (the first is the base the changes are measured against), then the main job's
    optimisation with each. ``options``: Newton options for every analysis and run."""
    print(f"{'analysis':>40} {name:>16} {'time s':>7} {'it':>6} {'fact.':>6} {'accepted':>8} {'left-branch':>11} "
          f"{'crawled':>7} {'snaps':>5}  U kN·mm, relative change of U and R against {values[0]}")
    for label, analyse in _cold_analyses():
        base = None
        for value in values:
            t0 = time.perf_counter()
            res = analyse(**{name: value}, **options)
            seconds = time.perf_counter() - t0
            base = base or res
            failures = res.stats["increment_failures"]
            print(f"{label:>40} {str(value):>16} {seconds:7.1f} {res.iterations:6d} {res.factorisations:6d} "
                  f"{res.stats.get('accepted_solves', 0):8d} {failures.get('left-branch', 0):11d} "
                  f"{failures.get('crawled', 0):7d} {len(res.events):5d}  {_against(res, base)}", flush=True)
    _main_job_with(f"solver.newton.{name}", values, options)


def _against(res, base) -> str:
    """A cold path's U, the relative change of U and R against ``base``, its reason and stability."""
    return (f"{res.energy:.12g}  {abs(res.energy / base.energy - 1):.1e} {abs(res.reaction / base.reaction - 1):.1e}  "
            f"{res.reason}, stable {res.stable}")


def _main_job_with(setting: str, values, options=None):
    """The main job's optimisation with ``setting`` at each of ``values`` (the first is the base);
    ``options``: further Newton options."""
    scene = main_job_scene().with_overrides(**{f"solver.newton.{k}": v for k, v in (options or {}).items()})
    print(f"\nmain job, {setting}: {'value':>6} {'steps':>5} {'time s':>7} {'it':>6} {'fact.':>6} "
          f"{'U_final kN·mm':>15}  largest relative difference of a step's U against {values[0]}")
    base = None
    for value in values:
        t0 = time.perf_counter()
        opt = dn.optimize(scene.with_overrides(**{setting: value}), progress=False)
        seconds = time.perf_counter() - t0
        energies = np.array([r["energy"] for r in opt.history])
        base = energies if base is None else base
        difference = np.max(np.abs(energies / base - 1)) if len(energies) == len(base) else np.nan
        print(f"{'':>{len(setting) + 10}}{str(value):>6} {len(opt.history):>5} {seconds:7.1f} "
              f"{sum(r['iterations'] for r in opt.history):6d} {sum(r['factorisations'] for r in opt.history):6d} "
              f"{opt.equilibrium.energy:15.9f}  {difference:.1e}", flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("part", choices=("protocols", "increments", "rates", "settings", "shifts", "trust",
                                           "warm", "leash", "nudge", "leash-iterations", "nudge-warm-final",
                                           "option"))
    parser.add_argument("--rows", nargs="+", choices=[label for label in PROTOCOLS if label != "continuation"],
                        help="protocols: the rows besides continuation (default all)")
    parser.add_argument("--solvers", nargs="+", default=["fire", "quickmin"], choices=["fire", "quickmin"],
                        help="rates: the damped-dynamics solvers to sweep")
    parser.add_argument("--slow", action="store_true", help="rates: also 1.25e-5 and 6.25e-6 mm/µs")
    parser.add_argument("--figure", help="rates: write energy and reaction against rate to this PNG")
    parser.add_argument("--design", help="increments: an .npz with a chi array to table instead (see above)")
    parser.add_argument("--increments", type=float, nargs="+", help="increments: the path increments to table")
    parser.add_argument("--steps", type=int, default=6, help="warm: OC steps of the main job")
    parser.add_argument("--case", help="warm: another case than the main job's (with --material)")
    parser.add_argument("--material", default="weak", help="warm: the material of --case (default weak)")
    parser.add_argument("--ratios", type=float, nargs="+", default=[4.0],
                        help="leash: values of solvers.newton.quasistatic.LEASH_RATIO to run (default 4, the default)")
    parser.add_argument("--values", type=int, nargs="+", default=[8, 12],
                        help="leash-iterations: the option's values to run besides 0 (the default)")
    parser.add_argument("--option", action="append", default=[], metavar="NAME=VALUE",
                        help="shifts, leash-iterations, option: a Newton option for every analysis (a Python literal)")
    parser.add_argument("--name", help="option: the Newton option to compare")
    parser.add_argument("--at", nargs="+", metavar="VALUE",
                        help="option: its values (Python literals), the first the base")
    args = parser.parse_args()
    options = literal_assignments(args.option)
    if args.part == "protocols":
        protocols(args.rows)
    elif args.part == "increments":
        increments(args.design, args.increments)
    elif args.part == "settings":
        settings()
    elif args.part == "shifts":
        shifts(options)
    elif args.part == "trust":
        trust()
    elif args.part == "warm":
        warm(args.steps, args.case, args.material)
    elif args.part == "leash":
        leash(args.ratios)
    elif args.part == "nudge":
        nudge()
    elif args.part == "leash-iterations":
        leash_iterations(args.values, options)
    elif args.part == "nudge-warm-final":
        nudge_warm_final()
    elif args.part == "option":
        if not args.name or not args.at:
            parser.error("option needs --name NAME and --at VALUE [VALUE ...]")
        option_rows(args.name, [ast.literal_eval(v) for v in args.at], options)
    else:
        rates(args.solvers, args.slow, args.figure)


if __name__ == "__main__":
    main()
