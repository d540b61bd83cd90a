"""Hexagonal particle lattice: positions, bonds, rest lengths, filter weights, region selectors.

Row j, column i: x = (j mod 2)·D/2 + i·D, y = j·D·cos 30° (mm); `nelx` particles on
even rows, `nelx − 1` on odd rows; ids row-major from the bottom-left.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

BOND_CUTOFF = 1.01  # bonds join pairs closer than this many diameters
ROW_SPACING = np.cos(np.pi / 6.0)


@dataclass(frozen=True)
class Lattice:
    """An undeformed hexagonal lattice and its bonds."""

    nelx: int
    nely: int
    diameter_mm: float
    positions: np.ndarray  # (N, 2) mm
    rows: np.ndarray  # (N,) row index j
    bonds: np.ndarray  # (M, 2) int, i < j, sorted
    rest_lengths: np.ndarray  # (M,) mm
    _tree: cKDTree = field(repr=False, compare=False)

    @property
    def n_particles(self) -> int:
        return len(self.positions)

    @property
    def n_bonds(self) -> int:
        return len(self.bonds)

    @property
    def unit_vectors(self) -> np.ndarray:
        """(M, 2) undeformed unit vectors from bond end i to end j."""
        d = self.positions[self.bonds[:, 1]] - self.positions[self.bonds[:, 0]]
        return d / self.rest_lengths[:, None]

    @property
    def width_mm(self) -> float:
        return self.nelx * self.diameter_mm

    @property
    def height_mm(self) -> float:
        return self.nely * self.diameter_mm * ROW_SPACING

    def coordination(self) -> np.ndarray:
        """Number of bonds at each particle."""
        return np.bincount(self.bonds.ravel(), minlength=self.n_particles)

    def mirror_images(self) -> np.ndarray:
        """(N,) the particle at each particle's mirror image about the vertical mid-line, −1
        where there is none (within 1e-6 D)."""
        x = self.positions[:, 0]
        mirrored = np.column_stack([x.min() + x.max() - x, self.positions[:, 1]])
        distance, image = self._tree.query(mirrored)
        return np.where(distance < 1e-6 * self.diameter_mm, image, -1)

    def filter_matrix(self, r_min_mm: float) -> sp.csr_matrix:
        """Sparse H with H_ik = max(0, r_min − r_ik) over pairs within r_min, H_ii = r_min."""
        n = self.n_particles
        pairs = self._tree.query_pairs(r_min_mm, output_type="ndarray")
        dist = np.linalg.norm(self.positions[pairs[:, 0]] - self.positions[pairs[:, 1]], axis=1)
        w = np.maximum(0.0, r_min_mm - dist)
        keep = w > 0
        i, k, w = pairs[keep, 0], pairs[keep, 1], w[keep]
        diag = np.arange(n)
        rows = np.concatenate([i, k, diag])
        cols = np.concatenate([k, i, diag])
        vals = np.concatenate([w, w, np.full(n, float(r_min_mm))])
        return sp.csr_matrix((vals, (rows, cols)), shape=(n, n))

    # --- region selectors (all return sorted particle ids) ---------------------------------

    def in_rows(self, first: int, last: int | None = None) -> np.ndarray:
        """Particles in rows first..last inclusive (negative rows count from the top)."""
        last = first if last is None else last
        first, last = (r % self.nely for r in (first, last))
        return np.flatnonzero((self.rows >= first) & (self.rows <= last))

    def in_box(self, x_range=None, y_range=None, candidates=None) -> np.ndarray:
        """Particles with x in x_range and y in y_range (mm, inclusive, small tolerance)."""
        ids = np.arange(self.n_particles) if candidates is None else np.asarray(candidates)
        tol = 1e-9 * self.diameter_mm
        keep = np.ones(len(ids), dtype=bool)
        for axis, rng in ((0, x_range), (1, y_range)):
            if rng is not None:
                c = self.positions[ids, axis]
                keep &= (c >= rng[0] - tol) & (c <= rng[1] + tol)
        return ids[keep]

    def near(self, point_mm, radius_mm: float) -> np.ndarray:
        """Particles within radius_mm of point_mm."""
        return np.sort(np.asarray(self._tree.query_ball_point(point_mm, radius_mm), dtype=int))

    def outermost(self, side: str) -> np.ndarray:
        """The leftmost (side='left') or rightmost ('right') particle of every row."""
        if side not in ("left", "right"):
            raise ValueError(f"side {side!r} must be 'left' or 'right'")
        starts = np.flatnonzero(np.r_[True, self.rows[1:] != self.rows[:-1]])
        ends = np.r_[starts[1:], self.n_particles] - 1
        return starts if side == "left" else ends


def particle_count(nelx: int, nely: int) -> int:
    return nelx * nely - nely // 2


def build_lattice(nelx: int, nely: int, diameter_mm: float = 1.0) -> Lattice:
    """Build the hexagonal lattice of DESIGN.md with its bonds (KD-tree neighbour search)."""
    if nelx < 2 or nely < 1:
        raise ValueError(f"lattice size nelx={nelx}, nely={nely}: need nelx >= 2 and nely >= 1")
    if not diameter_mm > 0:
        raise ValueError(f"diameter {diameter_mm!r} must be positive")
    per_row = np.where(np.arange(nely) % 2 == 0, nelx, nelx - 1)
    rows = np.repeat(np.arange(nely), per_row)
    row_starts = np.r_[0, np.cumsum(per_row)[:-1]]
    cols = np.arange(len(rows)) - row_starts[rows]
    positions = np.column_stack(
        [(rows % 2) * 0.5 * diameter_mm + cols * diameter_mm, rows * diameter_mm * ROW_SPACING]
    )
    tree = cKDTree(positions)
    bonds = tree.query_pairs(BOND_CUTOFF * diameter_mm, output_type="ndarray")
    bonds = np.sort(bonds, axis=1)
    bonds = bonds[np.lexsort((bonds[:, 1], bonds[:, 0]))]
    rest = np.linalg.norm(positions[bonds[:, 1]] - positions[bonds[:, 0]], axis=1)
    return Lattice(
        nelx=int(nelx), nely=int(nely), diameter_mm=float(diameter_mm), positions=positions,
        rows=rows, bonds=bonds.astype(np.int64), rest_lengths=rest, _tree=tree,
    )
