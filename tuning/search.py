"""The Optuna study: samplers, batched ask/tell, storages, paper presets, resume.

One loop (:func:`run_study`): ask a population of ``batch`` trials, suggest their gains
from the :class:`~tuning.space.SearchSpace`, evaluate the whole population with one
``smo.observe`` call per scenario (:class:`~tuning.objective.Evaluator`), set the two
constraints with :meth:`optuna.trial.Trial.set_constraint` and tell the two objectives.
Everything Optuna needs to resume is in the storage; nothing is kept elsewhere.

Storages (``--storage``)
------------------------
* a file path (default ``DIR/journal.log``): Optuna's journal file, crash-safe and shared
  by several processes on one machine. It is opened with ``SyncOnFinishBackend``:
  Optuna's :class:`~optuna.storages.journal.JournalFileBackend` with two changes:
  (i) it calls ``fsync`` only for records that change the study and, once per batch
  (:func:`group_commit`), for the trials the batch finished, not for every record
  (measured: fsync was ~80 % of the per-trial cost on this machine). Every record is
  still written to the file (``os.write`` under the lock) before the call returns, so a
  killed process (SIGKILL) loses nothing that was told; after a power cut the journal
  holds every batch whose commit returned (an ``fsync`` flushes the file's earlier
  records too), so at most the last batch is lost; (ii) its lock is an ``fcntl.flock``
  on the journal (``FlockLock``), which the kernel releases when a process dies, where
  Optuna's symlink lock left behind by a killed worker stalls the others for its 30 s
  grace period. All workers on one journal
  must use smo-tune (they all take the same flock); on NFS use an RDB URL. The file
  format is Optuna's own (``optuna-dashboard FILE`` and ``JournalFileBackend`` read it).
* ``:memory:`` -- in-memory (tests, throw-away runs);
* any Optuna RDB URL (``sqlite:///x.db``, ``postgresql://...``): workers on many machines.

A study carries its identity in ``user_attrs["smo_tune"]`` (observer, search space,
scenarios, NRMSE limit, objectives, the observer's initial state ``init``); opening it
with other settings, or a study of the same name with other directions, is refused
with :class:`~models.errors.InputError`.

``n_trials`` is the study's target: a run asks trials until the study holds
``n_trials`` COMPLETE ones (all workers together), so rerunning the same command after
a crash resumes, and a larger ``--trials`` extends the study. Several workers may
overshoot by at most one batch each.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import socket
import time
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from models.errors import InputError

from .objective import (
    CONSTRAINTS,
    DEFAULT_NRMSE_LIMIT,
    DEFAULT_SCENARIOS,
    OBJECTIVES,
    Evaluator,
    check_init,
    load_scenarios,
)
from .space import SearchSpace, settings_from_params

log = logging.getLogger(__name__)

SAMPLERS: tuple[str, ...] = ("nsga2", "tpe", "gp", "random")
#: Trials per ask/evaluate/tell round = NSGA-II population. The observer's cost per call
#: is mostly per time step, so larger batches are cheaper per trial (bench_tune.py:
#: 100 gives ~1.5x the trials/s of 50 at the same 2000-trial hypervolume).
DEFAULT_BATCH = 100
MEMORY = ":memory:"
#: Key of the study user attribute that records what the study searches.
ATTR = "smo_tune"
FORMAT_VERSION = 1


# -- storage ---------------------------------------------------------------------------
def _journal_backend_class():
    import fcntl

    from optuna.storages.journal import JournalFileBackend
    from optuna.storages.journal._file import BaseJournalFileLock
    from optuna.storages.journal._storage import JournalOperation
    from optuna.trial import TrialState

    study_ops = {
        JournalOperation.CREATE_STUDY,
        JournalOperation.DELETE_STUDY,
        JournalOperation.SET_STUDY_USER_ATTR,
        JournalOperation.SET_STUDY_SYSTEM_ATTR,
    }
    finished = {int(s) for s in TrialState if s.is_finished()}

    class FlockLock(BaseJournalFileLock):
        """An exclusive ``fcntl.flock`` on the journal file itself.

        The kernel drops it when its process dies, so a worker killed while writing
        never leaves a stale lock (Optuna's symlink lock would make the next worker wait
        out its 30 s grace period). Local file systems only (NFS: use an RDB URL).
        """

        def __init__(self, file_path: str) -> None:
            self._path = file_path
            self._fd: int | None = None

        def acquire(self) -> bool:
            fd = os.open(self._path, os.O_RDWR | os.O_CREAT | os.O_APPEND, 0o644)
            fcntl.flock(fd, fcntl.LOCK_EX)
            self._fd = fd
            return True

        def release(self) -> None:
            fd, self._fd = self._fd, None
            if fd is None:
                raise RuntimeError("journal lock released without being held")
            try:
                fcntl.flock(fd, fcntl.LOCK_UN)
            finally:
                os.close(fd)

    class SyncOnFinishBackend(JournalFileBackend):
        """Optuna's journal file backend (same file format) with a :class:`FlockLock`
        and ``fsync`` only for records that finish a trial or change the study; inside
        :meth:`group_commit` the finishing records of a batch share one ``fsync`` at its
        end (see the module docstring)."""

        def __init__(self, file_path: str) -> None:
            self._flock = FlockLock(file_path)
            self._deferred: int | None = None  # finishing records awaiting the commit
            super().__init__(file_path, lock_obj=self._flock)

        def append_logs(self, logs: list[dict[str, Any]]) -> None:
            data = ("\n".join(_json_dumps(r) for r in logs) + "\n").encode("utf-8")
            study = any(r.get("op_code") in study_ops for r in logs)
            finishing = any(
                r.get("state") is not None and int(r["state"]) in finished for r in logs
            )
            self._flock.acquire()
            try:
                fd = self._flock._fd
                view = memoryview(data)
                while view:  # O_APPEND: each write lands at the end of the file
                    view = view[os.write(fd, view) :]
                if study or (finishing and self._deferred is None):
                    os.fsync(fd)
                elif finishing:
                    self._deferred += 1
            finally:
                self._flock.release()

        @contextlib.contextmanager
        def group_commit(self) -> Iterator[None]:
            """Defer the ``fsync`` of finishing records to one at the end of the block."""
            outer = self._deferred is not None
            if not outer:
                self._deferred = 0
            try:
                yield
            finally:
                if not outer:
                    pending, self._deferred = self._deferred, None
                    if pending:
                        fd = os.open(self._file_path, os.O_RDONLY)
                        try:
                            os.fsync(fd)
                        finally:
                            os.close(fd)

    return SyncOnFinishBackend


def group_commit(storage):
    """Context manager: one ``fsync`` for all trials finished inside it, when ``storage``
    is a smo-tune journal file (a no-op for other storages)."""
    backend = getattr(storage, "_backend", None)
    if backend is not None and hasattr(backend, "group_commit"):
        return backend.group_commit()
    return contextlib.nullcontext()


def _json_dumps(record: dict[str, Any]) -> str:
    import json

    return json.dumps(record, separators=(",", ":"))


def open_storage(spec: str | os.PathLike[str] | None, *, default: Path | None = None):
    """Open an Optuna storage from ``--storage``.

    Parameters
    ----------
    spec : ``None`` (use ``default``), ``":memory:"``, an RDB URL (``scheme://...``) or a
        journal file path.
    default : journal file path used when ``spec`` is ``None``.

    Returns
    -------
    ``(storage, description)`` -- an ``optuna.storages.BaseStorage`` and the string to
    show the user (the path or URL).
    """
    import optuna

    if spec is None:
        if default is None:
            raise InputError("--storage: no storage given and no default path")
        spec = default
    spec = str(spec)
    if spec in (MEMORY, "memory"):
        return optuna.storages.InMemoryStorage(), MEMORY
    if "://" in spec:
        try:
            return optuna.storages.RDBStorage(spec), spec
        except Exception as exc:  # sqlalchemy raises many types; all mean "cannot open"
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise InputError(
                f"--storage: cannot open database {spec!r} ({first}); valid: a journal file "
                "path, ':memory:' or an RDB URL such as sqlite:///study.db"
            ) from None
    path = Path(spec)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        backend = _journal_backend_class()(str(path))
        return optuna.storages.JournalStorage(backend), str(path)
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise InputError(
            f"--storage: cannot open journal file {spec!r} ({type(exc).__name__}: {exc}); "
            "valid: a writable journal file path, ':memory:' or an RDB URL"
        ) from None


# -- samplers --------------------------------------------------------------------------
def make_sampler(name: str, *, seed: int | None = 0, population: int = DEFAULT_BATCH):
    """The Optuna sampler ``name`` (one of :data:`SAMPLERS`), seeded.

    ``nsga2`` uses ``population_size = population`` (one batch is one generation) and SBX
    crossover;
    ``tpe`` uses the constant liar (a batch is asked before any result is told); ``gp``
    needs ``torch``.
    """
    import optuna

    if name == "nsga2":
        # SBX, NSGA-II's own crossover for real-coded genes (Deb 2002), applied by Optuna in
        # the log-transformed space; it beat Optuna's default uniform crossover on the
        # chicanes at 2000 trials (hypervolume vs the same random sweep, both observers)
        with warnings.catch_warnings():  # SBXCrossover is marked experimental
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            crossover = optuna.samplers.nsgaii.SBXCrossover()
        return optuna.samplers.NSGAIISampler(
            population_size=max(2, population), seed=seed, crossover=crossover
        )
    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed, constant_liar=True, multivariate=True)
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    if name == "gp":
        try:
            import torch  # noqa: F401
        except ImportError:
            raise InputError(
                "--sampler gp needs torch (pip install torch); valid without it: nsga2, tpe, random"
            ) from None
        return optuna.samplers.GPSampler(seed=seed)
    raise InputError(f"unknown sampler {name!r}; valid: {', '.join(SAMPLERS)}")


# -- the study -------------------------------------------------------------------------
@dataclasses.dataclass
class StudyConfig:
    """Everything that defines one tuning study (the CLI flags of ``smo-tune tune``).

    ``space`` defaults to ``SearchSpace.default(observer, split)``; ``study_name`` to
    :func:`default_study_name`; ``storage`` to a journal file (see :func:`open_storage`);
    ``init`` (the observer's initial state for every trial, a name of ``smo.INITS``) to
    the init the observer's paper presets declare (:func:`tuning.objective.default_init`:
    ``"finite-difference"`` for FOSMO, ``"paper"`` for SOSMO).
    """

    observer: str = "fosmo"
    scenarios: tuple[str, ...] = DEFAULT_SCENARIOS
    split: str = "shared"
    space: SearchSpace | None = None
    sampler: str = "nsga2"
    seed: int | None = 0
    nrmse_limit: float = DEFAULT_NRMSE_LIMIT
    batch: int = DEFAULT_BATCH
    study_name: str | None = None
    storage: str | None = None
    require_convergence: bool = True
    init: str | None = None

    def __post_init__(self) -> None:
        self.scenarios = tuple(self.scenarios)
        self.init = check_init(self.init, self.observer)
        if self.space is None:
            self.space = SearchSpace.default(self.observer, self.split)
        elif self.space.observer != self.observer or self.space.split != self.split:
            raise InputError("space does not match observer/split")
        if self.sampler not in SAMPLERS:
            raise InputError(f"unknown sampler {self.sampler!r}; valid: {', '.join(SAMPLERS)}")
        if int(self.batch) < 1:
            raise InputError(f"--batch must be an integer >= 1, got {self.batch}")
        if not (np.isfinite(self.nrmse_limit) and self.nrmse_limit > 0):
            raise InputError(f"--nrmse-limit must be a percentage > 0, got {self.nrmse_limit}")
        if self.study_name is None:
            self.study_name = default_study_name(self.observer, self.split, self.scenarios)

    def identity(self) -> dict[str, Any]:
        """What a study must match to be continued (stored in ``user_attrs["smo_tune"]``)."""
        return {
            "format": FORMAT_VERSION,
            "space": self.space.to_dict(),
            "scenarios": list(self.scenarios),
            "nrmse_limit": float(self.nrmse_limit),
            "objectives": list(OBJECTIVES),
            "constraints": list(CONSTRAINTS),
            "require_convergence": bool(self.require_convergence),
            "init": self.init,
        }


def default_study_name(observer: str, split: str, scenarios: Sequence[str]) -> str:
    """``fosmo-chicane-60_chicane-80`` (``-front-rear`` added for the split space)."""
    names = [Path(s).stem if s.endswith(".npz") else s for s in scenarios]
    base = f"{observer}-{'_'.join(names)}"
    return base if split == "shared" else f"{base}-{split}"


def _describe_identity(ident: Mapping[str, Any]) -> str:
    sp = SearchSpace.from_dict(ident["space"])
    conv = "" if ident.get("require_convergence", True) else ", unconverged allowed"
    return (
        f"{sp.describe()}; scenarios {','.join(ident['scenarios'])}; nrmse limit "
        f"{ident['nrmse_limit']:g} %{conv}; init {_stored_init(ident)}"
    )


def _stored_init(ident: Mapping[str, Any]) -> str:
    """The init of a stored identity; studies made before ``init`` was recorded ran every
    trial with ``smo.observe``'s default, ``"paper"``."""
    return str(ident.get("init", "paper"))


def open_study(config: StudyConfig, storage, *, sampler=None):
    """Create the study, or load it and check it searches the same thing.

    Raises
    ------
    InputError
        If a study named ``config.study_name`` exists with other directions, without the
        ``smo_tune`` record, or with another observer, space, scenario set or limit.
    """
    import optuna

    sampler = sampler or make_sampler(config.sampler, seed=config.seed, population=config.batch)
    directions = ["minimize"] * len(OBJECTIVES)
    name = config.study_name
    exists = name in {s.study_name for s in storage.get_all_studies()}
    if exists:
        study = optuna.load_study(study_name=name, storage=storage, sampler=sampler)
        got = [d.name.lower() for d in study.directions]
        if got != directions:
            raise InputError(
                f"study {name!r} exists with directions {got}; this search needs "
                f"{directions} ({', '.join(OBJECTIVES)}): use another --study-name"
            )
    else:
        try:
            study = optuna.create_study(
                storage=storage,
                study_name=name,
                sampler=sampler,
                directions=directions,
                load_if_exists=True,
            )
        except Exception as exc:
            raise InputError(f"--storage: cannot create study {name!r}: {exc}") from None
    want = config.identity()
    have = study.user_attrs.get(ATTR)
    if have is not None and "init" not in have:
        have = {**have, "init": _stored_init(have)}
    if have is None:
        if study.get_trials(deepcopy=False):
            raise InputError(
                f"study {name!r} exists but was not made by smo-tune tune (no {ATTR!r} "
                "record): use another --study-name"
            )
        study.set_user_attr(ATTR, want)
        study.set_user_attr("objective_names", list(OBJECTIVES))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            study.set_metric_names(list(OBJECTIVES))
    elif have != want and {**have, "init": want["init"]} == want:
        raise InputError(
            f"study {name!r} was run with init {_stored_init(have)!r} (observer initial "
            f"state); refusing to mix it with init {want['init']!r}: pass --init "
            f"{_stored_init(have)} to continue it, or use another --study-name"
        )
    elif have != want:
        raise InputError(
            f"study {name!r} searches {_describe_identity(have)}; refusing to mix it with "
            f"{_describe_identity(want)}: use the same settings or another --study-name"
        )
    return study


# -- stale trials and presets ----------------------------------------------------------
def worker_id() -> str:
    """``host:pid`` of this process (recorded on each trial it asks)."""
    return f"{socket.gethostname()}:{os.getpid()}"


#: A RUNNING trial without a ``worker`` record older than this [s] is an orphan.
ORPHAN_AGE = 600.0


def _owner_state(trial) -> str:
    """``"alive"``, ``"dead"`` or ``"unknown"`` for the process that asked ``trial``."""
    w = str(trial.user_attrs.get("worker", ""))
    h, _, pid = w.rpartition(":")
    if not w or not pid.isdigit():
        return "unknown"
    if h != socket.gethostname():
        return "alive"  # another machine: trust it (Optuna's heartbeat is RDB-only)
    return "alive" if _alive(int(pid)) else "dead"


def fail_dead_trials(study) -> list[int]:
    """Mark as FAIL the RUNNING trials whose process is gone.

    A process killed mid-batch leaves its asked trials RUNNING. Each trial records
    ``worker = host:pid`` right after it is asked; trials of this host whose pid is gone
    are failed, trials of other hosts are left alone, and a trial killed before its
    record was written (one storage write wide) is failed once older than
    :data:`ORPHAN_AGE`. Returns the numbers of the trials failed.
    """
    import datetime

    from optuna.trial import TrialState

    failed = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        owner = _owner_state(t)
        if owner == "unknown":
            start = t.datetime_start
            now = datetime.datetime.now(start.tzinfo) if start else None
            age = (now - start).total_seconds() if start else 0.0
            if age < ORPHAN_AGE:
                continue
        elif owner == "alive":
            continue
        study.tell(t.number, state=TrialState.FAIL, skip_if_finished=True)
        failed.append(t.number)
    if failed:
        log.info("marked %d trials of dead workers as FAIL", len(failed))
    return failed


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def paper_presets(observer: str) -> list[str]:
    """Names of the paper's presets for ``observer`` under the euler scheme, the one
    tuning evaluates (``paper-fosmo-60``, ...; not ``paper-fosmo-60-implicit``)."""
    try:
        from smo import presets
    except ImportError:
        return []
    names = [n for n in presets.names() if n.startswith(f"paper-{observer}-")]
    return sorted(n for n in names if presets.load(n).scheme == "euler")


def preset_params(space: SearchSpace, preset, traj) -> dict[str, float]:
    """The point of ``space`` that is ``preset`` (an ``smo.presets.Preset``).

    FOSMO presets given by ``zeta`` map exactly (the space searches ``zeta``); a preset
    given by ``lambda3`` is mapped through ``zeta = sqrt(lambda1 (lambda2/lambda1)^2 /
    (4 lambda3 U))`` with ``U = -r/J`` of ``traj``. Per-wheel values are averaged over the
    wheels of each group in log space (exact when they are equal, as in the paper's
    tables).
    """
    if space.observer == "fosmo" and "zeta" in preset.params:
        per = {
            k: np.broadcast_to(np.asarray(preset.params[k], float), (4,))
            for k in ("lambda1", "lambda2", "zeta")
        }
    else:
        gains = preset.gains_for(traj).broadcast(1)
        per = {k: v[0] for k, v in gains.items()}
        if space.observer == "fosmo":
            U = -np.asarray(traj.radius, float) / np.asarray(traj.inertia, float)
            l1, l2, l3 = per["lambda1"], per["lambda2"], per["lambda3"]
            per["zeta"] = np.sqrt(l1 * (l2 / l1) ** 2 / (4.0 * l3 * U))

    def geomean(v: np.ndarray) -> float:
        return float(v[0]) if np.all(v == v[0]) else float(np.exp(np.mean(np.log(v))))

    out = {}
    for p in space.params:
        v = np.asarray(per[p.name], float)
        if space.split == "shared":
            out[p.name] = geomean(v)
        else:
            out[f"{p.name}_front"] = geomean(v[:2])
            out[f"{p.name}_rear"] = geomean(v[2:])
    return out


def enqueue_presets(
    study,
    space: SearchSpace,
    traj,
    names: Sequence[str] | None = None,
    *,
    init: str | None = None,
) -> list[str]:
    """Enqueue the paper presets not yet in the study (user attr ``preset``), so they
    are evaluated first and always on the chart. Returns the names enqueued.

    Every trial of a study runs from the study's ``init`` (default: the one the
    observer's paper presets declare), presets included, so the front is compared from
    one start. A preset whose own ``init`` differs is still enqueued, with a log line;
    its trial records ``preset_init`` and is labelled ``NAME (init STUDY_INIT)``
    (:func:`preset_label`).
    """
    from optuna.trial import TrialState

    from smo import presets

    init = check_init(init, space.observer)
    names = paper_presets(space.observer) if names is None else list(names)
    have = {
        t.user_attrs.get("preset")
        for t in study.get_trials(
            deepcopy=False, states=(TrialState.COMPLETE, TrialState.WAITING, TrialState.RUNNING)
        )
    }
    done = []
    for name in names:
        if name in have:
            continue
        preset = presets.load(name)
        if preset.init != init:
            log.info(
                "preset %s declares init %r; evaluated under the study's init %r like every "
                "trial (labelled %r)",
                name,
                preset.init,
                init,
                preset_label(name, preset.init, init),
            )
        params = preset_params(space, preset, traj)
        study.enqueue_trial(params, user_attrs={"preset": name, "preset_init": preset.init})
        done.append(name)
    return done


def preset_label(name: str, preset_init: str | None, study_init: str | None) -> str:
    """``name``, or ``"name (init STUDY_INIT)"`` when the preset was evaluated under
    another init than its own (empty ``name``: not a preset)."""
    if not name or not preset_init or not study_init or preset_init == study_init:
        return name
    return f"{name} (init {study_init})"


# -- the loop --------------------------------------------------------------------------
@dataclasses.dataclass
class StudyResult:
    """A finished run: the study and this run's bookkeeping.

    Attributes
    ----------
    study : optuna.Study
    config : StudyConfig
    storage : str -- where the study lives (path, URL or ``:memory:``).
    told : list of int -- trial numbers told by this run.
    seconds : float -- wall time of the ask/evaluate/tell loop.
    """

    study: Any
    config: StudyConfig
    storage: str
    told: list[int]
    seconds: float

    def trials(self):  # -> pandas.DataFrame
        """One row per COMPLETE trial: ``number``, params, objectives, ``nrmse``, the
        constraint values, ``n_unconverged`` (lanes that never converged), ``feasible``,
        ``preset`` (name or empty), ``preset_label`` (:func:`preset_label`)."""
        return completed_trials_frame(self.study, self.config.space, self.config.nrmse_limit)


def completed_trials_frame(study, space: SearchSpace, nrmse_limit: float | None = None):
    """COMPLETE trials of ``study`` as a frame (see :meth:`StudyResult.trials`)."""
    limit = (
        nrmse_limit
        if nrmse_limit is not None
        else float(study.user_attrs.get(ATTR, {}).get("nrmse_limit", np.nan))
    )
    import pandas as pd
    from optuna.trial import TrialState

    study_init = _stored_init(study.user_attrs.get(ATTR, {}))
    rows = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        row = {"number": t.number, **{n: t.params.get(n, np.nan) for n in space.names}}
        row.update(dict(zip(OBJECTIVES, t.values)))
        c = t.constraints
        row["c_nrmse"] = c.get("nrmse", np.nan)
        row["nrmse"] = row["c_nrmse"] + limit
        row["c_diverged"] = c.get("diverged", np.nan)
        row["c_converged"] = c.get("converged", np.nan)
        row["feasible"] = bool(all(v <= 0 for v in c.values()))
        row["n_unconverged"] = int(t.user_attrs.get("n_unconverged", c.get("converged", -1)))
        row["preset"] = t.user_attrs.get("preset", "")
        row["preset_label"] = preset_label(
            row["preset"], t.user_attrs.get("preset_init"), study_init
        )
        rows.append(row)
    cols = [
        "number",
        *space.names,
        *OBJECTIVES,
        "nrmse",
        "c_nrmse",
        "c_diverged",
        "c_converged",
        "n_unconverged",
        "feasible",
        "preset",
        "preset_label",
    ]
    return pd.DataFrame(rows, columns=cols)


def ask_owned(study, worker: str, *, waiting: bool = True):
    """``study.ask()`` for a trial that carries ``user_attrs["worker"]`` from its first
    storage record on, so a process killed at any point leaves RUNNING trials that
    :func:`fail_dead_trials` can attribute.

    New trials are created from a RUNNING template holding the record (one journal
    record, as ``study.ask`` writes); an enqueued (WAITING) trial is popped by
    ``study.ask`` and gets the record right after. Relies on Optuna's storage API
    (``create_new_trial(template_trial=...)``) and, to keep samplers from a stale
    per-thread trial cache, on ``Study._thread_local`` as ``study.ask`` does; if those
    are not there it falls back to ``study.ask()`` plus ``set_user_attr``.
    """
    import optuna
    from optuna.trial import TrialState, create_trial

    storage = getattr(study, "_storage", None)
    local = getattr(study, "_thread_local", None)
    if waiting or storage is None or local is None or not hasattr(study, "_study_id"):
        t = study.ask()
        t.set_user_attr("worker", worker)
        return t
    template = create_trial(state=TrialState.RUNNING, user_attrs={"worker": worker})
    trial_id = storage.create_new_trial(study._study_id, template_trial=template)
    local.cached_all_trials = None
    return optuna.Trial(study, trial_id)


def _count(study) -> tuple[int, int]:
    """``(complete, in flight)``: COMPLETE trials, and RUNNING trials of live workers."""
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False)
    complete = sum(t.state == TrialState.COMPLETE for t in trials)
    running = sum(t.state == TrialState.RUNNING and _owner_state(t) == "alive" for t in trials)
    return complete, running


def run_study(
    config: StudyConfig,
    n_trials: int,
    *,
    trajectories: Mapping[str, Any] | None = None,
    progress: bool = False,
    default_storage: Path | None = None,
    on_batch: Callable[[int], None] | None = None,
) -> StudyResult:
    """Run (or continue) the study until it holds ``n_trials`` COMPLETE trials.

    Parameters
    ----------
    config : StudyConfig
    n_trials : int -- target number of COMPLETE trials in the study (>= 1); trials failed
        by a crash do not count.
    trajectories : ``{scenario: Trajectory}``; default ``load_scenarios(config.scenarios)``.
    progress : show a tqdm bar (stderr) with the current Pareto-front size.
    default_storage : journal path used when ``config.storage`` is ``None``.
    on_batch : called with the number of trials told so far by this run after each batch
        (the crash tests use it to know when to kill).

    Returns
    -------
    StudyResult
    """
    import optuna
    from optuna.trial import TrialState

    from .pareto import pareto_mask

    if int(n_trials) < 1:
        raise InputError(f"--trials must be an integer >= 1, got {n_trials}")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage, where = open_storage(config.storage, default=default_storage)
    study = open_study(config, storage)
    trajs = trajectories if trajectories is not None else load_scenarios(config.scenarios)
    if list(trajs) != list(config.scenarios):
        raise InputError(f"trajectories {list(trajs)} do not match scenarios {config.scenarios}")
    evaluator = Evaluator(
        config.space,
        trajs,
        config.nrmse_limit,
        require_convergence=config.require_convergence,
        init=config.init,
    )
    space = config.space
    fail_dead_trials(study)
    if paper_presets(space.observer):
        enqueue_presets(study, space, next(iter(trajs.values())), init=config.init)
    me = worker_id()

    finished, running = _count(study)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=int(n_trials),
            initial=min(finished, n_trials),
            unit="trial",
            desc=config.study_name,
            disable=not progress,
            dynamic_ncols=True,
        )
    told: list[int] = []
    t0 = time.perf_counter()
    try:
        while True:
            k = min(int(config.batch), int(n_trials) - finished - running)
            if k <= 0:
                break
            waiting = bool(study.get_trials(deepcopy=False, states=(TrialState.WAITING,)))
            trials, params = [], []
            for _ in range(k):
                t = ask_owned(study, me, waiting=waiting)
                trials.append(t)
                params.append(space.suggest(t))
            try:
                res = evaluator(settings_from_params(space, params))
            except BaseException:
                for t in trials:
                    study.tell(t, state=TrialState.FAIL, skip_if_finished=True)
                raise
            t_conv = res["t_conv"].to_numpy(float)
            chat = res["chattering"].to_numpy(float)
            c_nrmse = res["c_nrmse"].to_numpy(float)
            c_div = res["c_diverged"].to_numpy(float)
            c_conv = res["c_converged"].to_numpy(float)
            n_unconv = res["n_unconverged"].to_numpy(int)
            with group_commit(storage):
                for i, t in enumerate(trials):
                    if not config.require_convergence:  # else the constraint holds the count
                        t.set_user_attr("n_unconverged", int(n_unconv[i]))
                    t.set_constraint("nrmse", c_nrmse[i])
                    t.set_constraint("diverged", c_div[i])
                    t.set_constraint("converged", c_conv[i])
                    study.tell(t, [t_conv[i], chat[i]])
                    told.append(t.number)
            if on_batch is not None:
                on_batch(len(told))
            finished, running = _count(study)
            if bar is not None:
                frame = completed_trials_frame(study, space, config.nrmse_limit)
                feas = frame[frame["feasible"]]
                front = int(pareto_mask(feas[list(OBJECTIVES)].to_numpy(float)).sum())
                bar.n = min(finished, int(n_trials))
                bar.set_postfix(front=front, feasible=len(feas), refresh=False)
                bar.refresh()
    finally:
        if bar is not None:
            bar.close()
    return StudyResult(study, config, where, told, time.perf_counter() - t0)


# -- the whole tune command ------------------------------------------------------------
@dataclasses.dataclass
class TuneOutputs:
    """Files written by :func:`tune` and the numbers behind them."""

    result: StudyResult
    trials: Any  # DataFrame of completed trials
    front: Any  # DataFrame, the feasible Pareto front
    baseline: Any  # DataFrame of the same-budget random sweep (or None)
    hypervolume: dict[str, Any]
    presets: dict[str, Path]
    files: dict[str, Path]


def tune(
    config: StudyConfig,
    n_trials: int,
    out: str | os.PathLike[str],
    *,
    trajectories: Mapping[str, Any] | None = None,
    baseline: bool = True,
    progress: bool = False,
) -> TuneOutputs:
    """Run the study, then write ``out/``: ``trials.csv`` (``study.trials_dataframe()``),
    ``pareto.csv``, ``baseline.csv`` (same-budget random sweep, seeded with
    ``config.seed``), ``hypervolume.json``, ``pareto.png`` and
    ``presets/<study>-{fastest,smoothest,knee}.toml``.

    The default storage is the journal file ``out/journal.log``.
    """
    import json

    from models.fileio import atomic_path, write_text

    from .pareto import compare_hypervolume, export_presets, front, pick_presets
    from .plots import plot_pareto
    from .sweep import random_settings, run_sweep

    out = Path(out)
    trajs = trajectories if trajectories is not None else load_scenarios(config.scenarios)
    res = run_study(
        config, n_trials, trajectories=trajs, progress=progress, default_storage=out / "journal.log"
    )
    files: dict[str, Path] = {}
    trials = res.trials()
    fr = front(trials)
    with atomic_path(out / "trials.csv") as tmp:
        res.study.trials_dataframe().to_csv(tmp, index=False)
    files["trials"] = out / "trials.csv"
    with atomic_path(out / "pareto.csv") as tmp:
        fr.to_csv(tmp, index=False)
    files["pareto"] = out / "pareto.csv"
    base = None
    hv: dict[str, Any] = {}
    if baseline:
        settings = random_settings(config.space, max(1, len(trials)), config.seed)
        base = run_sweep(
            config.space,
            settings,
            trajs,
            out_csv=out / "baseline.csv",
            nrmse_limit=config.nrmse_limit,
            progress=progress,
            require_convergence=config.require_convergence,
            init=config.init,
        ).frame
        files["baseline"] = out / "baseline.csv"
        hv = compare_hypervolume(trials, base)
        hv["budget"] = int(len(trials))
        hv["note"] = (
            "objectives min-max normalised over the union of both fronts; "
            "reference point (1.1, 1.1); see tuning.pareto"
        )
        files["hypervolume"] = write_text(out / "hypervolume.json", json.dumps(hv, indent=2) + "\n")
    picks: dict[str, int] = {}
    exported: dict[str, Path] = {}
    if len(fr):
        picks = pick_presets(fr)
        exported = export_presets(
            fr,
            config.space,
            config.study_name,
            out / "presets",
            scenarios=config.scenarios,
            nrmse_limit=config.nrmse_limit,
            init=config.init,
        )
    else:
        log.warning("no feasible trial: no Pareto front, no presets exported")
    title = (
        f"{config.study_name}: {len(trials)} trials, {config.sampler}, "
        f"NRMSE <= {config.nrmse_limit:g} %, init {config.init}"
    )
    files["plot"] = plot_pareto(
        trials, out / "pareto.png", baseline=base, picks=picks, title=title, hv=hv
    )
    return TuneOutputs(res, trials, fr, base, hv, exported, files)
