"""Report folder: the output guard, whole-folder refresh, Markdown tables, CSV and PNG files."""

from __future__ import annotations

import json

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
            {"label": "a", "scenario": "chicane-60", "fosmo": "f", "sosmo": "s"},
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
