r"""Suite files: the TOML format of a :class:`~tuning.suite.Suite`, read and checked.

:func:`load` takes a shipped suite's name (:func:`names`, ``tuning/suites/*.toml``) or a
path; :func:`loads` and :func:`parse` take text or a mapping. Every problem of a file
gets its own line, all in one :class:`~models.errors.InputError`.

File format
-----------
::

    name = "train"                  # required
    description = "..."
    sensor = "enc-2048"             # the suite's sensor class (docs/sensors.md): every
                                    # case reads it (seeded per case), nothing varies it
    regime = "driving"              # what its fronts trade (tuning.regime): "driving"
                                    # (default) or "slip" (ABS / traction control)
    torque = "exact"                # the torque class every case is measured with
                                    # (models.torque.TORQUES; default exact, the true
                                    # torques), seeded per case like the sensor
    seed = 1                        # Monte Carlo seed of the whole suite (default 0)
    dt = 0.001                      # simulation step [s] (default 1e-3)
    encoder = "enc-2048-noisy"      # default sensor (models.encoder.ENCODERS)
    nominal_first = true            # variant 0 of every entry: no variation (default)

    [vary]                          # Monte Carlo distributions shared by every entry
    mass = [1100.0, 1400.0]         # two numbers: uniform range
    encoder = ["enc-2048-noisy", "enc-2048-noisy", "abs-48"]   # strings: a choice
    tire_stiffness = { choice = [0.85, 1.0, 1.15] }            # numbers: a choice

    [[scenario]]
    name = "chicane-60"             # a registered scenario (or file = "x.npz")
    label = "chicane-60"            # default: the name (the file's stem)
    variants = 4                    # cases drawn from this entry (default 1)
    set = { duration = 9.0 }        # fixed values for all its variants
    vary = { mu = false }           # changes to [vary]: false drops a key

Keys of ``set`` and ``vary`` (:data:`KEYS`): the overrides of :func:`models.simulate`
(``mass`` [kg], ``mu``, ``surface``, ``speed`` [m/s], ``duration`` [s], ...), and
``speed_kmh`` [km/h], ``tire_stiffness`` (factor on the Magic Formula ``B`` of both
directions: slip stiffness at the same peak force), ``encoder`` (a sensor name),
``noise_std`` (the encoder's noise [rad]), ``model_radius`` and ``model_inertia`` (the
observer's ``r_hat / r`` and ``J_hat / J``). ``mu`` (one peak friction for the whole
road) and ``surface`` replace the road's surfaces, so neither may touch a scenario with
a friction step; ``duration``, ``rolling_resistance_on`` and ``slip_control`` are shared
by a batch and cannot vary. A file entry takes only the sensor and model keys.

Variants (:func:`draw`)
-----------------------
Entry ``L`` with ``n`` variants gives cases ``L#0 .. L#(n-1)``. With ``nominal_first``,
``L#0`` has the ``set`` values only. The other ``m`` variants are a Latin hypercube:
each range is cut into ``m`` equal strata, each used once, at a uniform point inside it;
a choice list is repeated to length ``m`` (so repeating an item weights it) and
shuffled. Each key draws from its own stream, ``SeedSequence([seed, crc32(L),
crc32(key)])``, so adding a key or an entry leaves the others' draws as they were. Every
case gets a seed, ``SeedSequence([seed, crc32(L), k])``, for its encoder noise and edge
phases, its torque class's draws and noise, and for the road texture where
``mu_noise > 0`` (else the road seed is 0, so a case's ground truth is the one
``models.simulate`` gives for the same values).
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
import os
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from models.encoder import ENCODERS
from models.errors import InputError
from models.limits import parse_toml
from models.scenarios import scenario as get_scenario
from models.torque import DEFAULT_TORQUE, TORQUES

from .regime import DEFAULT_REGIME, REGIMES
from .suite import KEYS, MEASURE_KEYS, Suite, SuiteCase

if TYPE_CHECKING:
    pass


#: keys a case adds to :func:`models.simulate`'s overrides, with the valid range
SUITE_KEYS: dict[str, tuple[float | None, float | None, str]] = {
    "speed_kmh": (0.0, None, "km/h"),
    "tire_stiffness": (0.0, None, ""),
    "noise_std": (0.0, None, "rad"),
    "model_radius": (0.0, None, ""),
    "model_inertia": (0.0, None, ""),
}


#: keys a batch shares, so no ``vary``
FIXED_KEYS: tuple[str, ...] = ("duration", "rolling_resistance_on", "surfaces", "slip_control")


_TOP = (
    "name",
    "description",
    "sensor",
    "regime",
    "torque",
    "seed",
    "dt",
    "encoder",
    "nominal_first",
    "vary",
    "scenario",
)


_ENTRY = ("name", "file", "label", "variants", "set", "vary")
#: the keys a suite of one sensor class may not set or vary
SENSOR_KEYS = {"encoder", "noise_std"}


MAX_VARIANTS = 1000


#: the longest case label (labels name figures and table rows)
MAX_LABEL = 64


# -- loading ---------------------------------------------------------------------------
def names() -> list[str]:
    """Names of the shipped suites (``tuning/suites/*.toml``)."""
    folder = importlib.resources.files(__package__).joinpath("suites")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def load(name_or_path: str | os.PathLike[str]) -> Suite:
    """A shipped suite by name (:func:`names`) or a suite file by path.

    Raises
    ------
    InputError
        Neither a shipped name nor a readable file; a file with problems (one line per
        problem, :func:`parse`).
    """
    s = str(name_or_path)
    if s in names():
        text = importlib.resources.files(__package__).joinpath("suites", f"{s}.toml").read_text()
        return loads(text, source=f"package:{s}")
    p = Path(s)
    if not p.is_file():
        raise InputError(
            f"--suite: {s!r} is neither a shipped suite ({', '.join(names())}) nor a file"
        )
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"--suite: cannot read {s!r}: {exc}") from None
    return loads(text, source=str(p), base=p.parent)


def loads(text: str, *, source: str = "<string>", base: Path | None = None) -> Suite:
    """Parse suite TOML ``text`` (:func:`parse`); ``base`` resolves relative files."""
    data = parse_toml(text, f"suite {source}")  # nesting and integers bounded
    return parse(data, source=source, base=base)


def parse(data: Mapping[str, Any], *, source: str = "<dict>", base: Path | None = None) -> Suite:
    """Validate a suite table and draw its cases.

    Every problem found is reported, one line each, in one :class:`InputError`
    (``suite SOURCE: scenario[2] (brake).vary.mass: ...``).
    """
    p = _Problems(f"suite {source}")
    unknown = sorted(set(data) - set(_TOP))
    if unknown:
        p.add("", f"unknown key(s) {', '.join(unknown)}; valid: {', '.join(_TOP)}")
    name = data.get("name")
    if not isinstance(name, str) or not name.strip() or len(name) > 64 or not name.isprintable():
        p.add("name", f"must be 1 to 64 printable characters on one line, got {name!r}")
        name = "?"
    description = data.get("description", "")
    if not isinstance(description, str):
        p.add("description", f"must be a string, got {description!r}")
    seed = data.get("seed", 0)
    if not _is_int(seed) or seed < 0:
        p.add("seed", f"must be an integer >= 0, got {seed!r}")
        seed = 0
    dt = data.get("dt", 1e-3)
    if not _is_num(dt) or not 0 < dt <= 5e-3:
        p.add("dt", f"must be a number in (0, 0.005] s, got {dt!r}")
        dt = 1e-3
    sensor = data.get("sensor")
    if sensor is not None and sensor not in ENCODERS:
        p.add("sensor", f"unknown sensor class {sensor!r}; valid: {', '.join(ENCODERS)}")
        sensor = None
    torque = data.get("torque", DEFAULT_TORQUE)
    if not isinstance(torque, str) or torque not in TORQUES:
        p.add("torque", f"unknown torque class {torque!r}; valid: {', '.join(TORQUES)}")
        torque = DEFAULT_TORQUE
    enc = data.get("encoder", sensor or "enc-2048-noisy")
    if enc not in ENCODERS:
        p.add("encoder", f"unknown sensor {enc!r}; valid: {', '.join(ENCODERS)}")
        enc = "ideal"
    if sensor is not None and enc != sensor:
        p.add("encoder", f"must be the suite's sensor class {sensor!r} (or left out), got {enc!r}")
    regime = data.get("regime", DEFAULT_REGIME)
    if regime not in REGIMES:
        p.add("regime", f"unknown regime {regime!r}; valid: {', '.join(REGIMES)}")
        regime = DEFAULT_REGIME
    nominal_first = data.get("nominal_first", True)
    if not isinstance(nominal_first, bool):
        p.add("nominal_first", f"must be true or false, got {nominal_first!r}")
        nominal_first = True
    vary = data.get("vary", {})
    if not isinstance(vary, Mapping):
        p.add("vary", f"must be a table, got {vary!r}")
        vary = {}
    if sensor is not None:  # one class: car, road and scenario vary, the sensor does not
        for e in [data, *(x for x in data.get("scenario") or [] if isinstance(x, Mapping))]:
            tables = [("vary", e.get("vary")), ("set", e.get("set"))]
            for tname, tbl in tables:
                for k in SENSOR_KEYS & set(tbl if isinstance(tbl, Mapping) else ()):
                    who = "" if e is data else f"scenario {e.get('label') or e.get('name')}: "
                    p.add(
                        f"{tname}.{k}",
                        f"{who}a suite of one sensor class ({sensor}) varies car, road and "
                        "scenario, not the sensor; drop it or drop 'sensor'",
                    )
    entries = data.get("scenario")
    if not isinstance(entries, list) or not entries:
        p.add("scenario", "needs at least one [[scenario]] entry")
        entries = []
    cases: list[SuiteCase] = []
    seen: set[str] = set()
    for i, e in enumerate(entries):
        where = f"scenario[{i}]"
        if not isinstance(e, Mapping):
            p.add(where, f"must be a table, got {e!r}")
            continue
        if isinstance(e.get("name"), str) or isinstance(e.get("file"), str):
            where += f" ({e.get('label') or e.get('name') or e.get('file')})"
        got = _entry(e, where, p, dict(vary), int(seed), float(dt), enc, nominal_first, base)
        for c in got:
            if c.entry in seen and c.variant == 0:
                p.add(where, f"label {c.entry!r} is used by another entry; labels must be unique")
            seen.add(c.entry)
        cases += got
    p.raise_if_any()
    if torque != DEFAULT_TORQUE:
        cases = [c.with_torque(torque) for c in cases]
    return Suite(str(name), str(description), source, tuple(cases), sensor, str(regime))


# -- one entry -------------------------------------------------------------------------
def _entry(
    e: Mapping[str, Any],
    where: str,
    p: _Problems,
    vary: dict[str, Any],
    seed: int,
    dt: float,
    enc_default: str,
    nominal_first: bool,
    base: Path | None,
) -> list[SuiteCase]:
    """The cases of one ``[[scenario]]`` entry (problems go to ``p``; [] if any)."""
    n0 = len(p)
    unknown = sorted(set(e) - set(_ENTRY))
    if unknown:
        p.add(where, f"unknown key(s) {', '.join(unknown)}; valid: {', '.join(_ENTRY)}")
    scen, file = e.get("name"), e.get("file")
    sc_obj = None
    if (scen is None) == (file is None):
        p.add(where, "give exactly one of name (a registered scenario) or file (a .npz)")
        return []
    if scen is not None:
        try:
            sc_obj = get_scenario(scen)
        except InputError as exc:
            p.add(f"{where}.name", str(exc))
            return []
    else:
        if not isinstance(file, str) or not file.endswith(".npz"):
            p.add(f"{where}.file", f"must be a path ending in .npz, got {file!r}")
            return []
        file = Path(file) if Path(file).is_absolute() or base is None else base / file
        if not file.is_file():
            p.add(f"{where}.file", f"trajectory file {str(file)!r} does not exist")
            return []
    label = e.get("label", scen if scen is not None else Path(str(file)).stem)
    if (
        not isinstance(label, str)
        or not label.strip()
        or len(label) > MAX_LABEL
        or not label.isprintable()
        or "#" in label
        or "," in label
    ):
        p.add(
            f"{where}.label",
            f"must be 1 to {MAX_LABEL} printable characters on one line, without '#' or ',', "
            f"got {label!r}",
        )
        return []
    n = e.get("variants", 1)
    if not _is_int(n) or not 1 <= n <= MAX_VARIANTS:
        p.add(f"{where}.variants", f"must be an integer in [1, {MAX_VARIANTS}], got {n!r}")
        return []
    fixed = e.get("set", {})
    own = e.get("vary", {})
    for key, tbl in (("set", fixed), ("vary", own)):
        if not isinstance(tbl, Mapping):
            p.add(f"{where}.{key}", f"must be a table, got {tbl!r}")
            return []
    for k, v in own.items():
        if v is False:
            vary.pop(k, None)
        else:
            vary[k] = v
    for k in fixed:
        vary.pop(k, None)  # a fixed value wins over the suite's distribution
    allowed = KEYS if file is None else MEASURE_KEYS
    for key, tbl in (("set", fixed), ("vary", vary)):
        for k in tbl:
            if k not in KEYS:
                p.add(f"{where}.{key}.{k}", f"unknown key; valid: {', '.join(KEYS)}")
            elif k not in allowed:
                p.add(
                    f"{where}.{key}.{k}",
                    f"a trajectory file is not re-simulated; valid: {', '.join(MEASURE_KEYS)}",
                )
    for k in vary:
        if k in FIXED_KEYS:
            p.add(f"{where}.vary.{k}", "cannot vary (a batch shares it); put it under set")
    road = {"mu", "surface"} & (set(fixed) | set(vary))
    if len(road) == 2:
        p.add(where, "mu and surface both replace the road; give one")
    if road and sc_obj is not None and sc_obj.mu is None and len(sc_obj.surfaces) > 1:
        p.add(
            where,
            f"{'/'.join(sorted(road))} would replace the {len(sc_obj.surfaces)} surfaces of "
            f"{scen} (its friction step); drop it (vary = {{ {sorted(road)[0]} = false }})",
        )
    if "speed" in fixed or "speed" in vary:
        if "speed_kmh" in fixed or "speed_kmh" in vary:
            p.add(where, "speed and speed_kmh both set the speed; give one")
    for k, v in fixed.items():
        _check_value(p, f"{where}.set.{k}", k, v)
    specs = {k: _spec(p, f"{where}.vary.{k}", k, v) for k, v in vary.items()}
    if len(p) > n0:
        return []
    m = n - 1 if nominal_first else n
    drawn = {k: draw(s, m, _seq(seed, label, k)) for k, s in sorted(specs.items()) if s}
    cases = []
    for k in range(n):
        values = dict(fixed)
        j = k - 1 if nominal_first else k
        if j >= 0:
            values.update({key: d[j] for key, d in drawn.items()})
        cseed = int(np.random.SeedSequence([seed, _crc(label), k]).generate_state(1)[0])
        try:
            cases.append(_case(label, k, scen, file, values, enc_default, cseed, dt))
        except InputError as exc:
            p.add(f"{where} variant {k}", str(exc))
    return cases


def _case(
    entry: str,
    k: int,
    scen: str | None,
    file: Path | None,
    values: Mapping[str, Any],
    enc_default: str,
    seed: int,
    dt: float,
) -> SuiteCase:
    values = dict(values)
    enc_name = str(values.pop("encoder", enc_default))
    enc = dataclasses.replace(ENCODERS[enc_name], seed=seed)
    if "noise_std" in values:
        enc = dataclasses.replace(enc, noise_std=float(values.pop("noise_std")))
    mismatch = {
        "radius": float(values.pop("model_radius", 1.0)),
        "inertia": float(values.pop("model_inertia", 1.0)),
    }
    stiff = float(values.pop("tire_stiffness", 1.0))
    if "speed_kmh" in values:
        values["speed"] = float(values.pop("speed_kmh")) / 3.6
    if "surfaces" in values:
        values["surfaces"] = tuple((float(x), str(s)) for x, s in values["surfaces"])
    over = {k: (float(v) if _is_num(v) else v) for k, v in sorted(values.items())}
    road_seed = seed if float(over.get("mu_noise", 0.0)) > 0 else 0
    case = SuiteCase(
        label=f"{entry}#{k}",
        entry=entry,
        variant=k,
        scenario=scen,
        file=file,
        overrides=over,
        tire_stiffness=stiff,
        encoder_name=enc_name,
        encoder=enc,
        mismatch=mismatch,
        seed=seed,
        road_seed=road_seed,
        dt=dt,
    )
    if scen is not None:
        from models.case import make_case  # lazy: mujoco

        make_case(scen, dt=dt, seed=road_seed, tire=case.tire(), overrides=over)  # validates
    return case


# -- values and distributions ------------------------------------------------------------
def _check_value(p: _Problems, where: str, key: str, v: Any) -> None:
    """A fixed value: a sensor name, a surface list, or a number in range."""
    if key == "encoder":
        if v not in ENCODERS:
            p.add(where, f"unknown sensor {v!r}; valid: {', '.join(ENCODERS)}")
    elif key in ("surface", "rolling_resistance_on"):
        if not isinstance(v, str):
            p.add(where, f"must be a string, got {v!r}")
    elif key == "surfaces":
        ok = (
            isinstance(v, list)
            and v
            and all(
                isinstance(s, list) and len(s) == 2 and _is_num(s[0]) and isinstance(s[1], str)
                for s in v
            )
        )
        if not ok:
            p.add(where, f"must be a list of [x_start, surface name] pairs, got {v!r}")
    elif not _is_num(v):
        p.add(where, f"must be a finite number, got {v!r}")
    elif key in SUITE_KEYS:
        lo, _, unit = SUITE_KEYS[key]
        strict = key != "noise_std"
        if lo is not None and (v <= lo if strict else v < lo):
            p.add(
                where,
                f"must be {'>' if strict else '>='} {lo:g}{' ' + unit if unit else ''}, got {v!r}",
            )


def _spec(p: _Problems, where: str, key: str, v: Any) -> tuple[str, list[Any]] | None:
    """``("range", [lo, hi])`` or ``("choice", [...])`` from a ``vary`` value."""
    if isinstance(v, Mapping):
        if set(v) != {"choice"} or not isinstance(v["choice"], list) or not v["choice"]:
            p.add(where, f"a table must be {{ choice = [...] }}, got {dict(v)!r}")
            return None
        items = list(v["choice"])
    elif isinstance(v, list) and len(v) == 2 and all(_is_num(x) for x in v):
        if not v[0] < v[1]:
            p.add(where, f"a range [low, high] needs low < high, got {v!r}")
            return None
        for x in v:
            _check_value(p, where, key, x)
        return ("range", [float(v[0]), float(v[1])])
    elif isinstance(v, list) and v and all(isinstance(x, str) for x in v):
        items = list(v)
    else:
        p.add(
            where,
            "must be [low, high] (a uniform range), a list of names or { choice = [...] } "
            f"(false drops it; a fixed value goes under set), got {v!r}",
        )
        return None
    for x in items:
        _check_value(p, where, key, x)
    return ("choice", items)


def draw(spec: tuple[str, list[Any]], m: int, seq: np.random.SeedSequence) -> list[Any]:
    """``m`` Latin-hypercube draws of one ``vary`` key (module docstring, "Variants").

    Parameters
    ----------
    spec : ``("range", [lo, hi])`` or ``("choice", items)``
    m : int -- number of draws (>= 0).
    seq : the key's seed sequence.

    Returns
    -------
    list of length ``m``: floats in ``[lo, hi)``, one per stratum ``[lo + i w, lo + (i+1) w)``
    with ``w = (hi - lo)/m``, in random order; or items, each ``floor(m / len)`` or
    ``ceil(m / len)`` times.
    """
    rng = np.random.default_rng(seq)
    kind, v = spec
    if m <= 0:
        return []
    if kind == "range":
        lo, hi = v
        u = (rng.permutation(m) + rng.uniform(0.0, 1.0, m)) / m
        return [float(x) for x in lo + (hi - lo) * u]
    order = rng.permutation(len(v))
    pool = [v[i] for i in order] * math.ceil(m / len(v))
    pool = pool[:m]
    return [pool[i] for i in rng.permutation(m)]


def _seq(seed: int, label: str, key: str) -> np.random.SeedSequence:
    return np.random.SeedSequence([seed, _crc(label), _crc(key)])


def _crc(s: str) -> int:
    return zlib.crc32(s.encode())


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


class _Problems:
    """Collects one line per problem of a suite file; raises them together."""

    def __init__(self, owner: str) -> None:
        self.owner = owner
        self.lines: list[str] = []

    def __len__(self) -> int:
        return len(self.lines)

    def add(self, where: str, what: str) -> None:
        self.lines.append(f"{where}: {what}" if where else what)

    def raise_if_any(self) -> None:
        if len(self.lines) == 1:
            raise InputError(f"{self.owner}: {self.lines[0]}")
        if self.lines:
            body = "\n".join(f"  {line}" for line in self.lines)
            raise InputError(f"{self.owner}: {len(self.lines)} problems\n{body}")
