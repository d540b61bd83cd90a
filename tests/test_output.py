"""Run-folder files and figures: atomic writes, round trips, dumps OVITO can read, non-empty PNGs."""
import json
import math
import time

import numpy as np
import pytest

from deto_newton.output import (
    atomic_open,
    atomic_write,
    dump_timesteps,
    package_versions,
    read_design_npz,
    read_dump,
    read_history_csv,
    read_json,
    step_dump_path,
    write_design_npz,
    write_dump,
    write_history_csv,
    write_json,
)
from deto_newton.plots import particle_image, plot_design, plot_force_displacement, plot_history

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def hex_positions(nelx, nely, d=1.0):
    """The DESIGN.md lattice, row-major from the bottom-left (kept local: this test needs no bonds)."""
    rows = []
    for j in range(nely):
        count = nelx if j % 2 == 0 else nelx - 1
        x = (j % 2) * d / 2 + np.arange(count) * d
        rows.append(np.column_stack([x, np.full(count, j * d * math.cos(math.pi / 6))]))
    return np.vstack(rows)


@pytest.fixture
def design():
    rng = np.random.default_rng(7)
    pos = hex_positions(12, 7)
    n = len(pos)
    chi = rng.uniform(1e-3, 1.0, n)
    stress = rng.normal(0.0, 0.3, (n, 3))
    svm = np.sqrt(stress[:, 0] ** 2 - stress[:, 0] * stress[:, 1] + stress[:, 1] ** 2 + 3 * stress[:, 2] ** 2)
    return pos + rng.normal(0, 1e-3, pos.shape), chi, stress, svm


def leftovers(folder, keep):
    return sorted(p.name for p in folder.iterdir() if p.name not in keep)


# ---------------------------------------------------------------- atomic writes

def test_atomic_write_replaces_and_leaves_no_temporary_file(tmp_path):
    target = tmp_path / "a.txt"
    atomic_write(target, lambda f: f.write("first"))
    atomic_write(target, lambda f: f.write("second"))
    assert target.read_text() == "second"
    assert leftovers(tmp_path, {"a.txt"}) == []


@pytest.mark.parametrize("binary", [False, True])
def test_failing_writer_keeps_previous_content_and_no_temporary_file(tmp_path, binary):
    target = tmp_path / "summary.json"
    write_json(target, {"old": 1})
    before = target.read_bytes()

    def writer(f):
        f.write(b"partial " * 1000 if binary else "partial " * 1000)
        f.flush()
        raise RuntimeError("killed midway")

    with pytest.raises(RuntimeError, match="killed midway"):
        atomic_write(target, writer, binary=binary)
    assert target.read_bytes() == before
    assert leftovers(tmp_path, {"summary.json"}) == []


def test_failing_writer_creates_nothing_when_there_was_no_file(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with atomic_open(tmp_path / "new.csv") as f:
            f.write("step\n1\n")
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_failing_figure_keeps_previous_png(tmp_path, design):
    pos, chi, _, _ = design
    target = plot_design(tmp_path / "design.png", pos, 0.5, chi)
    before = target.read_bytes()
    with pytest.raises(ValueError):
        plot_design(target, pos, 0.5, chi, von_mises=np.ones(3))
    assert target.read_bytes() == before
    assert leftovers(tmp_path, {"design.png"}) == []


def test_new_files_get_ordinary_permissions(tmp_path):
    target = atomic_write(tmp_path / "p.txt", lambda f: f.write("x"))
    assert target.stat().st_mode & 0o444 == 0o444  # readable by all, unlike mkstemp's 0600 (umask permitting)


# ---------------------------------------------------------------- JSON

def test_json_round_trip_with_numpy_values(tmp_path):
    data = {
        "nelx": np.int64(90),
        "f": np.float32(0.25),
        "energy": np.float64(1.0) / 3,
        "converged": np.bool_(True),
        "chi": np.array([0.1, 0.2, 1.0]),
        "fixed": np.array([[0, 1], [2, 0]], dtype=np.int32),
        "path": tmp_path,
        "nested": {"tuple": (1, 2.5), np.int64(3): "int key"},
        "none": None,
    }
    out = write_json(tmp_path / "summary.json", data)
    back = read_json(out)
    assert back["nelx"] == 90 and isinstance(back["nelx"], int)
    assert back["f"] == float(np.float32(0.25))
    assert back["energy"] == 1.0 / 3
    assert back["converged"] is True
    assert back["chi"] == [0.1, 0.2, 1.0]
    assert back["fixed"] == [[0, 1], [2, 0]]
    assert back["path"] == str(tmp_path)
    assert back["nested"] == {"tuple": [1, 2.5], "3": "int key"}
    assert back["none"] is None
    assert out.read_text().startswith('{\n  "nelx": 90')  # indent 2


def test_json_refuses_unknown_objects(tmp_path):
    with pytest.raises(TypeError, match="object"):
        write_json(tmp_path / "x.json", {"bad": object()})
    assert list(tmp_path.iterdir()) == []


def test_package_versions():
    versions = package_versions()
    assert set(versions) == {"python", "numpy", "scipy", "scikit-sparse", "matplotlib", "deto-newton"}
    assert versions["numpy"] == np.__version__
    assert versions["python"].count(".") == 2
    json.dumps(versions)


# ---------------------------------------------------------------- history CSV

def test_history_csv_round_trip_is_bit_exact_with_late_columns(tmp_path):
    rng = np.random.default_rng(3)
    rows = []
    for step in range(1, 6):
        row = {"step": step, "energy": float(rng.uniform()) * 1e-7, "reaction": np.float64(rng.normal()),
               "volume_fraction": 0.3 + 1e-17 * step, "max_change": 0.1 / 3, "iterations": np.int64(step * 3),
               "factorisations": step, "solver_seconds": time.perf_counter(), "seconds": 1 / 7}
        if step >= 3:
            row["temperature"] = float(rng.uniform()) ** 9  # issue 6's extra columns appear later
        if step == 4:
            row["note"] = "line search"
            row["energy"] = float("inf")
        rows.append(row)
    path = write_history_csv(tmp_path / "history.csv", rows)
    header = path.read_text().splitlines()[0].split(",")
    assert header == ["step", "energy", "reaction", "volume_fraction", "max_change", "iterations",
                      "factorisations", "solver_seconds", "seconds", "temperature", "note"]
    back = read_history_csv(path)
    assert len(back) == len(rows)
    for written, read in zip(rows, back):
        for key in header:
            if key not in written:
                assert read[key] is None
                continue
            value = written[key]
            value = value.item() if isinstance(value, np.generic) else value
            assert type(read[key]) is type(value), key
            assert read[key] == value, key  # == on floats: bit-identical round trip
    assert back[3]["energy"] == math.inf


def test_history_csv_nan_and_empty(tmp_path):
    path = write_history_csv(tmp_path / "h.csv", [{"step": 1, "reaction": float("nan"), "ok": True}])
    (row,) = read_history_csv(path)
    assert math.isnan(row["reaction"]) and row["ok"] is True
    assert read_history_csv(write_history_csv(tmp_path / "empty.csv", [])) == []


def test_history_csv_refuses_arrays(tmp_path):
    with pytest.raises(TypeError, match="'chi'"):
        write_history_csv(tmp_path / "h.csv", [{"step": 1, "chi": np.zeros(3)}])
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- npz

def test_design_npz_round_trip_exact_name(tmp_path, design):
    pos, chi, stress, svm = design
    path = write_design_npz(tmp_path / "design.checkpoint", chi=chi, positions=pos, stress=stress,
                            von_mises=svm, step=np.array(12), history=np.array('[{"step": 1}]'), absent=None)
    assert path.name == "design.checkpoint"
    assert leftovers(tmp_path, {"design.checkpoint"}) == []  # no "design.checkpoint.npz" either
    back = read_design_npz(path)
    assert set(back) == {"chi", "positions", "stress", "von_mises", "step", "history"}
    np.testing.assert_array_equal(back["chi"], chi)
    np.testing.assert_array_equal(back["positions"], pos)
    np.testing.assert_array_equal(back["stress"], stress)
    assert int(back["step"]) == 12 and str(back["history"]) == '[{"step": 1}]'


def test_design_npz_refuses_object_arrays(tmp_path):
    with pytest.raises(TypeError, match="pickle"):
        write_design_npz(tmp_path / "d.npz", bad=np.array([{"a": 1}], dtype=object))
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- dumps

def test_dump_round_trip(tmp_path, design):
    pos, chi, stress, svm = design
    path = write_dump(tmp_path / "dump.final.txt", step=40, positions_mm=pos, radius_mm=0.5, chi=chi,
                      stress=stress, von_mises=svm)
    lines = path.read_text().splitlines()
    assert lines[:4] == ["ITEM: TIMESTEP", "40", "ITEM: NUMBER OF ATOMS", str(len(pos))]
    assert lines[4].startswith("ITEM: BOX BOUNDS")
    assert lines[8] == "ITEM: ATOMS id type x y z radius chi sxx syy sxy svm"
    assert lines[9].split()[:2] == ["0", "1"]  # 0-based ids, type 1
    back = read_dump(path)
    np.testing.assert_array_equal(back["id"], np.arange(len(pos)))
    assert back["id"].dtype.kind == "i" and back["type"].dtype.kind == "i"
    np.testing.assert_array_equal(back["chi"], chi)
    np.testing.assert_array_equal(np.column_stack([back["x"], back["y"]]), pos)
    np.testing.assert_array_equal(back["z"], 0.0)
    np.testing.assert_array_equal(back["radius"], 0.5)
    np.testing.assert_array_equal(np.column_stack([back["sxx"], back["syy"], back["sxy"]]), stress)
    np.testing.assert_array_equal(back["svm"], svm)
    # box encloses every disk
    xlo, xhi = map(float, lines[5].split())
    assert xlo <= (pos[:, 0] - 0.5).min() and xhi >= (pos[:, 0] + 0.5).max()


def test_dump_without_stress_with_types_and_extra_columns(tmp_path, design):
    pos, chi, _, _ = design
    types = np.where(chi > 0.5, 2, 1)
    radius = np.full(len(pos), 0.5)
    path = write_dump(tmp_path / "d.txt", step=0, positions_mm=pos, radius_mm=radius, chi=chi, types=types,
                      box=[[-1, 20], [-1, 10]], extra={"energy": chi * 2})
    assert "ITEM: ATOMS id type x y z radius chi energy" in path.read_text()
    back = read_dump(path, step=0)
    np.testing.assert_array_equal(back["type"], types)
    np.testing.assert_array_equal(back["energy"], chi * 2)
    assert "sxx" not in back and "svm" not in back


def test_dump_refuses_wrong_shapes(tmp_path, design):
    pos, chi, stress, _ = design
    with pytest.raises(ValueError, match="chi"):
        write_dump(tmp_path / "d.txt", 1, pos, 0.5, chi[:-1])
    with pytest.raises(ValueError, match="stress"):
        write_dump(tmp_path / "d.txt", 1, pos, 0.5, chi, stress=stress[:, :2])
    assert list(tmp_path.iterdir()) == []


def test_multi_timestep_dump_read_by_step(tmp_path, design):
    pos, chi, _, _ = design
    frames = {step: np.clip(chi + 0.01 * step, 0, 1) for step in (0, 10, 20)}
    parts = []
    for step, c in frames.items():
        parts.append(write_dump(step_dump_path(tmp_path, step), step, pos, 0.5, c).read_text())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dump.0.txt", "dump.10.txt", "dump.20.txt"]
    combined = tmp_path / "all.dump"
    combined.write_text("".join(parts))
    assert dump_timesteps(combined) == [0, 10, 20]
    for step, c in frames.items():
        np.testing.assert_array_equal(read_dump(combined, step=step)["chi"], c)
    np.testing.assert_array_equal(read_dump(combined)["chi"], frames[20])  # None = last


def test_absent_step_error_names_file_and_lists_steps(tmp_path, design):
    pos, chi, _, _ = design
    path = write_dump(tmp_path / "d.txt", 5, pos, 0.5, chi)
    with pytest.raises(ValueError, match=r"d\.txt.*no timestep 7.*present: 5"):
        read_dump(path, step=7)


def test_dump_columns_taken_from_header_not_position(tmp_path):
    """A hand-written dump in the original users' style: id chi x y, unordered ids, an extra ITEM section."""
    text = (
        "ITEM: TIMESTEP\n3\n"
        "ITEM: NUMBER OF ATOMS\n4\n"
        "ITEM: BOX BOUNDS pp pp pp\n-0.5 2.5\n-0.5 1.5\n-0.5 0.5\n"
        "ITEM: ATOMS id chi x y\n"
        "2 0.75 0.0 0.866\n"
        "0 0.001 0.0 0.0\n"
        "3 1.0 1.0 0.866\n"
        "1 0.5 1.0 0.0\n"
        "ITEM: TIME\n0.25\n"
        "ITEM: TIMESTEP\n4\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS ff ff ff\n0 1\n0 1\n0 1\n"
        "ITEM: ATOMS x element id chi\n0.5 C 9 0.2\n"
    )
    path = tmp_path / "original.dump"
    path.write_text(text)
    back = read_dump(path, step=3)
    assert list(back) == ["id", "chi", "x", "y"]
    np.testing.assert_array_equal(back["id"], [0, 1, 2, 3])
    np.testing.assert_array_equal(back["chi"], [0.001, 0.5, 0.75, 1.0])
    np.testing.assert_array_equal(back["x"], [0.0, 1.0, 0.0, 1.0])
    last = read_dump(path)
    assert last["element"].tolist() == ["C"] and last["id"].tolist() == [9] and last["chi"].tolist() == [0.2]


@pytest.mark.parametrize("text, message", [
    ("", "no 'ITEM: TIMESTEP'"),
    ("hello\n", "expected an 'ITEM:' line"),
    ("ITEM: TIMESTEP\nabc\n", "timestep"),
    ("ITEM: TIMESTEP\n1\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS pp pp pp\n0 1\n0 1\n0 1\nITEM: ATOMS\n",
     "names no columns"),
    ("ITEM: TIMESTEP\n1\nITEM: NUMBER OF ATOMS\n3\nITEM: BOX BOUNDS pp pp pp\n0 1\n0 1\n0 1\n"
     "ITEM: ATOMS id chi\n0 1\n1 1\n", "truncated"),
    ("ITEM: TIMESTEP\n1\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS pp pp pp\n0 1\n0 1\n0 1\n"
     "ITEM: ATOMS id chi\n0 1\n1\n", "line 11"),
    ("ITEM: TIMESTEP\n1\nITEM: BOX BOUNDS pp pp pp\n0 1\n0 1\n0 1\nITEM: ATOMS id chi\n0 1\n",
     "NUMBER OF ATOMS"),
])
def test_malformed_dump_errors_are_clear(tmp_path, text, message):
    path = tmp_path / "bad.dump"
    path.write_text(text)
    with pytest.raises(ValueError, match=message) as info:
        read_dump(path)
    assert "bad.dump" in str(info.value)


# ---------------------------------------------------------------- figures

def assert_png(path, min_bytes=1000):
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert len(data) > min_bytes
    assert leftovers(path.parent, {p.name for p in path.parent.glob("*.png")}) == []


@pytest.mark.parametrize("with_stress", [True, False])
def test_plot_design(tmp_path, design, with_stress):
    pos, chi, _, svm = design
    out = plot_design(tmp_path / "design.png", pos, 0.5, chi, svm if with_stress else None, title="test")
    assert out == tmp_path / "design.png"
    assert_png(out)


def solid_ink(folder, nelx, nely) -> int:
    """Dark pixels of a solid design's figure less those of a void one (axes, ticks and colour bar)."""
    from matplotlib.image import imread

    pos = hex_positions(nelx, nely)
    counts = []
    for value in (1.0, 0.0):
        path = plot_design(folder / f"{nelx}_{value}.png", pos, 0.5, np.full(len(pos), value))
        counts.append(np.count_nonzero(imread(path)[..., :3].mean(axis=2) < 0.5))
    return counts[0] - counts[1]


def test_plot_design_disks_are_in_data_units(tmp_path):
    """Touching solid disks cover the same share of the picture whatever the lattice size (sized in mm, not points)."""
    small, large = solid_ink(tmp_path, 10, 6), solid_ink(tmp_path, 40, 24)
    assert small > 0
    assert abs(large / small - 1) < 0.1  # disks sized in points would give about 16 times more ink


def test_particle_image_is_the_mean_colour_of_the_particles_in_each_pixel():
    positions = np.array([[0.1, 0.1], [0.2, 0.2], [1.9, 0.1]])
    colours = np.array([[1.0, 0, 0, 1], [0, 0, 1.0, 0.5], [0, 1.0, 0, 1]])
    image = particle_image(positions, colours, lo=(0, 0), hi=(2, 1), shape=(2, 4))
    assert image.shape == (2, 4, 4)
    np.testing.assert_allclose(image[0, 0], [0.5, 0, 0.5, 0.75])  # the two particles of the first pixel
    np.testing.assert_allclose(image[0, 3], [0, 1, 0, 1])
    assert np.count_nonzero(image[..., 3]) == 2  # every other pixel transparent


def test_a_million_particle_design_is_drawn_as_an_image_with_the_same_ink(tmp_path):
    """Disks below MIN_DISK_PIXELS are drawn as an image: a solid design still fills the lattice's box."""
    disks, image = solid_ink(tmp_path, 90, 30), solid_ink(tmp_path, 1732, 577)  # 2,685 disks; 999,076 particles as an image
    assert image > 0 and abs(image / disks - 1) < 0.15  # hexagonal disks cover 91 % of their box


def test_plot_design_draws_30000_particles_as_one_collection(tmp_path, monkeypatch):
    """What keeps a large design's figure fast (bench_output.py times it): its disks are one
    collection per panel, never one artist per particle."""
    from matplotlib.axes import Axes

    added = {"patches": 0, "collections": 0}
    add_patch, add_collection = Axes.add_patch, Axes.add_collection

    def count(kind, original):
        def wrapped(self, artist, *args, **kwargs):
            added[kind] += 1
            return original(self, artist, *args, **kwargs)
        return wrapped

    monkeypatch.setattr(Axes, "add_patch", count("patches", add_patch))
    monkeypatch.setattr(Axes, "add_collection", count("collections", add_collection))
    pos = hex_positions(300, 100)
    assert len(pos) == 29950
    chi = np.clip(np.sin(pos[:, 0] / 9) ** 2, 1e-3, 1)
    assert_png(plot_design(tmp_path / "big.png", pos, 0.5, chi, chi * pos[:, 1]))
    assert 1 <= added["collections"] <= 4 and added["patches"] <= 4


def test_plot_history(tmp_path):
    steps = np.arange(1, 41)
    assert_png(plot_history(tmp_path / "energy.png", steps, 1 - np.exp(-steps / 8)))
    with pytest.raises(ValueError):
        plot_history(tmp_path / "bad.png", steps, steps[:-1])


def test_plot_force_displacement(tmp_path):
    u = np.linspace(0, 0.4, 25)
    curves = [("lin", u, 3 * u), ("weak", u, np.tanh(10 * u))]
    assert_png(plot_force_displacement(tmp_path / "fd.png", curves))
    assert_png(plot_force_displacement(tmp_path / "fd1.png", [("final design", [0.0, 0.4], [0.0, 1.2])]))
    with pytest.raises(ValueError):
        plot_force_displacement(tmp_path / "none.png", [])
