"""The study's output folder: runs.csv (every run), figures (Matplotlib Agg) and summary.md,
each written atomically."""
from __future__ import annotations

import subprocess
from pathlib import Path

from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

from ..output import atomic_write, package_versions, write_history_csv
from ..analysis import describe_equilibrium, stability_label
from .accuracy import BRANCH_RTOL, POLISH_RTOL, relative
from .fronts import ERRORS, pareto_front, times_to_reach
from .optimisation import SOLID

LEVELS = (1e-4, 1e-6, 1e-8, 1e-10)
TITLES = {"energy_error": "against the quasi-static reference", "own_energy_error": "against its own branch"}
ERROR_FLOOR = 1e-16  # errors of exactly 0 are drawn here on the log axes
COLOURS = {"newton": "tab:blue", "fire": "tab:orange", "quickmin": "tab:green"}
DPI = 150


def _save(fig: Figure, path: Path) -> Path:
    return atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=DPI), binary=True)


def provenance() -> str:
    """The commit the study ran at, and whether its code (not its output) had changes."""
    def git(*args):
        try:
            return subprocess.run(["git", *args], capture_output=True, text=True, timeout=10,
                                  cwd=Path(__file__).parent).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    commit = git("rev-parse", "--short", "HEAD") or "unknown"
    changed = git("status", "--porcelain", "--untracked-files=no", "--", "../deto_newton", "../solvers", "../cases")
    versions = ", ".join(f"{k} {v}" for k, v in package_versions().items() if v)
    return f"commit {commit}" + (" with uncommitted changes" if changed else "") + f"; {versions}"


def plot_error_against_time(path: Path, rows: list[dict]) -> Path:
    """Log–log error against wall time: every run as a point, one Pareto front per solver.

    One row of panels per design; columns: error against the reference, against the run's own
    branch."""
    designs = list(dict.fromkeys(r["design"] for r in rows))
    fig = Figure(figsize=(11, 4.2 * len(designs)), dpi=DPI, layout="constrained")
    axes = fig.subplots(len(designs), len(ERRORS), squeeze=False)
    for i, design in enumerate(designs):
        for j, error in enumerate(ERRORS):
            ax = axes[i][j]
            for solver in dict.fromkeys(r["solver"] for r in rows):
                own = [r for r in rows if r["design"] == design and r["solver"] == solver
                       and r.get(error) is not None]
                if not own:
                    continue
                colour = COLOURS.get(solver)
                ax.scatter([r["seconds"] for r in own], [max(r[error], ERROR_FLOOR) for r in own], s=14,
                           color=colour, alpha=0.35)
                front = pareto_front(own, error)
                ax.step([r["seconds"] for r in front], [max(r[error], ERROR_FLOOR) for r in front],
                        where="post", color=colour, marker="o", markersize=4, label=solver)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.set_xlabel("wall time per analysis (s)")
            ax.set_ylabel("relative error in U")
            ax.set_title(f"{design} design, error {TITLES[error]}", fontsize=10)
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=8)
    return _save(fig, path)


def plot_scaling(path: Path, rows: list[dict], exponents: dict) -> Path:
    """Log–log time per analysis against N, one line per setting, with its fitted exponent."""
    fig = Figure(figsize=(6.4, 4.4), dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    for label in dict.fromkeys(r["setting"] for r in rows):
        own = [r for r in rows if r["setting"] == label]
        slope = exponents.get(label)
        shown = label + (f" (N^{slope:.2f})" if slope is not None else "")
        ax.plot([r["n_particles"] for r in own], [r["seconds"] for r in own], marker="o",
                color=COLOURS.get(own[0]["solver"]), label=shown)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("particles N")
    ax.set_ylabel("wall time per analysis (s)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _num(value, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def _state(row: dict) -> str:
    return f"{row['protocol']}, {stability_label(row['stable'])}"


def _table(header: list[str], lines: list[list]) -> list[str]:
    return (["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
            + ["| " + " | ".join(_num(v) if not isinstance(v, str) else v for v in line) + " |" for line in lines])


def _ratio_cell(seconds: float | None, newton: float | None) -> str:
    if newton is None:
        return "– (Newton did not reach it)"
    return "∞ (not reached)" if seconds is None else _num(seconds / newton)


def _ratio_lines(rows: list[dict], error: str) -> list[str]:
    table = times_to_reach(rows, error, LEVELS)
    others = [s for s in table[0]["times"] if s != "newton"] if table else []
    header = ["error ≤", "newton s"] + [f"{s} s" for s in others] + [f"{s} ÷ newton" for s in others]
    lines = []
    for entry in table:
        times = entry["times"]
        lines.append([f"{entry['level']:.0e}", _num(times.get("newton"))]
                     + [_num(times[s]) if times[s] is not None else "not reached" for s in others]
                     + [_ratio_cell(times[s], times.get("newton")) for s in others])
    return _table(header, lines)


def states_reached(rows: list[dict], reference_energy: float) -> list[list]:
    """The distinct equilibria the runs ended in (polished U equal to BRANCH_RTOL), with who reached each."""
    states = []
    for r in sorted((r for r in rows if r["polished_energy"] is not None), key=lambda r: r["polished_energy"]):
        if not states or relative(r["polished_energy"], states[-1][0]) >= BRANCH_RTOL:
            states.append((r["polished_energy"], []))
        states[-1][1].append(r)
    unpolished = [r for r in rows if r["polished_energy"] is None]
    lines = [[f"{energy:.10g}", "yes" if relative(energy, reference_energy) < BRANCH_RTOL else "no",
              ", ".join(f"{s} {sum(r['solver'] == s for r in runs)}" for s in dict.fromkeys(r["solver"] for r in runs)),
              "; ".join(sorted({_state(r) for r in runs}))] for energy, runs in states]
    if unpolished:
        lines.append(["not polished", "–", ", ".join(r["setting"] for r in unpolished), ""])
    return lines


def accuracy_summary(study, command: str) -> str:
    """summary.md of an accuracy study."""
    scene, plan = study.scene, study.plan
    lat = scene.lattice
    out = [f"# What accuracy costs in time: {scene.name}, {scene.material.potential}", "",
           "```", command, "```", "",
           f"{lat.nelx} × {lat.nely} lattice, {scene.n_particles} particles; plan `{plan.name}`; "
           f"{study.seconds / 60:.1f} min on this machine; {provenance()}.", "", plan.note, "",
           "## References (quasi-static path, Newton)", "",
           f"Newton with protocol path at {plan.reference}; the optimised design: {study.design_source}. "
           + (f"Checked against {plan.reference_check}: the column 'finer increment' is |ΔU|/U." if
              plan.reference_check else "Not checked against a finer increment (quick plan)."), ""]
    out += _table(["design", "U kN·mm", "reaction kN", "state", "snaps", "min eigenvalue kN/mm", "finer increment",
                   "time s"],
                  [[ref.design, f"{ref.result.energy:.10g}", f"{ref.result.reaction:.8g}", describe_equilibrium(ref.result),
                    len(ref.result.events), ref.result.min_eigenvalue, ref.increment_change, ref.result.seconds]
                   for ref in study.references])
    out += ["", "## Headline: time to reach an accuracy, damped dynamics ÷ Newton", "",
            "Shortest wall time of a converged run whose relative error in U is at most the level "
            "(Newton: any rtol / path_increment of the sweep; damped: any etol / rate). "
            "'Against the reference' counts the branch: a run that ends in another stable state never "
            "reaches a small error. 'Own branch' is the convergence error alone: the run's U against the "
            f"exact equilibrium nearest its state (Newton polish, rtol {POLISH_RTOL:g}).", ""]
    for ref in study.references:
        own = [r for r in study.equilibrium if r["design"] == ref.design]
        for error, meaning in ERRORS.items():
            out += [f"**{ref.design} design, {meaning}**", ""] + _ratio_lines(own, error) + [""]
    out += ["## Which state each run ended in", "",
            f"The runs' states polished by Newton (full-load continuation at rtol {POLISH_RTOL:g}), grouped "
            f"where their U agree to {BRANCH_RTOL:g}: each line is one equilibrium, with the number of runs "
            "of each solver that ended there and the certificates of those runs' own states.", ""]
    for ref in study.references:
        own = [r for r in study.equilibrium if r["design"] == ref.design]
        out += [f"**{ref.design} design**", ""]
        out += _table(["polished U kN·mm", "reference's", "runs", "their states"],
                      states_reached(own, ref.result.energy)) + [""]
    out += ["## Facts (asserted by tests/test_study.py on the quick plan)", ""]
    out += [f"- {'holds' if holds else 'DOES NOT HOLD'}: {text}" for holds, text in study.facts.values()]
    out += ["", "## Every equilibrium run", "",
            f"Same branch: the run's state polished by Newton has the reference's U to {BRANCH_RTOL:g}. "
            "Displacement errors over all particles (void particles, κ ≈ 1e-12, dominate them) and over the "
            "load-carrying ones (χ ≥ half the largest χ: all of the uniform design). "
            "Every row's state: protocol and stability certificate.", ""]
    out += _table(["design", "setting", "time s", "force evals", "factorisations", "dU/U", "dR/R", "max |du| mm",
                   "rms |du| mm", "load-carrying max / rms mm", "residual kN", "own dU/U", "same branch", "state",
                   "snaps"],
                  [[r["design"], r["setting"], r["seconds"], r["force_evaluations"], r["factorisations"],
                    r["energy_error"], r["reaction_error"], r["displacement_max_error_mm"],
                    r["displacement_rms_error_mm"],
                    f"{_num(r['solid_max_error_mm'])} / {_num(r['solid_rms_error_mm'])}", r["residual_kN"],
                    r["own_energy_error"], r["same_branch"], _state(r), r["snaps"]] for r in study.equilibrium])
    small = study.optimisation_scene
    out += ["", "## Optimisation level", "",
            f"Whole OC runs, at most {plan.optimisation_steps} steps each, on {small.lattice.nelx} × "
            f"{small.lattice.nely} ({small.n_particles} particles) with the imposed displacement scaled by the "
            f"width (same nominal strain). Design differences against the first row's design; 'flipped': "
            f"solid (χ > {SOLID}) in one, void in the other. 'U, reference path': the final design analysed "
            f"again on the quasi-static path at the reference options.", ""]
    out += _table(["setting", "steps", "reason", "time s", "U kN·mm", "state", "mean abs dchi", "flipped",
                   "U, reference path", "its state"],
                  [[r["setting"], r["steps"], r["reason"], r["seconds"], f"{r['energy']:.7g}", _state(r),
                    r["mean_design_change"], r["flipped_fraction"], f"{r['reference_energy']:.7g}",
                    _state({"protocol": r["reference_protocol"], "stable": r["reference_stable"]})]
                   for r in study.optimisation])
    out += ["", "## Scaling over N", "",
            "Uniform design χ = f, the scene's load, each solver at fixed settings (Newton's defaults, "
            "the paper's Table 2); 'dU/U vs newton': against Newton at the same size.", ""]
    out += _table(["N", "setting", "time s", "iterations / steps", "dU/U vs newton", "state"],
                  [[r["n_particles"], r["setting"], r["seconds"], r["iterations"], r["energy_difference_to_newton"],
                    _state(r)] for r in study.scaling])
    out += [""] + [f"- {sentence}" for sentence in study.scaling_skipped]
    out += ["", "Fitted exponents (time ∝ N^b): "
            + ", ".join(f"{label}: b = {b:.2f}" for label, b in study.exponents.items()), "",
            "Files: `runs.csv` (every run, all columns), `error_vs_time.png`, `scaling.png`.", ""]
    return "\n".join(out)


def write_accuracy(out: Path, study, command: str) -> dict:
    """runs.csv, error_vs_time.png, scaling.png and summary.md in ``out``; their paths."""
    out.mkdir(parents=True, exist_ok=True)
    files = {"csv": out / "runs.csv", "figure": out / "error_vs_time.png", "scaling": out / "scaling.png",
             "summary": out / "summary.md"}
    write_history_csv(files["csv"], study.rows)
    plot_error_against_time(files["figure"], study.equilibrium)
    plot_scaling(files["scaling"], study.scaling, study.exponents)
    text = accuracy_summary(study, command)
    atomic_write(files["summary"], lambda f: f.write(text))
    return files


def effects_summary(study, command: str) -> str:
    """summary.md of an effects study."""
    scene = study.scene
    out = [f"# What each effect costs: {scene.name}, {scene.material.potential}", "", "```", command, "```", "",
           f"{scene.lattice.nelx} × {scene.lattice.nely}, {scene.n_particles} particles, uniform design χ = f, "
           f"Newton; shortest of repeated cold analyses; {study.seconds:.0f} s; {provenance()}. "
           "Share of a step: extra time ÷ the mean step of a short optimisation (warm-started analyses, "
           "so an upper bound).", ""]
    out += _table(["effect", "with s", "without s", "extra s", "share of analysis", "share of step",
                   "factorisations with / without", "state with", "state without"],
                  [[r["effect"], r["seconds_with"], r["seconds_without"], r["extra_seconds"], r["share_of_analysis"],
                    r["share_of_step"], f"{r['factorisations_with']} / {r['factorisations_without']}",
                    _state({"protocol": r["protocol_with"], "stable": r["stable_with"]}),
                    _state({"protocol": r["protocol_without"], "stable": r["stable_without"]})] for r in study.rows])
    out += ["", "## What is not asked for is not done (asserted by tests/test_study.py)", ""]
    out += [f"- `{name}`: {_num(value)}" for name, value in study.facts.items()]
    return "\n".join(out) + "\n"


def write_effects(out: Path, study, command: str) -> dict:
    """effects.csv and summary.md in ``out``; their paths."""
    out.mkdir(parents=True, exist_ok=True)
    files = {"csv": out / "effects.csv", "summary": out / "summary.md"}
    write_history_csv(files["csv"], study.rows)
    text = effects_summary(study, command)
    atomic_write(files["summary"], lambda f: f.write(text))
    return files
