"""Carrying a design onto a lattice of another size (deto_newton.resample, deto analyze --resample)."""
import numpy as np
import pytest

import deto_newton as dn
from deto_newton.cli import main
from deto_newton.output import write_design_npz
from deto_newton.resample import unit_square


def linear_field(positions_mm):
    u = unit_square(positions_mm)
    return 0.2 + 0.5 * u[:, 0] + 0.25 * u[:, 1]


def test_a_field_linear_in_the_relative_coordinates_is_carried_exactly_inside_the_hull():
    coarse, fine = dn.build_lattice(30, 10, 1.0), dn.build_lattice(91, 31, 1.0)
    chi = dn.resample_design(linear_field(coarse.positions), coarse.positions, fine.positions, 1e-3)
    u = unit_square(fine.positions)
    # away from the zigzag ends of the rows (nearest-particle fill there) the interpolation is exact
    row_ends = (u[:, 0] < 1.0 / 29) | (u[:, 0] > 1.0 - 1.0 / 29)
    assert np.count_nonzero(~row_ends) > 0.9 * fine.n_particles
    assert np.max(np.abs(chi - linear_field(fine.positions))[~row_ends]) < 1e-12
    # and everywhere within one coarse spacing's change of the field, inside [chi_min, 1]
    assert np.max(np.abs(chi - linear_field(fine.positions))) < 0.5 / 29 + 1e-12
    assert np.all((chi >= 1e-3) & (chi <= 1.0))


def test_onto_the_same_lattice_the_design_is_unchanged_and_volume_is_kept_on_a_finer_one():
    lattice = dn.build_lattice(40, 14, 1.0)
    rng = np.random.default_rng(3)
    u = unit_square(lattice.positions)
    chi = np.clip(0.4 + 0.3 * np.sin(6 * u[:, 0]) * np.cos(4 * u[:, 1]) + 0.01 * rng.standard_normal(len(u)),
                  1e-3, 1.0)
    assert np.allclose(dn.resample_design(chi, lattice.positions, lattice.positions, 1e-3), chi, rtol=0, atol=1e-14)
    finer = dn.build_lattice(160, 56, 1.0)
    carried = dn.resample_design(chi, lattice.positions, finer.positions, 1e-3)
    assert abs(np.mean(carried) - np.mean(chi)) < 5e-3


def test_bad_designs_are_named():
    lattice = dn.build_lattice(10, 4, 1.0)
    with pytest.raises(dn.SceneError, match=r"chi = \[3\].*one value per particle"):
        dn.resample_design(np.ones(3), lattice.positions, lattice.positions, 1e-3)
    chi = np.full(lattice.n_particles, 0.5)
    chi[4] = np.nan
    with pytest.raises(dn.SceneError, match="chi = nan must be finite"):
        dn.resample_design(chi, lattice.positions, lattice.positions, 1e-3)
    one_row = dn.build_lattice(10, 1, 1.0)
    with pytest.raises(dn.SceneError, match="target_positions = .* spanning an area"):
        dn.resample_design(np.full(lattice.n_particles, 0.5), lattice.positions, one_row.positions, 1e-3)


def test_deto_analyze_resamples_a_coarse_design_onto_the_scene_only_when_asked(tmp_path, capsys):
    coarse = dn.load_case("cantilever", nelx=20, nely=7)
    chi = np.where(unit_square(coarse.lattice.positions)[:, 1] > 0.5, 1.0, 0.2)  # stiff top half
    design = tmp_path / "design.npz"
    write_design_npz(design, chi=chi, positions=coarse.lattice.positions + 0.01,
                     displacements=np.full((coarse.n_particles, 2), 0.01))
    fine = ["--set", "lattice.nelx=40", "--set", "lattice.nely=14"]
    assert main(["analyze", "cantilever", *fine, "--design", str(design)]) == 2
    err = capsys.readouterr().err
    assert "chi has shape (137,)" in err and "--resample" in err
    assert main(["analyze", "cantilever", *fine, "--design", str(design), "--resample"]) == 0
    printed = capsys.readouterr().out
    energy = float(printed.split("U_tot = ")[1].split()[0])
    # the same structure at twice the resolution: the energy equals the analysis of the design
    # resampled by the library call
    scene = dn.load_case("cantilever", nelx=40, nely=14)
    carried = dn.resample_design(chi, coarse.lattice.positions, scene.lattice.positions, 1e-3)
    assert energy == pytest.approx(dn.analyze(scene, carried).energy, rel=1e-6)
    height = unit_square(scene.lattice.positions)[:, 1]  # the coarse rows at 0, 1/6, ..., 1: 0.2 up to 3/6, 1 from 4/6
    top, bottom = height >= 4 / 6 - 1e-12, height <= 3 / 6 + 1e-12
    assert np.allclose(carried[top], 1.0, rtol=0, atol=1e-12) and np.allclose(carried[bottom], 0.2, rtol=0, atol=1e-12)
    between = carried[~top & ~bottom]
    assert np.all((between >= 0.2) & (between <= 1.0)) and 0.4 < np.mean(between) < 0.8


def test_resampling_a_file_without_the_undeformed_lattice_is_refused_by_name(tmp_path, capsys):
    design = tmp_path / "chi_only.npz"
    write_design_npz(design, chi=np.full(137, 0.5))
    assert main(["analyze", "cantilever", "--set", "lattice.nelx=40", "--set", "lattice.nely=14",
                 "--design", str(design), "--resample"]) == 2
    err = capsys.readouterr().err.strip()
    assert "has no positions, displacements" in err and "\n" not in err
