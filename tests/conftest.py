"""Test set-up: one Taichi runtime per session, a pinned kernel cache, arch selection.

``FPM_TAICHI_TEST_ARCH`` (default ``cpu``) picks the backend the whole suite runs on;
``tests/test_cuda.py`` reruns the suite with ``cuda`` when a CUDA device is present.
The offline kernel cache is pinned to ``.taichi_cache`` at the repository root (unless
``FPM_TAICHI_CACHE`` is already set), so kernels compile once per machine.  Kernels are
compiled without Taichi's advanced optimization (``FPM_TAICHI_OPTIMIZE=0`` unless set):
the suite's runs are short, compiling dominates them, and the results are bitwise the
same (``fpm_taichi.engine.runtime``).
Taichi keeps every field until the runtime restarts, and its LLVM backends hold at most
512 groups of them (``fpm_taichi.engine.runtime``).  A Stepper takes the fields of one
that is gone, where one of the same shapes was built (``fpm_taichi.engine.field_pool``),
so the suite's Steppers compile most kernels once and take few new groups; the runtime
restarts, with the same settings, before a module only when more than half of that
room is taken.  Not more often: a restart empties the pool, and the next Steppers
compile (or load from the cache) what the ones before had.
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
