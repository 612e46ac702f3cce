"""Run the whole default suite on CUDA when a CUDA device is present; skip otherwise."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from fpm_taichi.engine.runtime import cuda_available

pytestmark = pytest.mark.cuda


@pytest.mark.skipif(os.environ.get("FPM_TAICHI_TEST_ARCH", "cpu") != "cpu",
                    reason="already inside the CUDA run")
@pytest.mark.skipif(not cuda_available(), reason="no CUDA device on this machine")
def test_default_suite_on_cuda():
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-x", str(root / "tests")],
        env={**os.environ, "FPM_TAICHI_TEST_ARCH": "cuda"}, cwd=root,
        capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
