"""Region selection: a TOML ``region = {...}`` table turned into the ids of the particles it selects.

The region keys (rows, x, y, x_mm, y_mm, near, outermost, corner, closest, ids) are described
in :mod:`deto_newton.scene`; :func:`select_region` intersects them in the order written.
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .errors import SceneError, show_key, show_value
from .lattice import Lattice
from .schema import coerce, ParseContext

SELECTION_TOLERANCE = 1.0e-6  # region bounds are inclusive within this many diameters
REGION_KEYS = ("rows", "x", "y", "x_mm", "y_mm", "near", "outermost", "corner", "closest", "ids")
_ROW_WORDS = ("bottom", "top", "middle", "even", "odd", "all")
_CORNERS = ("bottom-left", "bottom-right", "top-left", "top-right")


def _pair(ctx: ParseContext, key: str, value) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ctx.error(key, value, "must be a pair [lo, hi]")
    lo, hi = (coerce(ctx, key, v, "float") for v in value)
    if lo > hi:
        raise ctx.error(key, value, "must have lo <= hi")
    return lo, hi


def _point(ctx: ParseContext, key: str, value) -> np.ndarray:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ctx.error(key, value, "must be a point [x, y]")
    return np.array([coerce(ctx, key, v, "float") for v in value])


def _row_selection(ctx: ParseContext, key: str, value, lattice: Lattice) -> np.ndarray:
    nely, rows = lattice.nely, lattice.rows
    if isinstance(value, str):
        words = {"bottom": rows == 0, "top": rows == nely - 1, "middle": rows == (nely - 1) // 2,
                 "even": rows % 2 == 0, "odd": rows % 2 == 1, "all": np.ones(len(rows), bool)}
        if value not in words:
            raise ctx.error(key, value, f"is unknown; allowed: {', '.join(_ROW_WORDS)}, a row or [first, last]")
        return np.flatnonzero(words[value])
    bounds = list(value) if isinstance(value, (list, tuple)) else [value]
    if len(bounds) not in (1, 2):
        raise ctx.error(key, value, "must be a row word, a row number or [first, last]")
    numbers = []
    for b in bounds:
        b = coerce(ctx, key, b, "int")
        if not -nely <= b < nely:
            raise ctx.error(key, value, f"is outside the rows 0..{nely - 1} (or -{nely}..-1 from the top)")
        numbers.append(b % nely)
    if numbers[0] > numbers[-1]:
        raise ctx.error(key, value, "must have first <= last")
    return lattice.in_rows(numbers[0], numbers[-1])


def _region_key(ctx: ParseContext, key: str, name: str, value, lattice: Lattice, span: np.ndarray) -> np.ndarray:
    """The particles that one region key selects (sorted ids)."""
    tol = SELECTION_TOLERANCE * lattice.diameter_mm
    n = lattice.n_particles
    if name == "rows":
        return _row_selection(ctx, key, value, lattice)
    if name in ("x", "y", "x_mm", "y_mm"):
        lo, hi = _pair(ctx, key, value)
        axis = 0 if name[0] == "x" else 1
        scale = 1.0 if name.endswith("_mm") else span[axis]
        rng = (lo * scale - tol, hi * scale + tol)
        return lattice.in_box(x_range=rng if axis == 0 else None, y_range=rng if axis == 1 else None)
    if name == "near":
        if not isinstance(value, Mapping):
            raise ctx.error(key, value, "must be a table { point = [fx, fy], radius_mm = r }")
        for sub in value:
            if sub not in ("point", "point_mm", "radius_mm"):
                raise ctx.unknown(f"{key}.{sub}", value[sub], ("point", "point_mm", "radius_mm"))
        if ("point" in value) == ("point_mm" in value):
            raise ctx.error(key, value, "needs exactly one of point (span fractions) or point_mm")
        if "radius_mm" not in value:
            raise ctx.error(key, value, "needs radius_mm")
        radius = coerce(ctx, f"{key}.radius_mm", value["radius_mm"], "float")
        if radius < 0:
            raise ctx.error(f"{key}.radius_mm", value["radius_mm"], "must be >= 0")
        point = (_point(ctx, f"{key}.point", value["point"]) * span if "point" in value
                 else _point(ctx, f"{key}.point_mm", value["point_mm"]))
        return lattice.near(point, radius + tol)
    if name == "outermost":
        if value == "both":
            return np.union1d(lattice.outermost("left"), lattice.outermost("right"))
        if value not in ("left", "right"):
            raise ctx.error(key, value, "is unknown; allowed: left, right, both")
        return lattice.outermost(value)
    if name == "corner":
        if value not in _CORNERS:
            raise ctx.error(key, value, f"is unknown; allowed: {', '.join(_CORNERS)}")
        vertical, side = value.split("-")
        ends = lattice.outermost(side)
        return ends[[0 if vertical == "bottom" else -1]]
    if name == "ids":
        if not isinstance(value, (list, tuple)) or not value:
            raise ctx.error(key, value, "must be a non-empty array of particle ids")
        ids = np.array([coerce(ctx, key, v, "int") for v in value], dtype=np.int64)
        if np.any((ids < 0) | (ids >= n)):
            raise ctx.error(key, value, f"has ids outside 0..{n - 1}")
        return np.unique(ids)
    raise AssertionError(name)


def select_region(ctx: ParseContext, path: str, region, lattice: Lattice) -> np.ndarray:
    """Sorted ids of the particles a region selects; SceneError when it selects none."""
    if not isinstance(region, Mapping) or not region:
        raise ctx.error(f"{path}.region", region, f"must be a non-empty inline table with keys from: "
                                                  f"{', '.join(REGION_KEYS)}")
    span = lattice.positions.max(axis=0)  # rightmost particle centre, top row (bottom-left is the origin)
    ids = np.arange(lattice.n_particles)
    for name, value in region.items():
        if name not in REGION_KEYS:
            raise ctx.unknown(f"{path}.region.{name}", value, REGION_KEYS)
        if name == "closest":
            continue
        chosen = np.intersect1d(ids, _region_key(ctx, f"{path}.region.{name}", name, value, lattice, span),
                                assume_unique=True)
        if len(chosen) == 0:
            key = f"{path}.region.{name}"
            before = "" if len(ids) == lattice.n_particles else " left by the keys before it"
            via = f" (set by override {ctx.origins[key]})" if key in ctx.origins else ""
            raise SceneError(key, value, "selects no particle", message=(
                f"{show_key(path)} region = {show_value(region)} selects no particle: "
                f"{name} = {show_value(value)}{via} matches none of the {len(ids)} particles{before} "
                f"(lattice nelx = {lattice.nelx}, nely = {lattice.nely})"))
        ids = chosen
    if "closest" in region:
        point = _point(ctx, f"{path}.region.closest", region["closest"]) * span
        d = np.hypot(*(lattice.positions[ids] - point).T)
        ids = ids[[int(np.flatnonzero(d <= d.min() + SELECTION_TOLERANCE * lattice.diameter_mm)[0])]]
    return ids
