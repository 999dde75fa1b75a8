"""Study definitions (TOML) and the report builder.

``studies.load(name_or_path, quick=False)`` reads and validates a study
(:mod:`studies.spec`, into the dataclasses of :mod:`studies.schema`); ``studies.run(spec,
out)`` builds its report folder (:mod:`studies.runner`): ``report.md``, ``figures/``,
``data/``, ``presets/``, ``study.json``. Kinds: ``paper`` (:mod:`studies.paper`),
``pareto`` (:mod:`studies.pareto`), ``robustness`` (:mod:`studies.robustness`) and
``composite``. Each kind's module has a pure ``compute(spec, ctx)`` that returns its
frames and a thin ``write(frames, report)`` that turns them into prose, CSV and PNG.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from .runner import run
    from .spec import load, names

__all__ = ["load", "names", "run"]
#: loaded on first use (PEP 562): ``smo-tune --help`` must not pay for Optuna
_LAZY = {"run": "runner", "load": "spec", "names": "spec"}


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    globals()[name] = value
    return value
