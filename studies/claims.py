"""The paper's Section 5 claims as computed checks: holds / does not hold, with numbers.

Each claim is a function of one tidy metrics frame (one row per case × observer × wheel,
as :mod:`studies.paper` builds it from ``smo.observe``, metrics v3, with the zero
estimator's rows beside the observers') and the thresholds of the study file
(:class:`studies.schema.PaperClaims`); nothing in a verdict is written by hand.
Aggregates over the wheels are named: every claim takes the worst wheel (max), as
tuning does. The paper's wording and how each is read:

=========================  ==============================================================
paper (Section 5)          check, per case (speed)
=========================  ==============================================================
FOSMO "convergence of the  every wheel's FOSMO force estimate settles (``settled``:
estimated force ... in     converged and every force event recovered; finite
finite time"               ``t_settle``), nothing diverged
"chattering for t in       FOSMO's chattering in ``[start, window]`` (start 0: the
[0, 2 s]"                  start-up included) is at least ``ratio_min`` times its value
                           after ``window`` (max over wheels of each); chattering = RMS
                           of the fast part of the force *error* (:func:`chattering_split`,
                           the v2 split)
SOSMO "good convergence    every wheel's SOSMO force estimate settles, none diverged
in finite time"
"the chattering            (a) at the paper's gains (its τ is not given; the presets'
phenomena is reduced"      τ = 50 ms): SOSMO's chattering (max over wheels) is below
                           FOSMO's at the same speed; (b) at matched convergence time
                           (:func:`matched_chattering`, on the two tuned fronts of the
                           pareto study, one start for both): SOSMO's front is below
                           FOSMO's at every t_settle both fronts reach
both observers "track Fx"  every wheel's ``nrmse_force`` (% of the force scale S) is
(Figs. 8, 9, 12, 13)       below ``nrmse_max`` (default ``smo.NRMSE_LIMIT``), *and* the
                           zero estimator (F̂ ≡ 0, scored with ``smo.metrics.evaluate``
                           on the same case) is not: a limit the zero estimator meets
                           cannot tell tracking from not moving, so the claim is
                           then reported as not holding; nor may the torque-only
                           estimate (Cm − T)/r (:mod:`smo.quasi_static`) meet it: a
                           limit the torques alone meet is no result either
(not a paper claim)        each observer "beats the torque-only estimate": its worst
                           wheel's ``nrmse_force`` is below that estimate's worst wheel
=========================  ==============================================================

Rows of the zero estimator have ``observer == ZERO``, the torque-only estimate's
``observer == QS``.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np

from smo import quasi_static
from smo.metrics import lowpass_sos, sample_step
from tuning.pareto import attained

if TYPE_CHECKING:
    import pandas as pd

    from .schema import PaperClaims

#: the ``observer`` of the zero estimator's rows (F_hat = 0, smo.metrics.evaluate)
ZERO = "zero"
#: how the reports name it
ZERO_LABEL = "zero estimator"
#: the ``observer`` of the torque-only estimate's rows (F_hat = (Cm - T)/r_hat,
#: :mod:`smo.quasi_static`), and how the reports name it
QS, QS_LABEL = quasi_static.NAME, quasi_static.LABEL
#: the estimates every study scores beside its presets (no gains), in this order
BASELINES = (ZERO_LABEL, QS_LABEL)

REQUIRED_COLUMNS = (
    "case",
    "observer",
    "wheel",
    "settled",
    "t_settle",
    "diverged",
    "chattering",
    "nrmse_force",
    "chatter_early",
    "chatter_late",
)


@dataclasses.dataclass(frozen=True)
class Claim:
    """One checked claim.

    Attributes
    ----------
    id : str
        Stable identifier, e.g. ``"fosmo-finite-time"``.
    case : str
        The case (speed) it was checked on.
    paper : str
        What the paper says.
    holds : bool
        The verdict.
    value, threshold : float
        The deciding number and what it was compared with (units in ``unit``).
    unit : str
    figures : dict
        The numbers behind the verdict, ``"what"`` naming the check they come from;
        :func:`studies.claims_report.detail` writes them as one line.
    """

    id: str
    case: str
    paper: str
    holds: bool
    value: float
    threshold: float
    unit: str
    figures: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def verdict(self) -> str:
        """``"holds"`` or ``"does not hold"``."""
        return "holds" if self.holds else "does not hold"


def chattering_split(
    t: np.ndarray,
    fx_hat: np.ndarray,
    fx: np.ndarray,
    window: float,
    *,
    start: float = 0.0,
    cutoff: float = 10.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Chattering of a force estimate inside ``[start, window]`` and after ``window``.

    The v2 chattering (``smo.metrics``): the force error :math:`e = \\hat F_x - F_x`
    split by the causal 2nd-order Butterworth low-pass at ``cutoff`` Hz (zero initial
    state at ``t[0]``, :func:`smo.metrics.lowpass_sos`) into :math:`\\bar e` and the fast
    part :math:`\\tilde e = e - \\bar e`, whose RMS is taken on each side of
    ``t_0 + window``:

    .. math::

        c_{early} = \\sqrt{\\overline{\\tilde e^2}}\\big|_{t_0 + s \\le t \\le t_0 + w},
        \\qquad c_{late} = \\sqrt{\\overline{\\tilde e^2}}\\big|_{t > t_0 + w}

    The default ``start = 0`` keeps the start-up in the early part (the paper's
    "for t in [0, 2 s]"): the observer's convergence transient is part of what it does
    there. The truth's own fast content cancels in :math:`e`.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Time [s], evenly spaced.
    fx_hat, fx : ndarray, shape (N, L)
        Force estimates and the true forces [N] for L lanes (e.g. the four wheels).
    window : float
        Split time after the start [s].
    start : float
        Start of the early part after ``t[0]`` [s], ``< window``.
    cutoff : float
        Cutoff of the error split [Hz].

    Returns
    -------
    early, late : ndarray, shape (L,)
        RMS [N]; NaN where a part is empty or a lane is non-finite.
    """
    from scipy.signal import sosfilt  # lazy: startup

    t = np.asarray(t, dtype=float)
    x = np.asarray(fx_hat, dtype=float)
    f = np.asarray(fx, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if f.ndim == 1:
        f = f[:, None]
    e = x - f
    finite = np.all(np.isfinite(e), axis=0)
    e0 = np.where(np.isfinite(e), e, 0.0)
    fast = e0 - sosfilt(lowpass_sos(cutoff, sample_step(t)), e0, axis=0)
    rel = t - t[0]
    early_mask = (rel >= start) & (rel <= window)
    late_mask = rel > window

    def rms(mask: np.ndarray) -> np.ndarray:
        if not mask.any():
            return np.full(e.shape[1], np.nan)
        return np.sqrt(np.mean(fast[mask] ** 2, axis=0))

    early, late = rms(early_mask), rms(late_mask)
    early[~finite] = np.nan
    late[~finite] = np.nan
    return early, late


def _worst(x: pd.Series) -> float:
    """Max over the wheels; NaN if any wheel is undefined."""
    v = x.to_numpy(dtype=float)
    return float(v.max()) if v.size and np.isfinite(v).all() else float("nan")


def _check_columns(metrics: pd.DataFrame) -> None:
    missing = [c for c in REQUIRED_COLUMNS if c not in metrics.columns]
    if missing:
        raise ValueError(f"claims need metrics columns {missing}")


def _converges(sub: pd.DataFrame, observer: str, case: str, paper: str) -> Claim:
    ok = sub["settled"].astype(bool) & ~sub["diverged"].astype(bool)
    n_ok = int(ok.sum())
    t_max = float(sub["t_settle"].where(ok).max()) if n_ok else float("nan")
    slow = ", ".join(sub.loc[~ok, "wheel"].astype(str)) or "none"
    n_div = int(sub["diverged"].astype(bool).sum())
    t_div = None
    if n_div and "t_diverged" in sub.columns and sub["t_diverged"].notna().any():
        t_div = float(sub["t_diverged"].min())
    figures = {"what": "converges", "n_ok": n_ok, "n": len(sub), "t_max": t_max}
    figures |= {"slow": slow, "n_div": n_div, "t_div": t_div}
    return Claim(
        f"{observer}-finite-time",
        case,
        paper,
        bool(n_ok == len(sub) and len(sub) > 0),
        t_max,
        float("nan"),
        "s",
        figures,
    )


def _early_chattering(fo: pd.DataFrame, case: str, th: PaperClaims) -> Claim:
    early = _worst(fo["chatter_early"])
    late = _worst(fo["chatter_late"])
    ratio = early / late if late > 0 else float("inf") if early > 0 else float("nan")
    figures = {"what": "early-chattering", "early": early, "late": late, "ratio": ratio}
    figures |= {"start": th.chattering_start, "window": th.chattering_window}
    figures |= {"ratio_min": th.chattering_ratio_min}
    return Claim(
        "fosmo-early-chattering",
        case,
        f"FOSMO chatters for t in [{th.chattering_start:g}, {th.chattering_window:g} s]",
        bool(np.isfinite(ratio) and ratio >= th.chattering_ratio_min),
        ratio,
        th.chattering_ratio_min,
        "×",
        figures,
    )


def _tau_text(so: pd.DataFrame) -> str:
    if "tau" not in so.columns or not so["tau"].notna().any():
        return "the presets' τ"
    return f"τ = {float(so['tau'].abs().max()) * 1e3:.3g} ms"


def _less_chattering(fo: pd.DataFrame, so: pd.DataFrame, case: str) -> Claim:
    c_fo = _worst(fo["chattering"])
    c_so = _worst(so["chattering"])
    ratio = c_so / c_fo if c_fo > 0 else float("nan")
    return Claim(
        "sosmo-less-chattering",
        case,
        "SOSMO reduces the chattering of FOSMO, at the paper's gains (SOSMO "
        f"{_tau_text(so)}: the paper gives no τ)",
        bool(np.isfinite(ratio) and ratio < 1.0),
        ratio,
        1.0,
        "×",
        {
            "what": "less-chattering",
            "c_so": c_so,
            "c_fo": c_fo,
            "ratio": ratio,
            "so_diverged": bool(so["diverged"].astype(bool).any()),
            "fo_diverged": bool(fo["diverged"].astype(bool).any()),
        },
    )


def _tracks(
    sub: pd.DataFrame,
    zero: pd.DataFrame | None,
    observer: str,
    case: str,
    th: PaperClaims,
    qs: pd.DataFrame | None = None,
) -> Claim:
    nr = sub["nrmse_force"].astype(float)
    worst = float(nr.max()) if nr.notna().all() else float("nan")
    w_worst = str(sub.loc[nr.idxmax(), "wheel"]) if nr.notna().any() else "—"
    z = _worst(zero["nrmse_force"]) if zero is not None and len(zero) else float("nan")
    q = _worst(qs["nrmse_force"]) if qs is not None and len(qs) else float("nan")
    passes = bool(np.isfinite(worst) and worst < th.nrmse_max)
    zero_passes = bool(np.isfinite(z) and z < th.nrmse_max)
    qs_passes = bool(np.isfinite(q) and q < th.nrmse_max)
    figures = {"what": "tracks", "worst": worst, "wheel": w_worst, "mean": float(nr.mean())}
    figures |= {"nrmse_max": th.nrmse_max, "zero": z, "zero_passes": zero_passes}
    figures |= {"has_zero": zero is not None and len(zero) > 0}
    figures |= {"qs": q, "qs_passes": qs_passes}
    return Claim(
        f"{observer}-tracks-fx",
        case,
        f"{observer.upper()} tracks Fx",
        passes and zero is not None and len(zero) > 0 and not zero_passes and not qs_passes,
        worst,
        th.nrmse_max,
        "%",
        figures,
    )


def _beats_torque_only(sub: pd.DataFrame, qs: pd.DataFrame, observer: str, case: str) -> Claim:
    """The observer earns its place on the case: its worst wheel's ``nrmse_force`` is
    below the torque-only estimate's worst wheel (``value``: the ratio)."""
    o, q = _worst(sub["nrmse_force"]), _worst(qs["nrmse_force"])
    ratio = o / q if np.isfinite(o) and q > 0 else float("inf")
    return Claim(
        f"{observer}-beats-torque-only",
        case,
        f"{observer.upper()} estimates Fx better than the torques alone (not a paper claim: "
        f"the {QS_LABEL} (Cm − T)/r, the estimate to beat)",
        bool(ratio < 1.0),
        ratio,
        1.0,
        "×",
        {"what": "beats-torque-only", "observer": o, "qs": q, "ratio": ratio},
    )


def evaluate(metrics: pd.DataFrame, th: PaperClaims) -> list[Claim]:
    """Check every claim on every case.

    Parameters
    ----------
    metrics : pandas.DataFrame
        One row per case × observer × wheel with :data:`REQUIRED_COLUMNS`; ``observer``
        is ``"fosmo"``, ``"sosmo"``, :data:`ZERO` (the zero estimator, the reference of
        "tracks Fx") or :data:`QS` (the torque-only estimate: a "tracks Fx" it also
        meets is no result, and each observer is checked against it).
    th : PaperClaims
        The thresholds (chattering window and ratio, NRMSE limit).

    Returns
    -------
    list of Claim
        Per case: FOSMO finite time, FOSMO early chattering, SOSMO finite time, SOSMO
        chatters less (at the paper's gains), and for each observer Fx tracking and,
        with :data:`QS` rows, whether it beats the torque-only estimate.
    """
    _check_columns(metrics)
    out: list[Claim] = []
    for case, cdf in metrics.groupby("case", sort=False):
        case = str(case)
        fo = cdf[cdf["observer"] == "fosmo"]
        so = cdf[cdf["observer"] == "sosmo"]
        zero = cdf[cdf["observer"] == ZERO]
        qs = cdf[cdf["observer"] == QS]
        if len(fo):
            out.append(
                _converges(fo, "fosmo", case, "FOSMO's force estimate converges in finite time")
            )
            out.append(_early_chattering(fo, case, th))
        if len(so):
            out.append(
                _converges(so, "sosmo", case, "SOSMO's force estimate converges in finite time")
            )
        if len(fo) and len(so):
            out.append(_less_chattering(fo, so, case))
        for obs, sub in (("fosmo", fo), ("sosmo", so)):
            if len(sub):
                out.append(_tracks(sub, zero, obs, case, th, qs))
                if len(qs):
                    out.append(_beats_torque_only(sub, qs, obs, case))
    return out


def matched_chattering(
    fronts: dict[str, pd.DataFrame], case: str = "tuned fronts", *, init: str = ""
) -> Claim:
    """The claim "SOSMO reduces the chattering of FOSMO" at matched convergence time.

    Each front's attainment curve :math:`c_F(t)` (the least chattering among its points
    with ``t_settle <= t``, :func:`tuning.pareto.attained`) is evaluated at every
    ``t_settle`` of either front inside the range both reach, :math:`[\\max(t_{F,0},
    t_{S,0}), \\min(t_{F,end}, t_{S,end})]`. The claim holds when SOSMO's curve is below
    FOSMO's at every such time; ``value`` is the largest ratio SOSMO/FOSMO there.

    Parameters
    ----------
    fronts : ``{"fosmo": front, "sosmo": front}`` with ``t_settle`` and ``chattering``
        (objectives of the same definition, from the same start).
    case : str -- what the fronts were tuned on (for the report).
    init : str -- the start both ran from (for the report).
    """

    paper = "SOSMO reduces the chattering of FOSMO, at matched convergence time (tuned fronts"
    paper += f", init {init})" if init else ")"
    fo, so = fronts.get("fosmo"), fronts.get("sosmo")
    if fo is None or so is None or not len(fo) or not len(so):
        return Claim(
            "sosmo-less-chattering-matched",
            case,
            paper,
            False,
            float("nan"),
            1.0,
            "×",
            {"what": "matched", "empty": True},
        )
    tf, ts = fo["t_settle"].to_numpy(float), so["t_settle"].to_numpy(float)
    lo, hi = max(tf.min(), ts.min()), min(tf.max(), ts.max())
    t = np.unique(np.concatenate([tf, ts]))
    t = t[(t >= lo) & (t <= hi)]
    if not t.size:
        return Claim(
            "sosmo-less-chattering-matched",
            case,
            paper,
            False,
            float("nan"),
            1.0,
            "×",
            {"what": "matched", "overlap": False, "fo": (tf.min(), tf.max())}
            | {"so": (ts.min(), ts.max())},
        )
    cf, cs = attained(fo, t), attained(so, t)
    ratio = cs / cf
    below = int(np.sum(ratio < 1.0))
    worst = float(np.max(ratio))
    k = int(np.argmax(ratio))
    return Claim(
        "sosmo-less-chattering-matched",
        case,
        paper,
        bool(below == t.size),
        worst,
        1.0,
        "×",
        {
            "what": "matched",
            "n": t.size,
            "range": (lo, hi),
            "below": below,
            "ratio": (float(np.min(ratio)), worst, float(np.median(ratio))),
            "at": (t[k], cs[k], cf[k]),
        },
    )


def adaptive_claims(
    fronts: dict[str, pd.DataFrame],
    case: str = "tuned fronts",
    *,
    init: str = "",
    scheme: str = "euler",
) -> list[Claim]:
    """Issue 21's two claims on the fronts of one ``scheme`` (``{"fosmo", "sosmo",
    "sosmo-adaptive"}`` keys; an estimator absent was not tuned):

    * "adaptive SOSMO is feasible where fixed SOSMO is not": holds when the adaptive
      front has a point and the fixed one has none (``value``: the adaptive front's size);
    * "SOSMO (adaptive) chatters less than FOSMO at matched t_settle":
      :func:`matched_chattering` with the adaptive front in SOSMO's place.

    Under a scheme other than Euler the ids end in ``-SCHEME`` and the wording names it.
    Empty without an adaptive front key.
    """
    if "sosmo-adaptive" not in fronts:
        return []
    tail = "" if scheme == "euler" else f"-{scheme}"
    where = "tuned fronts" + ("" if scheme == "euler" else f", {scheme} scheme")
    ad, so = fronts["sosmo-adaptive"], fronts.get("sosmo")
    n_ad, n_so = len(ad), (len(so) if so is not None else 0)
    feasible = Claim(
        "adaptive-feasible" + tail,
        case,
        f"adaptive SOSMO is feasible where fixed SOSMO is not ({where}"
        + (f", init {init})" if init else ")"),
        bool(n_ad > 0 and n_so == 0),
        float(n_ad),
        1.0,
        "points",
        {"what": "adaptive-feasible", "n_ad": n_ad, "n_so": n_so, "so_tuned": so is not None},
    )
    m = matched_chattering({"fosmo": fronts.get("fosmo"), "sosmo": ad}, case, init=init)
    paper = m.paper.replace("SOSMO reduces", "SOSMO (adaptive) reduces", 1)
    matched = dataclasses.replace(
        m,
        id="adaptive-less-chattering-matched" + tail,
        paper=paper.replace("(tuned fronts", f"({where}", 1),
        figures=m.figures | {"adaptive": True},
    )
    return [feasible, matched]


def no_result(claim: Claim, why: str) -> Claim:
    """``claim`` reported as no result: it does not hold, and its detail says ``why``
    (e.g. the torque-only estimate is feasible on the same cases: a claim it also meets
    tells nothing about the observers)."""
    return dataclasses.replace(claim, holds=False, figures={**claim.figures, "no_result": why})
