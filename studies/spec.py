"""Study definitions as data: parse and validate a study TOML into dataclasses.

A study file has a ``[study]`` table (``name``, ``kind``, ``title``, ``description``) and
the tables its kind reads (see :data:`KINDS`). A ``[quick]`` table holds overrides that
``--quick`` deep-merges over the file before validation, so a quick run is the same study
on a smaller budget, never a different code path. A ``composite`` study (the main job)
lists ``[[parts]]``, each naming another study plus its own overrides.

Every error is an :class:`~models.errors.InputError` naming the file, the key and what is
expected, e.g. ``paper.toml: [claims] nrmse_max: expected a number > 0, got 'ten'``.

Keys by kind (defaults in brackets; the shipped files are commented examples):

``paper``
    ``[simulation] dt [1e-3], seed [0], t_end [none]``; ``[[cases]] label, scenario |
    trajectory (.npz, relative to the file), fosmo, sosmo (preset names or paths),
    overrides [{}]``; ``[observer] init ["preset"], compare_inits [[]]``;
    ``[claims] chattering_window [2.0 s], chattering_start [0.5 s], chattering_ratio_min
    [2.0], nrmse_max [10 %]``.
``pareto``
    ``[simulation]`` as above; ``[tuning] observers [fosmo, sosmo], scenarios (names or
    .npz) [chicane-60, chicane-80], trials, batch [64], sampler [nsga2], seed [0],
    nrmse_max [10]``; ``[baseline] presets [[]], random_sweep [true]``.
``robustness``
    ``[simulation]``; ``[presets] paper, tuned_from [none]``; ``[conditions] scenario,
    encoders, angle_noise, surfaces, scenarios, mismatch = [{label, radius, inertia}]``;
    ``[[heatmaps]] observer, scenario, x, y, x_range, y_range, n = [nx, ny], fixed [{}],
    fixed_from [none] (a preset for the other gains), metrics``; ``[montecarlo] scenario,
    n, seed, variations = {field = [low, high]}``.
``composite``
    ``[[parts]] study (name or path), overrides [{}], quick [{}]``.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import importlib.resources
import json
import tomllib
from pathlib import Path
from typing import Any

from models.errors import InputError

KINDS = ("paper", "pareto", "robustness", "composite")
OBSERVERS = ("fosmo", "sosmo")
#: Observer initial states: "preset" = each preset's own ``init``; the others are
#: ``smo.INITS`` names ("paper": x2_hat(0) = 0, force 0, the paper's Sec. 4.2 start).
INITS = ("preset", "paper", "finite-difference", "truth")
_REQUIRED = object()


# ---------------------------------------------------------------------------------------
# dataclasses (one per kind)
# ---------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Source:
    """Where a case's ground truth comes from: a simulated scenario or a ``.npz`` file.

    ``overrides`` go to ``models.simulate`` (e.g. ``surface = "wet"``); ``t_end`` [s]
    truncates the trajectory (quick runs).
    """

    scenario: str | None = None
    trajectory: Path | None = None
    dt: float = 1e-3
    seed: int = 0
    t_end: float | None = None
    overrides: dict[str, Any] = dataclasses.field(default_factory=dict)

    @classmethod
    def of(
        cls, name: str, *, dt: float = 1e-3, t_end: float | None = None, **overrides: Any
    ) -> Source:
        """A scenario name, or a ``.npz`` trajectory path (then no overrides)."""
        if name.endswith(".npz"):
            if overrides:
                raise InputError(
                    f"{name}: a trajectory file cannot take simulate overrides "
                    f"({', '.join(overrides)}); give a scenario name"
                )
            return cls(trajectory=Path(name), dt=dt, t_end=t_end)
        return cls(scenario=name, dt=dt, t_end=t_end, overrides=dict(overrides))

    @property
    def label(self) -> str:
        """Scenario name, or the trajectory file's stem."""
        return self.scenario if self.scenario else Path(str(self.trajectory)).stem


@dataclasses.dataclass(frozen=True)
class PaperCase:
    """One speed of the paper's test: a source and the FOSMO / SOSMO preset to run."""

    label: str
    source: Source
    fosmo: str
    sosmo: str


@dataclasses.dataclass(frozen=True)
class PaperClaims:
    """Thresholds that turn the paper's wording into checks (see ``studies.claims``).

    ``chattering_window`` [s]: FOSMO's "chattering for t in [0, 2 s]" compares the RMS of
    the 10 Hz high-passed force estimate in ``[chattering_start, window]`` with the rest of
    the run; it holds when the ratio is at least ``chattering_ratio_min``. The first
    ``chattering_start`` seconds are the start-up transient (convergence, not chattering;
    ``smo.metrics`` leaves out the same 0.5 s). ``nrmse_max`` [% of mean
    Fz]: "tracks Fx" holds when every wheel's force NRMSE after convergence is below it.
    """

    chattering_window: float = 2.0
    chattering_start: float = 0.5
    chattering_ratio_min: float = 2.0
    nrmse_max: float = 10.0


@dataclasses.dataclass(frozen=True)
class PaperStudy:
    """``kind = "paper"``: Section 5 of the paper on our car."""

    cases: tuple[PaperCase, ...]
    claims: PaperClaims
    init: str = "preset"
    compare_inits: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class ParetoStudy:
    """``kind = "pareto"``: one Optuna tuning study per observer on the paper's scenarios.

    ``baseline_presets`` are drawn on the fronts; the random sweep gets the same budget.
    """

    observers: tuple[str, ...]
    scenarios: tuple[str, ...]
    trials: int
    batch: int
    sampler: str
    seed: int
    nrmse_max: float
    dt: float
    t_end: float | None
    baseline_presets: tuple[str, ...]
    random_sweep: bool


@dataclasses.dataclass(frozen=True)
class Mismatch:
    """Observer model error: the observer uses ``radius * r`` and ``inertia * J``."""

    label: str
    radius: float = 1.0
    inertia: float = 1.0


@dataclasses.dataclass(frozen=True)
class Heatmap:
    """A gain grid (log-spaced ``x`` by ``y``) of one observer on one scenario.

    The other gains come from ``fixed`` (numbers) or else from the preset ``fixed_from``
    (resolved on the scenario's trajectory).
    """

    observer: str
    scenario: str
    x: str
    y: str
    x_range: tuple[float, float]
    y_range: tuple[float, float]
    n: tuple[int, int]
    fixed: dict[str, float]
    metrics: tuple[str, ...]
    fixed_from: str | None = None


@dataclasses.dataclass(frozen=True)
class MonteCarlo:
    """Vehicle variants through the batched simulator; spreads of each preset's metrics."""

    scenario: str
    n: int
    seed: int
    variations: dict[str, tuple[float, float]]


@dataclasses.dataclass(frozen=True)
class RobustnessStudy:
    """``kind = "robustness"``: presets under sensor, road, model and scenario changes."""

    presets: tuple[str, ...]
    tuned_from: str | None
    scenario: str
    dt: float
    t_end: float | None
    encoders: tuple[str, ...]
    angle_noise: tuple[float, ...]
    surfaces: tuple[str, ...]
    mismatch: tuple[Mismatch, ...]
    scenarios: tuple[str, ...]
    heatmaps: tuple[Heatmap, ...]
    montecarlo: MonteCarlo | None


@dataclasses.dataclass(frozen=True)
class CompositeStudy:
    """``kind = "composite"``: several studies in one report (the main job)."""

    parts: tuple[Spec, ...]


@dataclasses.dataclass(frozen=True)
class Spec:
    """A validated study: its identity, its body and the hash of everything it reads."""

    name: str
    kind: str
    title: str
    description: str
    path: Path | None
    quick: bool
    body: PaperStudy | ParetoStudy | RobustnessStudy | CompositeStudy
    digest: str

    def short_hash(self) -> str:
        """First 12 hex digits of :attr:`digest`."""
        return self.digest[:12]


# ---------------------------------------------------------------------------------------
# locating study files
# ---------------------------------------------------------------------------------------
def _package_dir() -> Path:
    return Path(str(importlib.resources.files("studies")))


def names() -> list[str]:
    """Names of the studies shipped in ``studies/*.toml`` (sorted)."""
    return sorted(p.stem for p in _package_dir().glob("*.toml"))


def resolve(name_or_path: str | Path | None) -> Path:
    """The file of a study given by name (``paper``), by path, or ``None`` for ``main``."""
    if name_or_path is None:
        name_or_path = "main"
    s = str(name_or_path)
    p = Path(s)
    if s.endswith(".toml") or p.is_file() or "/" in s:
        if not p.is_file():
            raise InputError(f"study file {s!r} does not exist")
        return p
    candidate = _package_dir() / f"{s}.toml"
    if not candidate.is_file():
        raise InputError(
            f"unknown study {s!r}; known: {', '.join(names())} (or a path to a .toml file)"
        )
    return candidate


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path.name}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise InputError(f"study file {str(path)!r} cannot be read: {exc}") from None


def deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` merged in: tables recursively, everything else replaced."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def load(
    name_or_path: str | Path | None = None,
    *,
    quick: bool = False,
    overrides: dict[str, Any] | None = None,
) -> Spec:
    """Read, merge (``[quick]`` if ``quick``, then ``overrides``) and validate a study.

    Parameters
    ----------
    name_or_path : str or Path or None
        A shipped study's name (see :func:`names`), a path to a ``.toml`` file, or
        ``None`` for ``main``.
    quick : bool
        Apply the file's ``[quick]`` table (a smaller budget of the same study).
    overrides : dict, optional
        Extra overrides (a composite's per-part table), merged last.

    Raises
    ------
    InputError
        Unknown name, unreadable or malformed file: names the file, key and expectation.
    """
    path = resolve(name_or_path)
    raw = _read_toml(path)
    return from_dict(raw, path=path, quick=quick, overrides=overrides)


def from_dict(
    raw: dict[str, Any],
    *,
    path: Path | None = None,
    quick: bool = False,
    overrides: dict[str, Any] | None = None,
) -> Spec:
    """Validate an already-parsed study table; see :func:`load`."""
    fname = path.name if path is not None else "<study>"
    quick_table = raw.get("quick", {})
    if not isinstance(quick_table, dict):
        raise InputError(f"{fname}: [quick]: expected a table of overrides")
    merged = {k: v for k, v in raw.items() if k != "quick"}
    if quick:
        merged = deep_merge(merged, quick_table)
    if overrides:
        merged = deep_merge(merged, overrides)
    root = _Table(merged, fname, "", base=path.parent if path else Path.cwd())
    root.allow("quick")
    study = root.table("study")
    name = study.str("name")
    kind = study.str("kind", choices=KINDS)
    title = study.str("title", default=name)
    description = study.str("description", default="")
    study.done()
    body: Any
    if kind == "paper":
        body = _paper(root)
    elif kind == "pareto":
        body = _pareto(root)
    elif kind == "robustness":
        body = _robustness(root)
    else:
        body = _composite(root, quick=quick)
    root.done()
    digest_src: dict[str, Any] = {"study": merged, "quick": quick}
    if isinstance(body, CompositeStudy):
        digest_src["parts"] = [p.digest for p in body.parts]
    digest = hashlib.sha256(
        json.dumps(digest_src, sort_keys=True, default=str).encode()
    ).hexdigest()
    return Spec(name, kind, title, description, path, quick, body, digest)


# ---------------------------------------------------------------------------------------
# kinds
# ---------------------------------------------------------------------------------------
def _source(t: _Table, sim: dict[str, Any]) -> Source:
    scenario = t.str("scenario", default=None)
    trajectory = t.path("trajectory", default=None)
    if (scenario is None) == (trajectory is None):
        raise t.error("scenario", "exactly one of 'scenario' or 'trajectory' (a .npz file)")
    overrides = t.get("overrides", default={}, kind=dict, what="a table of simulate overrides")
    return Source(
        scenario=scenario,
        trajectory=trajectory,
        dt=sim["dt"],
        seed=sim["seed"],
        t_end=sim["t_end"],
        overrides=dict(overrides),
    )


def _simulation(root: _Table) -> dict[str, Any]:
    sim = root.table("simulation", default={})
    out = {
        "dt": sim.float("dt", default=1e-3, gt=0, le=0.01),
        "seed": sim.int("seed", default=0, ge=0),
        "t_end": sim.float("t_end", default=None, gt=0),
    }
    sim.done()
    return out


def _paper(root: _Table) -> PaperStudy:
    sim = _simulation(root)
    cases = []
    for c in root.tables("cases"):
        label = c.str("label")
        src = _source(c, sim)
        fosmo = c.str("fosmo")
        sosmo = c.str("sosmo")
        c.done()
        cases.append(PaperCase(label, src, fosmo, sosmo))
    if not cases:
        raise root.error("cases", "at least one [[cases]] table")
    cl = root.table("claims", default={})
    claims = PaperClaims(
        chattering_window=cl.float("chattering_window", default=2.0, gt=0),
        chattering_start=cl.float("chattering_start", default=0.5, ge=0),
        chattering_ratio_min=cl.float("chattering_ratio_min", default=2.0, gt=0),
        nrmse_max=cl.float("nrmse_max", default=10.0, gt=0),
    )
    cl.done()
    ob = root.table("observer", default={})
    init = ob.str("init", default="preset", choices=INITS)
    compare = ob.str_list("compare_inits", default=[], choices=INITS)
    ob.done()
    return PaperStudy(tuple(cases), claims, init, tuple(c for c in compare if c != init))


def _pareto(root: _Table) -> ParetoStudy:
    sim = _simulation(root)
    tu = root.table("tuning")
    observers = tu.str_list("observers", default=list(OBSERVERS), choices=OBSERVERS)
    scenarios = [tu.npz(n) for n in tu.str_list("scenarios", default=["chicane-60", "chicane-80"])]
    trials = tu.int("trials", ge=1)
    batch = tu.int("batch", default=64, ge=1)
    sampler = tu.str("sampler", default="nsga2", choices=("nsga2", "tpe", "gp", "random"))
    seed = tu.int("seed", default=0, ge=0)
    nrmse_max = tu.float("nrmse_max", default=10.0, gt=0)
    tu.done()
    bl = root.table("baseline", default={})
    presets = bl.str_list("presets", default=[])
    random_sweep = bl.bool("random_sweep", default=True)
    bl.done()
    return ParetoStudy(
        tuple(observers),
        tuple(scenarios),
        trials,
        batch,
        sampler,
        seed,
        nrmse_max,
        sim["dt"],
        sim["t_end"],
        tuple(presets),
        random_sweep,
    )


def _robustness(root: _Table) -> RobustnessStudy:
    sim = _simulation(root)
    pr = root.table("presets")
    presets = pr.str_list("paper")
    tuned_from = pr.str("tuned_from", default=None)
    pr.done()
    co = root.table("conditions", default={})
    scenario = co.npz(co.str("scenario", default="chicane-60"))
    encoders = co.str_list("encoders", default=[])
    noise = co.float_list("angle_noise", default=[], ge=0)
    surfaces = co.str_list("surfaces", default=[])
    scenarios = co.str_list("scenarios", default=[])
    mism = []
    for m in co.tables("mismatch"):
        mism.append(
            Mismatch(
                label=m.str("label"),
                radius=m.float("radius", default=1.0, gt=0),
                inertia=m.float("inertia", default=1.0, gt=0),
            )
        )
        m.done()
    co.done()
    heatmaps = []
    for h in root.tables("heatmaps"):
        observer = h.str("observer", choices=OBSERVERS)
        hm = Heatmap(
            observer=observer,
            scenario=h.npz(h.str("scenario", default=scenario)),
            x=h.str("x"),
            y=h.str("y"),
            x_range=h.range("x_range"),
            y_range=h.range("y_range"),
            n=tuple(h.int_list("n", length=2, ge=2)),  # type: ignore[arg-type]
            fixed={
                k: h.sub("fixed").float(k, gt=0)
                for k in h.get("fixed", default={}, kind=dict, what="a table of gain values")
            },
            fixed_from=h.str("fixed_from", default=None),
            metrics=tuple(h.str_list("metrics", default=["t_conv", "chattering", "nrmse_force"])),
        )
        h.done()
        heatmaps.append(hm)
    mc = None
    if "montecarlo" in root.raw:
        m = root.table("montecarlo")
        var_raw = m.get("variations", kind=dict, what="a table name = [low, high]")
        variations = {}
        for k in var_raw:
            variations[k] = m.sub("variations").range(k, positive=False)
        mc = MonteCarlo(
            scenario=m.str("scenario", default=scenario),  # simulate_batch: a name
            n=m.int("n", ge=2),
            seed=m.int("seed", default=0, ge=0),
            variations=variations,
        )
        m.done()
    return RobustnessStudy(
        tuple(presets),
        tuned_from,
        scenario,
        sim["dt"],
        sim["t_end"],
        tuple(encoders),
        tuple(noise),
        tuple(surfaces),
        tuple(mism),
        tuple(scenarios),
        tuple(heatmaps),
        mc,
    )


def _composite(root: _Table, *, quick: bool) -> CompositeStudy:
    parts = []
    for p in root.tables("parts"):
        study = p.str("study")
        over = p.get("overrides", default={}, kind=dict, what="a table of overrides")
        quick_over = p.get("quick", default={}, kind=dict, what="a table of overrides")
        p.done()
        if quick:
            over = deep_merge(over, quick_over)
        beside = root.base / (study if study.endswith(".toml") else f"{study}.toml")
        try:
            path = beside if beside.is_file() else resolve(study)
        except InputError as exc:
            raise p.error("study", f"a known study ({exc})") from None
        sub = load(path, quick=quick, overrides=over)
        if sub.kind == "composite":
            raise root.error("parts", f"a non-composite study, got {study!r}")
        parts.append(sub)
    if not parts:
        raise root.error("parts", "at least one [[parts]] table")
    return CompositeStudy(tuple(parts))


# ---------------------------------------------------------------------------------------
# the validating reader
# ---------------------------------------------------------------------------------------
class _Table:
    """A TOML table with typed getters whose errors name file, key and expectation."""

    def __init__(self, raw: Any, fname: str, section: str, base: Path) -> None:
        if not isinstance(raw, dict):
            raise InputError(f"{fname}: [{section}]: expected a table, got {raw!r}")
        self.raw = raw
        self.fname = fname
        self.section = section
        self.base = base
        self.used: set[str] = set()

    # errors ------------------------------------------------------------------------
    def where(self, key: str) -> str:
        return f"{self.fname}: [{self.section}] {key}" if self.section else f"{self.fname}: {key}"

    def error(self, key: str, expected: str, got: Any = _REQUIRED) -> InputError:
        tail = "" if got is _REQUIRED else f", got {got!r}"
        return InputError(f"{self.where(key)}: expected {expected}{tail}")

    def allow(self, *keys: str) -> None:
        self.used.update(keys)

    def done(self) -> None:
        unknown = sorted(set(self.raw) - self.used)
        if unknown:
            valid = ", ".join(sorted(self.used)) or "none"
            raise InputError(f"{self.where(unknown[0])}: unknown key; valid keys here: {valid}")

    # getters -----------------------------------------------------------------------
    def get(self, key: str, *, default: Any = _REQUIRED, kind: type | tuple, what: str) -> Any:
        self.used.add(key)
        if key not in self.raw:
            if default is _REQUIRED:
                raise self.error(key, what + " (missing)")
            return default
        v = self.raw[key]
        if not isinstance(v, kind) or (isinstance(v, bool) and kind in (int, float, (int, float))):
            raise self.error(key, what, v)
        return v

    def str(self, key: str, *, default: Any = _REQUIRED, choices: tuple | None = None) -> Any:
        what = f"one of {', '.join(choices)}" if choices else "a string"
        v = self.get(key, default=default, kind=str, what=what)
        if v is not None and choices and v not in choices:
            raise self.error(key, what, v)
        return v

    def float(
        self,
        key: str,
        *,
        default: Any = _REQUIRED,
        gt: float | None = None,
        ge: float | None = None,
        le: float | None = None,
    ) -> Any:
        what = "a number" + _bounds(gt, ge, le)
        v = self.get(key, default=default, kind=(int, float), what=what)
        if v is None:
            return None
        v = float(v)
        if (
            (gt is not None and not v > gt)
            or (ge is not None and not v >= ge)
            or (le is not None and not v <= le)
        ):
            raise self.error(key, what, v)
        return v

    def int(self, key: str, *, default: Any = _REQUIRED, ge: int | None = None) -> Any:
        what = "an integer" + _bounds(None, ge, None)
        v = self.get(key, default=default, kind=int, what=what)
        if v is not None and ge is not None and v < ge:
            raise self.error(key, what, v)
        return v

    def bool(self, key: str, *, default: Any = _REQUIRED) -> Any:
        return self.get(key, default=default, kind=bool, what="true or false")

    def path(self, key: str, *, default: Any = _REQUIRED) -> Path | None:
        v = self.get(key, default=default, kind=str, what="a file path")
        if v is None:
            return None
        p = Path(v)
        return p if p.is_absolute() else self.base / p

    def npz(self, name: str) -> str:
        """A scenario name as is; a relative ``.npz`` path made relative to the file."""
        if name.endswith(".npz") and not Path(name).is_absolute():
            return str(self.base / name)
        return name

    def str_list(
        self, key: str, *, default: Any = _REQUIRED, choices: tuple | None = None
    ) -> list[str]:
        what = "a list of strings" + (f" from {', '.join(choices)}" if choices else "")
        v = self.get(key, default=default, kind=list, what=what)
        if not all(isinstance(s, str) for s in v) or (choices and not all(s in choices for s in v)):
            raise self.error(key, what, v)
        return list(v)

    def float_list(self, key: str, *, default: Any = _REQUIRED, ge: float | None = None) -> list:
        what = "a list of numbers" + _bounds(None, ge, None)
        v = self.get(key, default=default, kind=list, what=what)
        ok = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
        if not ok or (ge is not None and any(x < ge for x in v)):
            raise self.error(key, what, v)
        return [float(x) for x in v]

    def int_list(self, key: str, *, length: int, ge: int) -> list[int]:
        what = f"a list of {length} integers >= {ge}"
        v = self.get(key, kind=list, what=what)
        if len(v) != length or not all(
            isinstance(x, int) and not isinstance(x, bool) and x >= ge for x in v
        ):
            raise self.error(key, what, v)
        return list(v)

    def range(self, key: str, *, positive: bool = True) -> tuple[float, float]:
        what = "[low, high] with " + ("0 < low < high" if positive else "low < high")
        v = self.get(key, kind=list, what=what)
        ok = len(v) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
        if not ok or not v[0] < v[1] or (positive and v[0] <= 0):
            raise self.error(key, what, v)
        return float(v[0]), float(v[1])

    def sub(self, key: str) -> _Table:
        self.used.add(key)
        name = f"{self.section}.{key}" if self.section else key
        return _Table(self.raw.get(key, {}), self.fname, name, self.base)

    def table(self, key: str, *, default: Any = _REQUIRED) -> _Table:
        self.used.add(key)
        if key not in self.raw:
            if default is _REQUIRED:
                raise InputError(f"{self.fname}: [{self._name(key)}]: missing table")
            return _Table(default, self.fname, self._name(key), self.base)
        if not isinstance(self.raw[key], dict):
            raise self.error(key, "a table", self.raw[key])
        return _Table(self.raw[key], self.fname, self._name(key), self.base)

    def tables(self, key: str) -> list[_Table]:
        self.used.add(key)
        v = self.raw.get(key, [])
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            raise self.error(key, f"an array of tables ([[{self._name(key)}]])", v)
        return [
            _Table(x, self.fname, f"{self._name(key)}[{i}]", self.base) for i, x in enumerate(v)
        ]

    def _name(self, key: str) -> str:
        return f"{self.section}.{key}" if self.section else key


def _bounds(gt: float | None, ge: float | None, le: float | None) -> str:
    parts = []
    if gt is not None:
        parts.append(f"> {gt:g}")
    if ge is not None:
        parts.append(f">= {ge:g}")
    if le is not None:
        parts.append(f"<= {le:g}")
    return (" " + " and ".join(parts)) if parts else ""
