r"""Magic Formula tire forces with slip relaxation, and road surfaces as data.

The ground-truth car (``models/vehicle.py``) applies the forces of this module at each
wheel's contact point; MuJoCo's own contact carries only the normal load ``fz``.

Conventions (wheel frame: x along the wheel heading, y to the left, z up)
-------------------------------------------------------------------------
``vx, vy``
    Velocity of the wheel's contact point (the wheel-centre velocity projected on the
    road plane) in the wheel frame [m/s].
``omega, radius``
    Wheel spin rate [rad/s] (positive rolling forward) and effective rolling radius [m];
    ``u = omega * radius - vx`` is the longitudinal slip velocity [m/s].
``kappa``
    Longitudinal slip ratio, steady state ``kappa = (omega r - vx) / |vx|``: positive when
    driving (the tread moves backwards faster than the road), ``-1`` for a locked wheel
    rolling forward. The model carries a relaxed ``kappa`` (below), never divides by vx.
``alpha``
    Slip angle [rad], steady state ``alpha = -atan(vy / |vx|) ~ -vy / |vx|``: positive when
    the contact point slides to the right (``vy < 0``).
``fx``
    Longitudinal force on the wheel from the road [N], ``fx > 0`` propels the car forward
    (along the wheel heading); it has the sign of ``kappa``. In the spin dynamics it
    appears as ``J omega' = Cm - T - r fx - ...`` (docs/physics.md, "The wheel model").
``fy``
    Lateral force on the wheel from the road [N], positive to the left; it has the sign
    of ``alpha``, i.e. it pushes the contact point against its lateral velocity ``vy``.

Pure force law (Pacejka, *Tire and Vehicle Dynamics*, 3rd ed., 2012, sec. 4.3)
-----------------------------------------------------------------------------
.. math::

    F = D\,\mu\,F_z \sin\!\big(C \arctan(B s - E (B s - \arctan B s))\big)

with ``s = kappa`` for ``fx`` and ``s = alpha`` [rad] for ``fy``. ``D`` is a peak factor
(1 nominal), so the peak is ``D mu fz`` and the slope at the origin (slip stiffness) is
``B C D mu fz``. The road changes only ``mu`` (the similarity idea of Pacejka ch. 4):
the peak slip stays put and the slip stiffness scales with ``mu``, the usual trend from
dry asphalt to snow and ice.

Combined slip
-------------
``"ellipse"`` (default): normalised slips ``sx = kappa / kappa_peak``,
``sy = alpha / alpha_peak``, ``rho = hypot(sx, sy)``, and

.. math::

    F_x = F_{x0}(\rho\,\kappa_{pk})\,s_x / \rho, \qquad
    F_y = F_{y0}(\rho\,\alpha_{pk})\,s_y / \rho,

so ``(fx / (Dx mu fz))^2 + (fy / (Dy mu fz))^2 <= 1`` always (friction ellipse), and each
force shrinks as the other slip grows.

``"mf-weighting"``: the MF-5.2 combined-slip weighting functions (Pacejka sec. 4.3,
with the shifts and camber terms left out), ``fx = G_xa(kappa, alpha) fx0(kappa)``,
``fy = G_yk(kappa, alpha) fy0(alpha)`` with
``G_xa = cos(C_xa atan(B_xa alpha))``, ``B_xa = r_Bx1 cos(atan(r_Bx2 kappa))`` and
``G_yk = cos(C_yk atan(B_yk kappa))``, ``B_yk = r_By1 cos(atan(r_By2 alpha))``. This is
the measured-tire form; it can exceed the ellipse by a few per cent near the peak.

Transient slip (first-order relaxation, Pacejka ch. 7)
------------------------------------------------------
.. math::

    \sigma_x \dot\kappa + |v_x| \kappa = \omega r - v_x, \qquad
    \sigma_y \dot\alpha + |v_x| \alpha = -v_y

discretised semi-implicitly (unconditionally stable for every ``dt`` and ``vx``):
``kappa <- (kappa + dt/sigma_x (omega r - vx)) / (1 + dt |vx| / sigma_x)``. At standstill
``sigma_x kappa`` is the tread deflection, so a wheel at rest holds a static force like a
spring of stiffness ``B C D mu fz / sigma_x`` instead of dividing by zero. That spring and
the wheel inertia form a lightly damped mode (about 30 Hz for this car; the relaxation
term damps it only in proportion to ``|vx|``), so below ``v_low`` the model adds an
artificial low-speed damping of the kind MF-Tyre uses (its ``k_Vlow`` parameter):

.. math::

    \kappa_{eff} = \kappa + w\,d_x\,(\omega r - v_x), \quad
    \alpha_{eff} = \alpha - w\,d_y\,v_y, \quad
    w = \tfrac12 (1 + \cos(\pi |v_x| / v_{low})) \text{ for } |v_x| < v_{low}, \text{ else } 0,

which is a damper of ``d_x B C D mu fz`` [N s/m] on the slip velocity. The defaults make
the standstill wheel mode about critically damped for a ~0.9 kg m^2 wheel at ~3 kN
(``tests/test_tire.py`` checks a wheel at rest settles without oscillating).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import InputError
from .validate import check_choice, check_number, check_positive

ArrayLike = np.ndarray | float

COMBINED_METHODS = ("ellipse", "mf-weighting")


@dataclass(frozen=True)
class MagicFormula:
    """Coefficients of one direction of the Magic Formula (module docstring).

    Parameters
    ----------
    B : float
        Stiffness factor [1/unit slip], > 0.
    C : float
        Shape factor, ``0 < C < 2``; the curve has a peak only for ``C > 1``.
    D : float
        Peak factor [-], 1 nominal: the peak force is ``D mu fz``.
    E : float
        Curvature factor, ``E <= 1`` (keeps the curve's argument monotone).
    """

    B: float
    C: float
    D: float
    E: float

    def __post_init__(self) -> None:
        check_positive("MagicFormula", "B", self.B)
        check_number("MagicFormula", "C", self.C, lo=0.0, hi=2.0, lo_open=True, hi_open=True)
        check_positive("MagicFormula", "D", self.D)
        check_number("MagicFormula", "E", self.E, hi=1.0)

    @property
    def stiffness(self) -> float:
        """Normalised slip stiffness ``B C D`` (slope at zero slip per unit ``mu fz``)."""
        return self.B * self.C * self.D

    @functools.lru_cache(maxsize=256)  # frozen, hashable: bisect once per curve
    def peak_slip(self) -> float:
        r"""Slip ``s > 0`` at which the curve peaks (``inf`` if ``C <= 1``: no peak).

        Solves :math:`B s - E (B s - \arctan B s) = \tan(\pi / (2 C))` by bisection on
        ``x = B s``; the left side is strictly increasing for ``E <= 1``.
        """
        if self.C <= 1:
            return math.inf
        target = math.tan(math.pi / (2 * self.C))
        E = self.E

        def g(x: float) -> float:
            return x - E * (x - math.atan(x))

        hi = 1.0
        while g(hi) < target:
            hi *= 2.0
            if hi > 1e12:  # E = 1 and target >= pi/2: argument never reaches it
                return math.inf
        lo = 0.0
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if g(mid) < target:
                lo = mid
            else:
                hi = mid
            if hi - lo <= 1e-15 * hi:
                break
        return 0.5 * (lo + hi) / self.B


@dataclass(frozen=True)
class CombinedWeights:
    """MF-5.2 combined-slip weighting coefficients (``combined="mf-weighting"``).

    Defaults are rounded values typical of MF-5.2 passenger-car tire files (the order of
    Pacejka's example car tire; not fitted to the 185/70R14 here): ``r_Bx1 = 13``,
    ``r_Bx2 = 9.7``, ``r_Cx1 = 1``, ``r_By1 = 10.6``, ``r_By2 = 7.8``, ``r_Cy1 = 1``.
    ``r_Cx1, r_Cy1`` must be in ``(0, 1]`` so each weight falls monotonically from 1 as
    the other slip grows.
    """

    rbx1: float = 13.0
    rbx2: float = 9.7
    rcx1: float = 1.0
    rby1: float = 10.6
    rby2: float = 7.8
    rcy1: float = 1.0

    def __post_init__(self) -> None:
        for name in ("rbx1", "rbx2", "rby1", "rby2"):
            check_number("CombinedWeights", name, getattr(self, name), lo=0.0)
        for name in ("rcx1", "rcy1"):
            check_number("CombinedWeights", name, getattr(self, name), lo=0.0, hi=1.0, lo_open=True)


@dataclass(frozen=True)
class TireParams:
    """A tire: Magic Formula coefficients, relaxation, low-speed and rolling terms.

    The defaults are a representative 185/70R14 passenger tire at about 3 kN, not a fit
    to one measured tire: longitudinal stiffness ``B C D = 21.5`` per unit slip and ``mu
    fz`` (about 64 kN at 3 kN) with the peak at 10.8 % slip; cornering stiffness ``15.4``
    per rad and ``mu fz`` (about 46 kN/rad = 0.8 kN/deg at 3 kN) with the peak at 8.0 deg,
    the usual magnitudes for this size (Pacejka 3rd ed. ch. 1 and 4; Gillespie,
    *Fundamentals of Vehicle Dynamics*, ch. 10). Relaxation lengths follow
    ``sigma = C_F / c_carcass`` with carcass stiffnesses of a few 100 kN/m: 0.15 m and
    0.35 m, of the order of the contact length and of half the tire radius (Pacejka
    ch. 7).

    Parameters
    ----------
    longitudinal, lateral : MagicFormula
        Pure-slip curves in ``kappa`` [-] and ``alpha`` [rad].
    relaxation_length_x, relaxation_length_y : float
        ``sigma_x``, ``sigma_y`` [m], > 0.
    v_low : float
        Speed [m/s] below which the low-speed damping fades in, > 0.
    low_speed_damping_x, low_speed_damping_y : float
        ``d_x``, ``d_y`` [s/m], >= 0, slip added per m/s of slip velocity at standstill.
    combined : str
        ``"ellipse"`` or ``"mf-weighting"`` (module docstring).
    weights : CombinedWeights
        Used by ``"mf-weighting"`` only.
    rolling_resistance : float
        ``f_rr`` [-], >= 0: rolling-resistance moment ``f_rr fz r`` against the spin
        (:func:`rolling_resistance_moment`; 0.010-0.015 on asphalt, Gillespie ch. 4).
    rolling_radius : float
        Effective rolling radius [m] used by :func:`rolling_resistance_moment` when no
        radius is given (0.29 m for 185/70R14).
    """

    longitudinal: MagicFormula = MagicFormula(B=13.0, C=1.65, D=1.0, E=0.0)
    lateral: MagicFormula = MagicFormula(B=11.0, C=1.4, D=1.0, E=-1.0)
    relaxation_length_x: float = 0.15
    relaxation_length_y: float = 0.35
    v_low: float = 2.0
    low_speed_damping_x: float = 0.06
    low_speed_damping_y: float = 0.25
    combined: str = "ellipse"
    weights: CombinedWeights = CombinedWeights()
    rolling_resistance: float = 0.012
    rolling_radius: float = 0.29

    def __post_init__(self) -> None:
        for name, unit in (
            ("relaxation_length_x", "m"),
            ("relaxation_length_y", "m"),
            ("v_low", "m/s"),
            ("rolling_radius", "m"),
        ):
            check_positive("TireParams", name, getattr(self, name), unit=unit)
        for name, unit in (
            ("low_speed_damping_x", "s/m"),
            ("low_speed_damping_y", "s/m"),
            ("rolling_resistance", ""),
        ):
            check_number("TireParams", name, getattr(self, name), lo=0.0, unit=unit)
        check_choice("TireParams", "combined", self.combined, COMBINED_METHODS)
        if self.combined == "ellipse":
            for name in ("longitudinal", "lateral"):
                if not math.isfinite(getattr(self, name).peak_slip()):
                    raise InputError(
                        f"TireParams.{name}.C must be > 1 (a curve with a peak) for "
                        f"combined='ellipse', got {getattr(self, name).C!r}"
                    )

    def replace(self, **changes: Any) -> TireParams:
        """A copy with some fields replaced."""
        return dataclasses.replace(self, **changes)


# -- road surfaces ---------------------------------------------------------------------


@dataclass(frozen=True)
class Surface:
    """A road surface: friction coefficient ``mu`` scaling the tire's peak force.

    Parameters
    ----------
    name : str
        Registry key.
    mu : float
        Peak friction coefficient [-], > 0 (multiplies ``D fz``).
    description : str
        What the surface is.
    """

    name: str
    mu: float
    description: str = ""

    def __post_init__(self) -> None:
        check_positive(f"Surface({self.name!r})", "mu", self.mu)


#: Typical peak friction of a passenger tire; the commonly quoted per-surface Magic
#: Formula sets attributed to Pacejka have D = 1.0 / 0.82 / 0.3 / 0.1 for dry / wet
#: tarmac / snow / ice; wet asphalt is usually quoted between 0.5 and 0.8, 0.7 here.
SURFACES: dict[str, Surface] = {
    s.name: s
    for s in (
        Surface("dry", 1.0, "dry asphalt"),
        Surface("wet", 0.7, "wet asphalt, ~1 mm water film"),
        Surface("snow", 0.3, "packed snow"),
        Surface("ice", 0.1, "smooth ice near 0 degC"),
    )
}


def surface(name: str) -> Surface:
    """The surface called ``name``; an unknown name raises ``InputError`` listing them."""
    try:
        return SURFACES[name]
    except (KeyError, TypeError):
        raise InputError(f"unknown road surface {name!r}; valid: {', '.join(SURFACES)}") from None


# -- pure vectorised force laws ---------------------------------------------------------


def magic_formula(slip: ArrayLike, fz: ArrayLike, mu: ArrayLike, mf: MagicFormula) -> np.ndarray:
    r"""Pure-slip Magic Formula force, broadcast over any shapes.

    .. math:: F = D \mu F_z \sin(C \arctan(B s - E (B s - \arctan B s)))

    Parameters
    ----------
    slip : array_like
        ``kappa`` [-] or ``alpha`` [rad], any shape.
    fz : array_like
        Normal load [N]; negative values are treated as 0 (no contact, no force).
    mu : array_like
        Road friction coefficient [-].
    mf : MagicFormula
        The curve.

    Returns
    -------
    ndarray
        Force [N], shape ``broadcast(slip, fz, mu)``; odd in ``slip``.
    """
    x = mf.B * np.asarray(slip, dtype=float)
    arg = x - mf.E * (x - np.arctan(x))
    return (mf.D * np.asarray(mu) * np.maximum(fz, 0.0)) * np.sin(mf.C * np.arctan(arg))


def slip_for_force(
    fx: ArrayLike, fz: ArrayLike, mu: ArrayLike, mf: MagicFormula, *, share: float = 0.9
) -> np.ndarray:
    r"""Slip on the rising branch of the Magic Formula that gives the force ``fx``.

    Inverts :func:`magic_formula`: with :math:`y = F_x / (D \mu F_z)` clipped to
    ``[-share y_max, share y_max]`` (below the peak; ``y_max = 1``, or the supremum
    ``sin(C pi / 2)`` of a curve without a peak, ``C <= 1``),

    .. math:: B\kappa - E\,(B\kappa - \arctan B\kappa) = \tan(\arcsin(|y|) / C),

    whose left side is strictly increasing in ``B kappa`` for ``E <= 1``; solved by
    bisection on ``[0, B min(kappa_peak, 1)]`` (60 halvings: exact to rounding).

    Parameters
    ----------
    fx, fz, mu : array_like
        Wanted force [N], normal load [N] (> 0) and friction [-], broadcast together.
    mf : MagicFormula
        The curve.
    share : float
        Largest share of the peak force asked for.

    Returns
    -------
    ndarray
        ``kappa`` [-], shape ``broadcast(fx, fz, mu)``, with the sign of ``fx``;
        ``|kappa| <= kappa_peak``.
    """
    y_max = share * (1.0 if mf.C > 1 else math.sin(0.5 * math.pi * mf.C))  # C <= 1: no peak
    y = np.clip(np.asarray(fx) / (mf.D * np.asarray(mu) * np.asarray(fz)), -y_max, y_max)
    target = np.tan(np.arcsin(np.abs(y)) / mf.C)
    hi = mf.B * min(mf.peak_slip(), 1.0)
    lo_x, hi_x = np.zeros_like(target), np.full_like(target, hi)
    for _ in range(60):
        x = 0.5 * (lo_x + hi_x)
        below = x - mf.E * (x - np.arctan(x)) < target
        lo_x, hi_x = np.where(below, x, lo_x), np.where(below, hi_x, x)
    return np.sign(y) * 0.5 * (lo_x + hi_x) / mf.B


def combined_forces(
    kappa: ArrayLike, alpha: ArrayLike, fz: ArrayLike, mu: ArrayLike, params: TireParams
) -> tuple[np.ndarray, np.ndarray]:
    """Combined-slip forces ``(fx, fy)`` [N] (module docstring, "Combined slip").

    Parameters
    ----------
    kappa, alpha : array_like
        Slip ratio [-] and slip angle [rad], broadcastable, e.g. ``(nsim, 4)``.
    fz, mu : array_like
        Normal load [N] and road friction [-], broadcastable to the same shape.
    params : TireParams
        ``params.combined`` selects ``"ellipse"`` or ``"mf-weighting"``.

    Returns
    -------
    fx, fy : ndarray
        Wheel-frame forces, shape ``broadcast(kappa, alpha, fz, mu)``.
    """
    kappa = np.asarray(kappa, dtype=float)
    alpha = np.asarray(alpha, dtype=float)
    mfx, mfy = params.longitudinal, params.lateral
    if params.combined == "ellipse":
        kp, ap = mfx.peak_slip(), mfy.peak_slip()
        sx, sy = kappa / kp, alpha / ap
        rho = np.maximum(np.hypot(sx, sy), 1e-12)
        fx = magic_formula(rho * kp, fz, mu, mfx) * (sx / rho)
        fy = magic_formula(rho * ap, fz, mu, mfy) * (sy / rho)
        return np.broadcast_arrays(fx, fy)  # type: ignore[return-value]
    w = params.weights
    b_xa = w.rbx1 * np.cos(np.arctan(w.rbx2 * kappa))
    g_xa = np.cos(w.rcx1 * np.arctan(b_xa * alpha))
    b_yk = w.rby1 * np.cos(np.arctan(w.rby2 * alpha))
    g_yk = np.cos(w.rcy1 * np.arctan(b_yk * kappa))
    fx = g_xa * magic_formula(kappa, fz, mu, mfx)
    fy = g_yk * magic_formula(alpha, fz, mu, mfy)
    return np.broadcast_arrays(fx, fy)  # type: ignore[return-value]


def low_speed_weight(vx: ArrayLike, v_low: float) -> np.ndarray:
    r"""Low-speed damping weight :math:`w = \frac12(1 + \cos(\pi |v_x| / v_{low}))`, 0 above."""
    r = np.minimum(np.abs(vx) / v_low, 1.0)
    return 0.5 * (1.0 + np.cos(np.pi * r))


def relax_slip(
    kappa: ArrayLike,
    alpha: ArrayLike,
    omega: ArrayLike,
    radius: ArrayLike,
    vx: ArrayLike,
    vy: ArrayLike,
    dt: float,
    params: TireParams,
) -> tuple[np.ndarray, np.ndarray]:
    r"""One semi-implicit step of the slip relaxation (module docstring).

    .. math::

        \kappa_{k+1} = \frac{\kappa_k + \frac{dt}{\sigma_x}(\omega r - v_x)}
                            {1 + dt |v_x| / \sigma_x}, \qquad
        \alpha_{k+1} = \frac{\alpha_k - \frac{dt}{\sigma_y} v_y}{1 + dt |v_x| / \sigma_y}

    Returns the new ``(kappa, alpha)``, shape ``broadcast`` of the inputs.
    """
    sx, sy = params.relaxation_length_x, params.relaxation_length_y
    avx = np.abs(vx)
    u = np.asarray(omega) * radius - vx
    k_new = (kappa + (dt / sx) * u) / (1.0 + (dt / sx) * avx)
    a_new = (alpha - (dt / sy) * np.asarray(vy)) / (1.0 + (dt / sy) * avx)
    return k_new, a_new


def tire_forces(
    kappa: ArrayLike,
    alpha: ArrayLike,
    omega: ArrayLike,
    radius: ArrayLike,
    vx: ArrayLike,
    vy: ArrayLike,
    fz: ArrayLike,
    mu: ArrayLike,
    params: TireParams,
) -> tuple[np.ndarray, np.ndarray]:
    """Forces from relaxed slips plus the low-speed damping (module docstring).

    Returns ``(fx, fy)`` [N] for the relaxed ``kappa, alpha`` after the damping terms
    ``w d_x (omega r - vx)`` and ``-w d_y vy`` are added to them.
    """
    avx = np.abs(vx)
    if np.all(avx >= params.v_low):  # w = 0 everywhere: skip the damping terms
        return combined_forces(kappa, alpha, fz, mu, params)
    w = low_speed_weight(avx, params.v_low)
    u = np.asarray(omega) * radius - vx
    k_eff = kappa + w * params.low_speed_damping_x * u
    a_eff = alpha - w * params.low_speed_damping_y * np.asarray(vy)
    return combined_forces(k_eff, a_eff, fz, mu, params)


#: Rolling speed below which the rolling-resistance moment fades out linearly [m/s]
V_RR = 0.1


def rolling_moment(
    omega: ArrayLike, fz: ArrayLike, f_rr: ArrayLike, radius: ArrayLike
) -> np.ndarray:
    r"""Rolling-resistance moment [N m] with the sign of ``omega`` (to be subtracted).

    .. math:: M_{rr} = f_{rr} \max(F_z, 0)\, r \,\mathrm{sat}(\omega r / v_{rr}),
              \quad v_{rr} = 0.1 m/s

    The simulation applies it as ``J omega' = Cm - T - r fx - M_rr``
    (``rolling_resistance_on="wheel"``); the observers' nominal model carries the same
    form with the static load (:mod:`smo.wheel_model`). The saturation (linear below
    0.1 m/s of rolling speed) keeps a wheel at rest from chattering. Arrays broadcast.
    """
    sat = np.clip(np.asarray(omega) * radius / V_RR, -1.0, 1.0)
    return np.asarray(f_rr) * np.maximum(fz, 0.0) * radius * sat


def rolling_resistance_moment(
    omega: ArrayLike, fz: ArrayLike, params: TireParams, radius: ArrayLike | None = None
) -> np.ndarray:
    """:func:`rolling_moment` with the tire's ``f_rr`` (and its radius unless given)."""
    r = params.rolling_radius if radius is None else radius
    return rolling_moment(omega, fz, params.rolling_resistance, r)
