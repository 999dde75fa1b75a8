"""Issue 9: a persisted 2000-trial study on chicane-60 + chicane-80, numba vs NumPy vs naive.

    .venv/bin/python benchmarks/bench_tune_backends.py   # 2000 trials, chicane-60 + chicane-80
    .venv/bin/python benchmarks/bench_tune_backends.py --quick   # smoke run

Paths measured in the same run (same scenarios, NSGA-II, journal file storage):

* ``batched``: ``tuning.search.run_study`` -- ask a population of ``--batch`` trials,
  one ``smo.observe`` call per scenario for the whole population, tell; journal file
  through ``tuning.storage.SyncOnFinishBackend`` (fsync only for finishing records,
  flock lock);
* ``naive``: ``study.optimize(objective, n_trials)`` on Optuna's stock
  ``JournalFileBackend``, the objective evaluating one setting per call (one
  ``smo.observe`` call per scenario and trial), the same constraints;
* breakdown rows: the batched loop on in-memory storage and on Optuna's stock journal
  backend, and, inside the smo-tune run, the time spent in the batched objective vs in
  Optuna and the storage, to show where the time goes;
* backends: the rows above run on ``--backend`` (default ``numba``, the compiled kernel);
  the persisted smo-tune study is run again on every other backend of ``--compare``
  (default ``numpy``, the reference path the tuning ran on before the kernel), selected
  through ``$SMO_TUNE_BACKEND`` (what ``observe(backend="auto")`` honours), so the tuning
  code is unchanged. Each backend is warmed up (compiled or loaded) before it is timed.

Targets: issue 4, batched persisted 2000-trial study <= 60 s and >= 20x the naive
trials/s; issue 9, the compiled backend >= 2x the NumPy backend's trials/s on it.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


@contextlib.contextmanager
def backend(name: str):
    """``smo.observe(backend="auto")`` runs ``name`` inside (via ``$SMO_TUNE_BACKEND``)."""
    old = os.environ.get("SMO_TUNE_BACKEND")
    os.environ["SMO_TUNE_BACKEND"] = name
    try:
        yield
    finally:
        if old is None:
            del os.environ["SMO_TUNE_BACKEND"]
        else:
            os.environ["SMO_TUNE_BACKEND"] = old


def scenarios(quick: bool) -> dict:
    """Ground truth: the paper's chicanes (cached by ``models.simulate``), or for
    ``--quick`` two 2 s synthetic runs shaped like them."""
    if not quick:
        from tuning.objective import load_scenarios

        return load_scenarios(["chicane-60", "chicane-80"])
    from models.synthetic import synthetic

    out = {}
    for kmh, base in ((60, 130.0), (80, 165.0)):

        def fx(t, base=base):
            front = (t >= 0.02) * (base + 0.15 * base * np.sin(2 * np.pi * 0.3 * t))
            return np.stack([front, front, 0 * t, 0 * t], axis=1)

        out[f"syn-{kmh}"] = synthetic(
            fx, duration=2.0, omega0=kmh / 3.6 / 0.29, fz=[3436.0, 3436.0, 2449.0, 2449.0]
        )
    return out


def measure_batched(
    trajs: dict,
    n: int,
    storage: str,
    *,
    batch: int = 100,
    observer: str = "fosmo",
    stock_journal: bool = False,
) -> tuple[float, float]:
    """``(total, observer)`` seconds for a fresh ``run_study`` of ``n`` trials on
    ``storage``; ``observer`` is the time spent inside the batched objective."""
    from tuning import objective, search
    from tuning.study import StudyConfig

    cfg = StudyConfig(
        observer=observer, scenarios=tuple(trajs), storage=storage, batch=batch, study_name="bench"
    )
    spent = [0.0]
    real_call = objective.Evaluator.__call__

    def timed(self, settings):
        t = time.perf_counter()
        try:
            return real_call(self, settings)
        finally:
            spent[0] += time.perf_counter() - t

    real_open = search.open_storage  # the name run_study calls (from tuning.storage)

    def stock(spec, *, default=None):  # Optuna's own backend: fsync per record, symlink lock
        import optuna

        be = optuna.storages.journal.JournalFileBackend(str(spec))
        return optuna.storages.JournalStorage(be), str(spec)

    objective.Evaluator.__call__ = timed
    if stock_journal:
        search.open_storage = stock
    try:
        t0 = time.perf_counter()
        search.run_study(cfg, n, trajectories=trajs)
        return time.perf_counter() - t0, spent[0]
    finally:
        objective.Evaluator.__call__ = real_call
        search.open_storage = real_open


def measure_naive(trajs: dict, n: int, storage_path: str, *, observer: str = "fosmo") -> float:
    """Seconds for ``study.optimize(objective, n)``, one setting per objective call."""
    import optuna

    from tuning.objective import CONSTRAINTS, OBJECTIVES, Evaluator
    from tuning.space import SearchSpace, settings_from_params

    space = SearchSpace.default(observer)
    ev = Evaluator(space, trajs)
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(storage_path)
    )
    study = optuna.create_study(
        storage=storage,
        directions=["minimize", "minimize"],
        sampler=optuna.samplers.NSGAIISampler(seed=0),
    )

    def objective(trial):
        row = ev(settings_from_params(space, [space.suggest(trial)])).iloc[0]
        for c in CONSTRAINTS:
            trial.set_constraint(c, row[f"c_{c}"])
        return tuple(row[o] for o in OBJECTIVES)

    t0 = time.perf_counter()
    study.optimize(objective, n_trials=n)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke run (small, synthetic)")
    ap.add_argument("--trials", type=int, default=None, help="batched study size (2000)")
    ap.add_argument("--naive-trials", type=int, default=None, help="naive loop size (60)")
    ap.add_argument("--batch", type=int, default=100, help="trials per batch (100, the default)")
    ap.add_argument("--observer", default="fosmo", choices=("fosmo", "sosmo"))
    ap.add_argument(
        "--backend", default="numba", choices=("numba", "numpy"), help="observe backend (numba)"
    )
    ap.add_argument(
        "--compare", default="numpy", help="other backends for the persisted study (numpy; '')"
    )
    args = ap.parse_args(argv)
    others = [b for b in args.compare.split(",") if b and b != args.backend]
    bad = [b for b in others if b not in ("numba", "numpy")]
    if bad:
        ap.error(f"unknown backend(s) {', '.join(bad)}; valid: numba, numpy")
    warnings.filterwarnings("ignore")
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    n = args.trials or (200 if args.quick else 2000)
    n_naive = args.naive_trials or (20 if args.quick else 60)
    trajs = scenarios(args.quick)
    samples = sum(t.n for t in trajs.values())
    print(
        f"scenarios: {', '.join(trajs)} ({samples} samples in all); observer "
        f"{args.observer}; batch {args.batch}; NSGA-II; observe backend {args.backend}"
    )
    from tuning.objective import Evaluator
    from tuning.space import SearchSpace

    space = SearchSpace.default(args.observer)
    for b in [args.backend, *others]:
        with backend(b):  # warm-up: imports, caches, the kernel compiled or loaded
            Evaluator(space, trajs)(space.sample_random(2, seed=0))
    rows = []
    kw = dict(batch=args.batch, observer=args.observer)
    with tempfile.TemporaryDirectory() as d, backend(args.backend):
        # the naive baseline is measured in two halves, before and after the batched runs,
        # so that load changes on the shared machine hit both paths alike
        half = max(1, n_naive // 2)
        t_naive = measure_naive(trajs, half, f"{d}/naive1.log", observer=args.observer)
        t_mem, e_mem = measure_batched(trajs, n, ":memory:", **kw)
        rows.append(("batched ask/tell, in memory", n, t_mem))
        t_stock, e_stock = measure_batched(trajs, n, f"{d}/stock.log", stock_journal=True, **kw)
        rows.append(("batched ask/tell, stock journal file", n, t_stock))
        t_bat, e_bat = measure_batched(trajs, n, f"{d}/batched.log", **kw)
        rows.append(("batched ask/tell, journal file (smo-tune)", n, t_bat))
        rows.append(("  of which the batched observer", n, e_bat))
        rows.append(("  of which Optuna + storage", n, t_bat - e_bat))
        t_other = {}
        for b in others:
            with backend(b):
                t_other[b], e_other = measure_batched(trajs, n, f"{d}/batched-{b}.log", **kw)
            rows.append((f"batched, journal file (smo-tune), backend {b}", n, t_other[b]))
            rows.append((f"  of which the batched observer ({b})", n, e_other))
        t_naive += measure_naive(trajs, n_naive - half, f"{d}/naive2.log", observer=args.observer)
        rows.insert(0, ("naive optimize, 1 setting/call, stock journal", n_naive, t_naive))
    naive_rate = n_naive / t_naive
    print(f"\n{'path':<52} {'trials':>7} {'s':>8} {'trials/s':>9} {'ms/trial':>9} {'vs naive':>9}")
    for name, k, s in rows:
        print(
            f"{name:<52} {k:>7} {s:>8.2f} {k / s:>9.1f} {1e3 * s / k:>9.2f} "
            f"{(k / s) / naive_rate:>8.1f}x"
        )
    ratio = (n / t_bat) / naive_rate
    scale = 2000 / n
    print("\ntargets:")
    ok1 = t_bat * scale <= 60.0
    print(
        f"  persisted 2000-trial study <= 60 s: {t_bat * scale:.1f} s"
        f"{' (extrapolated from ' + str(n) + ')' if n != 2000 else ''} -> "
        f"{'met' if ok1 else 'NOT met'}"
    )
    ok2 = ratio >= 20.0
    print(f"  >= 20x naive trials/s: {ratio:.1f}x -> {'met' if ok2 else 'NOT met'}")
    for b, t in t_other.items():
        r = t / t_bat
        print(
            f"  backend {args.backend} vs {b} (persisted study, trials/s): {r:.2f}x"
            + (f" (>= 2x: {'met' if r >= 2.0 else 'NOT met'})" if b == "numpy" else "")
        )
    opt = {
        name: (t - e) / n * 1e3
        for name, t, e in (
            ("memory", t_mem, e_mem),
            ("stock", t_stock, e_stock),
            ("smo-tune", t_bat, e_bat),
        )
    }
    print(
        f"  where the time goes (batched, smo-tune journal): observer "
        f"{100 * e_bat / t_bat:.0f} %, Optuna + storage {100 * (t_bat - e_bat) / t_bat:.0f} %"
    )
    print(
        f"  Optuna + storage per trial: memory {opt['memory']:.2f} ms, stock journal "
        f"{opt['stock']:.2f} ms, smo-tune journal {opt['smo-tune']:.2f} ms"
    )
    return 0 if (ok1 and ok2) or args.quick else 1


if __name__ == "__main__":
    sys.exit(main())
