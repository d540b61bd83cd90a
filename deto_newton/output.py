"""The run folder's data files: JSON summaries, history CSV, design npz and LAMMPS-style dumps.

Every writer goes through :func:`atomic_open`: the content is written to a hidden
temporary file in the destination folder, flushed and fsync'ed, then moved over
the destination with ``os.replace``. A reader therefore sees either the previous
file or the complete new one, never a partial file, and a writer that fails
leaves the previous file untouched and no temporary file behind.

Dumps follow the LAMMPS text dump format that OVITO reads. Particle ids are
0-based and row-major from the bottom-left, as in the original DETO2D code and
in :mod:`deto_newton.lattice` (LAMMPS itself numbers from 1; OVITO accepts both).
"""
from __future__ import annotations

import csv
import dataclasses
import gzip
import json
import os
import platform
import tempfile
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager, suppress
from importlib import metadata
from pathlib import Path
from typing import IO, Any

import numpy as np

# The umask cannot be read without setting it; do it once, at import, before any threads exist.
_UMASK = os.umask(0)
os.umask(_UMASK)


# ---------------------------------------------------------------- atomic writes

def _fsync_directory(folder: Path) -> None:
    """Make a rename durable (POSIX); silently skipped where directories cannot be opened."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", **open_kwargs) -> Iterator[IO]:
    """Open ``path`` for writing so that it is replaced only if the ``with`` block completes.

    ``mode`` is ``"w"`` (text, UTF-8 unless ``encoding`` is given) or ``"wb"``.
    The temporary file ``.{name}.*.tmp`` lives in the same folder (so the final
    rename is atomic); it is removed if the block raises, including on
    KeyboardInterrupt. The folder must exist. A new file gets the usual
    permissions (0666 less the umask); a replaced file keeps its own.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open supports modes 'w' and 'wb', not {mode!r}")
    path = Path(path)
    if "b" not in mode:
        open_kwargs.setdefault("encoding", "utf-8")
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode, **open_kwargs) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        try:
            permissions = path.stat().st_mode & 0o7777
        except FileNotFoundError:
            permissions = 0o666 & ~_UMASK
        os.chmod(tmp_name, permissions)
        os.replace(tmp_name, path)
    except BaseException:
        with suppress(FileNotFoundError):
            os.unlink(tmp_name)
        raise
    _fsync_directory(path.parent)


def atomic_write(path: str | os.PathLike, writer: Callable[[IO], Any], binary: bool = False,
                 **open_kwargs) -> Path:
    """Call ``writer(file)`` on a temporary file and move it over ``path`` once it returns.

    If ``writer`` raises, ``path`` keeps its previous content and no temporary
    file is left. Returns ``path`` as a Path.
    """
    with atomic_open(path, "wb" if binary else "w", **open_kwargs) as handle:
        writer(handle)
    return Path(path)


# ---------------------------------------------------------------- JSON

def to_jsonable(obj: Any) -> Any:
    """A copy of ``obj`` made of JSON types: numpy scalars/arrays, paths, sets, tuples, dataclasses converted.

    Mapping keys become strings (numpy integer keys included). Non-finite floats
    stay floats and are written as ``NaN``/``Infinity``, which Python's json reads back.
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (int, float)) and not isinstance(obj, np.generic):
        return obj
    if isinstance(obj, np.generic):  # numpy scalars, np.float64 included
        return to_jsonable(obj.item())
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, Mapping):
        return {_json_key(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, (set, frozenset)):
        return sorted((to_jsonable(v) for v in obj), key=repr)
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return to_jsonable({f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)})
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    raise TypeError(f"cannot write an object of type {type(obj).__name__} to JSON: {obj!r:.80}")


def _json_key(key: Any) -> Any:
    key = to_jsonable(key)
    # json itself turns str, int, float, bool and None keys into strings; anything else by str().
    return key if key is None or isinstance(key, (str, int, float, bool)) else str(key)


def write_json(path: str | os.PathLike, data: Any) -> Path:
    """Write ``data`` as indented JSON (numpy values converted, see :func:`to_jsonable`), atomically."""
    text = json.dumps(to_jsonable(data), indent=2, ensure_ascii=False) + "\n"
    return atomic_write(path, lambda f: f.write(text))


def read_json(path: str | os.PathLike) -> Any:
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def package_versions() -> dict[str, str | None]:
    """Versions of Python and of the packages a run depends on (None for one that is not installed)."""
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for dist in ("numpy", "scipy", "scikit-sparse", "matplotlib", "deto-newton"):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = None
    return versions


# ---------------------------------------------------------------- history CSV

def _csv_cell(column: str, value: Any) -> str:
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    if isinstance(value, np.generic):
        value = value.item()
    if value is None:
        return ""
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)  # shortest string that round-trips exactly; 'nan', 'inf' included
    if isinstance(value, str):
        return value
    raise TypeError(f"history column {column!r}: cannot write a {type(value).__name__} to a CSV cell")


def _csv_value(text: str) -> Any:
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def write_history_csv(path: str | os.PathLike, rows: list[Mapping[str, Any]]) -> Path:
    """Write one row per optimisation step, atomically.

    The header is the union of the rows' keys in first-seen order, so columns
    that only later rows carry are appended; a row without a column leaves its
    cell empty. Floats are written with ``repr`` (bit-exact round trip), ints
    as ints, bools as True/False, None as an empty cell.
    """
    columns: dict[str, None] = {}
    for row in rows:
        columns.update(dict.fromkeys(row))
    header = list(columns)
    table = [[_csv_cell(c, row.get(c)) for c in header] for row in rows]

    def writer(f):
        out = csv.writer(f, lineterminator="\n")
        out.writerow(header)
        out.writerows(table)

    return atomic_write(path, writer, newline="")


def read_history_csv(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Rows of a history CSV with numbers converted back (int if written as int, float otherwise).

    Empty cells come back as None, True/False as bools, anything else as strings.
    """
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        try:
            header = next(reader)
        except StopIteration:
            return []
        rows = []
        for line_number, cells in enumerate(reader, start=2):
            if not cells:
                continue
            if len(cells) != len(header):
                raise ValueError(f"{path}: line {line_number} has {len(cells)} cells, the header {len(header)}")
            rows.append({c: _csv_value(v) for c, v in zip(header, cells)})
    return rows


# ---------------------------------------------------------------- design npz

def write_design_npz(path: str | os.PathLike, *, compressed: bool = True, **arrays: Any) -> Path:
    """``np.savez_compressed`` (``np.savez`` when not ``compressed``: a checkpoint written every
    step, where zlib would cost seconds at 10⁶ particles) of ``arrays`` to exactly ``path`` (no
    '.npz' appended), atomically.

    Entries that are None are left out, so optional arrays (stresses, ...) can
    be passed unconditionally. Object arrays are refused: the file must load
    without pickle.
    """
    kept = {name: np.asarray(value) for name, value in arrays.items() if value is not None}
    for name, value in kept.items():
        if value.dtype == object:
            raise TypeError(f"design array {name!r} has dtype object; npz files here are read without pickle")
    save = np.savez_compressed if compressed else np.savez
    return atomic_write(path, lambda f: save(f, **kept), binary=True)


def read_design_npz(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """All arrays of an npz file, loaded into memory (the file is closed on return)."""
    with np.load(path, allow_pickle=False) as data:
        return {name: data[name] for name in data.files}


# ---------------------------------------------------------------- LAMMPS-style dump

_INTEGER_COLUMNS = {"id", "type", "mol", "proc", "procp1", "ix", "iy", "iz"}


def step_dump_path(folder: str | os.PathLike, step: int, stem: str = "dump") -> Path:
    """``folder/{stem}.{step}.txt``: one file per step, loaded as a sequence by OVITO with ``dump.*.txt``."""
    return Path(folder) / f"{stem}.{int(step)}.txt"


def write_dump(path: str | os.PathLike, step: int, positions_mm: np.ndarray, radius_mm: float | np.ndarray,
               chi: np.ndarray, stress: np.ndarray | None = None, von_mises: np.ndarray | None = None,
               types: np.ndarray | None = None, box: Any = None,
               extra: Mapping[str, np.ndarray] | None = None) -> Path:
    """Write one timestep as a LAMMPS text dump readable by OVITO, atomically.

    Columns: ``id type x y z radius chi``, then ``sxx syy sxy`` when ``stress``
    ((N, 3) [σxx, σyy, σxy], kN/mm²) is given, ``svm`` when ``von_mises`` is,
    then the ``extra`` columns ((N,) each) in their order. Ids are 0..N-1 in
    the order of ``positions_mm`` (row-major, as in the original DETO2D code);
    z = 0; type is 1 unless ``types`` is given. ``box`` is
    ``[[xlo, xhi], [ylo, yhi]]`` or with a third z row; by default the particles'
    extent padded by the largest radius (z: ±radius). The boundaries are
    written non-periodic (``ff ff ff``): OVITO would otherwise wrap bonds
    across the cell between the lattice's left and right edges.

    One file holds one step; dump every step into separate files
    (:func:`step_dump_path`). Floats are written with 17 significant digits,
    so :func:`read_dump` returns exactly the values written.
    """
    positions_mm = np.asarray(positions_mm, dtype=float)
    if positions_mm.ndim != 2 or positions_mm.shape[1] != 2:
        raise ValueError(f"positions_mm must be (N, 2), got shape {positions_mm.shape}")
    n = len(positions_mm)
    radius = np.broadcast_to(np.asarray(radius_mm, dtype=float), (n,))
    columns: dict[str, np.ndarray] = {
        "id": np.arange(n),
        "type": np.ones(n, dtype=int) if types is None else _column("types", types, n).astype(int),
        "x": positions_mm[:, 0],
        "y": positions_mm[:, 1],
        "z": np.zeros(n),
        "radius": radius,
        "chi": _column("chi", chi, n),
    }
    if stress is not None:
        stress = np.asarray(stress, dtype=float)
        if stress.shape != (n, 3):
            raise ValueError(f"stress must be (N, 3) = ({n}, 3) [sxx, syy, sxy], got shape {stress.shape}")
        columns.update(sxx=stress[:, 0], syy=stress[:, 1], sxy=stress[:, 2])
    if von_mises is not None:
        columns["svm"] = _column("von_mises", von_mises, n)
    for name, values in (extra or {}).items():
        if name in columns or not name or any(ch.isspace() for ch in name):
            raise ValueError(f"extra dump column name {name!r} is empty, has spaces or is already used")
        columns[name] = _column(name, values, n)

    bounds = _box_bounds(box, positions_mm, radius)
    header = (
        f"ITEM: TIMESTEP\n{int(step)}\nITEM: NUMBER OF ATOMS\n{n}\nITEM: BOX BOUNDS ff ff ff\n"
        + "".join(f"{lo!r} {hi!r}\n" for lo, hi in bounds)
        + "ITEM: ATOMS " + " ".join(columns) + "\n"
    )
    is_int = [np.issubdtype(v.dtype, np.integer) for v in columns.values()]
    fmt = " ".join("%d" if i else "%.17g" for i in is_int)
    table = np.column_stack([v.astype(float) for v in columns.values()]) if n else np.empty((0, len(columns)))

    def writer(f):
        f.write(header)
        if n:
            np.savetxt(f, table, fmt=fmt)

    return atomic_write(path, writer)


def _column(name: str, values: Any, n: int) -> np.ndarray:
    values = np.asarray(values)
    if values.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {values.shape}")
    return values if np.issubdtype(values.dtype, np.integer) else values.astype(float)


def _box_bounds(box: Any, positions_mm: np.ndarray, radius: np.ndarray) -> list[tuple[float, float]]:
    if box is not None:
        b = np.asarray(box, dtype=float)
        if b.shape not in ((2, 2), (3, 2)):
            raise ValueError(f"box must be [[xlo, xhi], [ylo, yhi]] (optionally a z row), got shape {b.shape}")
        rows = [tuple(map(float, r)) for r in b]
        if len(rows) == 2:
            pad = float(radius.max()) if len(radius) else 0.5
            rows.append((-pad, pad))
        return rows
    if len(positions_mm) == 0:
        return [(0.0, 1.0), (0.0, 1.0), (-0.5, 0.5)]
    pad = float(radius.max())
    pad = pad if pad > 0 else 0.5
    lo, hi = positions_mm.min(axis=0) - pad, positions_mm.max(axis=0) + pad
    return [(float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1])), (-pad, pad)]


def _read_text_lines(path: Path) -> list[str]:
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt", encoding="utf-8") as f:
        return f.read().splitlines()


def _scan_dump(path: Path, lines: list[str]) -> list[tuple[int, int, int, list[str]]]:
    """(timestep, index of the first atom line, number of atoms, column names) for each frame.

    Sections are recognised by their ``ITEM:`` lines; sections other than
    TIMESTEP, NUMBER OF ATOMS, BOX BOUNDS and ATOMS (LAMMPS' UNITS, TIME) are skipped.
    """
    frames = []
    step = n = None
    i, total = 0, len(lines)

    def integer(at: int, what: str) -> int:
        text = lines[at].strip() if at < total else "<end of file>"
        try:
            return int(text.split()[0])
        except (ValueError, IndexError):
            raise ValueError(f"{path}: line {at + 1}: expected the {what} (an integer), found {text[:60]!r}") from None

    while i < total:
        line = lines[i].strip()
        if not line:
            i += 1
            continue
        if not line.startswith("ITEM:"):
            raise ValueError(f"{path}: line {i + 1}: expected an 'ITEM:' line, found {line[:60]!r}")
        item = line[len("ITEM:"):].strip()
        if item == "TIMESTEP":
            step, n = integer(i + 1, "timestep"), None
            i += 2
        elif item == "NUMBER OF ATOMS":
            if step is None:
                raise ValueError(f"{path}: line {i + 1}: 'ITEM: NUMBER OF ATOMS' before any 'ITEM: TIMESTEP'")
            n = integer(i + 1, "number of atoms")
            i += 2
        elif item.startswith("BOX BOUNDS"):
            i += 4
        elif item.startswith("ATOMS"):
            if step is None or n is None:
                raise ValueError(f"{path}: line {i + 1}: 'ITEM: ATOMS' without a preceding "
                                 "'ITEM: TIMESTEP' and 'ITEM: NUMBER OF ATOMS'")
            names = item[len("ATOMS"):].split()
            if not names:
                raise ValueError(f"{path}: line {i + 1}: 'ITEM: ATOMS' names no columns")
            if len(set(names)) != len(names):
                raise ValueError(f"{path}: line {i + 1}: repeated column names in {line!r}")
            first = i + 1
            if first + n > total:
                raise ValueError(f"{path}: timestep {step} announces {n} atoms but the file ends after "
                                 f"{total - first} (truncated dump?)")
            frames.append((step, first, n, names))
            i = first + n
            step = n = None
        else:  # ITEM: UNITS, ITEM: TIME, ...: skip its value lines
            i += 1
            while i < total and not lines[i].lstrip().startswith("ITEM:"):
                i += 1
    if step is not None:
        raise ValueError(f"{path}: timestep {step} has no 'ITEM: ATOMS' section (truncated dump?)")
    return frames


def dump_timesteps(path: str | os.PathLike) -> list[int]:
    """The timesteps stored in a dump file, in file order."""
    path = Path(path)
    return [frame[0] for frame in _scan_dump(path, _read_text_lines(path))]


def read_dump(path: str | os.PathLike, step: int | None = None) -> dict[str, np.ndarray]:
    """Columns of one timestep of a LAMMPS text dump (``.gz`` too), by the names in its ``ITEM: ATOMS`` line.

    ``step=None`` reads the last timestep; if a timestep occurs more than once
    the last occurrence is read. Rows are sorted by ``id`` when there is an id
    column. id, type and the other LAMMPS integer columns come back as int
    arrays, numeric columns as float arrays, non-numeric ones (``element``) as
    strings. ValueError when the header is malformed or the step is absent
    (the message lists the steps present).
    """
    path = Path(path)
    lines = _read_text_lines(path)
    frames = _scan_dump(path, lines)
    if not frames:
        raise ValueError(f"{path}: no 'ITEM: TIMESTEP' found; not a LAMMPS text dump")
    if step is None:
        frame = frames[-1]
    else:
        matching = [f for f in frames if f[0] == int(step)]
        if not matching:
            present = [f[0] for f in frames]
            listed = ", ".join(map(str, present[:20])) + (f", ... ({len(present)} in all)" if len(present) > 20 else "")
            raise ValueError(f"{path}: no timestep {step}; timesteps present: {listed}")
        frame = matching[-1]
    found_step, first, n, names = frame
    rows = lines[first:first + n]
    words = " ".join(rows).split()
    if len(words) != n * len(names):
        for k, row in enumerate(rows):
            if len(row.split()) != len(names):
                raise ValueError(f"{path}: line {first + k + 1} (timestep {found_step}) has "
                                 f"{len(row.split())} values for {len(names)} columns {names}")
    try:
        table = np.array(words, dtype=float).reshape(n, len(names))
        columns = {name: table[:, c] for c, name in enumerate(names)}
    except ValueError:  # a non-numeric column
        text = np.array(words, dtype=str).reshape(n, len(names))
        columns = {}
        for c, name in enumerate(names):
            try:
                columns[name] = text[:, c].astype(float)
            except ValueError:
                columns[name] = text[:, c]
    for name in _INTEGER_COLUMNS & columns.keys():
        values = columns[name]
        if values.dtype.kind == "f" and np.all(np.isfinite(values)) and np.all(values == np.round(values)):
            columns[name] = values.astype(np.int64)
    if "id" in columns:
        order = np.argsort(columns["id"], kind="stable")
        columns = {name: values[order] for name, values in columns.items()}
    return {name: np.ascontiguousarray(values) for name, values in columns.items()}


__all__ = [
    "atomic_open", "atomic_write", "to_jsonable", "write_json", "read_json", "package_versions",
    "write_history_csv", "read_history_csv", "write_design_npz", "read_design_npz",
    "write_dump", "read_dump", "dump_timesteps", "step_dump_path",
]
