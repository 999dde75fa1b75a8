"""A reduced robustness study on a synthetic trajectory; spreads and gain stacking."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest

from models.errors import InputError
from models.synthetic import synthetic
from studies import robustness
from studies import spec as spec_mod
from studies.runner import run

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
    assert len(summ) == 4 * 2  # conditions x presets
    assert set(summ["preset"]) == {"paper-fosmo-80", "paper-sosmo-80"}
    per_wheel = pd.read_csv(built / "data/robustness-conditions-per-wheel.csv")
    assert len(per_wheel) == 4 * 2 * 4
    # physics: 0.02 rad of angle noise spoils SOSMO's force estimate, the ideal sensor does not
    sos = summ[summ["preset"] == "paper-sosmo-80"].set_index("group")
    assert sos.loc["angle noise", "nrmse_force"] > 3 * sos.loc["baseline", "nrmse_force"]
    md = (built / "report.md").read_text()
    # a 48-tooth ring (q = 2 pi / 48 rad) seen 1 ms apart: a finite-difference start is
    # 0 or q/dt = 131 rad/s, at least min(57, 131 - 57) = 57 rad/s away from omega(0)
    err = float(re.search(r"abs-48: up to ([0-9.]+) rad/s", md).group(1))
    assert err >= 57.0 - 0.5
    for f in ("robustness-t-conv", "robustness-chattering", "robustness-nrmse-force"):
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
            "t_conv": v,
            "chattering": v * 2,
            "nrmse_force": np.nan,
            "n_unconverged": (v > 3).astype(int),
            "n_diverged": 0,
        }
    )
    sp = robustness.spreads(ms, ["p"]).iloc[0]
    q = np.percentile(v, [5, 25, 50, 75, 95])
    assert sp["t_conv_median"] == pytest.approx(q[2], rel=1e-12)
    assert sp["t_conv_iqr"] == f"{q[1]:.3g}–{q[3]:.3g}"
    assert sp["chattering_p5_p95"] == f"{2 * q[0]:.3g}–{2 * q[4]:.3g}"
    assert sp["converged"] == pytest.approx(np.mean(v <= 3))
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
    np.testing.assert_allclose(row["phi_max_rad_s2"], 0.29 * row["fx_max_abs_N"] / 0.9, rtol=1e-6)
    assert bool(row["beta_covers_phi"]) == (row["beta_rad_s2"] > row["phi_max_rad_s2"])
