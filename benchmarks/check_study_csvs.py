"""The main job's CSVs of this checkout against another checkout's, byte for byte.

Runs ``smo-tune study --out DIR`` (the main job, ``make study``) once on the code of
checkout ``--against`` and once on this one, each with an empty ``$SMO_TUNE_CACHE``
and its own ``NUMBA_CACHE_DIR`` (nothing is reused between the two runs), with this
checkout's Python environment, then compares every file under ``DIR/data``. A
restructure that changes no numbers leaves them identical. Exit code 0 when they are,
1 when a file differs or is missing on one side. Usage::

    .venv/bin/python benchmarks/check_study_csvs.py --against /work/base
    .venv/bin/python benchmarks/check_study_csvs.py --against ../main --keep runs/csv
    .venv/bin/python benchmarks/check_study_csvs.py --against ../main --keep runs/csv --reuse

Each run takes about a minute cold on a quiet 2-core machine (the main job).
"""

from __future__ import annotations

import argparse
import filecmp
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def run_study(code: Path, out: Path, scratch: Path) -> float:
    """The main job of checkout ``code`` into ``out``; returns its wall time [s]."""
    cache, numba_dir = scratch / "cache", scratch / "numba"
    cache.mkdir(parents=True)
    env = dict(os.environ)
    env.update(
        PYTHONPATH=str(code),  # before the editable install: ``code``'s packages run
        SMO_TUNE_CACHE=str(cache),
        NUMBA_CACHE_DIR=str(numba_dir),
        PYTHONDONTWRITEBYTECODE="1",
    )
    probe = "import smo, studies; print(smo.__file__); print(studies.__file__)"
    where = subprocess.run(
        [sys.executable, "-c", probe],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=scratch,  # not this checkout: ``python -c`` puts the working folder first
    ).stdout.split()
    if not all(Path(p).resolve().is_relative_to(code.resolve()) for p in where):
        raise SystemExit(f"{code}: its packages do not import first ({', '.join(where)})")
    t0 = time.perf_counter()
    argv = ["-c", "import sys, studies.cli; sys.exit(studies.cli.main(sys.argv[1:]))"]
    cmd = [sys.executable, *argv, "study", "--out", str(out)]
    subprocess.run(cmd, env=env, check=True, cwd=scratch)
    return time.perf_counter() - t0


def compare(a: Path, b: Path) -> list[str]:
    """Files under ``a/data`` and ``b/data`` that differ or exist on one side only."""
    fa = {p.relative_to(a / "data") for p in (a / "data").rglob("*") if p.is_file()}
    fb = {p.relative_to(b / "data") for p in (b / "data").rglob("*") if p.is_file()}
    out = [f"only in {a.name}: {p}" for p in sorted(fa - fb)]
    out += [f"only in {b.name}: {p}" for p in sorted(fb - fa)]
    for p in sorted(fa & fb):
        if not filecmp.cmp(a / "data" / p, b / "data" / p, shallow=False):
            out.append(f"differs: {p}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--against", required=True, help="the other checkout (e.g. /work/base)")
    ap.add_argument("--keep", help="keep both report folders under this folder")
    ap.add_argument(
        "--reuse", action="store_true", help="with --keep: reuse its 'against' report if complete"
    )
    args = ap.parse_args(argv)
    other = Path(args.against).resolve()
    if not (other / "smo" / "__init__.py").is_file():
        print(f"--against {args.against}: no smo package there", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="study-csvs-") as tmp:
        root = Path(args.keep).resolve() if args.keep else Path(tmp)
        dirs = {"against": root / "against", "this": root / "this"}
        for label, code in (("against", other), ("this", HERE)):
            if label == "against" and args.reuse and (dirs[label] / "report.md").is_file():
                print(f"{label}: reused {dirs[label]}")
                continue
            scratch = Path(tmp) / f"scratch-{label}"
            scratch.mkdir()
            s = run_study(code, dirs[label], scratch)
            print(f"{label}: {code} -> {dirs[label]} in {s:.0f} s")
        n = sum(1 for p in (dirs["this"] / "data").rglob("*") if p.is_file())
        bad = compare(dirs["against"], dirs["this"])
    for line in bad:
        print(line)
    print(f"{n} files under data/: {'identical' if not bad else f'{len(bad)} differ'}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
