"""Report folder: the output guard, whole-folder refresh, Markdown tables, CSV and PNG files."""

from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from models.errors import InputError
from studies import spec as spec_mod
from studies.report import Report, check_output, fmt, markdown_table, staged_output
from studies.schema import Spec


def make_spec(name: str, nrmse: float = 10.0) -> Spec:
    raw = {
        "study": {"name": name, "kind": "paper"},
        "cases": [
            {
                "label": "a",
                "scenario": "chicane-60",
                "fosmo": "paper-fosmo-60",
                "sosmo": "paper-sosmo-60",
            },
        ],
        "claims": {"nrmse_max": nrmse},
    }
    return spec_mod.from_dict(raw)


def build(out, spec, files=("data/x.csv",)):
    with staged_output(out, spec) as stage:
        rep = Report(stage, spec)
        for rel in files:
            rep.write_file(rel, "1\n")
        rep.write(runtime_s=0.1)


def test_new_folder_gets_report_and_manifest(tmp_path):
    out = tmp_path / "rep"
    s = make_spec("alpha")
    build(out, s)
    man = json.loads((out / "study.json").read_text())
    assert man["study"] == "alpha" and man["spec_hash"] == s.digest
    assert set(man["files"]) == {"report.md", "data/x.csv"}
    assert (out / "report.md").read_text().startswith("# alpha")
    # no staging folders left beside it
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]


def test_other_study_is_refused_and_folder_untouched(tmp_path):
    out = tmp_path / "rep"
    build(out, make_spec("alpha"))
    before = {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(InputError) as e:
        build(out, make_spec("beta"))
    assert "holds the report of study 'alpha', not 'beta'" in str(e.value)
    after = {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert before == after


def test_folder_with_foreign_files_is_refused(tmp_path):
    out = tmp_path / "rep"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="not empty and holds no smo-tune report"):
        check_output(out, make_spec("alpha"))
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(InputError, match="is a file"):
        check_output(f, make_spec("alpha"))
    (tmp_path / "empty").mkdir()
    assert check_output(tmp_path / "empty", make_spec("alpha")) == "new"


def test_same_study_refreshes_as_a_whole(tmp_path):
    out = tmp_path / "rep"
    build(out, make_spec("alpha"), files=("data/old.csv", "data/keep.csv"))
    # a changed spec of the same study replaces the folder: no stale file survives
    s2 = make_spec("alpha", nrmse=5.0)
    assert check_output(out, s2) == "refresh"
    build(out, s2, files=("data/keep.csv",))
    assert not (out / "data/old.csv").exists() and (out / "data/keep.csv").exists()
    assert json.loads((out / "study.json").read_text())["spec_hash"] == s2.digest


def test_failed_run_keeps_previous_report(tmp_path):
    out = tmp_path / "rep"
    build(out, make_spec("alpha"))
    md = (out / "report.md").read_text()
    with pytest.raises(RuntimeError):
        with staged_output(out, make_spec("alpha")) as stage:
            (stage / "half.csv").write_text("1")
            raise RuntimeError("boom")
    assert (out / "report.md").read_text() == md and not (out / "half.csv").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]


def test_a_failed_run_leaves_no_folder_it_made(tmp_path):
    (tmp_path / "new").mkdir()
    with pytest.raises(RuntimeError):
        with staged_output(tmp_path / "new" / "deep" / "er" / "rep", make_spec("alpha")):
            raise RuntimeError("boom")
    assert [p.name for p in tmp_path.rglob("*")] == ["new"]


def test_tables_figures_and_markdown(tmp_path):
    import matplotlib.pyplot as plt

    s = make_spec("alpha")
    rep = Report(tmp_path, s)
    df = pd.DataFrame({"text": ["a|b", "c"], "v": [1234.5678, np.nan], "ok": [True, False]})
    rep.table("t", df, caption="A table")
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    rep.figure("f", fig, caption="A figure")
    md = rep.markdown()
    assert "![A figure](figures/f.png)" in md and "[data/t.csv](data/t.csv)" in md
    assert "a\\|b" in md  # a pipe inside a cell does not break the table
    assert (tmp_path / "figures/f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    back = pd.read_csv(tmp_path / "data/t.csv")
    assert list(back.columns) == ["text", "v", "ok"]
    np.testing.assert_allclose(back["v"][0], 1234.5678, rtol=1e-9)
    with pytest.raises(ValueError, match="written twice"):
        rep.csv("t", df)


def test_fmt_and_markdown_table():
    assert fmt(float("nan")) == "—" and fmt(float("inf")) == "∞"
    assert fmt(True) == "yes" and fmt(np.float64(0.12345)) == "0.123"
    assert fmt(1.5e-5) == "1.50e-05" and fmt(3) == "3"
    t = markdown_table(pd.DataFrame({"a": [1.0], "b": ["x"]}))
    assert t.splitlines() == ["| a | b |", "| --- | --- |", "| 1 | x |"]


# -- user files, debris of killed runs, modes ------------------------------------------------
def _tree(folder):
    return {
        p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()
    }


def test_a_rerun_keeps_the_files_the_user_added(tmp_path):
    out = tmp_path / "rep"
    build(out, make_spec("alpha"), files=("data/old.csv", "data/x.csv"))
    (out / "notes.txt").write_text("mine")
    (out / "data" / "mine.csv").write_text("my numbers")
    (out / "scratch" / "deep").mkdir(parents=True)
    (out / "scratch" / "deep" / "a.txt").write_text("a")
    (out / "empty").mkdir()
    build(out, make_spec("alpha", nrmse=5.0), files=("data/x.csv", "figures/f.png"))
    tree = _tree(out)
    assert tree["notes.txt"] == b"mine" and tree["data/mine.csv"] == b"my numbers"
    assert tree["scratch/deep/a.txt"] == b"a" and (out / "empty").is_dir()
    assert "data/old.csv" not in tree  # listed by the old study.json: replaced
    man = json.loads((out / "study.json").read_text())
    assert set(man["files"]) == {"report.md", "data/x.csv", "figures/f.png"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]
    build(out, make_spec("alpha"))  # and again: still kept
    assert _tree(out)["notes.txt"] == b"mine"


def test_a_user_file_where_the_new_report_writes_is_refused_and_nothing_changes(tmp_path):
    out = tmp_path / "rep"
    build(out, make_spec("alpha"))
    (out / "data" / "new.csv").write_text("mine")
    before = _tree(out)
    with pytest.raises(InputError) as e:
        build(out, make_spec("alpha"), files=("data/x.csv", "data/new.csv"))
    msg = str(e.value)
    assert "'data/new.csv' is not part of the previous report" in msg and "\n" not in msg
    assert _tree(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]


def test_folders_take_the_umask_mode(tmp_path):
    old = os.umask(0o022)
    try:
        out = tmp_path / "rep"
        build(out, make_spec("alpha"))
        assert stat.S_IMODE(out.stat().st_mode) == 0o755
        assert stat.S_IMODE((out / "data").stat().st_mode) == 0o755
        assert stat.S_IMODE((out / "data" / "x.csv").stat().st_mode) == 0o644
        os.umask(0o077)
        build(out, make_spec("alpha"))
        assert stat.S_IMODE(out.stat().st_mode) == 0o700
    finally:
        os.umask(old)


# a process that builds a report and dies (SIGKILL from the test, or os._exit at the K-th
# os.replace of the swap): what a kill -9 leaves behind
_KILLED = r"""
import os, sys, time
from studies import spec as spec_mod
from studies.report import Report, staged_output

out, die_at = sys.argv[1], int(sys.argv[2])
raw = {"study": {"name": "alpha", "kind": "paper"},
       "cases": [{"label": "a", "scenario": "chicane-60",
                  "fosmo": "paper-fosmo-60", "sosmo": "paper-sosmo-60"}],
       "claims": {"nrmse_max": 10.0}}
spec = spec_mod.from_dict(raw)
with staged_output(out, spec) as stage:
    rep = Report(stage, spec)
    rep.write_file("data/x.csv", "2\n")
    rep.write(runtime_s=0.1)
    if die_at == 0:
        print("ready", flush=True)
        time.sleep(120)
    real, calls = os.replace, [0]

    def dying(a, b):
        calls[0] += 1
        if calls[0] == die_at:
            os._exit(9)
        real(a, b)

    os.replace = dying
"""


def _start_killed(out, die_at):
    root = Path(__file__).resolve().parents[1]
    return subprocess.Popen(
        [sys.executable, "-c", _KILLED, str(out), str(die_at)],
        cwd=root,
        stdout=subprocess.PIPE,
        text=True,
    )


def test_staging_debris_of_a_killed_run_is_cleaned_by_the_next_run(tmp_path):
    out = tmp_path / "rep"
    build(out, make_spec("alpha"))
    (out / "notes.txt").write_text("mine")
    p = _start_killed(out, 0)
    assert p.stdout.readline().strip() == "ready"
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    debris = [q.name for q in tmp_path.iterdir() if q.name != "rep"]
    assert len(debris) == 1 and debris[0].startswith(".rep.staging-")
    build(out, make_spec("alpha"))
    assert sorted(q.name for q in tmp_path.iterdir()) == ["rep"]
    assert (out / "notes.txt").read_text() == "mine"


def test_the_staging_folder_of_a_live_run_is_not_touched(tmp_path):
    out = tmp_path / "rep"
    p = _start_killed(out, 0)
    try:
        assert p.stdout.readline().strip() == "ready"
        live = [q for q in tmp_path.iterdir() if q.name.startswith(".rep.staging-")]
        assert len(live) == 1
        build(out, make_spec("alpha"))  # another run into the same folder meanwhile
        assert live[0].is_dir() and (live[0] / "data" / "x.csv").is_file()
    finally:
        p.kill()
        p.wait(timeout=30)


@pytest.mark.parametrize("die_at", [1, 2, 3])
def test_a_run_killed_during_the_swap_loses_neither_report_nor_user_file(tmp_path, die_at):
    # os.replace calls of the swap: 1 out -> .old, 2 staging -> out, 3 the user's file back
    out = tmp_path / "rep"
    build(out, make_spec("alpha"))
    (out / "notes.txt").write_text("mine")
    p = _start_killed(out, die_at)
    assert p.wait(timeout=60) == 9
    assert any(q.name.startswith(".rep.") for q in tmp_path.iterdir())  # debris left
    build(out, make_spec("alpha"), files=("data/y.csv",))
    assert sorted(q.name for q in tmp_path.iterdir()) == ["rep"]
    assert (out / "notes.txt").read_text() == "mine"
    assert set(json.loads((out / "study.json").read_text())["files"]) == {
        "report.md",
        "data/y.csv",
    }
    assert not (out / "data" / "x.csv").exists()


def test_write_csv_writes_the_bytes_pandas_writes(tmp_path):
    """The row-at-a-time path of an all-float frame and the pandas path of any other."""
    from studies.report import write_csv

    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 3)) * 10.0 ** rng.integers(-300, 300, size=(200, 3))
    x[::7, 0] = np.nan
    x[1, 1], x[2, 1], x[3, 1], x[4, 2] = np.inf, -np.inf, -0.0, 123456789012.0
    frames = {
        "floats": pd.DataFrame(x, columns=["t", "nan_count", "fx_hat_FL"]),
        "empty": pd.DataFrame({"a": np.array([], dtype=float)}),
        "mixed": pd.DataFrame({"case": ["60, km/h", 'say "x"'], "n": [1, 2], "v": [0.1, np.nan]}),
        "quoted name": pd.DataFrame({"a,b": [1.5, 2.5]}),
    }
    for name, df in frames.items():
        write_csv(df, tmp_path / f"{name}.csv")
        df.to_csv(tmp_path / f"{name}-pandas.csv", index=False, float_format="%.10g")
        got = (tmp_path / f"{name}.csv").read_bytes()
        assert got == (tmp_path / f"{name}-pandas.csv").read_bytes(), name


# -- what the project did not make is never followed or replaced ---------------------------
@pytest.mark.parametrize("marked", [False, True])
def test_a_symlink_planted_as_swap_debris_is_left_alone(tmp_path, marked, caplog):
    from studies.report import MARKER

    out = tmp_path / "rep"
    build(out, make_spec("alpha"))
    secret = tmp_path / "secret"
    secret.mkdir()
    (secret / "a.txt").write_text("s1")
    old = tmp_path / ".rep.old-abcd1234"
    old.mkdir()
    if marked:  # even with the marker, a report that is a symlink is not followed
        (old / MARKER).write_text("")
    (old / "report").symlink_to(secret)
    build(out, make_spec("alpha"))
    assert sorted(p.name for p in secret.iterdir()) == ["a.txt"]
    assert not (out / "a.txt").exists() and (old / "report").is_symlink()
    assert f"left {old} alone" in caplog.text


def test_an_out_that_is_a_symlink_is_written_through(tmp_path):
    target = tmp_path / "target"
    target.mkdir()
    link = tmp_path / "link"
    link.symlink_to(target)
    build(link, make_spec("alpha"))
    build(link, make_spec("alpha"))  # and refreshed through it
    assert link.is_symlink() and (target / "study.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "target"]
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    with pytest.raises(InputError, match="is a symlink to .*, which is not a folder"):
        build(tmp_path / "dangling", make_spec("alpha"))
    assert not (tmp_path / "nowhere").exists()


def test_an_empty_working_directory_is_a_fine_out(tmp_path, monkeypatch):
    here = tmp_path / "empty"
    here.mkdir()
    monkeypatch.chdir(here)
    inode = os.stat(".").st_ino
    build(".", make_spec("alpha"))
    assert os.stat(".").st_ino == inode  # filled in place, not replaced
    assert sorted(p.name for p in here.iterdir()) == ["data", "report.md", "study.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty"]


def test_a_namespace_keeps_the_files_of_two_parts_of_one_kind_apart(tmp_path):
    """Two pareto parts of a composite write the same names; the runner's namespace
    (``PART-``) keeps them apart, and a file written twice is still refused."""
    import pandas as pd

    from studies import spec as spec_mod
    from studies.report import Report

    r = Report(tmp_path, spec_mod.load("paper", quick=True))
    df = pd.DataFrame({"a": [1.0]})
    for ns in ("pareto-enc-2048-", "pareto-abs-48-"):
        r.namespace = ns
        assert r.csv("pareto-overview", df) == f"data/{ns}pareto-overview.csv"
    assert (tmp_path / "data/pareto-abs-48-pareto-overview.csv").is_file()
    with pytest.raises(ValueError, match="written twice"):
        r.csv("pareto-overview", df)


def test_lead_summary_lines_come_first_in_the_order_they_were_given(tmp_path):
    rep = Report(tmp_path, make_spec("alpha"))
    rep.add_summary("part one")
    rep.add_summary("lead one", lead=True)
    rep.add_summary("part two")
    rep.add_summary("lead two", lead=True)
    md = rep.markdown()
    body = md[md.index("## Summary") :]
    assert [body.index(x) for x in ("lead one", "lead two", "part one", "part two")] == sorted(
        body.index(x) for x in ("lead one", "lead two", "part one", "part two")
    )


def test_an_old_report_half_deleted_by_a_killed_swap_is_removed(tmp_path, caplog):
    """A kill -9 while the swap deletes the previous report leaves ``.rep.old-*`` with
    part of it and no study.json; the next run removes it (main 8d1039e kept it for ever,
    "would overwrite files in rep"), and keeps the user's file."""
    from studies.report import MARKER

    out = tmp_path / "rep"
    build(out, make_spec("alpha"))
    (out / "notes.txt").write_text("mine")  # already moved back before the deletion
    old = tmp_path / ".rep.old-abcd1234"
    (old / "report" / "data").mkdir(parents=True)
    (old / MARKER).write_text("")
    (old / "report" / "report.md").write_text("old")
    (old / "report" / "data" / "x.csv").write_text("1\n")
    build(out, make_spec("alpha"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]
    assert (out / "notes.txt").read_text() == "mine" and "kept" not in caplog.text


def test_debris_is_deleted_with_its_marker_last(tmp_path, monkeypatch):
    """A deletion that dies half-way leaves a folder still marked as the tool's."""
    from studies import output
    from studies.report import MARKER

    folder = tmp_path / ".rep.staging-abcd1234"
    (folder / "figures").mkdir(parents=True)
    (folder / MARKER).write_text("")
    (folder / "a.png").write_text("x")
    seen: list[str] = []
    real = Path.unlink

    def unlink(self, missing_ok=False):
        seen.append(self.name)
        return real(self, missing_ok=missing_ok)

    monkeypatch.setattr(Path, "unlink", unlink)
    output._remove(folder)
    assert not folder.exists() and seen[-1] == MARKER
