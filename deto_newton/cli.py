"""The `deto` command line: run an optimisation, list the cases, analyse a design."""
from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path


import numpy as np

import cases

from solvers.registry import solver_names

from .analysis import analyze, describe_equilibrium, solver_spec
from .errors import SceneError
from .heartbeat import Heartbeat
from .oc import OptimalityCriteriaError
from .optimize import optimize
from .output import read_design_npz
from .plots import plot_force_displacement
from .potentials import potential_names
from .resample import carried_design
from .run_output import (LAST_STEP_GAP_NOTE, PATH_POINTS, fallback_steps, force_displacement, last_level_steps,
                         last_step_gap, write_run, write_step_dump)
from .scene import load_case
from . import paper, study, sweep


def _warm_text(opt) -> str:
    """"; OC steps warm-started ..." when the steps' paths started from the previous design's levels."""
    if not opt.stats.get("warm_path"):
        return ""
    alone = last_level_steps(opt.history)
    return (f"; OC steps warm-started on the previous design's path levels ({alone} of {len(opt.history)} "
            f"by their last level alone), the final design loaded from rest")


def _gap_text(opt) -> str:
    """"; the last OC step's state ..." when its U_tot is more than LAST_STEP_GAP_NOTE from the final design's."""
    gap = last_step_gap(opt)
    if gap is None or gap["relative_to_final"] is None or abs(gap["relative_to_final"]) <= LAST_STEP_GAP_NOTE:
        return ""
    return (f"; the last OC step's state had U_tot {gap['energy_kN_mm']:.6e} kN·mm, "
            f"{gap['relative_to_final']:+.1%} against the final design's (summary.json: last_step)")


def _fallback_text(opt) -> str:
    """"; step(s) ... finished by the FIRE fallback" when some OC step's analysis was not on the run's protocol."""
    steps = fallback_steps(opt.history)
    if not steps:
        return ""
    listed = ", ".join(map(str, steps[:10])) + (", ..." if len(steps) > 10 else "")
    return (f"; {len(steps)} of {len(opt.history)} steps finished by the FIRE fallback, not on the "
            f"{opt.stats.get('protocol')} (step {listed}: history.csv)")


class CommandError(Exception):
    """Bad command-line input: printed as one line, exit status 2."""


def _parse_sets(pairs: list[str]) -> dict:
    overrides = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise CommandError(f"--set {pair!r}: expected key=value, e.g. --set optimization.f=0.35")
        overrides[key.strip()] = value.strip()
    return overrides


def _load(args) -> object:
    overrides = _parse_sets(args.set)
    if args.material is not None:
        overrides["material"] = args.material
    return load_case(args.case, **overrides)


def _cmd_cases(args) -> int:
    for name in cases.names():
        scene = load_case(name)
        lat = scene.lattice
        print(f"{name:26s} {lat.nelx}x{lat.nely} ({lat.n_particles} particles), "
              f"f={scene.optimization.f}, {scene.material.potential}: {scene.description}")
    return 0


def _cmd_run(args) -> int:
    if args.max_steps is not None and args.max_steps < 1:
        raise CommandError(f"--max-steps {args.max_steps}: must be a positive number of steps")
    scene = _load(args)
    material = scene.material.potential
    out = Path(args.out) if args.out else Path("runs") / f"{Path(args.case).stem}-{material}-{args.solver}"
    out.mkdir(parents=True, exist_ok=True)
    print(f"deto: {scene.name}, {scene.lattice.n_particles} particles, material {material}, "
          f"solver {args.solver}, output {out}", flush=True)
    if args.dump_every is not None and args.dump_every < 1:
        raise CommandError(f"--dump-every {args.dump_every}: must be a positive number of steps")

    def dump_step(report):
        if args.dump_every and report["step"] % args.dump_every == 0:
            write_step_dump(out, scene, report["step"], report.chi, report.equilibrium)

    opt = optimize(scene, solver=args.solver, checkpoint=out / "checkpoint.npz", resume=args.resume,
                   progress=not args.quiet, max_steps=args.max_steps, callback=dump_step)
    if opt.equilibrium is None:
        raise CommandError(f"the first equilibrium failed; nothing to write ({opt.reason})")
    files = write_run(out, scene, opt, args.solver, {"max_steps": args.max_steps})
    if not opt.converged:
        state = f"stopped: {opt.reason}"
    else:  # by the χ test ("converged") or another stop rule, named
        state = "converged" if opt.reason == "converged" else f"converged ({opt.reason})"
    eq = opt.equilibrium
    print(f"deto: {state} after {len(opt.history)} steps in {opt.seconds:.1f} s; "
          f"U_tot = {eq.energy:.6e} kN·mm, reaction {eq.reaction:.4g} kN; {describe_equilibrium(eq)}"
          f"{_warm_text(opt)}{_gap_text(opt)}{_fallback_text(opt)}")
    print(f"deto: figures in {out}: " + ", ".join(Path(files[k]).name for k in files if k.endswith("_png")))
    return 0 if opt.reason != "equilibrium-failed" else 1


def _cmd_analyze(args) -> int:
    scene = _load(args)
    chi = _design(args, scene)
    curve = {"path_points": np.linspace(0.0, 1.0, PATH_POINTS)} if solver_spec(args.solver).takes_path_points else {}
    beat = Heartbeat(lambda line: print(f"deto: {line}", file=sys.stderr, flush=True), "analysis")
    result = analyze(scene, chi=chi, solver=args.solver, trace_path=True, callback=beat, **curve)
    disp, reaction = force_displacement(result)
    print(f"deto: {scene.name}, material {scene.material.potential}, solver {args.solver}: "
          f"{result.reason}, U_tot = {result.energy:.6e} kN·mm, reaction = {result.reaction:.6g} kN; "
          f"{describe_equilibrium(result)}")
    print(f"{'displacement_mm':>16} {'reaction_kN':>14}")
    for d, r in zip(disp, reaction):
        print(f"{d:16.6g} {r:14.6g}")
    if args.plot:
        plot_force_displacement(Path(args.plot), [(scene.material.potential, disp, reaction)])
        print(f"deto: force–displacement curve in {args.plot}")
    return 0 if result.converged else 1


def _study_scene(args):
    scene = _load(args)
    out = Path(args.out) if args.out else Path("runs") / f"study-{args.study}-{scene.name}-{scene.material.potential}"
    command = shlex.join(["deto", "study", args.study, args.case]
                         + (["--material", args.material] if args.material else [])
                         + [f"--set={pair}" for pair in args.set]
                         + (["--design", args.design] if getattr(args, "design", None) else [])
                         + ["--out", str(out)] + (["--quick"] if args.quick else []))
    print(f"deto: study {args.study} of {scene.name} ({scene.n_particles} particles, {scene.material.potential}), "
          f"plan {'quick' if args.quick else 'full'}, output {out}", flush=True)
    return scene, out, command


def _design(args, scene):
    """χ of ``--design`` (None without it), carried onto the scene's lattice with ``--resample``."""
    if not args.design:
        return None
    data = read_design_npz(args.design)
    if "chi" not in data:
        raise CommandError(f"--design {args.design}: the file has no 'chi' array")
    chi = data["chi"]
    if chi.shape == (scene.n_particles,):
        return chi
    if not getattr(args, "resample", False):
        hint = " or --resample to interpolate it" if hasattr(args, "resample") else ""
        raise CommandError(f"--design {args.design}: chi has shape {chi.shape}; the scene {scene.name} "
                           f"needs ({scene.n_particles},), one value per particle (--set nelx=.. nely=.. to match"
                           f"{hint})")
    return carried_design(data, scene.lattice.positions, scene.optimization.chi_min)


def _cmd_study_accuracy(args) -> int:
    scene, out, command = _study_scene(args)
    plan = study.PLANS["quick" if args.quick else "full"]
    result = study.accuracy_study(scene, plan, _design(args, scene))
    files = study.write_accuracy(out, result, command)
    failed = [text for holds, text in result.facts.values() if not holds]
    print(f"deto: accuracy study done in {result.seconds:.0f} s; " + ", ".join(str(f) for f in files.values())
          + "".join(f"\ndeto: does not hold: {text}" for text in failed))
    return 0


def _cmd_study_effects(args) -> int:
    scene, out, command = _study_scene(args)
    result = study.effects_study(scene, **study.EFFECTS_PLANS["quick" if args.quick else "full"])
    files = study.write_effects(out, result, command)
    print(f"deto: effects study done in {result.seconds:.0f} s; " + ", ".join(str(f) for f in files.values()))
    return 0


def _cmd_sweep(args) -> int:
    _check_workers(args)
    tasks = sweep.load_spec(args.spec)
    out = Path(args.out) if args.out else Path("runs") / f"sweep-{Path(args.spec).stem}"
    where = "serially" if args.serial else (f"on the Dask scheduler {args.scheduler}" if args.scheduler
                                            else f"on a local Dask cluster of {args.workers or 2} workers")
    print(f"deto: sweep {args.spec}: {len(tasks)} tasks, {where}, output {out}", flush=True)
    records = sweep.run_sweep(tasks, out, serial=args.serial, scheduler=args.scheduler, workers=args.workers)
    return _sweep_summary(records, out)


def _cmd_paper(args) -> int:
    _check_workers(args)
    if args.max_steps is not None and args.max_steps < 1:
        raise CommandError(f"--max-steps {args.max_steps}: must be a positive number of steps")
    plan = paper.PLANS["quick" if args.quick else "full"]
    if args.max_steps is not None:
        plan = plan.capped(args.max_steps)
    tasks = paper.paper_tasks(plan)
    out = Path(args.out) if args.out else Path("runs") / f"paper-{plan.name}"
    command = shlex.join(["deto", "paper", "--out", str(out)] + (["--quick"] if args.quick else [])
                         + (["--max-steps", str(args.max_steps)] if args.max_steps else [])
                         + (["--report-only"] if args.report_only else [])
                         + [word for pattern in args.only or () for word in ("--only", pattern)])
    print(f"deto: the paper's Section 3 ({plan.name} plan): {len(tasks)} tasks, output {out}", flush=True)
    started = time.perf_counter()
    chosen = tasks if not args.only else sweep.selected(tasks, args.only)
    if args.only:
        print(f"deto: --only: {len(chosen)} of the {len(tasks)} tasks (with the runs they read designs from)")
    ran = [] if args.report_only else sweep.run_sweep(chosen, out, serial=args.serial, scheduler=args.scheduler,
                                                       workers=args.workers)
    if args.report_only or args.only:  # the report covers every task finished in --out
        by_name = {r["name"]: r for r in ran}
        records = [by_name.get(r["name"], r) for r in sweep.finished_records(tasks, out)]
        sweep.write_table(out, tasks, {r["name"]: r for r in records})
    else:
        records = ran
    report = paper.write_report(out, plan, tasks, records, command, time.perf_counter() - started,
                                timed=not (args.report_only or args.only))
    print(f"deto: report in {report}")
    return _sweep_summary(records if args.report_only else ran, out)


def _check_workers(args) -> None:
    if args.workers is not None and args.workers < 1:
        raise CommandError(f"--workers {args.workers}: must be a positive number of worker processes")


def _sweep_summary(records: list[dict], out: Path) -> int:
    """Print the sweep's last lines (every task that did not finish, with its reason); exit status."""
    unfinished = [r for r in records if r["status"] != "done"]
    print(f"deto: {len(records) - len(unfinished)} of {len(records)} tasks done; table in {out / 'sweep.csv'}")
    for record in unfinished:
        print(f"deto: {record['name']} {record['status']}: {record.get('error')}")
    return 1 if unfinished else 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="deto", description="Discrete Element Topology Optimisation with sparse Newton.")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("cases", help="list the built-in cases").set_defaults(func=_cmd_cases)

    def common(p):
        p.add_argument("case", help="case name (see `deto cases`), a TOML scene or a DETO2D .dat file")
        p.add_argument("--material", choices=potential_names(), help="bond potential (overrides the case)")
        p.add_argument("--solver", choices=solver_names(), default="newton")
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a scene setting, e.g. --set optimization.f=0.35 (repeatable)")

    run = sub.add_parser("run", help="optimise a case and write its results and figures")
    common(run)
    run.add_argument("--out", help="output folder (default runs/CASE-MATERIAL-SOLVER)")
    run.add_argument("--max-steps", type=int, help="cap on optimisation steps")
    run.add_argument("--resume", action="store_true", help="continue from the output folder's checkpoint")
    run.add_argument("--dump-every", type=int, metavar="N",
                     help="also write dump.STEP.txt every N optimisation steps (OVITO reads dump.*.txt)")
    run.add_argument("--quiet", action="store_true", help="no per-step progress")
    run.set_defaults(func=_cmd_run)

    ana = sub.add_parser("analyze", help="one equilibrium and its force–displacement curve")
    common(ana)
    ana.add_argument("--design", help="design.npz of an earlier run (default: chi = f everywhere)")
    ana.add_argument("--resample", action="store_true",
                     help="interpolate --design onto this scene's lattice when its size differs "
                          "(both put on the unit square; deto_newton.resample)")
    ana.add_argument("--plot", help="write the force–displacement curve to this PNG")
    ana.set_defaults(func=_cmd_analyze)

    studies = sub.add_parser("study", help="what accuracy costs in time; what each effect costs")
    kinds = studies.add_subparsers(dest="study", required=True)
    for name, func, text in (("accuracy", _cmd_study_accuracy, "Newton against FIRE and quick-min: error against time"),
                             ("effects", _cmd_study_effects, "the cost of each effect, with and without")):
        p = kinds.add_parser(name, help=text)
        p.add_argument("case", nargs="?", default="three_support_top", help="case name, TOML or DETO2D file "
                                                                            "(default three_support_top)")
        p.add_argument("--material", choices=potential_names(), help="bond potential (overrides the case)")
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a scene setting, e.g. --set nelx=45 --set nely=15 (repeatable)")
        p.add_argument("--out", help="output folder (default runs/study-STUDY-CASE-MATERIAL)")
        p.add_argument("--quick", action="store_true", help="the quick plan (a few minutes)")
        if name == "accuracy":
            p.add_argument("--design", help="design.npz whose chi is the optimised design (default: a short "
                                            "optimisation)")
        p.set_defaults(func=func)
    swp = sub.add_parser("sweep", help="run the optimisations and evaluations of a sweep file (on Dask)")
    swp.add_argument("spec", help="sweep file (TOML: [defaults], [[run]], [[evaluate]]; see deto_newton.sweep.tasks)")
    _add_cluster_options(swp, "runs/sweep-SPEC")
    swp.set_defaults(func=_cmd_sweep)

    pap = sub.add_parser("paper", help="every optimisation and cross-evaluation of the paper's Section 3, "
                                       "with a report beside the paper's numbers")
    pap.add_argument("--quick", action="store_true", help="small lattices and few OC steps (a few minutes)")
    pap.add_argument("--max-steps", type=int, metavar="N", help="cap every optimisation at N OC steps")
    pap.add_argument("--report-only", action="store_true",
                     help="write the report from the tasks finished in --out, running nothing")
    pap.add_argument("--only", action="append", metavar="PATTERN",
                     help="run only the tasks whose name matches (shell pattern, repeatable) and the runs they "
                          "read designs from; the report covers every task finished in --out")
    _add_cluster_options(pap, "runs/paper-PLAN")
    pap.set_defaults(func=_cmd_paper)
    return parser


def _add_cluster_options(p, default_out: str) -> None:
    p.add_argument("--out", help=f"output folder (default {default_out}); a rerun skips finished tasks")
    p.add_argument("--serial", action="store_true", help="run the tasks one after another in this process")
    p.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler (its workers must see --out)")
    p.add_argument("--workers", type=int, metavar="N", help="workers of the local Dask cluster (default 2)")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (SceneError, CommandError, OptimalityCriteriaError, FileNotFoundError, ValueError,
            sweep.DaskUnavailable) as exc:
        print(f"deto: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("deto: interrupted; finished steps are in the checkpoint (use --resume)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
