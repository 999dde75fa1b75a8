"""µs per tire step: the law (``TireModel.step``) and its kernel (``TireKernel.step``).

Run: ``.venv/bin/python benchmarks/bench_tire.py [--quick]``.

Rows, all measured in this run: one bare ``np.sin`` on a (4,) array (the machine's
yardstick for NumPy's per-call overhead); the readable law ``TireModel.step``
(``relax_slip`` + ``tire_forces``) and the preallocated kernel ``TireKernel.step`` that
the simulation steps, each on a serial run's ``(1, 4)`` and a 64-simulation batch's
``(64, 4)``. Target: the serial kernel call at most 30 µs (a 5x real-time serial loop
at dt = 1 ms has 200 µs per step for everything, bare ``mj_step`` included).
"""

from __future__ import annotations

import argparse
import timeit

import numpy as np

from models.tire import TireParams
from models.tire_kernel import TireModel

TARGETS = {"TireKernel.step (1, 4)": 30.0}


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
    tm = TireModel(params or TireParams())
    out: dict[str, float] = {}

    def best(fn, n: int) -> float:
        return min(timeit.repeat(fn, number=n, repeat=5)) / n * 1e6

    x4 = _inputs((4,))
    out["np.sin (4,) baseline"] = best(lambda: np.sin(x4[0]), reps)
    for shape, n in (((1, 4), reps), ((64, 4), max(reps // 4, 1))):
        omega, radius, vx, vy, fz, mu = x = _inputs(shape)
        st = tm.initial_state(shape)
        out[f"TireModel.step {shape}"] = best(lambda st=st, x=x: tm.step(st, *x, 1e-3), n)
        ker, f = tm.kernel(shape), np.empty((2, *shape))
        r = float(radius.flat[0])

        def kernel_step(ker=ker, f=f, x=(omega, vx, vy, fz, mu), r=r) -> None:
            o, v, w, z, m = x
            ker.step(o, r, v, w, z, m, 1e-3, out=f)

        out[f"TireKernel.step {shape}"] = best(kernel_step, n)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke run (few repetitions)")
    args = ap.parse_args(argv)
    res = measure(200 if args.quick else 20_000)
    base = res["np.sin (4,) baseline"]
    print(f"{'row':28s} {'us/call':>9s} {'x np.sin':>9s}  target")
    for name, us in res.items():
        tgt = TARGETS.get(name)
        mark = "" if tgt is None else f"<= {tgt:g} us: {'met' if us <= tgt else 'MISSED'}"
        print(f"{name:28s} {us:9.2f} {us / base:9.1f}  {mark}")
    for shape in ("(1, 4)", "(64, 4)"):
        ratio = res[f"TireModel.step {shape}"] / res[f"TireKernel.step {shape}"]
        print(f"kernel speed-up over the law on {shape}: {ratio:.1f}x")
    per = res["TireKernel.step (64, 4)"] / 64
    print(f"(64, 4) kernel: {per:.2f} us per simulation per step")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
