r"""The vehicle step: ``n`` runs of one scenario stepped together on MuJoCo's arrays.

:class:`VehicleRun` holds live views of MuJoCo's ``sensordata``, ``ctrl`` and
``xfrc_applied`` for ``n`` simulations, shape ``(n, ...)``; the front ends in
:mod:`models.rollout` give it one ``MjData`` (``n = 1``) or a ``mujoco.batch.Batch``
and a function that advances them. The tire (:class:`~models.tire_kernel.TireKernel`), the
road friction (:class:`~models.road.RoadFriction`), the driver and the force
application all work on ``(n, 4)`` arrays with the same operations for every ``n``, so
a batch member reproduces the serial run bit for bit (``tests/test_rollout.py``).

One step ``t_k -> t_{k+1}``
---------------------------
1. MuJoCo's position/velocity stages at ``t_k`` (``mj_step1``; in a batch
   ``Batch.step(stage=mjSTAGE_VEL)`` of the previous step) make the sensors current:
   spin angle/rate, each hub's heading and velocity (sites on the non-spinning knuckles),
   the chassis pose and velocity.
2. Tire kinematics in the road plane: heading ``h`` = the knuckle's x-axis projected on
   the road and normalised, ``l = e_z x h``; ``vx = v_hub . h``, ``vy = v_hub . l``.
3. ``fx, fy`` from the tire kernel (``TireModel.step``'s law) with the normal load
   ``fz`` of the previous step's contact (touch sensors, i.e. the frictionless contact's
   normal force; one step of lag, since the normal force comes out of the same
   constraint solve the tire forces enter).
4. Force application: the tire force :math:`F = f_x h + f_y l` acts at the nominal
   contact point :math:`p = p_{hub} - r e_z`, i.e. ``xfrc_applied`` on the wheel body
   (whose centre of mass is the hub) holds :math:`F` and the moment
   :math:`(p - p_{hub}) \times F = -r\,e_z \times F`. Its component about the spin axis
   is exactly :math:`-r f_x` for an upright wheel (``cos`` of the chassis roll/pitch
   otherwise, > 0.9998 here), which is why the logged ``radius`` is ``r``.
5. Driver: PI speed control -> (first-order actuator lag) -> drive torque ``Cm`` (FWD,
   open differential) and brake torque ``T`` (smooth law, ``models.driver``), through
   the car's ABS / traction control where the scenario has them
   (``models.slip_control``); pure pursuit -> steering servo targets.
   The motor on each spin joint gets ``Cm - T`` (minus the rolling-resistance moment if
   ``rolling_resistance_on="wheel"``); the road load (drag + rolling resistance,
   ``rolling_resistance_on="body"``) acts on the chassis.
6. ``mj_step2``: constraint solve (normal loads), sensors (touch, accelerometer),
   semi-implicit Euler.

Hence the logged data obey, per wheel,

.. math:: J\,\frac{\omega_{k+1} - \omega_k}{dt} = C_{m,k} - T_k - r\,F_{x,k} - \mu_k

with :math:`\mu` the rolling-resistance moment :math:`f_{rr} F_z r` (``"wheel"`` mode, the
default) and the chassis pitch coupling :math:`J\ddot\theta`; sample ``k`` holds the state
at ``t_k`` and the inputs over ``[t_k, t_{k+1})`` (``models.trajectory``).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence

import mujoco
import numpy as np

from . import car as carmod
from .car import CarLayout
from .case import Case
from .driver import (
    DRIVEN,
    brake_torque,
    pure_pursuit,
    speed_control,
    split_torque,
    torque_actuator,
)
from .errors import SimulationError
from .road import RoadFriction
from .slip_control import SlipControl
from .tire import rolling_moment, slip_for_force
from .tire_kernel import TireModel
from .trajectory import WHEELS, Trajectory

#: A wheel whose normal load stays zero this long [s] means the car left the road.
OFF_GROUND_LIMIT = 0.2
#: Checks for non-finite states and lift-off run every this many steps.
CHECK_EVERY = 10
V_RR = 0.1  # [m/s] rolling resistance saturates above this speed (no chatter at rest)
#: Per-wheel log slots of ``VehicleRun.log_w``.
_WHEEL_LOG = ("fz", "fx", "fy", "kappa", "alpha", "cm", "brake")
_W_FZ, _W_FX, _W_FY, _W_KAPPA, _W_ALPHA, _W_CM, _W_BRAKE = range(len(_WHEEL_LOG))


class VehicleRun:
    """``n`` simulations of one scenario over live views of MuJoCo's arrays.

    Parameters
    ----------
    cases : sequence of Case, length n
        One per simulation; they share the path, the duration, ``dt``, the tire, the
        driver and ``rolling_resistance_on`` (:func:`models.rollout.simulate_batch`
        checks).
    layout : CarLayout
        Names resolved to slices of MuJoCo's arrays.
    sd, ctrl : ndarray, shape (n, nsensordata), (n, nu)
        Live views of ``sensordata`` and ``ctrl``.
    xfrc : ndarray, shape (n, nbody, 6)
        Live view of ``xfrc_applied``.
    advance : callable
        ``mj_step2`` then ``mj_step1`` (or ``Batch.step(stage=mjSTAGE_VEL)``).
    time : callable
        Returns the simulation times, shape (n,).
    inertia : ndarray, shape (n, 4) or (4,)
        Each model's wheel spin inertia ``J`` [kg m^2] (``dof_M0``).
    """

    def __init__(
        self,
        cases: Sequence[Case],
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
        # the tire law on preallocated buffers (bit for bit TireModel.step's)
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
        self.road = RoadFriction([c.scenario for c in cases], [c.seed for c in cases])
        mode = c0.scenario.slip_control
        self.slip: SlipControl | None = None
        if mode != "off":
            dr = c0.driver
            self.slip = SlipControl(mode, dr.abs, dr.tcs, n, self.nstep, self.dt, self.r, DRIVEN)
        # live views (n, ...) into sensordata
        self.omega = sd[:, L.s_omega]
        self.heading = sd[:, L.s_heading].reshape(n, 4, 3)
        self.hub_vel = sd[:, L.s_hub_vel].reshape(n, 4, 3)
        self.hub_pos = sd[:, L.s_hub_pos].reshape(n, 4, 3)
        self.hub_x = self.hub_pos[..., 0]  # (n, 4), where each wheel reads the friction
        self.hub_y = self.hub_pos[..., 1]  # (and which half of a split-mu road)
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
        self._sd_names = _sensor_names(L, self.sd_cols)
        self._checked = 0  # log rows below this one have been checked finite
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

    def _road_load(self, v: np.ndarray, vabs: np.ndarray) -> np.ndarray:
        """The driver's feed-forward of drag + rolling resistance (saturated at rest) [N]."""
        sat = np.minimum(np.maximum(v * (1.0 / V_RR), -1.0), 1.0)
        return self.k_drag * v * vabs + self._rr_weight * sat

    def prime(self, set_spin: Callable[[np.ndarray], None]) -> None:
        """Start in steady rolling instead of with a slip transient.

        The driver's first torque demand needs the force ``fx0 = (Cm - T) / r`` on each
        wheel; the tire starts with the slip ``kappa0`` on the rising branch of the Magic
        Formula that gives it exactly (:func:`models.tire.slip_for_force`), and each
        wheel spins at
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
            net = net - rolling_moment(self.omega, self.fz, self.f_rr[:, None], r)
        mf = self.tire.params.longitudinal
        kappa0 = slip_for_force(
            net / r, np.maximum(self.fz, 1.0), self.road(self.hub_x, self.hub_y), mf
        )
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
        self.kernel.step(omega, r, vx, vy, fz, self.road(self.hub_x, self.hub_y), dt, out=f)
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
        if self.slip is not None:  # ABS / TCS between the driver and the wheels
            cm, t_cmd = self.slip.step(k, cm, t_cmd, omega, vx)
        brake = brake_torque(t_cmd, omega, sp.brake_omega)
        lw[_W_CM] = cm
        lw[_W_BRAKE] = brake
        net = cm - brake
        if self.rr_on_wheel:
            net = net - rolling_moment(omega, fz, self.f_rr[:, None], r)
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
        """Every logged signal of rows ``[checked, k]`` finite, MuJoCo's clock not reset.

        MuJoCo >= 4.2 no longer turns a NaN applied force into a non-finite state, so the
        logs themselves (forces, loads, torques, slips, states) are what is checked.
        """
        self._check_finite(k + 1)
        tm = self.time()
        reset = np.abs(tm - (k + 1) * self.dt) > 0.5 * self.dt  # MuJoCo reset after a blow-up
        if reset.any():
            i = int(np.argmax(reset))
            raise SimulationError(
                f"{self._who(i)}: reset state at t = {k * self.dt:.3f} s (the integration diverged)"
            )
        self.off = np.where(self.fz <= 0.0, self.off + 1, 0)
        lim = OFF_GROUND_LIMIT / (CHECK_EVERY * self.dt)
        if (self.off > lim).any():
            i, j = np.argwhere(self.off > lim)[0]
            raise SimulationError(
                f"{self._who(int(i))}: wheel {WHEELS[int(j)]} off the ground for more than "
                f"{OFF_GROUND_LIMIT} s at t = {k * self.dt:.3f} s"
            )

    def _check_finite(self, stop: int) -> None:
        """Raise on the first non-finite value in log rows ``[checked, stop)``."""
        k0 = self._checked
        if stop <= k0:
            return
        w = self.log_w[k0:stop]  # (rows, slot, n, 4)
        sd = self.log_sd[k0:stop]  # (rows, n, ncol)
        bad_w = ~np.isfinite(w)
        bad_sd = ~np.isfinite(sd)
        if bad_w.any() or bad_sd.any():
            # the earliest row first; within a row the wheel signals, then the sensors
            rw = np.argwhere(bad_w)[0] if bad_w.any() else None
            rs = np.argwhere(bad_sd)[0] if bad_sd.any() else None
            if rw is not None and (rs is None or rw[0] <= rs[0]):
                row, slot, i, j = (int(v) for v in rw)
                what = f"{_WHEEL_LOG[slot]} of wheel {WHEELS[j]}"
                value = w[row, slot, i, j]
            else:
                assert rs is not None
                row, i, col = (int(v) for v in rs)
                what = self._sd_names[col]
                value = sd[row, i, col]
            t = (k0 + row) * self.dt
            raise SimulationError(
                f"{self._who(i)}: non-finite {what} ({value}) at t = {t:.3f} s "
                "(the simulation diverged or a force law returned NaN/inf)"
            )
        self._checked = stop

    def _who(self, i: int) -> str:
        name = self.cases[i].scenario.name
        return name if self.n == 1 else f"{name} (variant {i})"

    def run(self, progress: bool = False) -> None:
        """All steps from ``t_0``; ``progress``: a tqdm bar on stderr."""
        bar = None
        if progress:
            from tqdm import tqdm  # lazy: startup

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
        self._check_finite(self.nstep)
        if not np.isfinite(self.acc_last).all():
            i = int(np.argmax(~np.isfinite(self.acc_last).all(axis=1)))
            t = (self.nstep - 1) * self.dt
            raise SimulationError(f"{self._who(i)}: non-finite chassis acc at t = {t:.3f} s")
        if bar is not None:
            bar.close()

    def trajectories(self) -> list[Trajectory]:
        """One :class:`Trajectory` per case (after :meth:`run`), in the order of ``cases``."""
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
            versions = c.versions()
            meta = {
                "scenario": c.scenario.name,
                "scenario_params": params.pop("scenario"),
                "events": list(c.scenario.events()),  # [s], smo.metrics scores recovery
                "source": "models.simulate",
                **params,
                "model_file": str(c.xml_path),
                "model_sha256": versions["model_sha256"],
                "code_sha256": versions["code_sha256"],
                "mujoco_version": versions["mujoco"],
                "numpy_version": versions["numpy"],
                "cache_key": c.key,
                # what an ECU knows of the loads (nominal mass, axles): smo.wheel_model
                "static_fz": carmod.static_loads(c.car, c.xml_path).tolist(),
                "fz": "normal load of the previous step's contact solve (what the tire used)",
                "ax_ay": "chassis acceleration in the body frame, gravity removed",
            }
            if self.slip is not None:
                meta["slip_control"] = self.slip.meta(i, t)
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


def _sensor_names(L: CarLayout, cols: np.ndarray) -> list[str]:
    """A readable name for each logged sensor column (``"omega of wheel FL"``)."""
    names: dict[int, str] = {}
    per_wheel = {"phi": L.s_phi, "omega": L.s_omega}
    for label, sl in per_wheel.items():
        for j, c in enumerate(range(sl.start, sl.stop)):
            names[c] = f"{label} of wheel {WHEELS[j]}"
    blocks = {
        "steer": L.s_delta,
        "chassis position": L.s_chassis_pos,
        "rear axle position": L.s_rear_axle,
        "chassis heading": L.s_chassis_heading,
        "chassis velocity": L.s_chassis_vel,
        "chassis quaternion": L.s_chassis_quat,
        "chassis acc": L.s_acc,
    }
    for label, sl in blocks.items():
        for j, c in enumerate(range(sl.start, sl.stop)):
            names[c] = f"{label}[{j}]"
    return [names.get(int(c), f"sensor column {int(c)}") for c in cols]


def initial_state(model: mujoco.MjModel, case: Case) -> tuple[np.ndarray, np.ndarray]:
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
