"""The paper's cases resolve to the particle sets DESIGN.md "Cases" describes.

Expected sets are computed here from the DESIGN.md lattice formula (row j, column i:
x = (j mod 2)·D/2 + i·D, y = j·D·cos 30°) and the case text, not from the region code.
"""
import json

import numpy as np
import pytest

import cases
from deto_newton.scene import load_case

CASES = ["three_support_top", "three_support_settlement", "doubly_fixed_beam", "cantilever", "beam_force"]
EPS = 1e-9


def coordinates(nelx, nely, d=1.0):
    """(N, 2) positions and (N,) rows, ids row-major from the bottom-left."""
    pts, rows = [], []
    for j in range(nely):
        for i in range(nelx if j % 2 == 0 else nelx - 1):
            pts.append(((j % 2) * d / 2 + i * d, j * d * np.cos(np.pi / 6)))
            rows.append(j)
    return np.array(pts), np.array(rows)


def ids(mask):
    return set(np.flatnonzero(mask).tolist())


def between(v, lo, hi):
    return (v >= lo - EPS) & (v <= hi + EPS)


def fixed_set(scene):
    return {(int(p), int(d)) for p, d in scene.fixed_dofs}


def prescribed_set(scene):
    return {(int(p), int(d), round(float(v), 12)) for p, d, v in scene.prescribed}


def pinned(particles):
    return {(p, d) for p in particles for d in (0, 1)}


def row_ends(rows, side):
    out = set()
    for j in np.unique(rows):
        members = np.flatnonzero(rows == j)
        out.add(int(members[0] if side == "left" else members[-1]))
    return out


def test_names_and_paths():
    assert cases.names() == sorted(CASES)
    for name in CASES:
        assert cases.path(name).is_file() and cases.path(name).suffix == ".toml"
        assert cases.read_text(name).strip()
    with pytest.raises(ValueError, match="nope"):
        cases.path("nope")


def test_three_support_top():
    scene = load_case("three_support_top")
    assert (scene.lattice.nelx, scene.lattice.nely, scene.optimization.f) == (90, 30, 0.3)
    assert scene.material.potential == "weak"
    pos, _ = coordinates(90, 30)
    x, y = pos.T
    bottom, top = np.isclose(y, 0), np.isclose(y, y.max())
    supports = [ids(bottom & between(x, lo, hi)) for lo, hi in ((0, 9), (40, 49), (80, 89))]
    assert [len(s) for s in supports] == [10, 10, 10]
    plate = ids(top & between(x, 40, 49))
    assert len(plate) == 9  # the top row (29) is odd: x = 40.5 .. 48.5
    assert fixed_set(scene) == pinned(set().union(*supports)) | {(p, 0) for p in plate}
    assert prescribed_set(scene) == {(p, 1, -0.4) for p in plate}
    assert len(scene.forces) == 0


def test_three_support_settlement():
    scene = load_case("three_support_settlement")
    assert (scene.lattice.nelx, scene.lattice.nely, scene.optimization.f) == (90, 30, 0.25)
    pos, _ = coordinates(90, 30)
    x, y = pos.T
    bottom = np.isclose(y, 0)
    left, right, centre = (ids(bottom & between(x, lo, hi)) for lo, hi in ((0, 4), (85, 89), (40, 49)))
    assert (len(left), len(right), len(centre)) == (5, 5, 10)
    assert fixed_set(scene) == pinned(left | right) | {(p, 0) for p in centre}
    assert prescribed_set(scene) == {(p, 1, -1.0) for p in centre}


def test_doubly_fixed_beam():
    scene = load_case("doubly_fixed_beam")
    assert (scene.lattice.nelx, scene.lattice.nely, scene.optimization.f) == (90, 31, 0.4)
    pos, rows = coordinates(90, 31)
    x, y = pos.T
    height = y.max()
    middle_half = ids(between(y, 0.25 * height, 0.75 * height))
    ends = (row_ends(rows, "left") | row_ends(rows, "right")) & middle_half
    assert len(ends) == 30  # rows 8..22 on both ends
    assert set(np.unique(rows[list(ends)]).tolist()) == set(range(8, 23))
    centre = np.array([(x.min() + x.max()) / 2, (y.min() + y.max()) / 2])
    pad = ids(np.hypot(x - centre[0], y - centre[1]) <= 1.5)
    assert len(pad) == 7  # the centre particle and its six neighbours
    assert fixed_set(scene) == pinned(ends) | {(p, 0) for p in pad}
    assert prescribed_set(scene) == {(p, 1, -1.0) for p in pad}


def test_cantilever():
    scene = load_case("cantilever")
    assert (scene.lattice.nelx, scene.lattice.nely, scene.optimization.f) == (45, 15, 0.6)
    assert scene.material.potential == "lin"
    _, rows = coordinates(45, 15)
    clamped = {p for p in row_ends(rows, "left") if rows[p] % 2 == 0}
    assert len(clamped) == 8
    tip = [p for p in row_ends(rows, "right") if rows[p] == 7]
    assert fixed_set(scene) == pinned(clamped)
    assert prescribed_set(scene) == {(tip[0], 1, -0.2)}
    assert np.allclose(scene.lattice.positions[tip[0]], [43.5, 7 * np.cos(np.pi / 6)])


def test_beam_force():
    scene = load_case("beam_force")
    assert (scene.lattice.nelx, scene.lattice.nely, scene.optimization.f) == (75, 25, 0.6)
    pos, _ = coordinates(75, 25)
    x, y = pos.T
    corner_left = ids(np.isclose(x, 0) & np.isclose(y, 0))
    corner_right = ids(np.isclose(x, 74) & np.isclose(y, 0))
    load = ids(np.isclose(y, y.max()) & np.isclose(x, 37))
    assert fixed_set(scene) == pinned(corner_left) | {(p, 1) for p in corner_right}
    assert len(scene.prescribed) == 0
    assert {(int(p), int(d), float(v)) for p, d, v in scene.forces} == {(p, 1, -1.0) for p in load}


@pytest.mark.parametrize("name", CASES)
@pytest.mark.parametrize("nelx,nely", [(20, 8), (21, 9), (12, 5)])
def test_small_sizes(name, nelx, nely):
    scene = load_case(name, nelx=nelx, nely=nely)
    assert (scene.lattice.nelx, scene.lattice.nely) == (nelx, nely)
    assert all(len(bc.particles) > 0 for bc in scene.boundary)
    assert len(scene.fixed_dofs) > 0 and len(scene.prescribed) + len(scene.forces) > 0
    assert scene.fixed_dofs[:, 0].max() < scene.lattice.n_particles
    json.dumps(scene.to_dict())


@pytest.mark.parametrize("nelx", [20, 21, 33])
def test_three_support_regions_stay_symmetric(nelx):
    """Span fractions select mirror-image supports at any width."""
    scene = load_case("three_support_top", nelx=nelx, nely=6)
    x = scene.lattice.positions[:, 0]
    span = x.max()
    for bc in scene.boundary:
        xs = np.sort(x[bc.particles])
        if bc.label in ("left support", "right support"):
            continue
        assert np.allclose(xs + xs[::-1], span)  # centred on mid-span
    left = next(bc for bc in scene.boundary if bc.label == "left support")
    right = next(bc for bc in scene.boundary if bc.label == "right support")
    assert np.allclose(np.sort(span - x[left.particles]), np.sort(x[right.particles]))


@pytest.mark.parametrize("name", CASES)
@pytest.mark.parametrize("material", ["lin", "weak", "weak_t", "weak_c", "stiff"])
def test_every_case_takes_every_material(name, material):
    scene = load_case(name, material=material, nelx=12, nely=5)
    assert scene.material.potential == scene.potential.name == material
