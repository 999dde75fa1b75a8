"""models.arguments and the bad input a hostile but realistic user gives every subcommand.

Each bad command must end with exit code 2 and exactly one line on stderr (no info line
before it, no numpy warning after it), before any work and before anything is created,
and must leave the user's files in the working folder as they were. The commands run in
one child interpreter (:func:`clibatch.run_many`).
"""

from __future__ import annotations

import argparse
import dataclasses
import re
from pathlib import Path

import pytest
from _tuning_synth import chicane_like
from clibatch import run_many

from models.arguments import check_count, check_folder, out_path
from models.errors import InputError
from models.trajectory import Trajectory


def test_out_path_refuses_empty_and_blank_paths():
    for text in ("", " ", "\t\n"):
        with pytest.raises(argparse.ArgumentTypeError, match=r"must be a path, got .*blank"):
            out_path(text)
    assert out_path("runs/x") == Path("runs/x") and out_path(".") == Path(".")


def test_check_count_and_check_folder(tmp_path):
    assert check_count("--seeds", 10, 10) == 10
    for bad in (0, 11, 10**12, True, 2.0, "3"):
        with pytest.raises(InputError, match=r"^--seeds must be an integer in \[1, 10\], got "):
            check_count("--seeds", bad, 10)
    f = tmp_path / "f"
    f.write_text("mine")
    with pytest.raises(InputError, match=r"^--out '.*f' is a file; give an output folder$"):
        check_folder(f)
    assert check_folder(tmp_path / "new") == tmp_path / "new"


def _two_samples(path: Path) -> None:
    tr = chicane_like(duration=0.5)
    kw = {f.name: getattr(tr, f.name) for f in dataclasses.fields(tr)}
    for k, v in kw.items():
        if hasattr(v, "shape") and v.shape[:1] == tr.t.shape:
            kw[k] = v[:2]
    Trajectory(**kw).save(path)


def test_bad_input_is_one_line_exit_2_before_any_work(tmp_path):
    """--out '' (an unset variable), counts without bound, ranges and gains that cannot
    run, trajectories that cannot be scored, --out a file: one line each, nothing
    written, the user's metrics.csv / sweep.csv untouched (main 8d1039e overwrote them)."""
    ok, two = tmp_path / "ok.npz", tmp_path / "two.npz"
    chicane_like(duration=1.0).save(ok)
    _two_samples(two)
    (tmp_path / "huge.toml").write_text(
        'name = "huge"\nobserver = "sosmo"\n[gains]\nalpha = 1e308\nbeta = 150.0\ntau = 0.05\n'
    )
    (tmp_path / "afile").write_text("mine")
    obs = ["observe", "--trajectory", ok, "--preset", "levant"]
    tune = ["tune", "--observer", "sosmo", "--scenarios", ok, "--trials", "3"]
    sweep = ["sweep", "--observer", "sosmo", "--scenarios", ok, "--random", "3"]
    empty = r"argument --out: must be a path, got '\s*' \(empty or blank\)"
    count = r"must be an integer in \[1, \d+\], got "
    cases = [
        ([*obs, "--out", ""], empty),
        ([*sweep, "--out", " "], empty),
        ([*tune, "--out", ""], empty),
        (["study", "paper", "--quick", "--out", ""], empty),
        (["simulate", "--scenario", "brake", "--out", "  "], empty),
        ([*tune, "--seeds", "1000000000000", "--out", "o"], "--seeds " + count),
        ([*tune, "--seeds", "100000", "--out", "o"], "--seeds " + count),
        ([*tune, "--trials", "10000000", "--out", "o"], "--trials " + count),
        ([*tune, "--batch", "1000000", "--out", "o"], "--batch " + count),
        ([*sweep, "--batch", "1000000", "--out", "o"], "--batch " + count),
        ([*sweep[:-1], "1000000", "--out", "o"], "--random " + count),
        (
            ["tune", "--observer", "sosmo-adaptive", "--scenarios", ok, "--trials", "3"]
            + ["--ranges", "alpha_span=0.1:0.5", "--out", "o"],  # the ceiling: not searched
            r"unknown gain 'alpha_span' for sosmo-adaptive; valid: alpha_min, rate",
        ),
        (
            ["tune", "--observer", "fosmo-adaptive", "--scenarios", ok, "--trials", "3"]
            + ["--ranges", "lambda1_min=1e160:1e161", "--out", "o"],
            r"corner .* cannot run .*must be finite and at most",
        ),
        (
            ["tune", "--observer", "kalman", "--scenarios", ok, "--trials", "3"]
            + ["--ranges", "q=1e40:1e60,r=1e-14:1e-12", "--out", "o"],
            r"corner .* cannot run .*q/r must be in",
        ),
        ([*tune, "--ranges", "alpha=1:1e308", "--out", "o"], r"SOSMOGains.alpha must be finite"),
        (
            ["tune", "--observer", "sosmo", "--scenarios", two, "--trials", "3", "--out", "o"],
            r"case '.*two.npz' cannot be scored: .*leaves no samples",
        ),
        (["observe", "--trajectory", two, "--preset", "levant", "--out", "o"], "no samples"),
        (
            ["observe", "--trajectory", ok, "--preset", tmp_path / "huge.toml", "--out", "o"],
            r"SOSMOGains.alpha must be finite and at most 1.34e\+154 .* got 1e\+308",
        ),
        ([*tune, "--out", tmp_path / "afile"], r"--out '.*afile' is a file; give an output"),
        ([*sweep, "--out", tmp_path / "afile"], r"--out '.*afile' is a file; give an output"),
        ([*obs, "--out", tmp_path / "afile"], r"--out '.*afile' is a file; give an output"),
        (["study", "paper", "--out", tmp_path / "afile"], r"--out '.*afile' is a file; give a"),
    ]
    jobs, folders = [], []
    for i, (argv, _) in enumerate(cases):
        cwd = tmp_path / f"c{i}"
        cwd.mkdir()
        for name in ("metrics.csv", "sweep.csv", "tune.json"):
            (cwd / name).write_text("the user's own\n")
        folders.append(cwd)
        jobs.append({"argv": argv, "cwd": cwd, "env": {"SMO_TUNE_CACHE": cwd / "cache"}})
    for (argv, pattern), proc, cwd in zip(cases, run_many(jobs), folders, strict=True):
        lines = proc.stderr.splitlines()
        assert proc.returncode == 2 and len(lines) == 1, (argv, proc.stderr)
        assert re.search(pattern, lines[0]) and "Traceback" not in proc.stderr, (argv, lines)
        assert lines[0].startswith(f"smo-tune {argv[0]}: error: "), lines
        left = sorted(p.name for p in cwd.iterdir())
        assert left == ["metrics.csv", "sweep.csv", "tune.json"], (argv, left)  # nothing made
        assert all((cwd / n).read_text() == "the user's own\n" for n in left), argv
    assert (tmp_path / "afile").read_text() == "mine"
