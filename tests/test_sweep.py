"""Sweeps (`deto sweep`): the sweep file, serial against Dask, resume, failures kept to their task."""
import json

import numpy as np
import pytest

import deto_newton as dn
from deto_newton.cli import main
from deto_newton.sweep import SweepConflict, SweepSpecError, Task, run_sweep, run_task, tasks_from_spec
from deto_newton.sweep.runner import STAGING

SMALL = {"nelx": 20, "nely": 7}


def small_spec(**defaults) -> dict:
    return {"defaults": {"case": "three_support_top", "max_steps": 2, "set": dict(SMALL), **defaults},
            "run": [{"name": "top", "material": ["lin", "weak"]}],
            "evaluate": [{"design": "*", "material": ["lin", "weak"]}]}


def folder_arrays(folder) -> dict:
    with np.load(folder / "design.npz") as data:
        return {k: data[k].copy() for k in data.files}


def test_spec_expands_materials_and_grid_into_named_tasks():
    tasks = tasks_from_spec({"defaults": {"case": "cantilever", "max_steps": 3},
                             "run": [{"material": ["lin", "weak"], "grid": {"optimization.r_min": [1.1, 1.5]}}],
                             "evaluate": [{"design": "cantilever-weak-r_min=1.5", "material": "lin"}]})
    names = [t.name for t in tasks]
    assert names == ["cantilever-lin-r_min=1.1", "cantilever-lin-r_min=1.5", "cantilever-weak-r_min=1.1",
                     "cantilever-weak-r_min=1.5", "cantilever-weak-r_min=1.5--as-lin"]
    evaluation = tasks[-1]
    assert evaluation.kind == "evaluate" and evaluation.design == "cantilever-weak-r_min=1.5"
    assert dict(evaluation.overrides) == {"optimization.r_min": 1.5}  # the design's lattice and settings
    assert Task.from_dict(evaluation.to_dict()) == evaluation


@pytest.mark.parametrize("spec, words", [
    ({"run": [{"case": "cantilever", "material": "steel"}]}, ["material", "'steel'", "weak_c"]),
    ({"run": [{"material": "lin"}]}, ["case is missing"]),
    ({"run": [{"case": "cantilever", "max_step": 3}]}, ["unknown key 'max_step'", "max_steps"]),
    ({"run": [{"case": "cantilever", "max_steps": 0}]}, ["max_steps = 0", "positive"]),
    ({"run": [{"case": "cantilever"}], "evaluate": [{"design": "nope", "material": "lin"}]},
     ["design = 'nope'", "cantilever-case"]),
    ({"run": [{"case": "cantilever", "grid": {"optimization.f": []}}]}, ["grid.optimization.f = []", "empty"]),
    ({"runs": [{"case": "cantilever"}]}, ["unknown section 'runs'", "run"]),
    ({"run": [{"case": "cantilever", "material": "lin"}, {"case": "cantilever", "material": "lin"}]},
     ["unique", "cantilever-lin"]),
])
def test_bad_sweep_files_name_the_field_the_value_and_what_is_allowed(spec, words):
    with pytest.raises(SweepSpecError) as error:
        tasks_from_spec(spec, source="spec.toml")
    for word in words:
        assert word in str(error.value)


def test_dask_and_serial_sweeps_give_identical_results(tmp_path):
    tasks = tasks_from_spec(small_spec())
    serial = run_sweep(tasks, tmp_path / "serial", serial=True, log=None)
    on_dask = run_sweep(tasks, tmp_path / "dask", workers=2, log=None)
    assert [r["status"] for r in serial] == ["done"] * 6 == [r["status"] for r in on_dask]
    for a, b in zip(serial, on_dask):
        for key in ("energy_kN_mm", "reaction_kN", "stable", "snaps", "load_factor"):
            assert a[key] == b[key], (a["name"], key)
    for name in ("top-lin", "top-weak"):
        a, b = folder_arrays(tmp_path / "serial" / name), folder_arrays(tmp_path / "dask" / name)
        assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    curve = (tmp_path / "dask" / "top-weak--as-lin" / "curve.csv").read_text()
    assert curve == (tmp_path / "serial" / "top-weak--as-lin" / "curve.csv").read_text()
    # the same numbers as the library's own calls
    scene = dn.load_case("three_support_top", material="lin", **SMALL)
    opt = dn.optimize(scene, max_steps=2, progress=False)
    assert np.array_equal(opt.chi, folder_arrays(tmp_path / "serial" / "top-lin")["chi"])
    weak = dn.analyze(dn.load_case("three_support_top", material="weak", **SMALL), chi=opt.chi)
    assert weak.energy == serial[3]["energy_kN_mm"]  # top-lin--as-weak
    assert not (tmp_path / "serial" / STAGING).exists()


def test_a_rerun_skips_finished_tasks_and_a_changed_task_is_refused(tmp_path):
    spec = small_spec()
    tasks = tasks_from_spec(spec)
    run_sweep(tasks, tmp_path, serial=True, log=None)
    marker = tmp_path / "top-weak" / "task.json"
    stamp = marker.stat().st_mtime_ns
    again = run_sweep(tasks, tmp_path, serial=True, log=None)
    assert all(r["previously_finished"] for r in again)
    assert marker.stat().st_mtime_ns == stamp
    table = json.loads((tmp_path / "sweep.json").read_text())
    assert [r["name"] for r in table["records"]] == [t.name for t in tasks]
    changed = tasks_from_spec(small_spec(max_steps=3))
    with pytest.raises(SweepConflict, match="max_steps: 2 there, 3 here"):
        run_sweep(changed, tmp_path, serial=True, log=None)


def test_an_interrupted_optimisation_resumes_from_its_staging_checkpoint(tmp_path):
    task = Task(name="top-weak", kind="optimize", case="three_support_top", material="weak",
                overrides=tuple(SMALL.items()), max_steps=3)
    scene = dn.load_case("three_support_top", material="weak", **SMALL)
    staging = tmp_path / STAGING / task.name
    staging.mkdir(parents=True)
    dn.optimize(scene, max_steps=2, progress=False, checkpoint=staging / "checkpoint.npz")  # "killed" after step 2
    record = run_task(task.to_dict(), str(tmp_path))
    assert record["status"] == "done" and record["steps"] == 3
    uninterrupted = dn.optimize(scene, max_steps=3, progress=False)
    assert np.array_equal(folder_arrays(tmp_path / task.name)["chi"], uninterrupted.chi)
    history = (tmp_path / task.name / "history.csv").read_text().splitlines()
    assert len(history) == 4  # header and the three steps, the first two from the checkpoint


def test_a_failed_task_is_reported_and_the_others_go_on(tmp_path, capsys):
    spec = {"defaults": {"case": "three_support_top", "max_steps": 1, "set": dict(SMALL)},
            "run": [{"name": "good", "material": "lin"},
                    {"name": "bad", "material": "lin", "set": {"optimization.f": 1.5}}],
            "evaluate": [{"design": ["good-lin", "bad-lin"], "material": "weak"}]}
    (tmp_path / "spec.toml").write_text(_toml(spec))
    status = main(["sweep", str(tmp_path / "spec.toml"), "--out", str(tmp_path / "out"), "--serial"])
    out = capsys.readouterr().out
    assert status == 1
    records = {r["name"]: r for r in json.loads((tmp_path / "out" / "sweep.json").read_text())["records"]}
    assert records["good-lin"]["status"] == "done" and records["good-lin--as-weak"]["status"] == "done"
    assert records["bad-lin"]["status"] == "failed" and "optimization" in records["bad-lin"]["error"]
    assert records["bad-lin--as-weak"]["status"] == "blocked"
    assert "bad-lin failed" in out and "bad-lin--as-weak blocked" in out and "2 of 4 tasks done" in out
    assert not (tmp_path / "out" / "bad-lin").exists()  # no folder for what did not finish


def _toml(spec: dict) -> str:
    """The few TOML shapes the tests above need."""
    def value(v):
        if isinstance(v, dict):
            return "{ " + ", ".join(f'"{k}" = {value(x)}' for k, x in v.items()) + " }"
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return json.dumps(v)
    lines = ["[defaults]"] + [f"{k} = {value(v)}" for k, v in spec["defaults"].items()]
    for section in ("run", "evaluate"):
        for entry in spec.get(section, []):
            lines += [f"[[{section}]]"] + [f"{k} = {value(v)}" for k, v in entry.items()]
    return "\n".join(lines) + "\n"


def test_paper_only_runs_the_matching_tasks_and_the_runs_they_read(tmp_path, capsys):
    """`deto paper --only PATTERN`: the matching tasks and the optimisations whose designs they
    read, nothing else; the report covers what is finished; a pattern matching nothing is an error."""
    out = tmp_path / "paper"
    status = main(["paper", "--quick", "--max-steps", "1", "--serial", "--out", str(out),
                   "--only", "three_support_top-lin--as-lin-supports=*"])
    assert status == 0
    finished = sorted(p.name for p in out.iterdir() if (p / "task.json").is_file())
    assert finished == ["three_support_top-lin", *(f"three_support_top-lin--as-lin-supports={w}mm"
                                                   for w in ("18", "4.5", "9"))]
    report = (out / "report" / "report.md").read_text()
    assert "4 of 92 tasks finished" in report and "| 18 |" in report
    assert main(["paper", "--quick", "--out", str(out), "--only", "no-such-task*"]) == 2
    assert "--only 'no-such-task*' matches no task" in capsys.readouterr().err
