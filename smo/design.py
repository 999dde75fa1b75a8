"""Gain sets that meet the paper's conditions (:mod:`smo.conditions`), and Levant's rule.

:func:`derive_sosmo` and :func:`derive_fosmo` take the bounds a trajectory puts on the
signals (:func:`smo.conditions.bounds`) and return gains that meet every condition of
:func:`smo.conditions.check_sosmo` / :func:`smo.conditions.check_fosmo` with a margin;
:func:`levant` is the textbook differentiator rule.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from models.errors import InputError
from models.validate import check_number, check_positive

from .conditions import Bounds, alpha_min
from .gains import FOSMOGains, SOSMOGains

__all__ = ["derive_fosmo", "derive_sosmo", "levant"]


def derive_sosmo(
    b: Bounds, *, margin: float = 1.2, p: float = 0.5, tau: float = 0.05
) -> SOSMOGains:
    """A SOSMO gain set meeting every condition of :func:`check_sosmo`, per wheel.

    .. math::

        \\beta = m\\,\\max(\\Phi^+, \\max|\\Phi|), \\qquad
        \\alpha = m \\sqrt{\\frac{2}{\\beta - \\Phi^+}} \\frac{(\\beta + \\Phi^+)(1+p)}{1-p}

    (the :math:`\\Phi^+` form of (28) is the stricter one, since :math:`\\Phi^+ \\ge
    f_{max}` and the bound grows with the constant).

    Parameters
    ----------
    b : Bounds
    margin : float
        Safety factor ``m > 1`` on each bound.
    p : float
        The constant of (28).
    tau : float
        Low-pass time constant [s] of the force estimate (not part of the conditions).

    Returns
    -------
    SOSMOGains
        Shape ``(1, 4)``.
    """
    check_number("derive_sosmo", "margin", margin, lo=1.0, lo_open=True)
    beta = margin * np.maximum(b.phi_plus, b.phi_max)
    alpha = margin * alpha_min(beta, b.phi_plus, p)
    return SOSMOGains(alpha=alpha[None, :], beta=beta[None, :], tau=tau)


def derive_fosmo(
    b: Bounds,
    *,
    margin: float = 1.2,
    zeta: float = 1.0,
    n_floor: float = 1.0,
    x2_floor: float = 1.0,
) -> FOSMOGains:
    """A FOSMO gain set meeting (13) and (19)–(20), with λ3 from the damping rule.

    .. math::

        \\lambda_1 = m \\max(|\\tilde x_2|, x_{2,floor}), \\quad
        \\lambda_2 = m \\max(N_{max}, n_{floor}) X_{max} \\lambda_1, \\quad
        \\lambda_3 = \\frac{\\lambda_1 (\\lambda_2/\\lambda_1)^2}{4\\zeta^2 U}

    λ3 follows the damping rule (docs/physics.md, "FOSMO"), not the paper's :math:`\\Lambda_3 =
    U^T\\Lambda_1`, so the ``"lambda3-rule"`` row of :func:`check_fosmo` does not hold
    for it — by design; the ``"force-loop"`` row does.

    Parameters
    ----------
    b : Bounds
    margin : float
        Safety factor ``m > 1``.
    zeta : float
        Damping ratio of the averaged force loop.
    n_floor : float
        Lower bound [rad/s²] used for :math:`N_{max}`, which is 0 for an exact model
        (then (19)–(20) would allow λ2 → 0); 1 rad/s² is ~1 N m of unmodelled torque on
        a 0.9 kg m² wheel.
    x2_floor : float
        Lower bound [rad/s] used for :math:`|\\tilde x_2|`, which is 0 when the observer
        starts at the true speed; the sliding mode must also absorb later velocity
        errors.

    Returns
    -------
    FOSMOGains
        Shape ``(1, 4)``.
    """
    check_number("derive_fosmo", "margin", margin, lo=1.0, lo_open=True)
    check_positive("derive_fosmo", "zeta", zeta)
    check_positive("derive_fosmo", "n_floor", n_floor, unit="1/s")
    check_positive("derive_fosmo", "x2_floor", x2_floor, unit="rad/s")
    l1 = margin * np.maximum(b.x2_tilde_max, x2_floor)
    l2 = margin * np.maximum(b.N_max, n_floor) * b.X_max * l1
    return FOSMOGains.from_damping(l1[None, :], l2[None, :], zeta, b.U)


def levant(L: Any, *, tau: Any = 0.05) -> SOSMOGains:
    """Levant's differentiator rule: :math:`\\alpha = 1.5\\sqrt{L}`, :math:`\\beta = 1.1 L`.

    Parameters
    ----------
    L : float or array_like, shape ([B or 1] x [4 or 1])
        Bound [rad/s²] on the second derivative of the measured angle's unknown part
        (here the perturbation :math:`|\\Phi|`, see :class:`Bounds`), > 0.
    tau : float or array_like, shape ([B or 1] x [4 or 1])
        Low-pass time constant [s] of the force estimate.

    Returns
    -------
    SOSMOGains
    """
    L = np.asarray(L, dtype=float)
    if not np.all(np.isfinite(L)) or np.any(L <= 0):
        raise InputError(f"levant: L must be finite and > 0, got {L.tolist()}")
    return SOSMOGains(alpha=1.5 * np.sqrt(L), beta=1.1 * L, tau=tau)
