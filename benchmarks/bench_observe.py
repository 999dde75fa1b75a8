"""Throughput of the batched observers: ns per lane-step, against a naive loop.

A *lane-step* is one wheel of one gain setting advanced by one sample. For B settings
(4 B lanes) and N samples, ``ns/lane-step = wall time / (4 B N)``. Measured here:

* ``observe``: the whole :func:`smo.observe` call (stepping, force conversion, streaming
  metrics v2: the low-pass error split, band/hold for t_conv and event recovery, rmse,
  chattering, divergence checks);
* ``core``: the observer stepping alone (``smo.fosmo.run`` / ``smo.sosmo.run`` over
  cache-sized chunks, no metrics);
* ``naive``: a textbook per-setting NumPy loop (``(4,)`` arrays, ``np.sign``, one setting
  at a time), measured in the same run on a few settings (its cost per lane-step does
  not depend on B).

Best of ``--repeat`` runs for B <= 1024 (one run above), with ``observe``, ``core`` and
``naive`` alternating inside each row so that a change of machine load (it is shared)
hits all three; ``metrics`` is ``observe - core``. Peak extra memory of ``observe`` at
the largest B and N by ``tracemalloc``. Usage::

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

COMPILED_NS = 0.7  # compiled-loop figure quoted in issue 3 (not measured here)
TARGET_NS = 10.0
TARGET_SPEEDUP = 150.0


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


def time_observe(traj, gains, repeat: int) -> float:
    """ns per lane-step of the full ``smo.observe`` call."""
    s = best_of(lambda: smo.observe(traj, gains, init="finite-difference"), repeat)
    return s / (4 * gains.n_settings * traj.n) * 1e9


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


def peak_memory(traj, gains) -> float:
    """Peak memory traced during ``observe`` [MB] (trajectory allocated before)."""
    tracemalloc.start()
    tracemalloc.reset_peak()
    smo.observe(traj, gains)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 1e6


def run(
    Bs: Sequence[int], n: int, n_naive: int, repeat: int, mem: bool = True
) -> list[dict[str, float]]:
    """Measure every B and observer; returns one dict per row."""
    traj = make_traj(n)
    traj_naive = make_traj(n_naive)
    smo.observe(traj.slice(0, 600), make_gains("sosmo", 2, traj))  # import + warm-up
    rows = []
    for kind in ("fosmo", "sosmo"):
        g_naive = make_gains(kind, 2, traj_naive)
        for B in Bs:
            g = make_gains(kind, B, traj)
            # the target row (B = 1024) gets the full repeat count; observe, core and
            # the naive loop alternate so that a change of machine load hits all three
            rep = repeat if B <= 1024 else 1
            obs, cor, nai = [], [], []
            for _ in range(rep):
                obs.append(time_observe(traj, g, 1))
                cor.append(time_core(traj, g, 1))
                nai.append(time_naive(traj_naive, g_naive, 2, 1))
            rows.append(
                {
                    "observer": kind,
                    "B": B,
                    "observe_ns": min(obs),
                    "core_ns": min(cor),
                    "naive_ns": min(nai),
                }
            )
    if mem:
        big = max(Bs)
        for kind in ("fosmo", "sosmo"):
            rows.append(
                {
                    "observer": kind,
                    "B": big,
                    "peak_mb": peak_memory(traj, make_gains(kind, big, traj)),
                }
            )
    return rows


def report(rows: list[dict[str, float]], n: int) -> str:
    """The printed table with ratios and target checks."""
    lines = [
        f"N = {n} samples, float64, ns per lane-step (lane = one wheel of one setting)",
        f"{'observer':8s} {'B':>5s} {'observe':>9s} {'core':>8s} {'metrics':>8s} {'naive':>9s} "
        f"{'x naive':>8s} {'core/0.7ns':>10s}",
    ]
    for r in rows:
        if "observe_ns" not in r:
            continue
        lines.append(
            f"{r['observer']:8s} {r['B']:5d} {r['observe_ns']:9.2f} {r['core_ns']:8.2f} "
            f"{r['observe_ns'] - r['core_ns']:8.2f}{'?' if r['observe_ns'] < r['core_ns'] else ' '}"
            f"{r['naive_ns']:9.1f} {r['naive_ns'] / r['observe_ns']:8.0f} "
            f"{r['core_ns'] / COMPILED_NS:10.1f}"
        )
    lines.append(
        "(metrics = observe - core: force conversion, streaming metrics, chunk bookkeeping; "
        "'?' = negative, i.e. timing noise: rerun)"
    )
    lines.append("")
    for r in rows:
        if r.get("B") == 1024 and "observe_ns" in r:
            for col in ("observe_ns", "core_ns"):
                ok_ns = r[col] <= TARGET_NS
                sp = r["naive_ns"] / r[col]
                lines.append(
                    f"target B=1024 {r['observer']} {col[:-3]:7s}: {r[col]:.2f} ns "
                    f"(<= {TARGET_NS:g}: {'met' if ok_ns else 'NOT met'}), {sp:.0f}x naive "
                    f"(>= {TARGET_SPEEDUP:g}x: {'met' if sp >= TARGET_SPEEDUP else 'NOT met'})"
                )
    for r in rows:
        if r.get("B") == 1024 and "observe_ns" in r:
            ob, co = r["observe_ns"], r["core_ns"]
            verdict = (
                "MEETS"
                if ob <= TARGET_NS and r["naive_ns"] / ob >= TARGET_SPEEDUP
                else ("does NOT meet")
            )
            lines.append(
                f"where it stands, {r['observer']} B=1024: the full observe() call {verdict} "
                f"the issue-3 targets: {ob:.1f} ns/lane-step = core {co:.1f} + metrics "
                f"{ob - co:.1f} ({100 * (ob - co) / ob:.0f} % of the call); "
                f"{r['naive_ns'] / ob:.0f}x the naive loop (core alone "
                f"{r['naive_ns'] / co:.0f}x). Meeting 10 ns would leave "
                f"{max(TARGET_NS - co, 0):.1f} ns for the metrics."
            )
    for r in rows:
        if "peak_mb" in r:
            lines.append(
                f"peak memory of observe, {r['observer']}, B={r['B']}, N={n}: "
                f"{r['peak_mb']:.0f} MB "
                f"(one (N, B, 4) float64 history: {r['B'] * 4 * n * 8 / 1e6:.0f} MB; "
                f"target < 200 MB: {'met' if r['peak_mb'] < 200 else 'NOT met'})"
            )
    lines.append(
        f"NumPy overhead: the core is the 'core/0.7ns' column times slower than the "
        f"~{COMPILED_NS} ns/lane-step compiled loop quoted in issue 3 (not measured here)."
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
