"""Does the search beat its own random sweep? The main job's hypervolume test, per estimator.

    .venv/bin/python benchmarks/search_vs_random.py                      # all 8, this code
    .venv/bin/python benchmarks/search_vs_random.py --estimators fosmo,kalman
    .venv/bin/python benchmarks/search_vs_random.py --code /tmp/base     # another checkout
    .venv/bin/python benchmarks/search_vs_random.py --show               # cached rows only

For each estimator of the registry (:data:`smo.registry.ESTIMATORS`: a new kind, scheme or
form joins by itself) that the main job's pareto part tunes (``studies/main.toml``: its
observers and schemes; its suite, budget, population, seed, limit and init, read through
:func:`studies.spec.load`), or those named by ``--estimators``, this runs
exactly what ``make study`` runs for the comparison: :func:`tuning.search.run_study` (the
search, seed ``s``) and :func:`tuning.baselines.run_baselines` (the searches of seeds
``s + 1 .. s + n - 1`` and the same-budget random sweeps of seeds ``s .. s + n - 1``), on
in-memory storage, and prints the record of :func:`tuning.baselines.hypervolume_seeds`:
the search's mean hypervolume with its min..max over the seeds, the sweep's, and the
verdict ("beats" only when the search's mean lies above the sweep's whole spread).

Hypervolumes are deterministic given the seeds (the wall time is not: the machines are
shared), so each estimator's record is cached as JSON under ``--cache`` keyed by the code
(:func:`studies.cache.code_hash` of ``models``, ``smo``, ``tuning``), the estimator and the
budget; a rerun prints the cached rows and computes only what is missing. ``--code DIR``
imports the packages from another checkout first (e.g. ``git archive 8d1039e models smo
tuning studies | tar -x -C /tmp/base``): the "before" table of the same script.

Run the estimators one or two at a time on a shared machine (``--estimators``): each is
``2 n`` runs of the budget on the training suite.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--part", type=int, default=0, help="main job pareto part: 0 driving, 1 slip")
    p.add_argument("--estimators", default="", help="comma list (default: the main job's)")
    p.add_argument("--seeds", type=int, default=3, help="seeds of the search and the sweep")
    p.add_argument("--trials", type=int, default=0, help="budget (default: the main job's)")
    p.add_argument("--batch", type=int, default=0, help="population (default: the main job's)")
    p.add_argument("--sampler", default="", help="sampler (default: the main job's)")
    p.add_argument("--seed", type=int, default=-1, help="first seed (default: the main job's)")
    p.add_argument(
        "--first",
        type=int,
        default=0,
        help="first generation, presets included (default: tuning.samplers.first_generation)",
    )
    p.add_argument("--code", default=str(ROOT), help="checkout whose packages to import")
    p.add_argument("--cache", default=str(ROOT / ".cache" / "search-vs-random"))
    p.add_argument("--label", default="", help="name of this code in the table")
    p.add_argument("--show", action="store_true", help="print cached rows, compute nothing")
    return p.parse_args(argv)


def main_part(index: int = 0):
    """The main job's ``index``-th pareto part (0: driving, 1: slip control), its
    overrides applied (the budget ``make study`` tunes)."""
    from studies import spec as spec_mod

    main = spec_mod.load("main")
    parts = [p for p in main.body.parts if p.kind == "pareto"]
    if not 0 <= index < len(parts):
        raise SystemExit(f"--part must be in 0..{len(parts) - 1} (the main job's pareto parts)")
    return parts[index]


def estimators(body) -> dict:
    """``{name: smo.registry.Estimator}`` of every estimator the pareto part tunes
    (``ParetoStudy.estimators``: its observers, schemes and forms), in its order."""
    from smo import registry

    return {e.name: e for e in (registry.estimator(o, s, f) for o, s, f in body.estimators)}


def run_one(
    part,
    est,
    seeds: int,
    trials: int,
    batch: int,
    sampler: str,
    first: int = 0,
    seed: int = -1,
) -> dict:
    """The search and the sweep of one estimator at the budget, as the main job runs them."""
    from studies.tuning_runs import Cases, study_config
    from tuning import baselines
    from tuning.objective import CONSTRAINTS
    from tuning.search import run_study
    from tuning.suite_file import load as load_suite

    body = part.body
    suite = load_suite(body.suite)
    cases = Cases(suite.trajectories(), suite)
    config = study_config(part, body, est.kind, est.scheme, cases, est.form)  # its form's space
    config = dataclasses.replace(config, storage=":memory:", batch=batch, sampler=sampler)
    if first:
        config = dataclasses.replace(config, first=first)
    if seed >= 0:
        config = dataclasses.replace(config, seed=seed)
    t0 = time.perf_counter()
    res = run_study(config, trials, trajectories=cases.train)
    b = baselines.run_baselines(config, res, trials, cases.train, seeds=seeds)
    rec = dict(b.record)
    rec["seconds"] = time.perf_counter() - t0
    rec["trials"] = trials * seeds
    rec["feasible_search"] = [int(f["feasible"].sum()) for f in b.searches]
    rec["feasible_sweep"] = [int(f["feasible"].sum()) for f in b.sweeps]
    rec["sampler"] = type(res.study.sampler).__name__
    for side, frames in (("search", b.searches), ("sweep", b.sweeps)):  # what binds
        rec[f"pass_{side}"] = {
            c: sum(int((f[f"c_{c}"] <= 0).sum()) for f in frames) for c in CONSTRAINTS
        }
    return rec


def passes(est: str, rec: dict) -> str:
    """A row of the constraint table: of all the search's and the sweep's points, how
    many pass each constraint (a front needs all three)."""
    if "pass_sweep" not in rec:  # a record of an older version of this script
        return f"| {est} | (rerun) | (rerun) |"
    n = int(rec.get("trials", 0))
    cells = [
        ", ".join(f"{c} {k}" for c, k in rec[f"pass_{side}"].items()) + f" of {n}"
        for side in ("search", "sweep")
    ]
    return f"| {est} | {cells[0]} | {cells[1]} |"


def row(label: str, est: str, rec: dict) -> str:
    s, b = rec["search"], rec["sweep"]
    return (
        f"| {label} | {est} | {s['mean']:.3f} [{s['min']:.3f}..{s['max']:.3f}] | "
        f"{b['mean']:.3f} [{b['min']:.3f}..{b['max']:.3f}] | **{rec['verdict']}** | "
        f"{'/'.join(map(str, rec['feasible_search']))} | "
        f"{'/'.join(map(str, rec['feasible_sweep']))} |"
    )


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    sys.path.insert(0, str(Path(args.code).resolve()))
    import tuning
    from studies.cache import code_hash

    part = main_part(args.part)
    body = part.body
    trials = args.trials or body.trials
    batch = args.batch or body.batch
    sampler = args.sampler or body.sampler
    seed = args.seed if args.seed >= 0 else body.seed
    every = estimators(body)
    want = [e for e in args.estimators.split(",") if e] or list(every)
    bad = [e for e in want if e not in every]
    if bad:
        print(f"unknown estimator {bad[0]!r}; valid: {', '.join(every)}", file=sys.stderr)
        return 2
    code = code_hash("models", "smo", "tuning")
    label = args.label or code[:8]
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    where = Path(tuning.__file__).parent.parent
    print(
        f"code {code} ({where}), suite {body.suite}, {trials} trials per run in populations "
        f"of {batch}, sampler {sampler}, seeds {seed}..{seed + args.seeds - 1}",
        flush=True,
    )
    lines = []
    records = []
    for est in want:
        tag = f"-first{args.first}" if args.first else ""
        suite = Path(str(body.suite)).stem
        name = f"{code}-{suite}-{est}-{sampler}{tag}-{trials}-{batch}-{seed}x{args.seeds}.json"
        path = cache / name
        if path.exists():
            rec = json.loads(path.read_text())
        elif args.show:
            continue
        else:
            rec = run_one(part, every[est], args.seeds, trials, batch, sampler, args.first, seed)
            path.write_text(json.dumps(rec, indent=1))
            print(f"{est}: {rec['seconds']:.0f} s", flush=True)
        lines.append(row(label, est, rec))
        records.append((est, rec))
    print(
        "| code | estimator | search mean [min..max] | sweep mean [min..max] | verdict "
        "| feasible search | feasible sweep |"
    )
    print("|---|---|---|---|---|---|---|")
    print("\n".join(lines))
    beats = sum("**beats**" in x for x in lines)
    print(f"search beats its sweep for {beats} of {len(lines)} estimators\n")
    print("| estimator | search: points passing each constraint | sweep: the same |")
    print("|---|---|---|")
    print("\n".join(passes(est, rec) for est, rec in records))
    return 0


if __name__ == "__main__":
    sys.exit(main())
