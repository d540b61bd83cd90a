"""PNG figures of a run: the design as disks, U_tot against step, force–displacement curves.

Each function takes plain arrays and a path, draws on its own
``matplotlib.figure.Figure`` (no pyplot, so no global backend or figure state
is touched; the PNG is rendered by Agg), writes the file atomically and
returns its path.
"""
from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.collections import EllipseCollection
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from .output import atomic_write

DPI = 150
MIN_DISK_PIXELS = 2.0  # particles drawn smaller than this many pixels across are drawn as an image
VON_MISES_LABEL = "von Mises stress (kN/mm² = GPa)"


def _save(fig: Figure, path: str | os.PathLike) -> Path:
    return atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=DPI), binary=True)


def plot_design(path: str | os.PathLike, positions_mm: np.ndarray, radius_mm: float | np.ndarray,
                chi: np.ndarray, von_mises: np.ndarray | None = None, title: str = "",
                cmap: str = "jet", vmax: float | None = None) -> Path:
    """The design drawn as disks of the given radius (data units, so they tile like the lattice).

    With ``von_mises`` ((N,), kN/mm²) the disks are coloured by stress on
    ``cmap`` (0 to ``vmax``, default the largest value) and their opacity is χ,
    so voids are nearly invisible and solid particles opaque, as in the paper's
    figures. Without it they are grey levels of χ (white void, black solid).
    Positions are drawn as given (deformed or undeformed). Where a disk would be smaller than
    MIN_DISK_PIXELS (a 10⁶-particle design), the particles are drawn as an image instead
    (:func:`particle_image`): the same colours, rendered in about a second instead of many.
    """
    positions_mm = np.asarray(positions_mm, dtype=float)
    if positions_mm.ndim != 2 or positions_mm.shape[1] != 2:
        raise ValueError(f"positions_mm must be (N, 2), got shape {positions_mm.shape}")
    n = len(positions_mm)
    chi = np.asarray(chi, dtype=float)
    if chi.shape != (n,):
        raise ValueError(f"chi must have shape ({n},), got {chi.shape}")
    radius = np.broadcast_to(np.asarray(radius_mm, dtype=float), (n,))
    opacity = np.clip(chi, 0.0, 1.0)

    if von_mises is not None:
        von_mises = np.asarray(von_mises, dtype=float)
        if von_mises.shape != (n,):
            raise ValueError(f"von_mises must have shape ({n},), got {von_mises.shape}")
        finite = von_mises[np.isfinite(von_mises)]
        top = vmax if vmax is not None else (float(finite.max()) if finite.size else 1.0)
        norm = Normalize(0.0, top if top > 0 else 1.0)
        colour_map = colormaps[cmap]
        colours = colour_map(norm(von_mises))
        colours[:, 3] = opacity
        bar_label = VON_MISES_LABEL
    else:
        norm = Normalize(0.0, 1.0)
        colour_map = colormaps["Greys"]
        colours = colour_map(norm(opacity))
        bar_label = "χ (design density)"

    lo = (positions_mm - radius[:, None]).min(axis=0) if n else np.zeros(2)
    hi = (positions_mm + radius[:, None]).max(axis=0) if n else np.ones(2)
    extent = np.maximum(hi - lo, 1e-12)
    width_in = 9.0
    height_in = float(np.clip(width_in * 0.82 * extent[1] / extent[0] + 0.9, 2.0, 12.0))

    fig = Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    width_px = 0.85 * width_in * DPI  # the axes' share of the figure, about
    if 2.0 * float(np.max(radius, initial=0.0)) * width_px / extent[0] < MIN_DISK_PIXELS:
        # disks smaller than a pixel (10⁵–10⁶ particles): the field as an image, in a fraction of the time
        shape = (max(1, int(round(width_px * extent[1] / extent[0]))), int(round(width_px)))
        ax.imshow(particle_image(positions_mm, colours, lo, hi, shape), origin="lower", interpolation="nearest",
                  extent=(lo[0], hi[0], lo[1], hi[1]))
    else:
        ax.add_collection(EllipseCollection(2 * radius, 2 * radius, np.zeros(n), units="xy", offsets=positions_mm,
                                            offset_transform=ax.transData, facecolors=colours, linewidths=0))
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    if title:
        ax.set_title(title)
    fig.colorbar(ScalarMappable(norm=norm, cmap=colour_map), ax=ax, label=bar_label,
                 fraction=0.05, pad=0.02, shrink=0.9)
    return _save(fig, path)


def particle_image(positions_mm: np.ndarray, colours: np.ndarray, lo, hi, shape: tuple[int, int]) -> np.ndarray:
    """(rows, columns, 4) RGBA image of particles: each pixel of the box ``lo``–``hi`` (mm) the
    mean colour of the particles whose centres fall in it, transparent where none does."""
    rows, columns = shape
    span = np.maximum(np.asarray(hi, dtype=float) - np.asarray(lo, dtype=float), 1e-300)
    cell = (np.asarray(positions_mm, dtype=float) - np.asarray(lo, dtype=float)) / span
    ix = np.clip((cell[:, 0] * columns).astype(int), 0, columns - 1)
    iy = np.clip((cell[:, 1] * rows).astype(int), 0, rows - 1)
    pixel = iy * columns + ix
    count = np.bincount(pixel, minlength=rows * columns)
    image = np.zeros((rows * columns, 4))
    for channel in range(4):
        image[:, channel] = np.bincount(pixel, weights=colours[:, channel], minlength=rows * columns)
    image[count > 0] /= count[count > 0, None]
    return image.reshape(rows, columns, 4)


def plot_history(path: str | os.PathLike, steps: Sequence[float], energy: Sequence[float],
                 label: str = "U_tot (kN·mm)", title: str = "") -> Path:
    """The objective against the optimisation step."""
    steps = np.asarray(steps, dtype=float)
    energy = np.asarray(energy, dtype=float)
    if steps.shape != energy.shape:
        raise ValueError(f"steps and energy differ in shape: {steps.shape} and {energy.shape}")
    fig = Figure(figsize=(6.4, 4.2), dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    ax.plot(steps, energy, marker="o" if len(steps) <= 60 else None, markersize=3, linewidth=1.5)
    ax.set_xlabel("optimisation step")
    ax.set_ylabel(label)
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title)
    return _save(fig, path)


def plot_force_displacement(path: str | os.PathLike,
                            curves: Sequence[tuple[str, Sequence[float], Sequence[float]]],
                            title: str = "", xlabel: str = "imposed displacement (mm)",
                            ylabel: str = "reaction (kN)") -> Path:
    """One line per ``(label, displacement_mm, reaction_kN)`` curve, with a legend."""
    if not curves:
        raise ValueError("plot_force_displacement needs at least one curve")
    fig = Figure(figsize=(6.4, 4.2), dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    for label, displacement_mm, reaction_kN in curves:
        displacement_mm = np.asarray(displacement_mm, dtype=float)
        reaction_kN = np.asarray(reaction_kN, dtype=float)
        if displacement_mm.shape != reaction_kN.shape:
            raise ValueError(f"curve {label!r}: displacement and reaction differ in shape: "
                             f"{displacement_mm.shape} and {reaction_kN.shape}")
        ax.plot(displacement_mm, reaction_kN, marker="." if len(displacement_mm) <= 60 else None,
                linewidth=1.5, label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if any(label for label, _, _ in curves):
        ax.legend()
    if title:
        ax.set_title(title)
    return _save(fig, path)


__all__ = ["particle_image", "plot_design", "plot_history", "plot_force_displacement", "VON_MISES_LABEL"]
