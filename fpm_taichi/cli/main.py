"""Command line: ``fpm-taichi verify poisson``, ``bench kernels|stages|step``, and the
flow commands of :mod:`fpm_taichi.cli.flow` (``run laplace``, ``run scene``, ``render``,
``export``, ``validate laplace-sweep``, ...).

Every command takes ``--arch cpu|cuda|gpu|auto`` and ``--precision f32|f64``.  Bad
arguments and impossible requests (no CUDA device, a parameter out of range) end with a
one-line message and exit status 2, never a traceback.
"""

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

from .. import __version__
from ..bench.accuracy_bench import SCENES as ACCURACY_SCENES
from ..engine.runtime import RuntimeNotAvailable
from . import flow
from .args import divisions_list, positive_float, positive_int, runtime_options, size_list


class CommandError(Exception):
    """An error to report to the user as one line."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fpm-taichi",
        description="Finite pointset method for two-phase flow with surface tension.")
    parser.add_argument("--version", action="version", version=f"fpm-taichi {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    verify = commands.add_parser("verify", help="convergence studies with exact solutions")
    verify_kinds = verify.add_subparsers(dest="kind", required=True, metavar="KIND")
    poisson = verify_kinds.add_parser(
        "poisson", help="manufactured elliptic problems on jittered clouds",
        description="Solve four manufactured problems (dirichlet, mixed, variable, "
                    "neumann) at LEVELS resolutions doubling the points per side, and "
                    "write errors, iterations and fitted orders.")
    poisson.add_argument("--levels", type=positive_int, default=4,
                         help="number of resolutions, >= 2 (default 4)")
    poisson.add_argument("--base", type=positive_int, default=16,
                         help="points per side at the coarsest level (default 16)")
    poisson.add_argument("--h-factor", type=positive_float, default=3.0,
                         help="smoothing length h / dx, in [2, 5] (default 3)")
    poisson.add_argument("--pde-weight", type=positive_float, default=1.0,
                         help="weight of the PDE and Neumann rows (default 1)")
    poisson.add_argument("--jitter", type=float, default=0.3,
                         help="lattice jitter in spacings, in [0, 0.5) (default 0.3)")
    poisson.add_argument("--seed", type=int, default=0, help="jitter seed (default 0)")
    poisson.add_argument("--method", choices=("bicgstab", "cg"), default="bicgstab",
                         help="Krylov method (default bicgstab; cg is for symmetric "
                              "operators and is expected to fail here)")
    poisson.add_argument("--rtol", type=positive_float, default=1e-12,
                         help="relative residual tolerance (default 1e-12)")
    poisson.add_argument("--problems", default=None,
                         help="comma-separated subset (default: all four)")
    poisson.add_argument("--json", type=Path, default=None, metavar="FILE",
                         help="write the results as JSON")
    runtime_options(poisson)

    bench = commands.add_parser("bench", help="benchmarks")
    bench_kinds = bench.add_subparsers(dest="kind", required=True, metavar="KIND")
    kernels = bench_kinds.add_parser(
        "kernels", help="time neighbour build, stencils, matvec and Krylov solve",
        description="Time the engine's kernels for each size and precision, with the "
                    "copy bandwidth and SciPy's solvers on the same system.")
    kernels.add_argument("--sizes", type=size_list,
                         default=[10_000 * 2**k for k in range(7)],
                         help="comma-separated particle counts (default 10k doubling to "
                              "640k)")
    kernels.add_argument("--repeats", type=positive_int, default=5,
                         help="timed repetitions per kernel, median reported (default 5)")
    kernels.add_argument("--h-factor", type=positive_float, default=3.0,
                         help="h / dx (default 3)")
    kernels.add_argument("--rtol", type=positive_float, default=1e-8,
                         help="Krylov tolerance (default 1e-8)")
    kernels.add_argument("--maxiter", type=positive_int, default=None,
                         help="BiCGSTAB iteration cap (default max(500, 10 sqrt(N)))")
    kernels.add_argument("--scipy-direct-max", type=positive_int, default=None,
                         help="skip scipy spsolve above this many particles")
    kernels.add_argument("--json", type=Path, default=None, metavar="FILE",
                         help="write the results as JSON")
    runtime_options(kernels, precision_default=None,
                     precision_help="run only this precision (default: f32 and f64)")
    stages = bench_kinds.add_parser(
        "stages", help="time per step of the composed stepper against the general path",
        description="Step three scenes with the stages they need and with every stage, "
                    "and report the time per step of each (docs/benchmarks.md).")
    stages.add_argument("--dx", type=positive_float, default=1 / 48,
                        help="particle spacing in the unit box (default 1/48)")
    stages.add_argument("--steps", type=positive_int, default=20,
                        help="timed steps per case (default 20)")
    stages.add_argument("--json", type=Path, default=None, metavar="FILE")
    runtime_options(stages)
    step = bench_kinds.add_parser(
        "step", help="time per step and per particle-step against the particle count",
        description="Step a scene at several resolutions and report ms/step, "
                    "microseconds per particle-step, the stages' shares and the solve "
                    "iterations (docs/benchmarks.md).")
    step.add_argument("--scene", choices=("laplace", "rayleigh-taylor"), default="laplace",
                      help="laplace: static drop, size = particles per radius; "
                           "rayleigh-taylor: size = particles per wavelength "
                           "(default laplace)")
    step.add_argument("--sizes", type=divisions_list, default=[12, 24, 48],
                      help="comma-separated resolutions (default 12,24,48)")
    step.add_argument("--steps", type=positive_int, default=10,
                      help="timed steps per size (default 10: one full measurement of "
                           "the diagnostics among them)")
    step.add_argument("--warmup", type=positive_int, default=2,
                      help="untimed steps first (default 2)")
    step.add_argument("--repeat", type=positive_int, default=1,
                      help="blocks of --steps timed steps per size: the table gives the "
                           "fastest block and the median block's ms/step (default 1)")
    step.add_argument("--preconditioner", choices=("auto", "jacobi", "multigrid"),
                      default="auto",
                      help="the pressure solve's preconditioner (Numerics."
                           "pressure_preconditioner; default auto)")
    step.add_argument("--serial-below", type=int, default=None, metavar="N",
                      help="run the Krylov iterations serially below N unknowns on the "
                           "CPU (default 40000; 0: always parallel)")
    _report_options(step)
    runtime_options(step)
    accuracy = bench_kinds.add_parser(
        "accuracy", help="run time against error: a sweep of resolution and numerics",
        description="Run a scene's sweep over resolution and the numerics that trade "
                    "time for accuracy, and report each point's wall time, "
                    "particle-steps per second and error, with the Pareto front "
                    "(docs/benchmarks.md).")
    accuracy.add_argument("--scene", choices=ACCURACY_SCENES, required=True,
                          help="poisson: L2 error of a manufactured solution; laplace: "
                               "pressure-jump error; rayleigh-taylor: growth-rate error; "
                               "rising-bubble: the benchmark quantities' largest error")
    accuracy.add_argument("--quick", action="store_true",
                          help="two small points only (checks the machinery, not the "
                               "numbers)")
    _report_options(accuracy)
    runtime_options(accuracy)
    flow.add_commands(commands)
    return parser


def _report_options(parser):
    """--json, --table and --figure of a benchmark (written by :func:`_report`)."""
    parser.add_argument("--json", type=Path, default=None, metavar="FILE")
    parser.add_argument("--table", type=Path, default=None, metavar="FILE",
                        help="write the Markdown table here")
    parser.add_argument("--figure", type=Path, default=None, metavar="FILE",
                        help="write the log-log figure (PNG) here")


def _write_json(path, data):
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=2))
    except OSError as exc:
        raise CommandError(f"cannot write --json {path}: {exc.strerror}")
    print(f"wrote {path}", file=sys.stderr)


def _progress(message):
    print(message, file=sys.stderr, flush=True)


def _verify_poisson(args):
    from ..engine import runtime
    from ..studies.verify import PROBLEMS, format_summary, run_poisson_verification

    problems = None
    if args.problems:
        problems = [p.strip() for p in args.problems.split(",") if p.strip()]
        unknown = [p for p in problems if p not in PROBLEMS]
        if unknown:
            raise CommandError(f"--problems: unknown {', '.join(unknown)}; choose from "
                               f"{', '.join(PROBLEMS)}")
    if args.levels < 2:
        raise CommandError("--levels must be at least 2 (an order needs two resolutions)")
    if not 0 <= args.jitter < 0.5:
        raise CommandError(f"--jitter must be in [0, 0.5); got {args.jitter}")
    info = runtime.init(args.arch, args.precision, threads=args.threads)
    start = time.perf_counter()
    result = run_poisson_verification(
        levels=args.levels, base=args.base, h_factor=args.h_factor, jitter=args.jitter,
        seed=args.seed, pde_weight=args.pde_weight, method=args.method, rtol=args.rtol,
        problems=problems, progress=_progress)
    result.update(arch=info.arch, precision=info.precision, threads=info.threads,
                  version=__version__, seconds=time.perf_counter() - start,
                  command="fpm-taichi " + " ".join(sys.argv[1:]))
    print(format_summary(result))
    _write_json(args.json, result)
    return 0


def _bench_kernels(args):
    from ..bench.kernel_bench import format_table, kernel_benchmark

    precisions = (args.precision,) if args.precision else ("f32", "f64")
    result = kernel_benchmark(
        args.sizes, precisions=precisions, arch=args.arch, h_factor=args.h_factor,
        repeats=args.repeats, rtol=args.rtol, scipy_direct_max=args.scipy_direct_max,
        threads=args.threads, progress=_progress, maxiter=args.maxiter)
    result["command"] = "fpm-taichi " + " ".join(sys.argv[1:])
    print(format_table(result))
    _write_json(args.json, result)
    return 0


def _bench_stages(args):
    from ..bench.stage_bench import format_stage_table, stage_benchmark
    from ..engine import runtime

    info = runtime.init(args.arch, args.precision, threads=args.threads)
    result = stage_benchmark(dx=args.dx, steps=args.steps)
    result.update(command="fpm-taichi " + " ".join(sys.argv[1:]), arch=info.arch,
                  precision=info.precision)
    print(format_stage_table(result))
    _write_json(args.json, result)
    return 0


def _bench_step(args):
    from ..bench.step_bench import format_step_table, step_benchmark, step_figure
    from ..engine import runtime
    from ..engine.krylov import set_serial_below

    set_serial_below(args.serial_below)
    info = runtime.init(args.arch, args.precision, threads=args.threads)
    result = step_benchmark(args.scene, args.sizes, steps=args.steps, warmup=args.warmup,
                            preconditioner=args.preconditioner, progress=_progress,
                            repeat=args.repeat)
    result.update(command="fpm-taichi " + " ".join(sys.argv[1:]), arch=info.arch,
                  precision=info.precision, version=__version__)
    _report(args, result, format_step_table(result), step_figure)
    return 0


def _bench_accuracy(args):
    from ..bench.accuracy_bench import accuracy_benchmark, accuracy_figure, \
        format_accuracy_table
    from ..engine import runtime

    info = runtime.init(args.arch, args.precision, threads=args.threads)
    result = accuracy_benchmark(args.scene, quick=args.quick, progress=_progress)
    result.update(command="fpm-taichi " + " ".join(sys.argv[1:]), arch=info.arch,
                  version=__version__)
    _report(args, result, format_accuracy_table(result), accuracy_figure)
    return 0


def _report(args, result, table: str, figure):
    """Print a benchmark's table; write --json, --table and --figure (drawn by
    ``figure(result, path)``) where asked."""
    print(table)
    _write_json(args.json, result)
    if args.table:
        args.table.parent.mkdir(parents=True, exist_ok=True)
        args.table.write_text(table + "\n")
    if args.figure:
        print(f"wrote {figure(result, args.figure)}", file=sys.stderr)


HANDLERS = {("verify", "poisson"): _verify_poisson, ("bench", "kernels"): _bench_kernels,
            ("bench", "stages"): _bench_stages, ("bench", "step"): _bench_step,
            ("bench", "accuracy"): _bench_accuracy, **flow.HANDLERS}


def resume_command(argv: list[str], out) -> str:
    """The command line that continues an interrupted run: ``argv`` without its
    --out, --resume, --branch and --overwrite, with ``--resume out`` (a branch goes on
    from the frames it wrote, which carry its numerics)."""
    kept, skip = [], False
    for arg in argv:
        if skip:
            skip = False
        elif arg in ("--out", "--resume", "--branch"):
            skip = True
        elif arg != "--overwrite" and not arg.startswith(("--out=", "--resume=",
                                                          "--branch=")):
            kept.append(arg)
    return " ".join(["fpm-taichi", *map(shlex.quote, kept), "--resume",
                     shlex.quote(str(out))])


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    from ..engine.lsq import IllConditionedStencil
    from ..engine.neighbors import NonFinitePosition
    from ..flow.simulation import RunInterrupted, SimulationUnstable

    try:
        return HANDLERS[(args.command, args.kind)](args)
    except RunInterrupted as exc:
        print(f"fpm-taichi: {exc}", file=sys.stderr)
        if getattr(args, "out", None) is not None:
            print(f"to continue: {resume_command(argv, args.out)}", file=sys.stderr)
        return 130
    except (CommandError, RuntimeNotAvailable, ValueError, IllConditionedStencil,
            NonFinitePosition, SimulationUnstable, FileNotFoundError) as exc:
        print(f"fpm-taichi: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("fpm-taichi: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
