r"""Simulate the ground-truth car: serial (one ``MjData``) and batched (``mujoco.batch``).

:func:`simulate` runs one scenario and returns a :class:`~models.trajectory.Trajectory`;
:func:`simulate_batch` runs many variants of one scenario (Monte Carlo over mass,
friction, speed, ...) on ``mujoco.batch.Batch``. Both step the same array code (the tire
model, the driver and the force application work on ``(n, 4)`` arrays; the serial run is
``n = 1``), so a batch member reproduces the serial run bit for bit (``tests``).

One step ``t_k -> t_{k+1}``
---------------------------
1. MuJoCo's position/velocity stages at ``t_k`` (``mj_step1``; in a batch
   ``Batch.step(stage=mjSTAGE_VEL)`` of the previous step) make the sensors current:
   spin angle/rate, each hub's heading and velocity (sites on the non-spinning knuckles),
   the chassis pose and velocity.
2. Tire kinematics in the road plane: heading ``h`` = the knuckle's x-axis projected on
   the road and normalised, ``l = e_z x h``; ``vx = v_hub . h``, ``vy = v_hub . l``.
3. ``fx, fy = TireModel.step(...)`` with the normal load ``fz`` of the previous step's
   contact (touch sensors, i.e. the frictionless contact's normal force; one step of
   lag, since the normal force comes out of the same constraint solve the tire forces
   enter).
4. Force application: the tire force :math:`F = f_x h + f_y l` acts at the nominal
   contact point :math:`p = p_{hub} - r e_z`, i.e. ``xfrc_applied`` on the wheel body
   (whose centre of mass is the hub) holds :math:`F` and the moment
   :math:`(p - p_{hub}) \times F = -r\,e_z \times F`. Its component about the spin axis
   is exactly :math:`-r f_x` for an upright wheel (``cos`` of the chassis roll/pitch
   otherwise, > 0.9998 here), which is why the logged ``radius`` is ``r``.
5. Driver: PI speed control -> (first-order actuator lag) -> drive torque ``Cm`` (FWD,
   open differential) and brake torque ``T`` (smooth law, ``models.driver``); pure
   pursuit -> steering servo targets.
   The motor on each spin joint gets ``Cm - T`` (minus the rolling-resistance moment if
   ``rolling_resistance_on="wheel"``); the road load (drag + rolling resistance,
   ``rolling_resistance_on="body"``) acts on the chassis.
6. ``mj_step2``: constraint solve (normal loads), sensors (touch, accelerometer),
   semi-implicit Euler.

Hence the logged data obey, per wheel,

.. math:: J\,\frac{\omega_{k+1} - \omega_k}{dt} = C_{m,k} - T_k - r\,F_{x,k} - \mu_k

with :math:`\mu` only the chassis pitch coupling :math:`J\ddot\theta` (and the rolling
moment in ``"wheel"`` mode); sample ``k`` holds the state at ``t_k`` and the inputs over
``[t_k, t_{k+1})`` (``models.trajectory``).

Caching
-------
Results are stored under ``$SMO_TUNE_CACHE/trajectories`` (default ``.cache/smo-tune``)
as ``<scenario>-<key>.npz``, ``key`` the sha256 of everything that determines them: the
scenario's parameters after overrides, car, tire and driver parameters, ``dt``,
``seed``, the model XML bytes, the source of ``models/*.py`` and the MuJoCo and NumPy
versions. Files are written atomically (``Trajectory.save``).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import logging
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from . import car as carmod
from .car import CarLayout, CarParams
from .driver import (
    Driver,
    brake_torque,
    pure_pursuit,
    speed_control,
    split_torque,
    torque_actuator,
)
from .errors import InputError, SimulationError
from .scenarios import Scenario
from .scenarios import scenario as get_scenario
from .tire import MagicFormula, TireModel, TireParams, rolling_resistance_moment, surface
from .trajectory import Trajectory

log = logging.getLogger(__name__)

DT_MAX = 5e-3
#: A wheel whose normal load stays zero this long [s] means the car left the road.
OFF_GROUND_LIMIT = 0.2
#: Checks for non-finite states and lift-off run every this many steps.
CHECK_EVERY = 10
V_RR = 0.1  # [m/s] rolling resistance saturates above this speed (no chatter at rest)
#: Per-wheel log slots of ``_Run.log_w``.
_WHEEL_LOG = ("fz", "fx", "fy", "kappa", "alpha", "cm", "brake")
_W_FZ, _W_FX, _W_FY, _W_KAPPA, _W_ALPHA, _W_CM, _W_BRAKE = range(len(_WHEEL_LOG))

_SCENARIO_FIELDS = ("duration", "speed", "phases", "path", "surfaces", "mu", "mass")
_SCENARIO_FIELDS += ("initial_height", "mu_noise")
_CAR_FIELDS = ("radius", "drag_area", "air_density", "rolling_resistance")
_CAR_FIELDS += ("rolling_resistance_on",)
#: ``"scalar"``: the tire's per-wheel ``math`` fast path (serial default); ``"array"``:
#: its NumPy path, which ``simulate_batch`` uses; the two differ by rounding only.
TIRE_PATHS = ("scalar", "array")
OVERRIDES: tuple[str, ...] = _SCENARIO_FIELDS + ("surface",) + _CAR_FIELDS


# -- set-up ----------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class _Case:
    """One fully specified run (after overrides), and its cache key."""

    scenario: Scenario
    car: CarParams
    tire: TireParams
    driver: Driver
    dt: float
    seed: int
    xml_path: Path
    xml_bytes: bytes
    tire_path: str = "scalar"

    def params(self) -> dict[str, Any]:
        return {
            "tire_path": self.tire_path,
            "scenario": self.scenario.to_dict(),
            "car": dataclasses.asdict(self.car),
            "tire": dataclasses.asdict(self.tire),
            "driver": dataclasses.asdict(self.driver),
            "dt": self.dt,
            "seed": self.seed,
        }

    @functools.cached_property
    def key(self) -> str:
        blob = {
            **self.params(),
            "model_sha256": carmod.xml_sha256(self.xml_bytes),
            "code_sha256": code_sha256(),
            "mujoco": mujoco.__version__,
            "numpy": np.__version__,
        }
        text = json.dumps(blob, sort_keys=True, default=repr)
        return hashlib.sha256(text.encode()).hexdigest()


@functools.lru_cache(maxsize=1)
def code_sha256() -> str:
    """sha256 over the source of ``models/*.py`` (part of every cache key)."""
    h = hashlib.sha256()
    for p in sorted(Path(__file__).parent.glob("*.py")):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def cache_dir() -> Path:
    """``$SMO_TUNE_CACHE/trajectories`` (default ``.cache/smo-tune/trajectories``)."""
    return Path(os.environ.get("SMO_TUNE_CACHE", ".cache/smo-tune")) / "trajectories"


def _make_case(
    scenario: str | Scenario,
    dt: float,
    seed: int,
    model_xml: str | os.PathLike[str] | None,
    tire: TireParams | None,
    driver: Driver | None,
    overrides: dict[str, Any],
    tire_path: str = "scalar",
) -> _Case:
    if tire_path not in TIRE_PATHS:
        raise InputError(f"tire_path must be one of {', '.join(TIRE_PATHS)}, got {tire_path!r}")
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and 0 < dt <= DT_MAX):
        raise InputError(f"dt must be in (0, {DT_MAX}] s, got {dt!r}")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool):
        raise InputError(f"seed must be an integer, got {seed!r}")
    sc = get_scenario(scenario)
    unknown = sorted(set(overrides) - set(OVERRIDES))
    if unknown:
        raise InputError(
            f"unknown override {', '.join(map(repr, unknown))}; valid: {', '.join(OVERRIDES)}"
        )
    sc_changes = {k: v for k, v in overrides.items() if k in _SCENARIO_FIELDS}
    if "surface" in overrides:
        surface(overrides["surface"])
        sc_changes["surfaces"] = ((0.0, overrides["surface"]),)
    for k in ("mass", "mu", "speed", "duration"):  # name the field before dataclass checks
        v = sc_changes.get(k)
        if k in sc_changes and v is not None:
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise InputError(f"{k} must be a finite number, got {v!r}")
            if k == "speed" and v < 0:
                raise InputError(f"speed must be >= 0 m/s, got {v!r}")
            if k != "speed" and v <= 0:
                raise InputError(f"{k} must be > 0, got {v!r}")
    sc = sc.replace(**{k: float(v) if isinstance(v, int) else v for k, v in sc_changes.items()})
    car_changes = {k: v for k, v in overrides.items() if k in _CAR_FIELDS}
    car = CarParams(mass=sc.mass, **car_changes)
    tire = tire if tire is not None else TireParams()
    if car.rolling_resistance is None:
        car = dataclasses.replace(car, rolling_resistance=tire.rolling_resistance)
    path, data = carmod.read_xml(model_xml)
    return _Case(sc, car, tire, driver or Driver(), float(dt), int(seed), path, data, tire_path)


def _slip_for_force(
    fx: np.ndarray, fz: np.ndarray, mu: np.ndarray, mf: MagicFormula, *, share: float = 0.9
) -> np.ndarray:
    r"""Slip on the rising branch of the Magic Formula that gives the force ``fx``.

    Inverts :func:`models.tire.magic_formula`: with :math:`y = F_x / (D \mu F_z)`
    clipped to ``[-share, share]`` (below the peak),

    .. math:: B\kappa - E\,(B\kappa - \arctan B\kappa) = \tan(\arcsin(y) / C),

    whose left side is strictly increasing in ``B kappa`` for ``E <= 1``; solved by
    bisection on ``[0, B kappa_peak]`` (60 halvings: exact to rounding).

    Parameters
    ----------
    fx, fz, mu : ndarray
        Wanted force [N], normal load [N] (> 0) and friction [-], broadcast together.
    mf : MagicFormula
        The longitudinal curve.
    share : float
        Largest share of the peak force asked for (of the curve's supremum
        ``D mu fz sin(C pi / 2)`` if ``C <= 1``).

    Returns
    -------
    ndarray
        ``kappa`` [-], shape ``broadcast(fx, fz, mu)``, sign of ``fx``.
    """
    y_max = share * (1.0 if mf.C > 1 else math.sin(0.5 * math.pi * mf.C))  # C <= 1: no peak
    y = np.clip(fx / (mf.D * mu * fz), -y_max, y_max)
    target = np.tan(np.arcsin(np.abs(y)) / mf.C)
    hi = mf.B * min(mf.peak_slip(), 1.0)
    lo_x, hi_x = np.zeros_like(target), np.full_like(target, hi)
    for _ in range(60):
        x = 0.5 * (lo_x + hi_x)
        below = x - mf.E * (x - np.arctan(x)) < target
        lo_x, hi_x = np.where(below, x, lo_x), np.where(below, hi_x, x)
    return np.sign(y) * 0.5 * (lo_x + hi_x) / mf.B


# -- the step kernel (shared by the serial and the batched run) -------------------------
class _Run:
    """``n`` simulations of one scenario over live views of MuJoCo's arrays."""

    def __init__(
        self,
        cases: Sequence[_Case],
        layout: CarLayout,
        sd: np.ndarray,
        ctrl: np.ndarray,
        xfrc: np.ndarray,
        advance: Callable[[], None],
        time: Callable[[], np.ndarray],
        inertia: np.ndarray,
    ) -> None:
        c0 = cases[0]
        self.cases = cases
        self.n = n = len(cases)
        self.dt = c0.dt
        self.nstep = int(round(c0.scenario.duration / c0.dt)) + 1
        self.layout = L = layout
        self.sd, self.ctrl, self.xfrc = sd, ctrl, xfrc
        self.advance, self.time = advance, time
        self.r = c0.car.radius
        self.path = c0.scenario.path
        self.tire = TireModel(c0.tire)
        self.driver = c0.driver
        # n = 1: the tire's scalar fast path on (4,) states (same law, ~10x less overhead)
        self.scalar_tire = n == 1 and c0.tire_path == "scalar"
        if self.scalar_tire:
            self.kernel = None
            self.state = self.tire.initial_state((4,))
        else:  # the array path on preallocated buffers (bit for bit TireModel.step's)
            self.kernel = self.tire.kernel((n, 4))
            self.state = self.kernel.state
        self.integ = np.zeros(n)
        self.mass = np.array([c.car.mass for c in cases])
        self.k_drag = np.array([0.5 * c.car.air_density * c.car.drag_area for c in cases])
        self.f_rr = np.array([c.car.rolling_resistance for c in cases])
        self.rr_on_wheel = c0.car.rolling_resistance_on == "wheel"
        self._rr_weight = self.f_rr * self.mass * carmod.GRAVITY
        # per simulation: dof_M0 carries the rounding of each model's own mass matrix
        self.inertia = np.asarray(inertia, dtype=float).reshape(n, 4)
        i4 = self.inertia
        self.j_sum = i4[:, 0] + i4[:, 1] + i4[:, 2] + i4[:, 3]
        ids = L.wheel_bodies
        step = ids[1] - ids[0]
        if step > 0 and all(b - a == step for a, b in zip(ids, ids[1:])):
            # equally spaced bodies: a live strided view, written in place
            self.xfrc_wheels = xfrc[:, ids[0] : ids[-1] + 1 : step]
            self.wheel_idx = None
        else:
            self.xfrc_wheels = np.zeros((n, 4, 6))
            self.wheel_idx = np.array(ids)
        t = np.arange(self.nstep) * self.dt
        vr = [c.scenario.target_speed(t) for c in cases]
        self.v_ref = np.stack([v for v, _ in vr], axis=1)  # (N, n)
        self.a_ref = np.stack([a for _, a in vr], axis=1)
        self._setup_mu()
        # live views (n, ...) into sensordata
        self.omega = sd[:, L.s_omega]
        self.heading = sd[:, L.s_heading].reshape(n, 4, 3)
        self.hub_vel = sd[:, L.s_hub_vel].reshape(n, 4, 3)
        self.hub_pos = sd[:, L.s_hub_pos].reshape(n, 4, 3)
        self.ch_vel = sd[:, L.s_chassis_vel]
        self.ch_head = sd[:, L.s_chassis_heading]
        self.rear = sd[:, L.s_rear_axle]
        # logs, time-major. Per wheel one block (N, slot, n, 4) whose slots at step k are
        # C-contiguous (n, 4) arrays the step writes into (the load of the last contact
        # solve, the tire forces, slips, drive and brake torque); the sensors one block
        # (N, n, ncol) filled by one np.take per step.
        N = self.nstep
        self.log_w = np.empty((N + 1, len(_WHEEL_LOG), n, 4))  # row N: scratch
        self.fz = self.log_w[0, _W_FZ]  # load of the last constraint solve
        np.maximum(sd[:, L.s_fz], 0.0, out=self.fz)
        # phi, omega | delta(2), chassis pos/rear/head/vel/quat | acc (of the row before)
        s0, s1 = L.s_delta.start, L.s_chassis.stop
        cols = ((L.s_phi.start, L.s_omega.stop), (s0, s1), (L.s_acc.start, L.s_acc.stop))
        self.sd_cols = np.concatenate([np.arange(a, b) for a, b in cols])
        self.c_ch = L.s_omega.stop - L.s_phi.start  # column of delta in log_sd
        self.c_acc = self.c_ch + (s1 - s0)
        self.log_sd = np.empty((N, n, len(self.sd_cols)))
        self.acc_last = np.empty((n, 3))
        self.off = np.zeros((n, 4), dtype=int)
        # scratch (n, 4) / (2, n, 4) for the step
        self._hn, self._vx, self._vy = (np.empty((n, 4)) for _ in range(3))
        self._h = np.empty((2, n, 4))  # heading (hx, hy), normalised in the road plane
        self._h_rev = self._h[::-1]
        self._g = np.empty((2, 2, n, 4))  # (heading, hub velocity) x (x, y) from sd
        sh, sv = L.s_heading, L.s_hub_vel
        if sh.stop == sv.start and sv.stop - sv.start == sh.stop - sh.start == 12:
            blk = sd[:, sh.start : sv.stop].reshape(n, 2, 4, 3)[..., 0:2]
            self._g_copy = [(self._g, blk.transpose(1, 3, 0, 2))]
        else:
            tr = (2, 0, 1)
            self._g_copy = [
                (self._g[0], self.heading[..., 0:2].transpose(tr)),
                (self._g[1], self.hub_vel[..., 0:2].transpose(tr)),
            ]
        self._w6 = np.zeros((6, n, 4))  # z force and yaw moment stay 0
        self._w6_rev = self._w6[1::-1]  # fy_w, fx_w
        self._w6_dst = self.xfrc_wheels.transpose(2, 0, 1)
        self._arm = np.empty((2, n, 4))
        self._arm[0], self._arm[1] = self.r, -self.r
        self.xfrc_chassis = xfrc[:, L.chassis_body, 0:2]  # live view
        self._t2 = np.empty((2, n, 4))
        self._t2b = np.empty((2, n, 4))

    def _setup_mu(self) -> None:
        """Per-wheel friction lookup: constant, piecewise along x, optional texture."""
        n = self.n
        scs = [c.scenario for c in self.cases]
        prof = []
        for s in scs:
            if s.mu is not None:
                prof.append(((0.0, float(s.mu)),))
            else:
                prof.append(tuple((float(x), surface(nm).mu) for x, nm in s.surfaces))
        self.mu_const = None
        if all(len(p) == 1 for p in prof) and not any(s.mu_noise > 0 for s in scs):
            self.mu_const = np.repeat(np.array([[p[0][1]] for p in prof]), 4, axis=1)
            return
        k = max(len(p) for p in prof)
        starts = np.full((n, k), np.inf)
        mus = np.zeros((n, k))
        for i, p in enumerate(prof):
            starts[i, : len(p)] = [x for x, _ in p]
            starts[i, 0] = -np.inf
            mus[i, : len(p)] = [m for _, m in p]
        self.mu_starts = starts[:, None, :]  # (n, 1, k)
        self.mu_values = mus
        self.mu_tex = None
        if any(s.mu_noise > 0 for s in scs):
            ncell = 2000  # 1 m cells over [-50, 1950] m
            tex = np.ones((n, ncell + 1))
            for i, (s, c) in enumerate(zip(scs, self.cases)):
                if s.mu_noise > 0:
                    rng = np.random.default_rng(c.seed)
                    tex[i] = np.clip(1.0 + s.mu_noise * rng.standard_normal(ncell + 1), 0.05, None)
            self.mu_tex = tex

    def mu(self) -> np.ndarray:
        if self.mu_const is not None:
            return self.mu_const
        x = self.hub_pos[..., 0]  # (n, 4)
        seg = (x[..., None] >= self.mu_starts).sum(axis=-1) - 1
        mu = np.take_along_axis(self.mu_values, seg, axis=1)
        if self.mu_tex is not None:
            u = np.clip(x + 50.0, 0.0, self.mu_tex.shape[1] - 1.000001)
            i = u.astype(int)
            f = u - i
            t0 = np.take_along_axis(self.mu_tex, i, axis=1)
            t1 = np.take_along_axis(self.mu_tex, i + 1, axis=1)
            mu = mu * (t0 + f * (t1 - t0))
        return mu

    def _road_load(self, v: np.ndarray, vabs: np.ndarray) -> np.ndarray:
        """The driver's feed-forward of drag + rolling resistance (saturated at rest) [N]."""
        sat = np.minimum(np.maximum(v * (1.0 / V_RR), -1.0), 1.0)
        return self.k_drag * v * vabs + self._rr_weight * sat

    def prime(self, set_spin: Callable[[np.ndarray], None]) -> None:
        """Start in steady rolling instead of with a slip transient.

        The driver's first torque demand needs the force ``fx0 = (Cm - T) / r`` on each
        wheel; the tire starts with the slip ``kappa0`` on the rising branch of the Magic
        Formula that gives it exactly (:func:`_slip_for_force`), and each wheel spins at
        the matching ``omega0 = v_x (1 + kappa0) / r`` (``set_spin`` writes it and
        recomputes the forward stages). Without this, ``kappa = 0`` at ``t = 0`` gives a
        ~50 ms force overshoot that is an artefact of the initial condition, not of the
        road; the linear guess ``fx0 / (B C D mu fz)`` fell 3.5 % short on ice (mu 0.1:
        1.7 % slip is already on the bend of the curve) and left a 0.1 s transient.
        """
        r = self.r
        cv, ch = self.ch_vel, self.ch_head
        vabs = np.hypot(cv[:, 0], cv[:, 1])
        v = (cv[:, 0] * ch[:, 0] + cv[:, 1] * ch[:, 1]) / np.hypot(ch[:, 0], ch[:, 1])
        sp = self.driver.speed
        tau, _ = speed_control(
            v,
            self.v_ref[0],
            self.a_ref[0],
            self.integ,
            self.dt,
            mass=self.mass,
            radius=r,
            road_load=self._road_load(v, vabs),
            wheel_inertia=self.j_sum,
            params=sp,
        )
        cm, t_cmd = split_torque(tau, sp)
        net = cm - brake_torque(t_cmd, self.omega, sp.brake_omega)
        if self.rr_on_wheel:
            net = net - rolling_resistance_moment(self.omega, self.fz, self.tire.params, r)
        mf = self.tire.params.longitudinal
        kappa0 = _slip_for_force(net / r, np.maximum(self.fz, 1.0), self.mu(), mf)
        hd, hv = self.heading, self.hub_vel
        hn = np.hypot(hd[..., 0], hd[..., 1])
        vxw = (hv[..., 0] * hd[..., 0] + hv[..., 1] * hd[..., 1]) / hn
        set_spin(vxw * (1.0 + kappa0) / r)
        self.state.kappa[...] = kappa0.reshape(self.state.kappa.shape)
        np.maximum(self.sd[:, self.layout.s_fz], 0.0, out=self.fz)

    def step(self, k: int) -> None:
        """Inputs over ``[t_k, t_{k+1})`` from the state at ``t_k``; log; advance."""
        r, dt, L = self.r, self.dt, self.layout
        omega = self.omega
        # heading and hub velocity (x, y) gathered into contiguous (2, n, 4) blocks
        g, hn, h, vx, vy = self._g, self._hn, self._h, self._vx, self._vy
        t, tb = self._t2, self._t2b
        for dst, src in self._g_copy:
            np.copyto(dst, src)
        hdx, hdy = g[0]
        np.hypot(hdx, hdy, hn)
        np.divide(g[0], hn, h)  # hx, hy
        hx, hy = h
        np.multiply(g[1], h, t)  # vwx hx, vwy hy
        np.add(t[0], t[1], vx)  # vx = v_hub . h
        np.multiply(g[1], self._h_rev, t)  # vwx hy, vwy hx
        np.subtract(t[1], t[0], vy)  # vy = v_hub . l
        fz = self.fz
        lw = self.log_w[k]  # this step's (slot, n, 4) log rows
        f = lw[_W_FX : _W_FY + 1]  # (fx, fy), (2, n, 4)
        if self.kernel is None:
            fx, fy = self.tire.step(self.state, omega[0], r, vx[0], vy[0], fz[0], self.mu()[0], dt)
            f[0, 0], f[1, 0] = fx, fy
            lw[_W_KAPPA, 0], lw[_W_ALPHA, 0] = self.state.kappa, self.state.alpha
        else:
            self.kernel.step(omega, r, vx, vy, fz, self.mu(), dt, out=f)
            lw[_W_KAPPA : _W_ALPHA + 1] = self.kernel.ka
        # F = fx h + fy l at the contact point: moment -r e_z x F about the hub
        w6 = self._w6  # (force x, y, z, moment x, y, z) of each wheel body, (6, n, 4)
        np.multiply(f, hx, t)  # fx hx, fy hx
        np.multiply(f, hy, tb)  # fx hy, fy hy
        np.subtract(t[0], tb[1], w6[0])
        np.add(tb[0], t[1], w6[1])
        np.multiply(self._w6_rev, self._arm, w6[3:5])  # r fy_w, -r fx_w
        np.copyto(self._w6_dst, w6)
        w = self.xfrc_wheels
        if self.wheel_idx is not None:
            self.xfrc[:, self.wheel_idx] = w
        # chassis: speed, road load (drag + rolling resistance on the body)
        cv, ch = self.ch_vel, self.ch_head
        cvx, cvy = cv[:, 0], cv[:, 1]
        chx, chy = ch[:, 0], ch[:, 1]
        vabs = np.hypot(cvx, cvy)
        v = (cvx * chx + cvy * chy) / np.hypot(chx, chy)
        fz_sum = fz[:, 0] + fz[:, 1] + fz[:, 2] + fz[:, 3]
        c = self.k_drag * vabs
        if not self.rr_on_wheel:
            c = c + self.f_rr * fz_sum / np.maximum(vabs, V_RR)
        np.multiply(np.negative(c)[:, None], cv[:, 0:2], out=self.xfrc_chassis)
        # driver
        sp = self.driver.speed
        road_load = self._road_load(v, vabs)
        tau, self.integ = speed_control(
            v,
            self.v_ref[k],
            self.a_ref[k],
            self.integ,
            dt,
            mass=self.mass,
            radius=r,
            road_load=road_load,
            wheel_inertia=self.j_sum,
            params=sp,
        )
        if k == 0:
            self.tau_act = tau.copy()  # the start state is in equilibrium with the demand
        self.tau_act = torque_actuator(self.tau_act, tau, dt, sp.torque_lag)
        cm, t_cmd = split_torque(self.tau_act, sp)
        brake = brake_torque(t_cmd, omega, sp.brake_omega)
        lw[_W_CM] = cm
        lw[_W_BRAKE] = brake
        net = cm - brake
        if self.rr_on_wheel:
            net = net - rolling_resistance_moment(omega, fz, self.tire.params, r)
        self.ctrl[:, L.a_torque] = net
        yaw = np.arctan2(chy, chx)
        delta = pure_pursuit(
            self.rear[:, 0], self.rear[:, 1], yaw, v, self.path, L.wheelbase, self.driver.path
        )
        self.ctrl[:, L.a_steer] = delta[:, None]
        # log the state at t_k (and the acceleration over the step before)
        sd = self.sd
        np.take(sd, self.sd_cols, axis=1, out=self.log_sd[k], mode="clip")
        self.advance()
        self.fz = self.log_w[k + 1, _W_FZ]  # row N is scratch
        np.maximum(sd[:, L.s_fz], 0.0, out=self.fz)
        if k % CHECK_EVERY == 0:
            self._check(k)

    def _check(self, k: int) -> None:
        t = k * self.dt
        st = self.log_sd[k, :, : self.c_ch]  # phi, omega
        bad = ~np.isfinite(st).all(axis=1) | ~np.isfinite(self.fz).all(axis=1)
        tm = self.time()
        bad |= np.abs(tm - (k + 1) * self.dt) > 0.5 * self.dt  # MuJoCo reset after a blow-up
        if bad.any():
            i = int(np.argmax(bad))
            raise SimulationError(
                f"{self._who(i)}: non-finite or reset state at t = {t:.3f} s "
                "(the integration diverged)"
            )
        self.off = np.where(self.fz <= 0.0, self.off + 1, 0)
        lim = OFF_GROUND_LIMIT / (CHECK_EVERY * self.dt)
        if (self.off > lim).any():
            i, j = np.argwhere(self.off > lim)[0]
            from .trajectory import WHEELS

            raise SimulationError(
                f"{self._who(int(i))}: wheel {WHEELS[int(j)]} off the ground for more than "
                f"{OFF_GROUND_LIMIT} s at t = {t:.3f} s"
            )

    def _who(self, i: int) -> str:
        name = self.cases[i].scenario.name
        return name if self.n == 1 else f"{name} (variant {i})"

    def run(self, progress: bool = False) -> None:
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(
                total=self.nstep,
                unit="step",
                unit_scale=True,
                desc=self.cases[0].scenario.name,
                leave=False,
            )
        chunk = 250
        step = self.step
        for k in range(self.nstep):
            step(k)
            if bar is not None and k % chunk == chunk - 1:
                bar.update(chunk)
        self.acc_last[...] = self.sd[:, self.layout.s_acc]
        if bar is not None:
            bar.close()

    def trajectories(self) -> list[Trajectory]:
        L = self.layout
        out = []
        t = np.arange(self.nstep) * self.dt
        o = L.s_delta.start
        N = self.nstep
        for i, c in enumerate(self.cases):
            pw = self.log_sd[:, i, : self.c_ch]
            ch = self.log_sd[:, i, self.c_ch : self.c_acc]

            def blk(s: slice, ch: np.ndarray = ch) -> np.ndarray:
                return ch[:, s.start - o : s.stop - o]

            delta = blk(L.s_delta)
            pos = blk(L.s_chassis_pos)
            head = blk(L.s_chassis_heading)
            vel = blk(L.s_chassis_vel)
            q = blk(L.s_chassis_quat)
            # row k's acc columns hold the acceleration of step k - 1
            acc = np.concatenate([self.log_sd[1:, i, self.c_acc :], self.acc_last[i, None]])
            hn = np.hypot(head[:, 0], head[:, 1])
            vx = (vel[:, 0] * head[:, 0] + vel[:, 1] * head[:, 1]) / hn
            qw, qx, qy, qz = q.T
            g = carmod.GRAVITY  # accelerometer = a - g in the body frame; add g back
            ax = acc[:, 0] - g * 2.0 * (qx * qz - qw * qy)
            ay = acc[:, 1] - g * 2.0 * (qy * qz + qw * qx)
            lg = {name: self.log_w[:N, j, i] for j, name in enumerate(_WHEEL_LOG)}
            params = c.params()
            meta = {
                "scenario": c.scenario.name,
                "scenario_params": params.pop("scenario"),
                "events": list(c.scenario.events()),  # [s], smo.metrics scores recovery
                "source": "models.simulate",
                **params,
                "model_file": str(c.xml_path),
                "model_sha256": carmod.xml_sha256(c.xml_bytes),
                "code_sha256": code_sha256(),
                "mujoco_version": mujoco.__version__,
                "numpy_version": np.__version__,
                "cache_key": c.key,
                "fz": "normal load of the previous step's contact solve (what the tire used)",
                "ax_ay": "chassis acceleration in the body frame, gravity removed",
            }
            meta = json.loads(json.dumps(meta, default=str))  # as a saved file reads back
            out.append(
                Trajectory(
                    t=t,
                    phi=pw[:, 0:4],
                    omega=pw[:, 4:8],
                    fx=lg["fx"],
                    fz=lg["fz"],
                    drive_torque=lg["cm"],
                    brake_torque=lg["brake"],
                    radius=np.full(4, c.car.radius),
                    inertia=self.inertia[i],
                    vx=vx,
                    meta=meta,
                    fy=lg["fy"],
                    slip_ratio=lg["kappa"],
                    slip_angle=lg["alpha"],
                    steer=delta.mean(axis=1),
                    xy=pos[:, :2],
                    ax=ax,
                    ay=ay,
                )
            )
        return out


def _initial_state(model: mujoco.MjModel, case: _Case) -> tuple[np.ndarray, np.ndarray]:
    """``qpos, qvel`` of the car at its static ride height, rolling at the start speed."""
    qpos = model.qpos0.copy()
    qvel = np.zeros(model.nv)
    root = model.joint("root")
    qpos[root.qposadr[0] + 2] += case.scenario.initial_height
    v0 = case.scenario.speed
    qvel[root.dofadr[0]] = v0
    for c in carmod.CORNERS:
        qvel[model.joint(f"{c}_spin").dofadr[0]] = v0 / case.car.radius
    return qpos, qvel


# -- public API ------------------------------------------------------------------------
def simulate(
    scenario: str | Scenario,
    *,
    dt: float = 1e-3,
    seed: int = 0,
    cache: bool = True,
    model_xml: str | os.PathLike[str] | None = None,
    tire: TireParams | None = None,
    driver: Driver | None = None,
    progress: bool = False,
    tire_path: str = "scalar",
    **overrides: Any,
) -> Trajectory:
    """Simulate ``scenario`` and return the ground-truth trajectory (cached on disk).

    Parameters
    ----------
    scenario : str or Scenario
        A registered name (``models.list_scenarios()``) or a :class:`Scenario`.
    dt : float
        Time step [s], ``0 < dt <= 0.005`` (one sample per step).
    seed : int
        Seeds the random road texture (``mu_noise > 0``); recorded in ``meta``.
    cache : bool
        Reuse / store the result under ``$SMO_TUNE_CACHE/trajectories``.
    model_xml : path, optional
        Another MJCF than the shipped ``models/car.xml`` (same names).
    tire : TireParams, optional
        Tire parameters (default ``TireParams()``, 185/70R14).
    driver : Driver, optional
        Controller parameters.
    progress : bool
        Show a tqdm bar on stderr.
    tire_path : str
        ``"scalar"`` (fast, default) or ``"array"`` (the NumPy path ``simulate_batch``
        uses; a batch member then equals this run bit for bit). The two agree to
        rounding (relative ~1e-12, ``tests/test_simulate.py``).
    **overrides
        Scenario fields (``mass``, ``mu``, ``speed``, ``duration``, ``surfaces``, ...),
        ``surface`` (a name from ``models.tire.SURFACES`` for the whole road) and car
        fields (``radius``, ``drag_area``, ``rolling_resistance``, ...); ``OVERRIDES``
        lists them.

    Returns
    -------
    Trajectory
        ``N = round(duration / dt) + 1`` samples with all optional fields.

    Raises
    ------
    InputError
        Unknown scenario or override, non-physical value (names the field), missing or
        malformed MJCF (names the file, quotes MuJoCo).
    SimulationError
        Non-finite state or a wheel off the ground for more than 0.2 s (time and cause).
    """
    case = _make_case(scenario, dt, seed, model_xml, tire, driver, overrides, tire_path)
    path = cache_dir() / f"{case.scenario.name}-{case.key[:24]}.npz"
    if cache and path.is_file():
        try:
            traj = Trajectory.load(path)
            log.debug("simulate: cache hit %s", path)
            return traj
        except InputError:
            log.warning("simulate: unreadable cache file %s, recomputing", path)
    model = carmod.build_model(case.car, case.xml_path if model_xml else None, dt=case.dt)
    layout = CarLayout.of(model)
    data = mujoco.MjData(model)
    qpos, qvel = _initial_state(model, case)
    data.qpos[:] = qpos
    data.qvel[:] = qvel
    mujoco.mj_forward(model, data)

    def advance() -> None:
        mujoco.mj_step2(model, data)
        mujoco.mj_step1(model, data)

    run = _Run(
        [case],
        layout,
        data.sensordata.reshape(1, -1),
        data.ctrl.reshape(1, -1),
        data.xfrc_applied.reshape(1, model.nbody, 6),
        advance,
        lambda: np.array([data.time]),
        layout.inertia,
    )
    spin = list(layout.spin_dof)

    def set_spin(omega: np.ndarray) -> None:
        data.qvel[spin] = omega[0]
        mujoco.mj_forward(model, data)

    run.prime(set_spin)
    run.run(progress)
    traj = run.trajectories()[0]
    if cache:
        traj.save(path)
    return traj


def batch_threads(nthread: int = 0) -> int:
    """Threads for ``mujoco.batch``: ``nthread`` if > 0, else one per idle CPU (>= 1).

    Idle CPUs are estimated as ``cpu_count - (load - 1)`` from the 1-minute load average
    (the caller's own process counted once). On a busy machine the batch's threads wait
    for each other at every step, so fewer threads than CPUs run faster there: on this
    project's shared 2-CPU machine at load ~3.5, one thread gave ~25 µs per sim-step and
    two ~40 (``benchmarks/bench_simulate.py``); on an idle one two threads halve MuJoCo's
    time. Results do not depend on the thread count (each simulation is independent).

    Raises
    ------
    InputError
        ``nthread`` is not an integer >= 0.
    """
    if not isinstance(nthread, (int, np.integer)) or isinstance(nthread, bool) or nthread < 0:
        raise InputError(f"nthread must be an integer >= 0 (0: automatic), got {nthread!r}")
    if nthread > 0:
        return int(nthread)
    ncpu = os.cpu_count() or 1
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):  # pragma: no cover - not on Linux
        return ncpu
    idle = ncpu - max(load - 1.0, 0.0)
    return max(1, min(ncpu, int(idle + 0.5)))


def simulate_batch(
    scenario: str | Scenario,
    variants: Sequence[dict[str, Any]] | Any,
    *,
    dt: float = 1e-3,
    seed: int = 0,
    cache: bool = True,
    model_xml: str | os.PathLike[str] | None = None,
    tire: TireParams | None = None,
    driver: Driver | None = None,
    nthread: int = 0,
    progress: bool = False,
) -> list[Trajectory]:
    """Simulate many variants of one scenario at once on ``mujoco.batch.Batch``.

    Parameters
    ----------
    scenario : str or Scenario
        The base scenario; every variant shares its path and duration.
    variants : list of dict or pandas.DataFrame
        One set of overrides per simulation (as :func:`simulate`'s ``**overrides``),
        e.g. ``[{"mu": 0.8, "mass": 1300}, ...]`` or a frame with columns ``mu``,
        ``mass``, ``speed``. ``seed`` may be a column/key too (default: ``seed``).
    dt, seed, cache, model_xml, tire, driver, progress
        As :func:`simulate`.
    nthread : int
        Batch threads; 0 (default): :func:`batch_threads` picks one per idle CPU.

    Returns
    -------
    list of Trajectory
        In the order of ``variants``; each equals ``simulate(scenario,
        tire_path="array", **variant)`` bit for bit (``tests/test_simulate.py``) and
        shares its cache entry.
    """
    import mujoco.batch

    batch_threads(nthread)  # validate before any work
    if hasattr(variants, "to_dict") and hasattr(variants, "columns"):
        rows = variants.to_dict(orient="records")
    else:
        rows = [dict(v) for v in variants]
    if not rows:
        raise InputError("variants must hold at least one set of overrides, got none")
    cases = []
    for row in rows:
        row = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in row.items()}
        s = row.pop("seed", seed)
        cases.append(_make_case(scenario, dt, s, model_xml, tire, driver, row, "array"))
    base = cases[0].scenario
    for i, c in enumerate(cases):
        if c.scenario.path != base.path or c.scenario.duration != base.duration:
            raise InputError(
                f"variants[{i}] changes path or duration; a batch shares both "
                f"(run such variants in separate batches)"
            )
        if c.car.rolling_resistance_on != cases[0].car.rolling_resistance_on:
            raise InputError(f"variants[{i}] changes rolling_resistance_on; a batch shares it")
    paths = [cache_dir() / f"{c.scenario.name}-{c.key[:24]}.npz" for c in cases]
    out: list[Trajectory | None] = [None] * len(cases)
    if cache:
        for i, p in enumerate(paths):
            if p.is_file():
                try:
                    out[i] = Trajectory.load(p)
                except InputError:
                    pass
    todo = [i for i, t in enumerate(out) if t is None]
    if todo:
        sub = [cases[i] for i in todo]
        xml = sub[0].xml_path if model_xml else None
        models: dict[CarParams, mujoco.MjModel] = {}
        per_sim = []
        for c in sub:
            if c.car not in models:
                models[c.car] = carmod.build_model(c.car, xml, dt=c.dt)
            per_sim.append(models[c.car])
        layout = CarLayout.of(per_sim[0])
        nt = batch_threads(nthread)
        batch = mujoco.batch.Batch(per_sim[0], len(sub), nthread=nt, persistent=True)
        if len(models) > 1:
            batch.set_models(per_sim)
        qpos = batch.bind("qpos")
        qvel = batch.bind("qvel")
        sd = batch.bind("sensordata")  # bind derived fields before the call that fills them
        ctrl = batch.bind("ctrl")
        xfrc = batch.bind("xfrc_applied")
        tbind = batch.bind("time")
        for j, (m, c) in enumerate(zip(per_sim, sub)):
            qpos[j], qvel[j] = _initial_state(m, c)
        batch.forward()
        vel = mujoco.mjtStage.mjSTAGE_VEL.value

        def advance() -> None:
            try:
                batch.step(stage=vel)
            except mujoco.batch.SimulationError as exc:
                msgs = "; ".join(f"variant {todo[i]}: {batch.error(i)}" for i in exc.ids[:3])
                raise SimulationError(f"{base.name}: MuJoCo failed: {msgs}") from None

        inertia = np.stack([CarLayout.of(m).inertia for m in per_sim])
        run = _Run(sub, layout, sd, ctrl, xfrc, advance, lambda: tbind.reshape(-1), inertia)
        spin = list(layout.spin_dof)

        def set_spin(omega: np.ndarray) -> None:
            qvel[:, spin] = omega
            batch.forward()

        run.prime(set_spin)
        run.run(progress)
        for i, traj in zip(todo, run.trajectories()):
            out[i] = traj
            if cache:
                traj.save(paths[i])
    return out  # type: ignore[return-value]
