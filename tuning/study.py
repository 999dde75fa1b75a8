"""A study's identity: what it searches, its name, resuming it, and its dead workers.

A study carries its identity in ``user_attrs["smo_tune"]`` (:attr:`StudyConfig.identity`:
format, search space, scenarios, NRMSE limit, objectives, constraints and their
aggregates, the observer's initial state ``init`` and the discretisation ``scheme``);
opening it with other settings, or a study of the same name with other directions, is
refused with :class:`~models.errors.InputError`, so results of two different searches are
never mixed in one study.

:data:`FORMAT_VERSION` is 3 since metrics v3 (objectives ``t_settle`` and the max
chattering of the force error's fast part *on the truth's quiet samples*, a diverged lane
the worst value, NRMSE in % of the force scale, every lane settling). A study of format 2
(v2: the chattering from ``t_conv`` on, the lag at force steps included) or 1 (``t_conv``
and the mean chattering of the high-passed estimate, NRMSE in % of the wheel load) holds
numbers of other definitions under the same names; it is refused with a message naming
the cause and the remedy (a new ``--study-name`` or a new ``--storage``).

Workers: each trial records ``user_attrs["worker"] = "host:pid"`` of the process that
asked it. A process killed mid-batch leaves its trials RUNNING; :func:`fail_dead_trials`
marks those of this host whose process is gone as FAIL, so a rerun of the same command
resumes the study without them.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import logging
import os
import socket
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import optuna
from optuna.storages import BaseStorage
from optuna.trial import FrozenTrial, TrialState

from models.errors import InputError
from models.fileio import safe_file_stem
from models.limits import check_seed
from models.torque import DEFAULT_TORQUE
from models.validate import check_choice, check_number
from smo.registry import FORM_SUFFIX, FORMS, SCHEMES, schemes_of

from .aggregate import DEFAULT_AGGREGATE, check_aggregate
from .objective import (
    CONSTRAINTS,
    DEFAULT_NRMSE_LIMIT,
    DEFAULT_SCENARIOS,
    OBJECTIVES,
    check_init,
    column_rules,
)
from .regime import DEFAULT_REGIME, regime
from .samplers import DEFAULT_BATCH, SAMPLERS, fresh_seed, make_sampler
from .space import OBSERVERS, SearchSpace
from .storage import creation_lock
from .suite import Suite

log = logging.getLogger(__name__)

#: Key of the study user attribute that records what the study searches.
ATTR = "smo_tune"
#: Version of the identity record and of what the objectives mean (module docstring).
FORMAT_VERSION = 3
#: A RUNNING trial without a ``worker`` record older than this [s] is an orphan.
ORPHAN_AGE = 600.0
#: study user attribute: the seed of the first generation's Sobol' scrambling
#: (:mod:`tuning.population`), recorded when the study is created, so a resume or a
#: second worker with another sampler seed takes the same points
SEED_ATTR = "first_seed"


#: longest study name: it becomes file stems (``<name>-smoothest.toml``)
MAX_NAME = 120


@dataclasses.dataclass
class StudyConfig:
    """Everything that defines one tuning study (the CLI flags of ``smo-tune tune``).

    ``space`` defaults to ``SearchSpace.default(observer, split)``; ``study_name`` to
    :func:`default_study_name`; ``storage`` to a journal file (see
    :func:`tuning.storage.open_storage`); ``init`` (the observer's initial state for
    every trial, a name of ``smo.INITS``) to ``smo.DEFAULT_COMPARISON_INIT``
    (``"ls-slope"``, :func:`tuning.objective.default_init`) for every observer;
    ``nrmse_limit`` [% of the force scale] to ``smo.NRMSE_LIMIT``; ``require_convergence``
    (every lane settles) to True. ``scheme`` (a name of ``smo.observe.SCHEMES`` that
    applies to the observer; the Kalman filter has ``"euler"`` only) is the
    discretisation of every trial; it picks the default space's ranges
    (:data:`tuning.space.SCHEME_PARAMS`) and the presets enqueued first. ``form`` (a name
    of ``smo.registry.FORMS``: ``"plain"``, the paper's, or ``"feedforward"``, ``F_hat =
    F_qs + d_hat``) is the observer's form in every trial; it picks the default space's
    ranges (:data:`tuning.space.FORM_PARAMS`) and is part of the identity.

    ``regime`` (:mod:`tuning.regime`; default the suite's, else ``"driving"``) picks the
    two objectives: ``t_settle`` and ``chattering`` when driving, ``nrmse_force`` and
    ``fast_rms`` under slip control (where nothing settles: ``require_convergence`` is
    then False).

    ``suite`` (a :class:`tuning.suite.Suite`) tunes on its cases: ``scenarios`` become its
    labels and the identity records the suite (``suite:NAME:DIGEST``), so a study of one
    suite is never continued on another. ``aggregate`` (``"max"``, ``"q90"``, ``"q75"``,
    ``"median"``; :mod:`tuning.aggregate`) is part of the identity too. ``seed=None``
    draws the sampler's seed from ``os.urandom`` (:func:`tuning.samplers.fresh_seed`);
    :attr:`seed` then holds it.
    """

    observer: str = "fosmo"
    scenarios: tuple[str, ...] = DEFAULT_SCENARIOS
    split: str = "shared"
    space: SearchSpace = None  # type: ignore[assignment]  # None: the default space
    sampler: str = "nsga2"
    seed: int | None = 0
    nrmse_limit: float = DEFAULT_NRMSE_LIMIT
    batch: int = DEFAULT_BATCH
    study_name: str = None  # type: ignore[assignment]  # None: default_study_name
    storage: str | None = dataclasses.field(default=None, repr=False)  # a URL's password
    require_convergence: bool = True
    init: str = None  # type: ignore[assignment]  # None: smo.DEFAULT_COMPARISON_INIT
    scheme: str = "euler"
    suite: Suite | None = None
    aggregate: str = DEFAULT_AGGREGATE
    form: str = "plain"
    regime: str = None  # type: ignore[assignment]  # None: the suite's, else "driving"
    first: int = 0  # NSGA-II's first generation (presets + Sobol'); 0: first_generation()

    def __post_init__(self) -> None:
        if self.regime is None:
            self.regime = self.suite.regime if self.suite is not None else DEFAULT_REGIME
        if not regime(self.regime).require_convergence:  # slip: no lane holds the band
            self.require_convergence = False
        if self.suite is not None:
            self.scenarios = tuple(self.suite.labels)
        self.scenarios = tuple(self.scenarios)
        check_choice("StudyConfig", "observer", self.observer, OBSERVERS)
        self.scheme = check_scheme(self.scheme, self.observer, owner="StudyConfig")
        check_choice("StudyConfig", "form", self.form, FORMS)
        check_aggregate(self.aggregate)
        if self.seed is None:
            self.seed = fresh_seed()
        self.seed = check_seed("StudyConfig.seed", self.seed)  # the samplers' [0, 2**32)
        self.init = check_init(self.init, self.observer, owner="StudyConfig")
        if self.space is None:
            self.space = SearchSpace.default(
                self.observer, self.split, scheme=self.scheme, form=self.form
            )
        elif self.space.observer != self.observer or self.space.split != self.split:
            raise InputError("space does not match observer/split")
        check_choice("StudyConfig", "sampler", self.sampler, SAMPLERS)
        check_number("StudyConfig", "batch", self.batch, lo=1)
        check_number("StudyConfig", "first", self.first, lo=0)
        check_number("StudyConfig", "nrmse_limit", self.nrmse_limit, lo=0, lo_open=True, unit="%")
        if self.study_name is None:
            self.study_name = default_study_name(
                self.observer,
                self.split,
                self.scenarios,
                scheme=self.scheme,
                suite=self.suite,
                aggregate=self.aggregate,
                form=self.form,
            )
        if not isinstance(self.study_name, str) or not self.study_name.strip():
            raise InputError(f"--study-name must be a non-empty name, got {self.study_name!r}")
        if len(self.study_name) > MAX_NAME:
            raise InputError(
                f"--study-name must be at most {MAX_NAME} characters (it names files), got "
                f"{len(self.study_name)}"
            )

    @property
    def objectives(self) -> tuple[str, str]:
        """The two objectives of the study's regime (:mod:`tuning.regime`), minimised."""
        return regime(self.regime).objectives

    @property
    def sensor(self) -> str | None:
        """The sensor class the study tunes for: its suite's; ``ideal`` for plain
        scenarios (measured without a sensor); None for a suite that mixes sensors."""
        if self.suite is None:
            return "ideal"
        return None if self.suite.sensor == "mixed" else self.suite.sensor

    @property
    def torque(self) -> str | None:
        """The torque class the study tunes with when it is not the default ``exact``
        (its suite's, :mod:`models.torque`); None: exact (the true torques)."""
        if self.suite is None or self.suite.torque == DEFAULT_TORQUE:
            return None
        return self.suite.torque

    def identity(self) -> dict[str, Any]:
        """What a study must match to be continued (stored in ``user_attrs["smo_tune"]``)."""
        return {
            "format": FORMAT_VERSION,
            "space": self.space.to_dict(),
            "scenarios": (
                [self.suite.identity()]
                if self.suite is not None
                else [scenario_key(s) for s in self.scenarios]
            ),
            "nrmse_limit": float(self.nrmse_limit),
            "objectives": list(self.objectives),
            "constraints": list(CONSTRAINTS),
            "aggregates": column_rules(self.aggregate),
            "require_convergence": bool(self.require_convergence),
            "init": self.init,
            "scheme": self.scheme,
            "form": self.form,
        }


def check_scheme(scheme: str | None, observer: str, *, owner: str = "") -> str:
    """``scheme`` (``None``: ``"euler"``) if it is a name of ``smo.observe.SCHEMES`` that
    ``observer`` has, else :class:`~models.errors.InputError` naming the valid ones."""
    scheme = "euler" if scheme is None else scheme
    check_choice(owner, "scheme", scheme, SCHEMES)
    valid = schemes_of(observer)
    if scheme not in valid:
        raise InputError(
            f"scheme {scheme!r} does not apply to {observer}; valid: {', '.join(valid)}"
        )
    return scheme


def scenario_key(scenario: str) -> str:
    """How a scenario enters a study's identity: a shipped scenario by name, a trajectory
    file by the sha256 of its bytes (``npz:<16 hex>``), so every spelling of one file is
    the same study and a file whose contents changed is another."""
    if scenario.endswith(".npz") or os.sep in scenario:
        try:
            data = Path(scenario).read_bytes()
        except OSError as exc:
            raise InputError(f"--scenarios: cannot read {scenario!r}: {exc.strerror}") from None
        return f"npz:{hashlib.sha256(data).hexdigest()[:16]}"
    return scenario


def default_study_name(
    observer: str,
    split: str,
    scenarios: Sequence[str],
    *,
    scheme: str = "euler",
    suite: Suite | None = None,
    aggregate: str = DEFAULT_AGGREGATE,
    form: str = "plain",
) -> str:
    """``fosmo-chicane-60_chicane-80``, or ``sosmo-train`` for a suite (``-q90`` added for a
    quantile aggregate, ``-front-rear`` for the split space, ``-implicit`` for a scheme
    other than euler, ``-ff`` for the feedforward form)."""
    if suite is not None:
        base = f"{observer}-{safe_file_stem(suite.name)}"
    else:
        names = [Path(s).stem if s.endswith(".npz") else s for s in scenarios]
        base = f"{observer}-{'_'.join(names)}"
        if len(base) > MAX_NAME - 20:  # many scenarios: a prefix and a hash of the list
            digest = hashlib.sha256("\n".join(scenarios).encode()).hexdigest()[:8]
            base = f"{base[: MAX_NAME - 40]}-{len(names)}-scenarios-{digest}"
    if aggregate != DEFAULT_AGGREGATE:
        base = f"{base}-{aggregate}"
    base = base if split == "shared" else f"{base}-{split}"
    base = base if scheme == "euler" else f"{base}-{scheme}"
    return base + FORM_SUFFIX[form]


def outdated_message(name: str, fmt: Any) -> str:
    """Why a study of another :data:`FORMAT_VERSION` is refused, and what to do."""
    what = (
        "metrics v1 objectives: t_conv and the mean chattering of the high-passed "
        "estimate, NRMSE in % of the wheel load"
        if fmt in (None, 1)
        else "metrics v2 objectives: the chattering from t_conv on, lag at force steps included"
        if fmt == 2
        else "objectives this version does not know"
    )
    return (
        f"study {name!r} was made with study format {fmt} ({what}); this smo-tune tunes "
        f"format {FORMAT_VERSION} (metrics v3: {', '.join(OBJECTIVES)} as the max over "
        "wheels and scenarios, the chattering on the truth's quiet samples, nrmse_force "
        "in % of the force scale, every lane settled), "
        "and the two cannot be mixed in one study: give a new --study-name, or a new "
        "--storage (e.g. another --out folder)"
    )


def stored_init(ident: Mapping[str, Any]) -> str:
    """The init of a stored identity; studies made before ``init`` was recorded ran every
    trial with ``smo.observe``'s default, ``"paper"``."""
    return str(ident.get("init", "paper"))


def stored_scheme(ident: Mapping[str, Any]) -> str:
    """The scheme of a stored identity; studies made before ``scheme`` was recorded ran
    every trial with ``smo.observe``'s default, ``"euler"``."""
    return str(ident.get("scheme", "euler"))


def stored_form(ident: Mapping[str, Any]) -> str:
    """The form of a stored identity; studies made before ``form`` was recorded ran every
    trial in the paper's, ``"plain"``."""
    return str(ident.get("form", "plain"))


def describe_identity(ident: Mapping[str, Any]) -> str:
    """One line naming what a stored identity searches (for refusal messages)."""
    sp = SearchSpace.from_dict(ident["space"])
    conv = "" if ident.get("require_convergence", True) else ", unconverged allowed"
    agg = ident.get("aggregates", {}).get("t_settle", DEFAULT_AGGREGATE)
    return (
        f"{sp.describe()}; scenarios {','.join(ident['scenarios'])}; aggregate {agg}; nrmse "
        f"limit {ident['nrmse_limit']:g} %{conv}; init {stored_init(ident)}; scheme "
        f"{stored_scheme(ident)}; form {stored_form(ident)}"
    )


def open_study(
    config: StudyConfig,
    storage: BaseStorage,
    *,
    sampler: optuna.samplers.BaseSampler | None = None,
) -> optuna.Study:
    """Create the study, or load it and check it searches the same thing.

    Parameters
    ----------
    config : StudyConfig
    storage : the Optuna storage (:func:`tuning.storage.open_storage`).
    sampler : default ``make_sampler(config.sampler, seed=config.seed,
        population=config.batch)``.

    Raises
    ------
    InputError
        If a study named ``config.study_name`` exists with other directions, without the
        ``smo_tune`` record, or with another observer, space, scenario set or limit.
    """
    sampler = sampler or make_sampler(config.sampler, seed=config.seed, population=config.batch)
    with creation_lock(storage, config.study_name):
        return _open_study_locked(config, storage, sampler)


def _open_study_locked(
    config: StudyConfig, storage: BaseStorage, sampler: optuna.samplers.BaseSampler
) -> optuna.Study:
    objectives = list(config.objectives)
    directions = ["minimize"] * len(objectives)
    name = config.study_name
    exists = name in {s.study_name for s in storage.get_all_studies()}
    if exists:
        study = optuna.load_study(study_name=name, storage=storage, sampler=sampler)
        got = [d.name.lower() for d in study.directions]
        if got != directions:
            raise InputError(
                f"study {name!r} exists with directions {got}; this search needs "
                f"{directions} ({', '.join(objectives)}): use another --study-name"
            )
    else:
        try:
            study = optuna.create_study(
                storage=storage,
                study_name=name,
                sampler=sampler,
                directions=directions,  # type: ignore[arg-type]  # Literal["minimize"]
                load_if_exists=True,
            )
        except Exception as exc:  # one line: sqlalchemy's errors span several
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise InputError(f"--storage: cannot create study {name!r}: {first}") from None
    want = config.identity()
    have = study.user_attrs.get(ATTR)
    if have is not None and have.get("format") != FORMAT_VERSION:
        raise InputError(outdated_message(name, have.get("format")))
    if have is not None:  # records older than init / scheme: the defaults they ran with
        have = {
            **have,
            "init": stored_init(have),
            "scheme": stored_scheme(have),
            "form": stored_form(have),
        }
    if have is None:
        if study.get_trials(deepcopy=False):
            raise InputError(
                f"study {name!r} exists but was not made by smo-tune tune (no {ATTR!r} "
                "record): use another --study-name"
            )
        study.set_user_attr(ATTR, want)
        study.set_user_attr(SEED_ATTR, config.seed)  # StudyConfig drew one if None
        study.set_user_attr("objective_names", objectives)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            study.set_metric_names(objectives)
    elif have["scheme"] != want["scheme"]:
        raise InputError(
            f"study {name!r} was run with scheme {have['scheme']!r} (discretisation); "
            f"refusing to mix it with scheme {want['scheme']!r}: pass --scheme "
            f"{have['scheme']} to continue it, or use another --study-name"
        )
    elif have["form"] != want["form"]:
        raise InputError(
            f"study {name!r} was run in form {have['form']!r}; refusing to mix it with form "
            f"{want['form']!r}: pass --form {have['form']} to continue it, or use another "
            "--study-name"
        )
    elif have != want and {**have, "init": want["init"]} == want:
        raise InputError(
            f"study {name!r} was run with init {stored_init(have)!r} (observer initial "
            f"state); refusing to mix it with init {want['init']!r}: pass --init "
            f"{stored_init(have)} to continue it, or use another --study-name"
        )
    elif have != want:
        raise InputError(
            f"study {name!r} searches {describe_identity(have)}; refusing to mix it with "
            f"{describe_identity(want)}: use the same settings or another --study-name"
        )
    return study


# -- workers ---------------------------------------------------------------------------
def worker_id() -> str:
    """``host:pid`` of this process (recorded on each trial it asks)."""
    return f"{socket.gethostname()}:{os.getpid()}"


def owner_state(trial: FrozenTrial) -> str:
    """``"alive"``, ``"dead"`` or ``"unknown"`` for the process that asked ``trial``."""
    w = str(trial.user_attrs.get("worker", ""))
    h, _, pid = w.rpartition(":")
    if not w or not pid.isdigit():
        return "unknown"
    if h != socket.gethostname():
        return "alive"  # another machine: trust it (Optuna's heartbeat is RDB-only)
    return "alive" if _alive(int(pid)) else "dead"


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


def fail_dead_trials(study: optuna.Study) -> list[int]:
    """Mark as FAIL the RUNNING trials whose process is gone.

    A process killed mid-batch leaves its asked trials RUNNING. Each trial records
    ``worker = host:pid`` when it is asked; trials of this host whose pid is gone are
    failed, trials of other hosts are left alone, and a trial killed before its record
    was written (one storage write wide) is failed once older than :data:`ORPHAN_AGE`.
    Returns the numbers of the trials failed.
    """
    failed = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        owner = owner_state(t)
        if owner == "unknown":
            start = t.datetime_start
            now = datetime.datetime.now(start.tzinfo) if start else None
            age = (now - start).total_seconds() if start and now else 0.0
            if age < ORPHAN_AGE:
                continue
        elif owner == "alive":
            continue
        study.tell(t.number, state=TrialState.FAIL, skip_if_finished=True)
        failed.append(t.number)
    if failed:
        log.info("marked %d trials of dead workers as FAIL", len(failed))
    return failed
