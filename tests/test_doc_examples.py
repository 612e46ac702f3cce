"""The Python examples of the README and docs/*.md run as written, and the code the
documents link to exists, so that neither can rot.

Each ```python block is executed in a fresh namespace, in a temporary directory (its
``out/...`` paths land there), with one change: every ``t_end=`` keyword is cut to
``T_END``, a few time steps, so that a block runs in seconds.  The TOML scene of
docs/scenes.md is checked to be the scene its Python twin builds and the file
demos/two_drops.toml, as the page says.
"""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
T_END = 2e-3  # two or three steps of the examples' scenes
BLOCK = re.compile(r"^```(python|toml)\n(.*?)^```", re.M | re.S)


def blocks(language: str):
    """(file:line, code) of every block of ``language`` in the documents."""
    found = []
    for path in DOCS:
        text = path.read_text()
        for match in BLOCK.finditer(text):
            if match.group(1) == language:
                line = text.count("\n", 0, match.start()) + 1
                found.append((f"{path.relative_to(ROOT)}:{line}", match.group(2)))
    return found


class ShortRun(ast.NodeTransformer):
    """Replace the value of every ``t_end=`` keyword argument by T_END."""

    def visit_keyword(self, node):
        if node.arg == "t_end":
            return ast.keyword(arg="t_end", value=ast.Constant(T_END))
        return self.generic_visit(node)


def run_block(code: str, where: str, short: bool = True) -> dict:
    """Execute ``code`` (its t_end cut to T_END if ``short``); returns its namespace."""
    tree = ast.parse(code, where)
    if short:
        tree = ShortRun().visit(tree)
    namespace = {"__name__": "__doc_example__"}
    exec(compile(ast.fix_missing_locations(tree), where, "exec"), namespace)
    return namespace


PYTHON_BLOCKS = blocks("python")


def test_the_documents_have_examples():
    """The scan finds the README's two examples and the scene page's (a broken pattern
    would otherwise pass every test below by finding none)."""
    places = [where.split(":")[0] for where, _ in PYTHON_BLOCKS]
    assert places.count("README.md") >= 2
    assert "docs/scenes.md" in places


@pytest.mark.parametrize("where, code", PYTHON_BLOCKS, ids=[w for w, _ in PYTHON_BLOCKS])
def test_python_example_runs(where, code, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    namespace = run_block(code, where)
    result = namespace.get("result")
    if result is not None:  # a flow: it ran to the shortened end, stably
        assert result.rows and result.rows[-1]["t"] == pytest.approx(T_END)
        assert (tmp_path / "out").is_dir()


def test_toml_scene_matches_its_python_twin_and_the_demo(tmp_path, monkeypatch):
    """docs/scenes.md: the TOML block is ``demos/two_drops.toml`` and builds the scene of
    the Python block before it."""
    from fpm_taichi import scene_from_toml

    (where, toml), = blocks("toml")
    python = [code for w, code in PYTHON_BLOCKS
              if w.startswith("docs/scenes.md") and "two-drops" in code]
    assert len(python) == 1
    path = tmp_path / "doc_scene.toml"
    path.write_text(toml)
    from_doc = scene_from_toml(path)
    from_demo = scene_from_toml(ROOT / "demos" / "two_drops.toml")
    code = python[0].split("result = ")[0]  # build the scene; do not run it
    monkeypatch.chdir(tmp_path)
    from_python = run_block(code, where, short=False)["scene"]
    assert from_doc.describe() == from_demo.describe()
    assert from_doc.describe() == from_python.describe()


CODE_LINK = re.compile(r"\[`([\w.]+)`\]\((\.\./fpm_taichi/[\w/]+\.py)\)")


def test_every_code_link_of_the_documents_names_what_is_there():
    """docs/method.md links each equation to ``[`module.function`](../fpm_taichi/...)``:
    the file must exist and define the function, class or constant the link names."""
    links = 0
    missing = []
    for path in sorted((ROOT / "docs").glob("*.md")):
        for name, target in CODE_LINK.findall(path.read_text()):
            links += 1
            source = (path.parent / target).resolve()
            leaf = name.split(".")[-1]
            defined = source.exists() and (leaf == source.stem or re.search(
                rf"^\s*(def|class) {leaf}\b|^{leaf}\s*[:=]", source.read_text(), re.M))
            if not defined:
                missing.append(f"{path.name}: {name} -> {target}")
    assert links > 150  # docs/method.md alone has about 200
    assert missing == []

