"""Checkpoints, resumed runs, Ctrl-C and the run-directory rule (:mod:`fpm_taichi.flow.restart`)."""

import json
import signal
from dataclasses import replace

import numpy as np
import pytest

from fpm_taichi.studies.bubble_study import run_bubble
from fpm_taichi.io.output import list_frames, read_diagnostics, read_frame
from fpm_taichi.flow.projection import Stepper
from fpm_taichi.flow.restart import branch_run, check_scene, prepare_run_dir, restore
from fpm_taichi.flow.scene import Numerics, Phase, Scene
from fpm_taichi.studies.scenes.rising_bubble import rising_bubble_scene
from fpm_taichi.flow.shapes import Circle
from fpm_taichi.flow.simulation import RunInterrupted, run_scene


STEPS = 6
DX = 1 / 16
CAP = 4096  # as in tests/test_flow.py


def _final(out):
    frame = read_frame(list_frames(out)[-1])
    return frame["step"], {k: frame[k] for k in ("x", "v", "p", "q")}


@pytest.fixture(scope="module")
def bubble_runs(tmp_path_factory):
    """A coarse rising bubble (gravity, so that the pressure unknown's warm start is not
    the reported pressure; surface tension; free-slip and no-slip walls; particle
    management) run to step 6 at once, and to step 3 and then resumed to 6."""
    root = tmp_path_factory.mktemp("bubble")
    whole = run_bubble(DX, root / "whole", max_steps=STEPS, frame_every=5, progress=False)
    # each run after the first takes the fields of the one before (field_pool): its
    # kernels are compiled already, and the fields handed on must start as new ones do
    run_bubble(DX, root / "parts", max_steps=3, frame_every=5, progress=False)
    parts = run_bubble(DX, root / "parts", max_steps=STEPS, frame_every=5, progress=False,
                       resume=True)
    return root, whole, parts


def test_a_resumed_run_is_bitwise_the_uninterrupted_one(bubble_runs):
    root, whole, parts = bubble_runs
    rows = read_diagnostics(root / "whole" / "diagnostics.csv")
    assert rows["inserted"].sum() + rows["merged"].sum() > 0  # management acted
    (step_a, a), (step_b, b) = _final(root / "whole"), _final(root / "parts")
    assert step_a == step_b == STEPS
    for key in a:
        assert np.array_equal(a[key], b[key]), key
    resumed_rows = read_diagnostics(root / "parts" / "diagnostics.csv")
    assert list(resumed_rows["step"]) == list(range(1, STEPS + 1))
    assert np.array_equal(resumed_rows["t"], rows["t"])
    # the series (a row per step, the first ones read back from series.csv)
    for key in ("t", "y_c", "V_c", "circularity", "area"):
        assert len(parts["series"][key]) == STEPS + 1
        assert np.allclose(parts["series"][key], whole["series"][key], rtol=1e-8), key
    assert parts["y_c_end"] == whole["y_c_end"] and parts["steps"] == STEPS


def test_a_branch_with_the_same_numerics_is_bitwise_the_run_it_left(bubble_runs):
    """Branched from the whole run's frame at step 5: with the same numerics it ends at
    step 6 bitwise as that run did, and its CSVs hold that run's rows up to the frame;
    with another dt safety it goes on with that one (a smaller step), and the frame it
    writes records it, so that resuming from there is strict again."""
    root, whole, _ = bubble_runs
    frame = root / "whole" / "frames" / "frame_000005.npz"
    same = root / "branch_same"
    branch_run(frame, same)
    run_bubble(DX, same, max_steps=STEPS, frame_every=5, progress=False, resume=True)
    (step_a, a), (step_b, b) = _final(root / "whole"), _final(same)
    assert step_a == step_b == STEPS
    for key in a:
        assert np.array_equal(a[key], b[key]), key
    assert list(read_diagnostics(same / "diagnostics.csv")["step"]) == list(range(1, 7))

    other = root / "branch_other"
    branch_run(frame, other)
    numerics = Numerics(capillary_safety=0.25)
    run_bubble(DX, other, max_steps=STEPS, frame_every=5, progress=False, resume=True,
               numerics=numerics)
    rows = read_diagnostics(other / "diagnostics.csv")
    whole_rows = read_diagnostics(root / "whole" / "diagnostics.csv")
    assert np.array_equal(rows["dt"][:5], whole_rows["dt"][:5])
    assert rows["dt"][5] < 0.6 * whole_rows["dt"][5]  # the capillary limit, halved
    last = read_frame(list_frames(other)[-1])
    assert last["step"] == STEPS and "branch" not in last["meta"]
    assert last["meta"]["scene"]["numerics"]["capillary_safety"] == 0.25
    with pytest.raises(ValueError, match="scene differs.*numerics"):
        check_scene(rising_bubble_scene(dx=DX), last["meta"], other)


def test_a_branch_checks_the_physics_and_the_directories(bubble_runs, tmp_path):
    root, _, _ = bubble_runs
    frame = root / "whole" / "frames" / "frame_000005.npz"
    copied = branch_run(frame, tmp_path / "b")
    assert read_frame(copied)["meta"]["branch"] == {"frame": str(frame)}
    scene = rising_bubble_scene(dx=DX, numerics=Numerics(curvature_passes=10))
    restore(scene, copied)  # another numerics: fine at a branch point
    with pytest.raises(ValueError, match="scene differs.*sigma"):
        restore(replace(scene, sigma=1.0), copied)  # other physics: never
    with pytest.raises(ValueError, match="already holds a run"):
        branch_run(frame, tmp_path / "b")
    branch_run(frame, tmp_path / "b", overwrite=True)
    with pytest.raises(ValueError, match="another --out"):
        branch_run(frame, root / "whole")
    with pytest.raises(ValueError, match="not a frame file"):
        branch_run(tmp_path / "missing.npz", tmp_path / "c")


def _drop():
    """The drop of tests/test_flow.py (same capacity: its kernels are compiled there)."""
    return Scene(name="t", domain=(0, 0, 1, 1), dx=1 / 24, t_end=1.0, sigma=1.0,
                 phases=(Phase("a", 1.0, 0.1),
                         Phase("b", 2.0, 0.2, region=Circle(0.5, 0.5, 0.25))),
                 velocity=lambda x, y: (0.1 * np.sin(np.pi * y), 0.05 * np.cos(np.pi * x)),
                 numerics=Numerics(manage_every=0))


def test_ctrl_c_stops_after_the_step_with_a_frame_and_the_csv_closed(tmp_path):
    """The signal is raised from the step callback during step 2 of 4: the run ends
    after that step with its frame (not a frame step, so the frame is written for it),
    a CSV row per step taken, the handler put back and the continuation in the message.
    (Continuing from such a frame: the test above.)"""
    scene = _drop()
    before = signal.getsignal(signal.SIGINT)

    def interrupt_at_2(stepper, row):
        if stepper.step_index == 2:
            signal.raise_signal(signal.SIGINT)
        return False

    with pytest.raises(RunInterrupted, match="step 2.*frame_000002.npz.*--resume"):
        run_scene(scene, tmp_path, frame_every=5, max_steps=4, progress=False,
                  on_step=interrupt_at_2, stepper=Stepper(scene, capacity=CAP))
    assert signal.getsignal(signal.SIGINT) is before
    assert [read_frame(f)["step"] for f in list_frames(tmp_path)] == [0, 2]
    assert list(read_diagnostics(tmp_path / "diagnostics.csv")["step"]) == [1, 2]


def test_resuming_checks_the_scene_and_the_directory(bubble_runs, tmp_path):
    root, _, _ = bubble_runs
    scene = rising_bubble_scene(dx=DX)
    last = list_frames(root / "whole")[-1]
    with pytest.raises(ValueError, match="scene differs.*sigma"):
        restore(replace(scene, sigma=1.0), last)
    check_scene(replace(scene, t_end=5.0), read_frame(last)["meta"], last)  # extends
    # a scene with a function (the Rayleigh-Taylor displacement), built anew as a
    # resumed command builds it: the function is another object, with the same name
    from fpm_taichi.studies.scenes.rayleigh_taylor import rayleigh_taylor_scene

    first = rayleigh_taylor_scene()  # kept alive: the second function is elsewhere
    meta = {"restart": {}, "scene": first.describe()}
    second = rayleigh_taylor_scene()
    assert second.describe()["displacement"] != meta["scene"]["displacement"]
    check_scene(second, json.loads(json.dumps(meta)), "rt")
    with pytest.raises(ValueError, match="sigma"):
        check_scene(rayleigh_taylor_scene(sigma=0.01), meta, "rt")
    prepare_run_dir(root / "whole", resume=True)  # has frames: fine
    with pytest.raises(ValueError, match="already holds a run.*--overwrite.*--resume"):
        prepare_run_dir(root / "whole")
    with pytest.raises(ValueError, match="give one of them"):
        prepare_run_dir(root / "whole", overwrite=True, resume=True)
    (tmp_path / "frames").mkdir()
    (tmp_path / "diagnostics.csv").write_text("step\n1\n")
    (tmp_path / "keep.txt").write_text("not ours")
    prepare_run_dir(tmp_path, overwrite=True)
    assert [p.name for p in tmp_path.iterdir()] == ["keep.txt"]
    with pytest.raises(ValueError, match="holds no frames"):
        prepare_run_dir(tmp_path, resume=True)
    prepare_run_dir(tmp_path / "new")  # an empty or missing directory: fine
