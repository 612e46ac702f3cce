"""The command line: clear errors, and the verification JSON."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from fpm_taichi.cli.main import main
from fpm_taichi.io.output import list_frames, read_diagnostics, read_frame


def _run(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "fpm_taichi.cli.main", *args],
                          capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "PYTHONWARNINGS": "ignore"})


@pytest.mark.parametrize("args, message", [
    (["verify", "poisson", "--levels", "1"], "--levels must be at least 2"),
    (["verify", "poisson", "--levels", "0"], "expected a positive integer"),
    (["verify", "poisson", "--problems", "dirichlet,bogus"], "unknown bogus"),
    (["verify", "poisson", "--jitter", "0.7"], "--jitter must be in [0, 0.5)"),
    (["verify", "poisson", "--arch", "tpu"], "invalid choice: 'tpu'"),
    (["verify", "poisson", "--precision", "f16"], "invalid choice: 'f16'"),
    (["bench", "kernels", "--sizes", "10k"], "comma-separated particle counts"),
    (["bench", "kernels", "--sizes", "50"], "every size must be >= 100"),
    (["bench", "step", "--scene", "poisson"], "invalid choice: 'poisson'"),
    (["bench", "step", "--sizes", "12,4"], "at least 8"),
    (["bench", "step", "--serial-below", "-3"], "serial_below must be an integer >= 0"),
    (["validate", "rt-growth", "--resolutions", "32.5"], "whole numbers of particles"),
    (["validate", "rt-growth", "--resolutions", "4"], "at least 8"),
    (["validate", "curvature", "--resolutions", "25,4"], "R/dx must be at least 6; got 4"),
    (["validate", "curvature", "--resolutions", "x"], "comma-separated positive numbers"),
    (["validate", "rising-bubble", "--resolutions", "40,x"], "whole numbers of particles"),
    (["run", "rising-bubble", "--radius", "0.6"], "at least 2 dx"),
    (["run", "rising-bubble", "--dx", "0.03"], "dx must be 1/N"),
    (["run", "rising-bubble", "--set", "pressure_form=mac"],
     "Numerics.pressure_form must be one of auto, fpm, flux; got 'mac'"),
    (["run", "rayleigh-taylor", "--set", "cfl=x"], "--set cfl takes a number"),
    (["validate", "channel", "--set", "viscous_form=mac"], "Numerics.viscous_form"),
    (["validate", "oscillating-drop", "--resolutions", "4"], "R/dx must be at least 6; got 4"),
    (["validate", "oscillating-drop", "--viscosity", "-1"],
     "viscosity must be zero or positive; got -1.0"),
    (["validate", "rt-growth", "--set", "mirror_walls=maybe"],
     "--set mirror_walls takes true or false"),
    (["validate", "rising-bubble", "--set", "colour=1"], "--set takes NAME=VALUE"),
    (["run", "laplace", "--set", "sort_every=2.5"], "--set sort_every takes an integer or none"),
    (["run", "laplace", "--set", "sort_every=-2"],
     "Numerics.sort_every must be None (automatic) or an integer >= 0; got -2"),
    (["run", "laplace", "--set", "dt_max=x"], "--set dt_max takes a number or none"),
    (["energy", "no/such/run"], "no/such/run holds no frames"),
    (["energy", "no/such/run", "--from", "1", "--to", "0.5"], "--to (0.5) is before --from"),
])
def test_bad_arguments_give_one_clear_line(capsys, args, message):
    try:
        code = main(args)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err


def test_cuda_request_without_gpu_is_a_clear_error(capsys):
    from fpm_taichi.engine.runtime import cuda_available
    if cuda_available():
        pytest.skip("a CUDA device is present")
    assert main(["verify", "poisson", "--arch", "cuda", "--levels", "2"]) == 2
    assert "no usable CUDA device" in capsys.readouterr().err


def test_verify_json_and_thread_independence(tmp_path):
    """The JSON has every field the issue names; 1 and 2 threads give identical bits."""
    outputs = {}
    for threads in ("1", "2"):
        path = tmp_path / f"verify{threads}.json"
        done = _run("verify", "poisson", "--levels", "2", "--base", "12", "--threads",
                    threads, "--json", str(path))
        assert done.returncode == 0, done.stderr
        outputs[threads] = json.loads(path.read_text())
    data = outputs["1"]
    assert set(data["problems"]) == {"dirichlet", "mixed", "variable", "neumann"}
    for rows in data["problems"].values():
        for key in ("points_per_side", "n", "l2_error", "max_error", "iterations"):
            assert len(rows[key]) == 2
        assert rows["points_per_side"] == [12, 24]
        assert isinstance(rows["order_l2"], float)
    assert data["arch"] == "cpu" and data["precision"] == "f64"
    for name in data["problems"]:
        one, two = outputs["1"]["problems"][name], outputs["2"]["problems"][name]
        assert one["l2_error"] == two["l2_error"] and one["iterations"] == two["iterations"]


@pytest.mark.slow  # in CI's smoke run: 29 s of the default suite's time
@pytest.mark.smoke
def test_run_laplace_writes_summary_and_resumes(tmp_path, capsys):
    import json

    from fpm_taichi.cli.main import main

    command = ["run", "laplace", "--png", "none", "--quiet", "--set", "curvature_passes=4"]
    assert main(command + ["--steps", "3", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["exact"] == 4.0 and summary["steps"] == 3
    for key in ("jump", "relative_error", "max_speed", "capillary_number"):
        assert key in summary
    # the directory now holds a run: kept (the check comes before the runtime starts),
    # and continued with --resume
    assert main(command + ["--steps", "3", "--out", str(tmp_path)]) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert main(command + ["--steps", "5", "--resume", str(tmp_path), "--vtk"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["steps"] == 5
    # --vtk: a VTK file per frame (t = 0, the end of each of the two runs) and the series
    assert len(list((tmp_path / "vtk").glob("frame_*.vtu"))) == 3
    assert (tmp_path / "vtk" / "run.pvd").exists()
    assert list(read_diagnostics(tmp_path / "diagnostics.csv")["step"]) == [1, 2, 3, 4, 5]
    assert main(command + ["--resume", str(tmp_path / "none")]) == 2
    assert "holds no frames" in capsys.readouterr().err
    # --branch: a new run from the frame at step 3, with a smaller time step from there
    frame = str(tmp_path / "frames" / "frame_000003.npz")
    branch = tmp_path / "branch"
    assert main(command + ["--steps", "4", "--branch", frame, "--out", str(branch),
                           "--set", "capillary_safety=0.25"]) == 0
    rows, first = (read_diagnostics(d / "diagnostics.csv") for d in (branch, tmp_path))
    assert list(rows["step"]) == [1, 2, 3, 4]
    assert np.array_equal(rows["dt"][:3], first["dt"][:3])
    assert rows["dt"][3] < first["dt"][3]
    assert main(command + ["--branch", frame]) == 2
    assert "needs the new run's directory" in capsys.readouterr().err
    assert main(command + ["--branch", frame, "--resume", str(tmp_path)]) == 2
    assert "give one of them" in capsys.readouterr().err


def test_the_resume_hint_repeats_the_command_with_resume():
    from fpm_taichi.cli.main import resume_command

    argv = ["run", "rising-bubble", "--dx", "0.0125", "--out", "out/b b", "--overwrite"]
    assert resume_command(argv, "out/b b") == \
        "fpm-taichi run rising-bubble --dx 0.0125 --resume 'out/b b'"
    # a branch goes on from its own frames, with its numerics
    argv = ["run", "laplace", "--branch", "a/frames/frame_000003.npz", "--out", "b",
            "--set", "alpha=4"]
    assert resume_command(argv, "b") == \
        "fpm-taichi run laplace --set alpha=4 --resume b"


def test_run_scene_from_toml_and_bad_set(tmp_path, capsys):
    from fpm_taichi.cli.main import main

    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    assert main(["run", "scene", str(root / "demos" / "two_drops.toml"), "--steps", "2",
                 "--out", str(tmp_path), "--png", "phase", "--quiet"]) == 0
    assert (tmp_path / "diagnostics.csv").exists() and list((tmp_path / "png").glob("*.png"))
    assert main(["run", "laplace", "--set", "wobble=3", "--out", str(tmp_path)]) == 2
    assert "--set takes NAME=VALUE" in capsys.readouterr().err


@pytest.mark.slow  # a stepper of its own; the study runs it in the suite (test_rt_growth)
def test_run_rayleigh_taylor_short(tmp_path, capsys):
    from fpm_taichi.cli.main import main

    assert main(["run", "rayleigh-taylor", "--steps", "3", "--dx", "0.0125", "--out",
                 str(tmp_path), "--png", "none", "--quiet", "--measure-every", "2"]) == 0
    assert "growth rate 8.372" in capsys.readouterr().out
    area = read_diagnostics(tmp_path / "diagnostics.csv")["area_heavy"]
    assert np.isnan(area[0]) and np.isfinite(area[1:]).all()  # step 2 and the last
    assert main(["run", "rayleigh-taylor", "--rho-heavy", "0.5", "--out",
                 str(tmp_path)]) == 2


def test_run_lid_driven_cavity_short(tmp_path, capsys):
    """Three steps of the cavity at Re = 1: the lid's particles move at 1, the fluid
    below it follows, and a bad Reynolds number is a clear error."""
    assert main(["run", "lid-driven-cavity", "--steps", "3", "--dx", "0.1", "--reynolds",
                 "1", "--out", str(tmp_path), "--png", "none", "--quiet"]) == 0
    assert "3 steps to t = " in capsys.readouterr().out
    frame = read_frame(list_frames(tmp_path)[-1])
    wall = frame["kind"] == 1
    lid = wall & (frame["x"][:, 1] > 0.99) & (frame["x"][:, 0] > 0.01) \
        & (frame["x"][:, 0] < 0.99)
    assert np.all(frame["v"][lid] == [1.0, 0.0]) and np.all(frame["v"][wall & ~lid] == 0)
    top_row = ~wall & (frame["x"][:, 1] > 0.9)
    u = frame["v"][top_row, 0]
    assert u.min() > 0.0 and u.mean() > 0.2
    assert main(["run", "lid-driven-cavity", "--reynolds", "1e6", "--out",
                 str(tmp_path / "bad")]) == 2
    assert "reynolds" in capsys.readouterr().err


@pytest.mark.slow  # a stepper of its own; the study runs it in the suite (test_rising_bubble)
def test_run_rising_bubble_short(tmp_path, capsys):
    assert main(["run", "rising-bubble", "--steps", "2", "--dx", "0.05", "--out",
                 str(tmp_path), "--png", "phase", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "2 steps to t = " in out and "errors against the benchmark" in out
    header = (tmp_path / "series.csv").read_text().splitlines()[0]
    assert header == "step,t,y_c,V_c,circularity,area"
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["steps"] == 2 and set(summary["errors"]) == set(summary["reference"])
    assert list((tmp_path / "png").glob("*.png"))
    # the energy budget of its two frames (t = 0 and the end)
    assert main(["energy", str(tmp_path), "--csv", str(tmp_path / "energy.csv"),
                 "--table", str(tmp_path / "energy.md")]) == 0
    out = capsys.readouterr().out
    assert "2 frames; largest |R|" in out
    rows = (tmp_path / "energy.csv").read_text().splitlines()
    assert rows[0].startswith("step,t,kinetic,surface,gravity_power,dissipation")
    assert len(rows) == 3 and (tmp_path / "energy.md").read_text().startswith("| step |")


def test_bench_step_writes_json_table_and_figure(tmp_path, capsys):
    paths = {k: tmp_path / f"step.{k}" for k in ("json", "md", "png")}
    assert main(["bench", "step", "--scene", "rayleigh-taylor", "--sizes", "16",
                 "--steps", "2", "--warmup", "1", "--repeat", "3",
                 "--json", str(paths["json"]), "--table", str(paths["md"]),
                 "--figure", str(paths["png"])]) == 0
    result = json.loads(paths["json"].read_text())
    (row,) = result["rows"]
    blocks = row["ms_per_step_blocks"]  # three blocks: the fastest, and the median
    assert len(blocks) == 3 and row["ms_per_step"] == min(blocks)
    assert row["ms_per_step_median"] == pytest.approx(sorted(blocks)[1])
    assert "median of 3" in paths["md"].read_text()
    assert row["size"] == 16 and row["particles"] > 256 and row["ms_per_step"] > 0
    assert row["us_per_particle_step"] == pytest.approx(
        1e3 * row["ms_per_step"] / row["particles"])
    assert row["iterations"]["pressure"] > 0 and row["serial_krylov"] is True
    assert 0 < sum(row["stage_share"].values()) <= 1
    assert 0 < row["diagnostics_share"] <= row["outside_stages_share"]
    assert result["machine"]["cpu_model"] and result["command"].startswith("fpm-taichi")
    assert "| 16 |" in paths["md"].read_text() and paths["png"].stat().st_size > 0
    assert row["preconditioner"] == "jacobi" and row["multigrid_builds"] == 0  # "auto"


def test_bench_step_takes_the_multigrid_preconditioner(tmp_path):
    pytest.importorskip("pyamg")
    path = tmp_path / "step.json"
    assert main(["bench", "step", "--scene", "rayleigh-taylor", "--sizes", "16",
                 "--steps", "2", "--warmup", "1", "--preconditioner", "multigrid",
                 "--json", str(path)]) == 0
    (row,) = json.loads(path.read_text())["rows"]
    assert row["preconditioner"] == "multigrid" and row["multigrid_builds"] >= 1
    # the cycle runs inside the serial iterations below SERIAL_BELOW_CPU (v0.29)
    assert row["serial_krylov"] is True and row["iterations"]["pressure"] > 0
