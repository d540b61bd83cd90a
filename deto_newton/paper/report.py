"""``DIR/report/``: report.md beside the paper's numbers, its figures and tables, from a
finished paper sweep (a task that did not finish shows as such; nothing is left out silently)."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from ..lattice import particle_count
from ..output import atomic_write, write_history_csv
from ..plots import plot_force_displacement
from .findings import Results, all_findings
from .metrics import (Curve, central_share, load_curve, load_run, mirror_asymmetry, outer_share, scene_of,
                      solid_peak_stress)
from .plan import (BEAM, GRID_MATERIALS, LATTICE_SCALES, PLATE_WIDTHS_MM, SETTLEMENT, SUPPORT_WIDTHS_MM, TOP,
                   TOP_MATERIALS, PaperPlan, geometry_points, lattice_sizes, top_lattice)

CASES = ((TOP, TOP_MATERIALS, "Sec. 3.1, Fig. 3–5"), (SETTLEMENT, GRID_MATERIALS, "Sec. 3.2, Fig. 6–9"),
         (BEAM, GRID_MATERIALS, "Sec. 3.3, Fig. 10–13"))
PAPER_VALUES = {  # (case, design, material, quantity) -> the paper's number (Sec. 3.1, Fig. 5; Sec. 3.2, Fig. 9)
    (TOP, "lin", "lin", "stiffness_kN_per_mm"): 53.5,
    (TOP, "weak", "lin", "stiffness_kN_per_mm"): 47.75,
    (TOP, "weak", "weak", "peak_kN"): 7.83,
    (TOP, "lin", "weak", "peak_kN"): 6.12,
    (TOP, "weak", "weak", "energy_kN_mm"): 2.34,
    (TOP, "lin", "weak", "energy_kN_mm"): 2.11,
    (SETTLEMENT, "weak_t", "weak_t", "peak_kN"): 5.0,
    (SETTLEMENT, "weak_t", "weak", "peak_kN"): 1.0,
}
QUANTITIES = (("stiffness_kN_per_mm", "initial stiffness (kN/mm)"), ("peak_kN", "peak force (kN)"),
              ("energy_kN_mm", "energy at the imposed displacement (kN·mm)"))


def collect(root: Path, plan: PaperPlan, tasks, records) -> Results:
    """The finished runs and curves of a paper sweep."""
    by_name = {t.name: t for t in tasks}
    points = {point.name: point for point in geometry_points(plan)}
    runs, curves, scenes, geometry = {}, {}, {}, {}
    for task, record in zip(tasks, records):
        if task.name in points:
            point = points[task.name]
            curve = load_curve(root, task, record, point.design or "uniform")
            if curve is not None:
                geometry[(point.parameter, point.design, point.material, point.value)] = curve
            continue
        if task.case not in scenes:  # one scene per case (setdefault would build one per task)
            scenes[task.case] = scene_of(task)
        if task.kind == "optimize":
            variant = task.name.removeprefix(f"{task.case}-{task.material}").lstrip("-") or "base"
            run = load_run(root, task, record, variant)
            if run is not None:
                runs[task.name] = run
        else:
            design_material = by_name[task.design].material
            curve = load_curve(root, task, record, design_material)
            if curve is not None:
                curves[(task.case, design_material, task.material)] = curve
    return Results(runs, curves, scenes, geometry)


def write_report(root: Path, plan: PaperPlan, tasks, records, command: str, seconds: float,
                 timed: bool = True) -> Path:
    """Write ``root/report/`` and return the path of report.md (``timed``: ``seconds`` is the
    sweep's wall time; otherwise the report was written from finished tasks, and says so)."""
    out = root / "report"
    (out / "designs").mkdir(parents=True, exist_ok=True)
    results = collect(root, plan, tasks, records)
    findings = all_findings(results)
    lines = [f"# The paper's Section 3, reproduced with deto-newton ({plan.name} plan)", "",
             (f"Made by `{command}` in {seconds / 60:.1f} min (wall, this machine"
             + (f"; {_previous(records)} tasks had finished in an earlier invocation and were skipped)."
                if _previous(records) else ").") if timed else
              f"Written from the tasks finished in the output folder by `{command}`; each task's time is in the "
              f"tables.")
             + f" Plan: {plan.note}.",
             "Every equilibrium is the end of the quasi-static path (DESIGN.md), certified stable unless a table says "
             "otherwise; the paper's figures came from damped dynamics at a finite ramp rate.", ""]
    lines += _task_status(tasks, records)
    lines += _task_times(records)
    lines += ["## Findings", "", "| paper | claim | verdict | evidence |", "|---|---|---|---|"]
    lines += [f"| {f.source} | {f.claim} | **{f.verdict}** | {f.evidence} |" for f in findings]
    counts = {v: sum(f.verdict == v for f in findings) for v in ("reproduced", "not reproduced", "cannot tell")}
    lines += ["", "Tally: " + ", ".join(f"{n} {v}" for v, n in counts.items()) + ". Rules: "
              "deto_newton/paper/findings.py (fixed before the runs, never tuned to agree).", ""]
    for case, materials, where in CASES:
        lines += _case_section(out, results, case, materials, where)
    lines += _geometry_section(results, plan)
    text = "\n".join(lines) + "\n"
    write_history_csv(out / "findings.csv", [f.__dict__ for f in findings])
    return atomic_write(out / "report.md", lambda f: f.write(text))


WIDTH_COLUMNS = ((None, "lin", "stiffness_kN_per_mm"), (None, "weak", "peak_kN"),
                 ("lin", "lin", "stiffness_kN_per_mm"), ("lin", "weak", "peak_kN"),
                 ("weak", "lin", "stiffness_kN_per_mm"), ("weak", "weak", "peak_kN"),
                 ("weak", "weak", "energy_kN_mm"))


def _geometry_section(results: Results, plan: PaperPlan) -> list[str]:
    """How the quantities the paper reports move with three_support_top's plate width, support
    widths and lattice size, none of which its text fixes."""
    nelx, nely = top_lattice(plan)
    lines = ["## The geometry the paper's text leaves open (three_support_top)", "",
             "DESIGN.md fixes the plate at the top-row particles with 40 ≤ x ≤ 49 mm and the three supports at "
             "0 ≤ x ≤ 9, 40 ≤ x ≤ 49 and 80 ≤ x ≤ 89 mm (9 mm each of the 89 mm span) on a 90 × 30 lattice of "
             "D = 1 mm; the paper's figures are lost and its text gives none of these. The case file keeps "
             "DESIGN.md's choices, written as fractions of the span so that they scale with the lattice; nothing "
             "here changes them. Each design is evaluated from rest on the quasi-static path with one dimension "
             "changed (the base designs were optimised with the case's own geometry).", ""]
    for parameter, values, title in (("plate", PLATE_WIDTHS_MM, "plate width (mm)"),
                                     ("supports", SUPPORT_WIDTHS_MM, "width of each support (mm)")):
        lines += [f"| {title} | uniform: lin stiffness (kN/mm) | uniform: weak peak (kN) | lin design: lin "
                  "stiffness | lin design: weak peak | weak design: lin stiffness | weak design: weak peak | weak "
                  "design: weak energy (kN·mm) |", "|---|---|---|---|---|---|---|---|"]
        for width in values:
            cells = [_value_cell(results.geometry.get((parameter, design, material, width)), quantity)
                     for design, material, quantity in WIDTH_COLUMNS]
            lines.append(f"| {width:g} | " + " | ".join(cells) + " |")
        lines += ["| paper (Fig. 5) | | | 53.5 | 6.12 | 47.75 | 7.83 | 2.34 |", ""]
    lines += [f"The lattice at D = 1 mm, regions scaled with it (×{', ×'.join(f'{k:.3g}' for k in LATTICE_SCALES)} "
              f"of the plan's {nelx} × {nely}): the uniform design only, since an optimised design belongs to "
              "its lattice. In 2D a bond network's stiffness does not change with the domain's size at a fixed "
              "shape, while a force capped by a plateau grows with the number of bonds across a section, so "
              "this table shows which of the paper's numbers a different domain size could explain.", "",
              "| lattice | particles | lin stiffness (kN/mm) | lin energy (kN·mm) | weak stiffness (kN/mm) | "
              "weak peak (kN) | weak energy (kN·mm) |", "|---|---|---|---|---|---|---|"]
    for size in lattice_sizes(plan):
        lin, weak = (results.geometry.get(("lattice", None, m, size)) for m in TOP_MATERIALS)
        lines.append(f"| {size[0]} × {size[1]} | {particle_count(*size)} | "
                     f"{_value_cell(lin, 'stiffness_kN_per_mm')} | "
                     f"{_value_cell(lin, 'energy_kN_mm')} | {_value_cell(weak, 'stiffness_kN_per_mm')} | "
                     f"{_value_cell(weak, 'peak_kN')} | {_value_cell(weak, 'energy_kN_mm')} |")
    return lines + [""]


def _value_cell(curve: Curve | None, quantity: str) -> str:
    """One quantity of one geometry-sweep curve, or why it is missing."""
    if curve is None:
        return "not run"
    return f"{getattr(curve, quantity):.4g}" + ("" if curve.complete else " (incomplete)")


def _previous(records) -> int:
    return sum(bool(r.get("previously_finished")) for r in records)


def _task_status(tasks, records) -> list[str]:
    unfinished = [(t, r) for t, r in zip(tasks, records) if r.get("status") != "done"]
    lines = [f"{len(tasks) - len(unfinished)} of {len(tasks)} tasks finished."]
    lines += [f"- **{t.name}: {r['status']}**: {r.get('error')}" for t, r in unfinished]
    return lines + [""]


def _task_times(records, longest: int = 3) -> list[str]:
    """What the tasks cost in one core's time (each task's own record), and the least wall time
    that implies on two workers."""
    timed = sorted(((r["seconds"], r["name"]) for r in records if r.get("seconds") is not None), reverse=True)
    if not timed:
        return []
    total_s = sum(s for s, _ in timed)
    slowest = ", ".join(f"{name} {s:,.0f} s" for s, name in timed[:longest])
    return [f"The tasks' own times add up to {total_s:,.0f} s of one core (a task resumed from its checkpoint "
            f"counts its last invocation only); the longest: {slowest}. On two workers that is at least "
            f"{max(total_s / 2, timed[0][0]) / 60:.0f} min of wall however the tasks are ordered.", ""]


def _case_section(out: Path, results: Results, case: str, materials, where: str) -> list[str]:
    scene = results.scenes[case]
    lines = [f"## {case} ({where})", "",
             f"{scene.lattice.nelx} × {scene.lattice.nely} lattice ({scene.n_particles} particles), "
             f"f = {scene.optimization.f}.", "",
             "U_tot is the final design's, from rest; the last OC step's is the state its sensitivities came from "
             + ("(warm-started, the design one update before)." if scene.optimization.warm_path else
                "(the design one update before, also from rest: this case's file sets warm_path = false)."), "",
             "| run | OC steps | ended | U_tot (kN·mm) | the last OC step's U_tot | reaction (kN) | stable "
             "| snaps on the final path | mass above the centre support | mass in the outer halves "
             "| mirror asymmetry mean abs(Δχ) | solid peak von Mises (MPa) | time (s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    histories = []
    for run in (r for r in results.runs.values() if r.case == case):
        rec = run.record
        last = f"{float(run.history[-1]['energy']):.5g}" if run.history else "–"
        lines.append(f"| {run.name} | {rec['steps']} | {rec['reason']} | {rec['energy_kN_mm']:.5g} | {last} | "
                     f"{rec['reaction_kN']:.4g} | {rec['stable']} | {rec['snaps']} | "
                     f"{_or_dash(central_share(scene, run.chi), '.1%')} | {outer_share(scene, run.chi):.1%} | "
                     f"{mirror_asymmetry(scene, run.chi):.3f} | "
                     f"{_or_dash(solid_peak_stress(run) * 1e3, '.0f')} | {rec['seconds']:.0f} |")
        histories.append((run.name, [h["step"] for h in run.history], [h["energy"] for h in run.history]))
        shutil.copyfile(run.folder / "design.png", out / "designs" / f"{run.name}.png")
    lines.append("")
    if histories:
        plot_force_displacement(out / f"{case}-history.png", histories, title=f"{case}: U_tot during the optimisation",
                                xlabel="optimisation step", ylabel="U_tot (kN·mm)")
        lines += [f"![U_tot histories]({case}-history.png)", ""]
    lines += [" ".join(f"![{name}](designs/{name}.png)" for name in
                       (r.name for r in results.runs.values() if r.case == case and r.variant == "base")), ""]
    lines += _grid_tables(out, results, case, materials)
    return lines


def _or_dash(value: float, fmt: str) -> str:
    """``value`` formatted, or "–" where it is NaN: a region the case does not have (no centre
    support), or no particle to take it from (no solid particle for the peak stress)."""
    return "–" if np.isnan(value) else format(value, fmt)


def _grid_tables(out: Path, results: Results, case: str, materials) -> list[str]:
    lines = []
    rows = []
    for design in materials:
        curves = [c for m in materials if (c := results.curve(case, design, m)) is not None]
        if curves:
            plot_force_displacement(out / f"{case}-{design}-design.png",
                                    [(f"with {c.material}" + ("" if c.complete else " (incomplete)"),
                                      c.displacement_mm, c.reaction_kN) for c in curves],
                                    title=f"{case}: the design optimised for {design}")
            lines.append(f"![{design} design]({case}-{design}-design.png)")
        for c in curves:
            rows.append({"case": case, "design_optimised_for": design, "material": c.material,
                         "stiffness_kN_per_mm": c.stiffness_kN_per_mm, "peak_kN": c.peak_kN,
                         "energy_kN_mm": c.energy_kN_mm, "complete": c.complete, "note": c.note})
    lines.append("")
    if rows:
        write_history_csv(out / f"{case}-grid.csv", rows)
    for quantity, title in QUANTITIES:
        lines += [f"**{title}**: rows the design (optimised for), columns the material it is evaluated with; "
                  "in brackets the change against the design optimised for that material; *paper* where it gives "
                  "the number.", "", "| design \\ material | " + " | ".join(materials) + " |",
                  "|---|" + "---|" * len(materials)]
        for design in materials:
            cells = [_cell(results, case, design, m, quantity) for m in materials]
            lines.append(f"| {design} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def _cell(results: Results, case, design, material, quantity) -> str:
    curve: Curve | None = results.curve(case, design, material)
    if curve is None:
        return "not run"
    value = getattr(curve, quantity)
    text = f"{value:.4g}"
    best = results.curve(case, material, material)
    if best is not None and design != material and np.isfinite(value):
        text += f" ({value / getattr(best, quantity) - 1:+.1%})"
    paper = PAPER_VALUES.get((case, design, material, quantity))
    if paper is not None:
        text += f"; *paper {paper:g}*"
    return text + ("" if curve.complete else f" (incomplete: {curve.note})")
