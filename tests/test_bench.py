"""The kernel benchmark runs end to end on tiny sizes and agrees with SciPy.

``kernel_benchmark`` calls ``runtime.init`` (which would invalidate this session's
fields), so it runs in a subprocess and hands its result back as JSON in a file.
"""

import json
import subprocess
import sys
import textwrap

import pytest

SIZES = [2000, 4000]

SCRIPT = textwrap.dedent("""
    import json, sys
    from fpm_taichi.bench.kernel_bench import kernel_benchmark, format_table
    result = kernel_benchmark({sizes!r}, precisions=("f64",), repeats=1, rtol=1e-10,
                              scipy_direct_max=3000)
    result["table"] = format_table(result)
    with open(sys.argv[1], "w") as fh:
        json.dump(result, fh)
""")


@pytest.fixture(scope="module")
def bench_result(tmp_path_factory):
    path = tmp_path_factory.mktemp("bench") / "result.json"
    proc = subprocess.run([sys.executable, "-c", SCRIPT.format(sizes=SIZES), str(path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    with open(path) as fh:
        return json.load(fh)


def test_structure(bench_result):
    for key in ("machine", "arch", "threads", "h_factor", "rtol", "results"):
        assert key in bench_result
    machine = bench_result["machine"]
    for key in ("platform", "cpu_model", "cores", "taichi", "numpy", "scipy"):
        assert machine[key]
    assert bench_result["arch"] == "cpu"
    assert bench_result["rtol"] == 1e-10 and bench_result["h_factor"] == 3.0
    rows = bench_result["results"]
    assert [r["precision"] for r in rows] == ["f64", "f64"]
    ns = [r["n"] for r in rows]
    assert ns == sorted(ns) and len(set(ns)) == 2
    for r, want in zip(rows, SIZES):
        assert r["n"] == r["m"] ** 2 + 4 * r["m"]
        assert abs(r["n"] - want) <= 2 * r["m"] + 5  # the closest jittered_box count


def test_timings_positive_and_converged(bench_result):
    for r in bench_result["results"]:
        for key in ("neighbors_ms", "stencil_ms", "derivative_stencil_ms", "matvec_ms",
                    "matvec_gbs", "copy_gbs", "bandwidth_ratio", "solve_s",
                    "scipy_bicgstab_s", "bicgstab_ratio", "launch_us"):
            assert r[key] > 0, key
        assert r["converged"] is True
        assert r["residual"] <= 1e-10
        assert r["iterations"] > 0
        assert r["scipy_bicgstab_iterations"] > 0
        assert r["matvec_bytes"] == r["n"] * 24 + r["nnz"] * 20  # f64 traffic model
        assert r["csr_matvec_diff"] < 1e-10
        assert r["l2_error"] < 1e-3


def test_scipy_agrees(bench_result):
    small, large = bench_result["results"]
    assert small["scipy_spsolve_s"] > 0 and small["spsolve_ratio"] > 0
    assert small["scipy_spsolve_diff"] < 1e-6
    assert large["scipy_spsolve_s"] == "skipped"  # N > scipy_direct_max
    assert "scipy_direct_max" in large["scipy_spsolve_skipped"]
    for r in (small, large):
        assert r["scipy_bicgstab_converged"] is True
        assert r["scipy_bicgstab_diff"] < 1e-6
        assert r["scipy_blas_threads"] in (1, None)  # None: no OpenBLAS found to limit


def test_table_mentions_every_size(bench_result):
    table = bench_result["table"]
    for r in bench_result["results"]:
        assert str(r["n"]) in table
    assert "skipped" in table
