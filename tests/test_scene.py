"""Scenes: overrides, errors that name their key, the equilibrium problem of a design."""
import json
import textwrap
import warnings

import numpy as np
import pytest

from deto_newton.errors import SceneError, SceneWarning
from deto_newton.potentials import Linear, Weak
from deto_newton.scene import Scene, equilibrium_problem, load_case, rigid_body_modes
from solvers.fire import FireOptions
from solvers.problem import EquilibriumProblem

BASE = """\
[lattice]
nelx = 10
nely = 5

[material]
potential = "lin"

[optimization]
f = 0.5

[[support]]
region = { rows = "bottom", x = [0.0, 0.2] }
dofs = "xy"

[[support]]
region = { rows = "bottom", x = [0.8, 1.0] }
dofs = "xy"

[[imposed]]
region = { rows = "top", closest = [0.5, 1.0] }
dofs = "y"
value = -0.1
"""


def write(tmp_path, text, name="scene.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def replace(text, old, new):
    assert old in text, old
    return text.replace(old, new, 1)


def test_base_scene_loads(tmp_path):
    scene = load_case(write(tmp_path, BASE))
    assert isinstance(scene, Scene)
    assert scene.name == "scene" and scene.source.endswith("scene.toml")
    assert scene.lattice.n_particles == 10 * 5 - 2
    assert isinstance(scene.potential, Linear)
    opt = scene.optimization
    assert (opt.p, opt.chi_min, opt.move, opt.tol, opt.r_min, opt.beta, opt.alpha, opt.filter) == (
        2.0, 1e-3, 0.1, 0.004, 1.1, 1.0, 0.5, True)
    assert scene.physics.geometric_nonlinearity is True and scene.physics.grounding_stiffness == 0.0
    assert scene.solver["name"] == "newton"
    assert scene.solver_options("fire") == {}  # defaults live in the options type: the paper's Table 2
    fire = FireOptions(**scene.solver_options("fire"))
    assert (fire.dt, fire.dmax, fire.etol, fire.rate, fire.average) == (0.02, 0.02, 1e-8, 1e-4, 10)
    assert np.all(scene.initial_design() == 0.5)
    assert scene.fixed_dofs.dtype.kind == "i" and scene.fixed_dofs.shape[1] == 2
    assert scene.prescribed.shape == (1, 3)
    json.dumps(scene.to_dict())


# --- overrides -------------------------------------------------------------------------------

def test_material_and_size_overrides():
    scene = load_case("cantilever", material="weak", k0=50, a=200.0, nelx=20, nely=7)
    assert isinstance(scene.potential, Weak)
    assert (scene.potential.k0, scene.potential.a) == (50.0, 200.0)
    assert (scene.lattice.nelx, scene.lattice.nely) == (20, 7)
    # regions resolved again on the new lattice: left end of rows 0, 2, 4, 6
    assert len(scene.fixed_dofs) == 8
    assert scene.overrides["material"] == "weak"


def test_optimization_physics_and_dotted_overrides():
    scene = load_case("cantilever", nelx=12, nely=5, f=0.4, chi_min=0.01, p=3, r_min=1.5, beta=2, move=0.2,
                      tol=0.01, max_steps=7, geometric_nonlinearity=True, diameter=2.0,
                      **{"solver.fire.dt": 0.01, "imposed.1.value": -0.05, "optimization.alpha": "0.6"})
    opt = scene.optimization
    assert (opt.f, opt.chi_min, opt.p, opt.r_min, opt.beta, opt.move, opt.tol, opt.max_steps, opt.alpha) == (
        0.4, 0.01, 3.0, 1.5, 2.0, 0.2, 0.01, 7, 0.6)
    assert scene.physics.geometric_nonlinearity is True
    assert scene.lattice.diameter_mm == 2.0
    assert scene.solver_options("fire")["dt"] == 0.01
    assert scene.prescribed[0, 2] == -0.05


def test_string_overrides_are_read_as_toml_values():
    """The CLI passes --set key=value strings."""
    scene = load_case("three_support_top", **{"lattice.nelx": "20", "lattice.nely": "6", "optimization.f": "0.35",
                                              "physics.geometric_nonlinearity": "false", "material.potential": "lin",
                                              "support.1.region.x": "[0.0, 0.2]"})
    assert (scene.lattice.nelx, scene.optimization.f, scene.physics.geometric_nonlinearity) == (20, 0.35, False)
    assert scene.material.potential == "lin"
    assert len(scene.boundary[0].particles) == 4  # x = 0..3.8 mm of a 19 mm span


def test_with_overrides_keeps_earlier_ones():
    scene = load_case("three_support_top", nelx=20, nely=6)
    smaller = scene.with_overrides(f=0.2)
    assert (smaller.lattice.nelx, smaller.optimization.f) == (20, 0.2)
    assert smaller.overrides == {"nelx": 20, "nely": 6, "f": 0.2}
    assert scene.optimization.f == 0.3  # the original is unchanged


def test_none_override_restores_the_default():
    scene = load_case("three_support_top", nelx=20, nely=6, **{"optimization.max_steps": 5})
    assert scene.optimization.max_steps == 5
    assert scene.with_overrides(max_steps=None).optimization.max_steps == 200


def test_initial_chi():
    scene = load_case("cantilever", nelx=10, nely=4)
    n = scene.lattice.n_particles
    assert np.all(scene.initial_design() == 0.6)
    assert np.all(scene.with_overrides(initial_chi=0.7).initial_design() == 0.7)
    chi = np.linspace(0.1, 1.0, n)
    explicit = scene.with_overrides(initial_chi=chi)
    assert np.array_equal(explicit.initial_design(), chi)
    assert np.array_equal(explicit.with_overrides(f=0.5).initial_design(), chi)  # kept across overrides
    json.dumps(explicit.to_dict())
    with pytest.raises(SceneError) as err:
        explicit.with_overrides(nelx=12)
    assert err.value.key == "initial_chi"
    with pytest.raises(SceneError) as err:
        scene.with_overrides(initial_chi=np.full(n, 1.5))
    assert err.value.key == "initial_chi"


def test_from_dict():
    import tomllib

    scene = Scene.from_dict(tomllib.loads(BASE), name="mine", nelx=12)
    assert scene.name == "mine" and scene.lattice.nelx == 12


# --- errors ----------------------------------------------------------------------------------

BAD = [  # (old, new, key, words the message must contain)
    ("[optimization]", "[optimisation]", "optimisation", ["[optimisation]"]),
    ("f = 0.5", "f = 0.5\nff = 1", "optimization.ff", ["[optimization] ff", "unknown"]),
    ("[[imposed]]", "[[pull]]\nregion = {}\n[[imposed]]", "pull", ["[[pull]]"]),
    ('potential = "lin"', 'potential = "steel"', "material.potential", ['"steel"', "weak_t"]),
    ("f = 0.5", "f = 1.5", "optimization.f", ["[optimization] f = 1.5", "(0.001, 1)"]),
    ("f = 0.5", "f = 0.0005", "optimization.f", ["0.0005", "chi_min"]),
    ("f = 0.5", "f = 0.5\nchi_min = 0.0", "optimization.chi_min", ["chi_min = 0.0", "(0, 1)"]),
    ("f = 0.5", "f = 0.5\nchi_min = 1.0", "optimization.chi_min", ["chi_min = 1.0"]),
    ('potential = "lin"', 'potential = "lin"\nk0 = -1.0', "material.k0", ["[material] k0 = -1.0", "> 0"]),
    ('potential = "lin"', 'potential = "lin"\na = 0', "material.a", ["[material] a = 0"]),
    ('potential = "lin"', 'potential = "lin"\nk0 = "abc"', "material.k0", ['"abc"', "not a number"]),
    ("nely = 5", "nely = 5\ndiameter_mm = 0.0", "lattice.diameter_mm", ["diameter_mm = 0.0"]),
    ("nelx = 10", "nelx = 0", "lattice.nelx", ["[lattice] nelx = 0", ">= 2"]),
    ("nelx = 10", "nelx = 1", "lattice.nelx", ["nelx = 1"]),
    ("nely = 5", "nely = -3", "lattice.nely", ["nely = -3"]),
    ("nelx = 10", "nelx = 10.5", "lattice.nelx", ["10.5", "not an integer"]),
    ("nelx = 10", "", "lattice.nelx", ["nelx", "missing"]),
    ("f = 0.5", "f = 0.5\nfilter = 1", "optimization.filter", ["filter = 1", "true or false"]),
    ("x = [0.0, 0.2] }", "x = [0.3, 0.31] }", "support[1].region.x", ["[[support]] #1", "selects no particle"]),
    ("x = [0.0, 0.2] }", "x = [0.0, 0.2], width = 3 }", "support[1].region.width", ["width", "unknown"]),
    ('rows = "bottom", x = [0.0, 0.2]', 'rows = 9', "support[1].region.rows", ["rows = 9", "0..4"]),
    ('rows = "bottom", x = [0.0, 0.2]', 'rows = "base"', "support[1].region.rows", ['"base"']),
    ('dofs = "xy"', 'dofs = "z"', "support[1].dofs", ['dofs = "z"']),
    ('dofs = "y"', 'dofs = "xy"', "imposed[1].value", ["[x, y]"]),
    ("value = -0.1", "", "imposed[1].value", ["value", "missing"]),
]


@pytest.mark.parametrize("old,new,key,words", BAD, ids=[b[2] + ":" + b[1][-14:] for b in BAD])
def test_bad_input_names_its_key(tmp_path, old, new, key, words):
    path = write(tmp_path, replace(BASE, old, new))
    with pytest.raises(SceneError) as err:
        load_case(path)
    assert err.value.key == key
    for word in words:
        assert word in str(err.value), str(err.value)
    assert isinstance(err.value, ValueError)


def test_error_message_format(tmp_path):
    with pytest.raises(SceneError) as err:
        load_case(write(tmp_path, replace(BASE, "f = 0.5", "f = 1.5")))
    assert str(err.value) == "[optimization] f = 1.5 is outside (chi_min, 1) = (0.001, 1)"
    assert err.value.value == 1.5


def test_solver_errors(tmp_path):
    with pytest.raises(SceneError) as err:
        load_case(write(tmp_path, BASE + '\n[solver]\nname = "gradient"\n'))
    assert err.value.key == "solver.name" and "newton" in str(err.value)
    with pytest.raises(SceneError) as err:
        load_case(write(tmp_path, BASE + "\n[solver]\nrtl = 1e-6\n"))
    assert err.value.key == "solver.rtl"
    with pytest.raises(SceneError) as err:
        load_case(write(tmp_path, BASE + "\n[solver.fire]\ndt = -0.02\n"))
    assert err.value.key == "solver.fire.dt" and "[solver.fire] dt = -0.02" in str(err.value)
    with pytest.raises(SceneError) as err:
        load_case(write(tmp_path, BASE + "\n[solver.quickmin]\ntimestep = 0.02\n"))
    assert err.value.key == "solver.quickmin.timestep"


def test_dof_both_fixed_and_prescribed(tmp_path):
    text = BASE + '\n[[imposed]]\nregion = { rows = "bottom", x = [0.0, 0.0] }\ndofs = "x"\nvalue = 0.1\n'
    with pytest.raises(SceneError) as err:
        load_case(write(tmp_path, text))
    assert err.value.key == "imposed[2]"
    assert "[[support]] #1" in str(err.value) and "particle 0 x" in str(err.value)


def test_force_on_a_held_dof(tmp_path):
    text = BASE + '\n[[force]]\nregion = { corner = "bottom-left" }\ndofs = "y"\nvalue = 1.0\n'
    with pytest.raises(SceneError) as err:
        load_case(write(tmp_path, text))
    assert err.value.key == "force[1]"


def test_no_support_and_no_load(tmp_path):
    # imposed displacements hold a structure too: "no support" is neither [[support]] nor [[imposed]]
    no_support = BASE.split("[[support]]")[0] + '[[force]]\nregion = { rows = "top" }\ndofs = "y"\nvalue = -1.0\n'
    with pytest.raises(SceneError, match="no support") as err:
        load_case(write(tmp_path, no_support))
    assert err.value.key == "support"
    no_load = replace(BASE, "value = -0.1", "value = 0.0")
    with pytest.raises(SceneError, match="no load") as err:
        load_case(write(tmp_path, no_load))
    assert err.value.key == "load"


ONE_PIN = """\
[lattice]
nelx = 8
nely = 4
[material]
potential = "lin"
[optimization]
f = 0.5
[[support]]
region = { corner = "bottom-left" }
[[force]]
region = { corner = "top-right" }
dofs = "y"
value = -1.0
"""


def test_rigid_body_mode_is_an_error(tmp_path):
    with pytest.raises(SceneError, match="rigid-body mode") as err:
        load_case(write(tmp_path, ONE_PIN))
    assert err.value.key == "support"
    assert "rotation about (0, 0)" in str(err.value) and "grounding" in str(err.value)
    rollers = replace(ONE_PIN, '[[support]]\nregion = { corner = "bottom-left" }',
                      '[[support]]\nregion = { rows = "bottom" }\ndofs = "y"')
    with pytest.raises(SceneError, match="translation in x"):
        load_case(write(tmp_path, rollers))


def test_grounding_removes_the_mode_with_a_warning(tmp_path):
    path = write(tmp_path, ONE_PIN + "[physics]\ngrounding = true\n")
    with pytest.warns(SceneWarning, match="rotation"):
        scene = load_case(path)
    assert scene.physics.grounding_stiffness == pytest.approx(1e-6 * 100.0)
    problem = equilibrium_problem(scene, np.full(scene.lattice.n_particles, 0.5))
    assert problem.grounding_stiffness > 0
    with pytest.warns(SceneWarning):
        assert load_case(path, grounding=0.01).physics.grounding_stiffness == 0.01
    with warnings.catch_warnings():  # a held scene that opts in: springs, no warning
        warnings.simplefilter("error")
        assert load_case("cantilever", nelx=10, nely=4, grounding=True).physics.grounding_stiffness > 0


def test_rigid_body_modes():
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.8], [2.0, 0.0]])
    assert rigid_body_modes(pos, [0, 1]) == ["rotation about (0, 0) mm"]
    assert rigid_body_modes(pos, [0, 1, 3]) == []  # pinned + y roller
    assert rigid_body_modes(pos, [0, 1, 2 * 2 + 1]) == []
    assert rigid_body_modes(pos, [0, 1, 2 * 1]) == ["rotation about (0, 0) mm"]  # x held on the same line y = 0
    assert rigid_body_modes(pos, [1, 3, 7]) == ["translation in x"]
    assert rigid_body_modes(pos, [0, 2, 6]) == ["translation in y", "rotation"]
    assert rigid_body_modes(pos, []) == ["translation in x", "translation in y", "rotation"]


def test_unknown_overrides_and_bad_override_values():
    with pytest.raises(SceneError) as err:
        load_case("cantilever", colour="red")
    assert err.value.key == "colour" and "unknown override colour" in str(err.value)
    with pytest.raises(SceneError) as err:
        load_case("cantilever", **{"optimization.ff": 0.3})
    assert err.value.key == "optimization.ff"
    with pytest.raises(SceneError) as err:
        load_case("cantilever", **{"imposed.3.value": 0.3})
    assert err.value.key == "imposed.3.value"
    with pytest.raises(SceneError) as err:
        load_case("cantilever", nelx="many")
    assert err.value.key == "lattice.nelx" and "override nelx" in str(err.value)
    with pytest.raises(SceneError) as err:
        load_case("cantilever", material="granite")
    assert err.value.key == "material.potential"


def test_unknown_case_and_bad_toml(tmp_path):
    with pytest.raises(SceneError) as err:
        load_case("no_such_case")
    assert err.value.key == "case" and "three_support_top" in str(err.value)
    with pytest.raises(SceneError, match="invalid TOML"):
        load_case(write(tmp_path, "[lattice\nnelx = 3"))


# --- the equilibrium problem -------------------------------------------------------------------

def test_equilibrium_problem_of_a_design():
    scene = load_case("three_support_top", nelx=20, nely=6)
    lat = scene.lattice
    rng = np.random.default_rng(0)
    chi = rng.uniform(0.01, 1.0, lat.n_particles)
    problem = equilibrium_problem(scene, chi)
    assert isinstance(problem, EquilibriumProblem)
    expected = np.array([chi[i] ** 2 * chi[j] ** 2 for i, j in lat.bonds])
    assert np.allclose(problem.kappa, expected, rtol=1e-14)
    fixed = sorted(2 * p + d for p, d in scene.fixed_dofs)
    assert sorted(problem.fixed_dofs.tolist()) == fixed
    assert sorted(problem.prescribed_dofs.tolist()) == sorted(int(2 * p + d) for p, d, _ in scene.prescribed)
    assert np.all(problem.prescribed_mm == -0.4)
    assert np.all(problem.prescribed_dofs % 2 == 1) and not problem.has_applied_forces
    assert problem.geometric_nonlinearity is True and problem.grounding_stiffness == 0.0
    assert problem.mass_mg == 1.0 and problem.potential is scene.potential
    cubic = equilibrium_problem(scene.with_overrides(p=3, geometric_nonlinearity=False), chi)
    assert np.allclose(cubic.kappa, expected ** 1.5)
    assert cubic.geometric_nonlinearity is False
    uniform = equilibrium_problem(scene)
    assert np.allclose(uniform.kappa, 0.3 ** 4)


def test_equilibrium_problem_forces():
    scene = load_case("beam_force", nelx=11, nely=5)
    problem = equilibrium_problem(scene, 1.0)
    top = np.flatnonzero(np.isclose(scene.lattice.positions[:, 1], scene.lattice.positions[:, 1].max()))
    load = top[np.argmin(np.abs(scene.lattice.positions[top, 0] - 5.0))]
    expected = np.zeros(2 * scene.lattice.n_particles)
    expected[2 * load + 1] = -1.0
    assert np.array_equal(problem.applied_forces, expected)
    assert sorted(problem.fixed_dofs.tolist()) == [0, 1, 2 * 10 + 1]
    assert len(problem.prescribed_dofs) == 0
    with pytest.raises(ValueError):
        equilibrium_problem(scene, np.ones(3))


def test_unknown_newton_key_is_a_load_time_error_naming_key_section_and_closest(tmp_path):
    with pytest.raises(SceneError) as err:
        load_case(write(tmp_path, BASE + "\n[solver.newton]\nrtl = 1e-6\n"))
    assert err.value.key == "solver.newton.rtl"
    message = str(err.value)
    assert "'rtl'" in message and "[solver.newton]" in message and "did you mean 'rtol'" in message
    with pytest.raises(SceneError, match=r"\[solver.newton\] max_iterations = 0.5 must be an integer >= 1"):
        load_case(write(tmp_path, BASE + "\n[solver.newton]\nmax_iterations = 0.5\n"))


def test_unknown_newton_key_from_the_cli_exits_2_with_one_line(tmp_path, capsys):
    from deto_newton.cli import main

    status = main(["run", str(write(tmp_path, BASE + "\n[solver.newton]\nrtl = 1e-6\n")), "--out", str(tmp_path / "r"),
                   "--quiet"])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and "did you mean 'rtol'" in err


def test_scene_solver_table_reaches_the_solver_as_its_options_type(tmp_path):
    scene = load_case(write(tmp_path, BASE + "\n[solver.newton]\nrtol = 1e-6\n"))
    from solvers.registry import get_solver

    options = get_solver("newton").options(**scene.solver_options("newton"))
    assert options.rtol == 1e-6 and options.max_iterations == 500  # the rest are NewtonOptions' defaults
