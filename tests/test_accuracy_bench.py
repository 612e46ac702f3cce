"""``fpm-taichi bench accuracy``: the Pareto front, the sweeps, and the quick subset of
each scene run through the command line (two small points each; the three flow scenes'
under ``-m slow``)."""

import json
import math

import pytest

from fpm_taichi.bench.accuracy_bench import SCENES, SWEEPS, Point, failed_row, \
    format_accuracy_table, pareto_front


def rows_of(pairs):
    return [{"seconds": t, "error": e} for t, e in pairs]


def test_the_front_holds_the_points_no_faster_point_beats():
    rows = rows_of([(4.0, 0.01), (1.0, 0.10), (2.0, 0.20), (3.0, 0.05), (8.0, 0.02),
                    (0.5, math.nan), (16.0, 0.001)])
    # by time: 1.0 (0.10) front; 2.0 (0.20) beaten; 3.0 (0.05) front; 4.0 (0.01)
    # front; 8.0 (0.02) beaten; 16.0 (0.001) front; the NaN row never
    assert pareto_front(rows) == [1, 3, 0, 6]


def test_a_tie_in_time_keeps_the_smaller_error_only():
    assert pareto_front(rows_of([(1.0, 0.3), (1.0, 0.2), (2.0, 0.2)])) == [1]


def test_a_failed_point_is_a_row_with_its_reason_and_off_the_front():
    """A run that stops (the float32 drop's corner stencil, refused by the guard) keeps
    its place in the table and never enters the front."""
    good = {"resolution": 8, "label": "default", "particles": 10, "steps": 2,
            "seconds": 1.0, "particle_steps_per_second": 20.0, "error": 0.1}
    bad = failed_row("laplace", Point(12, precision="f32"), RuntimeError("refused"))
    assert math.isnan(bad["error"]) and bad["failed"] == "refused"
    result = {"rows": [good, bad], "front": pareto_front([good, bad])}
    assert result["front"] == [0]
    assert "| 12 | f32 | failed: refused |" in format_accuracy_table(result)


def test_labels_say_what_differs_from_the_defaults():
    assert Point(12).label == "default"
    assert Point(12, numerics=(("rtol", 1e-6),)).label == "rtol=1e-06"
    assert Point(12, h_factor=2.5, precision="f32").label == "h/dx=2.5, f32"


@pytest.mark.parametrize("scene", SCENES)
def test_every_sweep_varies_resolution_and_the_numerics_that_trade_time(scene):
    """Resolutions with the defaults, and at the middle one h/dx and the solver
    tolerance both ways (the issue's list; the scene-specific ones vary by scene)."""
    sweep = SWEEPS[scene]
    points = sweep.points()
    defaults = [p.resolution for p in points if p.label == "default"]
    assert defaults == sorted(defaults) and len(defaults) >= 4
    assert sweep.middle in defaults
    labels = {p.label for p in points if p.resolution == sweep.middle}
    assert {"h/dx=2.5", "h/dx=3.5", "rtol=1e-06", "rtol=1e-10"} <= labels
    assert len(sweep.points(quick=True)) == 2


# the three flow scenes' quick sweeps (about 20 s each) run in CI after the suite
QUICK_IN_SUITE = ("poisson",)


@pytest.mark.parametrize("scene", [
    s if s in QUICK_IN_SUITE else
    pytest.param(s, marks=[pytest.mark.slow, pytest.mark.smoke]) for s in SCENES])
def test_quick_benchmark_writes_rows_front_table_and_figure(scene, tmp_path, capsys):
    from fpm_taichi.cli.main import main

    out = tmp_path / scene
    argv = ["bench", "accuracy", "--scene", scene, "--quick", "--json",
            str(out / "a.json"), "--table", str(out / "a.md"), "--figure",
            str(out / "a.png")]
    assert main(argv) == 0
    result = json.loads((out / "a.json").read_text())
    rows = result["rows"]
    assert [r["resolution"] for r in rows] == list(SWEEPS[scene].quick)
    for r in rows:
        assert r["seconds"] > 0 and r["particles"] > 0 and r["steps"] >= 1
        assert r["particle_steps_per_second"] == pytest.approx(
            r["particles"] * r["steps"] / r["seconds"])
    assert result["front"] == pareto_front(rows)
    assert result["machine"]["cpu_model"]
    table = (out / "a.md").read_text()
    assert table.count("\n") == len(rows) + 2  # the header, its rule, a row each
    assert (out / "a.png").stat().st_size > 10_000
    if scene == "poisson":  # a converged solve: the error halves and more with dx
        assert rows[1]["error"] < 0.5 * rows[0]["error"]
