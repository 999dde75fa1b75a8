r"""Run FOSMO or SOSMO for B gain settings x 4 wheels over a trajectory: :func:`observe`.

The observer knows the wheel's drive and brake torques and (possibly mismatched) radius
and inertia, and measures only the wheel angle (optionally through an encoder model):

.. math::

    \hat r = k_r r, \quad \hat J = k_J J, \quad U = -\hat r / \hat J, \quad
    \hat f = (C_m - T) / \hat J

(DESIGN.md, "The physics"; ``k_r``, ``k_J`` from ``mismatch``). States advance in
chunks of a few hundred samples; the v2 metrics (:mod:`smo.metrics`, definitions) are
reduced once per chunk (:mod:`smo.streaming`), so memory is O(B) except for the
settings named in ``record``; they equal :func:`smo.metrics.evaluate` on the full
history.

Initial state (``init``, :data:`INITS`): ``x1_hat(0) = y(0)`` always; ``x2_hat(0)`` is 0
(``"paper"``, the paper's sec. 4.2 start and the default), the two-sample difference
``(y_1 - y_0)/dt`` (``"finite-difference"``), the least-squares slope of ``y`` over the
first ``window`` seconds (``"ls-slope"``, :data:`DEFAULT_COMPARISON_INIT`) or the true
``omega(0)`` (``"truth"``, with the true force too).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import os
import types
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pandas loads on first use
    import pandas as pd

from models.errors import InputError
from models.trajectory import WHEELS, Trajectory
from models.validate import check_number

from . import fosmo, fosmo_implicit, kalman, sosmo, sosmo_implicit
from .gains import FOSMOGains, Gains, KalmanGains, SOSMOGains
from .metrics import MetricOptions, event_times, hold_samples, lowpass_sos, sample_step
from .streaming import StreamingMetrics, chunk_size

log = logging.getLogger(__name__)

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
]

#: discretisations (DESIGN.md): ``"euler"`` forward Euler, simultaneous update (default);
#: ``"implicit"`` the set-valued sign at ``e_{k+1}`` (:mod:`smo.fosmo_implicit`,
#: :mod:`smo.sosmo_implicit`)
SCHEMES: tuple[str, ...] = ("euler", "implicit")
#: observer core by (observer kind, scheme); the Kalman filter is linear: one scheme
_CORES: dict[tuple[str, str], types.ModuleType] = {
    ("fosmo", "euler"): fosmo,
    ("sosmo", "euler"): sosmo,
    ("fosmo", "implicit"): fosmo_implicit,
    ("sosmo", "implicit"): sosmo_implicit,
    ("kalman", "euler"): kalman,
}
BACKENDS: tuple[str, ...] = ("auto", "numba", "numpy")
#: environment variable read by ``backend="auto"``: ``numpy``, ``numba`` or ``auto`` (the
#: same choices as the argument; lets a whole ``smo-tune`` run be A/B-timed per backend)
BACKEND_ENV = "SMO_TUNE_BACKEND"
#: ``backend="auto"`` with a kernel neither compiled in this process nor in numba's on-disk
#: cache: NumPy runs until the NumPy work done for that (observer, scheme) in this process
#: reaches this many lane-step equivalents, ``N (4 B + NUMPY_SAMPLE_COST)`` per call, then
#: the kernel compiles (~3 s cold per observer, once per machine). 5e7 is ~1 s of NumPy
#: (~20 ns per lane-step and ~5 us per sample on the 2-core reference machine): one
#: ``smo-tune observe`` or the paper study never compiles, a tuning run does after its
#: first batches (README, "Backends", for the measurements).
AUTO_COMPILE_AFTER: float = 5e7
#: per-sample overhead of the NumPy path in lane-step equivalents (~5 us / 20 ns)
NUMPY_SAMPLE_COST: float = 256.0
_NUMPY_WORK: dict[tuple[str, str], float] = {}
#: (observer, scheme) pairs the compiled kernel (:mod:`smo.kernel`) has a step for; the
#: others run on NumPy under ``backend="auto"``
COMPILED: frozenset[tuple[str, str]] = frozenset(_CORES)


@dataclasses.dataclass(frozen=True)
class Mismatch:
    """Observer model error as factors of the plant's values.

    Attributes
    ----------
    radius : float or (4,) array
        ``r_hat = radius * r`` (1 = exact).
    inertia : float or (4,) array
        ``J_hat = inertia * J`` (1 = exact).
    """

    radius: Any = 1.0
    inertia: Any = 1.0

    def __post_init__(self) -> None:
        for name in ("radius", "inertia"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape not in ((), (1,), (4,)):
                raise InputError(f"mismatch.{name} must be a scalar or (4,), got shape {v.shape}")
            if not np.all(np.isfinite(v)) or np.any(v <= 0):
                raise InputError(f"mismatch.{name} must be finite and > 0, got {v.tolist()}")
            object.__setattr__(self, name, np.broadcast_to(v, (4,)).copy())

    @classmethod
    def coerce(cls, value: Mismatch | dict[str, Any] | None) -> Mismatch:
        """``None`` -> exact model; a dict with keys ``radius``/``inertia``."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            bad = sorted(set(value) - {"radius", "inertia"})
            if bad:
                raise InputError(
                    f"unknown mismatch key(s) {', '.join(bad)}; valid: radius, inertia"
                )
            return cls(**value)
        raise InputError(f"mismatch must be a Mismatch or a dict, got {type(value).__name__}")


OMEGA_STARTS: tuple[str, ...] = ("zero", "finite-difference", "ls-slope", "truth")


@dataclasses.dataclass(frozen=True)
class InitialState:
    """How the observer starts (``x1_hat(0) = y(0)`` always).

    Attributes
    ----------
    omega : {"zero", "finite-difference", "ls-slope", "truth"}
        ``x2_hat(0)``: 0 (paper), ``(y_1 - y_0) / dt``, the least-squares slope of the
        measured angle over the first ``window`` seconds (:func:`ls_slope`), or the true
        ``omega(0)``.
    force : {"zero", "truth"}
        Initial force estimate: 0 (paper) or the true ``Fx(0)``.
    window : float
        Length of the ``"ls-slope"`` fit [s] (> 0; default 0.02).
    """

    omega: str = "zero"
    force: str = "zero"
    window: float = 0.02

    def __post_init__(self) -> None:
        if self.omega not in OMEGA_STARTS:
            raise InputError(f"init omega {self.omega!r} unknown; valid: {', '.join(OMEGA_STARTS)}")
        if self.force not in ("zero", "truth"):
            raise InputError(f"init force {self.force!r} unknown; valid: zero, truth")
        check_number("InitialState", "window", self.window, lo=0.0, lo_open=True, unit="s")


#: named initial states; ``"paper"`` is :func:`observe`'s default (x2_hat(0) = 0, force 0)
INITS: dict[str, InitialState] = {
    "paper": InitialState("zero", "zero"),
    "finite-difference": InitialState("finite-difference", "zero"),
    "ls-slope": InitialState("ls-slope", "zero", window=0.02),
    "truth": InitialState("truth", "truth"),
}

#: the start for comparing observers (DESIGN.md, "Scenario suites"): it also works on
#: quantised encoders (``tests/test_observe.py``); :func:`observe` keeps ``"paper"``
DEFAULT_COMPARISON_INIT: str = "ls-slope"

#: aggregate columns of :meth:`Result.per_setting` / :meth:`Result.summary`:
#: ``{metric}_{agg}`` over the four wheels; ``max`` is the worst wheel (what tuning and
#: the claims use), ``mean`` is for reading only
AGGREGATES: dict[str, tuple[str, ...]] = {
    "t_settle": ("mean", "max"),
    "t_conv": ("mean", "max"),
    "t_recover_max": ("mean", "max"),
    "chattering": ("mean", "max"),
    "nrmse_force": ("mean", "max"),
    "nrmse_load": ("mean", "max"),
    "rmse_force": ("mean", "max"),
    "rmse_omega": ("mean", "max"),
}


def ls_slope(y: np.ndarray, dt: float, window: float) -> np.ndarray:
    r"""Least-squares slope of the measured angle over the first ``window`` seconds.

    With the :math:`n = \max(2, \mathrm{round}(w / \Delta t) + 1)` samples
    :math:`y_0 .. y_{n-1}` (at most N) and :math:`c_k = t_k - \bar t`:

    .. math:: \hat x_2(0) = \frac{\sum_k c_k y_k}{\sum_k c_k^2}

    It estimates :math:`\omega` at the window's centre (a bias of
    :math:`\dot\omega w / 2` against :math:`\omega(0)`) and uses ``window`` seconds of
    future samples. On an encoder with resolution :math:`q` (quantisation error in
    :math:`[0, q)`) its error is below :math:`q \sum_{c_k > 0} c_k / \sum c_k^2 \approx
    1.5 q / w` plus that bias, where the two-sample difference can be off by
    :math:`q / \Delta t`: for a 48-tooth ring at 1 kHz and the default 20 ms (n = 21),
    9.4 rad/s against 131 rad/s.

    Parameters
    ----------
    y : ndarray, shape (N, 4)
        Measured angle [rad].
    dt : float
        Sample step [s].
    window : float
        Fit length [s], > 0.

    Returns
    -------
    ndarray, shape (4,)
        Slope [rad/s].
    """
    n = min(y.shape[0], max(2, int(round(window / dt)) + 1))
    c = (np.arange(n) - 0.5 * (n - 1)) * dt
    return c @ (y[:n] - y[0]) / (c @ c)


@dataclasses.dataclass(eq=False)
class Result:
    """Output of :func:`observe`.

    Attributes
    ----------
    metrics : pandas.DataFrame
        One row per setting x wheel (setting-major, wheels FL, FR, RL, RR), columns
        ``setting, wheel, observer``, :data:`smo.metrics.METRIC_COLUMNS` (``t_conv,
        t_recover_max, t_settle, chattering, rmse_force, nrmse_force, nrmse_load,
        force_scale, rmse_omega, converged, diverged, settled, n_events,
        events_recovered, band, t_diverged``) and the gains of that lane (``lambda1,
        lambda2, lambda3`` or ``alpha, beta, tau``). Definitions in :mod:`smo.metrics`;
        the same numbers as :func:`smo.metrics.evaluate` on the full history.
    history : dict of ndarray
        For the settings in ``record``: ``t`` (N,), and ``fx_hat`` [N], ``omega_hat``
        [rad/s], ``phi_hat`` [rad] as ``(N, len(record), 4)``: the state at ``t_k``
        before sample k is used; NaN from the first sample of a diverged lane on.
        Empty without ``record``. Truth is in :attr:`trajectory`.
    record : list of int
        Setting indices of the history's second axis.
    gains : FOSMOGains or SOSMOGains
    trajectory : Trajectory
        The ground truth used (before the encoder).
    options : dict
        ``init``, ``mismatch``, ``metrics`` (MetricOptions), ``scheme``, ``chunk``, ``dt``.
    events : pandas.DataFrame
        Per-event recovery, one row per setting x wheel x kept force event: ``setting,
        wheel, event, t_event, t_recover, recovered`` (as
        :func:`smo.metrics.evaluate_events`); empty without events.
    lanes : dict of ndarray
        The numbers of :attr:`metrics` without the frame: each metric column as a
        ``(B, 4)`` array (setting, wheel). :attr:`metrics` and :attr:`events` are built
        from ``lanes`` on first access (a tuner reading ``lanes`` never pays for them).
    """

    lanes: dict[str, np.ndarray]
    history: dict[str, np.ndarray]
    record: list[int]
    gains: Gains
    trajectory: Trajectory
    options: dict[str, Any]
    recovery: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # t_ev, t_rec, recd

    @functools.cached_property
    def metrics(self) -> pd.DataFrame:
        """One row per setting x wheel (see the class docstring)."""
        return _frame(self.lanes, self.gains)

    @functools.cached_property
    def events(self) -> pd.DataFrame:
        """Per-event recovery (see the class docstring)."""
        assert self.recovery is not None
        return _events_frame(*self.recovery, self.gains)

    @property
    def observer(self) -> str:
        """``"fosmo"`` or ``"sosmo"``."""
        return self.gains.kind

    @property
    def n_settings(self) -> int:
        """Number of gain settings B."""
        return self.gains.n_settings

    def per_setting(
        self, agg: Sequence[str] | None = None, metrics: Sequence[str] | None = None
    ) -> pd.DataFrame:
        """Aggregates over the four wheels, one row per setting.

        Parameters
        ----------
        agg : sequence of str, optional
            Pandas aggregation names (``"mean"``, ``"max"``, ``"min"``, ``"median"``);
            default: the per-metric choice in :data:`AGGREGATES` (mean and max).
        metrics : sequence of str, optional
            Metric columns to aggregate; default the keys of :data:`AGGREGATES`.

        Returns
        -------
        pandas.DataFrame
            Columns ``setting``, ``{metric}_{agg}`` (e.g. ``t_settle_max``,
            ``t_conv_mean``, ``chattering_max``, ``nrmse_force_max``), ``n_converged``,
            ``converged_all``, ``n_settled``, ``settled_all``, ``diverged_any``, then the
            setting's gains (:meth:`Gains.to_frame` columns). ``max`` is the worst
            wheel. NaN metrics of diverged wheels propagate (a diverged setting has NaN
            aggregates except ``t_conv`` and ``t_settle``, the run length; use
            ``diverged_any``).
        """
        import pandas as pd  # lazy: startup

        df = self.metrics
        names = list(metrics) if metrics is not None else list(AGGREGATES)
        unknown = [m for m in names if m not in df.columns]
        if unknown:
            raise InputError(
                f"unknown metric(s) {', '.join(unknown)}; valid: {', '.join(AGGREGATES)}"
            )
        g = df.groupby("setting", sort=True)
        cols: dict[str, Any] = {}
        for m in names:
            for a in agg if agg is not None else AGGREGATES.get(m, ("mean", "max")):
                if a not in ("mean", "max", "min", "median", "std", "sum"):
                    raise InputError(
                        f"unknown aggregation {a!r}; valid: mean, max, min, median, std, sum"
                    )
                cols[f"{m}_{a}"] = g[m].agg(a, skipna=False) if a != "std" else g[m].std()
        out = pd.DataFrame(cols)
        out["n_converged"] = g["converged"].sum().astype(int)
        out["converged_all"] = g["converged"].all()
        out["n_settled"] = g["settled"].sum().astype(int)
        out["settled_all"] = g["settled"].all()
        out["diverged_any"] = g["diverged"].any()
        out = out.reset_index()
        gf = self.gains.to_frame()
        return out.merge(gf, on="setting", how="left")

    def summary(self) -> pd.DataFrame:
        """:meth:`per_setting` with the default aggregates: ``{m}_mean`` and ``{m}_max``
        over the wheels for every metric of :data:`AGGREGATES` (``t_settle``,
        ``t_conv``, ``t_recover_max``, ``chattering``, ``nrmse_force``, ``nrmse_load``,
        ``rmse_force``, ``rmse_omega``), ``n_converged``, ``converged_all``,
        ``n_settled``, ``settled_all``, ``diverged_any`` and the gains."""
        return self.per_setting()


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
    gains: FOSMOGains | SOSMOGains | KalmanGains,
    *,
    encoder: Any = None,
    record: Sequence[int] | None = None,
    mismatch: Mismatch | dict[str, Any] | None = None,
    init: str | InitialState = "paper",
    metrics: MetricOptions | dict[str, Any] | None = None,
    scheme: str = "euler",
    chunk: int | None = None,
    backend: str = "auto",
    threads: int | None = None,
) -> Result:
    """Run one observer for ``B`` gain settings x 4 wheels and return streaming metrics.

    Parameters
    ----------
    traj : Trajectory
        Ground truth, ``N`` evenly spaced samples.
    gains : FOSMOGains or SOSMOGains
        Fields broadcastable to ``([B or 1] x [4 or 1])``; the class picks the observer.
    encoder : object with ``.apply(traj) -> Trajectory``, optional
        Measurement model; the observer sees its ``phi``. Truth stays ``traj``.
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
    chunk : int, optional
        Samples per chunk of the NumPy path (default: by memory, at most
        ``hold / dt + 1``); the compiled path walks each lane through time in one pass.
    backend : {"auto", "numba", "numpy"}
        ``"numpy"``: the readable reference (:mod:`smo.fosmo`, :mod:`smo.sosmo`,
        :mod:`smo.metrics`, ...); ``"numba"``: the compiled kernel (:mod:`smo.kernel`),
        same numbers up to rounding (compiles on first use, ~3 s per observer and scheme,
        then cached on disk); ``"auto"`` (default): ``$SMO_TUNE_BACKEND`` if set
        (``numpy``, ``numba`` or ``auto``), else numba when it imports and its kernel is
        compiled or cached, else NumPy until the process has done enough NumPy work for
        that observer to pay for compiling (:data:`AUTO_COMPILE_AFTER`), then numba.
        The one that ran is ``Result.options["backend"]``.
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
    if not isinstance(gains, (FOSMOGains, SOSMOGains, KalmanGains)):
        raise InputError(
            f"gains must be FOSMOGains, SOSMOGains or KalmanGains, got {type(gains).__name__}"
        )
    if scheme not in SCHEMES:
        raise InputError(f"unknown scheme {scheme!r}; valid: {', '.join(SCHEMES)}")
    if (gains.kind, scheme) not in _CORES:
        valid = ", ".join(s for k, s in _CORES if k == gains.kind)
        raise InputError(f"scheme {scheme!r} does not apply to {gains.kind}; valid: {valid}")
    t = traj.t
    N = t.size
    dt = sample_step(t)
    B = gains.n_settings
    euler_sosmo = isinstance(gains, SOSMOGains) and scheme == "euler"
    if euler_sosmo and np.any(gains.tau < dt * (1 - 1e-9)):  # type: ignore[union-attr]
        raise InputError(
            f"SOSMOGains.tau must be >= dt={dt:g} s under scheme 'euler' (any tau > 0 "
            f"under 'implicit'), got min {gains.tau.min():g} s "  # type: ignore[union-attr]
            f"(shape {gains.tau.shape})"  # type: ignore[union-attr]
        )
    mm = Mismatch.coerce(mismatch)
    if isinstance(init, str):
        if init not in INITS:
            raise InputError(f"unknown init {init!r}; valid: {', '.join(INITS)}")
        init_state = INITS[init]
    elif isinstance(init, InitialState):
        init_state = init
    else:
        raise InputError(f"init must be a name or an InitialState, got {type(init).__name__}")
    opts = MetricOptions.coerce(metrics)
    rec = _check_record(record, B)
    which = _pick_backend(backend, threads, (gains.kind, scheme))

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
    f_hat = (traj.drive_torque - traj.brake_torque) / J_hat

    core = _CORES[(gains.kind, scheme)]
    p = core.prescale(gains, U, dt, B)
    if which == "auto-numba":
        which = _auto_backend(p, (gains.kind, scheme), B, N)
    H = hold_samples(opts, dt)
    # start state [e, x2, force state]; inputs [-dy, dt f_hat]
    x0 = np.empty((3, 4, B))
    x0[0] = 0.0
    if init_state.omega == "zero":
        x0[1] = 0.0
    elif init_state.omega == "finite-difference":
        x0[1] = ((y[1] - y[0]) / dt)[:, None]
    elif init_state.omega == "ls-slope":
        x0[1] = ls_slope(y, dt, init_state.window)[:, None]
    else:
        x0[1] = traj.omega[0][:, None]
    fx0 = traj.fx[0] if init_state.force == "truth" else np.zeros(4)
    x0[2] = core.force_state(p, fx0)
    inp = np.empty((N - 1, 2, 4))
    inp[:, 0] = -np.diff(y, axis=0)
    inp[:, 1] = dt * f_hat[:-1]

    R = len(rec)
    hist_arr = np.empty((3, N, R, 4))  # [fx_hat, omega_hat, phi_hat]
    C = chunk_size(chunk, 4 * B, H)
    events = event_times(traj, opts)
    if which == "numba":
        acc = StreamingMetrics(t, traj.fx, traj.omega, traj.fz, B, opts, 1, events)
        _run_numba(p, acc, x0, inp, y, rec, hist_arr, threads)
    else:
        acc = StreamingMetrics(t, traj.fx, traj.omega, traj.fz, B, opts, C, events)
        _run_numpy(core, p, acc, x0, inp, y, rec, hist_arr, C)

    out = acc.finalize()
    hist: dict[str, np.ndarray] = {}
    if R:
        hist = dict(zip(("fx_hat", "omega_hat", "phi_hat"), hist_arr))
        hist["t"] = t.copy()
        for r, b in enumerate(rec):
            for w in range(4):
                if out["diverged"][w, b]:
                    k = int(acc.div_idx[w, b])
                    for key in ("fx_hat", "omega_hat", "phi_hat"):
                        hist[key][k:, r, w] = np.nan

    lanes = {k: np.ascontiguousarray(v.T) for k, v in out.items()}  # (4, B) -> (B, 4)
    t_rec, recd = acc.recovery()  # (n_ev, 4, B)
    recovery = (acc.t[acc.events] - acc.t[0], t_rec, recd)
    options = {
        "init": init_state,
        "mismatch": mm,
        "metrics": opts,
        "scheme": scheme,
        "chunk": C if which == "numpy" else None,
        "dt": dt,
        "encoder": encoder,
        "backend": which,
        "threads": threads,
    }
    return Result(lanes, hist, list(rec), gains, traj, options, recovery)


def _run_numpy(
    core: types.ModuleType,
    p: Any,
    acc: StreamingMetrics,
    x0: np.ndarray,
    inp: np.ndarray,
    y: np.ndarray,
    rec: list[int],
    hist: np.ndarray,
    C: int,
) -> None:
    """The reference loop: step a chunk of ``C`` samples for all lanes, reduce its metrics,
    freeze the lanes that diverged in it."""
    N = y.shape[0]
    B = x0.shape[2]
    S = np.empty((C + 1, 3, 4, B))
    S[0] = x0
    u = inp[:, :, :, None]
    rec_idx = np.asarray(rec, dtype=np.int64)
    with np.errstate(all="ignore"):
        for c0 in range(0, N, C):
            m = min(C, N - c0)
            n_steps = m if c0 + m < N else m - 1
            core.run(p, S, u[c0 : c0 + n_steps])
            fxh = acc.force_buffer(m)
            core.force(p, S, m, out=fxh)
            if rec_idx.size:
                hist[0, c0 : c0 + m] = fxh[:, :, rec_idx].transpose(0, 2, 1)
                hist[1, c0 : c0 + m] = S[:m, 1][:, :, rec_idx].transpose(0, 2, 1)
                hist[2, c0 : c0 + m] = (
                    S[:m, 0][:, :, rec_idx].transpose(0, 2, 1) + y[c0 : c0 + m, None, :]
                )
            newly = acc.update(c0, S[:m, 1])
            if newly[0].size:
                p.freeze(newly)
                S[n_steps][:, newly[0], newly[1]] = 0.0
            if c0 + m < N:
                S[0] = S[m]


def _run_numba(
    p: Any,
    acc: StreamingMetrics,
    x0: np.ndarray,
    inp: np.ndarray,
    y: np.ndarray,
    rec: list[int],
    hist: np.ndarray,
    threads: int | None,
) -> None:
    """The compiled pass (:func:`smo.kernel.run`); fills ``acc``'s accumulators."""
    from . import kernel  # lazy: numba

    N = y.shape[0]
    sig = np.zeros((4, 4, N))  # per wheel [-dy, dt f_hat, Fx, omega]
    sig[:, :2, : N - 1] = inp.transpose(2, 1, 0)
    sig[:, 2] = acc.fx.T
    sig[:, 3] = acc.omega.T
    wc = np.stack([np.full(4, acc.band), acc.fbound2[:, 0], acc.obound[:, 0]], axis=1)
    sos = lowpass_sos(acc.opts.fc, acc.dt)[0]
    lp = np.array([sos[0], sos[1], sos[2], sos[4], sos[5]]) / sos[3]
    ints = np.array([acc.H, acc.k_window], dtype=np.int64)
    # recorded lanes (wheel, setting, history slot)
    lanes = [(w, b, r) for r, b in enumerate(rec) for w in range(4)]
    rec_arr = np.array(lanes, dtype=np.int64).reshape(-1, 3)
    accf, acci, recov = kernel.run(
        p, x0, sig, y, wc, ints, lp, acc.events.astype(np.int64), rec_arr, hist, threads=threads
    )
    acc.post, acc.win, acc.omega_sq = accf[0:2], accf[2:4], accf[4]
    acc.conv, acc.div_idx, acc.lb = acci
    acc.rec = recov
    acc.diverged = acc.div_idx >= 0


def _pick_backend(backend: str, threads: int | None, case: tuple[str, str]) -> str:
    """``"numba"`` or ``"numpy"`` for the requested backend (``"auto"``: ``$SMO_TUNE_BACKEND``
    if set, else numba if it imports and has a kernel for ``case`` = (observer, scheme))."""
    if backend not in BACKENDS:
        raise InputError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")
    if backend == "auto":
        backend = _env_backend()
    ok, why = _numba_available() if backend != "numpy" else (False, "not asked for")
    if ok and case not in COMPILED:
        ok, why = False, f"no compiled kernel for {case[0]} under scheme {case[1]!r} yet"
    if threads is not None:
        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)):
            raise InputError(f"threads must be an integer >= 1, got {threads!r}")
        hi = _numba_threads() if ok else None
        if threads < 1 or (hi is not None and threads > hi):
            raise InputError(f"threads must be in 1..{hi or 'cores'}, got {threads}")
    if backend == "numpy":
        return "numpy"
    if backend == "numba" and not ok:
        raise InputError(f"backend 'numba' unavailable: {why}; use backend='numpy'")
    if not ok:
        return "numpy"
    return "numba" if backend == "numba" else "auto-numba"


def _auto_backend(p: Any, case: tuple[str, str], B: int, N: int) -> str:
    """``backend="auto"`` with the kernel available: numba if its driver for ``case`` is
    ready (:func:`smo.kernel.ready`: compiled in this process or cached on disk), else
    NumPy until this process's NumPy work for ``case`` reaches :data:`AUTO_COMPILE_AFTER`
    (this call included), then numba (it compiles)."""
    from . import kernel  # lazy: numba

    if kernel.ready(p):
        return "numba"
    work = _NUMPY_WORK.get(case, 0.0) + N * (4.0 * B + NUMPY_SAMPLE_COST)
    _NUMPY_WORK[case] = work
    if work >= AUTO_COMPILE_AFTER:
        log.debug("observe: compiling the %s/%s kernel (NumPy work %.2g)", *case, work)
        return "numba"
    return "numpy"


def _env_backend() -> str:
    """``$SMO_TUNE_BACKEND`` (:data:`BACKEND_ENV`), ``"auto"`` when unset or empty."""
    value = os.environ.get(BACKEND_ENV, "").strip().lower() or "auto"
    if value not in BACKENDS:
        raise InputError(
            f"${BACKEND_ENV}={os.environ[BACKEND_ENV]!r} unknown; valid: {', '.join(BACKENDS)}"
        )
    return value


def _numba_available() -> tuple[bool, str]:
    try:
        from . import kernel  # noqa: F401  # lazy: numba
    except ImportError as exc:  # numba missing or broken
        return False, f"numba does not import ({exc})"
    return True, ""


def _numba_threads() -> int:
    from . import kernel  # lazy: numba

    return kernel.max_threads()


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


def _events_frame(
    t_ev: np.ndarray, t_rec: np.ndarray, recd: np.ndarray, gains: Gains
) -> pd.DataFrame:
    """Rows of :attr:`Result.events` from the event times ``(n_ev,)`` and the
    recoveries ``(n_ev, 4, B)``."""
    import pandas as pd  # lazy: startup

    n_ev, B = t_rec.shape[0], gains.n_settings
    # rows setting-major, then wheel, then event
    cols = {
        "setting": np.repeat(np.arange(B), 4 * n_ev),
        "wheel": np.tile(np.repeat(np.array(WHEELS), n_ev), B),
        "event": np.tile(np.arange(n_ev), 4 * B),
        "t_event": np.tile(t_ev, 4 * B),
        "t_recover": t_rec.transpose(2, 1, 0).reshape(-1),
        "recovered": recd.transpose(2, 1, 0).reshape(-1),
    }
    return pd.DataFrame(cols)


def _frame(lanes: dict[str, np.ndarray], gains: Gains) -> pd.DataFrame:
    import pandas as pd  # lazy: startup

    df = gains.lane_frame()
    cols = {"setting": df["setting"], "wheel": df["wheel"]}
    cols["observer"] = gains.kind
    frame = pd.DataFrame(cols)
    for k, v in lanes.items():
        frame[k] = v.reshape(-1)
    for f in gains.fields:
        frame[f] = df[f].to_numpy()
    return frame


def schemes_of(kind: str) -> tuple[str, ...]:
    """The schemes of :data:`SCHEMES` observer ``kind`` (``"fosmo"``, ``"sosmo"``,
    ``"kalman"``) has a core for; the Kalman filter is linear: ``("euler",)``."""
    return tuple(s for s in SCHEMES if (kind, s) in _CORES)
