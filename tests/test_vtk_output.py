"""ParaView output (:mod:`fpm_taichi.io.vtk_output`): a short two-phase run's frames written
as VTK files and a .pvd series, read back with meshio and compared with the frames."""

import meshio
import numpy as np
import pytest

from fpm_taichi.cli.main import main
from fpm_taichi.io.output import list_frames, read_frame
from fpm_taichi.flow.scene import Numerics, Phase, Scene
from fpm_taichi.flow.shapes import Circle
from fpm_taichi.flow.simulation import run_scene
from fpm_taichi.io.vtk_output import SERIES_FILE, VTK_DIR, read_series, write_vtk



@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A drop (sigma 1, density ratio 2) in a box, 4 steps, a frame every 2."""
    out = tmp_path_factory.mktemp("vtk_run")
    scene = Scene(name="vtk", domain=(0, 0, 1, 1), dx=1 / 16, t_end=1.0, sigma=1.0,
                  phases=(Phase("a", 1.0, 0.1),
                          Phase("b", 2.0, 0.1, region=Circle(0.5, 0.5, 0.25))),
                  velocity=(0.05, 0.0), numerics=Numerics(dt_max=0.01))
    run_scene(scene, out, frame_every=2, max_steps=4, progress=False)
    return out


def test_every_frame_reads_back_with_its_particles_and_fields(run_dir):
    paths = write_vtk(run_dir)
    frames = list_frames(run_dir)
    assert len(frames) == 3 and len(paths) == 4 and paths[-1].name == SERIES_FILE
    series = read_series(paths[-1])
    assert [p for _, p in series] == paths[:-1]
    for (t, path), frame_path in zip(series, frames):
        frame = read_frame(frame_path)
        mesh = meshio.read(path)
        assert t == frame["t"]
        np.testing.assert_array_equal(mesh.points[:, :2], frame["x"])
        assert not mesh.points[:, 2].any()
        assert mesh.cells[0].type == "vertex" and len(mesh.cells[0].data) == len(frame["x"])
        data = mesh.point_data
        np.testing.assert_array_equal(data["velocity"][:, :2], frame["v"])
        for key, name in (("p", "pressure"), ("phase", "phase"), ("kind", "kind"),
                          ("volume", "area"), ("colour", "colour"),
                          ("kappa", "curvature")):
            np.testing.assert_array_equal(data[name], frame[key])
        fluid = frame["kind"] == 0
        # the colour is the smoothed phase indicator; kappa exists after the first step
        assert 0.0 <= data["colour"][fluid].min() and data["colour"][fluid].max() <= 1.0
        assert np.isnan(data["curvature"]).all() == (frame["step"] == 0)


def test_export_command_and_its_error_without_frames(run_dir, tmp_path, capsys):
    assert main(["export", str(run_dir), "--vtk"]) == 0
    assert (run_dir / VTK_DIR / SERIES_FILE).exists()
    assert main(["export", str(tmp_path), "--vtk"]) == 2
    assert "holds no frames" in capsys.readouterr().err
