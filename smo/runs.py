"""Run several presets on one trajectory: :func:`run_presets`.

Presets of one observer and one start share a single batched :func:`smo.observe` call:
their gains are stacked with :meth:`Gains.concat` as settings ``b = 0 .. B-1`` of that
call, each lane is computed independently of its neighbours, so a preset's numbers are
the ones it gets when run alone (tested). The CLI (``smo-tune observe``) and the
``paper`` and ``robustness`` studies all run their presets through here.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from models.errors import InputError
from models.torque import measured as measured_torques
from models.trajectory import Trajectory

from . import presets as presets_mod
from . import registry
from .ceilings import CEILING_FIELDS, with_ceiling
from .gains import (
    Gains,
)
from .metrics import MetricOptions, evaluate
from .observe import SCHEMES, Mismatch, observe, schemes_of

if TYPE_CHECKING:
    import pandas as pd  # lazy: pandas

__all__ = ["PresetRuns", "run_presets", "load_presets", "preset_scheme"]

log = logging.getLogger("smo-tune")

#: the recorded history arrays of :attr:`smo.Result.history` (each ``(N, B, 4)``)
HISTORY_KEYS = ("fx_hat", "omega_hat", "phi_hat")


class PresetRuns(NamedTuple):
    """Output of :func:`run_presets` (a tuple: ``metrics, histories = run_presets(...)``).

    Attributes
    ----------
    metrics : pandas.DataFrame
        One row per preset x wheel, presets in the order given and wheels FL, FR, RL, RR.
        Columns ``preset``, ``init`` (the start used), then every column of
        :attr:`smo.Result.metrics`; its ``setting`` is the preset's lane in the batched
        call of its observer and start.
    histories : dict
        Preset name -> ``{"fx_hat", "omega_hat", "phi_hat"}`` (and ``"gain"`` for an
        adaptive observer: its adapted ``alpha`` or ``lambda1``), each an ``(N, 4)`` array
        (NaN from the first sample of a diverged wheel on); empty unless ``record``.
    """

    metrics: pd.DataFrame
    histories: dict[str, dict[str, np.ndarray]]


PresetLike = presets_mod.Preset | str | os.PathLike[str]


def load_presets(presets: Iterable[PresetLike]) -> list[presets_mod.Preset]:
    """Presets from names, paths or :class:`~smo.presets.Preset` objects, names distinct.

    Raises
    ------
    InputError
        An unknown name or a bad file (from :func:`smo.presets.load`), or two presets
        with one name.
    """
    loaded = [p if isinstance(p, presets_mod.Preset) else presets_mod.load(p) for p in presets]
    seen: dict[str, presets_mod.Preset] = {}
    for p in loaded:
        if p.name in seen:
            first, again = seen[p.name].path or p.name, p.path or p.name
            raise InputError(
                f"preset {p.name!r} given twice ({first} and {again}); names must be distinct"
            )
        seen[p.name] = p
    return loaded


def preset_scheme(preset: presets_mod.Preset, scheme: str | None = None) -> str:
    """The scheme ``preset`` runs under: ``scheme`` when given (an override), else its own
    :attr:`Preset.scheme`.

    Raises
    ------
    InputError
        ``scheme`` is not a name of :data:`smo.observe.SCHEMES`, or one the preset's
        observer has no core for (the Kalman filter has ``"euler"`` only).
    """
    if scheme is None or registry.is_direct(preset.observer):  # a closed form has none
        return preset.scheme
    if scheme not in SCHEMES:
        raise InputError(f"--scheme must be one of {', '.join(SCHEMES)}; got {scheme!r}")
    valid = schemes_of(preset.observer)
    if scheme not in valid:
        raise InputError(
            f"--scheme {scheme} does not apply to preset {preset.name!r} ({preset.observer}: "
            f"{', '.join(valid)} only)"
        )
    return scheme


def run_presets(
    traj: Trajectory,
    presets: Iterable[PresetLike],
    *,
    encoder: Any = None,
    mismatch: Mismatch | dict[str, Any] | None = None,
    init: str | None = None,
    scheme: str | None = None,
    record: bool = False,
    torque: Any = None,
    metrics: MetricOptions | dict[str, Any] | None = None,
    form: str | None = None,
) -> PresetRuns:
    """Run presets on a trajectory, one batched :func:`smo.observe` per (observer, start,
    scheme, form): each preset runs under its own :attr:`Preset.scheme` and
    :attr:`Preset.form`, or under ``scheme`` and ``form``.

    Preset ``p`` runs with the gains :meth:`Preset.gains_for` resolves on ``traj``
    (a ``zeta`` preset's :math:`\\lambda_3 = \\lambda_1 (\\lambda_2/\\lambda_1)^2 /
    (4\\zeta^2 U)` uses the plant's ``U = -r/J``), from ``init`` or its own
    :attr:`Preset.init`. The presets of one group are stacked in their given order as the
    settings ``(B, 4)`` of one call; groups are run in the order of their first preset.

    Parameters
    ----------
    traj : Trajectory
        Ground truth, ``N`` samples.
    presets : iterable of Preset, str or path
        Loaded presets, packaged names or preset files; names must be distinct.
    encoder : object with ``.apply(traj) -> Trajectory``, optional
        Measurement model (``models.encoder``); default the true angle.
    torque : object with ``.measure(traj)``, optional
        Torque class (``models.torque``); default the true torques.
    mismatch : smo.Mismatch or dict, optional
        Observer radius and inertia as factors of the plant's.
    init : str, optional
        Start of every preset (a name of :data:`smo.INITS`); default each preset's own.
    scheme : str, optional
        Discretisation of every preset (a name of :data:`smo.observe.SCHEMES`); default
        each preset's own (:func:`preset_scheme`).
    form : str, optional
        The observers' form (a name of :data:`smo.registry.FORMS`); default each preset's
        own :attr:`Preset.form`. A closed-form estimate has none.
    record : bool
        Keep every preset's ``(N, 4)`` histories (memory ``O(N)`` per preset).
    metrics : smo.MetricOptions or dict, optional
        Metric options passed to :func:`smo.observe`.

    Returns
    -------
    PresetRuns
        ``(metrics, histories)``: one metrics row per preset x wheel, and the histories
        by preset name when ``record``.

    Raises
    ------
    InputError
        Bad presets (see :func:`load_presets`) or anything :func:`smo.observe` refuses.
    """
    import pandas as pd  # lazy: pandas

    loaded = load_presets(presets)
    if not loaded:
        raise InputError("run_presets needs at least one preset")
    schemes = [preset_scheme(p, scheme) for p in loaded]  # all refused before any run
    if form is not None and form not in registry.FORMS:
        raise InputError(f"--form must be one of {', '.join(registry.FORMS)}; got {form!r}")
    forms = [form or p.form for p in loaded]
    groups: dict[tuple[str, str, str, str], list[int]] = {}
    frames: dict[int, pd.DataFrame] = {}
    hist: dict[str, dict[str, np.ndarray]] = {}
    for i, p in enumerate(loaded):
        if registry.is_direct(p.observer):  # a closed-form estimate, scored on its own
            frames[i], h = _run_direct(traj, p, mismatch, torque, metrics)
            if record:
                hist[p.name] = h
        else:
            groups.setdefault((p.observer, init or p.init, schemes[i], forms[i]), []).append(i)
    for (observer, start, scheme, in_form), idx in groups.items():
        given = [loaded[i].gains_for(traj) for i in idx]
        gains = _stack(given, traj, mismatch, in_form, torque)
        res = observe(
            traj,
            gains,
            encoder=encoder,
            torque=torque,
            mismatch=mismatch,
            init=start,
            scheme=scheme,
            form=in_form,
            metrics=metrics,
            record=list(range(len(idx))) if record else None,
        )
        log.info(  # after the run: bad input is one error line, with nothing before it
            "observe: %s (init %s, scheme %s, form %s, backend %s) x %d preset(s): %s",
            observer.upper(),
            start,
            scheme,
            in_form,
            res.options["backend"],
            len(idx),
            ", ".join(loaded[i].name for i in idx),
        )
        for s, i in enumerate(idx):
            name = loaded[i].name
            m = res.metrics[res.metrics["setting"] == s].copy()
            m.insert(0, "form", in_form)
            m.insert(0, "scheme", scheme)
            m.insert(0, "init", start)
            m.insert(0, "preset", name)
            frames[i] = m
            if record:
                hist[name] = {k: res.history[k][:, s, :] for k in HISTORY_KEYS}
                if "gain" in res.history:  # an adaptive observer's adapted gain
                    hist[name]["gain"] = res.history["gain"][:, s, :]
    out = pd.concat([frames[i] for i in range(len(loaded))], ignore_index=True)
    return PresetRuns(out, hist)


def _run_direct(
    traj: Trajectory,
    preset: presets_mod.Preset,
    mismatch: Mismatch | dict[str, Any] | None,
    torque: Any,
    metrics: MetricOptions | dict[str, Any] | None,
) -> tuple[pd.DataFrame, dict[str, np.ndarray]]:
    """A closed-form estimate (:data:`smo.registry.DIRECT`) on ``traj`` from the
    observer's model and the torques it knows, scored with :func:`smo.metrics.evaluate`
    (no speed estimate: ``rmse_omega`` and the ``omega_hat``, ``phi_hat`` histories NaN),
    in the layout of an observed preset (``init``, ``scheme`` and ``form`` empty)."""
    fx_hat = registry.DIRECT[preset.observer].estimate(
        traj, mismatch=mismatch, torques=measured_torques(traj, torque)
    )
    m = evaluate(traj, fx_hat, options=metrics)
    m.insert(2, "observer", preset.observer)
    m.insert(0, "form", "")
    m.insert(0, "scheme", "")
    m.insert(0, "init", "")
    m.insert(0, "preset", preset.name)
    nan = np.full_like(fx_hat, np.nan)
    return m, {"fx_hat": fx_hat, "omega_hat": nan, "phi_hat": nan.copy()}


def _stack(
    gains: list[Gains], traj: Trajectory, mismatch: Any, form: str = "plain", torque: Any = None
) -> Gains:
    """One gains object of the group's class holding each preset as a row ``(B, 4)``;
    where some give an adaptive ceiling and others leave it to physics, those get it
    here, as :func:`smo.observe` would set it (:mod:`smo.ceilings`, the observer's
    r and J)."""
    top = CEILING_FIELDS.get(gains[0].kind)
    if top is not None and len({getattr(g, top) is None for g in gains}) > 1:
        mm = Mismatch.coerce(mismatch)
        r_hat, J_hat = traj.radius * mm.radius, traj.inertia * mm.inertia
        net = np.subtract(*measured_torques(traj, torque))  # the torques observe is given
        kw = {"radius": r_hat, "inertia": J_hat, "form": form, "torque": net}
        gains = [with_ceiling(g, traj, **kw) for g in gains]
    batch = type(gains[0]).concat(gains)
    return batch
