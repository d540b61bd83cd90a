"""A design carried from one lattice onto another of the same scene at another size.

The case files write their regions relative to the domain, so a design optimised at one size
describes the same structure at any other once both lattices are put on the unit square (each
by the bounding box of its particle centres). χ at a new particle is the linear interpolation
on the old lattice's triangles (scipy.spatial.Delaunay of the old centres in millimetres); where
the new particle falls outside them (beyond the hull, or in a sliver the hull adds across the
zigzag ends of the rows, whose longest edge is more than SLIVER_EDGE particle spacings) it takes
the nearest old particle's χ.
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from scipy.spatial import Delaunay, cKDTree

from .errors import SceneError

SLIVER_EDGE = 1.5  # a lattice triangle's edges are one spacing; the hull's slivers √3 of them


def unit_square(positions_mm: np.ndarray) -> np.ndarray:
    """(N, 2) particle centres mapped onto [0, 1]² by their bounding box."""
    lo, hi = positions_mm.min(axis=0), positions_mm.max(axis=0)
    return (positions_mm - lo) / (hi - lo)


def resample_design(chi: np.ndarray, positions_mm: np.ndarray, target_positions_mm: np.ndarray,
                    chi_min: float) -> np.ndarray:
    """χ of the design ``chi`` (one value per particle at the undeformed ``positions_mm``)
    at the particles ``target_positions_mm``, clipped to [chi_min, 1]."""
    chi = np.asarray(chi, dtype=float)
    positions_mm = _centres("positions", positions_mm, least=3)
    target_positions_mm = _centres("target_positions", target_positions_mm, least=1)
    if chi.shape != (len(positions_mm),):
        raise SceneError("chi", chi.shape, f"must hold one value per particle of the design, ({len(positions_mm)},)")
    if not np.all(np.isfinite(chi)):
        raise SceneError("chi", float(chi[~np.isfinite(chi)][0]), "must be finite")
    lo, hi = positions_mm.min(axis=0), positions_mm.max(axis=0)
    target = lo + unit_square(target_positions_mm) * (hi - lo)  # in the old frame, mm
    tree = cKDTree(positions_mm)
    spacing_mm = float(np.median(tree.query(positions_mm, k=2)[0][:, 1]))
    triangles = Delaunay(positions_mm)
    corners = positions_mm[triangles.simplices]  # (T, 3, 2)
    longest_mm = np.max(np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2), axis=1)
    simplex = triangles.find_simplex(target)
    inside = simplex >= 0
    inside[inside] = longest_mm[simplex[inside]] <= SLIVER_EDGE * spacing_mm
    values = np.empty(len(target))
    affine = triangles.transform[simplex[inside]]  # (n, 3, 2): barycentric coordinates of a point
    first_two = np.einsum("nij,nj->ni", affine[:, :2], target[inside] - affine[:, 2])
    weights = np.column_stack([first_two, 1.0 - first_two.sum(axis=1)])
    values[inside] = np.einsum("ni,ni->n", weights, chi[triangles.simplices[simplex[inside]]])
    values[~inside] = chi[tree.query(target[~inside])[1]]
    return np.clip(values, chi_min, 1.0)


def _centres(key: str, points, least: int) -> np.ndarray:
    """``points`` as an (N, 2) float array of N ≥ ``least`` centres that span an area (both
    coordinates vary: a lattice of two or more rows), else a SceneError naming ``key``."""
    points = np.asarray(points, dtype=float)
    if (points.ndim != 2 or points.shape[1] != 2 or len(points) < least
            or not np.all(np.ptp(points, axis=0) > 0)):
        raise SceneError(key, points.shape, f"must be (N, 2) particle centres, N ≥ {least}, spanning an area "
                                            f"(a lattice of two or more rows and columns)")
    return points


def carried_design(arrays: Mapping[str, np.ndarray], target_positions_mm: np.ndarray, chi_min: float) -> np.ndarray:
    """:func:`resample_design` of a run's ``design.npz`` arrays (``chi``, the deformed
    ``positions`` and the ``displacements``, whose difference is the undeformed lattice)."""
    missing = [name for name in ("chi", "positions", "displacements") if name not in arrays]
    if missing:
        raise SceneError("design", sorted(arrays), f"has no {', '.join(missing)}: a run's design.npz has chi, "
                                                   f"positions and displacements")
    undeformed_mm = np.asarray(arrays["positions"], dtype=float) - np.asarray(arrays["displacements"], dtype=float)
    return resample_design(arrays["chi"], undeformed_mm, target_positions_mm, chi_min)
