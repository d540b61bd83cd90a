"""CHOLMOD's supernodal factorisation runs without OpenMP threads of its own (solvers.linalg.load_cholmod).

CHOLMOD 3.0 opens OpenMP regions of 4 threads inside a supernodal factorisation whatever
OMP_NUM_THREADS says; on 2 cores they made factorisation-bound solves about twice as slow
(benchmarks/bench_openmp.py). Each probe runs in a fresh interpreter, since libgomp reads its
environment once, when it is loaded.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("sksparse")
pytestmark = pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="counts threads in /proc")

REPO = Path(__file__).resolve().parents[1]
PROBE = """
import os
import numpy as np
import scipy.sparse as sp
from solvers.linalg import Cholmod

side = 120  # a 2-D Laplacian of 14,400 rows: supernodes large enough for CHOLMOD's OpenMP loops
line = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(side, side))
matrix = sp.tril(sp.kronsum(line, line) + 1e-3 * sp.identity(side * side), format="csc")
backend = Cholmod(mode="supernodal")  # loads CHOLMOD, and the BLAS thread pools with it
before = len(os.listdir("/proc/self/task"))
backend.factorize(matrix)
x = backend.solve(np.ones(side * side))
assert np.all(np.isfinite(x))
print(len(os.listdir("/proc/self/task")) - before, os.environ.get("OMP_THREAD_LIMIT"))
"""


def _probe(**environment) -> tuple[int, str]:
    """(threads a supernodal factorisation started, the process's OMP_THREAD_LIMIT)."""
    env = {key: value for key, value in os.environ.items() if key != "OMP_THREAD_LIMIT"}
    env.update(environment, PYTHONPATH=str(REPO), OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, cwd=REPO, capture_output=True, text=True,
                         check=True).stdout.split()
    return int(out[0]), out[1]


def test_a_supernodal_factorisation_starts_no_openmp_threads():
    assert _probe() == (0, "1")


def test_a_thread_limit_the_user_set_is_kept():
    threads, limit = _probe(OMP_THREAD_LIMIT="3")
    assert limit == "3"
    assert threads > 0  # the probe does reach CHOLMOD's parallel loops, so the test above can fail
