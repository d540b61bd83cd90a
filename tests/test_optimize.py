"""The OC loop end to end: convergence, volume, move limit, checkpoint/resume, outputs, CLI."""
import json
import signal

import numpy as np
import pytest

import deto_newton as dn
from deto_newton.cli import main
from deto_newton.output import read_dump, read_history_csv

TIMING_COLUMNS = {"seconds", "solver_seconds"}


def _small_cantilever(**overrides):
    return dn.load_case("cantilever", **overrides)  # 45 x 15: converges in ~60 steps, < 1 s


def _without_timings(history):
    return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in history]


def test_small_cantilever_converges_with_volume_and_move_limit():
    scene = _small_cantilever()
    n = scene.lattice.n_particles
    f, move = scene.optimization.f, scene.optimization.move
    designs = [scene.initial_design()]
    opt = dn.optimize(scene, progress=False, callback=lambda rec: None)
    assert opt.converged and opt.reason == "converged"
    assert opt.history[-1]["max_change"] < scene.optimization.tol
    assert abs(opt.chi.sum() - f * n) < 1e-9 * n
    assert np.all(opt.chi >= scene.optimization.chi_min) and np.all(opt.chi <= 1)
    changes = [rec["max_change"] for rec in opt.history]
    assert max(changes) <= move + 1e-12
    # a stiffer structure under imposed displacement stores more energy: U grows overall
    energies = [rec["energy"] for rec in opt.history]
    assert energies[-1] > 2 * energies[0]
    # mostly 0-1: 75 % of particles end within 0.1 of a bound (the β = 1 filter leaves grey edges)
    assert np.mean((opt.chi < 0.1) | (opt.chi > 0.9)) > 0.7
    assert designs[0].sum() == pytest.approx(f * n)


def test_volume_holds_after_every_update():
    scene = dn.load_case("three_support_top", nelx=30, nely=10)
    n = scene.lattice.n_particles
    seen = []

    def record(rec):
        seen.append(rec["volume_fraction"])

    opt = dn.optimize(scene, progress=False, max_steps=6, callback=record)
    assert len(seen) == 6 and opt.reason == "max-steps"
    assert np.allclose(seen, scene.optimization.f, atol=1e-9 / n * n)
    assert abs(opt.chi.sum() - scene.optimization.f * n) < 1e-9 * n


def test_resume_after_kill_reproduces_history(tmp_path):
    scene = dn.load_case("three_support_top", nelx=24, nely=8, material="weak")
    full = dn.optimize(scene, progress=False, max_steps=8)

    class Killed(Exception):
        pass

    def kill_after_three(rec):
        if rec["step"] == 3:
            raise Killed

    ckpt = tmp_path / "checkpoint.npz"
    with pytest.raises(Killed):
        dn.optimize(scene, progress=False, max_steps=8, checkpoint=ckpt, callback=kill_after_three)
    resumed = dn.optimize(scene, progress=False, max_steps=8, checkpoint=ckpt, resume=True)
    assert [r["step"] for r in resumed.history] == list(range(1, 9))
    assert _without_timings(resumed.history) == _without_timings(full.history)
    assert np.array_equal(resumed.chi, full.chi)


def test_resume_refuses_a_checkpoint_of_another_scene(tmp_path):
    ckpt = tmp_path / "checkpoint.npz"
    dn.optimize(_small_cantilever(), progress=False, max_steps=2, checkpoint=ckpt)
    with pytest.raises(ValueError, match="different scene"):
        dn.optimize(_small_cantilever(f=0.5), progress=False, max_steps=2, checkpoint=ckpt, resume=True)


def test_a_checkpoint_in_a_new_folder_makes_the_folder(tmp_path):
    ckpt = tmp_path / "new" / "run" / "checkpoint.npz"
    dn.optimize(_small_cantilever(), progress=False, max_steps=1, checkpoint=ckpt)
    assert ckpt.is_file()


def test_cli_run_writes_every_output(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["run", "cantilever", "--set", "lattice.nelx=20", "--set", "lattice.nely=7",
                 "--max-steps", "4", "--out", str(out), "--quiet", "--dump-every", "2"])
    assert code == 0
    assert sorted(p.name for p in out.glob("dump.*.txt")) == ["dump.2.txt", "dump.4.txt", "dump.final.txt"]
    printed = capsys.readouterr().out
    assert str(out) in printed and "design.png" in printed
    for name in ("summary.json", "history.csv", "design.npz", "dump.final.txt", "design.png",
                 "energy_history.png", "force_displacement.png", "checkpoint.npz"):
        path = out / name
        assert path.stat().st_size > 0, name
    for png in out.glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 4 and summary["scene"]["name"] == "cantilever"
    history = read_history_csv(out / "history.csv")
    assert [r["step"] for r in history] == [1, 2, 3, 4]
    design = np.load(out / "design.npz")
    dump = read_dump(out / "dump.final.txt")
    assert np.array_equal(dump["chi"], design["chi"])
    assert np.allclose(np.column_stack([dump["x"], dump["y"]]), design["positions"])
    # --resume on a finished run adds nothing and rewrites the same history
    assert main(["run", "cantilever", "--set", "lattice.nelx=20", "--set", "lattice.nely=7",
                 "--max-steps", "4", "--out", str(out), "--quiet", "--resume"]) == 0
    assert _without_timings(read_history_csv(out / "history.csv")) == _without_timings(history)


def test_cli_bad_input_is_one_line(capsys):
    assert main(["run", "no_such_case", "--max-steps", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("deto: error:") and "no_such_case" in err and "\n" not in err
    assert main(["analyze", "cantilever", "--set", "optimization.f=1.5"]) == 2
    err = capsys.readouterr().err.strip()
    assert "f = 1.5" in err and "\n" not in err
    assert main(["run", "cantilever", "--set", "nonsense"]) == 2
    assert "key=value" in capsys.readouterr().err
    assert main(["run", "cantilever", "--max-steps", "0"]) == 2
    assert "--max-steps 0" in capsys.readouterr().err


def test_cli_cases_lists_every_case(capsys):
    assert main(["cases"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert sorted(line.split()[0] for line in lines) == sorted(
        ["three_support_top", "three_support_settlement", "doubly_fixed_beam", "cantilever", "beam_force"]
    )
    assert all("particles" in line for line in lines)


def test_cli_analyze_with_design_and_other_material(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["--set", "lattice.nelx=24", "--set", "lattice.nely=8"]
    assert main(["run", "three_support_top", *args, "--max-steps", "3", "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    plot = tmp_path / "fd.png"
    assert main(["analyze", "three_support_top", *args, "--material", "weak_c",
                 "--design", str(out / "design.npz"), "--plot", str(plot)]) == 0
    printed = capsys.readouterr().out
    assert "weak_c" in printed and "converged" in printed
    rows = [line.split() for line in printed.splitlines()[2:] if not line.startswith("deto:")]
    displacement = [float(r[0]) for r in rows]
    assert displacement[0] == 0 and displacement[-1] == pytest.approx(0.4) and len(rows) > 3
    assert plot.stat().st_size > 1000


def test_resume_in_a_new_process_reproduces_history(tmp_path):
    """Stop after 3 steps, resume in another process: the history equals an uninterrupted run's."""
    import subprocess
    import sys

    def deto(*args):
        subprocess.run([sys.executable, "-m", "deto_newton.cli", "run", "three_support_top", "--set", "lattice.nelx=24",
                        "--set", "lattice.nely=8", "--quiet", *args], check=True, capture_output=True)

    deto("--max-steps", "8", "--out", str(tmp_path / "whole"))
    deto("--max-steps", "3", "--out", str(tmp_path / "parts"))
    deto("--max-steps", "8", "--out", str(tmp_path / "parts"), "--resume")
    whole = read_history_csv(tmp_path / "whole" / "history.csv")
    parts = read_history_csv(tmp_path / "parts" / "history.csv")
    assert len(whole) == 8 and _without_timings(parts) == _without_timings(whole)
    assert np.array_equal(np.load(tmp_path / "parts" / "design.npz")["chi"], np.load(tmp_path / "whole" / "design.npz")["chi"])
