"""The package's layers import one way only (fpm_taichi/__init__.py lists them).

Every ``import`` and ``from ... import`` of every module, those inside functions too, is
read from the source (nothing is imported), resolved to a module of the package, and
checked against the layers it may use.  ``__version__`` from the package itself is the
one thing any layer may take from above.
"""

import ast
from pathlib import Path

import pytest

import fpm_taichi

PACKAGE = Path(fpm_taichi.__file__).resolve().parent

# each layer and the layers it may import from (itself included)
ALLOWED = {
    "engine": {"engine"},
    "io": {"io"},
    "flow": {"engine", "io", "flow"},
    "studies": {"engine", "io", "flow", "studies"},
    "bench": {"engine", "io", "flow", "studies", "bench"},
    "cli": {"engine", "io", "flow", "studies", "bench", "cli"},
}
PUBLIC = ("init", "Scene", "Phase", "Numerics", "Circle", "Rectangle", "HalfPlane",
          "Union", "Function", "run_scene", "render_run", "scene_from_toml")


def module_name(path: Path) -> str:
    """'fpm_taichi.flow.scene' for PACKAGE/flow/scene.py ('fpm_taichi.flow' for its
    __init__.py)."""
    parts = ["fpm_taichi", *path.relative_to(PACKAGE).with_suffix("").parts]
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(source: str, name: str, is_package: bool):
    """(line, dotted target, imported names) of every import of ``source``, relative
    imports resolved against module ``name``."""
    package = name.split(".") if is_package else name.split(".")[:-1]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name, ()
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            yield node.lineno, target, tuple(a.name for a in node.names)


def layer_of(dotted: str):
    """The layer of a module of the package ('flow' for fpm_taichi.flow.scene), '' for
    the package itself, None outside it."""
    parts = dotted.split(".")
    if parts[0] != "fpm_taichi":
        return None
    return parts[1] if len(parts) > 1 else ""


def upward_imports(source: str, name: str, is_package: bool = False) -> list:
    """'module:line imports target' for every import of ``source`` that its layer may
    not make."""
    layer = layer_of(name)
    bad = []
    for line, target, names in imported_modules(source, name, is_package):
        to = layer_of(target)
        if to is None or layer == "":
            continue
        if to == "":
            # 'from fpm_taichi import X': X a layer (a module import) or a name
            layers = {n for n in names if n in ALLOWED}
            if set(names) - layers - {"__version__"}:
                bad.append(f"{name}:{line} imports {target} ({', '.join(names)})")
            targets = layers
        else:
            targets = {to}
        for t in targets:
            if t not in ALLOWED[layer]:
                bad.append(f"{name}:{line} imports {target} (layer {t})")
    return bad


def package_modules():
    return sorted(PACKAGE.rglob("*.py"))


def test_every_module_sits_in_a_layer():
    """No module outside the layers but the package's own __init__.py."""
    stray = [str(p.relative_to(PACKAGE)) for p in package_modules()
             if layer_of(module_name(p)) not in ALLOWED and p != PACKAGE / "__init__.py"]
    assert stray == []


def test_no_import_runs_upward():
    bad = []
    for path in package_modules():
        bad += upward_imports(path.read_text(), module_name(path),
                              path.name == "__init__.py")
    assert bad == [], "\n".join(bad)


@pytest.mark.parametrize("source, name, expected", [
    ("from ..flow.scene import Scene", "fpm_taichi.engine.state", 1),      # engine -> flow
    ("from ..studies import theory", "fpm_taichi.flow.scene", 1),          # flow -> studies
    ("from fpm_taichi.cli import main", "fpm_taichi.bench.step_bench", 1),  # absolute
    ("def f():\n    from ...flow import scene\n", "fpm_taichi.studies.scenes.laplace", 0),
    ("def f():\n    from ...cli import main\n", "fpm_taichi.studies.scenes.laplace", 1),
    ("from .. import __version__", "fpm_taichi.flow.simulation", 0),
    ("from .. import flow", "fpm_taichi.engine.runtime", 1),
    ("from ..engine import runtime", "fpm_taichi.io.output", 1),          # io is its own
    ("import numpy", "fpm_taichi.engine.lsq", 0),
])
def test_the_check_catches_an_upward_import(source, name, expected):
    """The checker itself: upward imports, in functions, relative and absolute, are found;
    allowed ones are not."""
    assert len(upward_imports(source, name)) == expected


def test_public_names_import_from_the_package():
    """The names of the README's examples come from ``fpm_taichi`` itself."""
    for name in PUBLIC:
        assert getattr(fpm_taichi, name) is not None, name
    assert set(PUBLIC) <= set(fpm_taichi.__all__)
