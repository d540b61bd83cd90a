"""DETO2D keyword input files (.dat): every keyword, every error, the [output] section, end to end."""
import re
import textwrap
import warnings

import numpy as np
import pytest

import deto_newton as dn
from deto_newton.cli import main
from deto_newton.deto2d import CHI_MIN_FOR_ZERO, Deto2dError, read_deto2d
from deto_newton.errors import SceneError, SceneWarning
from deto_newton.output import read_history_csv, write_dump
from deto_newton.scene import SCENE_READERS, load_case
from solvers.quickmin import QuickMinOptions

# 12 x 6 lattice: 69 particles; bottom corners 0 and 11; top row (odd) 58..68, 64 at x = 6.5 mm.
N = 69
ORIGINAL = """\
# Simply supported beam in the style of the original examples
geometry 12 6 1 1
target_f 0.5
interaction lin 100
quickmin 5e-9 10 0.01 0.01 10000
fix y 0
fix y 11
setforce y 64 -0.1   # top middle
add_thermo y 64
add_thermo Fy 64
"""

EVERY_KEYWORD = """\
# every keyword once
geometry 12 6 2.0 1.5       # nelx nely D mass
init_chi uniform 0.45
tol_chi 0.01
move 0.15
target_f 0.4
chi_min 0.002
ppow 3
filtering on 2.5 2
interaction tanh 50 200
quickmin 1e-7 5 0.02 0.005 500 yes
fix x 0
fix y 0
fix y 11
fix x 1
setdisp y 63 -0.05 2e-4
setdisp y 64 -0.05 2e-4
setforce x 30 0.25
add_thermo x 64
add_thermo y 64
add_thermo Fx 30
add_thermo Fy 0
"""


def write(tmp_path, text, name="model.dat"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def load_quietly(path, **overrides):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        return load_case(path, **overrides)


def warned(pattern, load, *args, **kwargs):
    """load(*args, **kwargs), checking that one of its SceneWarnings matches ``pattern``."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = load(*args, **kwargs)
    messages = [str(w.message) for w in caught if issubclass(w.category, SceneWarning)]
    assert any(re.search(pattern, m) for m in messages), messages
    return result


def replace(text, old, new):
    assert old in text, old
    return text.replace(old, new, 1)


# --- the mapping -----------------------------------------------------------------------------

def test_reader_is_registered_for_dat():
    assert SCENE_READERS[".dat"] is read_deto2d


def test_every_keyword_maps_onto_the_scene(tmp_path):
    scene = load_quietly(write(tmp_path, EVERY_KEYWORD))
    lat, opt = scene.lattice, scene.optimization
    assert (lat.nelx, lat.nely, lat.diameter_mm, scene.physics.mass_mg) == (12, 6, 2.0, 1.5)
    assert scene.initial_chi == 0.45 and np.all(scene.initial_design() == 0.45)
    assert (opt.tol, opt.move, opt.f, opt.chi_min, opt.p) == (0.01, 0.15, 0.4, 0.002, 3.0)
    assert (opt.filter, opt.r_min, opt.beta) == (True, 2.5, 2.0)
    assert (scene.material.potential, scene.material.k0, scene.material.a) == ("weak", 50.0, 200.0)
    assert scene.solver["name"] == "newton"
    assert scene.solver_options("quickmin") == {"etol": 1e-7, "average": 5, "dmax": 0.02, "dt": 0.005,
                                                "rate": 2e-4}
    assert scene._raw["output"] == {"thermo": [["x", 64], ["y", 64], ["Fx", 30], ["Fy", 0]]}
    assert scene.thermo == (("x", 64), ("y", 64), ("Fx", 30), ("Fy", 0))
    assert scene.fixed_dofs.tolist() == [[0, 0], [0, 1], [1, 0], [11, 1]]
    assert scene.prescribed.tolist() == [[63, 1, -0.05], [64, 1, -0.05]]
    assert scene.forces.tolist() == [[30, 0, 0.25]]
    assert scene.physics.grounding_stiffness == 0.0  # x held at two particles: no rigid-body mode
    assert scene.description == "every keyword once"
    # grouped by dof and value: two fix tables, one setdisp table, one setforce table
    assert [(bc.kind, bc.region) for bc in scene.boundary] == [
        ("support", {"ids": [0, 1]}), ("support", {"ids": [0, 11]}), ("imposed", {"ids": [63, 64]}),
        ("force", {"ids": [30]})]


def test_defaults_of_an_original_file(tmp_path):
    path = write(tmp_path, ORIGINAL)
    warned(f"no chi_min line.*using {CHI_MIN_FOR_ZERO:g}", load_case, path)
    scene = warned("translation in x.*grounding", load_case, path)
    opt = scene.optimization
    assert (opt.move, opt.p, opt.chi_min) == (0.2, 2.0, CHI_MIN_FOR_ZERO)  # DETO2D's move, not ours
    assert scene.initial_chi is None and np.all(scene.initial_design() == 0.5)
    assert scene.physics.grounding_stiffness > 0
    assert scene._raw["output"] == {"thermo": [["y", 64], ["Fy", 64]]}  # OUT_EVERY is not kept
    assert "rate" not in scene.solver_options("quickmin")  # no setdisp: the paper's rate, QuickMinOptions'
    assert QuickMinOptions(**scene.solver_options("quickmin")).rate == 1e-4
    assert scene.name == "model" and scene.source.endswith("model.dat")


def test_original_file_solves_with_newton(tmp_path):
    scene = warned("grounding", dn.load_case, write(tmp_path, ORIGINAL))
    result = dn.analyze(scene)
    assert result.converged, result.reason
    assert result.displacements[64, 1] < 0


@pytest.mark.parametrize("line, potential, a", [
    ("interaction lin 80", "lin", 400.0), ("interaction lin 80 30", "lin", 30.0),
    ("interaction tanh 80 30", "weak", 30.0), ("interaction e-x 80 30", "weak_t", 30.0),
    ("interaction e+x 80 30", "weak_c", 30.0), ("interaction sinh 80 30", "stiff", 30.0)])
def test_interaction_types(tmp_path, line, potential, a):
    scene = load_quietly(write(tmp_path, replace(ORIGINAL, "interaction lin 100", line)))
    assert (scene.material.potential, scene.material.k0, scene.material.a) == (potential, 80.0, a)


def test_chi_min_zero_is_mapped_with_a_warning(tmp_path):
    path = write(tmp_path, replace(ORIGINAL, "target_f 0.5", "chi_min 0\ntarget_f 0.5"))
    scene = warned(r"chi_min 0 on line 3.*using 0\.001", load_case, path)
    assert scene.optimization.chi_min == CHI_MIN_FOR_ZERO


def test_filtering_off(tmp_path):
    scene = load_quietly(write(tmp_path, ORIGINAL + "filtering off\n"))
    assert scene.optimization.filter is False


@pytest.mark.parametrize("args, ignored", [
    ("10000", "OUT_EVERY = 10000 ignored"), ("10000 no", "OUT_EVERY = 10000 and the dump flag no ignored"),
    ("500 yes", "OUT_EVERY = 500 and the dump flag yes ignored")])
def test_quickmin_out_every_and_dump_flag_are_ignored_with_one_warning(tmp_path, args, ignored):
    path = write(tmp_path, replace(ORIGINAL, "10000", args))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        scene = load_case(path)
    messages = [str(w.message) for w in caught if issubclass(w.category, SceneWarning) and "OUT_EVERY" in str(w.message)]
    assert len(messages) == 1, messages
    assert re.search(rf"model\.dat:5: quickmin: {ignored}: dumps every N damped-dynamics steps are not "
                     rf"supported", messages[0]), messages
    assert scene._raw["output"] == {"thermo": [["y", 64], ["Fy", 64]]}
    assert scene.solver_options("quickmin")["average"] == 10  # the rest of the line is read


def test_quickmin_repeated_warns_once_about_out_every(tmp_path):
    text = replace(ORIGINAL, "quickmin 5e-9 10 0.01 0.01 10000", "quickmin 5e-9 10 0.01 0.01 10000\n"
                                                                  "quickmin 5e-9 10 0.01 0.01 500 yes")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        load_case(write(tmp_path, text))
    messages = [str(w.message) for w in caught if issubclass(w.category, SceneWarning) and "OUT_EVERY" in str(w.message)]
    assert messages == [f"{tmp_path / 'model.dat'}:6: quickmin: OUT_EVERY = 500 and the dump flag yes ignored: "
                        "dumps every N damped-dynamics steps are not supported (deto run --dump-every N dumps "
                        "every N optimisation steps)"]


def test_comments_anywhere_on_a_line(tmp_path):
    text = """\
    #geometry 99 99 1 1
    geometry 12 6 1 1#no space before the comment
       target_f 0.5   # f
    interaction lin 100 # fix y 5
    # fix y 3
    fix y 0   #
    fix y 11
    setforce y 64 -0.1 #### many hashes
    """
    scene = load_quietly(write(tmp_path, text))
    assert scene.lattice.nelx == 12 and scene.fixed_dofs.tolist() == [[0, 1], [11, 1]]
    assert scene.forces.tolist() == [[64, 1, -0.1]]
    assert scene.description == "geometry 99 99 1 1"  # the file's first comment


def test_repeated_keyword_keeps_the_last_line_with_a_warning(tmp_path):
    path = write(tmp_path, ORIGINAL + "target_f 0.3\n")
    scene = warned(r"model\.dat:11: target_f repeats line 3", load_case, path)
    assert scene.optimization.f == 0.3


def test_different_setdisp_rates_take_the_smallest(tmp_path):
    text = replace(ORIGINAL, "setforce y 64 -0.1", "setdisp y 64 -0.1 1e-3\nsetdisp y 63 -0.1 1e-4")
    scene = warned(r"setdisp lines 8, 9 ramp at different rates", load_case, write(tmp_path, text))
    assert scene.solver_options("quickmin")["rate"] == 1e-4
    assert scene.prescribed.tolist() == [[63, 1, -0.1], [64, 1, -0.1]]


def test_repeated_identical_dof_lines_are_accepted(tmp_path):
    scene = load_quietly(write(tmp_path, ORIGINAL + "fix y 0\nsetforce y 64 -0.1\n"))
    assert scene.fixed_dofs.tolist() == [[0, 1], [11, 1]] and scene.forces.tolist() == [[64, 1, -0.1]]


def test_overrides_apply_to_dat_files(tmp_path):
    scene = load_quietly(write(tmp_path, ORIGINAL), f=0.4, move=0.05)
    assert (scene.optimization.f, scene.optimization.move) == (0.4, 0.05)


# --- init_chi file ---------------------------------------------------------------------------

def random_design(seed=0):
    return np.random.default_rng(seed).uniform(CHI_MIN_FOR_ZERO, 1.0, N)


def test_init_chi_file_round_trips_our_dump(tmp_path):
    lattice = dn.build_lattice(12, 6)
    chi = random_design()
    (tmp_path / "dumps").mkdir()
    write_dump(tmp_path / "dumps" / "it.txt", 7, lattice.positions, 0.5, chi)
    scene = load_quietly(write(tmp_path, ORIGINAL + "init_chi file dumps/it.txt 7  # relative to the .dat\n"))
    assert np.array_equal(scene.initial_design(), chi)


def test_init_chi_file_picks_the_step_of_a_multi_frame_dump(tmp_path):
    lattice = dn.build_lattice(12, 6)
    frames = [random_design(seed) for seed in (1, 2)]
    for step, chi in zip((100, 200), frames):
        write_dump(tmp_path / f"f{step}.txt", step, lattice.positions, 0.5, chi)
    (tmp_path / "all.dump").write_text((tmp_path / "f100.txt").read_text() + (tmp_path / "f200.txt").read_text())
    scene = load_quietly(write(tmp_path, ORIGINAL + f"init_chi file {tmp_path / 'all.dump'} 100\n"))
    assert np.array_equal(scene.initial_design(), frames[0])


def test_init_chi_file_raises_values_below_chi_min(tmp_path):
    lattice = dn.build_lattice(12, 6)
    chi = random_design()
    chi[:3] = 0.0  # the original code allowed chi_min = 0
    write_dump(tmp_path / "it.txt", 1, lattice.positions, 0.5, chi)
    scene = warned("3 particles .* below chi_min", load_case, write(tmp_path, ORIGINAL + "init_chi file it.txt 1\n"))
    assert np.all(scene.initial_design()[:3] == CHI_MIN_FOR_ZERO)
    assert np.array_equal(scene.initial_design()[3:], chi[3:])


# --- errors: each names the file, the line and the keyword -------------------------------------

def error_of(tmp_path, text) -> Deto2dError:
    path = write(tmp_path, text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        with pytest.raises(Deto2dError) as info:
            load_case(path)
    assert isinstance(info.value, SceneError)
    return info.value


def check_error(tmp_path, text, line, keyword, pattern):
    error = error_of(tmp_path, text)
    message = str(error)
    assert message.startswith(f"{tmp_path / 'model.dat'}:{line}: {keyword}: "), message
    assert re.search(pattern, message), message
    assert (error.line, error.keyword) == (line, keyword)


@pytest.mark.parametrize("old, new, line, keyword, pattern", [
    ("fix y 11", "fixx y 11", 7, "fixx", r"unknown keyword; did you mean fix\?"),
    ("fix y 11", "frobnicate 3", 7, "frobnicate", "unknown keyword; known: geometry"),
    ("geometry 12 6 1 1", "geometry 12 6 1", 2, "geometry", r"missing arguments \(got 3\); usage: geometry NELX"),
    ("geometry 12 6 1 1", "geometry 12 6 1 1 1", 2, "geometry", "too many arguments"),
    ("geometry 12 6 1 1", "geometry 12 six 1 1", 2, "geometry", "NELY = 'six' is not an integer"),
    ("geometry 12 6 1 1", "geometry 12.5 6 1 1", 2, "geometry", "NELX = '12.5' is not an integer"),
    ("geometry 12 6 1 1", "geometry 1 6 1 1", 2, "geometry", "NELX = 1 must be an integer >= 2"),
    ("geometry 12 6 1 1", "geometry 12 6 -1 1", 2, "geometry", "D = -1 must be > 0"),
    ("geometry 12 6 1 1", "geometry 12 6 1 nan", 2, "geometry", "MASS = 'nan' is not a finite number"),
    ("target_f 0.5", "target_f", 3, "target_f", "missing arguments"),
    ("target_f 0.5", "target_f half", 3, "target_f", "VALUE = 'half' is not a number"),
    ("target_f 0.5", "target_f 1.5", 3, "target_f", r"is outside \(0, 1\)"),
    ("target_f 0.5", "target_f 0.0005", 3, "target_f", "must exceed chi_min"),
    ("interaction lin 100", "interaction tanh 100", 4, "interaction", "missing arguments"),
    ("interaction lin 100", "interaction quartic 100", 4, "interaction", "TYPE = 'quartic' is unknown; allowed: lin"),
    ("interaction lin 100", "interaction lin -5", 4, "interaction", "K = -5 must be > 0"),
    ("interaction lin 100", "interaction lin 100 1 2", 4, "interaction", "too many arguments"),
    ("quickmin 5e-9 10 0.01 0.01 10000", "quickmin 5e-9 10 0.01 0.01", 5, "quickmin", "missing arguments"),
    ("quickmin 5e-9 10 0.01 0.01 10000", "quickmin 5e-9 2.5 0.01 0.01 10", 5, "quickmin",
     "AVERAGE = '2.5' is not an integer"),
    ("quickmin 5e-9 10 0.01 0.01 10000", "quickmin 5e-9 10 0 0.01 10", 5, "quickmin", "DMAX = 0 must be > 0"),
    ("quickmin 5e-9 10 0.01 0.01 10000", "quickmin 5e-9 10 0.01 0.01 10 always", 5, "quickmin",
     "the dump flag = 'always' is unknown; allowed: yes, no"),
    ("fix y 0", "fix z 0", 6, "fix", "the direction = 'z' is unknown; allowed: x, y"),
    ("fix y 0", "fix y", 6, "fix", "missing arguments"),
    ("fix y 0", "fix y zero", 6, "fix", "ID = 'zero' is not an integer"),
    ("fix y 11", "fix y 69", 7, "fix", r"particle id 69 is out of range 0\.\.68 \(geometry 12 6 on line 2\)"),
    ("fix y 11", "fix y -1", 7, "fix", r"particle id -1 is out of range 0\.\.68"),
    ("setforce y 64 -0.1", "setforce y 5000 -0.1", 8, "setforce", r"particle id 5000 is out of range 0\.\.68"),
    ("setforce y 64 -0.1", "setforce y 64", 8, "setforce", "missing arguments"),
    ("setforce y 64 -0.1", "setforce y 64 down", 8, "setforce", "VALUE = 'down' is not a number"),
    ("setforce y 64 -0.1", "setforce y 0 -0.1", 8, "setforce", "particle 0 y is held by fix on line 6"),
    ("setforce y 64 -0.1", "setdisp y 5000 -0.1 1e-4", 8, "setdisp", r"particle id 5000 is out of range 0\.\.68"),
    ("setforce y 64 -0.1", "setdisp y 64 -0.1", 8, "setdisp", "missing arguments"),
    ("setforce y 64 -0.1", "setdisp y 64 -0.1 0", 8, "setdisp", r"RATE = 0 must be > 0 \(mm/µs\)"),
    ("setforce y 64 -0.1", "setdisp y 11 -0.1 1e-4", 8, "setdisp", r"particle 11 y: line 7 \(fix\) already fixes it"),
    ("add_thermo y 64", "add_thermo z 64", 9, "add_thermo", "the quantity = 'z' is unknown; allowed: x, y, Fx, Fy"),
    ("add_thermo y 64", "add_thermo y 69", 9, "add_thermo", r"particle id 69 is out of range 0\.\.68"),
    ("add_thermo y 64", "add_thermo y", 9, "add_thermo", "missing arguments"),
])
def test_line_errors(tmp_path, old, new, line, keyword, pattern):
    check_error(tmp_path, replace(ORIGINAL, old, new), line, keyword, pattern)


@pytest.mark.parametrize("extra, keyword, pattern", [
    ("init_chi uniform", "init_chi", "missing arguments"),
    ("init_chi uniform 1.5", "init_chi", r"VALUE = 1.5 is outside \(0, 1\]"),
    ("init_chi uniform 0.0001", "init_chi", "is below chi_min"),
    ("init_chi random 0.5", "init_chi", "the source = 'random' is unknown; allowed: uniform, file"),
    ("init_chi file it.txt", "init_chi", "missing arguments"),
    ("init_chi file it.txt last", "init_chi", "STEP = 'last' is not an integer"),
    ("init_chi file missing.txt 1", "init_chi", "the dump file .*missing.txt' does not exist"),
    ("tol_chi -1", "tol_chi", "must be > 0"),
    ("tol_chi", "tol_chi", "missing arguments"),
    ("move 2", "move", r"is outside \(0, 1\]"),
    ("move x", "move", "is not a number"),
    ("chi_min 1", "chi_min", r"is outside \[0, 1\)"),
    ("chi_min -0.1", "chi_min", r"is outside \[0, 1\)"),
    ("ppow 0", "ppow", "must be > 0"),
    ("ppow 2 3", "ppow", "too many arguments"),
    ("filtering maybe", "filtering", "the state = 'maybe' is unknown; allowed: on, off"),
    ("filtering on 1.1", "filtering", "missing arguments"),
    ("filtering off 1.1", "filtering", "too many arguments"),
    ("filtering on 1.1 -2", "filtering", "BETA = -2 must be >= 0"),
    ("setforce y 64 0.2", "setforce", r"particle 64 y already has the force -0.1 kN \(line 8\)"),
    ("setdisp y 5 -0.1 1e-4\nsetdisp y 5 -0.2 1e-4", "setdisp", r"particle 5 y: line 11 \(setdisp\) already "
                                                                 r"imposes -0.1 mm"),
])
def test_errors_of_added_lines(tmp_path, extra, keyword, pattern):
    write_dump(tmp_path / "it.txt", 1, dn.build_lattice(12, 6).positions, 0.5, random_design())
    text = ORIGINAL + extra + "\n"
    line = len(text.splitlines())
    check_error(tmp_path, text, line, keyword, pattern)


def test_dump_step_absent(tmp_path):
    write_dump(tmp_path / "it.txt", 5, dn.build_lattice(12, 6).positions, 0.5, random_design())
    check_error(tmp_path, ORIGINAL + "init_chi file it.txt 6\n", 11, "init_chi", "no timestep 6; timesteps present: 5")


def test_dump_with_the_wrong_particle_count(tmp_path):
    lattice = dn.build_lattice(10, 6)
    write_dump(tmp_path / "it.txt", 5, lattice.positions, 0.5, np.full(lattice.n_particles, 0.5))
    check_error(tmp_path, ORIGINAL + "init_chi file it.txt 5\n", 11, "init_chi",
                r"timestep 5 has 57 particles; the lattice of geometry 12 6 \(line 2\) has 69")


def test_dump_without_chi_column(tmp_path):
    (tmp_path / "it.txt").write_text("ITEM: TIMESTEP\n5\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS ff ff ff\n"
                                     "0 1\n0 1\n0 1\nITEM: ATOMS id x y\n0 0.0 0.0\n")
    check_error(tmp_path, ORIGINAL + "init_chi file it.txt 5\n", 11, "init_chi", "has no chi column")


def test_dump_with_chi_outside_0_1(tmp_path):
    chi = random_design()
    chi[7] = 1.5
    write_dump(tmp_path / "it.txt", 5, dn.build_lattice(12, 6).positions, 0.5, chi)
    check_error(tmp_path, ORIGINAL + "init_chi file it.txt 5\n", 11, "init_chi", r"chi of particle 7 = 1.5 is outside")


@pytest.mark.parametrize("keyword", ["geometry", "target_f", "interaction"])
def test_required_keywords(tmp_path, keyword):
    text = "\n".join(line for line in ORIGINAL.splitlines() if not line.startswith(keyword)) + "\n"
    error = error_of(tmp_path, text)
    assert str(error).startswith(f"{tmp_path / 'model.dat'}: {keyword}: missing (required: {keyword} ")
    assert error.line is None


def test_a_file_without_supports_fails_in_the_scene(tmp_path):
    text = "\n".join(line for line in ORIGINAL.splitlines() if not line.startswith("fix")) + "\n"
    with pytest.raises(SceneError, match="no support"):
        load_quietly(write(tmp_path, text))


# --- the [output] section of the TOML schema -------------------------------------------------

TOML = """\
[lattice]
nelx = 12
nely = 6
[material]
potential = "lin"
[optimization]
f = 0.5
[[support]]
region = { corner = "bottom-left" }
[[support]]
region = { corner = "bottom-right" }
dofs = "y"
[[force]]
region = { ids = [64] }
dofs = "y"
value = -0.1
"""


def test_output_thermo_in_toml(tmp_path):
    path = write(tmp_path, TOML + '[output]\nthermo = [["x", 12], ["Fy", 40], ["x", 12]]\n', "scene.toml")
    scene = load_case(path)
    assert scene.thermo == (("x", 12), ("Fy", 40))
    assert scene.to_dict()["output"] == {"thermo": [["x", 12], ["Fy", 40]]}
    assert load_case("beam_force", nelx=12, nely=6).thermo == ()
    assert load_case(path, **{"output.thermo": '[["y", 3]]'}).thermo == (("y", 3),)


@pytest.mark.parametrize("line, pattern", [
    ('thermo = [["z", 12]]', r"\[output\] thermo = .* must be an array of \[quantity, particle id\] pairs"),
    ('thermo = [["x", 1.5]]', "must be an array of"),
    ('thermo = ["x", 12]', "must be an array of"),
    ('thermo = [["x", 69]]', r"has particle ids outside 0\.\.68: \[\[\"x\", 69\]\]"),
    ("dump_every = 10", r"\[output\] dump_every: unknown key"),  # removed: nothing wrote the dumps
    ("dump_all = true", r"\[output\] dump_all: unknown key"),
    ("dumps = 1", r"\[output\] dumps: unknown key"),
])
def test_output_section_errors(tmp_path, line, pattern):
    with pytest.raises(SceneError, match=pattern):
        load_case(write(tmp_path, TOML + f"[output]\n{line}\n", "scene.toml"))


# --- end to end --------------------------------------------------------------------------------

def test_deto_run_on_a_dat_file(tmp_path, capsys):
    path = write(tmp_path, ORIGINAL)
    out = tmp_path / "run"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        status = main(["run", str(path), "--max-steps", "2", "--out", str(out), "--quiet"])
    assert status == 0, capsys.readouterr().err
    rows = read_history_csv(out / "history.csv")
    assert len(rows) == 2
    for row in rows:
        assert {"objective", "y_64", "Fy_64"} <= row.keys()
        assert row["objective"] > 0 and row["y_64"] < 5 * np.sqrt(3) / 2  # moved down from y = 4.33 mm
        assert row["Fy_64"] == pytest.approx(0.1, rel=1e-6)  # the bonds balance the 0.1 kN load
    assert "solver newton" in capsys.readouterr().out


def test_deto_run_reports_a_bad_line(tmp_path, capsys):
    path = write(tmp_path, replace(ORIGINAL, "fix y 11", "fix y 69"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        status = main(["run", str(path), "--out", str(tmp_path / "run"), "--quiet"])
    assert status == 2
    assert f"{path}:7: fix: particle id 69 is out of range 0..68" in capsys.readouterr().err


def test_deto_run_quickmin_takes_the_file_parameters(tmp_path, monkeypatch, capsys):
    from dataclasses import replace as replace_field

    from solvers import newton, registry

    received = []

    def recording_quickmin(problem, **options):  # records what quick-min would get, solves fast
        received.append(options)
        return newton.solve(problem)

    spec = registry.SOLVERS["quickmin"]
    monkeypatch.setitem(registry.SOLVERS, "quickmin", replace_field(spec, solve=recording_quickmin))
    path = write(tmp_path, replace(ORIGINAL, "setforce y 64 -0.1", "setdisp y 64 -0.01 3e-4"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        status = main(["run", str(path), "--solver", "quickmin", "--max-steps", "1", "--out", str(tmp_path / "q"),
                       "--quiet"])
    assert status == 0, capsys.readouterr().err
    assert received and all(
        {k: options[k] for k in ("etol", "average", "dmax", "dt", "rate")}
        == {"etol": 5e-9, "average": 10, "dmax": 0.01, "dt": 0.01, "rate": 3e-4} for options in received)
