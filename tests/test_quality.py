"""``--quality draft|default|fine``: the presets, what each run command makes of them,
and a preset run that says what it is."""

import json
from argparse import Namespace

import pytest

from fpm_taichi.studies.quality import QUALITIES, RESOLUTIONS, resolution, spacing


def test_each_benchmarked_scene_has_three_presets_coarse_to_fine():
    for scene, levels in RESOLUTIONS.items():
        assert tuple(levels) == QUALITIES
        assert levels["draft"] < levels["default"] < levels["fine"], scene
    # the defaults are the run commands' own: R/12, wavelength/64, 1/40
    assert [RESOLUTIONS[s]["default"] for s in ("laplace", "rayleigh-taylor",
                                                 "rising-bubble")] == [12, 64, 40]


def test_presets_and_their_errors():
    assert resolution("rising-bubble", "fine") == 80
    assert spacing(0.02, "draft") == pytest.approx(0.03)
    assert spacing(0.02, "fine") == pytest.approx(0.01)
    with pytest.raises(ValueError, match="quality must be one of draft, default, fine"):
        resolution("laplace", "best")
    with pytest.raises(ValueError, match="no measured presets for 'cavity'"):
        resolution("cavity", "draft")


def test_scenes_without_a_front_scale_their_spacing():
    from fpm_taichi.cli.flow import _scaled_dx

    assert _scaled_dx(Namespace(quality="draft"), 0.02) == pytest.approx(0.03)
    assert _scaled_dx(Namespace(quality="default"), 0.02) == 0.02
    assert _scaled_dx(Namespace(quality="default", dx=0.05), 0.02) == 0.05
    with pytest.raises(ValueError, match="--dx and --quality both"):
        _scaled_dx(Namespace(quality="fine", dx=0.05), 0.02)


def test_a_draft_run_says_what_it_is_and_runs_at_its_resolution(tmp_path, capsys):
    from fpm_taichi.cli.main import main

    command = ["run", "laplace", "--png", "none", "--quiet", "--steps", "2"]
    assert main(command + ["--quality", "draft", "--out", str(tmp_path / "a")]) == 0
    assert "quality draft: dx = 0.25 / 8 = 0.03125" in capsys.readouterr().err
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["particles_per_radius"] == pytest.approx(8)
    assert main(command + ["--quality", "fine", "--dx", "0.01",
                           "--out", str(tmp_path / "b")]) == 2
    assert "--dx and --quality both set the resolution" in capsys.readouterr().err
