"""Stability certificate (solvers.stability): the inertia of the true tangent at a state.

Against dense eigenvalues of the assembled tangent, closed forms (a single bond, a chain on an
elastic foundation, the von Mises truss whose limit points come from finite differences of its
force-displacement curve), rigid-motion invariance, and the void-heavy designs of the main job
that must not be called unstable.
"""
import json

import numpy as np
import pytest
import scipy.sparse as sp

import deto_newton as dn
from deto_newton.lattice import build_lattice
from deto_newton.potentials import get_potential, potential_names
from solvers.assembly import TangentAssembler, Workspace
from solvers.bonds import bond_state, residual
from solvers.linalg import Cholmod
from solvers.problem import EquilibriumProblem
from solvers.stability import (DEFAULT_RELATIVE_TOLERANCE, DENSE_LIMIT, KRYLOV_STEPS, LDLT_BACKEND,
                               LLT_BACKEND, NOT_CHECKED, STOP_RESIDUAL, StabilityCertificate, _shift_invert,
                               certify)

K0, A = 100.0, 400.0  # kN/mm, 1/mm


def dense_true_tangent(problem, u):
    """Full symmetric true tangent on the free DOFs, as a dense array (kN/mm)."""
    asm = TangentAssembler(problem.bonds, problem.n_particles, problem.free_dofs)
    return asm.matrix(problem, bond_state(problem, u), projected=False, triangle="full").toarray()


def assert_eigenpair(problem, u, certificate, rtol=1e-7):
    """The mode is an eigenvector of the true tangent for min_eigenvalue, zero on constrained DOFs,
    scaled to largest nodal displacement 1."""
    mode = certificate.mode
    assert mode.shape == (problem.n_dofs,)
    assert np.all(mode[problem.constrained_dofs] == 0)
    assert np.isclose(np.max(np.hypot(mode[0::2], mode[1::2])), 1.0)
    k = dense_true_tangent(problem, u)
    v = mode[problem.free_dofs]
    scale = np.max(np.abs(np.diag(k)))
    assert np.max(np.abs(k @ v - certificate.min_eigenvalue * v)) <= rtol * scale * np.max(np.abs(v))


def lattice_problem(name="weak", seed=0, nelx=6, nely=5, kappa=(0.2, 1.0)):
    """A small lattice with random κ, the bottom row pinned and one top particle prescribed in y."""
    rng = np.random.default_rng(seed)
    lat = build_lattice(nelx, nely)
    bottom, top = lat.in_rows(0), lat.in_rows(-1)
    return EquilibriumProblem(
        positions=lat.positions, bonds=lat.bonds, rest_lengths=lat.rest_lengths,
        kappa=rng.uniform(*kappa, lat.n_bonds), potential=get_potential(name, K0, A),
        fixed_dofs=np.concatenate([2 * bottom, 2 * bottom + 1]), prescribed_dofs=[2 * top[1] + 1],
        prescribed_mm=[-0.002])


STRAIN = {"lin": 0.1, "weak": 0.02, "weak_t": 0.02, "weak_c": 0.02, "stiff": 0.02}  # compressive


def random_state(problem, seed, scale=0.004, strain=0.0):
    """Uniform compression ``strain`` towards the bottom-left plus random displacements of a few
    1/a: bonds deep in the nonlinear range, most compressed (F/L < 0)."""
    u = -strain * (problem.positions - problem.positions.min(axis=0)).ravel()
    u += scale * np.random.default_rng(seed + 1000).standard_normal(problem.n_dofs)
    u[problem.fixed_dofs] = 0.0
    return u


# --- against dense eigenvalues ------------------------------------------------------------------

@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("name", potential_names())
def test_count_and_smallest_eigenvalue_match_dense(name, seed):
    problem = lattice_problem(name, seed)
    u = random_state(problem, seed, strain=STRAIN[name] * (seed > 0))  # seed 0: no compression
    cert = certify(problem, u)
    w = np.linalg.eigvalsh(dense_true_tangent(problem, u))
    scale = np.max(np.abs(np.diag(dense_true_tangent(problem, u))))
    assert np.isclose(cert.tolerance, DEFAULT_RELATIVE_TOLERANCE * scale)
    assert not np.any(np.abs(w + cert.tolerance) < 1e-3 * cert.tolerance)  # no eigenvalue on the fence
    assert cert.negative_eigenvalues == int(np.sum(w < -cert.tolerance))
    assert cert.stable is (cert.negative_eigenvalues == 0)
    assert cert.method == ("cholesky-shift" if cert.stable else "ldlt")
    assert np.isclose(cert.min_eigenvalue, w[0], rtol=1e-9, atol=1e-12 * scale)
    assert_eigenpair(problem, u, cert)


@pytest.mark.parametrize("name", ["weak", "lin"])
def test_undeformed_lattice_is_stable(name):
    problem = lattice_problem(name)
    cert = certify(problem, np.zeros(problem.n_dofs))
    w = np.linalg.eigvalsh(dense_true_tangent(problem, np.zeros(problem.n_dofs)))
    assert w[0] > 0
    assert cert.stable is True and cert.negative_eigenvalues == 0 and cert.method == "cholesky-shift"
    assert np.isclose(cert.min_eigenvalue, w[0], rtol=1e-9)


def test_random_states_are_unstable_somewhere():
    """The dense comparison above is not vacuous: its states have negative eigenvalues."""
    counts = {(n, s): certify(lattice_problem(n, s), random_state(lattice_problem(n, s), s, strain=STRAIN[n]))
              .negative_eigenvalues for n in potential_names() for s in (1, 2)}
    assert min(counts.values()) > 0, counts


@pytest.mark.parametrize("unstable", [True, False])
def test_sparse_estimate_above_dense_limit_matches_dense(unstable):
    """Above DENSE_LIMIT free DOFs the estimate is shift-invert Lanczos: compare it with eigvalsh."""
    problem = lattice_problem("weak" if unstable else "lin", seed=4, nelx=18, nely=14)
    assert len(problem.free_dofs) > DENSE_LIMIT
    u = random_state(problem, 4, strain=0.005) if unstable else np.zeros(problem.n_dofs)
    cert = certify(problem, u)
    w = np.linalg.eigvalsh(dense_true_tangent(problem, u))
    assert cert.negative_eigenvalues == int(np.sum(w < -cert.tolerance))
    assert (cert.negative_eigenvalues > 0) is unstable
    assert cert.min_eigenvalue >= w[0] - 1e-12 * abs(w[0])  # a Rayleigh quotient: an upper bound
    assert np.isclose(cert.min_eigenvalue, w[0], rtol=1e-6)
    assert_eigenpair(problem, u, cert, rtol=1e-5)


def test_stable_estimate_stops_at_its_residual_and_unstable_one_uses_every_step():
    """A stable state's Lanczos stops once its Lanczos residual is STOP_RESIDUAL × max K_ii: fewer
    solves than KRYLOV_STEPS, the same eigenvalue as the full Krylov space to 1e-10 and as
    eigvalsh to 1e-9, an eigenpair to that residual. An unstable state (whose mode starts the
    snap) always takes the full space."""
    for unstable in (False, True):
        problem = lattice_problem("weak", seed=4, nelx=18, nely=14)
        u = random_state(problem, 4, strain=0.005) if unstable else random_state(problem, 4, scale=1e-4)
        ws = Workspace(problem)
        cert = certify(problem, u, workspace=ws)
        assert cert.stable is (not unstable)
        solves = ws.backend_counters(LLT_BACKEND)["solves"]
        k = dense_true_tangent(problem, u)
        w = np.linalg.eigvalsh(k)
        if unstable:
            assert solves == KRYLOV_STEPS - 1
            continue
        assert 0 < solves < KRYLOV_STEPS // 2
        assert np.isclose(cert.min_eigenvalue, w[0], rtol=1e-9)
        llt = Cholmod()
        lower = sp.tril(k, format="csc")
        llt.factorize(lower, shift=cert.tolerance)
        full, _ = _shift_invert(lower, llt, cert.tolerance)
        assert np.isclose(cert.min_eigenvalue, full, rtol=1e-10)
        v = cert.mode[problem.free_dofs] / np.linalg.norm(cert.mode[problem.free_dofs])
        scale = np.max(np.abs(np.diag(k)))
        assert np.linalg.norm(k @ v - cert.min_eigenvalue * v) <= STOP_RESIDUAL * scale


# --- closed forms ---------------------------------------------------------------------------------

@pytest.mark.parametrize("delta", [-0.002, -0.0002, 0.0002, 0.002, 0.02])
@pytest.mark.parametrize("name", ["weak", "lin", "weak_t"])
def test_single_bond(name, delta):
    """One bond at 30°, particle 0 pinned, particle 1 free: eigenvalues κk(δ) along the bond and
    κF(δ)/L across it; compressed (F < 0) it is unstable across the bond."""
    kappa, angle = 0.6, np.pi / 6
    n = np.array([np.cos(angle), np.sin(angle)])
    pot = get_potential(name, K0, A)
    problem = EquilibriumProblem(positions=[[0.0, 0.0], n], bonds=[[0, 1]], rest_lengths=[1.0], kappa=[kappa],
                                 potential=pot, fixed_dofs=[0, 1])
    u = np.r_[0.0, 0.0, delta * n]
    along, across = kappa * pot.stiffness(delta), kappa * pot.force(delta) / (1.0 + delta)
    cert = certify(problem, u)
    assert cert.stable is (delta > 0)
    assert cert.negative_eigenvalues == int(delta < 0)
    assert np.isclose(cert.min_eigenvalue, min(along, across), rtol=1e-9)
    direction = cert.mode[2:]
    expected = n if along < across else np.array([-n[1], n[0]])
    assert np.isclose(abs(direction @ expected), 1.0, rtol=1e-9)


def foundation_chain(compression_force, n=12, kappa_anchor=1e-3, name="weak"):
    """A straight chain of n + 2 particles along x, ends pinned, each interior particle held by two
    vertical anchor bonds (length 1) to anchors above and below that move with it in x (prescribed),
    so the uniformly shortened chain is an exact equilibrium. Bond force F = −compression_force.

    The free DOFs are the interior particles' x and y. Across the chain (y) the tangent is
    2κ_a k(0) I + (F/L) T, T = tridiag(−1, 2, −1), eigenvalues 2κ_a k(0) − (|F|/L)·4 sin²(jπ/(2(n+1))):
    a chain on an elastic foundation, which buckles at |F|/L = 2κ_a k(0) / (4 sin²(nπ/(2(n+1)))).
    """
    pot = get_potential(name, K0, A)
    if name == "weak":
        delta = -np.arctanh(compression_force * A / K0) / A
    else:
        delta = -compression_force / K0
    m = n + 2
    x = np.arange(m, dtype=float)
    chain = np.column_stack([x, np.zeros(m)])
    interior = np.arange(1, m - 1)
    above = np.column_stack([x[interior], np.ones(n)])
    below = np.column_stack([x[interior], -np.ones(n)])
    positions = np.vstack([chain, above, below])
    chain_bonds = np.column_stack([np.arange(m - 1), np.arange(1, m)])
    anchor_bonds = np.vstack([np.column_stack([interior, m + np.arange(n)]),
                              np.column_stack([interior, m + n + np.arange(n)])])
    bonds = np.vstack([chain_bonds, anchor_bonds])
    kappa = np.r_[np.ones(m - 1), np.full(2 * n, kappa_anchor)]
    u = np.zeros(2 * len(positions))
    shortening = delta * x  # uniform: every chain bond δ, anchors follow their particle
    u[0:2 * m:2] = shortening
    anchors = np.r_[m + np.arange(n), m + n + np.arange(n)]
    u[2 * anchors] = np.r_[shortening[interior], shortening[interior]]
    fixed = np.r_[0, 1, 2 * (m - 1) + 1, 2 * anchors + 1]
    prescribed = np.r_[2 * (m - 1), 2 * anchors]
    problem = EquilibriumProblem(positions=positions, bonds=bonds, rest_lengths=np.ones(len(bonds)),
                                 kappa=kappa, potential=pot, fixed_dofs=fixed, prescribed_dofs=prescribed,
                                 prescribed_mm=u[prescribed])
    force = pot.force(delta)
    j = np.arange(1, n + 1)
    across = 2 * kappa_anchor * pot.stiffness(0.0) + force / (1 + delta) * 4 * np.sin(j * np.pi / (2 * (n + 1))) ** 2
    along = 4 * pot.stiffness(delta) * np.sin(j * np.pi / (2 * (n + 1))) ** 2  # T scaled by k(δ)
    critical = 2 * kappa_anchor * pot.stiffness(0.0) / (4 * np.sin(n * np.pi / (2 * (n + 1))) ** 2)
    return problem, u, np.sort(np.r_[across, along]), critical


@pytest.mark.parametrize("name", ["weak", "lin"])
def test_chain_on_foundation_buckles_past_its_critical_load(name):
    n = 12
    problem, _, _, critical = foundation_chain(0.01, n, name=name)  # |F|/L at buckling, kN/mm
    # |F| / (1 + δ) = critical: solve for the force with the chain's own δ
    for ratio, buckled in ((0.95, False), (1.05, True), (1.5, True)):
        force = _force_at_transverse_ratio(name, ratio * critical)
        problem, u, eigenvalues, _ = foundation_chain(force, n, name=name)
        assert np.max(np.abs(residual(problem, u)[problem.free_dofs])) < 1e-12  # an equilibrium
        cert = certify(problem, u)
        assert cert.stable is (not buckled)
        assert cert.negative_eigenvalues == int(np.sum(eigenvalues < -cert.tolerance))
        assert np.isclose(cert.min_eigenvalue, eigenvalues[0], rtol=1e-8)
        if buckled:
            mode = cert.mode.reshape(-1, 2)
            assert np.max(np.abs(mode[:, 0])) < 1e-8  # transverse: no axial component
            assert np.max(np.abs(mode[1:n + 1, 1])) == pytest.approx(1.0)


def _force_at_transverse_ratio(name, target):
    """Compressive force |F| whose |F|/L (L = 1 + δ(F)) equals target (fixed point, a few steps)."""
    force = target
    for _ in range(50):
        delta = -np.arctanh(force * A / K0) / A if name == "weak" else -force / K0
        force = target * (1 + delta)
    return force


@pytest.mark.parametrize("name", ["weak", "lin"])
def test_bare_chain_unstable_in_compression_stable_in_tension(name):
    """Without a foundation a straight chain has no bending stiffness: its Euler load is zero, so
    any compression makes every transverse mode negative; tension stiffens it."""
    n = 10
    for sign in (-1.0, 1.0):
        delta = sign * 0.0005
        x = np.arange(n + 2, dtype=float)
        problem = EquilibriumProblem(
            positions=np.column_stack([x, np.zeros_like(x)]),
            bonds=np.column_stack([np.arange(n + 1), np.arange(1, n + 2)]), rest_lengths=np.ones(n + 1),
            kappa=np.ones(n + 1), potential=get_potential(name, K0, A), fixed_dofs=[0, 1, 2 * n + 3],
            prescribed_dofs=[2 * n + 2], prescribed_mm=[delta * (n + 1)])
        u = np.zeros(problem.n_dofs)
        u[0::2] = delta * x
        assert np.max(np.abs(residual(problem, u)[problem.free_dofs])) < 1e-12
        cert = certify(problem, u)
        if sign < 0:
            assert cert.stable is False and cert.negative_eigenvalues == n
            assert np.max(np.abs(cert.mode.reshape(-1, 2)[:, 0])) < 1e-8  # transverse
        else:
            assert cert.stable is True and cert.negative_eigenvalues == 0
            assert cert.min_eigenvalue > 0


def von_mises_truss(w, name="lin", half_span=1.0, rise=0.2, kappa=1.0):
    """Shallow two-bond truss: supports at (±b, 0), apex at (0, h), free in x and y, pushed down by
    w under the vertical force that holds it there (force control).

    Returns (problem, u, f(w), horizontal stiffness 2κ[k c² + (F/L) s²]); by symmetry the
    tangent is diagonal, its vertical entry is df/dw."""
    pot = get_potential(name, K0, A)
    positions = np.array([[-half_span, 0.0], [half_span, 0.0], [0.0, rise]])
    length0 = np.hypot(half_span, rise)
    length = np.hypot(half_span, rise - w)
    delta = length - length0
    sine, cosine = (rise - w) / length, half_span / length
    force_down = -2 * kappa * pot.force(delta) * sine  # what holds the apex at depth w
    horizontal = 2 * kappa * (pot.stiffness(delta) * cosine**2 + pot.force(delta) / length * sine**2)
    applied = np.zeros(6)
    applied[5] = -force_down
    problem = EquilibriumProblem(positions=positions, bonds=[[0, 2], [1, 2]], rest_lengths=[length0, length0],
                                 kappa=[kappa, kappa], potential=pot, fixed_dofs=[0, 1, 2, 3],
                                 applied_forces=applied)
    u = np.array([0, 0, 0, 0, 0, -w], dtype=float)
    return problem, u, force_down, horizontal


@pytest.mark.parametrize("name, rise", [("lin", 0.2), ("weak", 0.02), ("weak", 0.2)])
def test_von_mises_truss_unstable_between_its_limit_points(name, rise):
    """The apex force f(w) rises, falls between the limit points (snap-through under force
    control), rises again: the certificate is unstable exactly where df/dw < 0 (finite
    differences of f, not the assembled tangent), with df/dw as its negative eigenvalue and a
    vertical mode; where the bonds sit on the weak plateau (k ≈ 0) the horizontal stiffness
    2κ(F/L)s² < 0 adds an asymmetric negative mode."""
    depths = np.linspace(0.02, 2.0, 67) * rise
    h = 1e-6 * rise
    verdicts = []
    for w in depths:
        problem, u, _, horizontal = von_mises_truss(w, name, rise=rise)
        assert np.max(np.abs(residual(problem, u)[problem.free_dofs])) < 1e-12
        slope = (von_mises_truss(w + h, name, rise=rise)[2] - von_mises_truss(w - h, name, rise=rise)[2]) / (2 * h)
        cert = certify(problem, u)
        verdicts.append(cert.stable)
        if min(abs(slope), abs(horizontal)) < 1e-4 * K0 * rise**2:
            continue  # at a limit (or bifurcation) point itself
        assert cert.negative_eigenvalues == int(slope < 0) + int(horizontal < 0), (w, slope, horizontal)
        assert cert.stable is bool(slope > 0 and horizontal > 0)
        assert np.isclose(cert.min_eigenvalue, min(slope, horizontal), rtol=1e-5)
        if slope < min(horizontal, 0):
            assert abs(cert.mode[5]) == pytest.approx(1.0) and abs(cert.mode[4]) < 1e-8
    assert verdicts[0] and verdicts[-1] and not all(verdicts)  # both stable branches and an unstable one


# --- invariances and zero modes -------------------------------------------------------------------

def _rotated(problem, u, angle, shift):
    x = problem.positions + u.reshape(-1, 2)
    c, s = np.cos(angle), np.sin(angle)
    rotation = np.array([[c, -s], [s, c]])
    centre = x.mean(axis=0)
    moved = (x - centre) @ rotation.T + centre + shift
    return (moved - problem.positions).ravel()


@pytest.mark.parametrize("seed", [0, 1])
def test_count_invariant_under_rigid_motion(seed):
    """Supports pinned in x and y: the tangent at a rigidly moved state is Rᵀ K R on the free
    DOFs, with the same inertia and smallest eigenvalue."""
    lat = build_lattice(7, 6)
    bottom = lat.in_rows(0)
    kappa = np.random.default_rng(seed).uniform(0.2, 1.0, lat.n_bonds)
    problem = EquilibriumProblem(positions=lat.positions, bonds=lat.bonds, rest_lengths=lat.rest_lengths,
                                 kappa=kappa, potential=get_potential("weak", K0, A),
                                 fixed_dofs=np.r_[2 * bottom, 2 * bottom + 1])
    u = random_state(problem, seed, strain=0.02)
    reference = certify(problem, u)
    assert reference.negative_eigenvalues > 0
    for angle, shift in ((0.3, (0.0, 0.0)), (-1.7, (5.0, -3.0)), (np.pi, (0.1, 0.2))):
        moved = certify(problem, _rotated(problem, u, angle, np.asarray(shift)))
        assert moved.negative_eigenvalues == reference.negative_eigenvalues
        assert np.isclose(moved.min_eigenvalue, reference.min_eigenvalue, rtol=1e-8)


def test_rigid_body_modes_are_not_instabilities():
    """An unsupported, unstressed network has three zero eigenvalues (two translations, one
    rotation): singular, yet not unstable; rotated, still not."""
    lat = build_lattice(5, 4)
    problem = EquilibriumProblem(positions=lat.positions, bonds=lat.bonds, rest_lengths=lat.rest_lengths,
                                 kappa=np.ones(lat.n_bonds), potential=get_potential("weak", K0, A))
    u = np.zeros(problem.n_dofs)
    w = np.linalg.eigvalsh(dense_true_tangent(problem, u))
    assert np.sum(np.abs(w) < 1e-10) == 3
    for state in (u, _rotated(problem, u, 0.8, np.array([2.0, 1.0]))):
        cert = certify(problem, state)
        assert cert.stable is True and cert.negative_eigenvalues == 0
        assert abs(cert.min_eigenvalue) <= cert.tolerance


# --- void-heavy designs: ill-conditioned, not unstable ----------------------------------------------

@pytest.fixture(scope="module")
def small_main_job():
    """Case 1 at 30 × 12 with the weak material after 8 optimisation steps (~2 s): 40 % void."""
    scene = dn.load_case("three_support_top", material="weak", nelx=30, nely=12)
    opt = dn.optimize(scene, progress=False, max_steps=8)
    assert opt.equilibrium is not None and opt.equilibrium.converged
    return scene, opt


def test_void_heavy_small_design_is_stable_against_dense(small_main_job):
    """κ from 1e-12 to 1: eigenvalues at 1e-13 of the largest diagonal entry, some of them
    (measured) slightly negative (−2e-11 kN/mm: void particles buckling, of no consequence), none
    near the tolerance: stable."""
    scene, opt = small_main_job
    problem = dn.equilibrium_problem(scene, opt.chi)
    assert problem.kappa.min() <= 1e-11 and problem.kappa.max() == 1.0  # void (χ = 1e-3) to solid
    assert np.mean(opt.chi <= 2e-3) > 0.3
    u = opt.equilibrium.displacements.ravel()
    k = dense_true_tangent(problem, u)
    scale = np.max(np.diag(k))
    w = np.linalg.eigvalsh(k)
    assert abs(w[0]) < 1e-10 * scale  # ill-conditioned: the bottom of the spectrum is at round-off ...
    cert = certify(problem, u)
    assert w[0] > -1e-3 * cert.tolerance  # ... far from the tolerance
    assert cert.stable is True and cert.negative_eigenvalues == 0
    assert -cert.tolerance < cert.min_eigenvalue <= w[0] + cert.tolerance


@pytest.fixture(scope="module")
def main_job():
    """The main job (case 1, 90 × 30, weak, u = 0.4 mm) optimised to convergence with the
    full-load continuation (~3 s): the issue's table design and its 1.35914 kN·mm state."""
    scene = dn.load_case("three_support_top", material="weak")
    opt = dn.optimize(scene, progress=False, protocol="continuation")
    assert opt.converged and opt.equilibrium.converged
    return scene, opt


def test_main_job_final_state_is_stable(main_job):
    """The issue's state: a minimum whose unshifted LLᵀ is at the mercy of round-off (pivot ratio
    ~1e-13): certified stable."""
    scene, opt = main_job
    problem = dn.equilibrium_problem(scene, opt.chi)
    assert np.mean(opt.chi <= 2e-3) > 0.5  # void-heavy
    ws = Workspace(problem)
    cert = certify(problem, opt.equilibrium.displacements, workspace=ws)
    assert cert.stable is True and cert.negative_eigenvalues == 0 and cert.method == "cholesky-shift"
    assert abs(cert.min_eigenvalue) < cert.tolerance
    # the inertia itself with 1e-5 of the certificate's shift: no eigenvalue below −1e-13 × max K_ii,
    # the round-off of the void clusters (an unshifted LDLᵀ's sign count is round-off's choice:
    # dense eigh finds eigenvalues of −1e-14 × max K_ii there, and that count went from 0 to 196
    # when the order of the shifted factorisations changed)
    from solvers.stability import _count_negative_pivots, _lower_tangent
    from solvers.assembly import block_coefficients
    from solvers.bonds import bond_forces
    state = bond_state(problem, opt.equilibrium.displacements.ravel())
    matrix, diagonal = _lower_tangent(ws, problem, block_coefficients(problem, state, bond_forces(problem, state)))
    assert _count_negative_pivots(ws, matrix, 1e-13 * np.max(np.abs(diagonal))) == 0


def test_main_job_states_of_small_increments_are_stable(main_job):
    """Newton with increments of 0.05 ends in another stable state of the same design (issue 10)."""
    from solvers import newton

    scene, opt = main_job
    problem = dn.equilibrium_problem(scene, opt.chi)
    result = newton.solve(problem, initial_increment=0.05, max_increment=0.05)
    assert result.converged
    cert = certify(problem, result.displacements)
    assert cert.stable is True and cert.negative_eigenvalues == 0


# --- API ----------------------------------------------------------------------------------------------

def test_workspace_backend_is_reused_and_newtons_untouched():
    problem = lattice_problem("weak", 0, nelx=18, nely=14)
    ws = Workspace(problem)
    newton_backend = ws.backend("cholmod", lambda name: Cholmod())
    u = random_state(problem, 0, strain=0.005)
    first = certify(problem, u, workspace=ws)
    second = certify(problem, 0.5 * u, workspace=ws)
    assert first.negative_eigenvalues > 0
    backend = ws.backend(LLT_BACKEND, None)
    assert backend.analyses == 1 and backend.factorisations >= 2
    assert newton_backend.factorisations == 0
    assert second.method in ("cholesky-shift", "ldlt")
    with pytest.raises(ValueError):
        certify(lattice_problem("weak", 0), np.zeros(lattice_problem("weak", 0).n_dofs), workspace=ws)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_simplicial_factor_counts_the_inertia_itself_and_agrees_with_the_supernodal_route(seed):
    problem = lattice_problem("weak", seed, nelx=18, nely=14)
    u = random_state(problem, seed, strain=0.005)
    dense = np.linalg.eigvalsh(dense_true_tangent(problem, u))
    counts = {}
    for mode in ("simplicial", "supernodal"):
        ws = Workspace(problem)
        ws.backend(LLT_BACKEND, lambda name: Cholmod(mode=mode))
        cert = certify(problem, u, workspace=ws, estimate_eigenvalue=False)
        counts[mode] = cert.negative_eigenvalues
        assert cert.method == "ldlt"
        ldlt_used = ws.backend_counters(LDLT_BACKEND).get("factorisations", 0)
        assert ldlt_used == (0 if mode == "simplicial" else 1)
        assert ws.backend_counters(LLT_BACKEND)["factorisations"] == 1
    assert counts["simplicial"] == counts["supernodal"] == int(np.count_nonzero(dense < -cert.tolerance)) > 0


def test_inertia_only_and_json():
    problem = lattice_problem("weak", 1)
    u = random_state(problem, 1, strain=0.02)
    cert = certify(problem, u, estimate_eigenvalue=False)
    assert cert.min_eigenvalue is None and cert.mode is None and cert.negative_eigenvalues > 0
    record = json.loads(json.dumps(certify(problem, u).to_dict()))
    assert set(record) >= {"stable", "negative_eigenvalues", "min_eigenvalue", "tolerance", "method"}
    assert "mode" not in record
    assert NOT_CHECKED.stable is None and NOT_CHECKED.negative_eigenvalues is None
    assert json.loads(json.dumps(NOT_CHECKED.to_dict()))["stable"] is None
    assert isinstance(cert, StabilityCertificate)


def test_tolerance_separates_scales():
    """A larger relative tolerance hides a small negative eigenvalue; the default sees it."""
    problem, u, eigenvalues, critical = foundation_chain(0.0, 12)
    force = _force_at_transverse_ratio("weak", 1.001 * critical)  # λ_min ≈ −2e-4 kN/mm
    problem, u, eigenvalues, _ = foundation_chain(force, 12)
    assert -1e-3 < eigenvalues[0] < 0
    assert certify(problem, u).stable is False
    assert certify(problem, u, relative_tolerance=1e-3).stable is True
    with pytest.raises(ValueError):
        certify(problem, u, relative_tolerance=0.0)


def test_a_mode_is_oriented_by_itself_not_by_round_off():
    """A mirror-symmetric mode has tied largest entries at mirror DOFs; which one round-off makes
    larger must not flip the orientation the snap direction follows."""
    from solvers.stability import _normalised_mode

    mode = np.array([0.0, 0.3, 1.0, 0.0, -1.0, 0.0, 0.0, -0.3])
    tipped = [mode.copy(), mode.copy()]
    tipped[0][2] += 1e-15
    tipped[1][4] -= 1e-15
    a, b = (_normalised_mode(m) for m in tipped)
    np.testing.assert_allclose(a, b, atol=1e-14)
    np.testing.assert_allclose(_normalised_mode(-mode), a, atol=1e-14)  # either sign in, one out


def test_a_finished_solve_certifies_on_newtons_own_factor(three_support_top):
    """The final certificate reuses Newton's backend: the workspace never makes the certificate's
    own LLᵀ backend (one factor held, not two), and the verdict and eigenvalue are those of an
    independent certify on a fresh workspace."""
    from solvers import newton

    problem, _ = three_support_top(nelx=30, nely=12, chi=0.3)
    ws = Workspace(problem)
    result = newton.solve(problem, workspace=ws, protocol="continuation")
    assert result.converged and result.stats["certificate_factorisations"] >= 1
    assert ws.backend_counters(LLT_BACKEND) == {}
    independent = certify(problem, result.displacements)
    assert result.stable is independent.stable is True
    assert result.certificate.min_eigenvalue == pytest.approx(independent.min_eigenvalue, rel=1e-10)
