"""Simulate the ground-truth car: serial (one ``MjData``) and batched (``mujoco.batch``).

:func:`simulate` runs one scenario and returns a :class:`~models.trajectory.Trajectory`;
:func:`simulate_batch` runs many variants of one scenario (Monte Carlo over mass,
friction, speed, ...) on ``mujoco.batch.Batch``. Both step the same
:class:`~models.vehicle.VehicleRun` (``n = 1`` for the serial run), so a batch member
equals the serial run of the same variant bit for bit and shares its cache entry.

Caching
-------
Results are stored under ``$SMO_TUNE_CACHE/trajectories`` (default ``.cache/smo-tune``)
as ``<scenario>-<key>.npz``, ``key`` the sha256 of everything that determines them
(:class:`~models.case.Case`): the scenario's parameters after overrides, car, tire and
driver parameters, ``dt``, ``seed``, the model XML bytes, the source of the ``models``
package and the MuJoCo and NumPy versions. Files are written atomically; an unreadable
one is recomputed (:mod:`models.cache`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import mujoco
import mujoco.batch
import numpy as np

from . import cache as _cache
from . import car as carmod
from . import limits
from .car import CarLayout, CarParams
from .case import OVERRIDES, Case, make_case
from .driver import Driver
from .errors import InputError, SimulationError
from .scenarios import Scenario
from .tire import TireParams
from .trajectory import Trajectory
from .vehicle import VehicleRun, initial_state

__all__ = ["OVERRIDES", "batch_threads", "simulate", "simulate_batch"]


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
    **overrides: Any,
) -> Trajectory:
    """Simulate ``scenario`` and return the ground-truth trajectory (cached on disk).

    Parameters
    ----------
    scenario : str or Scenario
        A registered name (``models.list_scenarios()``) or a :class:`Scenario`.
    dt : float
        Time step [s], ``0 < dt <= 0.005`` (one sample per step); the run's
        ``duration / dt + 1`` samples at most ``models.limits.MAX_SAMPLES`` (1e7, about
        700 bytes each).
    seed : int
        Seeds the random road texture (``mu_noise > 0``), >= 0; recorded in ``meta``.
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
    **overrides
        Scenario fields (``mass``, ``mu``, ``speed``, ``duration``, ``surfaces``, ...),
        ``surface`` (a name from ``models.tire.SURFACES`` for the whole road) and car
        fields (``radius``, ``drag_area``, ``rolling_resistance``, ...); ``OVERRIDES``
        lists them, ``models.case.override_table()`` gives what each takes, and every
        number has a range in ``models.limits.RANGES`` (with its reason), checked before
        anything runs (``smo-tune simulate --ranges`` prints them).

    Returns
    -------
    Trajectory
        ``N = round(duration / dt) + 1`` samples with all optional fields.

    Raises
    ------
    InputError
        Unknown scenario or override, a value outside its range (names the field, the
        range and the value), too many samples for memory, missing or malformed MJCF
        (names the file, quotes MuJoCo).
    SimulationError
        Non-finite state or a wheel off the ground for more than 0.2 s (time and cause).
    """
    case = make_case(
        scenario,
        dt=dt,
        seed=seed,
        model_xml=model_xml,
        tire=tire,
        driver=driver,
        overrides=overrides,
    )
    if cache:
        hit = _cache.load_trajectory(case.cache_path, case.identity())
        if hit is not None:
            return hit
    model = carmod.build_model(case.car, case.xml_path if model_xml else None, dt=case.dt)
    layout = CarLayout.of(model)
    data = mujoco.MjData(model)
    qpos, qvel = initial_state(model, case)
    data.qpos[:] = qpos
    data.qvel[:] = qvel
    mujoco.mj_forward(model, data)

    def advance() -> None:
        mujoco.mj_step2(model, data)
        mujoco.mj_step1(model, data)

    run = VehicleRun(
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
        _cache.store_trajectory(case.cache_path, traj)
    return traj


def batch_threads(nthread: int = 0) -> int:
    """Threads for ``mujoco.batch``: ``nthread`` if > 0, else one per idle CPU (>= 1).

    Idle CPUs are estimated as ``cpu_count - (load - 1)`` from the 1-minute load average
    (the caller's own process counted once). On a busy machine the batch's threads wait
    for each other at every step, so fewer threads than CPUs can run faster there
    (``benchmarks/bench_simulate.py`` measures it); on an idle one each thread takes its
    share of MuJoCo's time. Results do not depend on the thread count (each simulation
    is independent).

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


def batch_cases(
    scenario: str | Scenario,
    variants: Sequence[Mapping[str, Any]] | Any,
    *,
    dt: float = 1e-3,
    seed: int = 0,
    model_xml: str | os.PathLike[str] | None = None,
    tire: TireParams | None = None,
    driver: Driver | None = None,
) -> list[Case]:
    """The validated :class:`Case` of every variant; they must share what a batch shares.

    ``variants`` as :func:`simulate_batch`; a ``seed`` key or column overrides ``seed``.

    Raises
    ------
    InputError
        No variants, a bad override (names it), or variants that change the path, the
        duration, ``rolling_resistance_on`` or
        ``slip_control``.
    """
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
        cases.append(
            make_case(
                scenario,
                dt=dt,
                seed=s,
                model_xml=model_xml,
                tire=tire,
                driver=driver,
                overrides=row,
            )
        )
    base = cases[0]
    limits.check_samples(base.scenario.duration, base.dt, runs=len(cases))
    for i, c in enumerate(cases):
        if c.scenario.path != base.scenario.path or c.scenario.duration != base.scenario.duration:
            raise InputError(
                f"variants[{i}] changes path or duration; a batch shares both "
                f"(run such variants in separate batches)"
            )
        if c.car.rolling_resistance_on != base.car.rolling_resistance_on:
            raise InputError(f"variants[{i}] changes rolling_resistance_on; a batch shares it")
        if c.scenario.slip_control != base.scenario.slip_control:
            raise InputError(f"variants[{i}] changes slip_control; a batch shares it")
    return cases


def simulate_batch(
    scenario: str | Scenario,
    variants: Sequence[Mapping[str, Any]] | Any,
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
        In the order of ``variants``; each equals ``simulate(scenario, **variant)`` bit
        for bit (``tests/test_rollout.py``) and shares its cache entry.
    """
    batch_threads(nthread)  # validate before any work
    cases = batch_cases(
        scenario, variants, dt=dt, seed=seed, model_xml=model_xml, tire=tire, driver=driver
    )
    out: list[Trajectory | None] = [None] * len(cases)
    if cache:
        out = [_cache.load_trajectory(c.cache_path, c.identity()) for c in cases]
    todo = [i for i, t in enumerate(out) if t is None]
    if todo:
        sub = [cases[i] for i in todo]
        trajs = _run_batch(sub, todo, model_xml is not None, nthread, progress)
        for i, traj in zip(todo, trajs):
            out[i] = traj
            if cache:
                _cache.store_trajectory(cases[i].cache_path, traj)
    return out  # type: ignore[return-value]


def _run_batch(
    sub: list[Case], ids: list[int], own_xml: bool, nthread: int, progress: bool
) -> list[Trajectory]:
    """Run ``sub`` (variants ``ids`` of the caller's list) on one ``mujoco.batch.Batch``."""
    base = sub[0].scenario
    xml = sub[0].xml_path if own_xml else None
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
        qpos[j], qvel[j] = initial_state(m, c)
    batch.forward()
    vel = mujoco.mjtStage.mjSTAGE_VEL.value

    def advance() -> None:
        try:
            batch.step(stage=vel)
        except mujoco.batch.SimulationError as exc:
            msgs = "; ".join(f"variant {ids[i]}: {batch.error(i)}" for i in exc.ids[:3])
            raise SimulationError(f"{base.name}: MuJoCo failed: {msgs}") from None

    inertia = np.stack([CarLayout.of(m).inertia for m in per_sim])
    run = VehicleRun(sub, layout, sd, ctrl, xfrc, advance, lambda: tbind.reshape(-1), inertia)
    spin = list(layout.spin_dof)

    def set_spin(omega: np.ndarray) -> None:
        qvel[:, spin] = omega
        batch.forward()

    run.prime(set_spin)
    run.run(progress)
    return run.trajectories()
