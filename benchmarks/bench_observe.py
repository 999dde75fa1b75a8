"""Throughput of the observers: ns per lane-step, compiled vs NumPy vs a naive loop.

A *lane-step* is one wheel of one gain setting advanced by one sample. For B settings
(4 B lanes) and N samples, ``ns/lane-step = wall time / (4 B N)``. Measured in one run,
for FOSMO and SOSMO (forward Euler), their implicit schemes, the adaptive-gain observers
(``sosmo-adaptive``, ``fosmo-adaptive``, each judged against its fixed-gain observer of
the same run, <= 1.5x) and the Kalman filter:

* ``numba 1t`` / ``numba 2t``: the whole :func:`smo.observe` call on the compiled backend
  (``backend="numba"``, ``threads=1`` / ``2``): set-up, the one-pass kernel (stepping and
  every streaming metric), the metrics frame;
* ``numpy``: the whole call on the NumPy reference path (``backend="numpy"``);
* ``core``: the NumPy observer stepping alone (the core module's ``run`` over
  cache-sized chunks, no metrics);
* ``naive``: a textbook per-setting NumPy loop (``(4,)`` arrays, ``np.sign``, one setting
  at a time), measured on a few settings (its cost per lane-step does not depend on B);
  for the forward-Euler FOSMO and SOSMO only.

The Kalman filter's steady-state gains (one Riccati solve per distinct setting, memoised)
are solved before its timings: they are set-up, not stepping.

Best of ``--repeat`` runs for B <= 1024 (one run above), the variants alternating inside
each row so that a change of machine load (it is shared) hits all of them; the targets
are judged on ratios taken in the same run, and the load average is printed. Peak extra
memory of ``observe`` at the largest B by ``tracemalloc`` (NumPy allocations; the
kernel's own per-block lane state, 16 kB per block in flight, is not traced). Compile
and cache-load times of the kernel are measured in two child processes sharing a fresh
``NUMBA_CACHE_DIR`` (the first compiles every core, the second loads them), so the
project's own cache is left alone.

``--against DIR`` instead times this checkout's ``smo`` against the one in checkout
``DIR`` (e.g. the main branch) in one process, call by call, on both backends (CPU time,
B = 1024): the comparison to trust on a shared machine. Usage::

    .venv/bin/python benchmarks/bench_observe.py            # B up to 4096, N = 1e4
    .venv/bin/python benchmarks/bench_observe.py --quick    # smoke run
    .venv/bin/python benchmarks/bench_observe.py --against ../main
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import smo
from models.synthetic import synthetic
from smo import kalman, registry
from smo.backend import steps
from smo.streaming import chunk_size

ROOT = Path(__file__).resolve().parents[1]
TARGET_NS = 1.5  # whole observe(), numba, 1 thread, B = 1024, float64
TARGET_SPEEDUP = 1000.0  # against the naive per-setting loop
TARGET_THREADS = 1.7  # 2 threads vs 1
TARGET_MB = 200.0  # peak memory at B = 4096
TARGET_IMPLICIT = 1.5  # implicit scheme vs forward Euler, per lane-step, same backend
TARGET_ADAPTIVE = 1.5  # adaptive-gain SOSMO vs fixed SOSMO, per lane-step, same backend
TARGET_FEEDFORWARD = 1.1  # the feedforward form vs its plain twin, per lane-step (issue 29)

#: benchmarked cases: every registered estimator, name -> (observer, scheme, form)
CASES: dict[str, tuple[str, str, str]] = {
    e.name: (e.kind, e.scheme, e.form) for e in registry.ESTIMATORS
}
#: the case each case is judged against (same run, same backend) and the target ratio
BASELINES: dict[str, tuple[str, float]] = {
    "fosmo-implicit": ("fosmo", TARGET_IMPLICIT),
    "sosmo-implicit": ("sosmo", TARGET_IMPLICIT),
    "sosmo-adaptive": ("sosmo", TARGET_ADAPTIVE),
    "sosmo-adaptive-implicit": ("sosmo-implicit", TARGET_ADAPTIVE),
    "fosmo-adaptive": ("fosmo", TARGET_ADAPTIVE),
    # the feedforward form: one more load and add per lane-step than its plain twin
    **{e.name: (e.plain.name, TARGET_FEEDFORWARD) for e in registry.ESTIMATORS if e.feedforward},
}
#: the estimators the naive per-setting loop is written for (:func:`naive_setting`)
NAIVE = ("fosmo", "sosmo")


def make_traj(n: int, dt: float = 1e-3):
    """Sine-force synthetic trajectory with ``n`` samples."""
    return synthetic("sine", duration=(n - 1) * dt, dt=dt, fx=300.0, fx_offset=100.0, freq=1.0)


def _fosmo(rng, B, traj):
    U = -traj.radius / traj.inertia
    return smo.FOSMOGains.from_damping(
        rng.uniform(2, 6, (B, 1)), rng.uniform(100, 300, (B, 1)), rng.uniform(0.7, 2, (B, 1)), U
    )


def _sosmo(rng, B, traj):
    return smo.SOSMOGains(
        alpha=rng.uniform(10, 40, (B, 1)), beta=rng.uniform(200, 400, (B, 1)), tau=0.05
    )


def _sosmo_adaptive(rng, B, traj):
    lo = rng.uniform(2, 10, (B, 1))
    return smo.AdaptiveSOSMOGains(
        alpha_min=lo, alpha_max=lo + rng.uniform(20, 200, (B, 1)),
        rate=rng.uniform(300, 3000, (B, 1)), eps=rng.uniform(2, 6, (B, 1)), lam=50.0,
        mu=rng.uniform(1e-4, 1e-2, (B, 1)), tau=0.05,
    )  # fmt: skip


def _fosmo_adaptive(rng, B, traj):
    lo = rng.uniform(0.5, 3, (B, 1))
    return smo.AdaptiveFOSMOGains(
        lambda1_min=lo, lambda1_max=lo * rng.uniform(2, 20, (B, 1)),
        r21=rng.uniform(30, 120, (B, 1)), zeta=rng.uniform(0.7, 2, (B, 1)),
        rate=rng.uniform(1e3, 1e5, (B, 1)), mu=rng.uniform(1e-3, 3e-2, (B, 1)),
    )  # fmt: skip


def _kalman(rng, B, traj):
    return smo.KalmanGains(q=10.0 ** rng.uniform(4, 7, (B, 1)), r=1e-9)


#: random, sane gains of each observer kind of the registry (``tests/test_registry.py``
#: checks that every kind has one)
GAIN_MAKERS = {
    "fosmo": _fosmo,
    "sosmo": _sosmo,
    "sosmo-adaptive": _sosmo_adaptive,
    "fosmo-adaptive": _fosmo_adaptive,
    "kalman": _kalman,
}


def make_gains(kind: str, B: int, traj, seed: int = 0):
    """B random, sane gain settings of one observer (the same for both schemes)."""
    return GAIN_MAKERS[kind](np.random.default_rng(seed), B, traj)


def best_of(fn, repeat: int) -> float:
    """Smallest wall time of ``repeat`` calls [s]."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def time_observe(
    traj, gains, scheme: str, backend: str = "numpy", threads=None, form: str = "plain"
) -> float:
    """ns per lane-step of one full ``smo.observe`` call on one backend."""
    kw = {"init": "finite-difference", "backend": backend, "threads": threads, "scheme": scheme}
    kw["form"] = form
    s = best_of(lambda: smo.observe(traj, gains, **kw), 1)
    return s / (4 * gains.n_settings * traj.n) * 1e9


def numba_threads() -> int:
    """Threads the compiled backend may use (0: numba not installed)."""
    try:
        from smo import kernel
    except ImportError:
        return 0
    return kernel.max_threads()


_FIRST_CALL = """
import json, sys, time
t0 = time.perf_counter()
import smo
from models.synthetic import synthetic
sys.path.insert(0, {bench!r})
from bench_observe import CASES, make_gains
traj = synthetic("sine", duration=0.6, dt=1e-3, fx=300.0, fx_offset=100.0, freq=1.0)
smo.observe(traj, make_gains("fosmo", 2, traj), backend="numpy")  # imports
out = {{"import": time.perf_counter() - t0}}
for label, (kind, scheme, form) in CASES.items():
    t = time.perf_counter()
    smo.observe(traj, make_gains(kind, 2, traj), scheme=scheme, form=form, backend="numba")
    out[label] = time.perf_counter() - t
print(json.dumps(out))
"""


def first_calls() -> dict[str, dict[str, float]]:
    """Wall time [s] of the first compiled call per case in a fresh process: ``compile``
    with an empty ``NUMBA_CACHE_DIR``, ``load`` from the cache that run wrote (the first
    case of each includes numba's own start-up)."""
    code = _FIRST_CALL.format(bench=str(Path(__file__).parent))
    out = {}
    with tempfile.TemporaryDirectory() as d:
        env = {**os.environ, "NUMBA_CACHE_DIR": d, "PYTHONPATH": str(ROOT)}
        for what in ("compile", "load"):
            r = subprocess.run(
                [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
            )
            out[what] = json.loads(r.stdout.strip().splitlines()[-1])
    return out


def time_core(traj, gains, kind: str, scheme: str, repeat: int) -> float:
    """ns per lane-step of the NumPy stepping alone, chunked as ``observe`` does."""
    B = gains.n_settings
    est = registry.estimator(kind, scheme)
    U = -traj.radius / traj.inertia
    C = chunk_size(None, 4 * B, 500)
    inp = np.zeros((traj.n - 1, 2, 4, 1))
    inp[:, 0, :, 0] = -np.diff(traj.phi, axis=0)
    inp[:, 1, :, 0] = traj.dt * (traj.drive_torque - traj.brake_torque)[:-1] / traj.inertia

    def go() -> None:
        p = est.prescale(gains, U, traj.dt, B)
        S = np.zeros((C + 1, len(est.states), 4, B))
        if est.adaptive:
            S[0, 3] = p.g_lo
        for c0 in range(0, traj.n - 1, C):
            n = min(C, traj.n - 1 - c0)
            steps(est, p, S, inp[c0 : c0 + n])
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
        if isinstance(gains, smo.FOSMOGains):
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


def peak_memory(traj, gains, scheme: str, backend: str) -> float:
    """Peak memory traced during ``observe`` [MB] (trajectory allocated before)."""
    tracemalloc.start()
    tracemalloc.reset_peak()
    smo.observe(traj, gains, backend=backend, scheme=scheme)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak / 1e6


def run(
    Bs: Sequence[int],
    n: int,
    n_naive: int,
    repeat: int,
    cases: Sequence[str] = tuple(CASES),
    mem: bool = True,
    first: bool = True,
) -> list[dict]:
    """Measure every case and B; returns one dict per row (``first``: also the cold
    compile and the cache load in fresh processes, :func:`first_calls`, ~10 s)."""
    traj = make_traj(n)
    traj_naive = make_traj(n_naive)
    nt = numba_threads()
    rows: list[dict] = [{"load_before": os.getloadavg()[0]}]
    if nt and first:
        rows.append({"first_call_s": first_calls()})
        for label in cases:  # compile or load outside the timings
            kind, scheme, form = CASES[label]
            g = make_gains(kind, 2, traj)
            smo.observe(traj.slice(0, 600), g, backend="numba", scheme=scheme, form=form)
    smo.observe(traj.slice(0, 600), make_gains("sosmo", 2, traj), backend="numpy")  # imports
    for label in cases:
        kind, scheme, form = CASES[label]
        naive = label in NAIVE
        g_naive = make_gains(kind, 2, traj_naive)
        for B in Bs:
            g = make_gains(kind, B, traj)
            if isinstance(g, smo.KalmanGains):  # solve (and memoise) the Riccati gains first
                kalman.prescale(g, -traj.radius / traj.inertia, traj.dt, B)
            rep = repeat if B <= 1024 else 1
            t: dict[str, list[float]] = {k: [] for k in ("numba1", "numba2", "numpy", "core")}
            t["naive"] = []
            for _ in range(rep):  # alternate: a change of machine load hits every variant
                if nt:
                    t["numba1"].append(time_observe(traj, g, scheme, "numba", 1, form))
                    if nt >= 2:
                        t["numba2"].append(time_observe(traj, g, scheme, "numba", 2, form))
                t["numpy"].append(time_observe(traj, g, scheme, "numpy", form=form))
                t["core"].append(time_core(traj, g, kind, scheme, 1))
                if naive:
                    t["naive"].append(time_naive(traj_naive, g_naive, 2, 1))
            row = {"observer": label, "B": B}
            row.update({f"{k}_ns": min(v) if v else float("nan") for k, v in t.items()})
            rows.append(row)
    if mem:
        big = max(Bs)
        for label in cases:
            kind, scheme, _ = CASES[label]
            g = make_gains(kind, big, traj)  # (Kalman gains memoised by the timing rows)
            for backend in ("numba", "numpy") if nt else ("numpy",):
                rows.append(
                    {
                        "observer": label,
                        "B": big,
                        "backend": backend,
                        "peak_mb": peak_memory(traj, g, scheme, backend),
                    }
                )
    rows.append({"load_after": os.getloadavg()[0]})
    return rows


def _met(ok: bool) -> str:
    return "met" if ok else "NOT met"


def _rows(rows: list[dict], key: str) -> list[dict]:
    return [r for r in rows if key in r]


def report(rows: list[dict], n: int) -> str:
    """The printed table with ratios and where each figure stands against the targets."""
    lines = []
    load = [r[k] for r in rows for k in ("load_before", "load_after") if k in r]
    for r in _rows(rows, "first_call_s"):
        fc = r["first_call_s"]
        for what in ("compile", "load"):
            lines.append(
                f"first compiled call per case, fresh process, {what} "
                f"({'empty' if what == 'compile' else 'warm'} numba cache; the first case "
                "includes numba's start-up): "
                + ", ".join(f"{k} {v:.2f} s" for k, v in fc[what].items() if k != "import")
            )
    lines += [
        f"N = {n} samples, float64, wall ns per lane-step (lane = one wheel of one setting); "
        f"the machine is shared (load average {' -> '.join(f'{x:.1f}' for x in load)} on "
        f"{os.cpu_count()} cores): absolute figures are noisy, ratios are from the same run",
        f"{'observer':15s} {'B':>5s} {'numba 1t':>9s} {'numba 2t':>9s} {'numpy':>8s} "
        f"{'core':>7s} {'naive':>8s} {'2t/1t':>6s} {'numpy/nb':>8s} {'naive/nb':>9s}",
    ]
    for r in _rows(rows, "numpy_ns"):
        n1, n2 = r["numba1_ns"], r["numba2_ns"]
        lines.append(
            f"{r['observer']:15s} {r['B']:5d} {n1:9.2f} {n2:9.2f} {r['numpy_ns']:8.2f} "
            f"{r['core_ns']:7.2f} {r['naive_ns']:8.1f} {n1 / n2:6.2f} "
            f"{r['numpy_ns'] / n1:8.1f} {r['naive_ns'] / n1:9.0f}"
        )
    lines += ["", "targets (issue 9), B = 1024:"]
    at = {r["observer"]: r for r in _rows(rows, "numpy_ns") if r["B"] == 1024}
    for label, r in at.items():
        n1, n2, nv = r["numba1_ns"], r["numba2_ns"], r["naive_ns"]
        parts = [
            f"numba 1 thread {n1:.2f} ns/lane-step (<= {TARGET_NS:g}: {_met(n1 <= TARGET_NS)})",
            f"2 threads {n1 / n2:.2f}x 1 thread (>= {TARGET_THREADS:g}x: "
            f"{_met(n1 / n2 >= TARGET_THREADS)})",
        ]
        if np.isfinite(nv):
            parts.append(
                f"{nv / n1:.0f}x the naive loop (>= {TARGET_SPEEDUP:g}x: "
                f"{_met(nv / n1 >= TARGET_SPEEDUP)})"
            )
        base, target = BASELINES.get(label, ("", 0.0))
        ref = at.get(base)
        if ref is not None:
            rn, rp = n1 / ref["numba1_ns"], r["numpy_ns"] / ref["numpy_ns"]
            parts.append(
                f"vs {base} ({CASES[base][1]}) {rn:.2f}x on numba, {rp:.2f}x on NumPy (<= "
                f"{target:g}x: {_met(rn <= target)}, {_met(rp <= target)})"
            )
        parts.append(f"NumPy path {r['numpy_ns']:.1f} ns ({r['numpy_ns'] / n1:.0f}x slower)")
        lines.append(f"  {label}: " + "; ".join(parts))
    for r in _rows(rows, "peak_mb"):
        lines.append(
            f"  peak memory of observe, {r['observer']}, {r['backend']}, B={r['B']}, N={n}: "
            f"{r['peak_mb']:.0f} MB (one (N, B, 4) float64 history would be "
            f"{r['B'] * 4 * n * 8 / 1e6:.0f} MB; < {TARGET_MB:g} MB: "
            f"{_met(r['peak_mb'] < TARGET_MB)})"
        )
    return "\n".join(lines)


def against(other: str, B: int, n: int, repeat: int, cases: Sequence[str]) -> str:
    """This checkout's ``smo`` against another checkout's in one process, alternating
    call by call (the machine's load hits both alike): ns per lane-step of the whole
    ``observe`` on each backend, best of ``repeat``, in CPU time of this process.

    The other checkout's ``smo`` package is copied to a temporary folder as
    ``smo_against`` (its relative imports follow; ``models`` is this checkout's).
    """
    import importlib
    import shutil

    src = Path(other).resolve() / "smo"
    if not (src / "__init__.py").is_file():
        raise SystemExit(f"--against {other}: no smo package there")
    tmp = tempfile.mkdtemp(prefix="smo-against-")
    shutil.copytree(src, Path(tmp) / "smo_against", ignore=shutil.ignore_patterns("__pycache__"))
    sys.path.insert(0, tmp)
    theirs = importlib.import_module("smo_against")
    try:  # its (observer, scheme) pairs: its registry, or before one its backend's CORES
        reg = importlib.import_module("smo_against.registry")
        their_cores = {(e.kind, e.scheme) for e in reg.ESTIMATORS}
        their_forms = getattr(reg, "FORMS", ("plain",))
    except ImportError:
        their_forms = ("plain",)
        try:
            their_cores = set(importlib.import_module("smo_against.backend").CORES)
        except ImportError:  # older than smo.backend: every one
            their_cores = {(k, s) for k, s, _ in CASES.values()}
    traj = make_traj(n)
    lines = [f"{'observer':15s} {'backend':8s} {'this':>8s} {'other':>8s} {'this/other':>10s}"]
    backends = ("numba", "numpy") if numba_threads() else ("numpy",)
    for label in cases:
        kind, scheme, form = CASES[label]
        ours_g = make_gains(kind, B, traj)
        known = (kind, scheme) in their_cores and form in their_forms
        if not hasattr(theirs, type(ours_g).__name__) or not known:
            lines.append(f"{label:15s} (not in {other})")
            continue
        their_g = getattr(theirs, type(ours_g).__name__)(
            **{f: getattr(ours_g, f) for f in ours_g.fields}
        )
        for backend in backends:
            kw = {"backend": backend, "scheme": scheme, "init": "finite-difference"}
            kw["threads"] = 1 if backend == "numba" else None
            best = {"this": float("inf"), "other": float("inf")}
            for pkg, g in ((smo, ours_g), (theirs, their_g)):  # compile / import first
                pkg.observe(traj.slice(0, 600), g.take([0, 1]), **kw)
            for _ in range(repeat):
                for key, pkg, g in (("other", theirs, their_g), ("this", smo, ours_g)):
                    t0 = time.process_time()
                    pkg.observe(traj, g, **kw)
                    ns = (time.process_time() - t0) / (4 * B * n) * 1e9
                    best[key] = min(best[key], ns)
            lines.append(
                f"{label:15s} {backend:8s} {best['this']:8.2f} {best['other']:8.2f} "
                f"{best['this'] / best['other']:10.3f}"
            )
    head = f"this checkout against {other}, B = {B}, N = {n}, CPU ns per lane-step, best of "
    return head + f"{repeat} (load average {os.getloadavg()[0]:.1f})\n" + "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small smoke run")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    ap.add_argument(
        "--cases", default=",".join(CASES), help=f"comma-separated subset of {', '.join(CASES)}"
    )
    ap.add_argument(
        "--against",
        metavar="DIR",
        help="compare with the smo package of another checkout DIR in one process "
        "(B = 1024, alternating calls) instead of the full table",
    )
    a = ap.parse_args(argv)
    cases = [c for c in a.cases.split(",") if c]
    bad = [c for c in cases if c not in CASES]
    if bad:
        ap.error(f"unknown case(s) {', '.join(bad)}; valid: {', '.join(CASES)}")
    if a.against:
        n = 2001 if a.quick else 10001
        print(against(a.against, 1024, n, 2 if a.quick else max(a.repeat, 5), cases))
        return 0
    if a.quick:
        Bs, n, n_naive, repeat = (1, 64, 1024), 2001, 301, 1
    else:
        Bs, n, n_naive, repeat = (1, 64, 256, 1024, 4096), 10001, 2001, a.repeat
    rows = run(Bs, n, n_naive, repeat, cases)
    print(report(rows, n))
    return 0


if __name__ == "__main__":
    sys.exit(main())
