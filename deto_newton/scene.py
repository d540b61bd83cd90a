"""Scenes: a lattice, a material, supports and loads, and the settings of one optimisation.

A scene is written in TOML (the paper's cases are ``cases/*.toml``) and read with
:func:`load_case`, which resolves its regions into the arrays of DESIGN.md::

    scene.fixed_dofs   (K, 2) int    particle, dof (0 = x, 1 = y)
    scene.prescribed   (P, 3) float  particle, dof, imposed displacement (mm)
    scene.forces       (Q, 3) float  particle, dof, applied force (kN)

TOML schema (every key but the marked ones has a default)::

    name = "..."                 description = "..."
    [lattice]       nelx*, nely*, diameter_mm = 1.0
    [material]      potential* (lin, weak, weak_t, weak_c, stiff), k0 = 100.0 kN/mm, a = 400.0 1/mm
    [optimization]  f*, p = 2, chi_min = 1e-3, move = 0.1, tol = 0.004, max_steps = 200,
                    r_min = 1.1 mm, beta = 1, alpha = 0.5, filter = true, initial_chi (uniform, default f),
                    warm_path = true (Newton's path: each OC step's levels from the previous design's
                    states, the reported final design from rest; false: every design from rest),
                    adapt_move = true (once the design oscillates, per-particle move limits that
                    shrink where χ turns back),
                    objective_tol = 1e-3 (once the limits adapted: also converged when U_tot stays
                    within this relative band over 10 steps; 0: off), average_sensitivities = true
                    (once the design oscillates, each update's sensitivities averaged with the last),
                    stagnation_window = 10 (once the limits adapted: the move limit halves when the
                    best U_tot of this many steps is no better than the best of as many before, by
                    objective_tol; the run stops, "stagnated", once it is below tol; 0: off)
    [physics]       geometric_nonlinearity = true, mass_mg = 1.0,
                    grounding = false | true (1e-6·k0 kN/mm) | a stiffness in kN/mm on every free DOF
    [output]        thermo = [["x", 12], ["Fy", 40]]   (quantity x | y | Fx | Fy, particle id) recorded
                    each optimisation step as history columns x_12, Fy_40 (see deto_newton.thermo)
    [solver]        name = "newton" | "fire" | "quickmin"
    [solver.newton] / [solver.fire] / [solver.quickmin]   options of that solver (fire and
                    quickmin default to paper Table 2: dt = 0.02, dmax = 0.02, etol = 1e-8,
                    rate = 1e-4, average = 10)
    [[support]]     region*, dofs = "xy"              the DOFs are fixed
    [[imposed]]     region*, dofs*, value* (mm)       the DOFs are prescribed
    [[force]]       region*, dofs*, value* (kN)       applied to each selected particle
                    every table may carry a label = "..." for messages and plots.

``dofs`` is "x", "y" or "xy" (also "both"); with "xy" an imposed or force ``value`` is a
pair [x, y]. A region is an inline table whose keys all select (the selection is their
intersection, taken in the order written; ``closest`` is applied last):

    rows      "bottom" | "top" | "middle" ((nely − 1) // 2) | "even" | "odd" | "all" | j | [first, last]
              (inclusive; negative rows count from the top, −1 = top)
    x, y      [lo, hi] fractions of the particle span: x = 0 at the leftmost particle centre and
              1 at the rightmost, (nelx − 1)·D; y = 0 at the bottom row and 1 at the top row,
              (nely − 1)·D·cos 30°. Inclusive, with a tolerance of 1e-6·D.
    x_mm, y_mm  [lo, hi] in mm (inclusive)
    near      { point = [fx, fy] (span fractions) or point_mm = [x, y], radius_mm = r }
    outermost "left" | "right" | "both": the outermost particle of every row
    corner    "bottom-left" | "bottom-right" | "top-left" | "top-right"
    closest   [fx, fy]: of the particles selected so far, the one closest to this point
              (ties: the lowest id)
    ids       [i, ...] explicit particle ids

Because regions are relative, every case also runs at other sizes (``nelx=``, ``nely=``).
"""
from __future__ import annotations

import copy
import tomllib
import warnings
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from os import PathLike
from pathlib import Path

import numpy as np

from solvers.options import InvalidOption, UnknownOption
from solvers.problem import EquilibriumProblem
from solvers.registry import UnknownSolver, get_solver, solver_names

from .errors import SceneError, SceneWarning, show_key, show_value
from .lattice import Lattice, build_lattice
from .potentials import Potential, get_potential
from .regions import REGION_KEYS, SELECTION_TOLERANCE, select_region  # SELECTION_TOLERANCE: re-exported
from .schema import SCHEMA, coerce, ParseContext, read_section, section_table
from .sensitivity import bond_penalty

GROUNDING_FACTOR = 1.0e-6  # `grounding = true`: spring stiffness = GROUNDING_FACTOR · k0 on every free DOF
DOF_NAMES = ("x", "y")

TABLES = {  # array-of-tables name -> its keys
    "support": ("label", "region", "dofs"),
    "imposed": ("label", "region", "dofs", "value"),
    "force": ("label", "region", "dofs", "value"),
}
_TOP_LEVEL = ("name", "description", *SCHEMA, "solver", *TABLES)
_DOFS = {"x": (0,), "y": (1,), "xy": (0, 1), "both": (0, 1)}

SHORTCUTS = {  # load_case / with_overrides keyword -> dotted TOML key
    "material": "material.potential", "potential": "material.potential",
    "k0": "material.k0", "a": "material.a",
    "nelx": "lattice.nelx", "nely": "lattice.nely",
    "diameter": "lattice.diameter_mm", "diameter_mm": "lattice.diameter_mm",
    **{k: f"optimization.{k}" for k in ("f", "p", "chi_min", "move", "tol", "max_steps", "r_min", "beta",
                                        "alpha", "filter", "warm_path", "adapt_move", "objective_tol",
                                        "average_sensitivities", "stagnation_window")},
    "geometric_nonlinearity": "physics.geometric_nonlinearity", "grounding": "physics.grounding",
    "mass_mg": "physics.mass_mg",
    "solver": "solver.name", "name": "name", "description": "description",
}


# --- the scene ------------------------------------------------------------------------------

@dataclass(frozen=True)
class Material:
    potential: str  # name, see deto_newton.potentials
    k0: float  # kN/mm
    a: float  # 1/mm


@dataclass(frozen=True)
class OptimizationSettings:
    f: float  # target solid fraction
    p: float = 2.0  # penalisation exponent, κ_b = χ_i^p χ_j^p
    chi_min: float = 1e-3
    move: float = 0.1  # OC move limit
    tol: float = 0.004  # converged when max |Δχ| < tol
    max_steps: int = 200
    r_min: float = 1.1  # filter radius, mm
    beta: float = 1.0  # filter exponent
    alpha: float = 0.5  # OC damping exponent
    filter: bool = True
    # Newton's path protocol: True starts each OC step's levels from the previous design's states
    # (fast; where designs snap differently a step can end in another stable state than its own
    # path, README "Which equilibrium") and loads the final, reported design from rest; False
    # loads every design from rest (each step's state is the definition's; several times slower)
    warm_path: bool = True
    # from the first oscillating update on, each particle's move limit shrinks (x MOVE_SHRINK) where
    # its update turns back against its last one and grows back (x MOVE_GROW, up to move) where it
    # keeps its direction for the second update in a row (optimize.py); a run that never
    # oscillates is plain OC either way
    adapt_move: bool = True
    # a run whose move limits adapted has converged when U_tot stays within this relative band over
    # OBJECTIVE_WINDOW steps (a flat valley: optimize.py); 0 turns it off
    objective_tol: float = 1e-3
    # from the first oscillating update on, each update uses the mean of its filtered sensitivities
    # and the last update's (BESO's history averaging, Huang & Xie 2007; optimize.py)
    average_sensitivities: bool = True
    # a run whose move limits adapted and whose best U_tot over this many steps is no better (by
    # objective_tol) than over as many before has stagnated: its move limit halves, and once that is
    # below tol the run stops ("stagnated": optimize._stagnated); 0 turns it off
    stagnation_window: int = 10


@dataclass(frozen=True)
class Physics:
    geometric_nonlinearity: bool = True
    grounding_stiffness: float = 0.0  # kN/mm on every free DOF; 0 = no grounding springs
    mass_mg: float = 1.0  # particle mass for damped dynamics


@dataclass(frozen=True, eq=False)
class BoundaryCondition:
    """One [[support]], [[imposed]] or [[force]] table with the particles its region selects."""

    kind: str  # "support", "imposed", "force"
    number: int  # position among the tables of its kind, from 1
    label: str
    region: dict
    dofs: tuple  # of 0 (x) / 1 (y)
    value: tuple | None  # per dof: mm (imposed) or kN (force); None for a support
    particles: np.ndarray  # sorted particle ids

    @property
    def key(self) -> str:
        return f"{self.kind}[{self.number}]"

    def to_dict(self) -> dict:
        out = {"label": self.label, "region": _jsonable(self.region), "dofs": "".join(DOF_NAMES[d] for d in self.dofs),
               "particles": int(len(self.particles))}
        if self.value is not None:
            out["value"] = list(self.value) if len(self.value) > 1 else self.value[0]
        return out


@dataclass(frozen=True, eq=False)
class Scene:
    """A resolved scene. Build one with :func:`load_case` or :meth:`Scene.from_dict`; change
    one with :meth:`with_overrides` (not ``dataclasses.replace``: regions must be resolved
    again when the lattice changes)."""

    name: str
    description: str
    source: str | None  # the file it came from
    lattice: Lattice
    material: Material
    potential: Potential
    optimization: OptimizationSettings
    physics: Physics
    solver: dict  # {"name": ..., "newton": {...}, "fire": {...}, "quickmin": {...}}
    boundary: tuple  # of BoundaryCondition, in file order: supports, imposed, forces
    fixed_dofs: np.ndarray  # (K, 2) int: particle, dof
    prescribed: np.ndarray  # (P, 3) float: particle, dof, displacement mm
    forces: np.ndarray  # (Q, 3) float: particle, dof, force kN
    initial_chi: float | np.ndarray | None = None  # None: f everywhere; a float: uniform; an (N,) array
    overrides: dict = field(default_factory=dict)  # every override applied so far
    thermo: tuple = ()  # (quantity, particle) pairs recorded each optimisation step, see deto_newton.thermo
    _raw: dict = field(default_factory=dict, repr=False)
    _origins: dict = field(default_factory=dict, repr=False)

    # --- construction -------------------------------------------------------------------

    @classmethod
    def from_dict(cls, data: Mapping, *, name: str | None = None, source: str | None = None,
                  initial_chi=None, **overrides) -> "Scene":
        """A scene from a dict in the TOML schema (what ``tomllib`` returns), with overrides."""
        if not isinstance(data, Mapping):
            raise SceneError(None, data, message=f"a scene must be a table of sections, not {type(data).__name__}")
        if initial_chi is not None:
            overrides = {"initial_chi": initial_chi, **overrides}
        return _build(copy.deepcopy(dict(data)), default_name=name or "scene", source=source, overrides=overrides)

    def with_overrides(self, **overrides) -> "Scene":
        """The same scene with some settings changed, regions resolved again (see :func:`load_case`)."""
        return _build(copy.deepcopy(self._raw), default_name=self.name, source=self.source, overrides=overrides,
                      previous=(self.overrides, self._origins, self.initial_chi))

    # --- use --------------------------------------------------------------------------------

    @property
    def n_particles(self) -> int:
        return self.lattice.n_particles

    def initial_design(self) -> np.ndarray:
        """(N,) the starting χ: the explicit initial design, or uniform (``initial_chi`` or f)."""
        n = self.lattice.n_particles
        if isinstance(self.initial_chi, np.ndarray):
            return self.initial_chi.copy()
        value = self.optimization.f if self.initial_chi is None else self.initial_chi
        return np.full(n, float(value))

    def solver_options(self, name: str | None = None) -> dict:
        """Keyword options for solver ``name`` (default: the scene's [solver] name)."""
        name = get_solver(name).name if name else self.solver["name"]
        return copy.deepcopy(self.solver.get(name, {}))

    def to_dict(self) -> dict:
        """A JSON-serialisable description (effective settings, tables, counts, overrides)."""
        lat = self.lattice
        if isinstance(self.initial_chi, np.ndarray):
            chi = self.initial_chi
            initial = {"explicit": int(chi.size), "mean": float(chi.mean()), "min": float(chi.min()),
                       "max": float(chi.max())}
        else:
            initial = self.initial_chi
        out = {
            "name": self.name,
            "description": self.description,
            "source": self.source,
            "lattice": {"nelx": lat.nelx, "nely": lat.nely, "diameter_mm": lat.diameter_mm,
                        "n_particles": lat.n_particles, "n_bonds": lat.n_bonds},
            "material": asdict(self.material),
            "optimization": {**asdict(self.optimization), "initial_chi": initial},
            "physics": asdict(self.physics),
            "output": {"thermo": [list(pair) for pair in self.thermo]},
            "solver": copy.deepcopy(self.solver),
            **{kind: [bc.to_dict() for bc in self.boundary if bc.kind == kind] for kind in TABLES},
            "counts": {"fixed_dofs": len(self.fixed_dofs), "prescribed_dofs": len(self.prescribed),
                       "forced_dofs": len(self.forces)},
            "overrides": self.overrides,
        }
        return _jsonable(out)

    def __repr__(self) -> str:
        lat, mat, opt = self.lattice, self.material, self.optimization
        return (f"Scene({self.name!r}, {lat.nelx}x{lat.nely} lattice of {lat.n_particles} particles, "
                f"{mat.potential} k0={mat.k0:g} a={mat.a:g}, f={opt.f:g}; {len(self.fixed_dofs)} fixed, "
                f"{len(self.prescribed)} prescribed, {len(self.forces)} forced DOFs)")


# --- loading ---------------------------------------------------------------------------------

# Readers of other scene formats, by file suffix: path -> (dict in the TOML schema, initial χ or None).
SCENE_READERS: dict[str, Callable[[Path], tuple[dict, np.ndarray | None]]] = {}


def load_case(name_or_path: str | PathLike, **overrides) -> Scene:
    """The built-in case ``name`` (see ``cases.names()``) or the scene file at a path.

    Overrides: ``material`` (potential name), ``k0``, ``a``, ``nelx``, ``nely``, ``diameter``,
    ``f``, ``p``, ``chi_min``, ``move``, ``tol``, ``max_steps``, ``r_min``, ``beta``, ``alpha``,
    ``filter``, ``warm_path``, ``geometric_nonlinearity``, ``grounding``, ``mass_mg``, ``solver``,
    ``initial_chi`` (a number or an (N,) array), and any TOML key in dotted form
    (``**{"optimization.f": 0.35, "solver.fire.dt": 0.01, "imposed.1.value": -0.8}``; tables of
    an array counted from 1). A string value for a non-string key is read as a TOML value
    ("0.35", "true", "[0, 0.1]"), as the CLI's ``--set key=value`` passes them. ``None``
    restores a key's default.
    """
    import cases

    if isinstance(name_or_path, Scene):
        return name_or_path.with_overrides(**overrides)
    if isinstance(name_or_path, str) and name_or_path in cases.names():
        text, source, stem = cases.read_text(name_or_path), str(cases.path(name_or_path)), name_or_path
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise SceneError("case", str(name_or_path), message=(
                f"case {str(name_or_path)!r} is neither a built-in case ({', '.join(cases.names())}) "
                f"nor an existing file"))
        reader = SCENE_READERS.get(path.suffix.lower())
        if reader is not None:
            raw, chi = reader(path)
            if chi is not None:
                overrides = {"initial_chi": chi, **overrides}
            return _build(raw, default_name=path.stem, source=str(path), overrides=overrides)
        if path.suffix.lower() != ".toml":
            known = ", ".join([".toml", *SCENE_READERS])
            raise SceneError("case", str(path), message=f"{path}: unknown scene format {path.suffix!r}; readable: {known}")
        text, source, stem = path.read_text(encoding="utf-8"), str(path), path.stem
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError("case", source, message=f"{source}: invalid TOML: {exc}") from None
    return _build(raw, default_name=stem, source=source, overrides=overrides)


def validate_design(scene: Scene, chi) -> np.ndarray:
    """χ as a float array of one value per particle in [χ_min, 1]: the scene's initial design
    when None, a number everywhere when a number; a SceneError naming the value otherwise."""
    n = scene.lattice.n_particles
    if chi is None:
        return scene.initial_design()
    chi = np.asarray(chi, dtype=float)
    if chi.ndim == 0:
        chi = np.full(n, float(chi))
    if chi.shape != (n,):
        raise SceneError("chi", chi.shape, f"is the wrong shape: one value per particle, ({n},), or a number "
                                           f"is needed")
    chi_min = scene.optimization.chi_min
    bad = ~np.isfinite(chi) | (chi < chi_min * (1 - 1e-12)) | (chi > 1.0)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise SceneError("chi", float(chi[i]), f"(particle {i}) is outside [chi_min, 1] = [{chi_min}, 1]")
    return chi


def equilibrium_problem(scene: Scene, chi=None) -> EquilibriumProblem:
    """The equilibrium of ``scene`` for design ``chi`` (see :func:`validate_design`):
    κ_b = χ_i^p χ_j^p, flat DOFs 2·particle + dof."""
    lat = scene.lattice
    n = lat.n_particles
    chi = validate_design(scene, chi)
    applied = None
    if len(scene.forces):
        applied = np.zeros(2 * n)
        np.add.at(applied, _flat(scene.forces), scene.forces[:, 2])
    return EquilibriumProblem(
        positions=lat.positions,
        bonds=lat.bonds,
        rest_lengths=lat.rest_lengths,
        kappa=bond_penalty(chi, lat.bonds, scene.optimization.p),
        potential=scene.potential,
        fixed_dofs=_flat(scene.fixed_dofs),
        prescribed_dofs=_flat(scene.prescribed),
        prescribed_mm=scene.prescribed[:, 2],
        applied_forces=applied,
        geometric_nonlinearity=scene.physics.geometric_nonlinearity,
        grounding_stiffness=scene.physics.grounding_stiffness,
        mass_mg=scene.physics.mass_mg,
    )


def _flat(table: np.ndarray) -> np.ndarray:
    """Flat DOF indices 2·particle + dof of the first two columns of a DOF table."""
    return (2 * table[:, 0].astype(np.int64) + table[:, 1].astype(np.int64)).astype(np.int64)


def rigid_body_modes(positions: np.ndarray, constrained_dofs: np.ndarray) -> list[str]:
    """Rigid-body motions (2D: x, y, rotation) that the constrained flat DOFs leave free.

    Each constrained DOF removes a row of the K×3 matrix of its response to the rigid motions
    (t_x, t_y, ω): (1, 0, −y) for an x DOF and (0, 1, x) for a y DOF; rank < 3 is a free mode.
    """
    dofs = np.unique(np.asarray(constrained_dofs, dtype=np.int64))
    particle, axis = dofs // 2, dofs % 2
    x_free, y_free = not np.any(axis == 0), not np.any(axis == 1)
    modes = (["translation in x"] if x_free else []) + (["translation in y"] if y_free else [])
    if len(dofs) == 0:
        return modes + ["rotation"]
    xy = positions[particle]
    centre = xy.mean(axis=0)
    scale = max(float(np.ptp(positions, axis=0).max()), 1e-300)
    rel = (xy - centre) / scale
    A = np.zeros((len(dofs), 3))
    A[axis == 0, 0], A[axis == 0, 2] = 1.0, -rel[axis == 0, 1]
    A[axis == 1, 1], A[axis == 1, 2] = 1.0, rel[axis == 1, 0]
    rank = int(np.linalg.matrix_rank(A))
    if 3 - rank > len(modes):
        if x_free or y_free:
            modes.append("rotation")
        else:  # exactly one null vector (t_x, t_y, ω·scale): rotation about a unique point
            v = np.linalg.svd(A)[2][-1]
            pivot = centre + scale * np.array([-v[1], v[0]]) / v[2]
            modes.append(f"rotation about ({pivot[0]:.4g}, {pivot[1]:.4g}) mm")
    return modes


# --- building a scene from its raw dict ------------------------------------------------------

def _is_plain(value) -> bool:
    if isinstance(value, (bool, int, float, str, np.integer, np.floating, np.bool_)):
        return True
    return isinstance(value, (list, tuple)) and all(
        isinstance(v, (bool, int, float, str, np.integer, np.floating)) for v in value)


def _read_solver(ctx: ParseContext, raw: Mapping) -> dict:
    """[solver] name and the [solver.NAME] tables, each checked by its solver's options type."""
    table = section_table(ctx, raw, "solver")
    allowed = ("name", *solver_names())
    for key in table:
        if key not in allowed:
            raise ctx.unknown(f"solver.{key}", table[key], allowed)
    name = coerce(ctx, "solver.name", table.get("name", "newton"), "str")
    try:
        name = get_solver(name).name
    except UnknownSolver as error:
        raise ctx.error("solver.name", table["name"], error.reason) from None
    out = {"name": name}
    for solver in solver_names():
        sub = table.get(solver, {})
        if not isinstance(sub, Mapping):
            raise ctx.error(f"solver.{solver}", sub, f"must be a table [solver.{solver}]")
        for key, value in sub.items():
            if not _is_plain(value):
                raise ctx.error(f"solver.{solver}.{key}", value, "must be a number, string, boolean or an array of these")
        try:
            get_solver(solver).options(**sub)
        except UnknownOption as error:
            key = error.names[0]
            raise ctx.unknown_option(f"solver.{solver}.{key}", sub[key], error.allowed, error.closest) from None
        except InvalidOption as error:
            raise ctx.error(f"solver.{solver}.{error.name}", sub.get(error.name, error.value), error.reason) from None
        out[solver] = dict(sub)
    return out


# --- boundary conditions ---------------------------------------------------------------------

def _read_tables(ctx: ParseContext, raw: Mapping) -> list[dict]:
    """Parsed [[support]], [[imposed]] and [[force]] tables (regions not yet resolved)."""
    parsed = []
    for kind, keys in TABLES.items():
        tables = raw.get(kind, [])
        if not isinstance(tables, list) or not all(isinstance(t, Mapping) for t in tables):
            raise ctx.error(kind, tables, f"must be an array of tables [[{kind}]]")
        for number, table in enumerate(tables, start=1):
            path = f"{kind}[{number}]"
            for key in table:
                if key not in keys:
                    raise ctx.unknown(f"{path}.{key}", table[key], keys)
            if "region" not in table:
                raise SceneError(f"{path}.region", None, "is missing",
                                 message=f"{show_key(path)} region is missing (required)")
            label = coerce(ctx, f"{path}.label", table.get("label", f"{kind} {number}"), "str")
            if "dofs" not in table and kind != "support":
                raise SceneError(f"{path}.dofs", None, "is missing",
                                 message=f"{show_key(path)} dofs is missing (required: x, y or xy)")
            dofs_text = table.get("dofs", "xy")
            if dofs_text not in _DOFS:
                raise ctx.error(f"{path}.dofs", dofs_text, "is unknown; allowed: x, y, xy (or both)")
            dofs = _DOFS[dofs_text]
            value = None
            if kind != "support":
                if "value" not in table:
                    raise SceneError(f"{path}.value", None, "is missing",
                                     message=f"{show_key(path)} value is missing (required, "
                                             f"{'mm' if kind == 'imposed' else 'kN'})")
                raw_value = table["value"]
                if len(dofs) == 2:
                    if not isinstance(raw_value, (list, tuple)) or len(raw_value) != 2:
                        raise ctx.error(f"{path}.value", raw_value, 'must be a pair [x, y] when dofs = "xy"')
                    value = tuple(coerce(ctx, f"{path}.value", v, "float") for v in raw_value)
                else:
                    value = (coerce(ctx, f"{path}.value", raw_value, "float"),)
            parsed.append({"kind": kind, "number": number, "path": path, "label": label,
                           "region": table["region"], "dofs": dofs, "value": value})
    return parsed


def _dof_text(flat: int) -> str:
    return f"particle {flat // 2} {DOF_NAMES[flat % 2]}"


def _assemble(conditions: list[BoundaryCondition]):
    """fixed_dofs, prescribed and forces arrays; SceneError on conflicting DOFs."""
    def flat_of(bc):
        return (2 * bc.particles[:, None] + np.asarray(bc.dofs)[None, :]).ravel()

    def dof_values(bc):
        """(flat DOF, value) of every particle and DOF an [[imposed]] or [[force]] table sets."""
        return zip(map(int, flat_of(bc)), np.tile(np.asarray(bc.value), len(bc.particles)))

    held_by: dict[int, str] = {}
    for bc in conditions:
        if bc.kind == "support":
            for dof in flat_of(bc):
                held_by.setdefault(int(dof), bc.key)
    prescribed: dict[int, tuple[float, str]] = {}
    for bc in conditions:
        if bc.kind != "imposed":
            continue
        for dof, value in dof_values(bc):
            if dof in held_by:
                raise SceneError(bc.key, value, "prescribes a fixed DOF", message=(
                    f"{show_key(bc.key)} prescribes {_dof_text(dof)}, which {show_key(held_by[dof])} fixes: "
                    f"a DOF is either fixed or prescribed, not both"))
            if dof in prescribed and prescribed[dof][0] != value:
                raise SceneError(bc.key, value, "prescribes a DOF twice", message=(
                    f"{show_key(bc.key)} prescribes {_dof_text(dof)} = {value:g} mm, which "
                    f"{show_key(prescribed[dof][1])} prescribes as {prescribed[dof][0]:g} mm"))
            prescribed[dof] = (float(value), bc.key)
    forces: dict[int, float] = {}
    for bc in conditions:
        if bc.kind != "force":
            continue
        for dof, value in dof_values(bc):
            holder = held_by.get(dof) or (prescribed[dof][1] if dof in prescribed else None)
            if holder is not None:
                raise SceneError(bc.key, value, "acts on a held DOF", message=(
                    f"{show_key(bc.key)} acts on {_dof_text(dof)}, which {show_key(holder)} holds: "
                    f"a force on a fixed or prescribed DOF does nothing"))
            forces[dof] = forces.get(dof, 0.0) + float(value)

    fixed = np.array(sorted(held_by), dtype=np.int64)
    fixed_dofs = np.column_stack([fixed // 2, fixed % 2]).astype(np.int64).reshape(-1, 2)
    p_dofs = np.array(sorted(prescribed), dtype=np.int64)
    prescribed_arr = np.column_stack([p_dofs // 2, p_dofs % 2, [prescribed[int(d)][0] for d in p_dofs]]
                                     ).astype(float).reshape(-1, 3)
    f_dofs = np.array(sorted(d for d in forces if forces[d] != 0.0), dtype=np.int64)
    forces_arr = np.column_stack([f_dofs // 2, f_dofs % 2, [forces[int(d)] for d in f_dofs]]).astype(float).reshape(-1, 3)
    return fixed_dofs, prescribed_arr, forces_arr


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


# --- overrides ---------------------------------------------------------------------------------

def _override_target(raw: Mapping, parts: list[str], override: str, value) -> tuple[str, str]:
    """(schema kind, dotted key as errors name it) of an override path; SceneError if unknown."""
    def unknown(allowed) -> SceneError:
        return SceneError(override, value, "is an unknown override", message=(
            f"unknown override {override} = {show_value(value)}; allowed here: {', '.join(allowed)}"))

    head = parts[0]
    if head in ("name", "description"):
        if len(parts) != 1:
            raise unknown(["name", "description"])
        return "str", head
    if head in SCHEMA:
        if len(parts) != 2 or parts[1] not in SCHEMA[head]:
            raise unknown([f"{head}.{k}" for k in SCHEMA[head]])
        return SCHEMA[head][parts[1]].kind, ".".join(parts)
    if head == "solver":
        if parts[1:] == ["name"]:
            return "str", "solver.name"
        if len(parts) == 3 and parts[1] in solver_names():
            return "any", ".".join(parts)
        raise unknown(["solver.name"] + [f"solver.{s}.OPTION" for s in solver_names()])
    if head in TABLES:
        count = len(raw.get(head, [])) if isinstance(raw.get(head), list) else 0
        if len(parts) < 3 or not parts[1].isdigit() or not 1 <= int(parts[1]) <= count:
            raise unknown([f"{head}.N.{k} (N = 1..{count})" for k in TABLES[head]])
        key = parts[2]
        if key not in TABLES[head]:
            raise unknown([f"{head}.{parts[1]}.{k}" for k in TABLES[head]])
        if len(parts) == 4 and key == "region" and parts[3] in REGION_KEYS:
            return "any", f"{head}[{parts[1]}].region.{parts[3]}"
        if len(parts) != 3:
            raise unknown([f"{head}.{parts[1]}.region.{k}" for k in REGION_KEYS])
        return ("str" if key in ("label", "dofs") else "any"), f"{head}[{parts[1]}].{key}"
    raise unknown([*SHORTCUTS, "initial_chi", *(f"{s}.KEY" for s in _TOP_LEVEL if s not in ("name", "description"))])


def _parse_text(value, kind: str):
    """A string override of a non-string key read as a TOML value ("0.3", "true", "[0, 1]")."""
    if not isinstance(value, str) or kind == "str":
        return value
    try:
        return tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        return value


def _set(raw: dict, parts: list[str], value) -> None:
    node = raw
    for i, part in enumerate(parts[:-1]):
        if isinstance(node, list):
            node = node[int(part) - 1]
            continue
        if part not in node or not isinstance(node[part], (dict, list)):
            if value is None:
                return
            node[part] = {}
        node = node[part]
    if isinstance(node, list):  # cannot happen: paths end in a key
        raise AssertionError(parts)
    if value is None:
        node.pop(parts[-1], None)
    else:
        node[parts[-1]] = value


def _apply_overrides(raw: dict, overrides: Mapping, origins: dict, initial_chi, record: dict):
    """Apply overrides to ``raw`` in place; return the explicit initial design."""
    for override, value in overrides.items():
        if override in ("initial_chi", "optimization.initial_chi"):
            value = _parse_text(value, "float")
            if value is None or np.ndim(value) == 0:
                initial_chi = None
                _set(raw, ["optimization", "initial_chi"], value)
                origins["optimization.initial_chi"] = override
                record[override] = value
            else:
                initial_chi = np.array(value, dtype=float)
                record[override] = f"<array of {initial_chi.size} values>"
            continue
        path = SHORTCUTS.get(override, override if "." in override else None)
        if path is None:
            raise SceneError(override, value, "is an unknown override", message=(
                f"unknown override {override} = {show_value(value)}; allowed: {', '.join(SHORTCUTS)}, "
                f"initial_chi, or any TOML key as section.key (e.g. optimization.f, solver.fire.dt, "
                f"imposed.1.value)"))
        parts = path.split(".")
        kind, key = _override_target(raw, parts, override, value)
        value = _parse_text(value, kind)
        _set(raw, parts, value)
        origins[key] = override
        record[override] = _jsonable(value)
    return initial_chi


# --- the build ---------------------------------------------------------------------------------

def _build(raw: dict, *, default_name: str, source: str | None, overrides: Mapping,
           previous: tuple | None = None) -> Scene:
    record, origins, initial_chi = ({}, {}, None) if previous is None else (
        dict(previous[0]), dict(previous[1]), previous[2] if isinstance(previous[2], np.ndarray) else None)
    initial_chi = _apply_overrides(raw, overrides, origins, initial_chi, record)
    ctx = ParseContext(origins)

    for key, value in raw.items():
        if key not in _TOP_LEVEL:
            if isinstance(value, Mapping):
                what = f"unknown section [{key}]"
            elif isinstance(value, list) and value and all(isinstance(v, Mapping) for v in value):
                what = f"unknown array of tables [[{key}]]"
            else:
                what = f"unknown key {key}"
            raise SceneError(key, value, "is unknown", message=f"{what}; allowed: {', '.join(_TOP_LEVEL)}")
    name = coerce(ctx, "name", raw.get("name", default_name), "str")
    description = coerce(ctx, "description", raw.get("description", ""), "str")
    lat = read_section(ctx, raw, "lattice")
    mat = read_section(ctx, raw, "material")
    opt = read_section(ctx, raw, "optimization")
    phys = read_section(ctx, raw, "physics")
    output = read_section(ctx, raw, "output")
    solver = _read_solver(ctx, raw)
    if not opt["chi_min"] < opt["f"] < 1:
        raise ctx.error("optimization.f", raw["optimization"]["f"],
                        f"is outside (chi_min, 1) = ({show_value(opt['chi_min'])}, 1)")
    uniform = opt.pop("initial_chi")
    if uniform is not None and not opt["chi_min"] <= uniform <= 1:
        raise ctx.error("optimization.initial_chi", uniform,
                        f"is outside [chi_min, 1] = [{show_value(opt['chi_min'])}, 1]")
    tables = _read_tables(ctx, raw)

    if not any(t["kind"] in ("support", "imposed") for t in tables):
        raise SceneError("support", None, "is missing", message=(
            "the scene has no support: add a [[support]] (or an [[imposed]] displacement) that holds the structure"))
    if not any(t["kind"] != "support" and any(v != 0 for v in t["value"]) for t in tables):
        raise SceneError("load", None, "is missing", message=(
            "the scene has no load: add an [[imposed]] displacement or a [[force]] with a non-zero value"))

    lattice = build_lattice(lat["nelx"], lat["nely"], lat["diameter_mm"])
    conditions = tuple(
        BoundaryCondition(kind=t["kind"], number=t["number"], label=t["label"], region=copy.deepcopy(t["region"]),
                          dofs=t["dofs"], value=t["value"],
                          particles=_read_only(select_region(ctx, t["path"], t["region"], lattice)))
        for t in tables)
    fixed_dofs, prescribed, forces = _assemble(list(conditions))

    grounding = phys.pop("grounding")
    stiffness = GROUNDING_FACTOR * mat["k0"] if grounding is True else float(grounding or 0.0)
    constrained = np.concatenate([_flat(fixed_dofs), _flat(prescribed)])
    modes = rigid_body_modes(lattice.positions, constrained)
    if modes:
        free = ", ".join(modes)
        if stiffness <= 0:
            raise SceneError("support", free, "leaves a rigid-body mode free", message=(
                f"the supports leave a rigid-body mode free ({free}): hold more DOFs, or opt into weak "
                f"grounding springs with [physics] grounding = true"))
        warnings.warn(SceneWarning(
            f"scene {name!r}: the supports leave a rigid-body mode free ({free}); grounding springs of "
            f"{stiffness:g} kN/mm on every free DOF ([physics] grounding) remove it"), stacklevel=3)

    outside = [list(pair) for pair in output["thermo"] if not 0 <= pair[1] < lattice.n_particles]
    if outside:
        raise ctx.error("output.thermo", raw["output"]["thermo"],
                        f"has particle ids outside 0..{lattice.n_particles - 1}: {show_value(outside)}")

    if initial_chi is not None:
        n = lattice.n_particles
        if initial_chi.shape != (n,):
            raise SceneError("initial_chi", f"<array of shape {initial_chi.shape}>", message=(
                f"initial_chi has shape {initial_chi.shape}; the lattice ({lattice.nelx} x {lattice.nely}) "
                f"has {n} particles"))
        bad = ~np.isfinite(initial_chi) | (initial_chi < opt["chi_min"]) | (initial_chi > 1)
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise SceneError("initial_chi", float(initial_chi[i]), message=(
                f"initial_chi[{i}] = {initial_chi[i]!r} is outside [chi_min, 1] = [{opt['chi_min']!r}, 1]"))
        initial_chi = _read_only(initial_chi.copy())

    return Scene(
        name=name, description=description, source=source, lattice=lattice,
        material=Material(**mat), potential=get_potential(mat["potential"], k0=mat["k0"], a=mat["a"]),
        optimization=OptimizationSettings(**opt),
        physics=Physics(geometric_nonlinearity=phys["geometric_nonlinearity"], grounding_stiffness=stiffness,
                        mass_mg=phys["mass_mg"]),
        solver=solver, boundary=conditions,
        fixed_dofs=_read_only(fixed_dofs), prescribed=_read_only(prescribed), forces=_read_only(forces),
        initial_chi=initial_chi if initial_chi is not None else uniform, thermo=output["thermo"],
        overrides=record, _raw=raw, _origins=origins,
    )


def _jsonable(value):
    """Plain Python (dict, list, str, float, int, bool, None) for json.dumps."""
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return [_jsonable(v) for v in value.tolist()]
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value
