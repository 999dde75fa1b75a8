"""µs per ``TireModel.step`` call, beside baselines measured in the same run.

Run: ``.venv/bin/python benchmarks/bench_tire.py [--quick]``.

Rows: the serial simulation's call (shape (4,), scalar fast path), the same law through
the array functions on (4,) (what the fast path replaces), a 64-simulation batch
(64, 4) and, as the machine's yardstick, one bare ``np.sin`` on a (4,) array. Target:
(4,) at most 30 µs per call (a 5x real-time serial loop at dt = 1 ms has 200 µs per
step for everything, bare ``mj_step`` takes ~15 µs).
"""

from __future__ import annotations

import argparse
import timeit

import numpy as np

from models.tire import TireModel, TireParams, relax_slip, tire_forces


def _inputs(shape: tuple[int, ...], seed: int = 0) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    return (
        rng.normal(55.0, 3.0, shape),  # omega [rad/s]
        np.full(shape, 0.29),  # radius [m]
        rng.normal(16.0, 0.5, shape),  # vx [m/s]
        rng.normal(0.0, 0.2, shape),  # vy [m/s]
        rng.uniform(2500.0, 4000.0, shape),  # fz [N]
        np.ones(shape),  # mu
    )


def measure(reps: int, params: TireParams | None = None) -> dict[str, float]:
    """µs per call of each row (best of 5 repeats of ``reps`` calls)."""
    p = params or TireParams()
    tm = TireModel(p)
    out: dict[str, float] = {}

    def best(fn, n: int) -> float:
        return min(timeit.repeat(fn, number=n, repeat=5)) / n * 1e6

    x4 = _inputs((4,))
    st4 = tm.initial_state((4,))
    out["np.sin (4,) baseline"] = best(lambda: np.sin(x4[0]), reps)
    out["TireModel.step (4,)"] = best(lambda: tm.step(st4, *x4, 1e-3), reps)
    k4, a4 = np.zeros(4), np.zeros(4)

    def array_path() -> None:
        k, a = relax_slip(k4, a4, *x4[:4], 1e-3, p)
        tire_forces(k, a, *x4, p)

    out["array functions (4,)"] = best(array_path, reps)
    x64 = _inputs((64, 4))
    st64 = tm.initial_state((64, 4))
    out["TireModel.step (64, 4)"] = best(lambda: tm.step(st64, *x64, 1e-3), max(reps // 4, 1))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke run (few repetitions)")
    args = ap.parse_args(argv)
    res = measure(200 if args.quick else 20_000)
    base = res["np.sin (4,) baseline"]
    print(f"{'row':28s} {'us/call':>9s} {'x np.sin':>9s}  target")
    targets = {"TireModel.step (4,)": 30.0}
    for name, us in res.items():
        tgt = targets.get(name)
        mark = "" if tgt is None else f"<= {tgt:g} us: {'met' if us <= tgt else 'MISSED'}"
        print(f"{name:28s} {us:9.2f} {us / base:9.1f}  {mark}")
    ratio = res["array functions (4,)"] / res["TireModel.step (4,)"]
    print(f"fast path speed-up over the array functions on (4,): {ratio:.1f}x")
    per = res["TireModel.step (64, 4)"] / 64
    print(f"(64, 4): {per:.2f} us per simulation per step")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
