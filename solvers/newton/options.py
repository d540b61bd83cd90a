"""Newton's options: one frozen dataclass, the only place a default lives."""
from __future__ import annotations

from dataclasses import dataclass

from ..stability import DEFAULT_RELATIVE_TOLERANCE
from ..options import (require, require_bool, require_count, require_fraction, require_optional_positive,
                       require_positive)

FALLBACKS = ("fire", None)
PROTOCOLS = ("path", "continuation")


@dataclass(frozen=True)
class NewtonOptions:
    """Settings of :func:`solvers.newton.solve` (units: kN, mm; fractions are dimensionless).

    ``protocol="path"`` (default) follows the quasi-static path (DESIGN.md, "Which
    equilibrium"): load levels λ = k·path_increment, each converged (to ``level_rtol``; the
    last, the answer, to ``rtol``) and certified, a loss of stability located by bisection to
    ``locate_tolerance`` and the snap taken along the unstable mode. ``"continuation"`` is plain incremental loading (a warm start: one full-load
    increment from a neighbouring design's state), certified only at the end. With a warm path
    (a neighbouring design's level states) ``warm_final_first`` solves the last level first and
    stops there when it converges and is certified stable: the state the whole warm path ends
    in, since each warm level starts from the neighbour's state at that level, unless warm
    levels below it fail in a row and the whole path drops the warm start (quasistatic.WARM_FAILURES).
    """

    protocol: str = "path"  # "path" or "continuation"
    path_increment: float = 0.025  # largest load increment of the path (the grid of load levels)
    locate_tolerance: float = 1e-3  # Δλ to which a loss of stability is located
    abort_off_branch: bool = True  # stop a path increment once an iterate has left the branch (quasistatic._solve_at)
    leash_iterations: int = 12  # > 0: ... or once it has taken this many iterations unconverged (doubled per cut)
    warm_final_first: bool = True  # a warm path tries its last level first (quasistatic._final_from_warm)
    level_iterations: int = 2000  # Newton iterations per load level of the path (sub-increments included)
    snap_iterations: int = 200  # Newton iterations to settle after a snap (then L-BFGS, then as many again)
    certify: bool = True  # stability certificate of the final state (the path certifies every level)
    estimate_eigenvalue: bool = True  # the certificate's smallest eigenvalue and mode (inertia alone: False)
    certificate_tolerance: float = DEFAULT_RELATIVE_TOLERANCE  # eigenvalues below −this × max K_ii: unstable
    rtol: float = 1e-10  # residual tolerance relative to the force scale
    level_rtol: float = 1e-10  # ... at the path's levels before the last (looser is cheaper, but moves branches)
    atol: float | None = None  # absolute residual floor, kN (None: solvers.newton.default_atol)
    etol: float = 1e-8  # energy the last step left to gain, relative to the energy scale
    acceptable_rtol: float = 1e-8  # a solve this close (never tighter than rtol) for acceptable_iterations ...
    # in a row, Π not dropping, ...
    acceptable_iterations: int = 10  # ... is accepted (iteration.iterate; 0: never, rtol or fail)
    max_iterations: int = 500  # continuation: Newton iterations in total, over all increments
    warm_iterations: int = 60  # a warm start that has not converged in this many iterations restarts cold
    warm_final_iterations: int = 60  # Newton iterations of a warm path's last-level attempt (warm_final_first)
    max_increment_iterations: int = 150  # Newton iterations per increment before it is cut
    stall_iterations: int = 0  # > 0: cut an increment whose residual has not dropped 10 % in this many ...
    stall_energy: float = 1e-3  # ... while Π dropped less than this fraction of the energy scale
    linear_solver: object = "cholmod"  # "cholmod", "superlu" or a backend object (solvers.linalg)
    initial_increment: float = 1.0  # first load increment Δλ
    min_increment: float = 1e-3  # stop with "min-increment" below this Δλ
    max_increment: float = 1.0
    grow: float = 2.0  # Δλ ← grow·Δλ after an easy increment ...
    easy_iterations: int = 4  # ... one that converged in at most this many iterations
    adaptive_increments: bool = True  # False: a failed increment ends the solve with its own reason
    clip_particles: bool = True  # cap each particle's step separately (False: scale the whole step)
    trust_steps: bool = False  # a step longer than the cap re-solved on K + σI instead (iteration._trust_step)
    shift_cg: bool = False  # CG on the unshifted tangent at every shifted factor (else only after L-BFGS: tangent.step)
    nudge_true_tangent: bool = False  # an indefinite true tangent retried as K + 1e-10·max K_ii·I first
    # (tangent.Linearisation._factor_nudged; off by default: on falls over the plateau it crawls, README)
    retry_nudged: bool = True  # a solve that gives up is retried with nudge_true_tangent before the fallback
    nudge_warm_final: bool = True  # nudge_true_tangent in a warm path's last-level attempt (warm_final_first)
    max_step_mm: float | None = None  # largest nodal step per iteration (None: half the shortest bond)
    armijo: float = 1e-4  # sufficient-decrease constant of the line search
    max_backtracks: int = 40
    reuse_below: float = 0.1  # chord step (reuse the factor) after a step that cut the residual below this
    max_reuse: int = 4  # ... at most this many times in a row
    escape_saddles: int = 0  # > 0: leave a converged saddle along negative curvature, at most this often
    initial_projection: float = 1.0  # τ of the first indefinite tangent of a cold solve (warm starts: 0)
    raise_projection_below: float = 0.25  # a step cut below this fraction raises τ for the next iteration
    expand_ratio: float = 1.2  # extend a full step that gains this many times the quadratic prediction
    max_expansion: float = 16.0  # ... up to this multiple of the Newton step
    fallback: str | None = "fire"  # on giving up: FIRE from the last converged state, then a Newton polish

    def __post_init__(self):
        require_positive(self, "rtol", "etol", "acceptable_rtol", "min_increment", "max_increment",
                         "initial_increment", "grow", "armijo", "reuse_below", "expand_ratio", "max_expansion")
        require_count(self, "max_iterations", "warm_iterations", "warm_final_iterations", "max_increment_iterations",
                      "easy_iterations", "max_backtracks", "max_reuse")
        require_count(self, "stall_iterations", "escape_saddles", "acceptable_iterations", "leash_iterations",
                      minimum=0)
        require_optional_positive(self, "atol", "max_step_mm")
        require_fraction(self, "initial_projection", "raise_projection_below", "stall_energy")
        require_bool(self, "adaptive_increments", "clip_particles", "trust_steps", "shift_cg", "nudge_true_tangent",
                     "retry_nudged", "nudge_warm_final")
        require(self, "min_increment", self.min_increment <= self.max_increment, "must be <= max_increment")
        require(self, "fallback", self.fallback in FALLBACKS, "is unknown; allowed: 'fire' or None")
        require(self, "protocol", self.protocol in PROTOCOLS, f"is unknown; allowed: {', '.join(PROTOCOLS)}")
        require_positive(self, "path_increment", "locate_tolerance", "certificate_tolerance", "level_rtol")
        require(self, "path_increment", self.path_increment <= 1, "must be <= 1")
        require_count(self, "snap_iterations", "level_iterations")
        require_bool(self, "certify", "estimate_eigenvalue", "abort_off_branch", "warm_final_first")
