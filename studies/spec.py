"""Read a study TOML file into the dataclasses of :mod:`studies.schema`, validated.

A study file has a ``[study]`` table (``name``, ``kind``, ``title``, ``description``) and
the tables its kind reads (see :data:`KINDS`). The name is one path component (it names
the default report folder and the cache folders; :data:`NAME`); every preset, scenario
and trajectory file a study names is checked here, so bad input fails before any work.
A ``[quick]`` table holds overrides that ``--quick`` deep-merges over the file before
validation, so a quick run is the same study on a smaller budget, never a different
code path. A ``composite`` study (the main job) lists ``[[parts]]``, each naming another
study plus its own overrides.

Every error is an :class:`~models.errors.InputError` naming the file, the key and what is
expected, e.g. ``paper.toml: [claims] nrmse_max must be a finite number > 0, got 'ten'``
(the getters of :class:`studies.toml_table.Table`).

Keys by kind (defaults in brackets; the shipped files are commented examples):

``paper``
    ``[simulation] dt [1e-3], seed [0], t_end [none]``; ``[[cases]] label, scenario |
    trajectory (.npz, relative to the file), fosmo, sosmo (preset names or paths),
    overrides [{}]``; ``[observer] init ["ls-slope", smo.DEFAULT_COMPARISON_INIT; "preset":
    each preset's own], compare_inits [[]]``; ``[claims] chattering_window [2.0 s],
    chattering_start [0 s], chattering_ratio_min [2.0], nrmse_max [smo.NRMSE_LIMIT = 20,
    % of the force scale]``.
``pareto``
    ``[simulation]`` as above; ``[tuning] observers [fosmo, sosmo] (and kalman), schemes
    [[euler]] (each SMO under each), suite [none] (a shipped suite or a suite file) or
    scenarios (names or .npz) [chicane-60, chicane-80], test_suite ["test" with a suite,
    else none; "none": no validation], aggregate [max], trials, batch [64], sampler
    [nsga2], seed [0], nrmse_max [smo.NRMSE_LIMIT, % of the force scale], init
    ["ls-slope"], workers [0: one process per core]``; ``[baseline] presets [[]],
    random_sweep [true], seeds [3]``.
``robustness``
    ``[simulation]``; ``[presets] paper, tuned_from [none]``; ``[observer] init
    ["ls-slope"; "preset": each preset's own]``; ``[conditions] scenario,
    encoders, angle_noise, surfaces, scenarios,
    mismatch = [{label, radius, inertia, rolling}]``;
    ``[[heatmaps]] observer, scenario, x, y, x_range, y_range, n = [nx, ny], fixed [{}],
    fixed_from [none] (a preset for the other gains), metrics``, ``nx * ny`` at most
    ``schema.MAX_HEATMAP``; ``[montecarlo] scenario, n (at most ``schema.MAX_VARIANTS``),
    seed, variations = {field = [low, high]}``. Every seed is in ``[0, 2**32)``.
``composite``
    ``[[parts]] study (name or path), overrides [{}], quick [{}]``.
"""

from __future__ import annotations

import copy
import hashlib
import importlib.resources
import json
import re
from pathlib import Path
from typing import Any

from models.errors import InputError
from models.limits import parse_toml
from models.scenarios import scenario as _scenario
from models.torque import TORQUES
from smo import DEFAULT_COMPARISON_INIT, NRMSE_LIMIT, Mismatch
from smo import INITS as SMO_INITS
from smo import presets as presets_mod
from tuning.aggregate import DEFAULT_AGGREGATE, QUANTILES
from tuning.suite import DEFAULT_TEST
from tuning.suite_file import load as load_suite
from tuning.suite_file import names as suite_names

from .schema import (
    FORMS,
    INITS,
    KINDS,
    MAX_HEATMAP,
    MAX_VARIANTS,
    OBSERVERS,
    SCHEMES,
    TUNED_OBSERVERS,
    CompositeStudy,
    Heatmap,
    MonteCarlo,
    PaperCase,
    PaperClaims,
    PaperStudy,
    ParetoStudy,
    RobustnessStudy,
    Source,
    Spec,
    TorqueCost,
)
from .toml_table import REQUIRED, Table

__all__ = ["KINDS", "deep_merge", "from_dict", "load", "names", "resolve"]

#: a study name: it names the report folder and the cache folders, so one path component
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
NAME_RULE = "1 to 64 letters, digits, '.', '-', '_', starting with a letter or digit"
#: a case label: free text on one line (it names figures through a file stem)
LABEL_MAX = 64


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
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"study file {str(path)!r} cannot be read: {exc}") from None
    return parse_toml(text, path.name)  # nesting and integers bounded (models.limits)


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
    return _from_dict(_read_toml(path), path, quick, overrides, ())


def from_dict(
    raw: dict[str, Any],
    *,
    path: Path | None = None,
    quick: bool = False,
    overrides: dict[str, Any] | None = None,
) -> Spec:
    """Validate an already-parsed study table; see :func:`load`."""
    return _from_dict(raw, path, quick, overrides, ())


def _from_dict(
    raw: dict[str, Any],
    path: Path | None,
    quick: bool,
    overrides: dict[str, Any] | None,
    chain: tuple[Path, ...],
) -> Spec:
    """:func:`from_dict`; ``chain`` holds the files of the composites being read around
    this one (outermost first), so a composite that includes itself is named."""
    fname = path.name if path is not None else "<study>"
    if path is not None:
        chain = (*chain, path.resolve())
    quick_table = raw.get("quick", {})
    if not isinstance(quick_table, dict):
        raise InputError(f"{fname}: [quick]: expected a table of overrides")
    merged = {k: v for k, v in raw.items() if k != "quick"}
    if quick:
        merged = deep_merge(merged, quick_table)
    if overrides:
        merged = deep_merge(merged, overrides)
    root = Table(merged, fname, "", base=path.parent if path else Path.cwd())
    root.allow("quick")
    study = root.table("study")
    name = study.string("name")
    if not NAME.fullmatch(name):
        raise study.error("name", NAME_RULE, name)
    kind = study.string("kind", choices=KINDS)
    title = study.string("title", default=name)
    description = study.string("description", default="")
    study.done()
    body: Any
    if kind == "paper":
        body = _paper(root)
    elif kind == "pareto":
        body = _pareto(root)
    elif kind == "robustness":
        body = _robustness(root, quick)
    else:
        body = _composite(root, quick=quick, chain=chain)
    root.done()
    digest_src: dict[str, Any] = {"study": merged, "quick": quick}
    if isinstance(body, CompositeStudy):
        digest_src["parts"] = [p.digest for p in body.parts]
    if isinstance(body, RobustnessStudy) and body.tuned_from is not None:
        digest_src["tuned_from"] = body.tuned_from.digest
    digest = hashlib.sha256(
        json.dumps(digest_src, sort_keys=True, default=str).encode()
    ).hexdigest()
    return Spec(name, kind, title, description, path, quick, body, digest)


# ---------------------------------------------------------------------------------------
# kinds
# ---------------------------------------------------------------------------------------
def _label(t: Table, key: str) -> str:
    """A case label: non-empty, at most :data:`LABEL_MAX` characters, printable."""
    v = t.string(key)
    if not v.strip() or len(v) > LABEL_MAX or not v.isprintable():
        raise t.error(key, f"a label of 1 to {LABEL_MAX} printable characters on one line", v)
    return v


def _preset(t: Table, key: str, default: Any = REQUIRED) -> Any:
    """A preset name or file, read now so that a bad one fails before any work."""
    v = t.string(key, default=default)
    if v is not None:
        try:
            presets_mod.load(v)
        except InputError as exc:
            raise InputError(f"{t.where(key)}: {exc}") from None
    return v


def _check_scenario(t: Table, key: str, name: str) -> None:
    """Refuse an unknown scenario name or a missing ``.npz`` file (before any work)."""
    if name.endswith(".npz"):
        if not Path(name).is_file():
            raise t.error(key, "a scenario name or an existing .npz file", name)
        return
    try:
        _scenario(name)
    except InputError as exc:
        raise InputError(f"{t.where(key)}: {exc}") from None


def _source(t: Table, sim: dict[str, Any]) -> Source:
    scenario = t.string("scenario", default=None)
    trajectory = t.path("trajectory", default=None)
    if (scenario is None) == (trajectory is None):
        raise t.error("scenario", "exactly one of 'scenario' or 'trajectory' (a .npz file)")
    if trajectory is not None and not trajectory.is_file():
        raise t.error("trajectory", "an existing .npz file", str(trajectory))
    if scenario is not None:
        _check_scenario(t, "scenario", scenario)
    overrides = t.get("overrides", default={}, kind=dict, what="a table of simulate overrides")
    return Source(
        scenario=scenario,
        trajectory=trajectory,
        dt=sim["dt"],
        seed=sim["seed"],
        t_end=sim["t_end"],
        overrides=dict(overrides),
    )


def _simulation(root: Table) -> dict[str, Any]:
    sim = root.table("simulation", default={})
    out = {
        "dt": sim.number("dt", default=1e-3, gt=0, le=0.01),
        "seed": sim.seed(),
        "t_end": sim.number("t_end", default=None, gt=0),
    }
    sim.done()
    return out


def _paper(root: Table) -> PaperStudy:
    sim = _simulation(root)
    cases: list[PaperCase] = []
    for c in root.tables("cases"):
        label = _label(c, "label")
        if label in [k.label for k in cases]:
            raise c.error("label", "distinct from the other cases' labels", label)
        src = _source(c, sim)
        fosmo = _preset(c, "fosmo")
        sosmo = _preset(c, "sosmo")
        c.done()
        cases.append(PaperCase(label, src, fosmo, sosmo))
    if not cases:
        raise root.error("cases", "at least one [[cases]] table")
    cl = root.table("claims", default={})
    claims = PaperClaims(
        chattering_window=cl.number("chattering_window", default=2.0, gt=0),
        chattering_start=cl.number("chattering_start", default=0.0, ge=0),
        chattering_ratio_min=cl.number("chattering_ratio_min", default=2.0, gt=0),
        nrmse_max=cl.number("nrmse_max", default=NRMSE_LIMIT, gt=0),
    )
    cl.done()
    ob = root.table("observer", default={})
    init = ob.string("init", default=DEFAULT_COMPARISON_INIT, choices=INITS)
    compare = ob.strings("compare_inits", default=[], choices=INITS)
    ob.done()
    return PaperStudy(tuple(cases), claims, init, tuple(c for c in compare if c != init))


def _pareto(root: Table) -> ParetoStudy:
    sim = _simulation(root)
    tu = root.table("tuning")
    observers = tu.strings("observers", default=list(OBSERVERS), choices=TUNED_OBSERVERS)
    schemes = tu.strings("schemes", default=["euler"], choices=SCHEMES)
    forms = tu.strings("forms", default=["plain"], choices=FORMS)
    lists = (("observers", observers, TUNED_OBSERVERS), ("schemes", schemes, SCHEMES))
    for key, given, choices in (*lists, ("forms", forms, FORMS)):
        if not given:
            raise tu.error(key, f"a non-empty list from {', '.join(choices)}", given)
    suite = _suite(tu, "suite")
    if suite is not None and "scenarios" in tu.raw:
        raise tu.error("scenarios", "either 'suite' or 'scenarios', not both")
    test_suite = _suite(tu, "test_suite", default=DEFAULT_TEST if suite is not None else None)
    aggregate = tu.string("aggregate", default=DEFAULT_AGGREGATE, choices=tuple(QUANTILES))
    scenarios = (
        []
        if suite is not None
        else [tu.npz(n) for n in tu.strings("scenarios", default=["chicane-60", "chicane-80"])]
    )
    for i, sc in enumerate(scenarios):
        _check_scenario(tu, f"scenarios[{i}]", sc)
    trials = tu.integer("trials", ge=1)
    batch = tu.integer("batch", default=64, ge=1)
    sampler = tu.string("sampler", default="nsga2", choices=("nsga2", "tpe", "gp", "random"))
    seed = tu.seed()
    nrmse_max = tu.number("nrmse_max", default=NRMSE_LIMIT, gt=0)
    init = tu.string("init", default=DEFAULT_COMPARISON_INIT, choices=tuple(SMO_INITS))
    workers = tu.integer("workers", default=0, ge=0)
    tu.done()
    bl = root.table("baseline", default={})
    presets = bl.strings("presets", default=[])
    random_sweep = bl.boolean("random_sweep", default=True)
    seeds = bl.integer("seeds", default=3, ge=1)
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
        init,
        seeds,
        tuple(schemes),
        suite,
        test_suite,
        aggregate,
        workers,
        tuple(dict.fromkeys(forms)),
    )


def _suite(t: Table, key: str, default: str | None = None) -> str | None:
    """A suite key: a shipped suite name, a suite TOML path (relative to the study
    file; returned absolute) or ``"none"``; parsed here so a bad suite fails before any
    work (:func:`tuning.suite_file.load`)."""
    given = t.string(key, default=default)
    if given is None or given == "none":
        return None
    if given in suite_names():
        return str(given)
    p = Path(given)
    value = str(p if p.is_absolute() else (t.base / p).resolve())
    if not Path(value).is_file():
        shipped = ", ".join(suite_names())
        raise t.error(
            key, f"a shipped suite ({shipped}), a suite file or 'none' (no file {value})", given
        )
    try:
        load_suite(value)
    except InputError as exc:
        raise InputError(f"{t.where(key)}: {exc}") from None
    return value


def _robustness(root: Table, quick: bool) -> RobustnessStudy:
    sim = _simulation(root)
    pr = root.table("presets")
    presets = _preset_names(pr, "paper")
    tuned_name = pr.string("tuned_from", default=None)
    tuned_from = None
    if tuned_name is not None:  # resolved and validated now; the runner builds it first
        try:
            tuned_from = load(resolve(tuned_name), quick=quick)
        except InputError as exc:
            raise InputError(f"{pr.where('tuned_from')}: {exc}") from None
        if tuned_from.kind != "pareto":
            raise pr.error("tuned_from", "a pareto study", f"{tuned_name} ({tuned_from.kind})")
    pr.done()
    ob = root.table("observer", default={})
    init = ob.string("init", default=DEFAULT_COMPARISON_INIT, choices=INITS)
    ob.done()
    co = root.table("conditions", default={})
    scenario = co.npz(co.string("scenario", default="chicane-60"))
    encoders = co.strings("encoders", default=[])
    noise = co.numbers("angle_noise", default=[], ge=0)
    surfaces = co.strings("surfaces", default=[])
    scenarios = co.strings("scenarios", default=[])
    mism = _mismatches(co)
    co.done()
    heatmaps = tuple(_heatmap(h, scenario) for h in root.tables("heatmaps"))
    mc = _montecarlo(root.table("montecarlo"), scenario) if "montecarlo" in root.raw else None
    torque = _torque_cost(root.table("torque")) if "torque" in root.raw else None
    return RobustnessStudy(
        tuple(presets),
        tuned_from,
        scenario,
        sim["dt"],
        sim["t_end"],
        tuple(encoders),
        tuple(noise),
        tuple(surfaces),
        mism,
        tuple(scenarios),
        heatmaps,
        mc,
        init,
        torque,
    )


def _preset_names(t: Table, key: str) -> list[str]:
    """A list of preset names or files, each loaded now so a bad one fails before work."""
    names = t.strings(key)
    for i, v in enumerate(names):
        try:
            presets_mod.load(v)
        except InputError as exc:
            raise InputError(f"{t.where(f'{key}[{i}]')}: {exc}") from None
    return names


def _torque_cost(t: Table) -> TorqueCost:
    """The ``[torque]`` table: presets, torque classes and the default test suite."""
    names = _preset_names(t, "presets")
    classes = t.strings("classes", default=list(TORQUES), choices=tuple(TORQUES))
    suite = _suite(t, "suite", default=DEFAULT_TEST)
    if suite is None:
        raise t.error("suite", "a test suite (not 'none')", "none")
    tc = TorqueCost(tuple(names), tuple(classes), suite, t.boolean("nominal_only", default=False))
    t.done()
    return tc


def _mismatches(co: Table) -> dict[str, Mismatch]:
    """``[[conditions.mismatch]]``: label -> ``smo.Mismatch`` (labels distinct)."""
    out: dict[str, Mismatch] = {}
    for m in co.tables("mismatch"):
        label = m.string("label")
        if label in out:
            raise m.error("label", "distinct from the other mismatch labels", label)
        out[label] = Mismatch(
            radius=m.number("radius", default=1.0, gt=0),
            inertia=m.number("inertia", default=1.0, gt=0),
            rolling=m.number("rolling", default=1.0, ge=0),
        )
        m.done()
    return out


def _heatmap(h: Table, scenario: str) -> Heatmap:
    """One ``[[heatmaps]]`` table; the scenario defaults to the conditions' one."""
    fixed = h.get("fixed", default={}, kind=dict, what="a table of gain values")
    hm = Heatmap(
        observer=h.string("observer", choices=OBSERVERS),
        scenario=h.npz(h.string("scenario", default=scenario)),
        x=h.string("x"),
        y=h.string("y"),
        x_range=h.interval("x_range"),
        y_range=h.interval("y_range"),
        n=tuple(h.integers("n", length=2, ge=2, prod=MAX_HEATMAP)),  # type: ignore[arg-type]
        fixed={k: h.sub("fixed").number(k, gt=0) for k in fixed},
        fixed_from=_preset(h, "fixed_from", default=None),
        metrics=tuple(h.strings("metrics", default=["t_settle", "chattering", "nrmse_force"])),
    )
    h.done()
    return hm


def _montecarlo(m: Table, scenario: str) -> MonteCarlo:
    """The ``[montecarlo]`` table: ``variations = {field = [low, high]}``."""
    var_raw = m.get("variations", kind=dict, what="a table name = [low, high]")
    variations = {k: m.sub("variations").interval(k, positive=False) for k in var_raw}
    mc = MonteCarlo(
        scenario=m.string("scenario", default=scenario),  # simulate_batch: a name
        n=m.integer("n", ge=2, le=MAX_VARIANTS),
        seed=m.seed(),
        variations=variations,
    )
    m.done()
    return mc


def _composite(root: Table, *, quick: bool, chain: tuple[Path, ...]) -> CompositeStudy:
    parts: list[Spec] = []
    for p in root.tables("parts"):
        study = p.string("study")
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
        if path.resolve() in chain:  # before reading it: it would read itself forever
            loop = [*chain[chain.index(path.resolve()) :], path.resolve()]
            raise p.error(
                "study",
                "a study that does not include this one (a cycle: "
                + " -> ".join(q.name for q in loop)
                + ")",
                study,
            )
        sub = _from_dict(_read_toml(path), path, quick, over, chain)
        if sub.kind == "composite":
            raise root.error("parts", f"a non-composite study, got {study!r}")
        if any(q.name == sub.name for q in parts):  # its report files would be written twice
            raise p.error("study", "a study not listed before (each part once)", study)
        parts.append(sub)
    if not parts:
        raise root.error("parts", "at least one [[parts]] table")
    return CompositeStudy(tuple(parts))
