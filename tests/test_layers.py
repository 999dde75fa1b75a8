"""One-way layers: models < smo < tuning < studies, function-local imports included.

Every module of the four packages is parsed (``ast``, no import is executed) and every
``import`` / ``from ... import`` statement anywhere in it -- top level, inside functions,
under ``TYPE_CHECKING`` -- plus ``importlib.import_module("...")`` calls with a literal
name is resolved to the package it reaches. A module may import its own layer and the
layers below it, never one above.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("models", "smo", "tuning", "studies")
RANK = {name: i for i, name in enumerate(LAYERS)}


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, root: Path) -> list[tuple[int, str]]:
    """``(line, absolute module name)`` of every import in the file at ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    module = _module_name(path, root)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the package, ``level - 1`` steps up
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                name = ".".join([*base, node.module] if node.module else base)
            else:
                name = node.module or ""
            out.append((node.lineno, name))
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
            and not node.args[0].value.startswith(".")
        ):
            out.append((node.lineno, node.args[0].value))
    return out


def violations(root: Path = ROOT) -> list[str]:
    """One line per import of a higher layer: ``module (file:line) imports name``."""
    bad = []
    for layer in LAYERS:
        for path in sorted((root / layer).rglob("*.py")):
            for line, name in _imports(path, root):
                target = name.split(".")[0]
                if target in RANK and RANK[target] > RANK[layer]:
                    where = f"{path.relative_to(root)}:{line}"
                    bad.append(f"{_module_name(path, root)} ({where}) imports {name}")
    return bad


def test_no_module_imports_a_higher_layer():
    bad = violations()
    assert not bad, "lower layer imports a higher one:\n" + "\n".join(bad)


def test_the_check_sees_local_relative_and_importlib_imports(tmp_path):
    """The checker itself, on a fake tree with one violation of each kind."""
    (tmp_path / "models").mkdir()
    (tmp_path / "smo" / "sub").mkdir(parents=True)
    (tmp_path / "tuning").mkdir()
    (tmp_path / "studies").mkdir()
    (tmp_path / "models" / "a.py").write_text(
        "import numpy\nfrom . import b\n\ndef f():\n    from smo import observe\n"
    )
    (tmp_path / "models" / "b.py").write_text(
        "import importlib\nm = importlib.import_module('tuning.search')\n"
    )
    (tmp_path / "smo" / "sub" / "c.py").write_text(
        "from ..x import y\nfrom models import z\nif False:\n    import studies.cli\n"
    )
    (tmp_path / "tuning" / "d.py").write_text("from smo import q\nfrom models.m import r\n")
    (tmp_path / "studies" / "e.py").write_text("from tuning import cli\nimport models\n")
    assert violations(tmp_path) == [
        "models.a (models/a.py:5) imports smo",
        "models.b (models/b.py:2) imports tuning.search",
        "smo.sub.c (smo/sub/c.py:4) imports studies.cli",
    ]


@pytest.mark.parametrize("layer", LAYERS)
def test_every_layer_is_checked(layer):
    assert list((ROOT / layer).rglob("*.py")), f"no modules found under {layer}/"


#: the comment a function-local import must carry: ``# lazy: <one-word reason>``, the
#: reason one of :data:`REASONS` (a heavy module, start-up time, an optional package)
LAZY = re.compile(r"#\s*lazy:\s*([\w-]+)")
REASONS = {"numba", "matplotlib", "mujoco", "pandas", "scipy", "startup", "posix", "optional"}


def local_imports(root: Path = ROOT) -> list[str]:
    """Function-local imports without a ``# lazy: reason`` comment, one line each.

    Imports go at module top; a local one is allowed where the module is heavy (mujoco,
    numba, matplotlib, pandas: start-up time) or would close an import cycle, and then
    says so on its line (or the line of its closing parenthesis).
    """
    bad = []
    for layer in LAYERS:
        for path in sorted((root / layer).rglob("*.py")):
            text = path.read_text(encoding="utf-8")
            lines = text.splitlines()
            for fn in ast.walk(ast.parse(text, filename=str(path))):
                if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    continue
                for node in ast.walk(fn):
                    if not isinstance(node, (ast.Import, ast.ImportFrom)):
                        continue
                    span = lines[node.lineno - 1 : (node.end_lineno or node.lineno)]
                    found = [m.group(1) for m in map(LAZY.search, span) if m]
                    if not found or found[0] not in REASONS:
                        where = f"{path.relative_to(root)}:{node.lineno}"
                        bad.append(f"{where}: {lines[node.lineno - 1].strip()}")
    return sorted(set(bad))


def test_every_function_local_import_states_its_reason():
    bad = local_imports()
    assert not bad, "local import without '# lazy: reason':\n" + "\n".join(bad)


def test_the_local_import_check_sees_nested_and_multiline_imports(tmp_path):
    for layer in LAYERS:
        (tmp_path / layer).mkdir()
    (tmp_path / "models" / "a.py").write_text(
        "import numpy\n\n"
        "def f():\n    import pandas as pd  # lazy: startup\n    from . import b\n"
        "    def g():\n        from .c import (\n            d,\n        )\n"
        "    from .e import (\n        h,\n    )  # lazy: startup\n"
        "class K:\n    def m(self):\n        import json  # not a reason\n"
        "        import csv  # lazy: because\n"
    )
    assert local_imports(tmp_path) == [
        "models/a.py:15: import json  # not a reason",
        "models/a.py:16: import csv  # lazy: because",
        "models/a.py:5: from . import b",
        "models/a.py:7: from .c import (",
    ]
