"""Lattice geometry, bonds and the filter matrix."""
import numpy as np
import pytest

from deto_newton.lattice import build_lattice, particle_count


@pytest.mark.parametrize("nelx,nely", [(5, 4), (6, 5), (90, 30), (90, 31)])
def test_counts_and_coordinates(nelx, nely):
    lat = build_lattice(nelx, nely, diameter_mm=1.0)
    assert lat.n_particles == nelx * nely - nely // 2 == particle_count(nelx, nely)
    # row-major from bottom-left: first particle at the origin, row 1 shifted by D/2
    assert np.allclose(lat.positions[0], [0, 0])
    assert np.allclose(lat.positions[nelx], [0.5, np.sqrt(3) / 2])
    assert np.allclose(lat.positions[nelx - 1], [nelx - 1, 0])
    last_row_len = nelx if (nely - 1) % 2 == 0 else nelx - 1
    assert np.allclose(lat.positions[-1], [((nely - 1) % 2) * 0.5 + last_row_len - 1, (nely - 1) * np.sqrt(3) / 2])
    assert np.all(np.diff(lat.rows) >= 0)


def test_diameter_scales_geometry():
    a, b = build_lattice(7, 5, 1.0), build_lattice(7, 5, 2.5)
    assert np.allclose(b.positions, 2.5 * a.positions)
    assert np.array_equal(a.bonds, b.bonds)
    assert np.allclose(b.rest_lengths, 2.5)


def test_bonds_interior_six_and_unit_length():
    lat = build_lattice(12, 9)
    assert np.all(lat.bonds[:, 0] < lat.bonds[:, 1])
    assert np.allclose(lat.rest_lengths, 1.0)
    coord = lat.coordination()
    boundary = np.zeros(lat.n_particles, bool)
    boundary[lat.in_rows(0)] = boundary[lat.in_rows(-1)] = True
    boundary[lat.outermost("left")] = boundary[lat.outermost("right")] = True
    assert np.all(coord[~boundary] == 6)
    assert np.all(coord[boundary] < 6)
    # bond count of a triangular lattice: 3N minus the boundary deficit, each bond once
    assert len(np.unique(lat.bonds, axis=0)) == lat.n_bonds
    assert coord.sum() == 2 * lat.n_bonds
    assert np.allclose(np.linalg.norm(lat.unit_vectors, axis=1), 1.0)


def test_filter_matrix_rows_and_symmetry():
    lat = build_lattice(10, 8)
    r_min = 1.1
    H = lat.filter_matrix(r_min).toarray()
    assert np.allclose(H, H.T)
    assert np.allclose(np.diag(H), r_min)
    d = np.linalg.norm(lat.positions[:, None] - lat.positions[None], axis=2)
    expect = np.maximum(0.0, r_min - d)
    assert np.allclose(H, expect)
    # every interior particle sees itself and six neighbours at distance D
    interior = np.flatnonzero(lat.coordination() == 6)
    assert np.allclose(H[interior].sum(axis=1), r_min + 6 * (r_min - 1.0))
    # a radius below the spacing leaves only the diagonal
    assert np.count_nonzero(lat.filter_matrix(0.9).toarray() - 0.9 * np.eye(lat.n_particles)) == 0


def test_region_selectors():
    lat = build_lattice(10, 5)
    assert np.array_equal(lat.in_rows(0), np.arange(10))
    top = lat.in_rows(-1)
    assert np.all(lat.rows[top] == 4) and len(top) == 10
    box = lat.in_box(x_range=(2.0, 4.0), candidates=lat.in_rows(0))
    assert np.array_equal(box, [2, 3, 4])
    assert np.array_equal(lat.outermost("left"), [0, 10, 19, 29, 38])
    assert np.array_equal(lat.outermost("right"), [9, 18, 28, 37, 47])
    centre = lat.near((4.5, 0.0), 0.6)
    assert np.array_equal(centre, [4, 5])


@pytest.mark.parametrize("diameter", [1.0, 0.3])
def test_mirror_images_reflect_about_mid_span_and_pair_up(diameter):
    lat = build_lattice(7, 4, diameter_mm=diameter)
    image = lat.mirror_images()
    assert np.all(image >= 0) and np.array_equal(image[image], np.arange(lat.n_particles))
    span = lat.positions[:, 0].min() + lat.positions[:, 0].max()
    assert np.allclose(lat.positions[image], np.c_[span - lat.positions[:, 0], lat.positions[:, 1]])
    assert np.array_equal(lat.outermost("right"), image[lat.outermost("left")])


def test_bad_sizes():
    with pytest.raises(ValueError, match="nelx"):
        build_lattice(1, 5)
    with pytest.raises(ValueError, match="diameter"):
        build_lattice(5, 5, 0.0)
