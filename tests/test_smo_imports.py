"""smo's function-local imports: each is one of the few kept local on purpose (numba,
matplotlib, or a heavy library whose start-up time matters) and says why in one word,
``# lazy: <reason>``; everything else is imported at the top of its module."""

import ast
from pathlib import Path

SMO = Path(__file__).resolve().parents[1] / "smo"
#: the reasons a function-local import may give
REASONS = {"numba", "matplotlib", "pandas", "scipy", "posix"}


def local_imports(src: str) -> list[tuple[int, str]]:
    """``(line, reason or '')`` of every import inside a function of ``src``."""
    lines = src.splitlines()
    out = set()
    for fn in ast.walk(ast.parse(src)):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for n in ast.walk(fn):
                if isinstance(n, (ast.Import, ast.ImportFrom)):
                    text = lines[n.lineno - 1]
                    reason = text.split("# lazy:")[1].split()[0] if "# lazy:" in text else ""
                    out.add((n.lineno, reason))  # a nested function's once
    return sorted(out)


def test_every_local_import_in_smo_gives_its_reason():
    bad = []
    for path in sorted(SMO.rglob("*.py")):
        for line, reason in local_imports(path.read_text()):
            if reason not in REASONS:
                bad.append(f"{path.relative_to(SMO.parent)}:{line} ({reason or 'no reason'})")
    assert not bad, "function-local imports without an allowed '# lazy:' reason:\n" + "\n".join(bad)


def test_the_check_sees_local_imports_and_their_reasons():
    src = (
        "import os\n"
        "def f():\n"
        "    import json\n"
        "    from . import kernel  # lazy: numba\n"
        "    class C:\n"
        "        def g(self):\n"
        "            import pandas as pd  # lazy: pandas\n"
    )
    assert sorted(local_imports(src)) == [(3, ""), (4, "numba"), (7, "pandas")]
