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

import dataclasses
import json
import logging
import os
import time
from pathlib import Path
from typing import Any

from models.errors import InputError
from models.trajectory import Trajectory
from smo import warmup

from . import paper, paper_report, pareto, pareto_report, robustness, robustness_report
from .report import Report, staged_output
from .schema import CompositeStudy, Source, Spec

log = logging.getLogger("studies")


@dataclasses.dataclass
class Context:
    """What a study part needs besides its spec: progress switches and loaded data."""

    quiet: bool = False
    trajectories: dict[Any, Trajectory] = dataclasses.field(default_factory=dict)
    #: the background compile of the numba kernel, if one was started (:func:`run`)
    kernels: warmup.WarmUp | None = None

    def wait_for_kernels(self, timeout: float = 120.0) -> None:
        """Wait (at most ``timeout`` s, once) for the background compile of the numba
        kernel, so that tuning loads every core instead of compiling it. Call before the
        first tuning; a no-op without a warm-up; a failed or late one is only logged."""
        if self.kernels is not None:
            self.kernels.wait(timeout)

    def progress(self, iterable: Any = None, **kw: Any) -> Any:
        """A tqdm bar on stderr (disabled with ``-q``)."""
        from tqdm.auto import tqdm

        return tqdm(iterable, disable=self.quiet, leave=False, dynamic_ncols=True, **kw)

    def trajectory(self, src: Source) -> Trajectory:
        """The ground truth of a source (simulated and disk-cached, or read from file)."""
        key = (
            src.scenario,
            str(src.trajectory),
            src.dt,
            src.seed,
            src.t_end,
            json.dumps(src.overrides, sort_keys=True, default=str),  # lists: phases, path
        )
        if key in self.trajectories:
            return self.trajectories[key]
        if src.trajectory is not None:
            tr = Trajectory.load(src.trajectory)
        else:
            from models.rollout import simulate  # MuJoCo: loaded only when needed

            assert src.scenario is not None  # a Source has a scenario or a trajectory
            t0 = time.perf_counter()
            log.info(
                "simulating %s (dt %g s%s) ...",
                src.scenario,
                src.dt,
                "".join(f", {k}={v}" for k, v in src.overrides.items()),
            )
            tr = simulate(src.scenario, dt=src.dt, seed=src.seed, **src.overrides)
            log.info(
                "  %s: %.0f s of ground truth in %.1f s",
                src.scenario,
                tr.duration,
                time.perf_counter() - t0,
            )
        if src.t_end is not None:
            n = int((tr.t <= tr.t[0] + src.t_end).sum())
            if n < 2:
                raise InputError(
                    f"t_end = {src.t_end} s leaves fewer than 2 samples of {src.label}"
                )
            tr = tr.slice(0, n)
        self.trajectories[key] = tr
        return tr


def run_part(spec: Spec, report: Report, ctx: Context) -> None:
    """Build one (non-composite) study into ``report``: compute its frames, write them."""
    t0 = time.perf_counter()
    log.info("study %s (%s) ...", spec.name, spec.kind)
    if spec.kind == "paper":
        paper_report.write(paper.compute(spec, ctx), report)
    elif spec.kind == "pareto":
        pareto_report.write(pareto.compute(spec, ctx), report)
    elif spec.kind == "robustness":
        robustness_report.write(robustness.compute(spec, ctx), report)
    else:  # pragma: no cover - spec validation rules it out
        raise InputError(f"study {spec.name!r}: kind {spec.kind!r} has no runner")
    log.info("study %s done in %.1f s", spec.name, time.perf_counter() - t0)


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
        if isinstance(spec.body, CompositeStudy):
            for part in spec.body.parts:
                with report.section(f"Part: {part.title}"):
                    if part.description:
                        report.text(part.description.strip())
                    run_part(part, report, ctx)
            report.extra["parts"] = [
                {"study": p.name, "spec_hash": p.digest} for p in spec.body.parts
            ]
        else:
            run_part(spec, report, ctx)
        ctx.wait_for_kernels()  # no compile left running after the study
        report.write(runtime_s=time.perf_counter() - t0)
    return Path(out) / "report.md"
