"""The one place where the Taichi runtime is started.

``init(arch, precision)`` chooses the backend and the floating-point precision of every
field and kernel that the package creates afterwards.  Importing :mod:`fpm_taichi` starts
nothing; the first call to :func:`init` (or :func:`ensure_initialized`) does.

Choices made here, and why:

* ``fast_math`` is off: with it on, ``x != x`` is folded to ``False`` and NaN checks
  silently pass (see ``shared/reference/taichi_notes.md``).
* float64 is the default precision.  The FPM pressure operator has coefficients of
  order 1/h^2, and its Krylov solve stalls in float32 at fine resolution
  (``docs/precision.md`` has the measurements).
* ``arch="cuda"`` where no CUDA device exists is an error, not a silent CPU run;
  ``arch="auto"`` (and its alias ``"gpu"``) tries CUDA and falls back to the CPU with a
  message.  ``ti.gpu`` itself is never passed to Taichi: its OpenGL probe crashes on
  headless machines.
* The offline kernel cache is pinned to one directory (``FPM_TAICHI_CACHE`` or
  ``~/.cache/fpm_taichi/kernels``) so that kernels compile once per machine.
* ``FPM_TAICHI_OPTIMIZE=0`` turns Taichi's ``advanced_optimization`` off (default 1:
  on).  Measured on the 2-core VM: a drop's Stepper compiles and takes 3 steps in 3.1 s
  instead of 7.3 s, and then steps 14 % slower; x, v and p after 15 steps of three
  scenes (a ratio-1000 drop, a jittered bubble, Rayleigh-Taylor at ratio 100) are
  bitwise the same.  Short runs, such as the test suite (``tests/conftest.py``), gain;
  long runs do not.
* Taichi's LLVM backends (CPU and CUDA) hold at most ``MAX_FIELD_TREES`` = 512 live
  SNode trees (groups of fields; a new Stepper takes about 12, one that takes the fields
  of one that is gone, :mod:`.field_pool`, none) and free none of them until the
  runtime restarts.  Past that limit the runtime's memory is overwritten and a later
  kernel launch crashes, or computes wrong numbers (taichi-dev/taichi#4033; seen here
  as a segmentation fault late in the test suite).  :func:`check_room`
  turns that into a clear error before a new object allocates its fields, and
  :func:`make_room` restarts the runtime, with the same settings, for a caller that
  holds no fields of its own any more (a sweep between its runs, the test suite between
  its modules).
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

ARCHES = ("cpu", "cuda", "gpu", "auto")
PRECISIONS = ("f32", "f64")
MAX_FIELD_TREES = 512  # Taichi's kMaxNumSnodeTreesLlvm (module doc)


class RuntimeNotAvailable(RuntimeError):
    """The requested backend cannot be started on this machine."""


@dataclass(frozen=True)
class RuntimeInfo:
    """What :func:`init` started: the backend actually used and the precision."""

    arch: str  # "cpu" or "cuda"
    precision: str  # "f32" or "f64"
    threads: int | None  # CPU thread count (None on CUDA)
    requested_arch: str
    cache_dir: str | None = None  # as passed to init (None: default_cache_dir())


_current: RuntimeInfo | None = None
_started_with: tuple | None = None  # the settings of the running runtime's init
_NO_CUDA = ("arch='cuda' was requested but no usable CUDA device/driver was found; "
            "use arch='cpu', or arch='auto' to fall back to the CPU automatically")


def default_cache_dir() -> str:
    """Directory of Taichi's offline kernel cache (``FPM_TAICHI_CACHE`` overrides)."""
    return os.environ.get(
        "FPM_TAICHI_CACHE",
        os.path.join(os.path.expanduser("~"), ".cache", "fpm_taichi", "kernels"),
    )


def optimize_kernels() -> bool:
    """Whether Taichi's advanced optimization is on: ``FPM_TAICHI_OPTIMIZE``, "1"
    (default) or "0" (module doc)."""
    value = os.environ.get("FPM_TAICHI_OPTIMIZE", "1")
    if value not in ("0", "1"):
        raise ValueError(f"FPM_TAICHI_OPTIMIZE must be 0 or 1; got {value!r}")
    return value == "1"


def _validate(arch: str, precision: str, threads: int | None) -> None:
    if arch not in ARCHES:
        raise ValueError(f"arch must be one of {', '.join(ARCHES)}; got {arch!r}")
    if precision not in PRECISIONS:
        raise ValueError(
            f"precision must be one of {', '.join(PRECISIONS)}; got {precision!r}"
        )
    if threads is not None and (not isinstance(threads, int) or threads < 1):
        raise ValueError(f"threads must be a positive integer or None; got {threads!r}")


def init(
    arch: str = "cpu",
    precision: str = "f64",
    *,
    threads: int | None = None,
    cache_dir: str | None = None,
    quiet: bool = False,
    kernel_profiler: bool = False,
) -> RuntimeInfo:
    """Start (or restart) the Taichi runtime.

    Parameters
    ----------
    arch : "cpu" | "cuda" | "gpu" | "auto"
        ``cuda`` requires a CUDA device and raises :class:`RuntimeNotAvailable`
        otherwise.  ``auto`` and ``gpu`` use CUDA when present and fall back to the CPU,
        saying so on stderr.
    precision : "f32" | "f64"
        Floating-point type of every field and kernel created afterwards.
    threads : int, optional
        Number of CPU threads (default: all cores).  Results are bitwise reproducible
        for a fixed thread count; the package's reductions are blocked in a fixed order,
        so in practice they do not depend on the count either.
    cache_dir : str, optional
        Offline kernel cache location (default :func:`default_cache_dir`).
    quiet : bool
        Suppress the fallback message of ``auto``.
    kernel_profiler : bool
        Time every kernel launch (Taichi's kernel profiler, ``ti.profiler``); it
        synchronises after each kernel, so steps take longer.

    A call with the settings of the running runtime (those of its own init, and the
    same ``FPM_TAICHI_OPTIMIZE``) keeps it, with its fields and compiled kernels: a
    command run in a process that runs another (the CLI's ``main`` in the tests) loses
    nothing.  Other settings restart it, which invalidates every field created before:
    build new objects afterwards.
    """
    _validate(arch, precision, threads)
    settings = (arch, precision, threads, cache_dir, optimize_kernels(),
                bool(kernel_profiler))
    if _current is not None and settings == _started_with:
        return _current
    return _start(settings, quiet)


def _start(settings: tuple, quiet: bool) -> RuntimeInfo:
    """Start the runtime with ``settings`` (those of :func:`init`), ending a running one."""
    global _current, _started_with
    arch, precision, threads, cache_dir, optimize, profiler = settings
    if arch == "cuda" and not cuda_available():  # refuse before touching a running runtime
        raise RuntimeNotAvailable(_NO_CUDA)
    import taichi as ti

    from . import field_pool

    field_pool.clear()  # the fields of the runtime that ends are invalid
    want_cuda = arch in ("cuda", "gpu", "auto")
    kwargs = dict(
        default_fp=ti.f64 if precision == "f64" else ti.f32,
        default_ip=ti.i32,
        fast_math=False,
        advanced_optimization=optimize,
        offline_cache=True,
        offline_cache_file_path=cache_dir or default_cache_dir(),
        log_level=ti.ERROR,
        kernel_profiler=profiler,
    )
    if threads is not None:
        kwargs["cpu_max_num_threads"] = threads
    ti.init(arch=[ti.cuda, ti.cpu] if want_cuda else ti.cpu, **kwargs)
    got = "cuda" if ti.lang.impl.current_cfg().arch == ti.cuda else "cpu"
    if arch == "cuda" and got != "cuda":
        _current = None
        ti.reset()
        raise RuntimeNotAvailable(_NO_CUDA)
    if want_cuda and got == "cpu" and not quiet:
        print(f"fpm-taichi: arch={arch!r}: no CUDA device found, running on the CPU",
              file=sys.stderr)
    cpu_threads = ti.lang.impl.current_cfg().cpu_max_num_threads if got == "cpu" else None
    _current = RuntimeInfo(arch=got, precision=precision, threads=cpu_threads,
                           requested_arch=arch, cache_dir=cache_dir)
    _started_with = settings
    return _current


def current() -> RuntimeInfo | None:
    """The running runtime, or None before :func:`init`."""
    return _current


def on_cpu() -> bool:
    """Whether the running runtime is the CPU's (False before :func:`init`): where a
    loop too short to pay a thread-pool dispatch runs on one thread."""
    return _current is not None and _current.arch == "cpu"


def ensure_initialized() -> RuntimeInfo:
    """Return the running runtime, starting the default one (CPU, f64) if none runs."""
    return _current if _current is not None else init()


def field_trees() -> int:
    """SNode trees (groups of fields) allocated since the runtime started (0 before)."""
    if _current is None:
        return 0
    from taichi.lang import impl

    return impl.get_runtime().prog.get_snode_tree_size()


def check_room(trees: int, owner: str):
    """Raise RuntimeError, naming ``owner``, when ``trees`` more SNode trees would pass
    :data:`MAX_FIELD_TREES` (module doc)."""
    held = field_trees()
    if held + trees > MAX_FIELD_TREES:
        raise RuntimeError(
            f"{owner}: this process holds {held} of the {MAX_FIELD_TREES} groups of "
            f"Taichi fields that the runtime can keep, and {owner} needs about {trees} "
            f"more; call fpm_taichi.engine.runtime.make_room() (or init) once the objects "
            f"built so far are no longer needed: it frees every field")


def make_room(trees: int = MAX_FIELD_TREES // 2) -> bool:
    """Restart the runtime with its settings (arch, precision, threads) when fewer than
    ``trees`` SNode trees are left; True if it restarted.  Every field and object built
    before a restart is invalid afterwards."""
    if _current is None or field_trees() + trees <= MAX_FIELD_TREES:
        return False
    restart()
    return True


def restart() -> RuntimeInfo:
    """Restart the running runtime with its settings (arch, precision, threads, cache).

    Every field and object built before is invalid afterwards, and the field pool is
    emptied (:mod:`.field_pool`): the next Stepper loads its kernels from the offline
    cache (or compiles them) instead of taking the fields of one that is gone.  The
    restart writes the kernels compiled so far to that cache: Taichi writes it only
    when a runtime ends.
    """
    if _current is None:
        raise RuntimeError("restart() needs a running runtime: call init() first")
    return _start(_started_with, quiet=True)


def cuda_available() -> bool:
    """True when a CUDA driver with at least one device is present.

    Probes the driver library directly, so it neither starts nor restarts Taichi.
    """
    import ctypes

    try:
        lib = ctypes.CDLL("libcuda.so.1")
    except OSError:
        return False
    count = ctypes.c_int(0)
    if lib.cuInit(0) != 0 or lib.cuDeviceGetCount(ctypes.byref(count)) != 0:
        return False
    return count.value > 0


def epsilon() -> float:
    """Machine epsilon of the running precision."""
    info = ensure_initialized()
    return 2.0**-52 if info.precision == "f64" else 2.0**-23
