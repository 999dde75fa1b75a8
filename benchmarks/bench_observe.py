"""Throughput of the observers: ns per lane-step, compiled vs NumPy vs a naive loop.

A *lane-step* is one wheel of one gain setting advanced by one sample. For B settings
(4 B lanes) and N samples, ``ns/lane-step = wall time / (4 B N)``. Measured in one run:

* ``numba 1t`` / ``numba 2t``: the whole :func:`smo.observe` call on the compiled backend
  (``backend="numba"``, ``threads=1`` / ``2``): set-up, the one-pass kernel (stepping and
  every streaming metric), the metrics frame;
* ``numpy``: the whole call on the NumPy reference path (``backend="numpy"``);
* ``core``: the NumPy observer stepping alone (``smo.fosmo.run`` / ``smo.sosmo.run`` over
  cache-sized chunks, no metrics);
* ``naive``: a textbook per-setting NumPy loop (``(4,)`` arrays, ``np.sign``, one setting
  at a time), measured on a few settings (its cost per lane-step does not depend on B).

Best of ``--repeat`` runs for B <= 1024 (one run above), the variants alternating inside
each row so that a change of machine load (it is shared) hits all of them; the targets
are judged on ratios taken in the same run. Peak extra memory of ``observe`` at the
largest B by ``tracemalloc`` (NumPy allocations; the kernel's own per-block lane state,
a few kB per block in flight, is not traced). The first call (compile or load of the
on-disk cache) is timed separately. Usage::

    .venv/bin/python benchmarks/bench_observe.py            # B up to 4096, N = 1e4
    .venv/bin/python benchmarks/bench_observe.py --quick    # smoke run
"""

from __future__ import annotations

import argparse
import sys
import time
import tracemalloc
from collections.abc import Sequence

import numpy as np

import smo
from models.synthetic import synthetic
from smo import fosmo, sosmo
from smo.streaming import chunk_size

TARGET_NS = 1.5  # whole observe(), numba, 1 thread, B = 1024, float64
TARGET_SPEEDUP = 1000.0  # against the naive per-setting loop
TARGET_THREADS = 1.7  # 2 threads vs 1
TARGET_MB = 200.0  # peak memory at B = 4096


def make_traj(n: int, dt: float = 1e-3):
    """Sine-force synthetic trajectory with ``n`` samples."""
    return synthetic("sine", duration=(n - 1) * dt, dt=dt, fx=300.0, fx_offset=100.0, freq=1.0)


def make_gains(kind: str, B: int, traj, seed: int = 0):
    """B random, sane gain settings of one observer."""
    rng = np.random.default_rng(seed)
    if kind == "fosmo":
        U = -traj.radius / traj.inertia
        return smo.FOSMOGains.from_damping(
            rng.uniform(2, 6, (B, 1)), rng.uniform(100, 300, (B, 1)), rng.uniform(0.7, 2, (B, 1)), U
        )
    return smo.SOSMOGains(
        alpha=rng.uniform(10, 40, (B, 1)), beta=rng.uniform(200, 400, (B, 1)), tau=0.05
    )


def best_of(fn, repeat: int) -> float:
    """Smallest wall time of ``repeat`` calls [s]."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def time_observe(traj, gains, repeat: int, backend: str = "numpy", threads=None) -> float:
    """ns per lane-step of the full ``smo.observe`` call on one backend."""
    kw = {"init": "finite-difference", "backend": backend, "threads": threads}
    s = best_of(lambda: smo.observe(traj, gains, **kw), repeat)
    return s / (4 * gains.n_settings * traj.n) * 1e9


def numba_threads() -> int:
    """Threads the compiled backend may use (0: numba not installed)."""
    try:
        from smo import kernel
    except ImportError:
        return 0
    return kernel.max_threads()


def first_call(traj) -> dict[str, float]:
    """Wall time [s] of the first compiled call per observer in this process (disk-cache
    load, or compile when the cache is cold)."""
    out = {}
    for kind in ("fosmo", "sosmo"):
        t0 = time.perf_counter()
        smo.observe(traj.slice(0, 600), make_gains(kind, 2, traj), backend="numba")
        out[kind] = time.perf_counter() - t0
    return out


def time_core(traj, gains, repeat: int) -> float:
    """ns per lane-step of the stepping alone, chunked as ``observe`` does."""
    B = gains.n_settings
    core = fosmo if gains.kind == "fosmo" else sosmo
    U = -traj.radius / traj.inertia
    C = chunk_size(None, 4 * B, 500)
    inp = np.zeros((traj.n - 1, 2, 4, 1))
    inp[:, 0, :, 0] = -np.diff(traj.phi, axis=0)
    inp[:, 1, :, 0] = traj.dt * (traj.drive_torque - traj.brake_torque)[:-1] / traj.inertia

    def go() -> None:
        p = core.prescale(gains, U, traj.dt, B)
        S = np.zeros((C + 1, 3, 4, B))
        for c0 in range(0, traj.n - 1, C):
            n = min(C, traj.n - 1 - c0)
            core.run(p, S, inp[c0 : c0 + n])
            S[0] = S[n]

    return best_of(go, repeat) / (4 * B * (traj.n - 1)) * 1e9


def naive_setting(traj, gains, b: int) -> np.ndarray:
    """Textbook NumPy loop for setting ``b``: ``(4,)`` arrays, ``np.sign``, forward Euler.

    (``np.sign(0) = 0``, so its first step differs from ``smo``'s sign(+0) = +1; it is a
    timing baseline, not a reference.)"""
    g = {k: v[b] for k, v in gains.broadcast().items()}
    dt, y = traj.dt, traj.phi
    U = -traj.radius / traj.inertia
    f = (traj.drive_torque - traj.brake_torque) / traj.inertia
    x1, x2, x3 = y[0].copy(), np.zeros(4), np.zeros(4)
    out = np.empty((traj.n, 4))
    for k in range(traj.n - 1):
        out[k] = x3
        e = x1 - y[k]
        s = np.sign(e)
        if gains.kind == "fosmo":
            x1, x2, x3 = (
                x1 + dt * (x2 - g["lambda1"] * s),
                x2 + dt * (f[k] + U * x3 - g["lambda2"] * s),
                x3 - dt * g["lambda3"] * s,
            )
        else:
            z2 = -g["beta"] * s
            x1 = x1 + dt * (x2 - g["alpha"] * np.sqrt(np.abs(e)) * s)
            x2 = x2 + dt * (f[k] + z2)
            a = np.exp(-dt / g["tau"])
            x3 = a * x3 + (1 - a) * z2 / U
    return out


def time_naive(traj, gains, n_settings: int, repeat: int) -> float:
    """ns per lane-step of the naive loop over ``n_settings`` settings."""
    k = min(n_settings, gains.n_settings)
    s = best_of(lambda: [naive_setting(traj, gains, b) for b in range(k)], repeat)
    return s / (4 * k * traj.n) * 1e9


def peak_memory(traj, gains, backend: str) -> float:
    """Peak memory traced during ``observe`` [MB] (trajectory allocated before)."""
    tracemalloc.start()
    tracemalloc.reset_peak()
    smo.observe(traj, gains, backend=backend)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 1e6


def run(
    Bs: Sequence[int], n: int, n_naive: int, repeat: int, mem: bool = True
) -> list[dict[str, float]]:
    """Measure every B and observer; returns one dict per row."""
    traj = make_traj(n)
    traj_naive = make_traj(n_naive)
    smo.observe(traj.slice(0, 600), make_gains("sosmo", 2, traj), backend="numpy")  # imports
    nt = numba_threads()
    rows: list[dict] = []
    if nt:
        rows.append({"first_call_s": first_call(traj)})
    for kind in ("fosmo", "sosmo"):
        g_naive = make_gains(kind, 2, traj_naive)
        for B in Bs:
            g = make_gains(kind, B, traj)
            rep = repeat if B <= 1024 else 1
            t: dict[str, list[float]] = {"numba1": [], "numba2": [], "numpy": [], "core": []}
            t["naive"] = []
            for _ in range(rep):  # alternate: a change of machine load hits every variant
                if nt:
                    t["numba1"].append(time_observe(traj, g, 1, "numba", 1))
                    if nt >= 2:
                        t["numba2"].append(time_observe(traj, g, 1, "numba", 2))
                t["numpy"].append(time_observe(traj, g, 1, "numpy"))
                t["core"].append(time_core(traj, g, 1))
                t["naive"].append(time_naive(traj_naive, g_naive, 2, 1))
            row = {"observer": kind, "B": B}
            row.update({f"{k}_ns": min(v) if v else float("nan") for k, v in t.items()})
            rows.append(row)
    if mem:
        big = max(Bs)
        for kind in ("fosmo", "sosmo"):
            g = make_gains(kind, big, traj)
            for backend in ("numba", "numpy") if nt else ("numpy",):
                rows.append(
                    {
                        "observer": kind,
                        "B": big,
                        "backend": backend,
                        "peak_mb": peak_memory(traj, g, backend),
                    }
                )
    return rows


def _met(ok: bool) -> str:
    return "met" if ok else "NOT met"


def report(rows: list[dict[str, float]], n: int) -> str:
    """The printed table with ratios and where each figure stands against the targets."""
    lines = []
    for r in rows:
        if "first_call_s" in r:
            fc = r["first_call_s"]
            lines.append(
                "first compiled call in this process (disk-cache load, or compile if cold): "
                + ", ".join(f"{k} {v:.2f} s" for k, v in fc.items())
            )
    lines += [
        f"N = {n} samples, float64, wall ns per lane-step (lane = one wheel of one setting); "
        "the machine is shared: absolute figures are noisy, ratios are from the same run",
        f"{'observer':8s} {'B':>5s} {'numba 1t':>9s} {'numba 2t':>9s} {'numpy':>8s} "
        f"{'core':>7s} {'naive':>8s} {'2t/1t':>6s} {'numpy/nb':>8s} {'naive/nb':>9s}",
    ]
    for r in rows:
        if "numpy_ns" not in r:
            continue
        n1, n2 = r["numba1_ns"], r["numba2_ns"]
        lines.append(
            f"{r['observer']:8s} {r['B']:5d} {n1:9.2f} {n2:9.2f} {r['numpy_ns']:8.2f} "
            f"{r['core_ns']:7.2f} {r['naive_ns']:8.1f} {n1 / n2:6.2f} "
            f"{r['numpy_ns'] / n1:8.1f} {r['naive_ns'] / n1:9.0f}"
        )
    lines.append("")
    for r in rows:
        if r.get("B") == 1024 and "numpy_ns" in r:
            n1, n2, nv = r["numba1_ns"], r["numba2_ns"], r["naive_ns"]
            lines.append(
                f"target B=1024 {r['observer']}: numba 1 thread {n1:.2f} ns/lane-step "
                f"(<= {TARGET_NS:g}: {_met(n1 <= TARGET_NS)}); {nv / n1:.0f}x the naive loop "
                f"(>= {TARGET_SPEEDUP:g}x: {_met(nv / n1 >= TARGET_SPEEDUP)}); 2 threads "
                f"{n1 / n2:.2f}x 1 thread (>= {TARGET_THREADS:g}x: "
                f"{_met(n1 / n2 >= TARGET_THREADS)}); NumPy path {r['numpy_ns']:.1f} ns "
                f"({r['numpy_ns'] / n1:.0f}x slower)"
            )
    for r in rows:
        if "peak_mb" in r:
            lines.append(
                f"peak memory of observe, {r['observer']}, {r['backend']}, B={r['B']}, "
                f"N={n}: {r['peak_mb']:.0f} MB (one (N, B, 4) float64 history would be "
                f"{r['B'] * 4 * n * 8 / 1e6:.0f} MB; target < {TARGET_MB:g} MB: "
                f"{_met(r['peak_mb'] < TARGET_MB)})"
            )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small smoke run")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    a = ap.parse_args(argv)
    if a.quick:
        Bs, n, n_naive, repeat = (1, 64, 1024), 2001, 301, 1
    else:
        Bs, n, n_naive, repeat = (1, 64, 256, 1024, 4096), 10001, 2001, a.repeat
    rows = run(Bs, n, n_naive, repeat)
    print(report(rows, n))
    return 0


if __name__ == "__main__":
    sys.exit(main())
