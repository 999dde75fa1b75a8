"""What :func:`smo.observe` returns: :class:`Result`, its metric and event frames and the
wheel aggregates (:data:`AGGREGATES`)."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pandas loads on first use
    import pandas as pd  # lazy: pandas

from models.errors import InputError
from models.trajectory import WHEELS, Trajectory

from .gains import Gains

__all__ = ["AGGREGATES", "Result"]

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
        With an adapted gain also ``gain`` ``(N, len(record), 4)``: the adapted ``alpha``
        [rad^0.5/s] (``sosmo-adaptive``) or ``lambda1`` [rad/s] (``fosmo-adaptive``);
        the fixed-gain observers have no ``gain`` key (their gains are :attr:`gains`).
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
        """The observer kind (``"fosmo"``, ``"sosmo"``, ...: :data:`smo.registry.KINDS`)."""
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
        import pandas as pd  # lazy: pandas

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


def _events_frame(
    t_ev: np.ndarray, t_rec: np.ndarray, recd: np.ndarray, gains: Gains
) -> pd.DataFrame:
    """Rows of :attr:`Result.events` from the event times ``(n_ev,)`` and the
    recoveries ``(n_ev, 4, B)``."""
    import pandas as pd  # lazy: pandas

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
    import pandas as pd  # lazy: pandas

    df = gains.lane_frame()
    cols = {"setting": df["setting"], "wheel": df["wheel"]}
    cols["observer"] = gains.kind
    frame = pd.DataFrame(cols)
    for k, v in lanes.items():
        frame[k] = v.reshape(-1)
    for f in gains.fields:
        frame[f] = df[f].to_numpy()
    return frame
