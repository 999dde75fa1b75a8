"""``smo.runs.run_presets`` against the slow path: one ``smo.observe`` call per preset."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import smo
import smo.presets as P
from models import InputError
from models.encoder import Encoder
from models.synthetic import synthetic
from smo.gains import FOSMOGains, SOSMOGains
from smo.runs import HISTORY_KEYS, run_presets


@pytest.fixture(scope="module")
def traj():
    # r = 0.3 m, J = 1.2 kg m^2 (U = -0.25), a slowly swinging force, 1.5 s at 1 kHz
    return synthetic(
        "sine",
        duration=1.5,
        fx=150.0,
        fx_offset=40.0,
        freq=0.7,
        omega0=50.0,
        radius=0.3,
        inertia=1.2,
    )


@pytest.fixture(scope="module")
def mixed():
    """Two observers, three starts, a rule preset and a per-wheel one."""
    per_wheel = P.Preset.from_gains(
        "per-wheel",
        SOSMOGains(alpha=[20.0, 25.0, 30.0, 35.0], beta=120.0, tau=0.04),
        init="truth",
    )
    tuned = P.Preset.from_gains(
        "tuned-fosmo", FOSMOGains(lambda1=3.0, lambda2=90.0, lambda3=-2000.0), init="paper"
    )
    ff = P.Preset.from_gains(  # the same kind as paper-sosmo-*, in another group: its form
        "ff-sosmo", SOSMOGains(alpha=5.0, beta=80.0, tau=0.02), init="paper", form="feedforward"
    )
    names = ["paper-sosmo-80", "paper-fosmo-60", "levant", "paper-fosmo-80", "paper-sosmo-60"]
    names += ["paper-sosmo-80-implicit", "kalman-enc2048"]
    return [per_wheel, *map(P.load, names), tuned, ff]


def one_by_one(traj, presets, *, init=None, **kw):
    """The slow path: each preset alone, rows and histories as run_presets gives them."""
    rows, hist = [], {}
    for p in presets:
        start = init or p.init
        g = p.gains_for(traj)
        res = smo.observe(traj, g, init=start, scheme=p.scheme, form=p.form, record=[0], **kw)
        m = res.metrics.copy()
        m.insert(0, "form", p.form)
        m.insert(0, "scheme", p.scheme)
        m.insert(0, "init", start)
        m.insert(0, "preset", p.name)
        rows.append(m)
        hist[p.name] = {k: res.history[k][:, 0, :] for k in HISTORY_KEYS}
    return pd.concat(rows, ignore_index=True), hist


def check_same(got, want):
    # "setting" is the lane in a batched call; everything else must be identical
    pd.testing.assert_frame_equal(
        got.drop(columns="setting"), want.drop(columns="setting"), check_exact=True
    )


def test_batched_groups_equal_separate_observe_calls(traj, mixed):
    runs = run_presets(traj, mixed, record=True)
    metrics, hist = runs  # a tuple as well
    want, want_hist = one_by_one(traj, mixed)
    check_same(metrics, want)
    assert list(dict.fromkeys(metrics["preset"])) == [p.name for p in mixed]
    assert list(metrics["wheel"][:4]) == ["FL", "FR", "RL", "RR"]
    for p in mixed:
        for k in HISTORY_KEYS:
            assert hist[p.name][k].shape == (traj.n, 4)
            np.testing.assert_array_equal(hist[p.name][k], want_hist[p.name][k])
    # each (observer, init, scheme, form) group is one batch: settings 0..B-1 in the given
    # order; the feedforward SOSMO is a batch of its own
    sosmo = (metrics["observer"] == "sosmo") & (metrics["init"] == "paper")
    sosmo_fd = metrics[sosmo & (metrics["scheme"] == "euler") & (metrics["form"] == "plain")]
    assert list(dict.fromkeys(sosmo_fd["preset"])) == ["paper-sosmo-80", "levant", "paper-sosmo-60"]
    assert list(dict.fromkeys(sosmo_fd["setting"])) == [0, 1, 2]
    ff = metrics[sosmo & (metrics["form"] == "feedforward")]
    assert set(ff["preset"]) == {"ff-sosmo"} and set(ff["setting"]) == {0}


def test_one_start_for_all_and_names_or_paths(traj, mixed, tmp_path):
    path = P.save(mixed[0], tmp_path / "per-wheel.toml")
    given = [str(path), "paper-fosmo-60", "levant"]
    got = run_presets(traj, given, init="finite-difference").metrics
    want, _ = one_by_one(traj, [P.load(g) for g in given], init="finite-difference")
    check_same(got, want)
    assert set(got["init"]) == {"finite-difference"}


def test_encoder_and_mismatch_reach_every_preset(traj, mixed):
    enc = Encoder(noise_std=1e-4, seed=3)
    mm = smo.Mismatch(radius=1.03, inertia=0.9)
    got = run_presets(traj, mixed[:3], encoder=enc, mismatch=mm).metrics
    want, _ = one_by_one(traj, mixed[:3], encoder=enc, mismatch=mm)
    check_same(got, want)
    exact = run_presets(traj, mixed[:3]).metrics
    assert not np.array_equal(got["rmse_force"], exact["rmse_force"])


def test_metric_options_are_passed_on(traj, mixed):
    opts = {"band_abs": 5.0}
    got = run_presets(traj, mixed[:2], metrics=opts).metrics
    want, _ = one_by_one(traj, mixed[:2], metrics=opts)
    check_same(got, want)


def test_without_record_there_are_no_histories(traj):
    runs = run_presets(traj, ["levant"])
    assert runs.histories == {} and len(runs.metrics) == 4


def test_bad_preset_lists(traj, mixed):
    with pytest.raises(InputError, match="at least one preset"):
        run_presets(traj, [])
    with pytest.raises(InputError, match="preset 'levant' given twice"):
        run_presets(traj, ["levant", P.load("levant")])
    with pytest.raises(InputError, match="unknown preset 'nope'"):
        run_presets(traj, ["nope"])


def test_concat_keeps_each_preset_as_a_row():
    # (formerly studies.robustness.stack_gains, now Gains.concat)
    tr = synthetic("constant", duration=0.2)
    a, b = P.load("paper-sosmo-60"), P.load("paper-sosmo-80")
    g = SOSMOGains.concat([a.gains_for(tr), b.gains_for(tr)])
    assert g.n_settings == 2
    np.testing.assert_array_equal(g.broadcast()["alpha"][:, 0], [1.5, 10.0])
    with pytest.raises(InputError, match="concat got a FOSMOGains"):
        SOSMOGains.concat([a.gains_for(tr), P.load("paper-fosmo-60").gains_for(tr)])


def test_the_torque_only_preset_is_its_closed_form_scored_like_any_estimate(traj, tmp_path):
    """``quasi-static`` (smo.registry.DIRECT) has no gains: run beside an observer, its
    rows are smo.metrics.evaluate of (Cm - T)/r_hat with the run's model (bit for bit),
    with no speed estimate, and the observer's rows are what they are alone."""
    from smo.metrics import evaluate
    from smo.quasi_static import quasi_static

    mm = {"radius": 1.02}
    metrics, hist = run_presets(traj, ["quasi-static", "paper-sosmo-60"], mismatch=mm, record=True)
    qs = metrics[metrics["preset"] == "quasi-static"].reset_index(drop=True)
    ref = evaluate(traj, quasi_static(traj, mismatch=mm))
    for col in ("t_settle", "chattering", "nrmse_force", "rmse_force", "converged"):
        np.testing.assert_array_equal(qs[col].to_numpy(), ref[col].to_numpy())
    assert qs["rmse_omega"].isna().all() and (qs["init"] == "").all()
    np.testing.assert_array_equal(hist["quasi-static"]["fx_hat"], quasi_static(traj, mismatch=mm))
    assert np.isnan(hist["quasi-static"]["omega_hat"]).all()
    alone = run_presets(traj, ["paper-sosmo-60"], mismatch=mm)[0]
    so = metrics[metrics["preset"] == "paper-sosmo-60"].reset_index(drop=True)
    pd.testing.assert_frame_equal(so, alone.reset_index(drop=True), check_like=True)
    assert (qs["observer"] == "quasi-static").all()
    # no gains to give, and none accepted
    with pytest.raises(InputError, match="closed-form estimate with no gains"):
        P.load("quasi-static").gains_for(traj)
    bad = tmp_path / "qs.toml"
    bad.write_text('name = "q"\nobserver = "quasi-static"\n[gains]\nalpha = 1.0\n')
    with pytest.raises(InputError, match="unknown \\[gains\\] key 'alpha' for quasi-static"):
        P.load(bad)
    missing = tmp_path / "k.toml"
    missing.write_text('name = "k"\nobserver = "kalman"\n')
    with pytest.raises(InputError, match="missing required key 'gains'"):
        P.load(missing)
