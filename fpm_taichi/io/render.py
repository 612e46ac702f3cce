"""PNG images of frames, drawn offscreen with Taichi's GUI (``show_gui=False``).

Rendering reads frames (:mod:`fpm_taichi.io.output`) and never calls the solver.  Each
particle is a disc coloured by

* ``phase``: a fixed colour per phase, wall particles grey;
* ``pressure`` or ``speed``: a matplotlib colour map over a range shared by all the
  frames of the run (so that a sequence is comparable), walls grey.
"""

from pathlib import Path

import numpy as np

from .output import list_frames, read_frame

COLOR_BY = ("phase", "pressure", "speed")
PHASE_COLOURS = (0x3B6FB6, 0xE8A33D, 0x5FAD56, 0xB84A62, 0x8E6BB8, 0x4DB6AC, 0xC0C0C0,
                 0x795548)
WALL_COLOUR = 0x808080
BACKGROUND = 0xFFFFFF


def _values(frame, color_by):
    if color_by == "pressure":
        return frame["p"]
    return np.linalg.norm(frame["v"], axis=1)


def _rgb_hex(rgba: np.ndarray) -> np.ndarray:
    rgb = (np.clip(rgba[:, :3], 0, 1) * 255).astype(np.uint32)
    return (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]


def colours(frame: dict, color_by: str = "phase", value_range=None) -> np.ndarray:
    """0xRRGGBB colour of every particle of a frame."""
    if color_by not in COLOR_BY:
        raise ValueError(f"color_by must be one of {', '.join(COLOR_BY)}; got {color_by!r}")
    walls = frame["kind"] != 0
    if color_by == "phase":
        out = np.array(PHASE_COLOURS, dtype=np.uint32)[frame["phase"] % len(PHASE_COLOURS)]
    else:
        from matplotlib import colormaps

        values = _values(frame, color_by)
        lo, hi = value_range if value_range is not None else (
            values[~walls].min(), values[~walls].max())
        scaled = (values - lo) / (hi - lo) if hi > lo else np.zeros_like(values)
        out = _rgb_hex(colormaps["viridis"](scaled))
    out = np.where(walls, WALL_COLOUR, out).astype(np.uint32)
    return out


def render_frame(frame: dict, path, color_by: str = "phase", width: int = 512,
                 value_range=None) -> Path:
    """Draw one frame (a dict from :func:`~fpm_taichi.io.output.read_frame`) to a PNG."""
    import taichi as ti

    if not isinstance(width, int) or width < 16:
        raise ValueError(f"width must be an integer >= 16 pixels; got {width!r}")
    meta = frame["meta"]["scene"]
    x0, y0, x1, y1 = meta["domain"]
    height = max(16, int(round(width * (y1 - y0) / (x1 - x0))))
    pos = np.column_stack([(frame["x"][:, 0] - x0) / (x1 - x0),
                           (frame["x"][:, 1] - y0) / (y1 - y0)])
    radius = max(1.0, 0.5 * meta["dx"] / (x1 - x0) * width)
    gui = ti.GUI(f"t = {frame['t']:.4g}", res=(width, height), background_color=BACKGROUND,
                 show_gui=False)
    gui.circles(pos, radius=radius, color=colours(frame, color_by, value_range))
    gui.text(f"t = {frame['t']:.4g}", pos=(0.01, 0.99), color=0xD62728, font_size=16)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    gui.show(str(path))
    gui.close()
    return path


def render_run(out_dir, color_by: str = "phase", width: int = 512) -> list[Path]:
    """Render every frame of a run into ``out_dir/png/<color_by>_NNNNNN.png``."""
    frames = list_frames(out_dir)
    if not frames:
        raise FileNotFoundError(f"no frames in {Path(out_dir) / 'frames'}")
    value_range = None
    if color_by != "phase":
        lo, hi = np.inf, -np.inf
        for path in frames:
            f = read_frame(path)
            v = _values(f, color_by)[f["kind"] == 0]
            lo, hi = min(lo, v.min()), max(hi, v.max())
        value_range = (lo, hi)
    out = []
    for path in frames:
        frame = read_frame(path)
        target = Path(out_dir) / "png" / f"{color_by}_{frame['step']:06d}.png"
        out.append(render_frame(frame, target, color_by, width, value_range))
    return out
