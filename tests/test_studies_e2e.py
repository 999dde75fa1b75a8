"""A reduced paper study end to end through the CLI, on synthetic trajectories."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from models.synthetic import synthetic
from studies.cli import main

STUDY = """
[study]
name = "mini-paper"
kind = "paper"
title = "Mini paper study"

[observer]
init = "finite-difference"

[[cases]]
label = "60 km/h"
trajectory = "s60.npz"
fosmo = "paper-fosmo-60"
sosmo = "paper-sosmo-60"

[[cases]]
label = "80 km/h"
trajectory = "s80.npz"
fosmo = "paper-fosmo-80"
sosmo = "paper-sosmo-80"

[claims]
nrmse_max = NRMSE
"""


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("study")
    # known forces (no tire model): a slow swing as in the chicane, seconds long
    synthetic("sine", duration=2.5, fx=250.0, fx_offset=80.0, freq=0.5, omega0=57.0).save(
        d / "s60.npz"
    )
    synthetic("sine", duration=2.5, fx=300.0, fx_offset=80.0, freq=0.5, omega0=76.0).save(
        d / "s80.npz"
    )
    return d


def write_spec(d, nrmse: float, name: str = "mini.toml", one_case: bool = False):
    text = STUDY.replace("NRMSE", repr(float(nrmse)))
    if one_case:  # the 60 km/h case only (a cheaper rerun)
        text = text[: text.index('[[cases]]\nlabel = "80 km/h"')] + text[text.index("[claims]") :]
    p = d / name
    p.write_text(text, encoding="utf-8")
    return p


@pytest.fixture(scope="module")
def built(study_dir, tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv("SMO_TUNE_CACHE", str(tmp_path_factory.mktemp("cache")))
    out = study_dir / "out"
    rc = main(["study", str(write_spec(study_dir, 10.0)), "--out", str(out), "-q"])
    yield out, rc
    mp.undo()


def test_report_files_and_csv_columns(built):
    out, rc = built
    assert rc == 0
    man = json.loads((out / "study.json").read_text())
    assert man["study"] == "mini-paper"
    for rel in man["files"]:
        assert (out / rel).is_file(), rel
    figs = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert "paper-vehicle-states.png" in figs
    for obs in ("fosmo", "sosmo"):
        for q in ("omega", "fx"):
            for case in ("60-km-h", "80-km-h"):
                assert f"paper-{obs}-{q}-{case}.png" in figs
    md = (out / "report.md").read_text()
    for f in figs:  # every figure is shown inline
        assert f"](figures/{f})" in md
    m = pd.read_csv(out / "data/paper-metrics.csv")
    for col in (
        "case",
        "observer",
        "preset",
        "wheel",
        "settled",
        "t_settle",
        "t_conv",
        "chattering",
        "chatter_early",
        "chatter_late",
        "rmse_force",
        "nrmse_force",
        "rmse_omega",
        "diverged",
    ):
        assert col in m.columns, col
    # cases x (observers + the zero estimator + the torque-only estimate) x wheels
    assert len(m) == 2 * 4 * 4
    assert set(m["wheel"]) == {"FL", "FR", "RL", "RR"}
    assert set(m["observer"]) == {"fosmo", "sosmo", "zero", "quasi-static"}
    assert "zero estimator" in md and (out / "data/paper-vs-zero.csv").is_file()
    c = pd.read_csv(out / "data/paper-claims.csv")
    assert list(c.columns) == [
        "claim",
        "case",
        "paper",
        "verdict",
        "holds",
        "value",
        "threshold",
        "unit",
        "detail",
    ]
    e = pd.read_csv(out / "data/paper-sosmo-estimates-60-km-h.csv")
    assert {"t", "fx_FL", "fx_hat_FL", "omega_RR", "omega_hat_RR"} <= set(e.columns)
    tr = np.load(out.parent / "s60.npz")
    np.testing.assert_allclose(e["fx_FL"], tr["fx"][:, 0], rtol=1e-9, atol=1e-6)
    cond = pd.read_csv(out / "data/paper-conditions.csv")
    assert {"case", "observer", "wheel", "condition", "lhs", "rhs", "holds"} <= set(cond.columns)


def test_claims_follow_the_metrics_not_the_text(built, study_dir, tmp_path):
    out, _ = built
    m = pd.read_csv(out / "data/paper-metrics.csv")
    c = pd.read_csv(out / "data/paper-claims.csv")
    # independent recomputation of "tracks Fx" from the metrics CSV: every wheel below the
    # limit, and neither the zero estimator's rows of the same case nor the torque-only
    # estimate's
    for (case, obs), g in m.groupby(["case", "observer"]):
        if obs in ("zero", "quasi-static"):
            continue
        expect = bool(g["nrmse_force"].notna().all() and (g["nrmse_force"] < 10.0).all())
        for base in ("zero", "quasi-static"):
            b = m[(m["case"] == case) & (m["observer"] == base)]["nrmse_force"]
            assert len(b) == 4
            expect &= not bool((b < 10.0).all())
        row = c[(c["claim"] == f"{obs}-tracks-fx") & (c["case"] == case)]
        assert bool(row["holds"].iloc[0]) == expect
    # change an input (the threshold), the verdict and the report change with it
    worst = m.groupby(["case", "observer"])["nrmse_force"].max()
    assert np.isfinite(worst).any()
    strict = float(np.nanmin(worst)) / 2  # below every wheel's NRMSE: nothing tracks
    out2 = tmp_path / "strict"
    spec2 = write_spec(study_dir, strict, "strict.toml", one_case=True)
    assert main(["study", str(spec2), "--out", str(out2), "-q"]) == 0
    c2 = pd.read_csv(out2 / "data/paper-claims.csv")
    track = c2[c2["claim"].str.endswith("tracks-fx")]
    assert not track["holds"].any()
    md = (out2 / "report.md").read_text()
    assert md.count("**DOES NOT HOLD** — FOSMO tracks Fx") == 1
    assert set(c2["case"]) == {"60 km/h"}


def test_output_folder_of_another_study_is_refused(built, study_dir, capsys):
    out, _ = built
    other = (study_dir / "mini.toml").read_text().replace('"mini-paper"', '"other"')
    p = study_dir / "other.toml"
    p.write_text(other)
    before = (out / "report.md").read_text()
    assert main(["study", str(p), "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert "holds the report of study 'mini-paper', not 'other'" in err
    assert (out / "report.md").read_text() == before


def test_cli_unknown_study_exit_code_2():
    r = subprocess.run(
        [sys.executable, "-m", "studies.cli", "study", "nope", "--out", "x"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2
    assert r.stderr.startswith("smo-tune study: error: unknown study 'nope'; known: main")
    assert "paper" in r.stderr and "robustness" in r.stderr


def test_cli_list_names_every_study(capsys):
    assert main(["study", "--list"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in out] == [
        "main",
        "paper",
        "pareto",
        "pareto-abs-48",
        "pareto-enc-2048",
        "pareto-slip-abs-48",
        "pareto-slip-enc-2048",
        "robustness",
    ]
    assert "composite" in out[0]
