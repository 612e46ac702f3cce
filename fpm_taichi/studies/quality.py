"""Quality presets (``--quality draft|default|fine`` on every ``run`` command), chosen
on the measured fronts of run time against error (``fpm-taichi bench accuracy``,
docs/benchmarks.md "Run time against error").

A preset is a resolution: each benchmarked scene's three are points of its sweep, with
their measured time and error in docs/benchmarks.md; the numerics stay the defaults
(no numerics variant was on a front by more than the run-to-run noise, except those
listed there).  Scenes without a front (a TOML scene, the lid-driven cavity) scale their
spacing: ``draft`` 1.5 dx, ``fine`` dx / 2.
"""

QUALITIES = ("draft", "default", "fine")

# points per length of each benchmarked scene: per radius (laplace), per wavelength
# (rayleigh-taylor), per unit length (rising-bubble)
RESOLUTIONS = {
    "laplace": {"draft": 8, "default": 12, "fine": 24},
    "rayleigh-taylor": {"draft": 32, "default": 64, "fine": 96},
    "rising-bubble": {"draft": 20, "default": 40, "fine": 80},
}
SPACING_FACTORS = {"draft": 1.5, "default": 1.0, "fine": 0.5}  # scenes without a front


def _checked(quality: str) -> str:
    if quality not in QUALITIES:
        raise ValueError(f"quality must be one of {', '.join(QUALITIES)}; got {quality!r}")
    return quality


def resolution(scene: str, quality: str) -> int:
    """The points per length of benchmarked ``scene`` at ``quality``."""
    if scene not in RESOLUTIONS:
        raise ValueError(f"no measured presets for {scene!r}; these have them: "
                         f"{', '.join(RESOLUTIONS)}")
    return RESOLUTIONS[scene][_checked(quality)]


def spacing(dx: float, quality: str) -> float:
    """The spacing of a scene without a front at ``quality``, from its own ``dx``."""
    return dx * SPACING_FACTORS[_checked(quality)]
