"""runtime.init argument checking and start-up behaviour; ParticleState I/O and checks.

The session runtime (cpu, f64) is started by tests/conftest.py and must not be
restarted in-process: that would invalidate every field of the session.  The in-process
``init`` tests below all fail before Taichi is touched; as a safety net ``ti.init`` and
``ti.reset`` are replaced by functions that fail the test, so a validation bug cannot
silently restart the runtime.  Behaviour that needs a fresh runtime runs in a
subprocess (two of them, ~3-5 s each).
"""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import taichi as ti

from fpm_taichi.engine import runtime
from fpm_taichi.engine.state import FLUID, WALL, ParticleState, rounded_capacity

CAP = 64


@pytest.fixture
def no_restart(monkeypatch):
    def forbidden(*args, **kwargs):
        raise AssertionError("runtime.init reached Taichi: it must have refused first")

    monkeypatch.setattr(ti, "init", forbidden)
    monkeypatch.setattr(ti, "reset", forbidden)
    before = runtime.current()
    yield
    assert runtime.current() is before  # the session runtime is still the current one


# -- runtime: in-process -------------------------------------------------------------
def test_session_runtime():
    info = runtime.current()
    assert info is not None
    assert info.precision == "f64" and info.arch in ("cpu", "cuda")
    assert runtime.ensure_initialized() is info  # does not restart
    assert runtime.epsilon() == np.finfo(np.float64).eps


@pytest.mark.parametrize("kwargs, name", [
    (dict(arch="tpu"), "arch"),
    (dict(arch="CPU"), "arch"),
    (dict(arch=None), "arch"),
    (dict(precision="f16"), "precision"),
    (dict(precision="float64"), "precision"),
    (dict(threads=0), "threads"),
    (dict(threads=-2), "threads"),
    (dict(threads=2.0), "threads"),
    (dict(threads="4"), "threads"),
])
def test_init_rejects_bad_arguments(no_restart, kwargs, name):
    with pytest.raises(ValueError, match=rf"^{name} must be"):
        runtime.init(**kwargs)


def test_init_cuda_without_cuda_refuses(no_restart):
    if runtime.cuda_available():
        pytest.skip("a CUDA device is present")
    with pytest.raises(runtime.RuntimeNotAvailable, match="cuda"):
        runtime.init("cuda")
    with pytest.raises(runtime.RuntimeNotAvailable):
        runtime.init("cuda", "f32", threads=2)


def test_default_cache_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("FPM_TAICHI_CACHE", str(tmp_path))
    assert runtime.default_cache_dir() == str(tmp_path)
    monkeypatch.delenv("FPM_TAICHI_CACHE")
    assert runtime.default_cache_dir() == os.path.join(
        os.path.expanduser("~"), ".cache", "fpm_taichi", "kernels")


def test_kernel_optimization_follows_its_variable(monkeypatch, no_restart):
    import taichi as ti

    # the suite runs without advanced optimization (tests/conftest.py)
    assert os.environ["FPM_TAICHI_OPTIMIZE"] == "0"
    assert ti.lang.impl.current_cfg().advanced_optimization is False
    assert runtime.optimize_kernels() is False
    monkeypatch.setenv("FPM_TAICHI_OPTIMIZE", "1")
    assert runtime.optimize_kernels() is True
    monkeypatch.delenv("FPM_TAICHI_OPTIMIZE")
    assert runtime.optimize_kernels() is True  # the default
    monkeypatch.setenv("FPM_TAICHI_OPTIMIZE", "yes")
    with pytest.raises(ValueError, match="FPM_TAICHI_OPTIMIZE must be 0 or 1"):
        runtime.init()


# -- runtime: subprocesses -----------------------------------------------------------
def run_python(code, timeout=120):
    env = dict(os.environ)
    env.pop("FPM_TAICHI_TEST_ARCH", None)
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env,
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"subprocess failed:\n{proc.stdout}\n{proc.stderr}"
    last = [line for line in proc.stdout.splitlines() if line.startswith("{")][-1]
    return json.loads(last), proc.stderr


def test_import_does_not_start_taichi():
    result, _ = run_python("""
        import json
        import fpm_taichi
        from fpm_taichi.engine import (runtime, state, domain, neighbors, lsq, operators,
                                       vectors, krylov, clouds, elliptic)
        from fpm_taichi.engine.domain import Box
        import taichi as ti
        before = ti.lang.impl.get_runtime().prog is None
        cloud = clouds.jittered_box(Box(0.0, 0.0, 1.0, 1.0), 4)  # NumPy only
        print(json.dumps({"prog_none": before, "current": runtime.current() is None,
                          "still_none": ti.lang.impl.get_runtime().prog is None,
                          "n": cloud.n}))
    """)
    assert result == {"prog_none": True, "current": True, "still_none": True, "n": 32}


def test_auto_falls_back_to_cpu_and_f32_runtime():
    if runtime.cuda_available():
        pytest.skip("a CUDA device is present: auto would not fall back")
    result, stderr = run_python("""
        import json, sys
        import numpy as np
        from fpm_taichi.engine import runtime
        out = {}
        info = runtime.init("auto")
        out["auto"] = [info.arch, info.requested_arch, info.precision]
        print("--quiet--", file=sys.stderr, flush=True)
        info = runtime.init("gpu", "f32", quiet=True, threads=1)
        out["gpu"] = [info.arch, info.requested_arch, info.precision, info.threads]
        out["eps"] = runtime.epsilon()
        from fpm_taichi.engine.state import ParticleState
        s = ParticleState(8)
        x = np.array([[0.1, 0.2], [1.0 / 3.0, 2.0]])
        s.set_particles(x)
        got = s.to_numpy()["x"]
        out["dtype"] = str(got.dtype)
        out["x_f32"] = bool(np.array_equal(got, x.astype(np.float32)))
        print(json.dumps(out))
    """)
    assert result["auto"] == ["cpu", "auto", "f64"]
    assert result["gpu"] == ["cpu", "gpu", "f32", 1]
    # runtime.epsilon() returns the 8-digit literal 1.1920929e-07 for f32, not 2**-23
    # exactly (harmless: it only scales rcond_min), hence approx
    assert result["eps"] == pytest.approx(float(np.finfo(np.float32).eps), rel=1e-7)
    assert result["dtype"] == "float32" and result["x_f32"]
    loud, quiet = stderr.split("--quiet--")
    assert "fpm-taichi: arch='auto': no CUDA device found, running on the CPU" in loud
    assert "no CUDA device found" not in quiet


def test_make_room_restarts_with_the_same_settings_and_frees_every_field(tmp_path):
    result, _ = run_python(f"""
        import json
        from fpm_taichi.engine import runtime
        from fpm_taichi.engine.state import ParticleState
        runtime.init("cpu", "f64", threads=1, cache_dir={str(tmp_path)!r})
        out = {{"start": runtime.field_trees()}}
        states = [ParticleState(16) for _ in range(3)]
        states[-1].set_particles([[0.0, 0.0]])  # a launch: the fields are allocated
        out["held"] = runtime.field_trees()
        out["no_need"] = runtime.make_room(runtime.MAX_FIELD_TREES - out["held"])
        try:
            runtime.check_room(runtime.MAX_FIELD_TREES, "the probe")
        except RuntimeError as error:
            out["error"] = str(error)
        out["restarted"] = runtime.make_room(runtime.MAX_FIELD_TREES - out["held"] + 1)
        out["after"] = runtime.field_trees()
        info = runtime.current()
        out["settings"] = [info.arch, info.precision, info.threads, info.cache_dir]
        print(json.dumps(out))
    """)
    assert result["start"] == 0 and result["held"] >= 1
    assert result["no_need"] is False and result["restarted"] is True
    assert result["after"] == 0
    assert result["settings"] == ["cpu", "f64", 1, str(tmp_path)]
    assert "the probe" in result["error"] and "make_room" in result["error"]


def test_restart_writes_the_compiled_kernels_to_the_cache(tmp_path):
    """Taichi writes its offline cache when a runtime ends: runtime.restart() makes the
    kernels compiled so far loadable."""
    result, _ = run_python(f"""
        import json, os
        from fpm_taichi.engine import runtime
        from fpm_taichi.engine.state import ParticleState
        try:
            runtime.restart()
        except RuntimeError as error:
            out = {{"error": str(error)}}
        runtime.init("cpu", "f64", threads=1, cache_dir={str(tmp_path)!r})
        ParticleState(16).set_particles([[0.0, 0.0]])  # compiles kernels
        files = lambda: sum(len(f) for _, _, f in os.walk({str(tmp_path)!r}))
        out["before"] = files()
        info = runtime.restart()
        out["after"] = files()
        out["settings"] = [info.arch, info.precision, info.threads, info.cache_dir]
        print(json.dumps(out))
    """)
    assert "init() first" in result["error"]
    assert result["before"] == 0 and result["after"] > 0
    assert result["settings"] == ["cpu", "f64", 1, str(tmp_path)]


def test_the_kernel_profiler_times_launches_and_survives_a_restart(tmp_path):
    result, _ = run_python(f"""
        import json
        import taichi as ti
        from fpm_taichi.engine import runtime
        from fpm_taichi.engine.state import ParticleState
        out = {{}}
        for profiler in (False, True):
            runtime.init("cpu", "f64", threads=1, cache_dir={str(tmp_path)!r},
                         kernel_profiler=profiler)
            ParticleState(16).set_particles([[0.0, 0.0]])
            ti.sync()
            out[str(profiler)] = ti.profiler.get_kernel_profiler_total_time()
        runtime.restart()
        ti.profiler.clear_kernel_profiler_info()
        ParticleState(16).set_particles([[0.0, 0.0]])
        ti.sync()
        out["restarted"] = ti.profiler.get_kernel_profiler_total_time()
        print(json.dumps(out))
    """)
    assert result["False"] == 0 and result["True"] > 0 and result["restarted"] > 0


@pytest.mark.parametrize("needed, capacity", [
    (1, 256), (256, 256), (257, 512), (1000, 1024), (2048, 2048), (2049, 4096),
    (4992, 8192), (8193, 16384), (65_536, 65_536), (65_537, 81_920), (81_921, 98_304),
    (600_000, 655_360)])
def test_capacities_round_up_to_a_power_of_two_then_a_quarter_octave(needed, capacity):
    """So that scenes of nearby sizes share field shapes, which key the compiled
    kernels (field_pool) and the kernel cache."""
    assert rounded_capacity(needed) == capacity
    with pytest.raises(ValueError, match="needed"):
        rounded_capacity(0)


def test_stepper_refuses_to_build_past_taichis_field_limit(monkeypatch):
    from fpm_taichi.flow.projection import Stepper
    from fpm_taichi.studies.scenes.laplace import laplace_scene

    monkeypatch.setattr(runtime, "MAX_FIELD_TREES", runtime.field_trees() + 4)
    with pytest.raises(RuntimeError, match="Stepper: this process holds"):
        Stepper(laplace_scene())


# -- ParticleState -----------------------------------------------------------------
@pytest.fixture(scope="module")
def state():
    return ParticleState(CAP)


def sample(n=10, seed=0):
    rng = np.random.default_rng(seed)
    kind = np.where(np.arange(n) % 3 == 0, WALL, FLUID).astype(np.int32)
    angle = rng.uniform(0, 2 * np.pi, n)
    normal = np.where((kind == WALL)[:, None],
                      np.column_stack([np.cos(angle), np.sin(angle)]), 0.0)
    return dict(x=rng.uniform(-1, 1, (n, 2)), kind=kind, normal=normal,
                v=rng.normal(size=(n, 2)), p=rng.normal(size=n),
                phase=rng.integers(-1, 3, n).astype(np.int32))


def test_round_trip(state):
    data = sample(17)
    state.set_particles(data["x"], kind=data["kind"], normal=data["normal"],
                        v=data["v"], p=data["p"], phase=data["phase"])
    assert state.n == 17
    got = state.to_numpy()
    assert set(got) == {"x", "v", "p", "phase", "kind", "normal"}
    for name, value in data.items():
        assert got[name].shape == value.shape
        assert np.array_equal(got[name], value), name  # float64: bit-exact
    assert got["x"].dtype == np.float64 and got["phase"].dtype == np.int32
    got["x"][0] = 99.0  # a copy: the state is not changed through it
    assert state.to_numpy()["x"][0, 0] == data["x"][0, 0]


def test_defaults_and_shrinking(state):
    state.set_particles(sample(30)["x"])
    x = np.array([[0.5, 0.25], [0.125, 1.0], [2.0, -3.0]])
    kind = np.array([FLUID, WALL, FLUID])
    normal = np.array([[0.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    state.set_particles(x, kind=kind, normal=normal)
    got = state.to_numpy()
    assert state.n == 3 and len(got["x"]) == 3
    assert np.array_equal(got["x"], x)
    assert np.array_equal(got["kind"], kind)
    assert np.array_equal(got["phase"], [0, -1, 0])  # -1 on walls
    assert np.array_equal(got["v"], np.zeros((3, 2)))
    assert np.array_equal(got["p"], np.zeros(3))
    # the slots past n are cleared, not left over from the 30 particles before
    assert np.all(state.x.to_numpy()[3:] == 0.0)


def test_full_capacity_and_empty(state):
    x = np.random.default_rng(1).uniform(size=(CAP, 2))
    state.set_particles(x)
    assert state.n == CAP and np.array_equal(state.to_numpy()["x"], x)
    state.set_particles(np.zeros((0, 2)))
    assert state.n == 0 and state.to_numpy()["x"].shape == (0, 2)


@pytest.mark.parametrize("capacity", [0, -3, 2.5, "8", None])
def test_bad_capacity(capacity):
    with pytest.raises(ValueError, match="capacity"):
        ParticleState(capacity)


@pytest.mark.parametrize("change, match", [
    (dict(x=np.zeros((5, 3))), r"^x must have shape"),
    (dict(x=np.zeros(10)), r"^x must have shape"),
    (dict(x=np.zeros((5, 2, 1))), r"^x must have shape"),
    (dict(x=np.zeros((CAP + 1, 2))), r"capacity"),
    (dict(x=np.array([[0.0, np.nan]] * 5)), r"^x holds non-finite"),
    (dict(x=np.array([[np.inf, 0.0]] * 5)), r"^x holds non-finite"),
    (dict(kind=np.zeros(4, np.int32)), r"^kind must have shape"),
    (dict(kind=np.array([0, 1, 2, 0, 1])), r"^kind must hold"),
    (dict(kind=np.array([0, -1, 0, 0, 1])), r"^kind must hold"),
    (dict(normal=np.zeros((5, 3))), r"^normal must have shape"),
    (dict(normal=np.full((5, 2), 0.5)), r"normal"),  # walls with |n| = 0.707
    (dict(normal=np.zeros((5, 2))), r"normal"),  # walls with |n| = 0
    (dict(v=np.zeros((5,))), r"^v must have shape"),
    (dict(p=np.zeros((5, 1))), r"^p must have shape"),
    (dict(phase=np.zeros(6, np.int32)), r"^phase must have shape"),
])
def test_validation_errors_name_the_parameter(state, change, match):
    state.set_particles(np.full((2, 2), 0.5))  # known previous contents
    data = sample(5, seed=2)
    data.update(change)
    with pytest.raises(ValueError, match=match):
        state.set_particles(data["x"], kind=data["kind"], normal=data["normal"],
                            v=data["v"], p=data["p"], phase=data["phase"])
    # a rejected call changes nothing
    assert state.n == 2
    assert np.array_equal(state.to_numpy()["x"], np.full((2, 2), 0.5))


def test_a_restart_empties_the_field_pool():
    """The fields of a runtime that ended are invalid: none is handed on after it."""
    result, _ = run_python("""
        import gc, json
        from fpm_taichi.engine import field_pool, runtime
        from fpm_taichi.engine.field_pool import allocate, owned_by
        runtime.init("cpu", "f64", threads=1)
        class Owner:
            pass
        owner = Owner()
        with owned_by(owner):
            allocate(float, 8)
        del owner
        gc.collect()
        out = {"before": field_pool.free_fields()}
        runtime.restart()
        out["after"] = field_pool.free_fields()
        print(json.dumps(out))
    """)
    assert result == {"before": 1, "after": 0}


def test_init_with_the_running_settings_keeps_the_runtime_and_its_fields():
    """The CLI's main starts its runtime with init: run inside a process that has one
    with the same settings (the tests), it must not restart it; other settings do."""
    result, _ = run_python("""
        import json
        from fpm_taichi.engine import runtime
        from fpm_taichi.engine.state import ParticleState
        first = runtime.init("cpu", "f64", threads=1)
        state = ParticleState(4)
        state.set_particles([[0.25, 0.5]])
        trees = runtime.field_trees()
        same = runtime.init("cpu", "f64", threads=1)
        out = {"kept": same is first, "trees": runtime.field_trees() == trees,
               "x": state.to_numpy()["x"].tolist()}
        other = runtime.init("cpu", "f64", threads=2)
        out["restarted"] = other is not first and runtime.field_trees() == 0
        print(json.dumps(out))
    """)
    assert result == {"kept": True, "trees": True, "x": [[0.25, 0.5]], "restarted": True}



def test_float32_refuses_numerics_it_cannot_run_and_runs_those_it_can():
    """In float32 the default viscous PDE weight (1e6) made the first viscous assembly
    stop on an ill-conditioned stencil in every scene tried, and the default rtol
    (1e-8) is below what its solves reach: the Stepper says so at once, naming both
    parameters, and at the limits allowed the static drop's solves converge."""
    result, _ = run_python("""
        import json
        from fpm_taichi.engine import runtime
        runtime.init("cpu", "f32", quiet=True)
        from fpm_taichi.flow.float32_limits import F32_RTOL, F32_VISCOUS_PDE_WEIGHT
        from fpm_taichi.flow.projection import Stepper
        from fpm_taichi.flow.scene import Numerics
        from fpm_taichi.studies.scenes.laplace import laplace_scene
        out = {}
        try:
            Stepper(laplace_scene())
        except ValueError as e:
            out["error"] = str(e)
        st = Stepper(laplace_scene(numerics=Numerics(
            viscous_pde_weight=F32_VISCOUS_PDE_WEIGHT, rtol=F32_RTOL)))
        out["steps"] = [all(info.converged for info in st.step().solves.values())
                        for _ in range(3)]
        print(json.dumps(out))
    """, timeout=600)
    assert "viscous_pde_weight = 1e+06 must be at most 300" in result["error"]
    assert "rtol = 1e-08 must be at least 1e-06" in result["error"]
    assert result["steps"] == [True, True, True]
