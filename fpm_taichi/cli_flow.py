"""Command line for flows: ``run laplace``, ``run rayleigh-taylor``, ``run scene
FILE.toml``, ``render DIR``, ``validate laplace-sweep`` and ``validate rt-growth``
(registered by
:mod:`fpm_taichi.cli`)."""

import json
import sys
import time
from pathlib import Path

from .cli_args import divisions_list, number_list, positive_float, positive_int, \
    runtime_options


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
                         help="initial particle spacing (default R/12)")
    laplace.add_argument("--t-end", type=positive_float, default=None,
                         help="end time (default: max(2 viscous, 20 capillary times))")
    laplace.add_argument("--steps", type=positive_int, default=None,
                         help="stop after this many steps (default: run to --t-end)")
    laplace.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                         help="a Numerics choice, e.g. --set curvature_passes=8 "
                              "(repeatable; see docs/scenes.md)")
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
                    help="particle spacing (default wavelength / 64)")
    rt.add_argument("--t-end", type=positive_float, default=1.0)
    rt.add_argument("--steps", type=positive_int, default=None)
    _output_options(rt, default_out="out/rayleigh_taylor")
    runtime_options(rt)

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
    runtime_options(sweep)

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
    _study_outputs(growth, "the amplitude figure")
    growth.add_argument("--quiet", action="store_true", help="no progress lines")
    runtime_options(growth)


def _study_outputs(parser, figure):
    """--json, --table and --figure of a validation study."""
    parser.add_argument("--json", type=Path, default=None, metavar="FILE",
                        help="write every run's numbers here")
    parser.add_argument("--table", type=Path, default=None, metavar="FILE",
                        help="write the Markdown table here")
    parser.add_argument("--figure", type=Path, default=None, metavar="FILE",
                        help=f"write {figure} (PNG) here")


def _output_options(parser, default_out):
    parser.add_argument("--out", type=Path, default=default_out, required=default_out is None,
                        metavar="DIR", help="output directory"
                        + (f" (default {default_out})" if default_out else ""))
    parser.add_argument("--frame-every", type=positive_int, default=100,
                        help="write a frame every this many steps (default 100)")
    parser.add_argument("--png", choices=("none", "phase", "pressure", "speed"),
                        default="phase", help="render the frames to PNG at the end, "
                                              "coloured by this (default phase)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


def _init(args):
    from . import runtime

    return runtime.init(args.arch, args.precision, threads=args.threads)


def _render_if_asked(args):
    if args.png != "none":
        from .render import render_run

        paths = render_run(args.out, args.png)
        print(f"wrote {len(paths)} PNG frames to {args.out / 'png'}", file=sys.stderr)


def _numerics(settings):
    from dataclasses import fields

    from .scene import Numerics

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
        else:
            try:
                values[name] = int(text) if isinstance(default, int) else float(text)
            except ValueError:
                raise ValueError(f"--set {name} takes a number; got {text!r}") from None
    return Numerics(**values)


def run_laplace_command(args):
    from .laplace_study import run_laplace

    numerics = _numerics(args.set)
    _init(args)
    summary = run_laplace(args.radius, args.sigma, args.density_ratio, args.dx, args.out,
                          viscosity=args.viscosity, t_end=args.t_end,
                          max_steps=args.steps, frame_every=args.frame_every,
                          numerics=numerics, progress=not args.quiet)
    _render_if_asked(args)
    print(f"pressure jump {summary['jump']:.6g} (exact {summary['exact']:.6g}, error "
          f"{100 * summary['relative_error']:+.2f} %), max|u| {summary['max_speed']:.3g}, "
          f"Ca {summary['capillary_number']:.2e}, area change "
          f"{100 * summary['area_change']:.2f} %; wrote {args.out / 'summary.json'}")
    return 0


def run_scene_command(args):
    from .scene import scene_from_toml
    from .simulation import run_scene

    try:
        scene = scene_from_toml(args.file)
    except FileNotFoundError:
        raise ValueError(f"scene file {args.file} does not exist")
    _init(args)
    result = run_scene(scene, args.out, frame_every=args.frame_every,
                       max_steps=args.steps, progress=not args.quiet)
    _render_if_asked(args)
    print(f"{result.steps} steps to t = {result.stepper.t:.6g} in {result.seconds:.1f} s; "
          f"frames and diagnostics.csv in {args.out}")
    return 0


def run_rayleigh_taylor_command(args):
    from .scenes.rayleigh_taylor import linear_growth_rate, rayleigh_taylor_scene
    from .simulation import run_scene

    scene = rayleigh_taylor_scene(
        wavelength=args.wavelength, rho_heavy=args.rho_heavy, rho_light=args.rho_light,
        reynolds=args.reynolds, gravity=args.gravity, sigma=args.sigma,
        amplitude=args.amplitude, sides=args.sides, dx=args.dx, t_end=args.t_end)
    _init(args)
    result = run_scene(scene, args.out, frame_every=args.frame_every,
                       max_steps=args.steps, progress=not args.quiet)
    _render_if_asked(args)
    print(f"{result.steps} steps to t = {result.stepper.t:.6g} in {result.seconds:.1f} s "
          f"(linear theory: growth rate {linear_growth_rate(scene, args.wavelength):.4g} "
          f"1/s); frames and diagnostics.csv in {args.out}")
    return 0


def render_command(args):
    from .render import render_run

    paths = render_run(args.dir, args.color, args.width)
    print(f"wrote {len(paths)} images to {args.dir / 'png'}")
    return 0


def laplace_sweep_command(args):
    from .laplace_study import figure, sweep, table

    info = _init(args)
    start = time.perf_counter()
    rows = sweep(args.radii, args.sigmas, args.density_ratios, args.resolutions, args.out,
                 max_steps=args.steps)
    text = table(rows)
    print(text)
    record = {"command": "fpm-taichi " + " ".join(sys.argv[1:]), "arch": info.arch,
              "precision": info.precision, "seconds": time.perf_counter() - start,
              "rows": rows}
    _write_study(args, record, text, figure, rows)
    return 0


def _write_study(args, record, text, figure, rows):
    """The --json record, the --table text and the --figure of a validation study."""
    for path, content in ((args.json, json.dumps(record, indent=2) + "\n"),
                          (args.table, text + "\n")):
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(content)
    if args.figure is not None:
        figure(rows, args.figure)


def rt_growth_command(args):
    from .rt_study import figure, table, targets_met, validate

    info = _init(args)
    start = time.perf_counter()
    rows = validate(args.resolutions, args.out, sides=args.sides, progress=not args.quiet)
    text = table(rows)
    print(text)
    met = targets_met(rows)
    record = {"command": "fpm-taichi " + " ".join(sys.argv[1:]), "arch": info.arch,
              "precision": info.precision, "seconds": time.perf_counter() - start,
              "targets_met": met, "rows": rows}
    _write_study(args, record, text, figure, rows)
    if not met:
        print("rt-growth: a check at the finest resolution failed (see the table)",
              file=sys.stderr)
    return 0 if met else 1


HANDLERS = {("run", "laplace"): run_laplace_command, ("run", "scene"): run_scene_command,
            ("run", "rayleigh-taylor"): run_rayleigh_taylor_command,
            ("render", None): render_command,
            ("validate", "laplace-sweep"): laplace_sweep_command,
            ("validate", "rt-growth"): rt_growth_command}
