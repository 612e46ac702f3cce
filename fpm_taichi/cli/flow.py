"""Command line for flows: ``run laplace``, ``run rayleigh-taylor``, ``run
rising-bubble``, ``run lid-driven-cavity``, ``run scene FILE.toml``, ``render DIR``,
``export DIR --vtk``, ``energy DIR``, ``validate laplace-sweep``, ``validate rt-growth``, ``validate rising-bubble``,
``validate curvature``, ``validate channel``, ``validate oscillating-drop`` and ``stress``
(registered by :mod:`fpm_taichi.cli.main`)."""

import json
import sys
import time
from pathlib import Path

from ..io.output import MEASURE_EVERY
from ..studies.quality import QUALITIES
from .args import divisions_list, number_list, positive_float, positive_int, runtime_options


def add_commands(commands):
    """Add the flow commands to the ``fpm-taichi`` subparsers."""
    run = commands.add_parser("run", help="run a scene")
    kinds = run.add_subparsers(dest="kind", required=True, metavar="SCENE")
    laplace = kinds.add_parser(
        "laplace", help="static drop: Laplace's law",
        description="Run a static circular drop (no gravity) to equilibrium and write "
                    "DIR/summary.json with the computed and exact (sigma/R) pressure "
                    "jump, the relative error, max|u| and the capillary number.")
    laplace.add_argument("--radius", type=positive_float, default=0.25,
                         help="drop radius R (default 0.25; the box is 4R wide)")
    laplace.add_argument("--sigma", type=positive_float, default=1.0,
                         help="surface tension (default 1)")
    laplace.add_argument("--density-ratio", type=positive_float, default=1.0,
                         help="rho_drop / rho_outside (default 1; outside density 1)")
    laplace.add_argument("--viscosity", type=positive_float, default=0.1,
                         help="viscosity of both fluids (default 0.1)")
    laplace.add_argument("--dx", type=positive_float, default=None,
                         help="initial particle spacing (default R/12, or --quality's)")
    laplace.add_argument("--t-end", type=positive_float, default=None,
                         help="end time (default: max(2 viscous, 20 capillary times))")
    laplace.add_argument("--steps", type=positive_int, default=None,
                         help="stop after this many steps (default: run to --t-end)")
    _output_options(laplace, default_out="out/laplace")
    runtime_options(laplace)

    rt = kinds.add_parser(
        "rayleigh-taylor", help="heavy fluid over light: the Rayleigh-Taylor instability",
        description="Heavy over light with a cosine interface, no-slip top and bottom, "
                    "free-slip or periodic sides; frames, diagnostics and PNGs in DIR.")
    rt.add_argument("--wavelength", type=positive_float, default=0.2)
    rt.add_argument("--rho-heavy", type=positive_float, default=3.0)
    rt.add_argument("--rho-light", type=positive_float, default=1.0)
    rt.add_argument("--reynolds", type=positive_float, default=76.0,
                    help="wavelength sqrt(wavelength g) / nu (default 76)")
    rt.add_argument("--gravity", type=positive_float, default=9.81)
    rt.add_argument("--sigma", type=float, default=0.0, help="surface tension (default 0)")
    rt.add_argument("--amplitude", type=positive_float, default=0.002,
                    help="initial amplitude in wavelengths (default 0.002)")
    rt.add_argument("--sides", choices=("free-slip", "periodic"), default="free-slip")
    rt.add_argument("--dx", type=positive_float, default=None,
                    help="particle spacing (default wavelength / 64, or --quality's)")
    _run_options(rt, t_end=1.0, default_out="out/rayleigh_taylor")

    bubble = kinds.add_parser(
        "rising-bubble", help="a bubble rising in liquid: Hysing et al. (2009) case 1",
        description="A bubble of radius 0.25 at (0.5, 0.5) rises in the box [0,1] x "
                    "[0,2] (no-slip top and bottom, free-slip sides); defaults are the "
                    "benchmark's test case 1.  Writes frames, PNGs, DIR/series.csv (t, "
                    "y_c, V_c, circularity, area) and DIR/summary.json (extrema, and "
                    "their errors against the benchmark's curves for case 1).")
    bubble.add_argument("--rho-liquid", type=positive_float, default=1000.0)
    bubble.add_argument("--rho-bubble", type=positive_float, default=100.0)
    bubble.add_argument("--mu-liquid", type=positive_float, default=10.0)
    bubble.add_argument("--mu-bubble", type=positive_float, default=1.0)
    bubble.add_argument("--sigma", type=positive_float, default=24.5)
    bubble.add_argument("--gravity", type=positive_float, default=0.98,
                        help="|g|, pointing down (default 0.98)")
    bubble.add_argument("--radius", type=positive_float, default=0.25)
    bubble.add_argument("--dx", type=positive_float, default=None,
                        help="particle spacing 1/N (default 1/40 = 0.025, or --quality's)")
    _run_options(bubble, t_end=3.0, default_out="out/rising_bubble")

    cavity = kinds.add_parser(
        "lid-driven-cavity", help="the unit square with a moving lid",
        description="One fluid in the unit square, the top wall moving at 1 along "
                    "itself, the others at rest; viscosity 1/Re.  Writes frames, "
                    "diagnostics and PNGs (--png speed shows the vortex).")
    cavity.add_argument("--reynolds", type=positive_float, default=100.0)
    cavity.add_argument("--dx", type=positive_float, default=None,
                        help="particle spacing (default 1/40, or --quality's)")
    _run_options(cavity, t_end=20.0, default_out="out/lid_driven_cavity")

    scene = kinds.add_parser("scene", help="a scene from a TOML file",
                             description="Run the scene described by a TOML file "
                                         "(format: docs/scenes.md).")
    scene.add_argument("file", type=Path, help="scene TOML file")
    scene.add_argument("--steps", type=positive_int, default=None,
                       help="stop after this many steps (default: run to t_end)")
    _output_options(scene, default_out=None)
    runtime_options(scene)

    render = commands.add_parser("render", help="PNG images of a run's frames",
                                 description="Draw every frame of DIR/frames into "
                                             "DIR/png (offscreen; no solver is run).")
    render.add_argument("dir", type=Path, help="run directory")
    render.add_argument("--color", choices=("phase", "pressure", "speed"),
                        default="phase", help="colour by (default phase)")
    render.add_argument("--width", type=positive_int, default=512,
                        help="image width in pixels (default 512)")
    render.set_defaults(kind=None)

    export = commands.add_parser("export", help="a run's frames for other tools",
                                 description="Write every frame of DIR/frames in another "
                                             "format (no solver is run).")
    export.add_argument("dir", type=Path, help="run directory")
    export.add_argument("--vtk", action="store_true", required=True,
                        help="VTK point data (DIR/vtk/frame_*.vtu) and the time series "
                             "DIR/vtk/run.pvd for ParaView")
    export.set_defaults(kind=None)

    energy = commands.add_parser(
        "energy", help="the energy budget of a run's frames",
        description="Kinetic and surface energy, the work rate of gravity, the viscous "
                    "dissipation and the residual R = P_g - D - dK/dt - dE_s/dt at "
                    "every frame of DIR (no solver is run; "
                    "fpm_taichi.studies.energy_budget).")
    energy.add_argument("dir", type=Path, help="run directory")
    energy.add_argument("--from", dest="t_from", type=float, default=0.0,
                        help="first time to take (default 0)")
    energy.add_argument("--to", dest="t_to", type=float, default=float("inf"),
                        help="last time to take (default: the last frame)")
    energy.add_argument("--csv", type=Path, default=None, help="write the rows to this CSV")
    energy.add_argument("--table", type=Path, default=None,
                        help="write the Markdown table to this file")
    energy.set_defaults(kind=None)

    validate = commands.add_parser("validate", help="validation studies of flows")
    vkinds = validate.add_subparsers(dest="kind", required=True, metavar="STUDY")
    sweep = vkinds.add_parser(
        "laplace-sweep", help="Laplace's law over radius, sigma, density ratio, "
                              "resolution",
        description="Run the static drop for every combination and write a JSON file, "
                    "a Markdown table and a figure of the error against R/dx.")
    sweep.add_argument("--radii", type=number_list, default=[0.2, 0.3])
    sweep.add_argument("--sigmas", type=number_list, default=[0.5, 2.0])
    sweep.add_argument("--density-ratios", type=number_list, default=[1.0, 10.0, 1000.0])
    sweep.add_argument("--resolutions", type=number_list, default=[12.0, 25.0],
                       help="particles per radius (default 12,25)")
    sweep.add_argument("--steps", type=positive_int, default=400,
                       help="steps per run (default 400)")
    sweep.add_argument("--out", type=Path, default=Path("out/laplace_sweep"),
                       help="directory of the runs (default out/laplace_sweep)")
    _study_outputs(sweep, "the error figure")

    growth = vkinds.add_parser(
        "rt-growth", help="Rayleigh-Taylor growth rates against exact linear theory",
        description="Small-amplitude Rayleigh-Taylor runs: growth rates at sigma = 0 and "
                    "0.5 sigma_c, a bounded oscillation at 1.5 sigma_c (each at every "
                    "resolution), and the critical surface tension bracketed by 0.9 and "
                    "1.1 sigma_c at the finest.  Exits with 1 when a check at the finest "
                    "resolution fails.")
    growth.add_argument("--resolutions", type=divisions_list, default=[32, 64],
                        help="particles per wavelength (default 32,64)")
    growth.add_argument("--sides", choices=("free-slip", "periodic"), default="periodic",
                        help="side boundaries (default periodic; see docs/validation.md)")
    growth.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="write each run's diagnostics.csv and amplitude.csv here")
    _set_option(growth, "a Numerics choice for every run, e.g. --set "
                        "mirror_walls=false (repeatable)")
    _study_outputs(growth, "the amplitude figure")

    rising = vkinds.add_parser(
        "rising-bubble", help="the rising bubble against Hysing et al. (2009), case 1",
        description="Run the benchmark's test case 1 to t = 3 at every resolution and "
                    "compare min circularity, max rise velocity, y_c(3), the times of "
                    "the extrema and the bubble's area with the published curves.  "
                    "Exits with 1 when a target at the finest resolution fails (or it "
                    "has none: targets start at dx = 1/80).")
    rising.add_argument("--resolutions", type=divisions_list, default=[40, 80],
                        help="particles per unit length N, dx = 1/N (default 40,80)")
    rising.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="write each run's diagnostics.csv, series.csv and "
                             "summary.json here")
    _set_option(rising, "a Numerics choice for every run, e.g. --set "
                        "pressure_form=flux (repeatable)")
    _study_outputs(rising, "the curves and shapes against the reference")

    curvature = vkinds.add_parser(
        "curvature", help="normal and curvature of varying-curvature shapes, static",
        description="Build the particle cloud of a circle, perturbed circles "
                    "r = R (1 + 0.05 cos m theta), m = 2, 4, 8, and an ellipse; compute "
                    "the interface fields at t = 0 (no time step) and compare the normal "
                    "and the curvature, raw and band-averaged, with the exact ones at the "
                    "closest point of the curve, including the amplitude of mode m "
                    "(see docs/validation.md).  Exits with 1 when the target (modes 2 to "
                    "4 within 2 % at R/dx = 25, not worse at finer resolution) is not "
                    "met.")
    curvature.add_argument("--resolutions", type=number_list, default=[12.0, 25.0, 50.0],
                           help="particles per radius R/dx (default 12,25,50; at least 6)")
    _set_option(curvature, "a Numerics choice for every cloud, e.g. --set seeding=lattice "
                           "(repeatable; the study sets curvature_filter, "
                           "curvature_passes and curvature_compensation itself)")
    _study_outputs(curvature, "the mode-ratio and profile figure")

    channel = vkinds.add_parser(
        "channel", help="two-layer channel flow (viscosity jumps) against the exact "
                        "profile",
        description="Periodic channel with no-slip walls driven by a body force along "
                    "x: two layers with viscosity ratios 10 and 100 (density ratio 10) "
                    "from rest to steady state against the exact piecewise-quadratic "
                    "profile, and the start-up of one fluid against its series solution "
                    "(see docs/validation.md).  Exits with 1 when the relative L2 error "
                    "of u exceeds 1 % at the finest resolution.")
    channel.add_argument("--resolutions", type=divisions_list, default=[16, 32, 64],
                         help="particles across the channel, even (default 16,32,64)")
    _set_option(channel, "a Numerics choice for every run, e.g. --set "
                         "viscous_form=flux (repeatable; dt_max is the study's)")
    _study_outputs(channel, "the profile and convergence figure")

    oscillating = vkinds.add_parser(
        "oscillating-drop", help="a drop's capillary oscillation against linear theory",
        description="A drop r = R (1 + 0.05 cos 2 theta) at rest in a closed box of side "
                    "6R oscillates under surface tension for two periods; the frequency "
                    "and damping fitted to its shape moment are compared with the exact "
                    "linear mode of two viscous fluids (Rayleigh's omega^2 = 6 sigma / "
                    "((rho_in + rho_out) R^3) when inviscid; see docs/validation.md).  "
                    "Exits with 1 when the frequency is more than 2 % off at the finest "
                    "resolution.")
    oscillating.add_argument("--resolutions", type=number_list, default=[12.0, 25.0],
                             help="particles per radius R/dx (default 12,25; at least 6)")
    oscillating.add_argument("--density-ratios", type=number_list, default=[1.0, 10.0],
                             help="rho_in / rho_out (default 1,10)")
    oscillating.add_argument("--viscosity", type=float, default=0.01,
                             help="both fluids' viscosity mu (default 0.01; 0: inviscid, "
                                  "against Rayleigh's frequency)")
    _set_option(oscillating, "a Numerics choice for every run, e.g. --set "
                             "pressure_passes=3 (repeatable)")
    _study_outputs(oscillating, "the shape moment against time and theory")

    stress = commands.add_parser(
        "stress", help="the stress matrix of numerical stability",
        description="Run five scenes (a static drop, two drops merging, Rayleigh-Taylor, "
                    "a rising bubble, a falling column) across density ratio, surface "
                    "tension, viscosity and its ratio, dt safety, jitter and resolution "
                    "(a pairwise covering of the combinations), each for --steps steps, "
                    "and tabulate how each ended and its worst invariant "
                    "(docs/stability.md).  Exits with 1 when a case crashed (an error "
                    "other than a clean SimulationUnstable stop).")
    stress.add_argument("--scenes", default=None,
                        help="comma-separated subset of static-drop, merging-drops, "
                             "rayleigh-taylor, rising-bubble, falling-column (default: "
                             "all)")
    stress.add_argument("--reduced", action="store_true",
                        help="the reduced matrix of the default test suite (two cases)")
    stress.add_argument("--case", action="append", default=[], metavar="LABEL",
                        help="only this case of the matrix (repeatable), by its label as "
                             "the table and the progress lines print it, e.g. "
                             "'merging-drops r100 s:moderate mu:none/1 dt*0.5 j0 coarse'")
    stress.add_argument("--frames", type=Path, default=None, metavar="DIR",
                        help="write each case's frames (every 50 steps) to DIR/LABEL, "
                             "the label's spaces and signs made '_'; draw them with "
                             "fpm-taichi render DIR/LABEL")
    stress.add_argument("--overwrite", action="store_true",
                        help="with --frames: replace the runs that DIR/LABEL holds")
    stress.add_argument("--steps", type=positive_int, default=None,
                        help="steps per case (default 1000)")
    stress.add_argument("--json", type=Path, default=None, metavar="FILE",
                        help="write every case's row here")
    stress.add_argument("--table", type=Path, default=None, metavar="FILE",
                        help="write the Markdown table here")
    stress.add_argument("--quiet", action="store_true", help="no line per case")
    _set_option(stress, "a Numerics choice for every case, e.g. --set seeding=fitted "
                        "(repeatable; the cases scale the dt safety factors)")
    runtime_options(stress)
    stress.set_defaults(kind=None)


def _study_outputs(parser, figure):
    """--json, --table, --figure, --quiet and the runtime options of a validation
    study."""
    parser.add_argument("--json", type=Path, default=None, metavar="FILE",
                        help="write every run's numbers here")
    parser.add_argument("--table", type=Path, default=None, metavar="FILE",
                        help="write the Markdown table here")
    parser.add_argument("--figure", type=Path, default=None, metavar="FILE",
                        help=f"write {figure} (PNG) here")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    runtime_options(parser)


def _set_option(parser, help_text):
    """--set NAME=VALUE (repeatable): Numerics choices, read by :func:`_numerics`."""
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help=help_text)


def _run_options(parser, t_end, default_out):
    """--t-end, --steps, the output options and the runtime options of a preset's
    ``run`` command."""
    parser.add_argument("--t-end", type=positive_float, default=t_end)
    parser.add_argument("--steps", type=positive_int, default=None)
    _output_options(parser, default_out=default_out)
    runtime_options(parser)


def _output_options(parser, default_out):
    _set_option(parser, "a Numerics choice, e.g. --set curvature_passes=8 or --set "
                        "pressure_form=flux (repeatable; see docs/scenes.md)")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="output directory"
                        + (f" (default {default_out})" if default_out else " (required, "
                           "unless --resume names it)"))
    parser.add_argument("--resume", type=Path, default=None, metavar="DIR",
                        help="continue the run in DIR from its last frame (give the same "
                             "scene parameters; a larger --t-end extends it)")
    parser.add_argument("--branch", type=Path, default=None, metavar="FRAME",
                        help="start a new run in --out DIR from FRAME, a frame file of "
                             "another run: the same scene parameters, and --set may "
                             "change the numerics from that frame on")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the run that DIR already holds (without this, a "
                             "directory with frames or diagnostics.csv is an error)")
    parser.set_defaults(default_out=default_out)
    parser.add_argument("--frame-every", type=positive_int, default=100,
                        help="write a frame every this many steps (default 100)")
    parser.add_argument("--measure-every", type=positive_int, default=MEASURE_EVERY,
                        metavar="K", help="measure areas and centroids (the k-d tree "
                        "part of diagnostics.csv) every K steps as well as at frames "
                        f"(default {MEASURE_EVERY})")
    parser.add_argument("--png", choices=("none", "phase", "pressure", "speed"),
                        default="phase", help="render the frames to PNG at the end, "
                                              "coloured by this (default phase)")
    parser.add_argument("--vtk", action="store_true",
                        help="write the frames as VTK point data and a .pvd time series "
                             "for ParaView at the end (DIR/vtk/run.pvd)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    parser.add_argument("--quality", choices=QUALITIES, default="default",
                        help="a resolution preset from the measured fronts of run time "
                             "against error (docs/benchmarks.md): draft, default or fine; "
                             "a TOML scene or the cavity: 1.5 dx, dx or dx / 2")


def _given_dx(args):
    """``--dx`` where the command has it and it was given (an error beside a
    ``--quality`` other than the default), else None."""
    dx = getattr(args, "dx", None)
    if dx is not None and args.quality != "default":
        raise ValueError("--dx and --quality both set the resolution; give one")
    return dx


def _preset_dx(args, scene: str, length: float) -> float:
    """dx of a benchmarked scene's run: ``--dx``, or ``length`` over the ``--quality``
    preset's points per length (:mod:`fpm_taichi.studies.quality`), said on stderr."""
    from ..studies.quality import resolution

    given = _given_dx(args)
    if given is not None:
        return given
    points = resolution(scene, args.quality)
    print(f"quality {args.quality}: dx = {length:g} / {points} = {length / points:.6g}",
          file=sys.stderr)
    return length / points


def _scaled_dx(args, dx: float) -> float:
    """The spacing of a scene without a front: ``dx`` scaled by the ``--quality`` preset
    (said on stderr when it is not the default); ``--dx``, where the command has one,
    instead."""
    from ..studies.quality import spacing

    given = _given_dx(args)
    if given is not None:
        return given
    if args.quality == "default":
        return dx
    scaled = spacing(dx, args.quality)
    print(f"quality {args.quality}: dx = {dx:g} x {scaled / dx:g} = {scaled:.6g}",
          file=sys.stderr)
    return scaled


def _run_dir(args) -> bool:
    """Settle the output directory of a ``run`` command by the rule of
    :func:`fpm_taichi.flow.restart.prepare_run_dir` (a branch's by
    :func:`~fpm_taichi.flow.restart.branch_run`); True when the run goes on from a
    frame (resumed or branched)."""
    from ..flow.restart import branch_run, prepare_run_dir

    resume = args.resume is not None
    if resume and args.branch is not None:
        raise ValueError("--resume continues a run in its own directory and --branch "
                         "starts a new one from a frame: give one of them")
    if args.branch is not None:
        if args.out is None:
            raise ValueError("--branch FRAME needs the new run's directory: --out DIR")
        branch_run(args.branch, args.out, overwrite=args.overwrite)
        return True
    if resume and args.out is not None and args.out != args.resume:
        raise ValueError(f"--out {args.out} and --resume {args.resume} name different "
                         f"directories; --resume DIR alone is enough")
    args.out = args.resume if resume else args.out or args.default_out
    if args.out is None:
        raise ValueError("give the output directory: --out DIR (or --resume DIR)")
    args.out = Path(args.out)
    prepare_run_dir(args.out, overwrite=args.overwrite, resume=resume)
    return resume


def _init(args):
    from ..engine import runtime

    return runtime.init(args.arch, args.precision, threads=args.threads)


def _render_if_asked(args):
    """The PNG frames (``--png``) and the ParaView files (``--vtk``) of a finished run."""
    if args.png != "none":
        from ..io.render import render_run

        paths = render_run(args.out, args.png)
        print(f"wrote {len(paths)} PNG frames to {args.out / 'png'}", file=sys.stderr)
    if args.vtk:
        _export_vtk(args.out)


def _export_vtk(run_dir):
    from ..io.vtk_output import write_vtk

    paths = write_vtk(run_dir)
    print(f"wrote {len(paths) - 1} VTK frames and the series {paths[-1]} (open it in "
          f"ParaView)", file=sys.stderr)


def _numerics(settings, base=None):
    """Numerics from ``--set NAME=VALUE`` items, over ``base`` (default: the defaults)."""
    from dataclasses import fields, replace

    from ..flow.scene import Numerics

    known = {f.name: f for f in fields(Numerics)}
    values = {}
    for item in settings:
        name, sep, text = item.partition("=")
        if not sep or name not in known:
            raise ValueError(f"--set takes NAME=VALUE with NAME one of "
                             f"{', '.join(sorted(known))}; got {item!r}")
        default = getattr(Numerics(), name)
        if isinstance(default, bool):
            if text.lower() not in ("true", "false"):
                raise ValueError(f"--set {name} takes true or false; got {text!r}")
            values[name] = text.lower() == "true"
        elif isinstance(default, str):
            values[name] = text
        elif default is None and text.lower() == "none":  # dt_max, sort_every
            values[name] = None
        else:
            optional = default is None
            whole = "int" in str(known[name].type) if optional else isinstance(default, int)
            values[name] = _number(name, text, int if whole else float, optional)
    return replace(base or Numerics(), **values)


def _number(name: str, text: str, kind, optional: bool):
    """``text`` as a number of type ``kind`` (``--set`` of ``name``; ``optional``: it
    could also have been none)."""
    try:
        return kind(text)
    except ValueError:
        wanted = "an integer" if optional and kind is int else "a number"
        raise ValueError(f"--set {name} takes {wanted}{' or none' if optional else ''}; "
                         f"got {text!r}") from None


def run_laplace_command(args):
    from ..studies.laplace_study import run_laplace

    numerics = _numerics(args.set)
    dx = _preset_dx(args, "laplace", args.radius)
    resume = _run_dir(args)
    _init(args)
    summary = run_laplace(args.radius, args.sigma, args.density_ratio, dx, args.out,
                          viscosity=args.viscosity, t_end=args.t_end,
                          max_steps=args.steps, frame_every=args.frame_every,
                          numerics=numerics, progress=not args.quiet,
                          measure_every=args.measure_every, resume=resume)
    _render_if_asked(args)
    print(f"pressure jump {summary['jump']:.6g} (exact {summary['exact']:.6g}, error "
          f"{100 * summary['relative_error']:+.2f} %), max|u| {summary['max_speed']:.3g}, "
          f"Ca {summary['capillary_number']:.2e}, area change "
          f"{100 * summary['area_change']:.2f} %; wrote {args.out / 'summary.json'}")
    return 0


def run_scene_command(args):
    from dataclasses import replace

    from ..flow.scene import scene_from_toml

    try:
        scene = scene_from_toml(args.file)
    except FileNotFoundError:
        raise ValueError(f"scene file {args.file} does not exist")
    if args.set:
        scene = replace(scene, numerics=_numerics(args.set, scene.numerics))
    if args.quality != "default":
        scene = replace(scene, dx=_scaled_dx(args, scene.dx))
    _run(args, scene)
    return 0


def _run(args, scene, note=""):
    """Run ``scene`` into the run directory of ``args`` (a ``run`` command's options),
    then its PNGs and VTK files as asked; print one line (with ``note``)."""
    from ..flow.simulation import run_scene

    resume = _run_dir(args)
    _init(args)
    result = run_scene(scene, args.out, frame_every=args.frame_every,
                       max_steps=args.steps, progress=not args.quiet,
                       measure_every=args.measure_every, resume=resume)
    _render_if_asked(args)
    print(f"{result.steps} steps to t = {result.stepper.t:.6g} in {result.seconds:.1f} s"
          f"{note}; frames and diagnostics.csv in {args.out}")
    return result


def run_rayleigh_taylor_command(args):
    from ..studies.scenes.rayleigh_taylor import linear_growth_rate, rayleigh_taylor_scene

    scene = rayleigh_taylor_scene(
        wavelength=args.wavelength, rho_heavy=args.rho_heavy, rho_light=args.rho_light,
        reynolds=args.reynolds, gravity=args.gravity, sigma=args.sigma,
        amplitude=args.amplitude, sides=args.sides,
        dx=_preset_dx(args, "rayleigh-taylor", args.wavelength), t_end=args.t_end,
        numerics=_numerics(args.set))
    rate = linear_growth_rate(scene, args.wavelength)
    _run(args, scene, f" (linear theory: growth rate {rate:.4g} 1/s)")
    return 0


def run_cavity_command(args):
    from ..studies.scenes.cavity import CAVITY_DX, lid_driven_cavity_scene

    _run(args, lid_driven_cavity_scene(args.reynolds, _scaled_dx(args, CAVITY_DX),
                                       args.t_end, numerics=_numerics(args.set)))
    return 0


def render_command(args):
    from ..io.render import render_run

    paths = render_run(args.dir, args.color, args.width)
    print(f"wrote {len(paths)} images to {args.dir / 'png'}")
    return 0


def export_command(args):
    _export_vtk(args.dir)
    return 0


def energy_command(args):
    from ..io.output import DiagnosticsWriter
    from ..studies.energy_budget import budget, table

    if args.t_to < args.t_from:
        raise ValueError(f"--to ({args.t_to}) is before --from ({args.t_from})")
    def progress(k, n):
        if k % 10 == 0 or k == n:
            print(f"[energy] frame {k}/{n}", file=sys.stderr, flush=True)

    rows = budget(args.dir, args.t_from, args.t_to, progress)
    text = table(rows)
    print(text)
    worst = max(rows, key=lambda r: abs(r["residual"]))
    print(f"{len(rows)} frames; largest |R| {abs(worst['residual']):.4g} at t = "
          f"{worst['t']:.4f} ({worst['relative_residual']:+.2%} of max(P_g, D))")
    if args.table:
        args.table.write_text(text + "\n")
    if args.csv:
        writer = DiagnosticsWriter(args.csv)
        for r in rows:
            writer.write(r)
        writer.close()
    return 0


def laplace_sweep_command(args):
    from ..studies.laplace_study import figure, sweep, table

    info = _init(args)
    start = time.perf_counter()
    rows = sweep(args.radii, args.sigmas, args.density_ratios, args.resolutions, args.out,
                 max_steps=args.steps, progress=not args.quiet)
    _report_study(args, info, start, rows, table, figure)
    return 0


def _report_study(args, info, start, rows, table, figure, targets_met=None):
    """Print a study's table and write its --json record (the command as run, runtime,
    seconds since ``start``, whether ``targets_met(rows)`` when given, and the rows),
    --table text and --figure; returns targets_met(rows) (None without it)."""
    text = table(rows)
    print(text)
    met = None if targets_met is None else targets_met(rows)
    extra = {} if targets_met is None else {"targets_met": met}
    _write_record(args, info, start, rows, text, **extra)
    if args.figure is not None:
        figure(rows, args.figure)
    return met


def _write_record(args, info, start, rows, text, **extra):
    """A study's --json record (the command as run, runtime, seconds since ``start``,
    ``extra`` and the rows) and its --table ``text``, where asked for."""
    record = {"command": "fpm-taichi " + " ".join(sys.argv[1:]), "arch": info.arch,
              "precision": info.precision, "seconds": time.perf_counter() - start,
              **extra, "rows": rows}
    for path, content in ((args.json, json.dumps(record, indent=2) + "\n"),
                          (args.table, text + "\n")):
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(content)


def rt_growth_command(args):
    from ..studies.rt_study import figure, table, targets_met, validate

    numerics = _numerics(args.set)
    info = _init(args)
    start = time.perf_counter()
    rows = validate(args.resolutions, args.out, sides=args.sides, numerics=numerics,
                    progress=not args.quiet)
    met = _report_study(args, info, start, rows, table, figure, targets_met)
    if not met:
        print("rt-growth: a check at the finest resolution failed (see the table)",
              file=sys.stderr)
    return 0 if met else 1


def run_rising_bubble_command(args):
    from ..studies.bubble_study import run_bubble

    numerics = _numerics(args.set)
    dx = _preset_dx(args, "rising-bubble", 1.0)
    resume = _run_dir(args)
    _init(args)
    s = run_bubble(dx, args.out, t_end=args.t_end, max_steps=args.steps,
                   frame_every=args.frame_every, progress=not args.quiet,
                   numerics=numerics, resume=resume,
                   rho_liquid=args.rho_liquid, rho_bubble=args.rho_bubble,
                   mu_liquid=args.mu_liquid, mu_bubble=args.mu_bubble, sigma=args.sigma,
                   gravity=args.gravity, radius=args.radius)
    _render_if_asked(args)
    errors = s.get("errors", {})

    def err(q):
        return f" ({100 * errors[q]:+.1f} %)" if q in errors else ""

    print(f"{s['steps']} steps to t = {s['t']:.6g} in {s['seconds']:.1f} s; y_c "
          f"{s['y_c_end']:.4f}{err('y_c_end')}, max V_c {s['max_rise_velocity']:.4f} at "
          f"t = {s['t_max_rise_velocity']:.3f}{err('max_rise_velocity')}, min "
          f"circularity {s['min_circularity']:.4f} at t = {s['t_min_circularity']:.3f}"
          f"{err('min_circularity')}, area change {100 * s['area_change']:.2f} %"
          + (" (errors against the benchmark over the same time)" if errors else "")
          + f"; wrote {args.out / 'series.csv'} and summary.json")
    return 0


def rising_bubble_command(args):
    from ..studies.bubble_study import figure, table, targets_met, validate

    numerics = _numerics(args.set)
    info = _init(args)
    start = time.perf_counter()
    rows = validate(args.resolutions, args.out, numerics=numerics,
                    progress=not args.quiet)
    met = _report_study(args, info, start, rows, table, figure, targets_met)
    if not met:
        print("rising-bubble: a target at the finest resolution failed or it has none "
              "(see the table)", file=sys.stderr)
    return 0 if met else 1


def curvature_command(args):
    from ..studies.curvature_study import (TARGET_RESOLUTION, check_resolutions, figure,
                                           study, table, targets_met)

    resolutions = check_resolutions(args.resolutions)
    info = _init(args)
    start = time.perf_counter()
    rows = study(resolutions, progress=not args.quiet, numerics=_numerics(args.set))
    met = _report_study(args, info, start, rows, table, figure, targets_met)
    if met is None:
        print(f"curvature: R/dx = {TARGET_RESOLUTION} is not among the resolutions, so "
              f"the target was not checked", file=sys.stderr)
    elif not met:
        print(f"curvature: the target (modes 2 to 4 within 2 % at R/dx = "
              f"{TARGET_RESOLUTION}, not worse when finer) is not met (see the table)",
              file=sys.stderr)
    return 1 if met is False else 0


def channel_command(args):
    from ..studies.channel_study import figure, table, targets_met, validate

    numerics = _numerics(args.set)
    info = _init(args)
    start = time.perf_counter()
    rows = validate(args.resolutions, numerics=numerics, progress=not args.quiet)
    met = _report_study(args, info, start, rows, table, figure, targets_met)
    if not met:
        print("channel: the error of u exceeds 1 % at the finest resolution (see the "
              "table)", file=sys.stderr)
    return 0 if met else 1


def oscillating_drop_command(args):
    from ..studies.oscillation_study import TARGET, figure, table, targets_met, validate

    numerics = _numerics(args.set)
    info = _init(args)
    start = time.perf_counter()
    rows = validate(args.resolutions, args.density_ratios, viscosity=args.viscosity,
                    numerics=numerics, progress=not args.quiet)
    met = _report_study(args, info, start, rows, table, figure, targets_met)
    if not met:
        print(f"oscillating-drop: the frequency is more than {100 * TARGET:g} % off at the "
              f"finest resolution (see the table)", file=sys.stderr)
    return 0 if met else 1


def stress_command(args):
    from ..studies.stress import REDUCED, STEPS, SCENES, matrix, run_matrix, table

    scenes = None
    if args.scenes is not None:
        scenes = [s.strip() for s in args.scenes.split(",") if s.strip()]
        unknown = [s for s in scenes if s not in SCENES]
        if unknown or not scenes:
            raise ValueError(f"--scenes takes names from {', '.join(SCENES)}; got "
                             f"{args.scenes!r}")
    if args.reduced and scenes is not None:
        raise ValueError("--reduced is a fixed set of cases: leave out --scenes")
    cases = list(REDUCED) if args.reduced else matrix(scenes)
    if args.case:
        known = {c.label: c for c in cases}
        unknown = [label for label in args.case if label not in known]
        if unknown:
            raise ValueError(f"--case {unknown[0]!r} is not a case of the "
                             f"{'reduced ' if args.reduced else ''}matrix"
                             f"{' of ' + ', '.join(scenes) if scenes else ''}; its labels "
                             f"are printed as the cases run, e.g. {cases[0].label!r}")
        cases = [known[label] for label in dict.fromkeys(args.case)]
    if args.frames is not None:  # refuse before the first case runs, not after
        from ..flow.restart import prepare_run_dir

        for case in cases:
            prepare_run_dir(args.frames / case.slug, overwrite=args.overwrite)
    elif args.overwrite:
        raise ValueError("--overwrite replaces the runs of --frames DIR: give --frames")
    numerics = _numerics(args.set)
    info = _init(args)
    start = time.perf_counter()

    def write(rows):  # the cases run so far, rewritten after each
        _write_record(args, info, start, rows, table(rows), cases=len(cases))

    rows = run_matrix(cases, args.steps or STEPS, progress=not args.quiet, on_row=write,
                      numerics=numerics, frames=args.frames)
    print(table(rows))
    crashed = [r["label"] for r in rows if r["outcome"] == "crashed"]
    if crashed:
        print(f"stress: {len(crashed)} case(s) crashed: {'; '.join(crashed)}",
              file=sys.stderr)
    return 1 if crashed else 0


HANDLERS = {("run", "laplace"): run_laplace_command, ("run", "scene"): run_scene_command,
            ("run", "rayleigh-taylor"): run_rayleigh_taylor_command,
            ("run", "lid-driven-cavity"): run_cavity_command,
            ("render", None): render_command, ("export", None): export_command,
            ("energy", None): energy_command,
            ("validate", "laplace-sweep"): laplace_sweep_command,
            ("validate", "rt-growth"): rt_growth_command,
            ("validate", "curvature"): curvature_command,
            ("run", "rising-bubble"): run_rising_bubble_command,
            ("validate", "rising-bubble"): rising_bubble_command,
            ("validate", "channel"): channel_command,
            ("validate", "oscillating-drop"): oscillating_drop_command,
            ("stress", None): stress_command}
