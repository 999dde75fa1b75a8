"""A reduced robustness study on a synthetic trajectory; spreads and gain stacking."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest

import smo
from models.errors import InputError
from models.synthetic import synthetic
from studies import robustness
from studies import spec as spec_mod
from studies.runner import run
from studies.schema import Source

STUDY = """
[study]
name = "mini-robustness"
kind = "robustness"

[presets]
paper = ["paper-fosmo-80", "paper-sosmo-80"]

[observer_start]

[conditions]
scenario = "s.npz"
encoders = ["abs-48"]
angle_noise = [0.02]
mismatch = [{ label = "J +10 %", inertia = 1.1 }]

[[heatmaps]]
observer = "sosmo"
x = "alpha"
y = "beta"
x_range = [2.0, 50.0]
y_range = [60.0, 600.0]
n = [3, 2]
fixed = { tau = 0.03 }
"""


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    d = tmp_path_factory.mktemp("rob")
    synthetic("sine", duration=2.0, fx=200.0, fx_offset=60.0, freq=0.5, omega0=57.0).save(
        d / "s.npz"
    )
    (d / "r.toml").write_text(STUDY.replace("[observer_start]\n", ""))
    mp = pytest.MonkeyPatch()
    mp.setenv("SMO_TUNE_CACHE", str(d / "cache"))
    md = run(spec_mod.load(d / "r.toml"), d / "out", quiet=True)
    yield md.parent
    mp.undo()


def test_conditions_table_and_figures(built):
    summ = pd.read_csv(built / "data/robustness-conditions.csv")
    assert list(dict.fromkeys(summ["group"])) == [
        "baseline",
        "encoder",
        "angle noise",
        "model mismatch",
    ]
    qs = "torque-only estimate"
    assert len(summ) == 4 * 4  # conditions x (presets + the zero and torque-only estimates)
    assert set(summ["preset"]) == {"paper-fosmo-80", "paper-sosmo-80", "zero estimator", qs}
    per_wheel = pd.read_csv(built / "data/robustness-conditions-per-wheel.csv")
    assert len(per_wheel) == 4 * 4 * 4
    # one start for every preset (the default), none for the two baselines
    presets_rows = per_wheel[~per_wheel["preset"].isin(["zero estimator", qs])]
    assert set(presets_rows["init"]) == {"ls-slope"}
    # the zero estimator fails the NRMSE limit under every condition (it ignores the sensor)
    zero = summ[summ["preset"] == "zero estimator"]
    assert (zero["nrmse_force"] > 4 * smo.NRMSE_LIMIT).all() and (zero["n_unsettled"] > 0).all()
    assert "zero estimator" in (built / "report.md").read_text()
    # the torque-only estimate ignores the sensor and follows the observer's radius:
    # the same figures under every encoder and noise condition, others under r/J mismatch
    q = summ[summ["preset"] == qs].set_index("condition")["nrmse_force"]
    sensor = summ[(summ["preset"] == qs) & summ["group"].isin(["encoder", "angle noise"])]
    np.testing.assert_allclose(sensor["nrmse_force"], q.iloc[0], rtol=1e-12)
    # physics: FOSMO tracks the force from the ideal sensor; 0.02 rad of angle noise (a
    # derivative of 20 rad/s per sample at 1 kHz, far above lambda1) spoils it
    fos = summ[summ["preset"] == "paper-fosmo-80"].set_index("group")
    assert fos.loc["baseline", "n_diverged"] == 0
    assert fos.loc["baseline", "nrmse_force"] < smo.NRMSE_LIMIT
    noisy = fos.loc["angle noise"]
    assert noisy["n_diverged"] > 0 or noisy["nrmse_force"] > 3 * fos.loc["baseline", "nrmse_force"]
    md = (built / "report.md").read_text()
    # a 48-tooth ring (q = 2 pi / 48 rad) at 1 kHz: the least-squares slope over 21
    # samples is off by at most about 1.5 q / 20 ms = 9.8 rad/s (smo.observe.ls_slope),
    # where a two-sample difference is off by at least 57 rad/s (below)
    err = float(re.search(r"abs-48: up to ([0-9.]+) rad/s", md).group(1))
    assert err < 1.5 * (2 * np.pi / 48) / 0.02 + 0.5
    for f in ("robustness-t-settle", "robustness-chattering", "robustness-nrmse-force"):
        assert f"](figures/{f}.png)" in md


def test_heatmap_grid_is_the_log_grid(built):
    h = pd.read_csv(built / "data/robustness-heatmap-sosmo-alpha-beta.csv")
    assert len(h) == 6
    np.testing.assert_allclose(sorted(set(h["alpha"])), np.geomspace(2, 50, 3), rtol=1e-12)
    np.testing.assert_allclose(sorted(set(h["beta"])), np.geomspace(60, 600, 2), rtol=1e-12)
    # setting order is row-major over (beta, alpha)
    np.testing.assert_allclose(h["alpha"][:3], np.geomspace(2, 50, 3), rtol=1e-12)


def test_spreads_are_the_percentiles():
    rng = np.random.default_rng(7)
    v = rng.lognormal(size=40)
    ms = pd.DataFrame(
        {
            "preset": "p",
            "t_settle": v,
            "chattering": v * 2,
            "nrmse_force": np.nan,
            "n_unsettled": (v > 3).astype(int),
            "n_diverged": 0,
        }
    )
    sp = robustness.spreads(ms, ["p"]).iloc[0]
    q = np.percentile(v, [5, 25, 50, 75, 95])
    assert sp["t_settle_median"] == pytest.approx(q[2], rel=1e-12)
    assert sp["t_settle_iqr"] == f"{q[1]:.3g}–{q[3]:.3g}"
    assert sp["chattering_p5_p95"] == f"{2 * q[0]:.3g}–{2 * q[4]:.3g}"
    assert sp["settled"] == pytest.approx(np.mean(v <= 3))
    assert sp["nrmse_force_iqr"] == "—"


def test_heatmap_needs_every_gain(tmp_path):
    text = STUDY.replace("fixed = { tau = 0.03 }", "fixed = {}").replace("[observer_start]\n", "")
    (tmp_path / "r.toml").write_text(text)
    s = spec_mod.load(tmp_path / "r.toml")
    tr = synthetic("constant", duration=0.2)
    with pytest.raises(InputError, match="set tau in 'fixed'"):
        robustness.heatmap_grid(s.body.heatmaps[0], tr)


def test_beta_against_the_analytic_perturbation(built):
    # synthetic truth, no unmodelled torque: max|Phi| = r max|Fx| / J exactly
    b = pd.read_csv(built / "data/robustness-beta-vs-perturbation.csv")
    assert set(b["preset"]) == {"paper-sosmo-80"}
    row = b.iloc[0]
    np.testing.assert_allclose(row["phi_max"], 0.29 * row["fx_max_N"] / 0.9, rtol=1e-6)
    np.testing.assert_allclose(row["fx_covered_N"], 150.0 * 0.9 / 0.29, rtol=1e-9)  # CSV
    assert bool(row["holds"]) == (row["beta"] > row["phi_max"])
    assert "Condition (24)" in (built / "report.md").read_text()


def test_conditions_one_change_at_a_time(tmp_path):
    import smo
    from models.encoder import Encoder

    (tmp_path / "r.toml").write_text(
        STUDY.replace("[observer_start]\n", "")
        .replace('scenario = "s.npz"', 'scenario = "chicane-60"\nsurfaces = ["wet"]')
        .replace("[[heatmaps]]", 'scenarios = ["brake"]\n[[heatmaps]]')
    )
    conds = robustness.conditions(spec_mod.load(tmp_path / "r.toml").body)
    assert [(c.group, c.label) for c in conds] == [
        ("baseline", "chicane-60, ideal sensor"),
        ("encoder", "abs-48"),
        ("angle noise", "noise 0.02 rad"),
        ("road", "road wet"),
        ("model mismatch", "J +10 %"),
        ("scenario", "brake"),
    ]
    base, enc, noise, road, mism, scen = conds
    assert base.encoder is None and base.mismatch is None and enc.source == base.source
    assert isinstance(noise.encoder, Encoder) and noise.encoder.noise_std == 0.02
    assert road.source.overrides == {"surface": "wet"} and road.source.scenario == "chicane-60"
    assert isinstance(mism.mismatch, smo.Mismatch) and mism.mismatch.inertia.tolist() == [1.1] * 4
    assert scen.source.scenario == "brake" and scen.encoder is None


def test_start_errors_of_the_starts_that_read_the_angle():
    from models.encoder import Encoder, encoder
    from smo import presets

    tr = synthetic("constant", duration=0.2, omega0=57.0)
    src = Source(trajectory="x.npz")

    class Ctx:
        def trajectory(self, s):
            return tr

    conds = [
        robustness.Condition("baseline", "ideal", src),
        robustness.Condition("encoder", "fine", src, encoder=Encoder()),
        robustness.Condition("encoder", "abs-48", src, encoder=encoder("abs-48")),
    ]
    fd = {"f": presets.load("paper-fosmo-60")}  # init = finite-difference
    e = robustness.start_errors(conds, fd, Ctx())
    assert list(e["condition"]) == ["fine", "abs-48"]  # only sensor conditions
    assert set(e["init"]) == {"finite-difference"}
    assert e["error_max"].iloc[0] < 0.5  # the true angle: (phi_1 - phi_0)/dt ~ omega(0)
    # one 48-tooth count (2 pi / 48 rad) per 1 ms or none: at least 57 rad/s off
    assert e["error_max"].iloc[1] >= 57.0 - 0.5
    # the least-squares slope over 20 ms: within ~1.5 q / w = 9.8 rad/s on the ring
    ls = robustness.start_errors(conds, fd, Ctx(), "ls-slope")
    assert set(ls["init"]) == {"ls-slope"} and ls["error_max"].iloc[1] < 10.0
    none = robustness.start_errors(conds, {"s": presets.load("paper-sosmo-60")}, Ctx())
    assert none.empty and list(none.columns) == ["init", "condition", "error_max"]


def test_heatmap_marks_say_when_a_presets_other_gains_differ():
    from smo import presets

    tr = synthetic("constant", duration=0.6, omega0=57.0, fx=100.0)
    (hm,) = spec_mod.from_dict(
        {
            "study": {"name": "h", "kind": "robustness"},
            "presets": {"paper": []},
            "heatmaps": [
                {
                    "observer": "sosmo",
                    "x": "alpha",
                    "y": "beta",
                    "x_range": [1.0, 20.0],
                    "y_range": [50.0, 500.0],
                    "n": [2, 2],
                    "fixed": {"tau": 0.03},
                }
            ],
        }
    ).body.heatmaps
    ps = {n: presets.load(n) for n in ("paper-sosmo-80", "paper-fosmo-60")}
    h = robustness.heatmap_frames(hm, ps, tr)
    assert h.fixed_text == "tau = 0.03" and len(h.cells) == 4
    assert h.marks == {"paper-sosmo-80 (tau = 0.05)": (10.0, 150.0)}  # FOSMO: not on the map
