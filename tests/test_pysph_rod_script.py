"""benchmarks/pysph_rod.py (the PySPH side by side, docs/benchmarks.md): how it picks our
fastest run within PySPH's error and within a quarter of it, and its tables.  The runs
themselves need PySPH and take minutes; they are not part of the suite."""

import importlib.util
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "pysph_rod.py"


def _script():
    spec = importlib.util.spec_from_file_location("pysph_rod", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _row(code, setting, seconds, error, **extra):
    return {"code": code, "setting": setting, "seconds": seconds, "relative_error": error,
            "particles": 100, "steps": 10, "capillary_number": 1e-5, **extra}


def test_matches_take_the_fastest_run_within_each_bound():
    rod = _script()
    rows = [_row("PySPH", "adami", 200.0, -0.045, relative_error_band_rule=-0.044),
            _row("fpm-taichi", "dx 0.02", 30.0, 0.0146),
            _row("fpm-taichi", "dx 0.03", 15.0, 0.0004),
            _row("fpm-taichi", "dx 0.04", 10.0, 0.041),
            _row("fpm-taichi", "dx 0.05", 5.0, -0.06)]   # fastest, but outside
    found = rod.matches({"rows": rows})
    assert [(m["goal"], m["ours"]) for m in found] == [
        ("equal error", "dx 0.04"), ("a quarter of its error", "dx 0.03")]
    assert found[0]["speedup"] == 20.0 and found[1]["speedup"] == 200.0 / 15.0
    # nothing within a bound: said, not hidden
    none = rod.matches({"rows": [rows[0], rows[4]]})
    assert all(m["ours"] is None and m["speedup"] is None for m in none)
    text = rod.format_table({"rows": rows[:1] + rows[4:], "matches": none})
    assert "-4.50 % (-4.40 % band rule)" in text and "none of these" in text
