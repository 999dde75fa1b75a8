"""A persisted 2000-trial study on the training suite, and where its time goes.

    .venv/bin/python benchmarks/bench_tune.py                 # 2000 trials, suite "train"
    .venv/bin/python benchmarks/bench_tune.py --observer fosmo
    .venv/bin/python benchmarks/bench_tune.py --quick         # smoke run, synthetic suite

Paths measured in the same run (same cases, NSGA-II, journal file storage):

* ``batched``: ``tuning.search.run_study`` on the suite -- ask a population of
  ``--batch`` trials, one ``smo.observe`` call per case (its own encoder and observer
  model) for the whole population, tell; journal file through
  ``tuning.storage.SyncOnFinishBackend``; the observer on the backend ``smo.observe``
  picks (``auto``: the compiled kernel where numba imports);
* breakdown rows: the same loop on in-memory storage, and inside the persisted run the
  time spent in the batched objective vs in Optuna and the storage;
* ``naive``: ``study.optimize(objective, n)`` on Optuna's stock journal backend, one
  setting per objective call (one ``smo.observe`` call per case and trial).

Targets (issue 10): 2000 trials x >= 24 training trajectories through the persisted
journal <= 120 s (issue 4's >= 20x the naive trials/s is reported too).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

QUICK_SUITE = """
name = "bench-quick"
[vary]
encoder = ["enc-2048-noisy", "abs-48"]
model_inertia = [0.9, 1.1]
[[scenario]]
file = "syn-60.npz"
variants = 3
[[scenario]]
file = "syn-80.npz"
variants = 3
"""


def load_cases(quick: bool, suite: str, folder: Path):
    """``(Suite, {case: Trajectory})``: the named suite (simulated once, then cached), or
    for ``--quick`` six variants of two 2 s synthetic chicane-like runs."""
    from tuning import suite_file as suites

    if not quick:
        s = suites.load(suite)
        return s, s.trajectories()
    sys.path.insert(0, str(ROOT / "tests"))
    from _tuning_synth import chicane_like

    for kmh in (60, 80):
        chicane_like(float(kmh), duration=2.0).save(folder / f"syn-{kmh}.npz")
    (folder / "quick.toml").write_text(QUICK_SUITE)
    s = suites.load(folder / "quick.toml")
    return s, s.trajectories()


def measure_batched(
    suite, trajs: dict, n: int, storage: str, *, batch: int, observer: str
) -> tuple[float, float]:
    """``(total, observer)`` seconds for a fresh ``run_study`` of ``n`` trials on
    ``storage``; ``observer`` is the time spent inside the batched objective."""
    from tuning import objective, search
    from tuning.study import StudyConfig

    cfg = StudyConfig(
        observer=observer, suite=suite, storage=storage, batch=batch, study_name="bench", seed=0
    )
    spent = [0.0]
    real_call = objective.Evaluator.__call__

    def timed(self, settings):
        t = time.perf_counter()
        try:
            return real_call(self, settings)
        finally:
            spent[0] += time.perf_counter() - t

    objective.Evaluator.__call__ = timed
    try:
        t0 = time.perf_counter()
        search.run_study(cfg, n, trajectories=trajs)
        return time.perf_counter() - t0, spent[0]
    finally:
        objective.Evaluator.__call__ = real_call


def measure_naive(suite, trajs: dict, n: int, path: str, *, observer: str) -> float:
    """Seconds for ``study.optimize(objective, n)``, one setting per objective call."""
    import optuna

    from tuning.objective import CONSTRAINTS, OBJECTIVES, Evaluator
    from tuning.space import SearchSpace, settings_from_params

    space = SearchSpace.default(observer)
    ev = Evaluator(space, trajs, encoders=suite.encoders(), mismatches=suite.mismatches())
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(path))
    study = optuna.create_study(
        storage=storage,
        directions=["minimize"] * len(OBJECTIVES),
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
    ap.add_argument("--naive-trials", type=int, default=None, help="naive loop size (40)")
    ap.add_argument("--batch", type=int, default=100, help="trials per batch (100)")
    ap.add_argument("--observer", default="sosmo", choices=("fosmo", "sosmo"))
    ap.add_argument("--suite", default="train", help="suite name or file (train)")
    args = ap.parse_args(argv)
    warnings.filterwarnings("ignore")
    import optuna

    import smo
    from tuning.objective import Evaluator
    from tuning.space import SearchSpace

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    n = args.trials or (200 if args.quick else 2000)
    n_naive = args.naive_trials or (10 if args.quick else 40)
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        suite, trajs = load_cases(args.quick, args.suite, Path(d))
        t_load = time.perf_counter() - t0
        samples = sum(t.n for t in trajs.values())
        space = SearchSpace.default(args.observer)
        probe = smo.observe(
            next(iter(trajs.values())),
            space.to_gains(space.sample_random(1), trajs[suite.labels[0]]),
        )
        backend = probe.options["backend"]
        ev = Evaluator(space, trajs, encoders=suite.encoders(), mismatches=suite.mismatches())
        ev(space.sample_random(2, seed=0))  # warm-up: imports, compiled kernel
        print(
            f"suite {suite.name}: {len(suite)} trajectories, {samples} samples "
            f"({samples / 1e3:.0f} s at 1 kHz; loaded in {t_load:.1f} s, cached after the "
            f"first run); observer {args.observer}, backend {backend}; batch {args.batch}; "
            "NSGA-II"
        )
        kw = dict(batch=args.batch, observer=args.observer)
        rows = []
        half = max(1, n_naive // 2)
        t_naive = measure_naive(suite, trajs, half, f"{d}/naive1.log", observer=args.observer)
        t_mem, e_mem = measure_batched(suite, trajs, n, ":memory:", **kw)
        rows.append(("batched ask/tell, in memory", n, t_mem))
        t_bat, e_bat = measure_batched(suite, trajs, n, f"{d}/batched.log", **kw)
        rows.append(("batched ask/tell, journal file (smo-tune)", n, t_bat))
        rows.append(("  of which the batched observer", n, e_bat))
        rows.append(("  of which Optuna + storage", n, t_bat - e_bat))
        t_naive += measure_naive(
            suite, trajs, n_naive - half, f"{d}/naive2.log", observer=args.observer
        )
        rows.insert(0, ("naive optimize, 1 setting/call, stock journal", n_naive, t_naive))
    naive_rate = n_naive / t_naive
    print(f"\n{'path':<48} {'trials':>7} {'s':>8} {'trials/s':>9} {'ms/trial':>9} {'vs naive':>9}")
    for name, k, s in rows:
        print(
            f"{name:<48} {k:>7} {s:>8.2f} {k / s:>9.1f} {1e3 * s / k:>9.2f} "
            f"{(k / s) / naive_rate:>8.1f}x"
        )
    scale = 2000 / n
    lane_steps = n * 4 * samples
    print("\ntargets:")
    ok1 = t_bat * scale <= 120.0 and len(suite) >= 24
    print(
        f"  persisted 2000-trial study on >= 24 trajectories <= 120 s: {t_bat * scale:.1f} s "
        f"on {len(suite)}{' (extrapolated from ' + str(n) + ')' if n != 2000 else ''} -> "
        f"{'met' if ok1 else 'NOT met'}"
    )
    ratio = (n / t_bat) / naive_rate
    print(
        f"  issue 4: >= 20x naive trials/s: {ratio:.1f}x -> {'met' if ratio >= 20 else 'NOT met'}"
    )
    print(
        f"  where the time goes (persisted): observer {100 * e_bat / t_bat:.0f} % "
        f"({1e9 * e_bat / lane_steps:.2f} ns per lane-step, {lane_steps / 1e9:.1f} G lane-steps), "
        f"Optuna + storage {100 * (t_bat - e_bat) / t_bat:.0f} % "
        f"({1e3 * (t_bat - e_bat) / n:.2f} ms per trial; in memory "
        f"{1e3 * (t_mem - e_mem) / n:.2f})"
    )
    return 0 if ok1 or args.quick else 1


if __name__ == "__main__":
    sys.exit(main())
