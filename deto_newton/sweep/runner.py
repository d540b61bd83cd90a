"""Run one task of a sweep into its own folder, atomically and resumably.

A task is staged in ``ROOT/.staging/NAME/`` and the finished folder is moved to
``ROOT/NAME/`` in one rename, with ``task.json`` (the task and its result record) written
last; a folder that exists is finished. A rerun returns a finished task's record without
running it again, and an optimisation that was interrupted resumes from the checkpoint
in its staging folder. Every task runs with one BLAS thread, in a Dask worker or in this
process alike, so that a sweep's results do not depend on where its tasks ran.
"""
from __future__ import annotations

import os
import shutil
import time
import traceback
from pathlib import Path

import numpy as np

from ..analysis import analyze
from ..optimize import optimize
from ..output import atomic_write, read_design_npz, read_json, write_json
from ..plots import plot_design, plot_force_displacement
from ..run_output import design_stresses, force_displacement, write_run
from ..scene import load_case
from .tasks import Task

STAGING = ".staging"
TASK_FILE = "task.json"
EVALUATION_FILE = "evaluation.json"
CURVE_FILE = "curve.csv"


class SweepConflict(ValueError):
    """A finished folder of the same name holds a different task."""


def finished_record(root: Path, task: Task) -> dict | None:
    """The record of ``task`` if its folder is finished, else None; SweepConflict when the folder
    holds another task (changed settings under the same name)."""
    marker = root / task.name / TASK_FILE
    if not marker.is_file():
        return None
    saved = read_json(marker)
    if saved.get("task") != task.to_dict():
        raise SweepConflict(f"{root / task.name} holds a different task ({_difference(saved.get('task', {}), task)}); "
                            f"remove that folder or use another --out")
    return {**saved["record"], "previously_finished": True}


def _difference(saved: dict, task: Task) -> str:
    for key, value in task.to_dict().items():
        if saved.get(key) != value:
            return f"{key}: {saved.get(key)!r} there, {value!r} here"
    return "the same fields"


def run_task(task_data: dict, root: str, *upstream: dict) -> dict:
    """Run one task (a :meth:`Task.to_dict`) into ``root``; its result record, never an exception.

    ``upstream``: the records of the tasks it depends on. A failed task returns
    ``status = "failed"`` with the error; a task whose dependency failed, ``"blocked"``.
    """
    from threadpoolctl import threadpool_limits

    task, root = Task.from_dict(task_data), Path(root)
    base = {"name": task.name, "kind": task.kind, "case": task.case, "material": task.material,
            "design": task.design}
    blocked = [r["name"] for r in upstream if r.get("status") != "done"]
    if blocked:
        return {**base, "status": "blocked", "error": f"depends on {', '.join(blocked)}, which did not finish"}
    started = time.perf_counter()
    try:
        previous = finished_record(root, task)
        if previous is not None:
            return previous
        staging = root / STAGING / task.name
        staging.mkdir(parents=True, exist_ok=True)
        with threadpool_limits(limits=1):
            record = _optimize(task, staging) if task.kind == "optimize" else _evaluate(task, root, staging)
        record = {**base, "status": "done", **record, "seconds": time.perf_counter() - started}
        write_json(staging / TASK_FILE, {"task": task.to_dict(), "record": record})
        _publish(staging, root / task.name)
        return record
    except Exception as error:  # a task's failure is its record, not the sweep's end
        return {**base, "status": "failed", "error": f"{type(error).__name__}: {error}",
                "traceback": traceback.format_exc(limit=8), "seconds": time.perf_counter() - started}


def _publish(staging: Path, final: Path) -> None:
    """Move the finished staging folder to its place in one rename."""
    if final.exists():  # an unfinished leftover without task.json (a crash between copy and rename)
        shutil.rmtree(final)
    os.replace(staging, final)


def _optimize(task: Task, folder: Path) -> dict:
    scene = load_case(task.case, **task.scene_overrides())
    opt = optimize(scene, solver=task.solver, checkpoint=folder / "checkpoint.npz", resume=True, progress=False,
                   max_steps=task.max_steps)
    if opt.equilibrium is None:
        raise RuntimeError(f"the first equilibrium failed ({opt.reason}); nothing to write")
    write_run(folder, scene, opt, task.solver, {"max_steps": task.max_steps})
    eq = opt.equilibrium
    return {"reason": opt.reason, "converged": opt.converged, "steps": len(opt.history),
            "energy_kN_mm": eq.energy, "reaction_kN": eq.reaction, "stable": eq.stable, "protocol": eq.protocol,
            "load_factor": float(eq.stats.get("load_factor", 1.0 if eq.converged else 0.0)),
            "snaps": len(eq.events), "n_particles": scene.n_particles}


def _evaluate(task: Task, root: Path, folder: Path) -> dict:
    scene = load_case(task.case, **task.scene_overrides())
    chi = scene.initial_design() if task.design is None else read_design_npz(root / task.design / "design.npz")["chi"]
    result = analyze(scene, chi=chi, solver=task.solver, trace_path=True)
    displacement_mm, reaction_kN = force_displacement(result)
    _, von_mises = design_stresses(scene, result)
    load_factor = float(result.stats.get("load_factor", 1.0 if result.converged else 0.0))
    record = {"reason": result.reason, "converged": result.converged, "energy_kN_mm": result.energy,
              "reaction_kN": result.reaction, "stable": result.stable, "protocol": result.protocol,
              "load_factor": load_factor, "snaps": len(result.events), "n_particles": scene.n_particles,
              "max_von_mises_kN_per_mm2": float(np.max(von_mises))}
    write_json(folder / EVALUATION_FILE, {**record, "design_of": task.design,
                                          "certificate": result.certificate.to_dict(),
                                          "snap_events": [e.to_dict() for e in result.events],
                                          "curve": {"displacement_mm": displacement_mm, "reaction_kN": reaction_kN}})
    rows = "".join(f"{d:.12g},{r:.12g}\n" for d, r in zip(displacement_mm, reaction_kN))
    atomic_write(folder / CURVE_FILE, lambda f: f.write("displacement_mm,reaction_kN\n" + rows))
    radius = 0.5 * scene.lattice.diameter_mm
    source = task.design or "initial design"
    plot_design(folder / "design.png", result.positions, radius, chi, von_mises,
                title=f"{source} evaluated with {scene.material.potential}")
    plot_force_displacement(folder / "force_displacement.png",
                            [(f"{source}, {scene.material.potential}", displacement_mm, reaction_kN)])
    return record
