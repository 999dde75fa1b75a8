"""The paper's convergence conditions for FOSMO and SOSMO, checked against a trajectory.

The paper states sufficient conditions in terms of bounds on the signals (eqs. 13, 19–20
for FOSMO; 24–28 for SOSMO). :func:`bounds` measures those bounds on a ground-truth
:class:`~models.trajectory.Trajectory`, for the observer's own wheel radius and inertia
(which may differ from the plant's in a robustness study); :func:`check_fosmo` and
:func:`check_sosmo` say which conditions a gain set meets (:mod:`smo.design` builds
gain sets that meet them).

Plant (docs/physics.md, "The wheel model"), per wheel, with ``U = -r/J``:

.. math::

    \\dot\\omega = f + U F_x - \\mu, \\qquad f = (C_m - T)/J

The observer uses :math:`\\hat f = (C_m - T)/\\hat J` and :math:`\\hat U = -\\hat r/\\hat J`.

What the paper leaves open, and how it is read here (each choice is also in the
docstring of the quantity it affects):

* (13) :math:`\\lambda_1 > |\\tilde x_2|` must hold from the start for the sliding mode to
  exist at once, and along the run for it to persist: :func:`check_fosmo` checks it at
  t = 0 (``x2_tilde_max``), :func:`check_13_along_run` on a recorded run (the share of
  samples where it holds, the first and last violation). With the paper's initial state
  :math:`\\hat x_2(0) = 0` the initial error
  is :math:`|\\omega(0)|` — about 57 rad/s at 60 km/h — so the paper's λ1 = 1.2 does not
  satisfy (13) at t = 0. The sliding surface is then reached only after the λ2 term has
  dragged :math:`\\hat x_2` close to ω (roughly :math:`|\\omega(0)|/\\lambda_2` seconds);
  the checks report this, they do not hide it.
* (19)–(20) :math:`\\Lambda_2 > N_{max} X_{max} \\Lambda_1` is dimensionally inconsistent
  as printed (rad/s² on the left, rad³/s⁴ on the right) and (20) bounds :math:`\\hat x_2`
  where the text says :math:`\\tilde x_2`. It is checked literally, with :math:`X_{max}`
  the bound on :math:`|\\hat x_2|` of eq. (20), taken as :math:`\\max|\\omega|`.
* :math:`\\Lambda_3 = U^T \\Lambda_1` (the paper's rule) makes the Lyapunov cross term
  vanish but gives |λ3| ≈ 0.4 N/s, far too slow; the averaged force loop (eq. 14)
  :math:`s^2 + (\\lambda_2/\\lambda_1) s + U\\lambda_3/\\lambda_1` is what actually sets
  the force dynamics, so the checks also report whether it is Hurwitz
  (:math:`U\\lambda_3/\\lambda_1 > 0`) and :func:`damping_ratio` gives its ζ.
* In the feedforward form (``form="feedforward"``, :func:`smo.observe`; docs/physics.md,
  "The feedforward form") the model's input is 0 and the force state is the residual
  :math:`d = F_x - \\hat F_{qs}`, so the observer's model :math:`\\dot{\\hat x}_2 = \\hat U
  \\hat d` is exact by construction for :math:`d = \\dot\\omega / \\hat U`: the conditions
  hold on the residual, with :math:`f_{max} = 0`, :math:`x_{3max} = \\max|\\dot\\omega| /
  |\\hat U|` (the residual force the state must hold), :math:`\\Phi = -\\dot\\omega`
  (its bound :math:`\\Phi^+ = \\max|\\dot\\omega|`) and :math:`N = 0`.
* (28) is the super-twisting condition of Davila, Fridman & Levant (2005), where the
  same perturbation bound appears in (27) and (28). The paper writes :math:`f_{max}` in
  (28) but :math:`\\Phi^+` in (27); both readings are checked (``"28"`` literal,
  ``"28-phi"`` with :math:`\\Phi^+`). If :math:`\\beta \\le` the constant, (28) is
  undefined and reported as not holding.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from models.errors import InputError
from models.trajectory import WHEELS, Trajectory
from models.validate import check_number

from .gains import FOSMOGains, SOSMOGains
from .initial import INITS, InitialState, ls_slope
from .wheel_model import known_torque

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd  # lazy: pandas

__all__ = [
    "Bounds",
    "beta_margin",
    "beta_table",
    "bounds",
    "check_13_along_run",
    "check_fosmo",
    "check_sosmo",
    "damping_ratio",
    "start_speed",
    "worst",
]


#: the ``[notes]`` keys of a tuned preset (written by ``tuning.bounds``): its training
#: suite's ``max|Phi|`` in the preset's form and ``max|omega_dot|`` [rad/s^2]
NOTE_PHI = "suite_phi_max_rad_s2"
NOTE_OMEGA_DOT = "suite_omega_dot_max_rad_s2"


@dataclasses.dataclass(frozen=True)
class Bounds:
    """Signal bounds of the convergence conditions, one value per wheel (FL, FR, RL, RR).

    Every field is an array of shape ``(4,)``.

    Attributes
    ----------
    f_max : ndarray, shape (4,)
        :math:`\\max_t |\\hat f(t)|`, :math:`\\hat f = (C_m - T - \\hat M_{rr})/\\hat J`
        [rad/s²] (:func:`smo.wheel_model.known_torque`); the paper's
        ":math:`\\forall \\hat f(t), |\\hat f(t)| \\le f_{max}`" (before eq. 26).
    x3_max : ndarray, shape (4,)
        :math:`\\max_t |F_x(t)|` [N] (before eq. 26).
    phi_plus : ndarray, shape (4,)
        :math:`\\Phi^+ = f_{max} + |\\hat U| x_{3max}` [rad/s²] (eq. 26), the paper's
        a-priori bound on the SOSMO perturbation.
    phi_max : ndarray, shape (4,)
        :math:`\\max_t |\\Phi(t)|`, :math:`\\Phi = \\hat f - f - U F_x + \\mu` [rad/s²]
        (eq. 23), the perturbation actually met on this trajectory. With a matched model
        it is :math:`r\\max|F_x|/J`; β must exceed it (docs/physics.md, "Sanity anchors").
    x2_tilde_max : ndarray, shape (4,)
        :math:`|\\hat x_2(0) - \\omega(0)|` [rad/s], the initial velocity error that (13)
        asks λ1 to exceed (``x2_hat0 = 0``, the paper's start, gives :math:`|\\omega(0)|`).
    N_max : ndarray, shape (4,)
        Bound (19) on :math:`N = \\tilde f + \\tilde U \\hat x_3 + \\mu` [rad/s²]:
        :math:`\\max_t|\\hat f - f + \\mu| + |\\hat U - U| \\cdot 2 x_{3max}` (the paper
        bounds :math:`|\\hat x_3| \\le 2 x_{3max}`). Zero for a matched, exact model.
    X_max : ndarray, shape (4,)
        Bound (20) on :math:`|\\hat x_2|` [rad/s], taken as :math:`\\max_t|\\omega|` (the
        estimate tracks ω).
    mu_max : ndarray, shape (4,)
        :math:`\\max_t|\\mu|` [rad/s²], the unmodelled acceleration
        :math:`\\mu = f + U F_x - \\dot\\omega` with :math:`\\dot\\omega` the forward
        difference (the trajectory's sample convention).
    U : ndarray, shape (4,)
        The observer's :math:`\\hat U = -\\hat r/\\hat J` [rad/(s² N)].
    """

    f_max: np.ndarray
    x3_max: np.ndarray
    phi_plus: np.ndarray
    phi_max: np.ndarray
    x2_tilde_max: np.ndarray
    N_max: np.ndarray
    X_max: np.ndarray
    mu_max: np.ndarray
    U: np.ndarray

    def to_frame(self) -> pd.DataFrame:
        """One row per wheel, one column per bound."""
        import pandas as pd  # lazy: pandas

        cols = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return pd.DataFrame(cols, index=pd.Index(list(WHEELS), name="wheel"))


def _per_wheel(value: Any, name: str) -> np.ndarray:
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (4,)).copy()
    except ValueError:
        raise InputError(
            f"{name} must be a scalar or have shape (4,), got shape {np.shape(value)}"
        ) from None
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise InputError(f"{name} must be finite and > 0, got {arr.tolist()}")
    return arr


def bounds(
    traj: Trajectory,
    *,
    r: Any = None,
    J: Any = None,
    x2_hat0: Any = "paper",
    form: str = "plain",
) -> Bounds:
    """Measure the bounds of the convergence conditions on a trajectory.

    Parameters
    ----------
    traj : Trajectory
        Ground truth, signals ``(N, 4)``.
    r, J : float or array_like, shape (4,), optional
        The observer's wheel radius [m] and spin inertia [kg m²]; default the plant's
        (``traj.radius``, ``traj.inertia``).
    x2_hat0 : float, array_like of shape (4,), str or InitialState
        The observer's initial velocity estimate [rad/s], or a start of
        :data:`smo.INITS` resolved by :func:`x2_hat0` on ``traj.phi`` (pass
        ``encoder.apply(traj)`` to include the sensor).
    form : {"plain", "feedforward"}
        The observer's form: ``"feedforward"`` gives the bounds on the residual (module
        docstring): ``f_max = 0``, ``x3_max = max|omega_dot| / |U_hat|``, ``phi_plus =
        phi_max = max|omega_dot|``, ``N_max = 0``.

    Returns
    -------
    Bounds
        See :class:`Bounds` for each definition.
    """
    if form not in ("plain", "feedforward"):
        raise InputError(f"unknown form {form!r}; valid: plain, feedforward")
    r_p, J_p = traj.radius, traj.inertia
    r_o = r_p if r is None else _per_wheel(r, "r")
    J_o = J_p if J is None else _per_wheel(J, "J")
    if isinstance(x2_hat0, str | InitialState):
        x2_hat0 = start_speed(traj, x2_hat0)
    x2_hat0 = np.broadcast_to(np.asarray(x2_hat0, dtype=float), (4,))
    U_p, U_o = -r_p / J_p, -r_o / J_o
    f = (traj.drive_torque - traj.brake_torque) / J_p  # (N, 4); mu holds the rest
    f_hat = known_torque(traj, mismatch={"radius": r_o / r_p}) / J_o  # the observer's model
    omega_dot = np.diff(traj.omega, axis=0) / np.diff(traj.t)[:, None]  # (N-1, 4)
    mu = f[:-1] + U_p * traj.fx[:-1] - omega_dot
    x3_max = np.max(np.abs(traj.fx), axis=0)
    f_max = np.max(np.abs(f_hat), axis=0)
    phi = f_hat[:-1] - f[:-1] - U_p * traj.fx[:-1] + mu
    n_max = np.max(np.abs(f_hat[:-1] - f[:-1] + mu), axis=0) + np.abs(U_o - U_p) * 2 * x3_max
    phi_max = np.max(np.abs(phi), axis=0)
    phi_plus = f_max + np.abs(U_o) * x3_max
    if form == "feedforward":  # the conditions on the residual d = omega_dot / U_hat
        phi_max = phi_plus = np.max(np.abs(omega_dot), axis=0)
        f_max, x3_max, n_max = np.zeros(4), phi_max / np.abs(U_o), np.zeros(4)
    return Bounds(
        f_max=f_max,
        x3_max=x3_max,
        phi_plus=phi_plus,
        phi_max=phi_max,
        x2_tilde_max=np.abs(x2_hat0 - traj.omega[0]),
        N_max=n_max,
        X_max=np.max(np.abs(traj.omega), axis=0),
        mu_max=np.max(np.abs(mu), axis=0),
        U=U_o,
    )


def worst(bounds_list: list[Bounds]) -> Bounds:
    """The bounds over several trajectories (a suite's cases): each the largest, per
    wheel (``U`` must be the same observer's on every one: the first is kept)."""
    if not bounds_list:
        raise InputError("worst needs at least one Bounds")
    fields = [f.name for f in dataclasses.fields(Bounds) if f.name != "U"]
    top = {k: np.max([getattr(b, k) for b in bounds_list], axis=0) for k in fields}
    return Bounds(**top, U=bounds_list[0].U)


def start_speed(traj: Trajectory, init: str | InitialState = "paper") -> np.ndarray:
    """The observer's initial velocity estimate :math:`\\hat x_2(0)` [rad/s] of a start.

    As :func:`smo.observe` sets it from the measured angle ``traj.phi`` (pass
    ``encoder.apply(traj)`` to include the sensor): 0 (``"paper"``), the two-sample
    difference ``(phi[1] - phi[0]) / dt`` (``"finite-difference"``), the least-squares
    slope over the start's window (``"ls-slope"``, :func:`smo.observe.ls_slope`) or the
    true ``omega[0]`` (``"truth"``).

    Returns
    -------
    ndarray, shape (4,)
    """
    if isinstance(init, str):
        if init not in INITS:
            raise InputError(f"unknown init {init!r}; valid: {', '.join(INITS)}")
        init = INITS[init]
    if not isinstance(init, InitialState):
        raise InputError(f"init must be a name or an InitialState, got {type(init).__name__}")
    dt = float(traj.t[1] - traj.t[0])
    if init.omega == "zero":
        return np.zeros(4)
    if init.omega == "finite-difference":
        return (traj.phi[1] - traj.phi[0]) / dt
    if init.omega == "ls-slope":
        return ls_slope(traj.phi, dt, init.window)
    return np.asarray(traj.omega[0], dtype=float).copy()


def check_13_along_run(lambda1: Any, omega_hat: np.ndarray, traj: Trajectory) -> pd.DataFrame:
    """Condition (13) :math:`\\lambda_1 > |\\tilde x_2(t)|` along a recorded FOSMO run.

    With :math:`\\tilde x_2 = \\hat x_2 - \\omega` at every sample, the sliding mode on
    :math:`e = 0` exists while (13) holds (:math:`\\dot e = \\tilde x_2 - \\lambda_1
    \\operatorname{sign} e`); checked at t = 0 only (:func:`check_fosmo`) it says nothing
    about the rest of the run. A non-finite :math:`\\hat x_2` (a diverged lane) counts as
    a violation.

    Parameters
    ----------
    lambda1 : float or array_like, shape (4,)
        [rad/s].
    omega_hat : ndarray, shape (N, 4)
        The recorded :math:`\\hat x_2` [rad/s] (``Result.history["omega_hat"][:, b]``).
    traj : Trajectory
        The ground truth it ran on (``omega``, ``t``).

    Returns
    -------
    pandas.DataFrame
        One row per wheel: ``wheel, condition`` (``"13-run"``), ``text``, ``lhs`` (λ1),
        ``rhs`` (:math:`\\max_t |\\tilde x_2|`, inf if not finite), ``holds`` (at every
        sample), ``share_held`` (fraction of samples where it holds),
        ``t_first_violation`` and ``t_last_violation`` [s after ``t[0]``; NaN if it never
        fails].
    """
    import pandas as pd  # lazy: pandas

    l1 = _per_wheel(lambda1, "lambda1")
    w = np.asarray(omega_hat, dtype=float)
    if w.shape != traj.omega.shape:
        raise InputError(f"omega_hat must have shape {traj.omega.shape}, got {w.shape}")
    with np.errstate(invalid="ignore"):
        err = np.abs(w - traj.omega)
    ok = np.isfinite(err) & (err < l1)
    rel = traj.t - traj.t[0]
    bad = ~ok
    n = rel.size
    first = np.where(bad.any(axis=0), rel[np.argmax(bad, axis=0)], np.nan)
    last = np.where(bad.any(axis=0), rel[n - 1 - np.argmax(bad[::-1], axis=0)], np.nan)
    return pd.DataFrame(
        {
            "wheel": list(WHEELS),
            "condition": "13-run",
            "text": "lambda1 > |x2_tilde(t)| along the run",
            "lhs": l1,
            "rhs": np.max(np.where(np.isfinite(err), err, np.inf), axis=0),
            "holds": ok.all(axis=0),
            "share_held": ok.mean(axis=0),
            "t_first_violation": first,
            "t_last_violation": last,
        }
    )


def beta_margin(gains: SOSMOGains, b: Bounds) -> pd.DataFrame:
    """Condition (24) :math:`\\beta > \\max_t|\\Phi|` of SOSMO settings, and what it means.

    While it holds the super-twisting loop can reject the perturbation
    :math:`\\Phi \\approx r F_x / J` the run meets; where it fails, the injection saturates
    at :math:`\\pm\\beta` and the force estimate at :math:`\\beta/|U|`.

    Parameters
    ----------
    gains : SOSMOGains
        ``beta`` broadcastable to ``([B or 1] x [4 or 1])``.
    b : Bounds
        From :func:`bounds` on the run.

    Returns
    -------
    pandas.DataFrame
        One row per setting x wheel: ``setting, wheel, beta`` [rad/s²], ``phi_max``
        [rad/s²], ``beta_over_phi`` (> 1: holds), ``fx_covered_N`` = β/|U| (the largest
        force the sliding mode follows), ``fx_max_N`` = max|Fx| of the run, ``holds``.
    """
    import pandas as pd  # lazy: pandas

    (beta,) = _settings(gains, ("beta",))
    n = beta.shape[0]
    pm = np.broadcast_to(b.phi_max, beta.shape)
    with np.errstate(divide="ignore"):
        ratio = beta / pm
    return pd.DataFrame(
        {
            "setting": np.repeat(np.arange(n), 4),
            "wheel": np.tile(np.array(WHEELS), n),
            "beta": beta.ravel(),
            "phi_max": pm.ravel(),
            "beta_over_phi": ratio.ravel(),
            "fx_covered_N": (beta / np.abs(b.U)).ravel(),
            "fx_max_N": np.broadcast_to(b.x3_max, beta.shape).ravel(),
            "holds": (beta > pm).ravel(),
        }
    )


def beta_table(presets: Mapping[str, Any], trajs: Mapping[str, Trajectory]) -> pd.DataFrame:
    """Condition (24) β > max|Φ| of every SOSMO preset on every trajectory.

    ``presets`` maps names to anything with ``gains_for(traj)`` (a
    :class:`smo.presets.Preset`); the ones whose gains are :class:`SOSMOGains` on a
    trajectory are tabulated (this module does not import the presets: they import
    :mod:`smo.design`, which imports this).

    :func:`beta_margin` per wheel, summarised per preset and trajectory:
    ``case, preset, beta`` [rad/s², mean over wheels], ``phi_max`` [rad/s², worst wheel]
    and its ``wheel``, ``beta_over_phi`` (its smallest ratio), ``fx_covered_N`` (β/|U|,
    the largest force the sliding mode follows, smallest over wheels), ``fx_max_N`` (the
    run's max|Fx|), ``holds_on`` (``"k/4 wheels"``) and ``holds`` (on every wheel). Empty
    without SOSMO presets.
    """
    import pandas as pd  # lazy: startup

    rows = []
    for label, tr in trajs.items():
        b = bounds(tr)
        for name, p in presets.items():
            gains = p.gains_for(tr)
            if not isinstance(gains, SOSMOGains):  # condition (24) is SOSMO's
                continue
            m = beta_margin(gains, b)
            k = int(m["phi_max"].to_numpy().argmax())
            rows.append(
                {
                    "case": label,
                    "preset": name,
                    "beta": float(m["beta"].mean()),
                    "phi_max": float(m["phi_max"].iloc[k]),
                    "wheel": str(m["wheel"].iloc[k]),
                    "beta_over_phi": float(m["beta_over_phi"].min()),
                    "fx_covered_N": float(m["fx_covered_N"].min()),
                    "fx_max_N": float(m["fx_max_N"].max()),
                    "holds_on": f"{int(m['holds'].sum())}/{len(m)} wheels",
                    "holds": bool(m["holds"].all()),
                }
            )
    cols = [
        "case",
        "preset",
        "beta",
        "phi_max",
        "wheel",
        "beta_over_phi",
        "fx_covered_N",
        "fx_max_N",
        "holds_on",
        "holds",
    ]
    return pd.DataFrame(rows, columns=cols)


def _settings(gains: Any, names: tuple[str, ...]) -> list[np.ndarray]:
    """Gain fields as ``(B, 4)`` arrays (duck-typed on attribute names)."""
    try:
        fields = [np.atleast_2d(np.asarray(getattr(gains, n), dtype=float)) for n in names]
    except AttributeError:
        raise InputError(
            f"gains must have fields {', '.join(names)}, got {type(gains).__name__}"
        ) from None
    b = max(a.shape[0] for a in fields)
    return [np.broadcast_to(a, (b, 4)) for a in fields]


def _frame(rows: list[tuple[str, str, np.ndarray, np.ndarray, np.ndarray]]) -> pd.DataFrame:
    """Rows ``(condition, text, lhs (B,4), rhs (B,4), holds (B,4))`` → long frame."""
    import pandas as pd  # lazy: pandas

    parts = []
    for cond, text, lhs, rhs, holds in rows:
        b = lhs.shape[0]
        parts.append(
            pd.DataFrame(
                {
                    "setting": np.repeat(np.arange(b), 4),
                    "wheel": np.tile(np.array(WHEELS), b),
                    "condition": cond,
                    "text": text,
                    "lhs": lhs.ravel(),
                    "rhs": rhs.ravel(),
                    "holds": holds.ravel().astype(bool),
                }
            )
        )
    df = pd.concat(parts, ignore_index=True)
    return df.sort_values(["setting", "wheel", "condition"], kind="stable").reset_index(drop=True)


def damping_ratio(lambda1: Any, lambda2: Any, lambda3: Any, U: Any) -> np.ndarray:
    """Damping ratio ζ of FOSMO's averaged force loop (from eq. 14).

    On the sliding surface :math:`\\tilde x_2 = \\lambda_1\\,\\mathrm{sign}_{eq}` and the
    force error obeys

    .. math::

        s^2 + \\frac{\\lambda_2}{\\lambda_1} s + \\frac{U \\lambda_3}{\\lambda_1} = 0,
        \\qquad \\zeta = \\frac{\\lambda_2/\\lambda_1}{2\\sqrt{U\\lambda_3/\\lambda_1}}

    so the inverse of the design's rule
    :math:`\\lambda_3 = \\lambda_1(\\lambda_2/\\lambda_1)^2/(4\\zeta^2 U)`.

    Returns
    -------
    ndarray
        ζ, broadcast shape of the inputs; NaN where :math:`U\\lambda_3/\\lambda_1 \\le 0`
        (the loop is not Hurwitz: no damping ratio).
    """
    l1, l2, l3, u = (np.asarray(a, dtype=float) for a in (lambda1, lambda2, lambda3, U))
    wn2 = u * l3 / l1
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(wn2 > 0, (l2 / l1) / (2 * np.sqrt(np.where(wn2 > 0, wn2, 1.0))), np.nan)


def check_fosmo(gains: FOSMOGains, b: Bounds) -> pd.DataFrame:
    """Which of FOSMO's convergence conditions a gain set meets, per setting and wheel.

    Conditions (rows, by ``condition``):

    ``"13"``
        :math:`\\lambda_1 > |\\tilde x_2|` with :math:`|\\tilde x_2| =` ``x2_tilde_max``
        (the initial velocity error; eq. 13).
    ``"19-20"``
        :math:`\\lambda_2 > N_{max} X_{max} \\lambda_1`, literally as printed (eqs. 19–20).
    ``"lambda3-rule"``
        :math:`\\lambda_3 = U\\lambda_1` (the paper's :math:`\\Lambda_3 = U^T\\Lambda_1`),
        holds to rtol 1e-9; ``rhs`` is the paper's value, for comparison with the
        damping rule.
    ``"force-loop"``
        :math:`U\\lambda_3/\\lambda_1 > 0`: the averaged force loop (eq. 14) is
        Hurwitz, i.e. λ3 has the sign of U. ``lhs`` is :math:`\\omega_n^2` [1/s²].

    Parameters
    ----------
    gains : FOSMOGains
        Fields ``lambda1, lambda2, lambda3`` broadcastable to ``([B or 1] x [4 or 1])``.
    b : Bounds
        From :func:`bounds`.

    Returns
    -------
    pandas.DataFrame
        Columns ``setting, wheel, condition, text, lhs, rhs, holds``; ``4 B`` rows per
        condition.
    """
    l1, l2, l3 = _settings(gains, ("lambda1", "lambda2", "lambda3"))
    shape = l1.shape
    x2t = np.broadcast_to(b.x2_tilde_max, shape)
    rhs2 = b.N_max * b.X_max * l1
    rule = b.U * l1
    wn2 = b.U * l3 / l1
    return _frame(
        [
            ("13", "lambda1 > |x2_tilde|", l1, x2t, l1 > x2t),
            ("19-20", "lambda2 > N_max X_max lambda1", l2, rhs2, l2 > rhs2),
            (
                "lambda3-rule",
                "lambda3 = U lambda1",
                l3,
                rule,
                np.isclose(l3, rule, rtol=1e-9, atol=0.0),
            ),
            ("force-loop", "U lambda3 / lambda1 > 0", wn2, np.zeros(shape), wn2 > 0),
        ]
    )


def alpha_min(beta: Any, c: Any, p: float = 0.5) -> np.ndarray:
    """Right-hand side of inequality (28): the smallest α for a given β.

    .. math::

        \\alpha > \\sqrt{\\frac{2}{\\beta - c}} \\frac{(\\beta + c)(1 + p)}{1 - p}

    with :math:`c = f_{max}` in the paper (:math:`\\Phi^+` in Davila, Fridman & Levant).

    Returns
    -------
    ndarray
        Broadcast shape of ``beta`` and ``c``; ``inf`` where :math:`\\beta \\le c` (the
        inequality is undefined there and cannot hold).
    """
    check_number("alpha_min", "p", p, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    beta, c = np.asarray(beta, dtype=float), np.asarray(c, dtype=float)
    gap = beta - c
    with np.errstate(invalid="ignore", divide="ignore"):
        val = np.sqrt(2.0 / np.where(gap > 0, gap, 1.0)) * (beta + c) * (1 + p) / (1 - p)
    return np.where(gap > 0, val, np.inf)


def check_sosmo(gains: SOSMOGains, b: Bounds, p: float = 0.5) -> pd.DataFrame:
    """Which of SOSMO's convergence conditions a gain set meets, per setting and wheel.

    Conditions (rows, by ``condition``):

    ``"27"``
        :math:`\\beta > \\Phi^+ = f_{max} + |U| x_{3max}` (eqs. 26–27).
    ``"24"``
        :math:`\\beta > \\max_t|\\Phi(t)|`, the perturbation met on this trajectory
        (``phi_max``): the tight version of (27).
    ``"28"``
        :math:`\\alpha >` :func:`alpha_min` ``(beta, f_max, p)`` (eq. 28 as printed).
    ``"28-phi"``
        The same with :math:`\\Phi^+` in place of :math:`f_{max}`, as in the original
        super-twisting condition (Davila, Fridman & Levant 2005).

    Parameters
    ----------
    gains : SOSMOGains
        Fields ``alpha, beta`` (``tau`` is not part of the conditions) broadcastable to
        ``([B or 1] x [4 or 1])``.
    b : Bounds
        From :func:`bounds`.
    p : float
        The constant of (28), ``0 < p < 1``.

    Returns
    -------
    pandas.DataFrame
        Columns ``setting, wheel, condition, text, lhs, rhs, holds``.
    """
    alpha, beta = _settings(gains, ("alpha", "beta"))
    shape = alpha.shape
    pp = np.broadcast_to(b.phi_plus, shape)
    pm = np.broadcast_to(b.phi_max, shape)
    a28 = alpha_min(beta, b.f_max, p)
    a28p = alpha_min(beta, b.phi_plus, p)
    return _frame(
        [
            ("24", "beta > max|Phi|", beta, pm, beta > pm),
            ("27", "beta > Phi+", beta, pp, beta > pp),
            (
                "28",
                f"alpha > sqrt(2/(beta-f_max))(beta+f_max)(1+p)/(1-p), p={p:g}",
                alpha,
                a28,
                alpha > a28,
            ),
            (
                "28-phi",
                f"alpha > sqrt(2/(beta-Phi+))(beta+Phi+)(1+p)/(1-p), p={p:g}",
                alpha,
                a28p,
                alpha > a28p,
            ),
        ]
    )
