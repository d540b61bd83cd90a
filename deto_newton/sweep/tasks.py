"""The tasks of a sweep and the TOML file that lists them.

A task is one independent run with a folder of its own: an **optimisation** (``deto run``
of a case with a material and scene overrides) or an **evaluation** (a finished
optimisation's design, or the scene's initial design, analysed with a material, its
force–displacement curve traced on the quasi-static path). An evaluation depends on the
optimisation whose design it reads.

Sweep file (``deto sweep SPEC.toml``)::

    [defaults]            # applied to every [[run]]; every key optional
    case = "three_support_top"
    max_steps = 20        # cap on OC steps (default: the case's own)
    solver = "newton"
    set = { nelx = 30, nely = 10 }   # scene overrides, as `deto run --set`

    [[run]]               # one optimisation per combination of its list values
    name = "top"          # optional; folder names are NAME-MATERIAL[-KEY=VALUE...]
    material = ["lin", "weak"]
    grid = { "optimization.r_min" = [1.1, 1.5] }   # one task per value (product over keys)

    [[evaluate]]          # each listed run's design evaluated with each material
    design = ["top-lin", "top-weak"]   # run names, or "*" for every run
    material = ["lin", "weak"]
"""
from __future__ import annotations

import itertools
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from solvers.registry import solver_names

from ..potentials import potential_names

KINDS = ("optimize", "evaluate")
NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._=+-]*$")  # a task name is a folder name
SPEC_SECTIONS = ("defaults", "run", "evaluate")
RUN_KEYS = ("name", "case", "material", "max_steps", "solver", "set", "grid")
EVALUATE_KEYS = ("name", "design", "material", "set")


class SweepSpecError(ValueError):
    """Bad sweep input: names the entry, the field, the value and what is allowed."""


@dataclass(frozen=True)
class Task:
    """One run of a sweep. ``overrides``: scene overrides as (dotted key, value) pairs, in order;
    ``design``: for an evaluation, the name of the optimisation whose design.npz it analyses
    (None: the scene's initial design, χ = f everywhere)."""

    name: str
    kind: str
    case: str
    material: str | None = None
    overrides: tuple = ()
    max_steps: int | None = None
    solver: str = "newton"
    design: str | None = None

    def __post_init__(self):
        if not NAME_PATTERN.match(self.name):
            raise SweepSpecError(f"task name {self.name!r} is not a folder name: use letters, digits and ._=+-")
        if self.kind not in KINDS:
            raise SweepSpecError(f"task {self.name}: kind {self.kind!r} is unknown; allowed: {', '.join(KINDS)}")

    @property
    def depends(self) -> tuple[str, ...]:
        return (self.design,) if self.design else ()

    def scene_overrides(self) -> dict:
        """Keyword overrides for :func:`deto_newton.load_case` (the material included)."""
        overrides = dict(self.overrides)
        if self.material is not None:
            overrides["material"] = self.material
        return overrides

    def to_dict(self) -> dict:
        """A JSON-friendly description (what a finished folder's task.json records)."""
        return {"name": self.name, "kind": self.kind, "case": self.case, "material": self.material,
                "overrides": [[k, v] for k, v in self.overrides], "max_steps": self.max_steps,
                "solver": self.solver, "design": self.design}

    @classmethod
    def from_dict(cls, data: dict) -> "Task":
        return cls(name=data["name"], kind=data["kind"], case=data["case"], material=data.get("material"),
                   overrides=tuple((k, v) for k, v in data.get("overrides", ())),
                   max_steps=data.get("max_steps"), solver=data.get("solver", "newton"), design=data.get("design"))


def selected(tasks: list[Task], patterns) -> list[Task]:
    """The tasks whose name matches one of the shell-style ``patterns`` (fnmatch), with the
    optimisations they read designs from, in the given order; a SweepSpecError when a
    pattern matches nothing."""
    from fnmatch import fnmatchcase

    for pattern in patterns:
        if not any(fnmatchcase(t.name, pattern) for t in tasks):
            raise SweepSpecError(f"--only {pattern!r} matches no task; for example: "
                                 f"{', '.join(t.name for t in tasks[:3])}")
    chosen = {t.name for t in tasks if any(fnmatchcase(t.name, p) for p in patterns)}
    chosen |= {d for t in tasks if t.name in chosen for d in t.depends}
    return [t for t in tasks if t.name in chosen]


def ordered(tasks: list[Task]) -> list[Task]:
    """The tasks with every one after the task it depends on (otherwise in the given order);
    a SweepSpecError for a duplicate name or a dependency on a task that is not listed."""
    names = [t.name for t in tasks]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise SweepSpecError(f"task names must be unique; repeated: {', '.join(duplicates)}")
    by_name = {t.name: t for t in tasks}
    for task in tasks:
        for dep in task.depends:
            if dep not in by_name:
                raise SweepSpecError(f"task {task.name} reads the design of {dep!r}, which is not a task of this "
                                     f"sweep; runs: {', '.join(t.name for t in tasks if t.kind == 'optimize')}")
            if by_name[dep].kind != "optimize":
                raise SweepSpecError(f"task {task.name} reads the design of {dep!r}, which is an evaluation, "
                                     f"not an optimisation")
    return [t for t in tasks if not t.depends] + [t for t in tasks if t.depends]


# --- the sweep file -----------------------------------------------------------------------------

def load_spec(path: str | Path) -> list[Task]:
    """The tasks of a sweep file (see the module docstring), dependencies first."""
    path = Path(path)
    if not path.is_file():
        raise SweepSpecError(f"sweep file {str(path)!r} does not exist")
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise SweepSpecError(f"{path}: invalid TOML: {exc}") from None
    return tasks_from_spec(raw, source=str(path))


def tasks_from_spec(raw: dict, source: str = "sweep") -> list[Task]:
    """The tasks of a parsed sweep file, dependencies first."""
    unknown = sorted(set(raw) - set(SPEC_SECTIONS))
    if unknown:
        raise SweepSpecError(f"{source}: unknown section {unknown[0]!r}; allowed: {', '.join(SPEC_SECTIONS)}")
    defaults = _table(raw.get("defaults", {}), f"{source} [defaults]", RUN_KEYS[1:])
    runs = _entries(raw, "run", source)
    if not runs:
        raise SweepSpecError(f"{source}: no [[run]] entry; a sweep needs at least one optimisation")
    tasks = []
    for number, entry in enumerate(runs, start=1):
        where = f"{source} [[run]] #{number}"
        tasks += _run_tasks({**defaults, **_table(entry, where, RUN_KEYS),
                             "set": {**defaults.get("set", {}), **entry.get("set", {})}}, where)
    run_names = [t.name for t in tasks]
    for number, entry in enumerate(_entries(raw, "evaluate", source), start=1):
        where = f"{source} [[evaluate]] #{number}"
        tasks += _evaluation_tasks(_table(entry, where, EVALUATE_KEYS), {t.name: t for t in tasks if t.name in run_names},
                                   where)
    return ordered(tasks)


def _entries(raw: dict, section: str, source: str) -> list:
    entries = raw.get(section, [])
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise SweepSpecError(f"{source}: {section} must be an array of tables ([[{section}]]), "
                             f"got {type(entries).__name__}")
    return entries


def _table(entry, where: str, keys: tuple[str, ...]) -> dict:
    if not isinstance(entry, dict):
        raise SweepSpecError(f"{where} must be a table, got {type(entry).__name__}")
    unknown = sorted(set(entry) - set(keys))
    if unknown:
        raise SweepSpecError(f"{where}: unknown key {unknown[0]!r}; allowed: {', '.join(keys)}")
    for key in ("set", "grid"):
        if key in entry and not isinstance(entry[key], dict):
            raise SweepSpecError(f"{where}: {key} must be a table of scene keys, got {entry[key]!r}")
    return dict(entry)


def _as_list(value, where: str, key: str) -> list:
    values = value if isinstance(value, list) else [value]
    if not values:
        raise SweepSpecError(f"{where}: {key} = [] is empty; give at least one value")
    return values


def _materials(entry: dict, where: str) -> list:
    materials = _as_list(entry.get("material"), where, "material")
    for material in materials:
        if material is not None and material not in potential_names():
            raise SweepSpecError(f"{where}: material = {material!r} is unknown; allowed: "
                                 f"{', '.join(potential_names())}")
    return materials


def _run_tasks(entry: dict, where: str) -> list[Task]:
    case = entry.get("case")
    if not isinstance(case, str) or not case:
        raise SweepSpecError(f"{where}: case is missing (a built-in case name or a scene file), "
                             f"in the entry or in [defaults]")
    max_steps = entry.get("max_steps")
    if max_steps is not None and (not isinstance(max_steps, int) or isinstance(max_steps, bool) or max_steps < 1):
        raise SweepSpecError(f"{where}: max_steps = {max_steps!r} must be a positive whole number of OC steps")
    solver = entry.get("solver", "newton")
    if solver not in solver_names():
        raise SweepSpecError(f"{where}: solver = {solver!r} is unknown; allowed: {', '.join(solver_names())}")
    grid = {key: _as_list(values, where, f"grid.{key}") for key, values in entry.get("grid", {}).items()}
    stem = entry.get("name") or Path(case).stem
    tasks = []
    for material in _materials(entry, where):
        for combination in itertools.product(*grid.values()):
            point = list(zip(grid, combination))
            suffix = "".join(f"-{key.rsplit('.', 1)[-1]}={value}" for key, value in point)
            name = f"{stem}-{material or 'case'}{suffix}"
            tasks.append(Task(name=name, kind="optimize", case=case, material=material,
                              overrides=tuple(entry.get("set", {}).items()) + tuple(point),
                              max_steps=max_steps, solver=solver))
    return tasks


def _evaluation_tasks(entry: dict, runs: dict, where: str) -> list[Task]:
    designs = _as_list(entry.get("design"), where, "design")
    if designs == ["*"]:
        designs = list(runs)
    tasks = []
    for design in designs:
        if design not in runs:
            raise SweepSpecError(f"{where}: design = {design!r} is not a run of this sweep; runs: "
                                 f"{', '.join(runs) or 'none'}")
        run = runs[design]
        for material in _materials(entry, where):
            prefix = entry.get("name")
            name = f"{prefix}-{design}-{material or 'case'}" if prefix else f"{design}--as-{material or 'case'}"
            tasks.append(Task(name=name, kind="evaluate", case=run.case, material=material,
                              overrides=run.overrides + tuple(entry.get("set", {}).items()), design=design))
    return tasks
