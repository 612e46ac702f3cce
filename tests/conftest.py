"""Test set-up: one Taichi runtime per session, a pinned kernel cache, arch selection.

``FPM_TAICHI_TEST_ARCH`` (default ``cpu``) picks the backend the whole suite runs on;
``tests/test_cuda.py`` reruns the suite with ``cuda`` when a CUDA device is present.
The offline kernel cache is pinned to ``.taichi_cache`` at the repository root (unless
``FPM_TAICHI_CACHE`` is already set), so kernels compile once per machine.  Kernels are
compiled without Taichi's advanced optimization (``FPM_TAICHI_OPTIMIZE=0`` unless set):
the suite's runs are short, compiling dominates them, and the results are bitwise the
same (``fpm_taichi.engine.runtime``).
Taichi keeps every field until the runtime restarts, and its LLVM backends hold at most
512 groups of them (``fpm_taichi.engine.runtime``): the suite builds more Steppers than fit, so
the runtime restarts, with the same settings, before a module when more than half of
that room is taken (the largest module, test_flow, takes about 200).  Not more often:
a restart costs the kernels' reload (restarting before every module measured 599 s
against 428 s for the suite with a warm kernel cache).  But Taichi writes the kernels
it compiled to the cache only when a runtime ends, and compiles a kernel anew for every
new set of fields: with a cold cache (CI) every Stepper of a module compiles what the
one before it compiled.  Modules marked ``fresh_runtime`` therefore restart before each
test (``compiled_kernels_to_disk``).
"""

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("FPM_TAICHI_CACHE", str(ROOT / ".taichi_cache"))
os.environ.setdefault("FPM_TAICHI_OPTIMIZE", "0")
TEST_ARCH = os.environ.get("FPM_TAICHI_TEST_ARCH", "cpu")


@pytest.fixture(scope="session", autouse=True)
def taichi_runtime():
    """Start the runtime once (float64) for every test of the session."""
    from fpm_taichi.engine import runtime

    return runtime.init(TEST_ARCH, "f64")


@pytest.fixture(scope="module", autouse=True)
def room_for_fields(taichi_runtime):
    """Free every field of the modules before when little room is left (module doc)."""
    from fpm_taichi.engine import runtime

    runtime.make_room(runtime.MAX_FIELD_TREES // 2)


@pytest.fixture(autouse=True)
def compiled_kernels_to_disk(request, room_for_fields):
    """Before each test of a module marked ``fresh_runtime`` (modules whose tests build
    their own Steppers and keep no fields across tests), restart the runtime, which
    writes the kernels compiled so far to the offline cache: with a cold cache the next
    Stepper then loads them instead of compiling them again (module doc)."""
    if request.node.get_closest_marker("fresh_runtime"):
        from fpm_taichi.engine import runtime

        runtime.restart()

