"""What a study's fronts trade, per driving regime.

- ``driving`` (chicanes, stops, launches, drive cycles): convergence time against
  chattering, both of metrics v3 (``smo.metrics``): ``t_settle`` (start-up and recovery
  after each force event) and ``chattering`` (the error's fast part on the samples
  where the truth is quiet). Feasible: ``nrmse_force`` under the limit, every lane
  settled, none diverged.
- ``slip`` (ABS and traction control cycling the slip at 4-12 Hz): neither is defined
  there. The truth is hardly ever quiet (on an ABS stop under 0.3 s of the run is, so
  ``chattering`` is undefined: fewer than 1 s of quiet samples), and the force events
  come faster than any estimate holds the band for ``hold``, so ``t_settle`` is the
  whole event interval for every estimator, the torque-only one included. What an ABS
  unit needs of a force estimate there is its accuracy through the cycle and how much
  fast error it injects: the fronts trade ``nrmse_force`` (the whole error from
  ``t_conv`` on, % of the force scale; the figure "beats the torque-only estimate" is
  judged by) against ``fast_rms`` (the RMS of the error's fast part ``e - LP(e)``,
  ``1 - H`` of the 10 Hz Butterworth, from ``t_conv`` on [N]: the cycle content the
  estimate misses plus the ripple it adds). Feasible: none diverged and ``nrmse_force``
  under the study's limit; "settled" is no constraint (it cannot hold under cycling).
"""

from __future__ import annotations

import dataclasses

from models.validate import check_choice

__all__ = ["Regime", "REGIMES", "DEFAULT_REGIME", "NOTE_KEYS", "regime"]


@dataclasses.dataclass(frozen=True)
class Regime:
    """One regime's objectives (both minimised, in the order told to Optuna) and
    whether every lane must settle (the ``settled`` constraint)."""

    name: str
    objectives: tuple[str, str]
    require_convergence: bool
    units: tuple[str, str]
    #: names of the exported picks that minimise the first and the second objective
    #: (the third is always ``knee``)
    picks: tuple[str, str]

    def label(self, i: int) -> str:
        """``"t_settle [s]"``: objective ``i`` with its unit."""
        return f"{self.objectives[i]} [{self.units[i]}]"


REGIMES: dict[str, Regime] = {
    "driving": Regime(
        "driving", ("t_settle", "chattering"), True, ("s", "N"), ("fastest", "smoothest")
    ),
    "slip": Regime(
        "slip", ("nrmse_force", "fast_rms"), False, ("%", "N"), ("accurate", "smoothest")
    ),
}
DEFAULT_REGIME = "driving"
#: the preset note that records each metric's figure of a pick (max over wheels, cases)
NOTE_KEYS: dict[str, str] = {
    "t_settle": "t_settle_max_s",
    "chattering": "chattering_max_N",
    "nrmse_force": "nrmse_force_max_pct",
    "fast_rms": "fast_rms_max_N",
}


def regime(name: str | None) -> Regime:
    """The :class:`Regime` named ``name`` (None: :data:`DEFAULT_REGIME`)."""
    name = DEFAULT_REGIME if name is None else name
    check_choice("", "regime", name, tuple(REGIMES))
    return REGIMES[name]
