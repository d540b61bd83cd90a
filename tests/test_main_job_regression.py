"""The main job, run as the CLI runs it, against a stored copy of its output (issue 9).

``tests/data/main_job_continuation/`` holds ``history.csv`` and ``summary.json`` of
``deto run three_support_top --material weak`` made with the "continuation" protocol of the
optimiser. Refactoring must not change a number beyond round-off: the physics columns agree
to 1e-9 relative (1e-12 absolute), the steps exactly. The counters are round-off's where
Newton meets a near-singular tangent (pivots ~1e-13 of the largest), and ``factorisations``
counts failed attempts there too: with numpy 2.4.6 / scipy 1.17.1 one step took 100
factorisations where the stored copy has 119, at the same 75 iterations and the same U to
7e-16; on an AMD EPYC machine (same numpy and scipy, same commit) step 9 took 5 iterations and
2 factorisations where the stored copy has 9 and 8, every physics column agreeing (212 and 193
in all, against 216 and 204). They are compared in total, to 10 %.
"""
import csv
import json
from pathlib import Path

import numpy as np
import pytest

from deto_newton.cli import main

STORED = Path(__file__).parent / "data" / "main_job_continuation"
# The CLI arguments that select the protocol the stored copy was made with (the default is "path").
CONTINUATION_ARGS: list[str] = ["--set", "solver.newton.protocol=continuation"]
TIMINGS = ("solver_seconds", "seconds")  # wall-clock columns: never reproducible
TEXT_COLUMNS = ("solver_reason",)
ROUND_OFF_TOTALS = ("iterations", "factorisations")  # round-off decides a step's count: the sum, to 10 %
RTOL, ATOL = 1e-9, 1e-12


def read_csv(path):
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert rows, f"{path} has no rows"
    return {name: [row[name] for row in rows] for name in rows[0]}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("main_job")
    status = main(["run", "three_support_top", "--material", "weak", *CONTINUATION_ARGS, "--out", str(out), "--quiet"])
    assert status == 0
    return out


def test_history_matches_the_stored_copy(run):
    stored, new = read_csv(STORED / "history.csv"), read_csv(run / "history.csv")
    assert len(new["step"]) == len(stored["step"])
    for name, column in stored.items():
        if name in TIMINGS:
            continue
        assert name in new, f"history.csv lost the column {name!r}"
        if name in TEXT_COLUMNS:
            assert new[name] == column, name
        elif name in ROUND_OFF_TOTALS:
            assert sum(map(int, new[name])) == pytest.approx(sum(map(int, column)), rel=0.10), name
        else:
            np.testing.assert_allclose(np.array(new[name], dtype=float), np.array(column, dtype=float),
                                       rtol=RTOL, atol=ATOL, err_msg=name)


def test_summary_matches_the_stored_copy(run):
    stored = json.loads((STORED / "summary.json").read_text(encoding="utf-8"))
    new = json.loads((run / "summary.json").read_text(encoding="utf-8"))
    for key in ("converged", "reason", "steps"):
        assert new[key] == stored[key], key
    for key, value in stored["final"].items():  # keys added later are not compared
        assert key in new["final"], f"summary.json final lost {key!r}"
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            np.testing.assert_allclose(new["final"][key], value, rtol=RTOL, atol=ATOL, err_msg=key)
        else:
            assert new["final"][key] == value, key
