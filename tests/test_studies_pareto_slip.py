"""A pareto study on suites of the slip regime (tuning.regime), end to end on synthetic
trajectories: its fronts trade nrmse_force against fast_rms, its picks are named for
that, the driving-only comparisons are left out, and every knee is checked against the
torque-only estimate case by case (recounted here from the presets CSV)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from models.synthetic import synthetic
from studies import spec as spec_mod
from studies.runner import run

STUDY = """
[study]
name = "mini-slip"
kind = "pareto"

[tuning]
observers = ["fosmo", "kalman"]
suite = "train.toml"
test_suite = "test.toml"
trials = 8
batch = 4
seed = 3
nrmse_max = 80.0
workers = 1

[baseline]
seeds = 1
"""


def _suite_file(path, name, files):
    entries = "".join(f'\n[[scenario]]\nfile = "{f}"\n' for f in files)
    path.write_text(f'name = "{name}"\nencoder = "enc-2048"\nregime = "slip"\n{entries}')


@pytest.fixture(scope="module")
def slip(tmp_path_factory):
    d = tmp_path_factory.mktemp("slip")
    # a force cycled at 8 Hz on a wheel whose speed follows it: J dω/dt is a real part
    synthetic("sine", duration=1.5, fx=900.0, fx_offset=-1500.0, freq=8.0, omega0=80.0).save(
        d / "a.npz"
    )
    synthetic("sine", duration=1.5, fx=600.0, fx_offset=-900.0, freq=6.0, omega0=70.0).save(
        d / "b.npz"
    )
    _suite_file(d / "train.toml", "mini-train-slip", ["a.npz"])
    _suite_file(d / "test.toml", "mini-test-slip", ["b.npz"])
    (d / "s.toml").write_text(STUDY)
    mp = pytest.MonkeyPatch()
    mp.setenv("SMO_TUNE_CACHE", str(d / "cache"))
    md = run(spec_mod.load(d / "s.toml"), d / "out", quiet=True)
    yield md.parent, md.read_text()
    mp.undo()


def test_the_fronts_trade_nrmse_against_the_fast_part(slip):
    out, text = slip
    for label in ("fosmo", "kalman"):
        tr = pd.read_csv(out / f"data/pareto-{label}-trials.csv")
        assert {"nrmse_force", "fast_rms"} <= set(tr.columns) and "t_settle" not in tr.columns
        front = pd.read_csv(out / f"data/pareto-{label}-front.csv")
        # non-dominated in (nrmse_force, fast_rms): no point is beaten in both
        F = front[["nrmse_force", "fast_rms"]].to_numpy(float)
        for i in range(len(F)):
            assert not ((F <= F[i]).all(axis=1) & (F < F[i]).any(axis=1)).any()
    assert "front (nrmse_force against fast_rms) on the same axes" in text
    assert "settle" not in text[text.index("FOSMO: `") :].split("\n")[0]  # no t_settle talk
    assert "fast_rms = RMS of the error's fast part" in text
    assert "kalman-accurate.toml" in " ".join(p.name for p in (out / "presets").iterdir())
    # the comparisons of chattering at matched t_settle are the driving regime's only
    assert not (out / "data/pareto-claims.csv").exists()
    assert not list((out / "data").glob("pareto-dominance-*.csv"))
    assert not (out / "data/pareto-chattering-split.csv").exists()


def test_every_knee_is_counted_against_the_torque_only_estimate(slip):
    out, text = slip
    vs = pd.read_csv(out / "data/pareto-torque-only.csv")
    for label in ("fosmo", "kalman"):
        cmp = pd.read_csv(out / f"data/pareto-{label}-presets.csv")
        for which, case in (("train", "a#0"), ("test", "b#0")):
            sub = cmp[cmp["suite"] == which]
            knee = sub[sub["kind"] == "tuned (knee)"]
            if not len(knee):
                continue
            qs = float(sub[sub["kind"] == "torque-only estimate"][f"nrmse_force@{case}"].iloc[0])
            k = float(knee[f"nrmse_force@{case}"].iloc[0])
            k = np.inf if not np.isfinite(k) else k
            row = vs[(vs["suite"] == which) & (vs["estimator"] == label)].iloc[0]
            assert row["beats"] == int(k < qs) and row["cases"] == 1
            assert row["median_ratio"] == pytest.approx(k / qs)
    summary = text[text.index("## Summary") :].splitlines()
    first = next(x for x in summary if x.startswith("- "))
    assert "torque-only estimate (Cm − T)/r̂" in first  # the summary leads with it
