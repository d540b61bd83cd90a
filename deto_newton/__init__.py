"""deto-newton: Discrete Element Topology Optimisation of 2D particle networks with nonlinear bonds.

Each equilibrium is an incremental sparse Newton–Raphson solve (CHOLMOD); FIRE and
quick-min damped dynamics are kept for parity with the paper. Units: mm, kN, mg, µs.
"""
from .analysis import analyze
from .errors import SceneError
from .lattice import Lattice, build_lattice
from .optimize import OptimizationResult, optimize
from .potentials import get_potential, potential_names
from .resample import resample_design
from .scene import Scene, equilibrium_problem, load_case
from . import deto2d  # registers the DETO2D .dat reader in scene.SCENE_READERS

__all__ = [
    "Lattice", "OptimizationResult", "Scene", "SceneError", "analyze", "build_lattice",
    "equilibrium_problem", "get_potential", "load_case", "optimize", "potential_names",
    "resample_design",
]
__version__ = "0.1.0"
