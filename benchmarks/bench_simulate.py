"""µs per step and real-time factor of the simulation, beside bare ``mj_step``.

Run: ``.venv/bin/python benchmarks/bench_simulate.py [--quick] [--nsim 64]``.

Rows, all measured in this run (the machine is shared, so only ratios are meaningful):

- ``bare mj_step``: MuJoCo alone on the car model (one ``MjData``), the baseline;
- ``bare Batch.step``: MuJoCo alone, ``nsim`` simulations on ``mujoco.batch``;
- ``serial simulate``: ``models.simulate`` (tire kernel, driver, force application,
  logging, one Python step per ms), the run a batch member reproduces bit for bit;
- ``batch simulate``: ``models.simulate_batch`` with ``nsim`` Monte Carlo variants
  (mu, mass, speed), per simulation-step.

Targets (issue 2): serial at least 5x real time (<= 200 µs per 1 ms step); the batch at
least 10x the serial throughput in simulated seconds per wall second.

Slip control (issue 28): a serial ``abs-dry`` (ABS cycling on all four wheels) costs at
most 1.5x a serial ``brake`` of the same length (:func:`abs_ratio`; the two runs
alternate, best of ``--repeat`` each, so both see the same machine).

Where the batch stands, and why: its cost per simulation-step is MuJoCo's ``Batch.step``
in the run (timed inside the ``batch simulate`` row; more than the ``bare`` row's car at
rest, whose contact solve often stops at the warm start) plus the NumPy work of one step
for all ``nsim`` (tire, driver, force application, logging) and the set-up, divided by
``nsim``. The serial run is mostly that NumPy work's per-call overhead, so ``serial /
MuJoCo in the run`` is the ratio the batch would reach with free Python work: the
ceiling printed below. MuJoCo's share scales with the cores the batch's threads get on
the shared machine (``cores`` = CPU time / wall time of the bare batch; 2 when idle).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mujoco  # noqa: E402
import mujoco.batch  # noqa: E402

from models import simulate, simulate_batch  # noqa: E402
from models.car import CarParams, build_model  # noqa: E402
from models.rollout import batch_threads  # noqa: E402

SCENARIO = "chicane-60"


def variants(nsim: int, duration: float, seed: int = 0) -> list[dict]:
    """Monte Carlo overrides: mu in [0.6, 1.0], mass 1100-1400 kg, speed 55-65 km/h."""
    rng = np.random.default_rng(seed)
    return [
        {
            "duration": duration,
            "mu": float(rng.uniform(0.6, 1.0)),
            "mass": float(rng.uniform(1100.0, 1400.0)),
            "speed": float(rng.uniform(55.0, 65.0) / 3.6),
        }
        for _ in range(nsim)
    ]


def measure(
    duration: float = 3.0, nsim: int = 64, nthread: int = 0, info: dict | None = None
) -> dict[str, float]:
    """µs per (simulation-)step of each row; best of 2 for the short baselines.

    ``info``, if given, receives ``"threads"`` (the batch rows' thread count),
    ``"cores used"`` by the bare batch (CPU / wall time) and
    ``"batch MuJoCo"``, the µs per simulation-step spent in ``Batch.step`` during the
    ``batch simulate`` row.
    """
    dt = 1e-3
    nstep = int(round(duration / dt)) + 1
    out: dict[str, float] = {}
    model = build_model(CarParams(), dt=dt)
    data = mujoco.MjData(model)
    best = np.inf
    for _ in range(2):
        mujoco.mj_resetData(model, data)
        mujoco.mj_forward(model, data)
        t0 = time.perf_counter()
        for _ in range(nstep):
            mujoco.mj_step(model, data)
        best = min(best, time.perf_counter() - t0)
    out["bare mj_step"] = best / nstep * 1e6

    nthread = batch_threads(nthread)  # 0: what simulate_batch picks now (idle CPUs)
    b = mujoco.batch.Batch(model, nsim, nthread=nthread, persistent=True)
    b.forward()
    n_b = max(nstep // 4, 50)
    best, cores = np.inf, 0.0
    for _ in range(2):
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(n_b):
            b.step(stage=mujoco.mjtStage.mjSTAGE_VEL.value)
        wall = time.perf_counter() - t0
        if wall < best:
            best, cores = wall, (time.process_time() - c0) / wall
    out[f"bare Batch.step ({nsim} sims)"] = best / n_b / nsim * 1e6
    if info is not None:
        info["cores used"] = cores
        info["threads"] = nthread

    t0 = time.perf_counter()
    simulate(SCENARIO, dt=dt, cache=False, duration=duration)
    out["serial simulate"] = (time.perf_counter() - t0) / nstep * 1e6

    spent = [0.0]
    step = mujoco.batch.Batch.step

    def timed_step(self, *args, **kwargs):  # the run's MuJoCo time (one timer pair a step)
        t = time.perf_counter()
        try:
            return step(self, *args, **kwargs)
        finally:
            spent[0] += time.perf_counter() - t

    mujoco.batch.Batch.step = timed_step
    try:
        t0 = time.perf_counter()
        simulate_batch(SCENARIO, variants(nsim, duration), dt=dt, cache=False, nthread=nthread)
        out[f"batch simulate ({nsim} sims)"] = (time.perf_counter() - t0) / nstep / nsim * 1e6
    finally:
        mujoco.batch.Batch.step = step
    if info is not None:
        info["batch MuJoCo"] = spent[0] / nstep / nsim * 1e6
    return out


def abs_ratio(duration: float = 3.8, repeat: int = 3) -> dict[str, float]:
    """Wall seconds of a serial ``abs-dry`` and a ``brake`` of ``duration`` s (best of
    ``repeat``, alternating), and their ratio ``"abs / brake"``."""
    best = {"abs-dry": np.inf, "brake": np.inf}
    for _ in range(repeat):
        for name in best:
            t0 = time.perf_counter()
            simulate(name, cache=False, duration=duration)
            best[name] = min(best[name], time.perf_counter() - t0)
    return {**best, "abs / brake": best["abs-dry"] / best["brake"]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke run (short, 8 sims)")
    ap.add_argument("--nsim", type=int, default=64)
    ap.add_argument("--duration", type=float, default=3.0, help="simulated seconds")
    ap.add_argument("--nthread", type=int, default=0, help="batch threads (0: one per idle CPU)")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs per row")
    args = ap.parse_args(argv)
    duration, nsim = (0.3, 8) if args.quick else (args.duration, args.nsim)
    repeat = 1 if args.quick else max(args.repeat, 1)
    os.environ.setdefault("SMO_TUNE_CACHE", tempfile.mkdtemp(prefix="bench-sim-"))
    infos = [{} for _ in range(repeat)]
    runs = [measure(duration, nsim, args.nthread, info) for info in infos]
    res = {k: min(r[k] for r in runs) for k in runs[0]}  # best of: least disturbed by others
    cores = max(i["cores used"] for i in infos)
    best = int(np.argmin([r[f"batch simulate ({nsim} sims)"] for r in runs]))
    mj_run = infos[best]["batch MuJoCo"]  # of the fastest batch run
    bare = res["bare mj_step"]
    serial = res["serial simulate"]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"{SCENARIO}, dt = 1 ms, {duration:g} s simulated, {os.cpu_count()} CPUs, "
        f"best of {repeat}, load average {load:.1f}"
    )
    print(f"{'row':<28} {'µs/step':>9} {'x real time':>12} {'vs bare mj_step':>16}")
    for name, us in res.items():
        print(f"{name:<28} {us:9.1f} {1e3 / us:12.1f} {us / bare:15.2f}x")
    rtf = 1e3 / serial
    gain = serial / res[f"batch simulate ({nsim} sims)"]
    print()
    print(f"serial real-time factor {rtf:.1f}x (target >= 5x): {'MET' if rtf >= 5 else 'NOT met'}")
    print(
        f"batch throughput {gain:.1f}x the serial one (target >= 10x): "
        f"{'MET' if gain >= 10 else 'NOT met'}"
    )
    batch = res[f"batch simulate ({nsim} sims)"]
    print(
        f"  batch per sim-step: {batch:.1f} µs = MuJoCo Batch.step in the run {mj_run:.1f} µs "
        f"({mj_run / batch:.0%}) + NumPy step work, logging and set-up {batch - mj_run:.1f} µs"
    )
    print(
        f"  ceiling with free Python work: serial / MuJoCo in the run = {serial / mj_run:.1f}x; "
        f"the bare batch's {infos[best]['threads']} thread(s) got {cores:.1f} of "
        f"{os.cpu_count()} cores"
    )
    if gain < 10:
        why = (
            "MuJoCo alone already costs more than a tenth of a serial step"
            if serial / mj_run < 10
            else "MuJoCo plus the per-step NumPy work (over nsim) exceed a tenth of a serial step"
        )
        print(f"  not met: {why} on this machine now.")
    sl = abs_ratio(duration if args.quick else 3.8, repeat)
    print(
        f"slip control: abs-dry {sl['abs-dry']:.2f} s, brake {sl['brake']:.2f} s of the same "
        f"length: {sl['abs / brake']:.2f}x (target <= 1.5x): "
        f"{'MET' if sl['abs / brake'] <= 1.5 else 'NOT met'}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
