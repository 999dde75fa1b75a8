"""Observer presets: gain sets as TOML files, addressed by name.

The files beside this module (``smo/presets/*.toml``, shipped as package data) are the
registry: the paper's Tables 1–2 (``paper-fosmo-60``, ``paper-fosmo-80``,
``paper-sosmo-60``, ``paper-sosmo-80``), the same gains under the implicit scheme
(``paper-*-implicit``), Levant's rule (``levant``) and the Kalman baseline
(``kalman-enc2048``, ``kalman-ideal``). Tuning exports
its results in the same format with :func:`save`; :func:`load` takes a registered name
or the path of any such file.

File format
-----------
::

    name = "paper-fosmo-60"          # required; 1-128 letters, digits, '-', '_', '.'
    observer = "fosmo"               # required; "fosmo", "sosmo", "sosmo-adaptive",
                                     #   "fosmo-adaptive", "kalman", or a closed-form
                                     #   estimate of smo.registry.DIRECT ("quasi-static",
                                     #   the torque-only estimate: no [gains])
    rule = "levant"                  # optional (sosmo only): gains from a rule, see below
    init = "paper"                   # optional: observer start, a name of smo.INITS
                                     #   ("paper" default: x2_hat(0) = 0, force 0)
    scheme = "euler"                 # optional: discretisation, a name of
                                     #   smo.observe.SCHEMES ("euler" default, "implicit")
    form = "feedforward"             # optional: the observer's form, a name of
                                     #   smo.registry.FORMS ("plain" default, the paper's;
                                     #   "feedforward": F_hat = F_qs + d_hat)
    sensor = "enc-2048"              # optional: the sensor class the gains were tuned
                                     #   for (models.encoder.ENCODERS); running the preset
                                     #   on another says so in one line (smo-tune observe)
    torque = "production"            # optional: the torque class the gains were tuned
                                     #   with (models.torque.TORQUES); absent: exact, the
                                     #   true torques (every preset before the classes)
    regime = "slip"                  # optional: the regime it was tuned for (REGIMES:
                                     #   "driving", the default, or "slip": ABS / TCS
                                     #   active, as an ECU's flag says; tuning.regime)
    description = "..."              # optional, one line
    source = "Paper Table 1, 60 km/h"  # optional: where the numbers come from

    [gains]                          # required but for a closed-form estimate; each
                                     #   value a number or a list of four
    lambda1 = 1.2                    #   numbers, one per wheel FL, FR, RL, RR
    lambda2 = 75.0
    zeta = 1.0                       # fosmo: exactly one of lambda3 [N/s, < 0] or zeta

    [notes]                          # optional, free: provenance (study, trial, objectives)
    why_zeta = "..."

    [validated]                      # optional, written by `smo-tune tune`: where the
    train_suite = "train"            #   gains were tuned and tested, with which figures
    test_suite = "test"              #   (tuning.validate); a table like [notes]

Gains by observer (units as in :mod:`smo.gains`):

========================  ================================================================
``fosmo``                 ``lambda1`` > 0, ``lambda2`` > 0 and either ``lambda3`` < 0 (the
                          sign of U = −r/J) or ``zeta`` > 0: λ3 from the damping rule
                          :math:`\\lambda_3 = \\lambda_1(\\lambda_2/\\lambda_1)^2/(4\\zeta^2U)`,
                          resolved against the trajectory's (or observer's) U
``sosmo``                 ``alpha`` > 0, ``beta`` > 0, ``tau`` > 0
``sosmo``, rule levant    ``L`` > 0 [rad/s²], ``tau`` > 0:
                          :math:`\\alpha = 1.5\\sqrt L`, :math:`\\beta = 1.1 L`
``kalman``                ``q`` > 0 [N²/s], ``r`` > 0 [rad²], optional ``q_omega`` >= 0
                          [rad²/s³] (:class:`smo.gains.KalmanGains`)
``sosmo-adaptive``        ``alpha_min`` > 0, ``rate`` > 0, ``eps`` > 0,
                          ``lam`` >= 0, ``mu`` > 0 [rad], ``tau`` > 0, optional
                          ``alpha_max`` >= ``alpha_min`` (left out: from physics for the
                          car it runs on, :mod:`smo.ceilings`)
                          (:class:`smo.gains.AdaptiveSOSMOGains`; ``mu`` by the rule of
                          :func:`smo.sosmo_adaptive.mu_rule`, the sensor's resolution)
``fosmo-adaptive``        ``lambda1_min`` > 0, ``r21`` > 0 [1/s],
                          ``zeta`` > 0, ``rate`` > 0 [1/s²], ``mu`` > 0 [rad], optional
                          ``lambda1_max`` >= ``lambda1_min`` (left out: from physics)
                          (:class:`smo.gains.AdaptiveFOSMOGains`)
========================  ================================================================

Unknown keys are errors (put anything else under ``[notes]``).
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from models.encoder import ENCODERS
from models.errors import InputError
from models.fileio import write_text
from models.limits import parse_toml
from models.torque import DEFAULT_TORQUE, TORQUES
from models.trajectory import Trajectory
from models.validate import check_choice

from ..design import levant
from ..gains import FOSMOGains, Gains
from ..registry import KINDS, is_direct
from .checks import (
    _TOP_KEYS,
    OBSERVERS,
    REGIMES,
    RULES,
    GainValue,
    _check_form,
    _check_gains,
    _check_header,
    _check_init,
    _check_scheme,
)

__all__ = [
    "OBSERVERS",
    "Preset",
    "REFERENCE_CAR",
    "REGIMES",
    "RULES",
    "dumps",
    "load",
    "loads",
    "names",
    "save",
]

#: The project car's wheel (``models``: 185/70R14, r = 0.29 m, J = 0.9 kg m²). Used only
#: to *display* λ3 of ζ-presets when no trajectory is given (``smo-tune presets``).
REFERENCE_CAR: dict[str, float] = {"radius": 0.29, "inertia": 0.9}


@dataclasses.dataclass(frozen=True)
class Preset:
    """One observer gain set as stored in a preset file.

    Attributes
    ----------
    name : str
        Registry name (the file stem for packaged presets).
    observer : {"fosmo", "sosmo", "kalman"}
    params : dict
        The ``[gains]`` table as written: key → float or 4-tuple (FL, FR, RL, RR).
    description, source : str
    rule : {"levant"} or None
        Gains computed from a rule (see the module docstring).
    init : str
        Initial state the gains are meant for, a key of :data:`smo.INITS` (pass it as
        ``smo.observe(..., init=preset.init)``); ``"paper"`` by default.
    scheme : str
        Discretisation the gains are meant for, a name of :data:`smo.observe.SCHEMES`
        (pass it as ``smo.observe(..., scheme=preset.scheme)``); ``"euler"`` by default.
    form : str
        The observer's form the gains are meant for, a name of :data:`smo.registry.FORMS`
        (pass it as ``smo.observe(..., form=preset.form)``); ``"plain"`` by default.
    notes : dict
        The free ``[notes]`` table (provenance).
    path : Path or None
        Where it was read from.
    scheme : str
    validated : dict
        The ``[validated]`` table: the suites the gains were tuned and tested on and the
        figures there (written by ``smo-tune tune``, :mod:`tuning.validate`); empty if
        never validated.
    sensor : str or None
        The sensor class the gains were tuned for (a name of ``models.encoder.ENCODERS``,
        docs/sensors.md, "Sensor classes"); None: not stated (the paper's).
    torque : str or None
        The torque class the gains were tuned with (a name of ``models.torque.TORQUES``);
        None: ``exact``, the true torques.
    regime : str
        The regime the gains were tuned for (:data:`REGIMES`): ``"driving"`` or
        ``"slip"`` (ABS / traction control active; an ECU switches on its flag).
    """

    name: str
    observer: str
    params: dict[str, GainValue]
    description: str = ""
    source: str = ""
    rule: str | None = None
    init: str = "paper"
    notes: dict[str, Any] = dataclasses.field(default_factory=dict)
    path: Path | None = None
    scheme: str = "euler"
    validated: dict[str, Any] = dataclasses.field(default_factory=dict)
    sensor: str | None = None
    torque: str | None = None
    regime: str = "driving"
    form: str = "plain"

    def __post_init__(self) -> None:
        where = f"preset {self.name!r}" if self.path is None else f"preset file {str(self.path)!r}"
        _check_header(self.name, self.observer, self.rule, where)
        check_choice("", f"{where}: 'regime'", self.regime, REGIMES)
        _check_init(self.init, where)
        _check_scheme(self.scheme, where)
        _check_form(self.form, self.observer, where)
        object.__setattr__(
            self, "params", _check_gains(self.params, self.observer, self.rule, where)
        )
        object.__setattr__(self, "notes", dict(self.notes))
        object.__setattr__(self, "validated", dict(self.validated))

    # -- resolution --------------------------------------------------------------------
    @property
    def needs_U(self) -> bool:
        """True when a gain depends on the wheel's ``U = -r/J`` (FOSMO given by ``zeta``:
        the ``[gains]`` are not its class's fields and no rule names them)."""
        if is_direct(self.observer):
            return False
        return self.rule is None and not set(self.params) <= set(KINDS[self.observer].fields)

    def gains_for(self, traj: Trajectory | None = None, *, U: Any = None) -> Gains:
        """The observer gains, shape ``(1, 4)`` (or ``(1, 1)``), resolved for a wheel set.

        Parameters
        ----------
        traj : Trajectory, optional
            Supplies ``U = -traj.radius / traj.inertia`` (the plant's wheels).
        U : float or array_like, shape (4,), optional
            The observer's ``U`` [rad/(N s²)]; overrides ``traj`` (e.g. a mismatched
            observer). Needed, one way or the other, only if :attr:`needs_U`.

        Returns
        -------
        FOSMOGains, SOSMOGains, AdaptiveSOSMOGains, AdaptiveFOSMOGains or KalmanGains
        """
        if is_direct(self.observer):
            raise InputError(
                f"preset {self.name!r} ({self.observer}) is a closed-form estimate with no "
                "gains: run it with smo.run_presets or smo-tune observe --preset"
            )
        p = {k: np.asarray(v, dtype=float) for k, v in self.params.items()}
        if self.rule == "levant":
            return levant(p["L"], tau=p["tau"])
        if not self.needs_U:  # the class's own fields
            return KINDS[self.observer](**p)
        if U is None:
            if traj is None:
                raise InputError(
                    f"preset {self.name!r} sets lambda3 by zeta, which depends on U = -r/J: "
                    "pass a trajectory or U"
                )
            U = -traj.radius / traj.inertia
        U = np.asarray(U, dtype=float)
        if not np.all(np.isfinite(U)) or np.any(U >= 0):
            raise InputError(f"U = -r/J must be finite and < 0, got {U.tolist()}")
        return FOSMOGains.from_damping(p["lambda1"], p["lambda2"], p["zeta"], U)

    @property
    def gains(self) -> Gains:
        """The gains when they do not depend on U (else :meth:`gains_for` is needed)."""
        return self.gains_for()

    def summary(self) -> str:
        """The ``[gains]`` table on one line, e.g. ``lambda1=1.2 lambda2=75 zeta=1``."""
        return " ".join(f"{k}={_fmt(v)}" for k, v in self.params.items())

    # -- construction ------------------------------------------------------------------
    @classmethod
    def from_gains(
        cls,
        name: str,
        gains: Gains,
        *,
        description: str = "",
        source: str = "",
        init: str = "paper",
        scheme: str = "euler",
        notes: Mapping[str, Any] | None = None,
        sensor: str | None = None,
        torque: str | None = None,
        regime: str = "driving",
        form: str = "plain",
    ) -> Preset:
        """A preset holding one gain setting (what tuning exports).

        Parameters
        ----------
        gains : FOSMOGains, SOSMOGains, AdaptiveSOSMOGains, AdaptiveFOSMOGains or KalmanGains
            Exactly one setting (``n_settings == 1``); fields equal on all wheels are
            written as scalars, others as 4-lists.
        """
        if gains.n_settings != 1:
            raise InputError(
                f"a preset holds one gain setting, got {gains.n_settings}; use gains.take([i])"
            )
        params: dict[str, GainValue] = {}
        for f, arr in gains.broadcast(1).items():
            row = arr[0]
            params[f] = float(row[0]) if np.all(row == row[0]) else tuple(float(v) for v in row)
        return cls(
            name=name,
            observer=gains.kind,
            params=params,
            description=description,
            source=source,
            init=init,
            scheme=scheme,
            notes=dict(notes or {}),
            sensor=sensor,
            torque=torque,
            regime=regime,
            form=form,
        )

    def regime_note(self, regime: str) -> str | None:
        """One line when the preset runs in another regime than it was tuned for (a
        closed-form estimate is tuned for none)."""
        if self.regime == regime or is_direct(self.observer):
            return None
        return f"preset {self.name} was tuned for the {self.regime} regime; running it on {regime}"

    def sensor_note(self, sensor: str) -> str | None:
        """One line when the preset runs on another sensor class than it was tuned for
        (None when it is the same, or the preset does not say)."""
        if self.sensor is None or self.sensor == sensor:
            return None
        return f"preset {self.name} was tuned for sensor {self.sensor}; running it on {sensor}"

    def torque_note(self, torque: str) -> str | None:
        """One line when the preset runs on another torque class than it was tuned with
        (no preset given: ``exact``); None when it is the same."""
        own = self.torque or DEFAULT_TORQUE
        if own == torque:
            return None
        return f"preset {self.name} was tuned with torque class {own}; running it on {torque}"

    def form_note(self, form: str | None) -> str | None:
        """One line when the preset runs in another observer form than its own (``form``
        None: its own); None otherwise and for a closed-form estimate (it has none)."""
        if form is None or form == self.form or is_direct(self.observer):
            return None
        return f"preset {self.name} is for the {self.form} form; running it in the {form} form"


# -- reading ---------------------------------------------------------------------------
def _package_files() -> dict[str, Any]:
    root = importlib.resources.files(__name__)
    return {p.name[: -len(".toml")]: p for p in root.iterdir() if p.name.endswith(".toml")}


def names() -> list[str]:
    """Names of the packaged presets, sorted."""
    return sorted(_package_files())


def loads(
    text: str, *, path: str | os.PathLike[str] | None = None, where: str | None = None
) -> Preset:
    """Parse preset TOML text.

    ``path`` is recorded as :attr:`Preset.path` and, like ``where``, names the source in
    error messages.
    """
    if where is None:
        where = "preset text" if path is None else f"preset file {str(path)!r}"
    data = parse_toml(text, where)  # nesting and integers bounded (models.limits)
    unknown = [k for k in data if k not in _TOP_KEYS]
    if unknown:
        raise InputError(
            f"{where}: unknown key {unknown[0]!r}; valid: {', '.join(_TOP_KEYS)} "
            "(put free text under [notes])"
        )
    for key in ("name", "observer"):
        if key not in data:
            raise InputError(f"{where}: missing required key {key!r}")
    if "gains" not in data and not is_direct(str(data["observer"])):
        raise InputError(f"{where}: missing required key 'gains'")
    for key in ("description", "source"):
        if not isinstance(data.get(key, ""), str):
            raise InputError(f"{where}: {key!r} must be a string, got {data[key]!r}")
    for key in ("notes", "validated"):
        if not isinstance(data.get(key, {}), dict):
            raise InputError(f"{where}: {key!r} must be a table ([{key}])")
    _check_header(data["name"], data["observer"], data.get("rule"), where)
    _check_init(data.get("init", "paper"), where)
    _check_scheme(data.get("scheme", "euler"), where)
    _check_form(data.get("form", "plain"), data["observer"], where)
    sensor = data.get("sensor")
    if sensor is not None:
        check_choice("", f"{where}: 'sensor'", sensor, tuple(ENCODERS))
    torque = data.get("torque")
    if torque is not None:
        check_choice("", f"{where}: 'torque'", torque, tuple(TORQUES))
    return Preset(
        name=data["name"],
        observer=data["observer"],
        params=_check_gains(data.get("gains", {}), data["observer"], data.get("rule"), where),
        description=data.get("description", ""),
        source=data.get("source", ""),
        rule=data.get("rule"),
        init=data.get("init", "paper"),
        notes=data.get("notes", {}),
        path=None if path is None else Path(path),
        scheme=data.get("scheme", "euler"),
        validated=data.get("validated", {}),
        sensor=sensor,
        torque=torque,
        regime=data.get("regime", "driving"),
        form=data.get("form", "plain"),
    )


def read_text(name_or_path: str | os.PathLike[str]) -> tuple[str, Path | None, str]:
    """``(toml_text, path or None, label)`` of a packaged name or a file path."""
    files = _package_files()
    s = os.fspath(name_or_path)
    if isinstance(name_or_path, str) and s in files:
        return files[s].read_text(encoding="utf-8"), None, s
    path = Path(s)
    looks_like_path = isinstance(name_or_path, os.PathLike) or s.endswith(".toml") or os.sep in s
    if looks_like_path:
        if not path.is_file():
            raise InputError(f"preset file {s!r} does not exist")
        try:
            return path.read_text(encoding="utf-8"), path, s
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"preset file {s!r} cannot be read: {exc}") from None
    raise InputError(
        f"unknown preset {s!r}; valid: {', '.join(sorted(files))} (or a path to a .toml file)"
    )


def load(name_or_path: str | os.PathLike[str]) -> Preset:
    """Load a packaged preset by name, or a preset file by path.

    Parameters
    ----------
    name_or_path : str or path
        A name from :func:`names`, or a path (anything ending in ``.toml`` or holding a
        path separator, or a ``PathLike``).

    Raises
    ------
    InputError
        Unknown name (the message lists the valid ones), missing file, or a malformed
        file (the message names the file, the key and what is expected).
    """
    text, path, label = read_text(name_or_path)
    if path is not None:
        return loads(text, path=path)
    preset = loads(text, where=f"packaged preset {label}.toml")
    if preset.name != label:
        raise InputError(f"packaged preset {label}.toml declares name {preset.name!r}")
    return preset


# -- writing ---------------------------------------------------------------------------
def _plain(v: Any, key: str) -> Any:
    """``v`` with numpy scalars and arrays as Python values; InputError if TOML cannot
    hold it (the message names the ``[notes]`` key)."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, bool | int | float | str):
        return v
    if isinstance(v, list | tuple):
        return [_plain(x, key) for x in v]
    if isinstance(v, Mapping):
        return {str(k): _plain(x, f"{key}.{k}") for k, x in v.items()}
    raise InputError(
        f"preset notes: {key!r} has a value of type {type(v).__name__} TOML cannot hold"
    )


def dumps(preset: Preset) -> str:
    """The preset as TOML text in the format :func:`loads` reads (round-trips exactly).

    Written by ``tomli_w``: the header keys, then ``[gains]``, ``[notes]`` and
    ``[validated]``.
    """
    doc: dict[str, Any] = {"name": preset.name, "observer": preset.observer}
    if preset.rule is not None:
        doc["rule"] = preset.rule
    if preset.init != "paper":
        doc["init"] = preset.init
    if preset.scheme != "euler":
        doc["scheme"] = preset.scheme
    if preset.form != "plain":
        doc["form"] = preset.form
    if preset.sensor is not None:
        doc["sensor"] = preset.sensor
    if preset.torque is not None:
        doc["torque"] = preset.torque
    if preset.regime != "driving":
        doc["regime"] = preset.regime
    doc["description"] = preset.description
    doc["source"] = preset.source
    doc["gains"] = {k: list(v) if isinstance(v, tuple) else v for k, v in preset.params.items()}
    if preset.notes:
        doc["notes"] = {str(k): _plain(v, str(k)) for k, v in preset.notes.items()}
    if preset.validated:
        doc["validated"] = {str(k): _plain(v, str(k)) for k, v in preset.validated.items()}
    text = tomli_w.dumps(doc, multiline_strings=True)
    if tomllib.loads(text) != doc:  # a multi-line string turns CR LF into LF: escape them
        text = tomli_w.dumps(doc)
    return text


def save(preset: Preset, path: str | os.PathLike[str]) -> Path:
    """Write ``preset`` as a TOML file, atomically; returns the path.

    The file is read back and compared before it replaces ``path``, so what is written
    is what :func:`load` will return.
    """
    text = dumps(preset)
    back = loads(text, path=path)
    if back.params != preset.params or dumps(back) != text:
        raise InputError(f"preset {preset.name!r} does not survive a TOML round trip")
    return write_text(path, text)


def _fmt(v: GainValue) -> str:
    if isinstance(v, tuple):
        return "[" + ",".join(f"{x:g}" for x in v) + "]"
    return f"{v:g}"
