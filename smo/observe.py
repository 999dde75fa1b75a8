r"""Run one estimator for B gain settings x 4 wheels over a trajectory: :func:`observe`.

The observer knows the wheel's drive and brake torques (the true ones, or what a torque
class of :mod:`models.torque` reports) and (possibly mismatched) radius
and inertia, and measures only the wheel angle (optionally through an encoder model):

.. math::

    \hat r = k_r r, \quad \hat J = k_J J, \quad U = -\hat r / \hat J, \quad
    \hat f = (\hat C_m - \hat T - \hat M_{rr}) / \hat J

(docs/physics.md, "The wheel model"; ``k_r``, ``k_J`` from ``mismatch``). States advance in
chunks of a few hundred samples; the v3 metrics (:mod:`smo.metrics`, definitions) are
reduced once per chunk (:mod:`smo.streaming`), so memory is O(B) except for the
settings named in ``record``; they equal :func:`smo.metrics.evaluate` on the full
history.

The pieces live beside it: the estimator (gains class x scheme) in :mod:`smo.registry`,
the initial state in :mod:`smo.initial`, which backend runs and how in
:mod:`smo.backend` (the NumPy loop over the estimator's binding and the compiled kernel,
both on the laws of :mod:`smo.laws`), the :class:`~smo.result.Result` in
:mod:`smo.result`; their public names are importable from here too.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from models.errors import InputError
from models.torque import measured as measured_torques
from models.trajectory import WHEELS, Trajectory

from . import backend as _backend
from . import registry
from .ceilings import with_ceiling
from .gain_check import check_scheme_step, prescaled
from .gains import Gains
from .initial import (
    DEFAULT_COMPARISON_INIT,
    INITS,
    InitialState,
    ls_slope,
    omega_start,
    resolve,
)
from .metric_options import check_run
from .metrics import MetricOptions, event_times, hold_samples, sample_step
from .mismatch import Mismatch
from .quasi_static import quasi_static
from .registry import SCHEMES, schemes_of
from .result import AGGREGATES, Result
from .streaming import StreamingMetrics, chunk_size
from .wheel_model import known_torque

__all__ = [
    "observe",
    "Result",
    "Mismatch",
    "InitialState",
    "INITS",
    "AGGREGATES",
    "DEFAULT_COMPARISON_INIT",
    "SCHEMES",
    "ls_slope",
    "schemes_of",
]


def _check_phi(phi: np.ndarray, t: np.ndarray, n: int) -> np.ndarray:
    phi = np.asarray(phi, dtype=float)
    if phi.shape != (n, 4):
        raise InputError(f"measured angles phi must have shape ({n}, 4), got {phi.shape}")
    ok = np.isfinite(phi).all(axis=1)
    if not ok.all():
        k = int(np.argmin(ok))
        w = [WHEELS[j] for j in range(4) if not np.isfinite(phi[k, j])]
        raise InputError(
            f"measured angle phi is not finite at sample {k} (t={t[k]:g} s, wheel "
            f"{','.join(w)}); angles must be finite"
        )
    return phi


def _check_traj(traj: Any) -> Trajectory:
    if not isinstance(traj, Trajectory):
        raise InputError(f"traj must be a models.Trajectory, got {type(traj).__name__}")
    for name in ("fx", "omega", "fz", "drive_torque", "brake_torque"):
        v = getattr(traj, name)
        if not np.all(np.isfinite(v)):
            k = int(np.argmin(np.isfinite(v).all(axis=1)))
            raise InputError(f"trajectory {name} is not finite at sample {k} (t={traj.t[k]:g} s)")
    return traj


def observe(
    traj: Trajectory,
    gains: Gains,
    *,
    encoder: Any = None,
    torque: Any = None,
    record: Sequence[int] | None = None,
    mismatch: Mismatch | dict[str, Any] | None = None,
    init: str | InitialState = "paper",
    metrics: MetricOptions | dict[str, Any] | None = None,
    scheme: str = "euler",
    form: str = "plain",
    chunk: int | None = None,
    backend: str = "auto",
    threads: int | None = None,
) -> Result:
    """Run one observer for ``B`` gain settings x 4 wheels and return streaming metrics.

    Parameters
    ----------
    traj : Trajectory
        Ground truth, ``N`` evenly spaced samples.
    gains : a gains class of :data:`smo.registry.KINDS` (FOSMOGains, SOSMOGains, ...)
        Fields broadcastable to ``([B or 1] x [4 or 1])``; the class picks the observer,
        with ``scheme`` the estimator (:func:`smo.registry.estimator`).
    encoder : object with ``.apply(traj) -> Trajectory``, optional
        Measurement model; the observer sees its ``phi``. Truth stays ``traj``.
    torque : object with ``.measure(traj) -> (drive, brake)``, optional
        Torque class (:mod:`models.torque`, e.g. ``models.torque.torque("production")``
        seeded per case); the observer's ``f_hat`` is built from its torques. Default:
        the true torques.
    record : sequence of int, optional
        Setting indices whose full history is kept (:attr:`Result.history`).
    mismatch : Mismatch or dict, optional
        Observer radius/inertia as factors of the plant's, e.g.
        ``{"radius": 1.03, "inertia": 0.9}``.
    init : str or InitialState
        ``"paper"`` (default: ``x2_hat(0) = 0``, force 0), ``"finite-difference"``,
        ``"ls-slope"`` (:data:`DEFAULT_COMPARISON_INIT`, the start for comparing
        observers), ``"truth"`` (see :data:`INITS`) or an :class:`InitialState`.
    metrics : MetricOptions or dict, optional
        Error-split cutoff, band, hold, window start, divergence bounds, event source
        (:class:`smo.metrics.MetricOptions`); the force events come from
        ``traj.meta["events"]`` or are detected on the truth.
    scheme : {"euler", "implicit"}
        Discretisation: ``"euler"`` (default; forward Euler, simultaneous update) or
        ``"implicit"`` (set-valued sign at ``e_{k+1}``, closed form; ``tau < dt`` allowed
        for SOSMO, ``tau -> 0`` is no filter). See :data:`SCHEMES`. The Kalman filter
        has only ``"euler"``.
    form : {"plain", "feedforward"}
        ``"plain"`` (default, the paper's): the torques enter the model as
        ``f_hat = (C_m - T) / J_hat`` and the force state is the whole force;
        ``"feedforward"``: ``F_hat = F_qs + d_hat`` with ``F_qs = (C_m - T) / r_hat``
        (:mod:`smo.quasi_static`, from the same torques and radius), the model's input 0
        (``f_hat + U F_qs = 0``) and the force state the correction ``d_hat``, which covers
        only ``-J omega_dot / r`` (docs/physics.md, "The feedforward form"). With the
        force-state injection at zero it is the torque-only estimate, bit for bit.
    chunk : int, optional
        Samples per chunk of the NumPy path (default: by memory, at most
        ``hold / dt + 1``); the compiled path walks each lane through time in one pass.
    backend : {"auto", "numba", "numpy"}
        ``"numpy"``: the readable reference (:mod:`smo.fosmo`, :mod:`smo.sosmo`,
        :mod:`smo.metrics`, ...); ``"numba"``: the compiled kernel (:mod:`smo.kernel`),
        the same laws (:mod:`smo.laws`) and numbers (histories bit for bit; compiles on
        first use, ~3 s per observer and scheme, then cached on disk; :mod:`smo.warmup`
        compiles in the background); ``"auto"`` (default): ``$SMO_TUNE_BACKEND`` if set
        (``numpy``, ``numba`` or ``auto``), else numba whenever it imports, whatever ran
        before in the process. The one that ran is ``Result.options["backend"]``.
    threads : int, optional
        Threads of the compiled path (default: one per core, ``NUMBA_NUM_THREADS``);
        ignored by NumPy.

    Returns
    -------
    Result

    Raises
    ------
    InputError
        Bad gains (naming the field and its shape), ``tau < dt`` (euler), non-finite measured
        angles (naming the first bad sample and its time), uneven time steps, bad
        ``record`` indices or options.
    """
    traj = _check_traj(traj)
    if type(gains) not in registry.KINDS.values():
        *head, last = (c.__name__ for c in registry.KINDS.values())
        raise InputError(f"gains must be {', '.join(head)} or {last}, got {type(gains).__name__}")
    est = registry.estimator(gains.kind, scheme, form)
    t = traj.t
    N = t.size
    dt = sample_step(t)
    B = gains.n_settings
    check_scheme_step(gains, scheme, dt)
    mm = Mismatch.coerce(mismatch)
    init_state = resolve(init)
    opts = MetricOptions.coerce(metrics)
    check_run(t, opts)  # a run the metrics cannot score: refused before any work
    rec = _check_record(record, B)
    which = _backend.pick(backend, threads)  # before the work

    meas = traj
    if encoder is not None:
        if not hasattr(encoder, "apply"):
            raise InputError(
                f"encoder must have an .apply(traj) method, got {type(encoder).__name__}"
            )
        meas = encoder.apply(traj)
        if meas.t.shape != t.shape or not np.array_equal(meas.t, t):
            raise InputError("encoder.apply must keep the trajectory's time samples")
    y = _check_phi(meas.phi, t, N)

    # observer model
    r_hat = traj.radius * mm.radius
    J_hat = traj.inertia * mm.inertia
    U = -r_hat / J_hat
    drive, brake = measured_torques(traj, torque)  # what the ECU knows of Cm and T
    # plain: the known torque enters as f_hat; feedforward: as the torque-only estimate
    # F_qs from the same known torque, fed forward, and f_hat = 0 (f_hat + U F_qs = 0)
    if est.feedforward:
        f_qs = quasi_static(traj, mismatch=mm, torques=(drive, brake), phi=y)
        f_hat = np.zeros_like(f_qs)
    else:
        f_hat = known_torque(traj, mismatch=mm, torques=(drive, brake), phi=y) / J_hat
        f_qs = np.zeros_like(f_hat)
    # an absent adaptive ceiling from physics, for this car, observer model and form
    gains = with_ceiling(gains, traj, radius=r_hat, inertia=J_hat, torque=drive - brake, form=form)

    p = prescaled(gains, scheme, U, dt, B)  # refused if a pre-scaled gain overflows
    H = hold_samples(opts, dt)
    # start state [e, x2, force state(, adapted gain)]; inputs [-dy, dt f_hat]
    x0 = np.empty((len(est.states), 4, B))
    x0[0] = 0.0
    x0[1] = omega_start(init_state, y, dt, traj.omega[0])[:, None]
    # the force state starts at zero (F_hat(0) = F_qs(0) in the feedforward form) or at
    # the truth (all of Fx(0), or its correction Fx(0) - F_qs(0))
    fx0 = traj.fx[0] - f_qs[0] if init_state.force == "truth" else np.zeros(4)
    x0[2] = est.start(p, fx0)
    if est.adaptive:
        x0[3] = p.g_lo  # the adapted gain starts at its floor
    inp = np.empty((N - 1, 2, 4))
    inp[:, 0] = -np.diff(y, axis=0)
    inp[:, 1] = dt * f_hat[:-1]

    R = len(rec)
    keys = HISTORY_KEYS[: 4 if x0.shape[0] > 3 else 3]
    hist_arr = np.empty((len(keys), N, R, 4))  # [fx_hat, omega_hat, phi_hat(, gain)]
    C = chunk_size(chunk, 4 * B, H)
    events = event_times(traj, opts)
    if which == "numba":
        acc = StreamingMetrics(t, traj.fx, traj.omega, traj.fz, B, opts, 1, events)
        _backend.run_numba(p, acc, x0, inp, y, rec, hist_arr, threads, f_qs)
    else:
        acc = StreamingMetrics(t, traj.fx, traj.omega, traj.fz, B, opts, C, events)
        _backend.run_numpy(est, p, acc, x0, inp, y, rec, hist_arr, C, f_qs)

    out = acc.finalize()
    hist: dict[str, np.ndarray] = {}
    if R:
        hist = dict(zip(keys, hist_arr))
        hist["t"] = t.copy()
        for r, b in enumerate(rec):
            for w in range(4):
                if out["diverged"][w, b]:
                    k = int(acc.div_idx[w, b])
                    for key in keys:
                        hist[key][k:, r, w] = np.nan

    lanes = {k: np.ascontiguousarray(v.T) for k, v in out.items()}  # (4, B) -> (B, 4)
    t_rec, recd = acc.recovery()  # (n_ev, 4, B)
    recovery = (acc.t[acc.events] - acc.t[0], t_rec, recd)
    options = {
        "init": init_state,
        "mismatch": mm,
        "metrics": opts,
        "scheme": scheme,
        "form": form,
        "chunk": C if which == "numpy" else None,
        "dt": dt,
        "encoder": encoder,
        "torque": torque,
        "backend": which,
        "threads": threads,
    }
    return Result(lanes, hist, list(rec), gains, traj, options, recovery)


#: the recorded histories, in the kernel's row order; ``gain`` (the adapted ``alpha``
#: [rad^0.5/s]; ``lambda1`` [rad/s] of ``fosmo-adaptive``) only for an observer with an
#: adapted gain
HISTORY_KEYS: tuple[str, ...] = ("fx_hat", "omega_hat", "phi_hat", "gain")


def _check_record(record: Sequence[int] | None, B: int) -> list[int]:
    if record is None:
        return []
    try:
        rec = [int(r) for r in record]
    except (TypeError, ValueError):
        raise InputError(f"record must be a list of setting indices, got {record!r}") from None
    if any(not isinstance(r, (int, np.integer)) for r in record):
        raise InputError(f"record must hold integer setting indices, got {list(record)!r}")
    bad = [r for r in rec if not 0 <= r < B]
    if bad:
        raise InputError(f"record indices {bad} out of range; valid: 0..{B - 1}")
    return rec
