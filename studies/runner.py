"""Run a study into a report folder: dispatch on its kind, with caching and progress.

``run(spec, out)`` guards the output folder, builds every part of the study into a staging
folder through a :class:`~studies.report.Report` and swaps it in when done. Each kind's
module computes its frames (``compute(spec, ctx)``) and writes them into the report
(``write(frames, report)``). Ground truth comes from ``models.simulate`` (cached on disk
by ``models``) or from a ``.npz`` file; tuning results are cached by
:mod:`studies.pareto` under :func:`studies.cache.root`.

A study with a part other than ``paper`` (they tune or run many observers) starts the
background compile of the numba kernel first (:func:`smo.warmup.start`; nothing when numba
is missing, ``$SMO_TUNE_BACKEND=numpy`` or every core is cached); the paper part draws
meanwhile, and a part calls :meth:`Context.wait_for_kernels` before its first tuning.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from models.errors import InputError
from smo import warmup

from . import (
    paper,
    paper_report,
    pareto,
    pareto_report,
    robustness,
    robustness_report,
    tuning_runs,
)
from .context import Context
from .report import Report, staged_output
from .schema import CompositeStudy, ParetoStudy, Spec

log = logging.getLogger("studies")


#: each study kind: ``compute(spec, ctx) -> frames`` and ``write(frames, report)``
KINDS: dict[str, tuple[Callable[[Spec, Context], Any], Callable[[Any, Report], None]]] = {
    "paper": (paper.compute, paper_report.write),
    "pareto": (pareto.compute, pareto_report.write),
    "robustness": (robustness.compute, robustness_report.write),
}


def run_part(spec: Spec, report: Report, ctx: Context) -> None:
    """Build one (non-composite) study into ``report``: compute its frames, write them."""
    t0 = time.perf_counter()
    log.info("study %s (%s) ...", spec.name, spec.kind)
    if spec.kind not in KINDS:  # pragma: no cover - spec validation rules it out
        raise InputError(f"study {spec.name!r}: kind {spec.kind!r} has no runner")
    compute, write = KINDS[spec.kind]
    write(compute(spec, ctx), report)
    log.info("study %s done in %.1f s", spec.name, time.perf_counter() - t0)


def dependencies(parts: tuple[Spec, ...]) -> list[Spec]:
    """The pareto studies the parts were tuned from (``tuned_from``), each once, in order."""
    out: dict[str, Spec] = {}
    for p in parts:
        dep = getattr(p.body, "tuned_from", None)
        if dep is not None:
            out.setdefault(dep.digest, dep)
    return list(out.values())


def build_dependencies(parts: tuple[Spec, ...], ctx: Context) -> None:
    """Tune every study a part was tuned from (cached) and keep its knee presets in ctx."""
    for dep in dependencies(parts):
        if dep.digest in ctx.tuned:
            continue
        assert isinstance(dep.body, ParetoStudy)  # spec.load checks the kind
        ctx.wait_for_kernels()
        log.info("study %s: tuning the study it was tuned from, %s ...", parts[0].name, dep.name)
        ctx.tuned[dep.digest] = tuning_runs.knee_presets(dep, dep.body, ctx)


def run(spec: Spec, out: str | os.PathLike[str], *, quiet: bool = False) -> Path:
    """Build ``spec``'s report in ``out``; returns the path of ``report.md``.

    The output folder is checked before any work (another study's report is refused) and
    replaced as a whole when the study has succeeded.
    """
    t0 = time.perf_counter()
    parts = spec.body.parts if isinstance(spec.body, CompositeStudy) else (spec,)
    ctx = Context(quiet=quiet)
    with staged_output(out, spec) as stage:  # the output checked first, before any work
        if any(p.kind != "paper" for p in parts):  # the others tune or run many observers
            ctx.kernels = warmup.start()
        report = Report(stage, spec)
        build_dependencies(parts, ctx)
        if isinstance(spec.body, CompositeStudy):
            kinds = [p.kind for p in spec.body.parts]
            for part in spec.body.parts:
                # parts of one kind write files of one name: keep them apart
                report.namespace = f"{part.name}-" if kinds.count(part.kind) > 1 else ""
                with report.section(f"Part: {part.title}"):
                    if part.description:
                        report.text(part.description.strip())
                    run_part(part, report, ctx)
            report.namespace = ""
            report.extra["parts"] = [
                {"study": p.name, "spec_hash": p.digest} for p in spec.body.parts
            ]
        else:
            run_part(spec, report, ctx)
        ctx.wait_for_kernels()  # no compile left running after the study
        report.write(runtime_s=time.perf_counter() - t0)
    return Path(out) / "report.md"
