"""The original C++ DETO2D keyword input files (``.dat``), read as scenes.

Importing :mod:`deto_newton` registers :func:`read_deto2d` in ``scene.SCENE_READERS``, so
``load_case("model.dat")`` and ``deto run model.dat`` accept such files. One keyword per line
with its arguments; ``#`` starts a comment anywhere on a line; particle ids are 0-based and
row-major (DESIGN.md "Lattice"). Each keyword maps onto the TOML schema of
:mod:`deto_newton.scene`::

    geometry NELX NELY D MASS           [lattice] nelx, nely, diameter_mm; [physics] mass_mg
    init_chi uniform VALUE              [optimization] initial_chi = VALUE
    init_chi file DUMPFILE STEP         the explicit initial design: the ``chi`` column of timestep
                                        STEP of a LAMMPS-style dump (path relative to the .dat file)
    tol_chi VALUE                       [optimization] tol
    move VALUE                          [optimization] move (0.2 when absent, DETO2D's default)
    target_f VALUE                      [optimization] f (required)
    chi_min VALUE                       [optimization] chi_min; 0 or absent (DETO2D's default) becomes
                                        CHI_MIN_FOR_ZERO = 1e-3, with a SceneWarning
    ppow VALUE                          [optimization] p (2 when absent)
    filtering on RMIN BETA | off        [optimization] filter, r_min (mm), beta (absent: the tool's
                                        defaults, filter on, r_min 1.1 mm, beta 1)
    interaction TYPE K [A]              [material] potential, k0, a (required): lin, tanh = weak,
                                        e-x = weak_t, e+x = weak_c, sinh = stiff; A needed unless lin
    quickmin ETOL AVERAGE DMAX DT OUT_EVERY [yes]
                                        [solver.quickmin] etol, average, dmax, dt; OUT_EVERY and the dump
                                        flag (yes | no) are checked, then ignored with a SceneWarning:
                                        dumps every N damped-dynamics steps are not supported
    setforce x|y ID VALUE               [[force]] (kN), one table per (dof, value)
    fix x|y ID                          [[support]], one table per dof
    setdisp x|y ID VALUE RATE           [[imposed]] (mm), one table per (dof, value); RATE (mm/µs) is
                                        [solver.quickmin] rate, which is one for all imposed DOFs: when
                                        the lines differ the smallest is taken, with a SceneWarning
    add_thermo x|y|Fx|Fy ID             [output] thermo: a history.csv column per step

The scene's solver stays Newton (``--solver quickmin`` takes the file's quick-min settings).
When the supports leave a rigid-body mode free (the original examples hold only y at two bottom
corners) the reader turns on ``[physics] grounding``, and the scene warns instead of refusing.
A keyword given twice keeps its last line, with a SceneWarning. Every error is a
:class:`Deto2dError` (a SceneError) whose message names the file, line and keyword, e.g.
``model.dat:12: setdisp: particle id 5000 is out of range 0..2684``.
"""
from __future__ import annotations

import difflib
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path

import numpy as np

from .errors import SceneError, SceneWarning
from .lattice import build_lattice
from .output import read_dump
from .scene import SCENE_READERS, SCHEMA, rigid_body_modes
from .thermo import QUANTITIES as THERMO_QUANTITIES

SUFFIX = ".dat"
POTENTIALS = {"lin": "lin", "tanh": "weak", "e-x": "weak_t", "e+x": "weak_c", "sinh": "stiff"}
DEFAULT_MOVE = 0.2  # DETO2D's move limit when the file gives none (ours is 0.1)
DEFAULT_PPOW = 2.0
# chi_min 0 (DETO2D's default) is outside the tool's (0, 1): void bonds need κ = χ_min^(2p) > 0.
# The tool's default (paper Table 2) keeps Newton's tangent well conditioned: κ = 1e-12 k0 at p = 2,
# whereas χ_min = 1e-6 would give 1e-24, singular to round-off next to solid bonds.
CHI_MIN_FOR_ZERO = SCHEMA["optimization"]["chi_min"].default
DOFS = ("x", "y")
USAGE = {
    "geometry": "geometry NELX NELY D MASS",
    "init_chi": "init_chi uniform VALUE | init_chi file DUMPFILE STEP",
    "tol_chi": "tol_chi VALUE",
    "move": "move VALUE",
    "target_f": "target_f VALUE",
    "chi_min": "chi_min VALUE",
    "ppow": "ppow VALUE",
    "filtering": "filtering on RMIN BETA | filtering off",
    "interaction": "interaction TYPE K [A]",
    "quickmin": "quickmin ETOL AVERAGE DMAX DT OUT_EVERY [yes]",
    "setforce": "setforce x|y ID VALUE",
    "fix": "fix x|y ID",
    "setdisp": "setdisp x|y ID VALUE RATE",
    "add_thermo": f"add_thermo {'|'.join(THERMO_QUANTITIES)} ID",
}
_REPEATABLE = ("setforce", "fix", "setdisp", "add_thermo")
_REQUIRED = ("geometry", "target_f", "interaction")


class Deto2dError(SceneError):
    """A bad line of a DETO2D input file; ``path``, ``line`` (None: the whole file) and ``keyword``."""

    def __init__(self, path: Path, line: int | None, keyword: str, text: str, value=None):
        where = f"{path}:{line}" if line is not None else f"{path}"
        super().__init__(keyword, value, text, message=f"{where}: {keyword}: {text}")
        self.path, self.line, self.keyword = path, line, keyword


@dataclass(frozen=True)
class Line:
    """One keyword line: its number (from 1), the keyword and its arguments."""

    number: int
    keyword: str
    args: tuple[str, ...]


def read_lines(path: Path) -> tuple[list[Line], str]:
    """The keyword lines of a file (comments and blank lines dropped) and its first comment."""
    lines, first_comment = [], ""
    with open(path, encoding="utf-8") as f:
        for number, text in enumerate(f, start=1):
            code, hash_, comment = text.partition("#")
            words = code.split()
            if words:
                lines.append(Line(number, words[0], tuple(words[1:])))
            elif hash_ and not lines and not first_comment:
                first_comment = comment.strip()
    return lines, first_comment


@dataclass
class _File:
    """What the lines of one file say, checked as they are read."""

    path: Path
    seen: dict = field(default_factory=dict)  # keyword -> the Line that set it (last wins)
    raw: dict = field(default_factory=lambda: {"optimization": {}, "physics": {}, "material": {},
                                               "solver": {"name": "newton"}, "output": {}})
    dump: tuple | None = None  # (Line, dump path, step) of `init_chi file`
    chi_min_line: Line | None = None
    dof_lines: list = field(default_factory=list)  # (Line, kind, particle, dof, value) of fix/setdisp/setforce
    rates: list = field(default_factory=list)  # (Line, rate) of setdisp
    thermo: list = field(default_factory=list)  # (Line, quantity, particle)
    out_every: tuple | None = None  # (Line, OUT_EVERY, dump flag) of quickmin: checked, then ignored

    # --- argument checks ------------------------------------------------------------------

    def error(self, line: Line, text: str, value=None) -> Deto2dError:
        return Deto2dError(self.path, line.number, line.keyword, text, value)

    def count(self, line: Line, low: int, high: int | None = None) -> None:
        n, high = len(line.args), low if high is None else high
        if not low <= n <= high:
            few = "missing arguments" if n < low else "too many arguments"
            raise self.error(line, f"{few} (got {n}); usage: {USAGE[line.keyword]}", list(line.args))

    def number(self, line: Line, index: int, name: str, kind: str = "float",
               valid: Callable[[float], bool] = lambda v: True, reason: str = ""):
        text = line.args[index]
        try:
            value = int(text) if kind == "int" else float(text)
        except ValueError:
            what = "an integer" if kind == "int" else "a number"
            raise self.error(line, f"{name} = {text!r} is not {what}; usage: {USAGE[line.keyword]}", text) from None
        if not math.isfinite(value):
            raise self.error(line, f"{name} = {text!r} is not a finite number", text)
        if not valid(value):
            raise self.error(line, f"{name} = {text} {reason}", value)
        return value

    def schema_number(self, line: Line, index: int, name: str, section: str, key: str):
        """Argument ``index`` as the value of TOML key ``section.key``, checked by the scene schema."""
        spec = SCHEMA[section][key]
        value = self.number(line, index, name, spec.kind, spec.valid, spec.reason)
        self.raw[section][key] = value
        return value

    def word(self, line: Line, index: int, name: str, allowed) -> str:
        text = line.args[index]
        if text not in allowed:
            raise self.error(line, f"{name} = {text!r} is unknown; allowed: {', '.join(allowed)}", text)
        return text

    # --- keywords -------------------------------------------------------------------------

    def take(self, line: Line) -> None:
        handler = getattr(self, f"_kw_{line.keyword}", None) if line.keyword in USAGE else None
        if handler is None:
            close = difflib.get_close_matches(line.keyword, USAGE, n=1)
            hint = f"did you mean {close[0]}? " if close else ""
            raise self.error(line, f"unknown keyword; {hint}known: {', '.join(USAGE)}", line.keyword)
        if line.keyword not in _REPEATABLE and line.keyword in self.seen:
            warnings.warn(SceneWarning(
                f"{self.path}:{line.number}: {line.keyword} repeats line {self.seen[line.keyword].number}; "
                f"the later line is used"), stacklevel=4)
        handler(line)
        self.seen[line.keyword] = line

    def _kw_geometry(self, line: Line) -> None:
        self.count(line, 4)
        self.raw["lattice"] = {}
        self.schema_number(line, 0, "NELX", "lattice", "nelx")
        self.schema_number(line, 1, "NELY", "lattice", "nely")
        self.schema_number(line, 2, "D", "lattice", "diameter_mm")
        self.schema_number(line, 3, "MASS", "physics", "mass_mg")

    def _kw_init_chi(self, line: Line) -> None:
        self.count(line, 1, 3)
        how = self.word(line, 0, "the source", ("uniform", "file"))
        self.dump = None
        self.raw["optimization"].pop("initial_chi", None)
        if how == "uniform":
            self.count(line, 2)
            self.raw["optimization"]["initial_chi"] = self.number(
                line, 1, "VALUE", valid=lambda v: 0 < v <= 1, reason="is outside (0, 1]")
        else:
            self.count(line, 3)
            step = self.number(line, 2, "STEP", "int")
            dump = Path(line.args[1])
            self.dump = (line, dump if dump.is_absolute() else self.path.parent / dump, step)

    def _kw_tol_chi(self, line: Line) -> None:
        self.count(line, 1)
        self.schema_number(line, 0, "VALUE", "optimization", "tol")

    def _kw_move(self, line: Line) -> None:
        self.count(line, 1)
        self.schema_number(line, 0, "VALUE", "optimization", "move")

    def _kw_target_f(self, line: Line) -> None:
        self.count(line, 1)
        self.raw["optimization"]["f"] = self.number(line, 0, "VALUE", valid=lambda v: 0 < v < 1,
                                                    reason="is outside (0, 1)")

    def _kw_chi_min(self, line: Line) -> None:
        self.count(line, 1)
        self.raw["optimization"]["chi_min"] = self.number(line, 0, "VALUE", valid=lambda v: 0 <= v < 1,
                                                          reason="is outside [0, 1)")
        self.chi_min_line = line

    def _kw_ppow(self, line: Line) -> None:
        self.count(line, 1)
        self.schema_number(line, 0, "VALUE", "optimization", "p")

    def _kw_filtering(self, line: Line) -> None:
        self.count(line, 1, 3)
        state = self.word(line, 0, "the state", ("on", "off"))
        opt = self.raw["optimization"]
        for key in ("r_min", "beta"):
            opt.pop(key, None)
        if state == "off":
            self.count(line, 1)
            opt["filter"] = False
        else:
            self.count(line, 3)
            opt["filter"] = True
            self.schema_number(line, 1, "RMIN", "optimization", "r_min")
            self.schema_number(line, 2, "BETA", "optimization", "beta")

    def _kw_interaction(self, line: Line) -> None:
        self.count(line, 2, 3)
        kind = self.word(line, 0, "TYPE", POTENTIALS)
        if kind != "lin":
            self.count(line, 3)
        self.raw["material"] = {"potential": POTENTIALS[kind]}
        self.schema_number(line, 1, "K", "material", "k0")
        if len(line.args) == 3:  # ignored by lin
            self.schema_number(line, 2, "A", "material", "a")

    def _kw_quickmin(self, line: Line) -> None:
        self.count(line, 5, 6)
        positive = {"valid": lambda v: v > 0, "reason": "must be > 0"}
        self.raw["solver"]["quickmin"] = {
            "etol": self.number(line, 0, "ETOL", **positive),
            "average": self.number(line, 1, "AVERAGE", "int", lambda v: v >= 1, "must be an integer >= 1"),
            "dmax": self.number(line, 2, "DMAX", **positive),
            "dt": self.number(line, 3, "DT", **positive),
        }
        every = self.number(line, 4, "OUT_EVERY", "int", lambda v: v >= 1, "must be an integer >= 1")
        flag = self.word(line, 5, "the dump flag", ("yes", "no")) if len(line.args) == 6 else None
        self.out_every = (line, every, flag)

    def _dof_line(self, line: Line, kind: str, n_args: int, value_name: str | None) -> None:
        self.count(line, n_args)
        dof = DOFS.index(self.word(line, 0, "the direction", DOFS))
        particle = self.number(line, 1, "ID", "int")
        value = self.number(line, 2, value_name) if value_name else None
        self.dof_lines.append((line, kind, particle, dof, value))

    def _kw_fix(self, line: Line) -> None:
        self._dof_line(line, "support", 2, None)

    def _kw_setforce(self, line: Line) -> None:
        self._dof_line(line, "force", 3, "VALUE")

    def _kw_setdisp(self, line: Line) -> None:
        self._dof_line(line, "imposed", 4, "VALUE")
        self.rates.append((line, self.number(line, 3, "RATE", valid=lambda v: v > 0, reason="must be > 0 (mm/µs)")))

    def _kw_add_thermo(self, line: Line) -> None:
        self.count(line, 2)
        quantity = self.word(line, 0, "the quantity", THERMO_QUANTITIES)
        self.thermo.append((line, quantity, self.number(line, 1, "ID", "int")))

    # --- the scene dict --------------------------------------------------------------------

    def finish(self, description: str) -> tuple[dict, np.ndarray | None]:
        for keyword in _REQUIRED:
            if keyword not in self.seen:
                raise Deto2dError(self.path, None, keyword, f"missing (required: {USAGE[keyword]})")
        raw, opt = self.raw, self.raw["optimization"]
        raw["description"] = description or f"DETO2D input file {self.path.name}"
        opt.setdefault("move", DEFAULT_MOVE)
        opt.setdefault("p", DEFAULT_PPOW)
        if opt.get("chi_min", 0.0) == 0.0:
            where = (f"chi_min 0 on line {self.chi_min_line.number}" if self.chi_min_line is not None
                     else "no chi_min line (DETO2D's default 0)")
            warnings.warn(SceneWarning(
                f"{self.path}: {where}: χ_min must be > 0 here (void bonds keep κ = χ_min^(2p) > 0); using "
                f"{CHI_MIN_FOR_ZERO:g}, the tool's default, because smaller values leave Newton's tangent "
                f"singular to round-off (κ = 1e-24 at χ_min = 1e-6)"), stacklevel=4)
            opt["chi_min"] = CHI_MIN_FOR_ZERO
        chi_min = opt["chi_min"]
        if not chi_min < opt["f"]:
            raise self.error(self.seen["target_f"], f"VALUE = {opt['f']!r} must exceed chi_min = {chi_min!r}",
                             opt["f"])
        if opt.get("initial_chi", 1.0) < chi_min:
            raise self.error(self.seen["init_chi"], f"VALUE = {opt['initial_chi']!r} is below chi_min = "
                                                    f"{chi_min!r}", opt["initial_chi"])

        lat = raw["lattice"]
        lattice = build_lattice(lat["nelx"], lat["nely"], lat["diameter_mm"])
        n = lattice.n_particles
        id_lines = sorted([(t[0], t[2]) for t in self.thermo] + [(d[0], d[2]) for d in self.dof_lines],
                          key=lambda pair: pair[0].number)
        for line, particle in id_lines:  # the first bad line of the file
            if not 0 <= particle < n:
                geometry = self.seen["geometry"]
                raise self.error(line, f"particle id {particle} is out of range 0..{n - 1} (geometry "
                                       f"{' '.join(geometry.args[:2])} on line {geometry.number})", particle)
        self._boundary_tables(raw)
        if self.rates:
            self._rate(raw)
        raw["output"]["thermo"] = [[quantity, particle] for _, quantity, particle in self.thermo]
        if self.out_every is not None:
            line, every, flag = self.out_every
            ignored = f"OUT_EVERY = {every}" + (f" and the dump flag {flag}" if flag else "")
            warnings.warn(SceneWarning(
                f"{self.path}:{line.number}: quickmin: {ignored} ignored: dumps every N damped-dynamics "
                f"steps are not supported (deto run --dump-every N dumps every N optimisation steps)"),
                stacklevel=4)

        constrained = [2 * p + dof for _, kind, p, dof, _ in self.dof_lines if kind != "force"]
        if rigid_body_modes(lattice.positions, np.array(constrained, dtype=np.int64)):
            raw["physics"]["grounding"] = True  # the scene warns which mode the springs hold
        return raw, (self._dump_design(n, chi_min) if self.dump is not None else None)

    def _boundary_tables(self, raw: dict) -> None:
        """[[support]], [[imposed]], [[force]] tables, one per (kind, dof, value); conflicts name both lines."""
        holder: dict[int, tuple] = {}  # flat dof -> (Line, kind, value) of fix/setdisp
        forced: dict[int, tuple] = {}  # flat dof -> (Line, value) of setforce
        groups: dict[tuple, set] = {}  # (kind, dof, value) -> particles; tables in first-seen order
        for kind in ("support", "imposed", "force"):
            for line, k, particle, dof, value in self.dof_lines:
                if k != kind:
                    continue
                flat, where = 2 * particle + dof, f"particle {particle} {DOFS[dof]}"
                if kind == "force":
                    if flat in holder:
                        first = holder[flat][0]
                        raise self.error(line, f"{where} is held by {first.keyword} on line {first.number}; "
                                               f"a force on it does nothing", particle)
                    if flat in forced and forced[flat][1] != value:
                        raise self.error(line, f"{where} already has the force {forced[flat][1]:g} kN "
                                               f"(line {forced[flat][0].number})", value)
                    forced[flat] = (line, value)
                elif flat in holder and holder[flat][1:] != (kind, value):
                    first, first_kind, first_value = holder[flat]
                    said = "fixes it" if first_kind == "support" else f"imposes {first_value:g} mm"
                    raise self.error(line, f"{where}: line {first.number} ({first.keyword}) already {said}", particle)
                else:
                    holder[flat] = (line, kind, value)
                groups.setdefault((kind, dof, value), set()).add(particle)
        for (kind, dof, value), ids in groups.items():
            name = {"support": "fix", "imposed": "setdisp", "force": "setforce"}[kind]
            table = {"label": f"{name} {DOFS[dof]}" + (f" {value:g}" if value is not None else ""),
                     "region": {"ids": sorted(ids)}, "dofs": DOFS[dof]}
            if value is not None:
                table["value"] = value
            raw.setdefault(kind, []).append(table)

    def _rate(self, raw: dict) -> None:
        rates = sorted({rate for _, rate in self.rates})
        if len(rates) > 1:
            lines = ", ".join(str(line.number) for line, _ in self.rates)
            warnings.warn(SceneWarning(
                f"{self.path}: setdisp lines {lines} ramp at different rates ({', '.join(f'{r:g}' for r in rates)} "
                f"mm/µs); damped dynamics ramps every imposed DOF at one rate: using the smallest, {rates[0]:g} "
                f"(Newton does not ramp in time)"), stacklevel=5)
        raw["solver"].setdefault("quickmin", {})["rate"] = rates[0]

    def _dump_design(self, n: int, chi_min: float) -> np.ndarray:
        line, dump, step = self.dump
        if not dump.is_file():
            raise self.error(line, f"the dump file {str(dump)!r} does not exist", str(dump))
        try:
            columns = read_dump(dump, step)
        except ValueError as exc:
            raise self.error(line, str(exc), step) from None
        if "chi" not in columns:
            raise self.error(line, f"{dump} timestep {step} has no chi column (columns: {', '.join(columns)})",
                             step)
        chi = np.asarray(columns["chi"], dtype=float)
        if chi.shape != (n,):
            geometry = self.seen["geometry"]
            raise self.error(line, f"{dump} timestep {step} has {chi.size} particles; the lattice of geometry "
                                   f"{' '.join(geometry.args[:2])} (line {geometry.number}) has {n}", step)
        ids = columns.get("id")
        if ids is not None and not (np.array_equal(ids, np.arange(n)) or np.array_equal(ids, np.arange(1, n + 1))):
            raise self.error(line, f"{dump} timestep {step}: the particle ids are not 0..{n - 1} (or 1..{n})", step)
        bad = ~np.isfinite(chi) | (chi < 0) | (chi > 1)
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise self.error(line, f"{dump} timestep {step}: chi of particle {i} = {float(chi[i])!r} is outside [0, 1]",
                             float(chi[i]))
        low = chi < chi_min
        if np.any(low):
            warnings.warn(SceneWarning(
                f"{self.path}:{line.number}: init_chi: {int(low.sum())} particles of {dump} timestep {step} have "
                f"chi below chi_min = {chi_min:g}; raised to chi_min"), stacklevel=5)
            chi = np.maximum(chi, chi_min)
        return chi


def read_deto2d(path: str | PathLike) -> tuple[dict, np.ndarray | None]:
    """A DETO2D input file as (dict in the TOML schema, explicit initial χ or None).

    ``load_case`` calls this for ``.dat`` files; the dict goes through the scene's own
    validation afterwards. Raises :class:`Deto2dError` naming the line and keyword.
    """
    path = Path(path)
    lines, description = read_lines(path)
    file = _File(path)
    for line in lines:
        file.take(line)
    return file.finish(description)


SCENE_READERS[SUFFIX] = read_deto2d
