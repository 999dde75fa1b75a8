"""A pareto study's tuning runs: one Optuna study per estimator, cached, run side by side.

An *estimator* is an observer under a scheme (``fosmo``, ``sosmo-implicit``, ``kalman``,
...; :func:`studies.schema.estimator_label`). :func:`tune_all` runs (or reuses) the
tuning study of each estimator of a :class:`~studies.schema.ParetoStudy`
(``tuning.tune.tune``: the search and its baselines with several seeds, the fronts and
presets, every front point scored on the test suite), each into its own folder under
``$SMO_TUNE_CACHE/studies/`` keyed by :func:`cache_key` -- the study settings, the
content of its suites and the code of :data:`CODE` -- so a rerun reuses it, a change
recomputes it and an interrupted run continues from its journal. With several cores the
estimators tune in child processes; :func:`load_cases` simulates the test suite in a
child while the training suite simulates. :func:`read_result` reads a finished folder
back as an :class:`ObserverResult`.

A cached result is trusted only when :func:`check_cached` finds it whole (``done.json``
parses and has its keys, every file it names is a plain file inside the folder, the
trials table holds the budget the key promises); a damaged one is recomputed from its
journal, with one warning. A run holds an ``flock`` on each estimator's folder while it
tunes and reads it (:func:`_locked`), so two runs of one study on one cache take turns
instead of tuning one journal as two workers.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import fcntl
import json
import logging
import multiprocessing
import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from models.fileio import atomic_path, write_text
from models.trajectory import Trajectory
from smo import presets as presets_mod
from smo.presets import Preset
from tuning.study import StudyConfig
from tuning.suite import Suite
from tuning.suite_file import load as load_suite
from tuning.tune import tune

from . import cache
from .context import Context
from .schema import ParetoStudy, Source, Spec, estimator_label

if TYPE_CHECKING:
    import pandas as pd

log = logging.getLogger("studies")

#: the packages whose code a tuning result depends on (part of its cache key)
CODE = ("models", "smo", "tuning")


@dataclasses.dataclass
class ObserverResult:
    """One estimator's tuning outputs (observer x scheme), as read back from its cache
    folder; ``gap`` is ``generalisation.csv`` (every front point on train and test),
    None without a test suite or a front."""

    observer: str
    folder: Path
    trials: pd.DataFrame
    front: pd.DataFrame
    baseline: pd.DataFrame | None
    hypervolume: dict[str, Any]
    presets: dict[str, Path]
    cached: bool
    scheme: str = "euler"
    gap: pd.DataFrame | None = None
    closest: str = ""
    form: str = "plain"

    @property
    def label(self) -> str:
        """``"sosmo"``, ``"sosmo-implicit"``, ``"kalman"``, ``"sosmo-ff"``."""
        return estimator_label(self.observer, self.scheme, self.form)


@dataclasses.dataclass
class Cases:
    """The ground truth of a study: training cases and (optionally) test cases, each a
    suite (its sensors and observer models) or a plain list of scenarios (ideal sensor,
    exact model: ``suite`` None)."""

    train: dict[str, Trajectory]
    train_suite: Suite | None = None
    test: dict[str, Trajectory] | None = None
    test_suite: Suite | None = None


def load_cases(body: ParetoStudy, ctx: Context, *, workers: int = 1) -> Cases:
    """Simulate (or read from the disk cache) the study's suites or scenarios.

    With ``workers > 1`` and both suites to simulate, the test suite is simulated in a
    child process (:func:`_child_pool`) while this one simulates the training suite;
    both land in the disk cache, so the result is the same.
    """
    test = load_suite(body.test_suite) if body.test_suite is not None else None
    pending = None
    if body.suite is None:
        trajs = {}
        for name in ctx.progress(body.scenarios, desc="ground truth", unit="scenario"):
            src = Source.of(name, dt=body.dt, t_end=body.t_end)
            trajs[src.label] = ctx.trajectory(src)
        out = Cases(trajs)
    else:
        train = load_suite(body.suite)
        log.info("suite %s: %d cases", train.name, len(train.cases))
        pool = None
        if workers > 1 and test is not None and test.uncached() and train.uncached():
            log.info("test suite %s: simulated in a child process meanwhile", test.name)
            pool = _child_pool(1)
            pending = pool.submit(_simulate_suite, str(body.test_suite))
        try:
            out = Cases(train.trajectories(progress=not ctx.quiet), train)
            if pending is not None:
                pending.result()
        finally:
            if pool is not None:
                pool.shutdown(cancel_futures=True)
    if test is not None:
        log.info("test suite %s: %d cases", test.name, len(test.cases))
        out.test, out.test_suite = test.trajectories(progress=not ctx.quiet), test
    return out


def _child_pool(n: int) -> concurrent.futures.ProcessPoolExecutor:
    """``n`` fresh worker processes (``spawn``: this process runs threads, which a
    ``fork`` would copy mid-flight); they inherit the environment (cache folder,
    backend) and ``sys.path``."""
    return concurrent.futures.ProcessPoolExecutor(
        n, mp_context=multiprocessing.get_context("spawn")
    )


def _simulate_suite(suite: str) -> int:
    """A child's job: simulate a suite into the disk cache; the number of cases."""
    return len(load_suite(suite).trajectories())


def cache_key(
    spec: Spec, body: ParetoStudy, observer: str, scheme: str = "euler", form: str = "plain"
) -> str:
    """Hash of everything one estimator's tuning result depends on: the observer, scheme
    and form, the study's name and settings (not its observer, scheme, form or baseline
    preset lists), the content of its suites and the code of :data:`CODE`."""
    fields = dataclasses.asdict(body)
    for k in ("observers", "baseline_presets", "schemes", "workers", "forms"):
        fields.pop(k)
    for k in ("suite", "test_suite"):
        if fields[k] is not None:
            fields[k] = load_suite(fields[k]).identity()  # the cases, not the file name
    return cache.key(
        {
            "observer": observer,
            **({"scheme": scheme} if scheme != "euler" else {}),
            **({"form": form} if form != "plain" else {}),
            "study": spec.name,
            "fields": fields,
            "code": cache.code_hash(*CODE),
        }
    )


def study_config(
    spec: Spec, body: ParetoStudy, observer: str, scheme: str, cases: Cases, form: str = "plain"
) -> StudyConfig:
    """The :class:`tuning.study.StudyConfig` of one estimator's tuning study."""
    return StudyConfig(
        observer=observer,
        scenarios=tuple(cases.train),
        sampler=body.sampler,
        seed=body.seed,
        nrmse_limit=body.nrmse_max,
        batch=body.batch,
        study_name=f"{spec.name}-{estimator_label(observer, scheme, form)}",
        init=body.init,
        scheme=scheme,
        form=form,
        suite=cases.train_suite,
        aggregate=body.aggregate,
    )


def result_folder(
    spec: Spec, body: ParetoStudy, observer: str, scheme: str = "euler", form: str = "plain"
) -> Path:
    """The cache folder of one estimator's tuning result (``done.json`` when finished)."""
    key = cache_key(spec, body, observer, scheme, form)
    label = estimator_label(observer, scheme, form)
    return cache.folder("studies", f"{spec.name}-{label}-{key}")


#: a preset file name in ``done.json`` (one plain name inside ``presets/``)
_PRESET_FILE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*\.toml")


def check_cached(folder: Path, body: ParetoStudy) -> str | None:
    """What is wrong with the finished result in ``folder``, ``None`` if it is whole.

    Checks that ``done.json`` parses and has its keys, that every preset it names is a
    plain file in ``folder/presets`` (no symlink, no ``..``), and that the trials table
    holds ``body.trials`` trials for each search seed, as the cache key promises.
    """
    import pandas as pd  # lazy: startup

    def plain(f: Path) -> bool:  # a regular file inside the folder, not a symlink
        return (
            f.is_file()
            and not f.is_symlink()
            and Path(os.path.realpath(f)).is_relative_to(os.path.realpath(folder))
        )

    if not plain(folder / "done.json"):
        return "done.json is not a plain file"
    try:
        info = json.loads((folder / "done.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return f"done.json does not parse: {exc}"
    if not isinstance(info, dict) or not {"presets", "hypervolume"} <= set(info):
        return "done.json lacks 'presets' or 'hypervolume'"
    presets, hv = info["presets"], info["hypervolume"]
    if not isinstance(presets, dict) or not isinstance(hv, dict):
        return "done.json: 'presets' and 'hypervolume' must be tables"
    for k, v in presets.items():
        if not (isinstance(v, str) and _PRESET_FILE.fullmatch(v) and plain(folder / "presets" / v)):
            return f"done.json: preset {k!r} is not a file in presets/ ({v!r})"
    for f in (
        "trials-frame.csv",
        "pareto.csv",
        "baseline.csv",
        "generalisation.csv",
        "pareto.png",
        "generalisation.png",
    ):
        if os.path.lexists(folder / f) and not plain(folder / f):
            return f"{f} is not a plain file"
    try:
        trials = pd.read_csv(folder / "trials-frame.csv")
    except (OSError, ValueError) as exc:  # missing, empty, damaged
        return f"trials-frame.csv does not read: {exc}"
    seeds = body.seeds if body.random_sweep else 1
    per_seed = trials.groupby("seed").size() if {"seed", "preset"} <= set(trials) else None
    if per_seed is None or len(per_seed) != seeds or (per_seed != body.trials).any():
        return (
            f"trials-frame.csv holds {len(trials)} trials, not {body.trials} for each of "
            f"{seeds} seed(s)"
        )
    return None


def _cached(folder: Path, body: ParetoStudy, label: str) -> bool:
    """Whether ``folder`` holds a finished result to reuse; a damaged one (see
    :func:`check_cached`) loses its ``done.json``, so it is recomputed, and is named in
    one warning."""
    if not os.path.lexists(folder / "done.json"):
        return False
    problem = check_cached(folder, body)
    if problem is None:
        log.info("tuning %s: cached (%s)", label, folder)
        return True
    log.warning(
        "tuning %s: the cached result in %s is damaged (%s); recomputing", label, folder, problem
    )
    (folder / "done.json").unlink()
    return False


@contextlib.contextmanager
def _locked(folder: Path, label: str) -> Iterator[None]:
    """Hold an ``flock`` on an estimator's cache ``folder`` (made if missing); another
    run of the same study holding it is waited for, with one info line."""
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            log.info("tuning %s: another run is tuning %s; waiting for it", label, folder)
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # the lock goes with the descriptor (and with a dead process)


def tune_observer(
    spec: Spec,
    body: ParetoStudy,
    observer: str,
    cases: Cases,
    ctx: Context,
    scheme: str = "euler",
    form: str = "plain",
) -> ObserverResult:
    """Run (or reuse from cache) the tuning study of one estimator."""
    folder = result_folder(spec, body, observer, scheme, form)
    label = estimator_label(observer, scheme, form)
    with _locked(folder, label):
        cached = _cached(folder, body, label)
        if not cached:
            ctx.wait_for_kernels()
            config = study_config(spec, body, observer, scheme, cases, form)
            _tune(config, body, cases, folder, ctx)
        return read_result(folder, observer, cached=cached, scheme=scheme, form=form)


def tune_all(
    spec: Spec, body: ParetoStudy, cases: Cases, ctx: Context, *, workers: int = 1
) -> list[ObserverResult]:
    """:func:`tune_observer` for every estimator of the study, in its order.

    With ``workers > 1`` and more than one estimator to tune, they run in that many
    child processes (each estimator's study is seeded and stored on its own, so the
    results are those of a serial run; the kernel is compiled first, by the warm-up,
    so the children only load it). A failure in any child is raised here.
    """
    folders = {k: result_folder(spec, body, *k) for k in body.estimators}
    with contextlib.ExitStack() as held:
        for k, f in sorted(folders.items(), key=lambda kv: kv[1]):  # one order: no deadlock
            held.enter_context(_locked(f, estimator_label(*k)))
        return _tune_all(spec, body, cases, ctx, folders, workers)


def _tune_all(
    spec: Spec,
    body: ParetoStudy,
    cases: Cases,
    ctx: Context,
    folders: dict[tuple[str, str, str], Path],
    workers: int,
) -> list[ObserverResult]:
    """:func:`tune_all` with its folders locked (keyed by ``(observer, scheme, form)``)."""
    cached = {k: _cached(f, body, estimator_label(*k)) for k, f in folders.items()}
    todo = [k for k, done in cached.items() if not done]
    if workers > 1 and len(todo) > 1:
        ctx.wait_for_kernels()
        n = min(workers, len(todo))
        log.info("tuning %d estimators in %d processes", len(todo), n)
        with _child_pool(n) as pool:
            level = logging.getLogger().getEffectiveLevel()
            futures = [pool.submit(_tune_child, spec, body, *k, folders[k], level) for k in todo]
            bar = ctx.progress(total=len(futures), desc="estimators tuned", unit="estimator")
            try:
                for f in concurrent.futures.as_completed(futures):
                    f.result()
                    bar.update()
            except BaseException:
                for f in futures:
                    f.cancel()
                raise
            finally:
                bar.close()
    out = []
    for (o, s, form), folder in folders.items():
        done = cached[(o, s, form)]
        if not done and not (folder / "done.json").is_file():  # here, in turn
            ctx.wait_for_kernels()
            _tune(study_config(spec, body, o, s, cases, form), body, cases, folder, ctx)
        out.append(read_result(folder, o, cached=done, scheme=s, form=form))
    return out


def knee_presets(spec: Spec, body: ParetoStudy, ctx: Context) -> dict[str, Preset]:
    """The knee preset of every estimator of a pareto study (tuned, or read from cache),
    by preset name; an estimator without a feasible point has none."""
    workers = body.workers or os.cpu_count() or 1
    cases = load_cases(body, ctx, workers=workers)
    out = {}
    for res in tune_all(spec, body, cases, ctx, workers=workers):
        knee = res.presets.get("knee")
        if knee is not None and knee.is_file():
            p = presets_mod.load(knee)
            out[p.name] = p
    return out


def _tune_child(
    spec: Spec,
    body: ParetoStudy,
    observer: str,
    scheme: str,
    form: str,
    folder: Path,
    level: int = logging.WARNING,
) -> None:
    """A child's job: one estimator's tuning into its cache ``folder`` (the cases from
    the disk cache the parent filled). Its log goes to stderr at the parent's level,
    warnings (e.g. "no feasible trial") and up only."""
    logging.basicConfig(level=max(level, logging.WARNING), format="%(message)s")
    ctx = Context(quiet=True)
    cases = load_cases(body, ctx)
    _tune(study_config(spec, body, observer, scheme, cases, form), body, cases, folder, ctx)


def _tune(config: StudyConfig, body: ParetoStudy, cases: Cases, folder: Path, ctx: Context) -> None:
    """``tuning.tune.tune`` into ``folder``, then its trials frame and ``done.json``."""
    where = f"suite {config.suite.name}" if config.suite else ", ".join(cases.train)
    log.info(
        "tuning %s (scheme %s, form %s): %d trials on %s (batch %d, %s) -> %s",
        config.observer,
        config.scheme,
        config.form,
        body.trials,
        where,
        body.batch,
        body.sampler,
        folder,
    )
    out = tune(
        config,
        body.trials,
        folder,
        trajectories=cases.train,
        baseline=body.random_sweep,
        seeds=body.seeds,
        test_suite=cases.test_suite,
        test_trajectories=cases.test,
        progress=not ctx.quiet,
    )
    with atomic_path(folder / "trials-frame.csv") as tmp:
        out.trials.to_csv(tmp, index=False)
    done = {
        "presets": {k: str(v.name) for k, v in out.presets.items()},
        "hypervolume": out.hypervolume,
        "seconds": out.result.seconds,
        "closest": out.closest,
    }
    write_text(folder / "done.json", json.dumps(done, indent=2, default=str) + "\n")


def read_result(
    folder: Path, observer: str, *, cached: bool, scheme: str = "euler", form: str = "plain"
) -> ObserverResult:
    """An estimator's tuning outputs from its (finished) folder."""
    import pandas as pd  # lazy: startup

    info = json.loads((folder / "done.json").read_text())
    trials = pd.read_csv(
        folder / "trials-frame.csv", keep_default_na=False, na_values=["", "nan", "NaN"]
    )
    trials["preset"] = trials["preset"].astype(str).replace("nan", "")

    def optional(name: str) -> pd.DataFrame | None:
        f = folder / name
        if not f.is_file():
            return None
        return pd.read_csv(f, keep_default_na=False, na_values=["", "nan", "NaN"])

    front = optional("pareto.csv")
    presets = {k: folder / "presets" / v for k, v in info["presets"].items()}
    return ObserverResult(
        observer,
        folder,
        trials,
        front if front is not None else trials.iloc[0:0],
        optional("baseline.csv"),
        info["hypervolume"],
        presets,
        cached,
        scheme,
        optional("generalisation.csv"),
        info.get("closest", ""),
        form,
    )
