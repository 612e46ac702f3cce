"""fpm-taichi: the finite pointset method for two-phase flow, on Taichi.

The package is built in layers; each imports only from the layers above it in this
list (``tests/test_layers.py`` checks it):

- :mod:`fpm_taichi.engine`: the runtime, particle fields, neighbour search, the
  weighted least-squares core, derivative operators, Krylov and FPM elliptic solvers;
- :mod:`fpm_taichi.io`: frames and diagnostics files, PNG rendering, plots, VTK;
- :mod:`fpm_taichi.flow`: scenes and their shapes, the time step of the two-phase
  projection scheme and its stages, running a scene, restarting from a frame;
- :mod:`fpm_taichi.studies`: exact and linear theory, scene presets, the validations;
- :mod:`fpm_taichi.bench`: kernel, stage and step benchmarks;
- :mod:`fpm_taichi.cli`: the ``fpm-taichi`` command.

The method as implemented, stage by stage, is written out in ``docs/method.md``.
The names a user needs are importable from here (``fpm.Scene``, ``fpm.run_scene``, ...).
Importing the package starts no Taichi runtime: call :func:`init` first (or let the
first object you build start the default one, CPU and float64).

>>> import fpm_taichi as fpm
>>> fpm.init(arch="cpu", precision="f64")          # doctest: +SKIP
>>> state = fpm.ParticleState(capacity=10_000)     # doctest: +SKIP
"""

from .engine.runtime import RuntimeNotAvailable, cuda_available, current, init

__version__ = "0.33.0"

_LAZY = {
    # the engine: particles, neighbours, least-squares operators, solvers
    "Box": "engine.domain",
    "ParticleState": "engine.state",
    "FLUID": "engine.state",
    "WALL": "engine.state",
    "NeighborList": "engine.neighbors",
    "DerivativeOperators": "engine.operators",
    "EllipticSolver": "engine.elliptic",
    "INTERIOR": "engine.elliptic",
    "DIRICHLET": "engine.elliptic",
    "NEUMANN": "engine.elliptic",
    "KrylovSolver": "engine.krylov",
    "SolveInfo": "engine.krylov",
    "jittered_box": "engine.clouds",
    # the flow solver: scenes, their shapes, running them
    "Scene": "flow.scene",
    "Phase": "flow.scene",
    "Numerics": "flow.scene",
    "scene_from_toml": "flow.scene",
    "scene_from_dict": "flow.scene",
    "Circle": "flow.shapes",
    "Rectangle": "flow.shapes",
    "HalfPlane": "flow.shapes",
    "Union": "flow.shapes",
    "Function": "flow.shapes",
    "Stepper": "flow.projection",
    "run_scene": "flow.simulation",
    "SimulationUnstable": "flow.simulation",
    # output
    "render_run": "io.render",
    "write_vtk": "io.vtk_output",
}

__all__ = ["init", "current", "cuda_available", "RuntimeNotAvailable", *_LAZY]


def __getattr__(name):
    """Import the Taichi-backed parts on first use (``import taichi`` is not free)."""
    if name in _LAZY:
        from importlib import import_module

        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'fpm_taichi' has no attribute {name!r}")
