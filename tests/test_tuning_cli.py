"""``smo-tune tune`` / ``smo-tune sweep``: outputs, bad input, the sweep's atomic CSV."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from _tuning_synth import chicane_pair

from studies.cli import main


@pytest.fixture(scope="module")
def scen(tmp_path_factory):
    d = tmp_path_factory.mktemp("scen")
    paths = []
    for name, traj in chicane_pair(duration=2.0).items():
        traj.save(d / f"{name}.npz")
        paths.append(str(d / f"{name}.npz"))
    return ",".join(paths)


@pytest.fixture(scope="module")
def tsuite(scen, tmp_path_factory):
    """A test suite over the same synthetic runs through other sensors (no simulation)."""
    d = tmp_path_factory.mktemp("tsuite")
    lines = ['name = "syn-test"', "nominal_first = false", 'encoder = "abs-96"']
    for path in scen.split(","):
        lines += ["[[scenario]]", f"file = {path!r}"]
    (d / "test.toml").write_text("\n".join(lines) + "\n")
    return str(d / "test.toml")


@pytest.fixture(autouse=True)
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SMO_TUNE_CACHE", str(tmp_path / "cache"))


def _rc(argv: list[str]) -> int:
    """``main(argv)``, or the code of the ``SystemExit`` argparse raises on a bad flag."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)  # type: ignore[arg-type]


def _err(capsys) -> str:
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.parametrize(
    "extra,match",
    [
        (
            ["--observer", "smo3"],
            "--observer must be one of fosmo, sosmo, sosmo-adaptive, fosmo-adaptive, kalman; "
            "got 'smo3'",
        ),
        (["--sampler", "cmaes"], "--sampler must be one of nsga2, tpe, gp, random; got 'cmaes'"),
        (["--trials", "0"], "--trials must be an integer in [1, 20000], got 0"),
        (["--batch", "0"], "--batch must be an integer in [1, 1000], got 0"),
        (["--storage", "nosuch://x"], "cannot open database 'nosuch://x'"),
        (["--scenarios", "nowhere-42"], "unknown scenario 'nowhere-42'; valid: chicane-60"),
        (["--scenarios", "missing.npz"], "trajectory file 'missing.npz' does not exist"),
        (["--split", "diagonal"], "--split must be one of shared, front-rear; got 'diagonal'"),
        (["--nrmse-limit", "-1"], "--nrmse-limit must be a finite number > 0 %, got -1.0"),
        (
            ["--init", "zero"],
            "--init must be one of paper, finite-difference, ls-slope, truth; got 'zero'",
        ),
        (["--scheme", "rk4"], "--scheme must be one of euler, implicit; got 'rk4'"),
        (
            ["--observer", "kalman", "--scheme", "implicit"],
            "--scheme implicit does not apply to kalman; valid: euler",
        ),
        (["--ranges", "q_omega"], "--ranges: unknown gain 'q_omega' for sosmo"),
        (["--ranges", "tau=1e-4"], "--ranges: 'tau=1e-4' must be NAME=LOW:HIGH[:log|lin]"),
        (["--seed", "-1"], "--seed must be an integer in [0, 4294967295], got -1"),
        (["--seed", str(2**32)], "--seed must be an integer in [0, 4294967295], got 4294967296"),
        (["--seed", str(2**70)], f"--seed must be an integer in [0, 4294967295], got {2**70}"),
        (["--bogus"], "unrecognized arguments: --bogus (see smo-tune tune --help)"),
        (
            ["--seed", str(2**32 - 2), "--seeds", "3"],
            "--seed + --seeds - 1 (the last replicate's seed, --seeds 3) must be an integer in "
            "[0, 4294967295], got 4294967296",
        ),
        (["--trials", "x"], "argument --trials: invalid int value: 'x' (see smo-tune tune --help)"),
    ],
)
def test_tune_bad_input_exit_2_one_line(tmp_path, capsys, scen, extra, match):
    args = [
        "tune",
        "--observer",
        "sosmo",
        "--scenarios",
        scen,
        "--trials",
        "4",
        "--out",
        str(tmp_path / "o"),
    ]
    for i in range(0, len(extra), 2):  # later flags win in argparse
        args += extra[i : i + 2]
    assert _rc(args) == 2
    line = _err(capsys)
    assert line.startswith("smo-tune tune: error: ") and match in line, line
    if "--storage" not in extra:  # tune.py opens the storage after making the folder
        assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "grid, match",
    [
        ("q=1e300,r=1e-300", r"\(q=1e\+300, r=1e-300, .*q/r must be in \[\S+, \S+\]\); lower q"),
        ("q=1:1e9:log:100000000000,r=1", r"COUNT in 'q=1:1e9:log:100000000000' must be an"),
        ("q=1:1e9:log:1000,r=1:2:log:1000", r"1000000 settings up to 'r=1:2:log:1000' exceed"),
    ],
)
def test_sweep_kalman_grid_out_of_range_is_one_line_and_creates_nothing(
    tmp_path, capsys, scen, grid, match
):
    import re

    args = ["sweep", "--observer", "kalman", "--scenarios", scen, "--grid", grid]
    assert main([*args, "--out", str(tmp_path / "o")]) == 2
    line = _err(capsys)
    assert line.startswith("smo-tune sweep: error: ") and re.search(match, line), line
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "content, match",
    [
        (b'{"a": 1}', "is not an Optuna journal"),
        (b'{"a": 1}\n', "is not an Optuna journal"),
        (b'{"op_code": 1, "a": 1}', "is not an Optuna journal"),
        (b'{"op_code": 99, "x": 1}\n{"op_code": "z"}\n', "is not an Optuna journal"),
        (b'{"op_code": 0}\n', "is not an Optuna journal"),
        (None, "is a folder"),
    ],
)
def test_tune_refuses_a_storage_file_that_is_not_a_journal_untouched(
    tmp_path, capsys, scen, content, match
):
    """A user's JSON file (or a folder) as --storage: one line naming it and saying what
    a journal is, exit 2, the file byte for byte as it was, nothing set aside, no --out."""
    path = tmp_path / "mine.json"
    if content is None:
        path.mkdir()
    else:
        path.write_bytes(content)
    out = tmp_path / "o"
    args = ["tune", "--observer", "sosmo", "--scenarios", scen, "--trials", "3"]
    args += ["--no-baseline", "--test-suite", "none", "--storage", str(path)]
    assert main([*args, "--out", str(out)]) == 2
    line = _err(capsys)
    assert line.startswith("smo-tune tune: error: --storage: ") and match in line, line
    assert repr(str(path)) in line
    if content is not None:
        assert "an Optuna journal is a file of JSON records" in line
        assert path.read_bytes() == content
    assert not path.with_name(path.name + ".torn").exists()
    assert not out.exists()
    # the corrected rerun into the same --out runs
    assert main([*args[:-1], str(tmp_path / "j.log"), "--out", str(out), "-q"]) == 0


def test_tune_refuses_a_fifo_storage_at_once(tmp_path, scen):
    """A FIFO as --storage (opening one blocks until a writer comes): refused in one line
    without being opened; run as a process, so that a hang fails the test, bounded."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    fifo = tmp_path / "journal.fifo"
    os.mkfifo(fifo)
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run(
        [sys.executable, "-m", "studies.cli", "tune", "--observer", "sosmo", "--trials", "3"]
        + ["--scenarios", scen, "--no-baseline", "--test-suite", "none"]
        + ["--storage", str(fifo), "--out", str(tmp_path / "o")],
        env={**os.environ, "PYTHONPATH": str(root)},
        capture_output=True,
        text=True,
        timeout=30,  # the old code never returned
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and f"{str(fifo)!r} is a FIFO (named pipe)" in lines[0], lines
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "grid,match",
    [
        ("alpha=0.5:50:log:4,beta=50:2000:log", "NAME=VALUE or NAME=LOW:HIGH:log|lin:COUNT"),
        ("alpha=1,beta=2", "missing tau"),
        ("lambda1=1,beta=2,tau=0.1", "unknown gain 'lambda1'"),
        ("alpha=1,beta=2,tau=0.1,q_omega=1", "unknown gain 'q_omega' for sosmo/shared"),
    ],
)
def test_sweep_bad_grid_exit_2(tmp_path, capsys, scen, grid, match):
    args = [
        "sweep",
        "--observer",
        "sosmo",
        "--scenarios",
        scen,
        "--grid",
        grid,
        "--out",
        str(tmp_path / "o"),
    ]
    assert main(args) == 2
    line = _err(capsys)
    assert line.startswith("smo-tune sweep: error: ") and match in line, line
    assert not (tmp_path / "o" / "sweep.csv").exists()


def test_sweep_bad_init_exit_2(tmp_path, capsys, scen):
    args = ["sweep", "--observer", "fosmo", "--scenarios", scen, "--random", "4"]
    assert main([*args, "--init", "zero", "--out", str(tmp_path / "o")]) == 2
    line = _err(capsys)
    assert line == (
        "smo-tune sweep: error: --init must be one of paper, finite-difference, ls-slope, "
        "truth; got 'zero'"
    )
    assert not (tmp_path / "o" / "sweep.csv").exists()


def test_tune_end_to_end_outputs(tmp_path, scen, tsuite, capsys):
    out = tmp_path / "o"
    args = [
        "tune",
        "-q",
        "--observer",
        "sosmo",
        "--scenarios",
        scen,
        "--test-suite",
        tsuite,
        "--trials",
        "60",
        "--batch",
        "20",
        "--study-name",
        "e2e",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    for name in (
        "trials.csv",
        "pareto.csv",
        "baseline.csv",
        "hypervolume.json",
        "pareto.png",
        "journal.log",
        "generalisation.csv",
        "generalisation.png",
    ):
        assert (out / name).is_file(), name
    trials = pd.read_csv(out / "trials.csv")
    assert len(trials) == 60 and {"values_t_settle", "values_chattering"} <= set(trials.columns)
    base = pd.read_csv(out / "baseline.csv")
    assert len(base) == 60  # same budget
    hv = json.loads((out / "hypervolume.json").read_text())
    assert hv["reference"] == [1.1, 1.1] and hv["budget"] == 60
    assert len(hv["hv_search"]) == 3 and len(hv["hv_sweep"]) == 3  # three seeds each
    front = pd.read_csv(out / "pareto.csv")
    from smo import presets

    for kind in ("fastest", "smoothest", "knee"):
        path = out / "presets" / f"e2e-{kind}.toml"
        p = presets.load(path)
        assert p.observer == "sosmo" and p.notes["study"].startswith("e2e")
        assert p.validated["test_suite"] == "syn-test"
        assert p.validated["train_suite"].startswith("scenarios ")
        mine = (front["number"] == p.notes["trial"]) & (front["study"] == p.notes["study"])
        row = front[mine].iloc[0]
        assert p.params == {"alpha": row["alpha"], "beta": row["beta"], "tau": row["tau"]}
    # the exported preset runs through `smo-tune observe --preset PATH`
    first = scen.split(",")[0]
    assert (
        main(
            [
                "observe",
                "-q",
                "--trajectory",
                first,
                "--preset",
                str(out / "presets" / "e2e-knee.toml"),
                "--no-plots",
                "--out",
                str(tmp_path / "obs"),
            ]
        )
        == 0
    )
    # rerun: the study is complete, nothing is asked; a different observer is refused
    assert main(args) == 0
    assert len(pd.read_csv(out / "trials.csv")) == 60
    capsys.readouterr()
    bad = [a if a != "sosmo" else "fosmo" for a in args]
    assert main(bad) == 2
    assert "refusing to mix" in _err(capsys)
    # the study ran from the default init, ls-slope; another init is refused, not mixed
    assert main([*args, "--init", "finite-difference"]) == 2
    assert "was run with init 'ls-slope'" in _err(capsys)


def test_sweep_grid_streams_complete_csv(tmp_path, scen, monkeypatch):
    out = tmp_path / "o"
    args = [
        "sweep",
        "-q",
        "--observer",
        "sosmo",
        "--scenarios",
        scen,
        "--grid",
        "alpha=2:60:log:5,beta=100:600:log:4,tau=0.02:0.08:log:2",
        "--batch",
        "7",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    df = pd.read_csv(out / "sweep.csv")
    assert len(df) == 40 and df["setting"].tolist() == list(range(40))
    np.testing.assert_allclose(sorted(set(df["alpha"])), np.geomspace(2, 60, 5), rtol=1e-12)
    assert df["feasible"].dtype == bool
    # a crash mid-sweep leaves neither a partial sweep.csv nor a temporary file
    import tuning.sweep as sweep_mod

    real = sweep_mod.Evaluator.__call__
    calls = []

    def flaky(self, settings):
        calls.append(len(settings))
        if len(calls) == 3:
            raise RuntimeError("boom")
        return real(self, settings)

    monkeypatch.setattr(sweep_mod.Evaluator, "__call__", flaky)
    out2 = tmp_path / "o2"
    with pytest.raises(RuntimeError, match="boom"):
        main([a if a != str(out) else str(out2) for a in args])
    assert calls == [7, 7, 7]
    assert not out2.exists()  # nothing created: no partial CSV, no staging file, no folder


def test_a_later_sweep_removes_the_staging_file_of_a_killed_one_only(tmp_path, scen):
    import fcntl
    import os
    import subprocess
    import sys
    from pathlib import Path

    from tuning.sweep import remove_stale_staging

    out = tmp_path / "o"
    # a sweep killed (SIGKILL) while its staging file is open: no clean-up code runs
    code = (
        "import os, signal, sys\n"
        "from tuning.sweep import _maybe_atomic\n"
        "with _maybe_atomic(sys.argv[1]) as tmp:\n"
        "    tmp.write_text('setting\\n0\\n')\n"
        "    os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    root = str(Path(__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": root}
    p = subprocess.run([sys.executable, "-c", code, str(out / "sweep.csv")], env=env)
    assert p.returncode == -9
    (dead,) = out.iterdir()  # left behind
    # a live sweep's staging file (locked), and files of the user's that look alike
    live = out / ".sweep.csv.1-0123abcd.staging"
    live.write_text("live")
    fd = os.open(live, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)
    mine = [out / n for n in ("sweep.csv.bak", ".sweep.csv.notes", ".sweep.csv.1-xyz.staging")]
    for f in mine:
        f.write_text("the user's")
    try:
        args = ["sweep", "-q", "--observer", "sosmo", "--scenarios", scen, "--out", str(out)]
        assert main([*args, "--grid", "alpha=2,beta=100,tau=0.03"]) == 0
        assert not dead.exists() and live.exists() and all(f.exists() for f in mine)
        assert (out / "sweep.csv").is_file()
        assert remove_stale_staging(out / "sweep.csv") == []  # the live one is held
    finally:
        os.close(fd)
    assert remove_stale_staging(out / "sweep.csv") == [live]  # its holder is gone
    assert sorted(out.iterdir()) == sorted([out / "sweep.csv", *mine])


def test_sweep_random(tmp_path, scen):
    out = tmp_path / "o"
    assert (
        main(
            [
                "sweep",
                "-q",
                "--observer",
                "fosmo",
                "--split",
                "front-rear",
                "--scenarios",
                scen,
                "--random",
                "30",
                "--seed",
                "4",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    df = pd.read_csv(out / "sweep.csv")
    assert len(df) == 30 and "lambda1_front" in df and "zeta_rear" in df


def test_allow_unconverged_drops_the_settling_constraint(tmp_path, scen):
    args = [
        "sweep",
        "-q",
        "--observer",
        "sosmo",
        "--scenarios",
        scen,
        "--random",
        "25",
        "--seed",
        "2",
    ]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--allow-unconverged", "--out", str(tmp_path / "b")]) == 0
    a = pd.read_csv(tmp_path / "a" / "sweep.csv")
    b = pd.read_csv(tmp_path / "b" / "sweep.csv")
    np.testing.assert_array_equal(a["c_settled"], a["n_unsettled"])
    assert (b["c_settled"] == 0).all() and (a["n_unsettled"] > 0).any()
    np.testing.assert_array_equal(b["feasible"], (b["c_nrmse_force"] <= 0) & (b["c_diverged"] <= 0))


def test_kalman_tune_end_to_end(tmp_path, scen, capsys):
    """``tune --observer kalman`` on .npz trajectories: the kalman-* presets are the first
    trials, the exported presets are Kalman presets that `observe` runs, and the study
    is refused under another observer."""
    from smo import presets

    out = tmp_path / "o"
    args = [
        "tune",
        "-q",
        "--observer",
        "kalman",
        "--scenarios",
        scen,
        "--trials",
        "30",
        "--batch",
        "10",
        "--study-name",
        "kf",
        "--test-suite",
        "none",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    trials = pd.read_csv(out / "trials.csv")
    assert len(trials) == 30 and {"params_q", "params_r"} <= set(trials.columns)
    # plain scenarios are measured ideally: the reference preset of that sensor class only
    assert trials["user_attrs_preset"].dropna().tolist() == ["kalman-ideal"]
    q, r = trials["params_q"], trials["params_r"]
    assert q.between(1e1, 1e10).all() and r.between(1e-12, 1e-2).all()
    base = pd.read_csv(out / "baseline.csv")
    assert len(base) == 30 and {"q", "r"} <= set(base.columns)
    front = pd.read_csv(out / "pareto.csv")
    assert len(front) >= 1
    for kind in ("fastest", "smoothest", "knee"):
        p = presets.load(out / "presets" / f"kf-{kind}.toml")
        assert (p.observer, p.init, p.scheme) == ("kalman", "ls-slope", "euler")
        # the front holds every search seed's study: a trial is (study, number)
        row = front[(front["number"] == p.notes["trial"]) & (front["study"] == p.notes["study"])]
        row = row.iloc[0]
        assert p.params == {"q": row["q"], "r": row["r"]}
    obs = tmp_path / "obs"
    knee = str(out / "presets" / "kf-knee.toml")
    first = scen.split(",")[0]
    assert main(["observe", "-q", "--trajectory", first, "--preset", knee, "--no-plots",
                 "--out", str(obs)]) == 0  # fmt: skip
    m = pd.read_csv(obs / "metrics.csv")
    assert len(m) == 4 and not m["diverged"].any()
    capsys.readouterr()
    assert main([a if a != "kalman" else "sosmo" for a in args]) == 2
    assert "refusing to mix" in _err(capsys)


def test_kalman_sweep_grid_and_q_omega(tmp_path, scen):
    """``sweep --observer kalman --grid q=...,r=...``: one row per grid point; a grid that
    sets q_omega adds it to the space; the filter depends on q/r only (same rho, same
    row) while q_omega changes it."""
    base = ["sweep", "-q", "--observer", "kalman", "--scenarios", scen]
    grid = "q=1e3:1e9:log:4,r=1e-8:1e-6:log:3"
    assert main([*base, "--grid", grid, "--out", str(tmp_path / "a")]) == 0
    a = pd.read_csv(tmp_path / "a" / "sweep.csv")
    assert len(a) == 12 and "q_omega" not in a
    np.testing.assert_allclose(sorted(set(a["q"])), np.geomspace(1e3, 1e9, 4), rtol=1e-12)
    grid_qo = "q=1e6,r=1e-7:1e-6:log:2,q_omega=1e-2:1e2:log:3"
    assert main([*base, "--grid", grid_qo, "--out", str(tmp_path / "b")]) == 0
    b = pd.read_csv(tmp_path / "b" / "sweep.csv")
    assert len(b) == 6 and np.allclose(sorted(set(b["q_omega"])), [1e-2, 1.0, 1e2])
    assert b.groupby("r")["chattering"].nunique().eq(3).all()  # q_omega matters
    # q/r alone decides a filter without q_omega: (q, r) and (2q, 2r) give the same row
    same = "q=1e6:2e6:lin:2,r=1e-7:2e-7:lin:2"
    assert main([*base, "--grid", same, "--out", str(tmp_path / "c")]) == 0
    c = pd.read_csv(tmp_path / "c" / "sweep.csv").set_index(["q", "r"])
    cols = ["t_settle", "chattering", "nrmse_force"]
    assert c.loc[(1e6, 1e-7), cols].tolist() == c.loc[(2e6, 2e-7), cols].tolist()
    assert c.loc[(1e6, 1e-7), "chattering"] != c.loc[(2e6, 1e-7), "chattering"]
    # --random draws from the default ranges (or --ranges)
    rnd = ["--random", "8", "--ranges", "q_omega=1:10", "--out", str(tmp_path / "d")]
    assert main([*base, *rnd]) == 0
    d = pd.read_csv(tmp_path / "d" / "sweep.csv")
    assert d["q_omega"].between(1, 10).all() and d["r"].between(1e-12, 1e-2).all()


def test_implicit_tune_records_the_scheme_and_refuses_euler(tmp_path, scen, capsys):
    """``tune --scheme implicit``: the paper-*-implicit presets are the first trials, the
    tau range goes below dt, exported presets say scheme = "implicit", and the same study
    is refused under --scheme euler with one line."""
    out = tmp_path / "o"
    args = ["tune", "-q", "--observer", "sosmo", "--scenarios", scen, "--trials", "20",
            "--batch", "10", "--scheme", "implicit", "--study-name", "imp",
            "--no-baseline", "--test-suite", "none", "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    trials = pd.read_csv(out / "trials.csv")
    assert trials["user_attrs_preset"].iloc[:2].tolist() == [
        "paper-sosmo-60-implicit",
        "paper-sosmo-80-implicit",
    ]
    assert trials["params_tau"].between(1e-4, 0.5).all()
    from smo import presets

    found = sorted((out / "presets").glob("imp-*.toml"))
    assert len(found) == 3
    for path in found:
        assert presets.load(path).scheme == "implicit"
        assert 'scheme = "implicit"' in path.read_text()
    capsys.readouterr()
    assert main([a if a != "implicit" else "euler" for a in args]) == 2
    assert _err(capsys) == (
        "smo-tune tune: error: study 'imp' was run with scheme 'implicit' (discretisation); "
        "refusing to mix it with scheme 'euler': pass --scheme implicit to continue it, or use "
        "another --study-name"
    )
