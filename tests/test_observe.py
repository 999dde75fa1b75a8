"""observe(): contract, isolation of diverged lanes, aggregates, gains, bad input."""

import dataclasses
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import smo
from models.errors import InputError
from models.synthetic import synthetic
from smo.gains import gains_from_dict
from smo.observe import ls_slope


@pytest.fixture(scope="module")
def traj():
    return synthetic("sine", duration=1.5, dt=1e-3, fx=250.0, fx_offset=150.0, freq=1.0)


@pytest.fixture(scope="module")
def fosmo_result(traj):
    U = -traj.radius / traj.inertia
    g = smo.FOSMOGains.from_damping(3.0, 150.0, [[0.7], [1.0], [1.5]], U)
    return smo.observe(traj, g, record=[2, 0], init="finite-difference")


def test_metrics_frame_contract(fosmo_result):
    m = fosmo_result.metrics
    assert isinstance(m, pd.DataFrame) and len(m) == 12
    need = {"setting", "wheel", "t_conv", "converged", "chattering", "rmse_force", "nrmse_force"}
    need |= {"rmse_omega", "diverged", "lambda1", "lambda2", "lambda3"}
    assert need <= set(m.columns)
    assert m["setting"].tolist() == [0] * 4 + [1] * 4 + [2] * 4
    assert m["wheel"].tolist() == ["FL", "FR", "RL", "RR"] * 3
    np.testing.assert_array_equal(m["lambda3"], fosmo_result.gains.broadcast()["lambda3"].ravel())


def test_history_contract(fosmo_result, traj):
    h = fosmo_result.history
    assert fosmo_result.record == [2, 0]
    for k in ("fx_hat", "omega_hat", "phi_hat"):
        assert h[k].shape == (traj.n, 2, 4)
    np.testing.assert_array_equal(h["t"], traj.t)
    # the state at t_0 is the initial state: x1_hat(0) = y(0), force 0
    np.testing.assert_array_equal(h["phi_hat"][0], np.broadcast_to(traj.phi[0], (2, 4)))
    np.testing.assert_array_equal(h["fx_hat"][0], 0.0)


def test_summary_is_explicit_wheel_aggregate(fosmo_result):
    s = fosmo_result.summary()
    m = fosmo_result.metrics
    assert s["setting"].tolist() == [0, 1, 2]
    for metric in smo.AGGREGATES:
        for agg in ("mean", "max"):
            want = m.groupby("setting")[metric].agg(agg).to_numpy()
            np.testing.assert_allclose(s[f"{metric}_{agg}"], want, rtol=1e-15)
    assert {"n_converged", "converged_all", "diverged_any", "lambda1"} <= set(s.columns)
    p = fosmo_result.per_setting(agg=["min"], metrics=["chattering"])
    np.testing.assert_allclose(p["chattering_min"], m.groupby("setting")["chattering"].min())
    with pytest.raises(InputError, match="unknown aggregation"):
        fosmo_result.per_setting(agg=["mode"])


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_diverged_lane_is_frozen_and_isolated(traj, backend):
    """A crazy setting between two sane ones: flagged, NaN history from the first bad
    sample, and the neighbours' metrics identical to running them alone."""
    lam2 = np.array([[150.0], [1e9], [200.0]])
    g = smo.FOSMOGains(lambda1=3.0, lambda2=lam2, lambda3=-4000.0)
    kw = {"init": "finite-difference", "chunk": 32, "backend": backend}
    res = smo.observe(traj, g, record=[0, 1], **kw)
    m = res.metrics
    assert m.loc[m.setting == 1, "diverged"].all()
    assert not m.loc[m.setting != 1, "diverged"].any()
    assert m.loc[m.setting == 1, "t_diverged"].max() < 0.01
    assert m.loc[m.setting == 1, ["chattering", "rmse_force"]].isna().all().all()
    assert (m.loc[m.setting == 1, "t_conv"] == traj.duration).all()
    assert np.isnan(res.history["fx_hat"][-1, 1]).all()
    assert np.isfinite(res.history["fx_hat"][:, 0]).all()
    assert res.summary()["diverged_any"].tolist() == [False, True, False]
    alone = smo.observe(traj, g.take([0, 2]), **kw).metrics
    cols = ["t_conv", "converged", "chattering", "rmse_force", "rmse_omega"]
    sane = m[m.setting != 1].reset_index(drop=True)
    pd.testing.assert_frame_equal(sane[cols], alone[cols])


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_sosmo_crazy_gain_isolated(traj, backend):
    g = smo.SOSMOGains(alpha=[[20.0], [1e12]], beta=[[300.0], [1e12]], tau=0.05)
    res = smo.observe(traj, g, chunk=16, backend=backend)
    m = res.metrics
    assert m["diverged"].tolist() == [False] * 4 + [True] * 4
    assert np.isfinite(m.loc[:3, "fast_rms"]).all()  # (a short run: no quiet second)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_encoder_is_applied_truth_kept(traj, backend):
    class Quantiser:
        def apply(self, tr):
            q = 2 * np.pi / 2048
            return tr.replace(phi=np.floor(tr.phi / q) * q)

    g = smo.SOSMOGains(alpha=20.0, beta=300.0, tau=0.05)
    res = smo.observe(traj, g, encoder=Quantiser(), record=[0], backend=backend)
    plain = smo.observe(traj, g, record=[0], backend=backend)
    assert res.trajectory is traj
    assert not np.array_equal(res.history["omega_hat"], plain.history["omega_hat"])
    assert np.all(res.metrics["rmse_omega"] < 1.5 * plain.metrics["rmse_omega"] + 1.0)


def test_init_truth_starts_on_truth(traj):
    g = smo.SOSMOGains(alpha=20.0, beta=300.0, tau=0.05)
    res = smo.observe(traj, g, record=[0], init="truth")
    np.testing.assert_allclose(res.history["omega_hat"][0, 0], traj.omega[0], rtol=1e-15)
    np.testing.assert_allclose(res.history["fx_hat"][0, 0], traj.fx[0], rtol=1e-12)


def test_ls_slope_start_is_exact_on_a_ramp_and_used_by_observe(traj):
    """The least-squares slope of an exactly linear angle is its slope; observe starts
    x2_hat there (and nowhere else: x1_hat(0) = y(0), force 0)."""
    dt = 1e-3
    t = np.arange(50) * dt
    y = np.outer(t, [10.0, 20.0, -5.0, 57.0]) + [1.0, 2.0, 3.0, 4.0]
    np.testing.assert_allclose(ls_slope(y, dt, 0.02), [10.0, 20.0, -5.0, 57.0], rtol=1e-10)
    g = smo.SOSMOGains(alpha=20.0, beta=300.0, tau=0.05)
    res = smo.observe(traj, g, record=[0], init="ls-slope")
    np.testing.assert_array_equal(res.history["omega_hat"][0, 0], ls_slope(traj.phi, dt, 0.02))
    np.testing.assert_array_equal(res.history["fx_hat"][0, 0], 0.0)
    assert smo.DEFAULT_COMPARISON_INIT == "ls-slope" in smo.INITS
    long = smo.InitialState("ls-slope", window=0.05)
    res = smo.observe(traj, g, record=[0], init=long)
    np.testing.assert_array_equal(res.history["omega_hat"][0, 0], ls_slope(traj.phi, dt, 0.05))
    with pytest.raises(InputError, match=r"InitialState\.window must be a finite number > 0"):
        smo.InitialState("ls-slope", window=0.0)


@pytest.mark.parametrize("name", ["chicane-60", "brake"])
@pytest.mark.parametrize("counts", [48, 2048])
def test_ls_slope_start_on_quantised_encoders(simulated, name, counts):
    """On an encoder with resolution q the quantisation error lies in [0, q), so the
    least-squares slope over n samples is off by less than q sum_{c>0} c / sum c^2
    (c_k = t_k - mean t) plus the drift omega' w / 2 of the window's centre; the two-sample
    difference can be off by q / dt. abs-48 at 60 km/h: the bound is 9.4 rad/s and the
    measured error ~1 rad/s, where the two-sample difference is off by 57-74 rad/s."""
    from models.encoder import Encoder

    tr = simulated(name)
    dt, w = 1e-3, smo.INITS["ls-slope"].window
    q = 2 * np.pi / counts
    n = int(round(w / dt)) + 1
    c = (np.arange(n) - 0.5 * (n - 1)) * dt
    drift = np.abs(np.diff(tr.omega[:n], axis=0)).max() / dt * w / 2
    bound = q * c[c > 0].sum() / (c @ c) + drift
    assert bound < 0.1 * q / dt  # the analytic bounds: far apart
    g = smo.SOSMOGains(alpha=20.0, beta=300.0, tau=0.05)
    err = {}
    for init in ("ls-slope", "finite-difference"):
        e = []
        for seed in range(4):
            enc = Encoder(counts_per_rev=counts, seed=seed)
            res = smo.observe(tr, g, encoder=enc, record=[0], init=init, metrics={"hold": 0.1})
            e.append(np.abs(res.history["omega_hat"][0, 0] - tr.omega[0]))
        err[init] = np.array(e)  # (seeds, wheels)
    assert err["ls-slope"].max() <= bound
    assert err["ls-slope"].mean() < 0.05 * err["finite-difference"].mean()


def test_from_damping_gives_requested_damping():
    U = -0.29 / 0.9
    g = smo.FOSMOGains.from_damping(2.0, 120.0, [[0.5], [1.0], [3.0]], U)
    l1, l2, l3 = (g.broadcast()[k][:, 0] for k in ("lambda1", "lambda2", "lambda3"))
    # s^2 + (l2/l1) s + U l3 / l1: zeta = (l2/l1) / (2 sqrt(U l3 / l1))
    zeta = (l2 / l1) / (2 * np.sqrt(U * l3 / l1))
    np.testing.assert_allclose(zeta, [0.5, 1.0, 3.0], rtol=1e-12)
    assert np.all(l3 < 0)


# -- gains: broadcasting and validation under property tests -------------------------

FIELD_SHAPES = st.sampled_from(["scalar", "wheel", "col", "full"])


def _shape(kind, B):
    return {"scalar": (), "wheel": (4,), "col": (B, 1), "full": (B, 4)}[kind]


@settings(max_examples=40, deadline=None)
@given(
    B=st.integers(1, 6),
    kinds=st.tuples(FIELD_SHAPES, FIELD_SHAPES, FIELD_SHAPES),
    seed=st.integers(0, 2**31),
)
def test_gains_broadcast_property(B, kinds, seed):
    rng = np.random.default_rng(seed)
    vals = [rng.uniform(0.1, 10.0, _shape(k, B)) for k in kinds]
    g = smo.SOSMOGains(*vals)
    nB = B if any(k in ("col", "full") for k in kinds) else 1
    assert g.n_settings == nB
    full = g.broadcast()
    for name, v in zip(g.fields, vals):
        np.testing.assert_array_equal(full[name], np.broadcast_to(np.asarray(v), (nB, 4)))
    idx = rng.integers(0, nB, size=3)
    sub = g.take(idx)
    for name in g.fields:
        np.testing.assert_array_equal(sub.broadcast()[name], full[name][idx])
    back = smo.SOSMOGains.from_frame(g.to_frame())
    for name in g.fields:
        np.testing.assert_array_equal(back.broadcast(nB)[name], full[name])
    again = gains_from_dict(g.as_dict())
    for name in g.fields:
        np.testing.assert_array_equal(again.broadcast(nB)[name], full[name])


@settings(max_examples=30, deadline=None)
@given(
    shape=st.lists(st.integers(0, 6), min_size=1, max_size=3).map(tuple),
    field=st.sampled_from(["lambda1", "lambda2", "lambda3"]),
)
def test_gains_bad_shape_property(shape, field):
    ok = (
        len(shape) == 1
        and shape[0] in (1, 4)
        or len(shape) == 2
        and shape[0] >= 1
        and shape[1] in (1, 4)
    )
    kw = {"lambda1": 1.0, "lambda2": 10.0, "lambda3": -100.0}
    kw[field] = np.full(shape, kw[field])
    if ok:
        smo.FOSMOGains(**kw)
    else:
        with pytest.raises(
            InputError,
            match=rf"FOSMOGains\.{field}.*{shape}".replace("(", r"\(").replace(")", r"\)"),
        ):
            smo.FOSMOGains(**kw)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"lambda1": -1.0}, r"FOSMOGains\.lambda1 must be > 0"),
        ({"lambda2": 0.0}, r"FOSMOGains\.lambda2 must be > 0"),
        ({"lambda3": 0.0}, r"FOSMOGains\.lambda3 must be nonzero"),
        ({"lambda1": np.nan}, r"FOSMOGains\.lambda1 must be finite"),
        ({"lambda2": np.inf}, r"FOSMOGains\.lambda2 must be finite"),
        ({"lambda1": np.ones((2, 1)), "lambda2": np.ones((3, 1))}, "leading sizes"),
        ({"lambda1": "fast"}, r"FOSMOGains\.lambda1 must be numeric"),
    ],
)
def test_fosmo_gains_validation(kw, match):
    base = {"lambda1": 1.0, "lambda2": 10.0, "lambda3": -100.0}
    with pytest.raises(InputError, match=match):
        smo.FOSMOGains(**{**base, **kw})


def test_sosmo_gains_validation_and_tau(traj):
    with pytest.raises(InputError, match=r"SOSMOGains\.beta must be > 0"):
        smo.SOSMOGains(alpha=1.0, beta=-5.0, tau=0.01)
    g = smo.SOSMOGains(alpha=1.0, beta=5.0, tau=[[0.01], [0.0005]])
    with pytest.raises(InputError, match=r"SOSMOGains\.tau must be >= dt=0\.001 s.*\(2, 1\)"):
        smo.observe(traj, g)


# -- bad trajectories and options ----------------------------------------------------


def test_nan_angle_names_first_sample(traj):
    phi = traj.phi.copy()
    phi[345, 2] = np.nan
    phi[400, 0] = np.inf
    g = smo.SOSMOGains(alpha=10.0, beta=100.0, tau=0.02)
    with pytest.raises(InputError, match=r"sample 345 \(t=0\.345 s, wheel RL\)"):
        smo.observe(traj.replace(phi=phi), g)

    class BadEncoder:
        def apply(self, tr):
            p = tr.phi.copy()
            p[7, 1] = np.inf
            return tr.replace(phi=p)

    with pytest.raises(InputError, match=r"sample 7 \(t=0\.007 s, wheel FR\)"):
        smo.observe(traj, g, encoder=BadEncoder())
    with pytest.raises(InputError, match="encoder must have an .apply"):
        smo.observe(traj, g, encoder=object())


def test_uneven_time_steps(traj):
    t = traj.t.copy()
    t[10:] += 2e-4
    g = smo.SOSMOGains(alpha=10.0, beta=100.0, tau=0.02)
    with pytest.raises(InputError, match=r"even.*step 9->10"):
        smo.observe(traj.replace(t=t), g)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"record": [0, 5]}, r"record indices \[5\] out of range; valid: 0\.\.0"),
        ({"record": [0.5]}, "record"),
        ({"mismatch": {"radius": -1.0}}, r"mismatch\.radius must be finite and > 0"),
        ({"mismatch": {"mass": 1.0}}, "unknown mismatch key"),
        (
            {"init": "guess"},
            "unknown init 'guess'; valid: paper, finite-difference, ls-slope, truth",
        ),
        ({"scheme": "rk4"}, "unknown scheme 'rk4'; valid: euler"),
        ({"metrics": {"hold": -1.0}}, "hold"),
    ],
)
def test_bad_options(traj, kw, match):
    g = smo.SOSMOGains(alpha=10.0, beta=100.0, tau=0.02)
    with pytest.raises(InputError, match=match):
        smo.observe(traj, g, **kw)


def test_bad_gains_type(traj):
    with pytest.raises(
        InputError,
        match="gains must be FOSMOGains, SOSMOGains, AdaptiveSOSMOGains, AdaptiveFOSMOGains or",
    ):
        smo.observe(traj, {"alpha": 1.0})


# -- synthetic ground truth ----------------------------------------------------------


def test_synthetic_is_exact_under_zero_order_hold():
    """Constant net torque: omega linear and phi quadratic, exactly (rounding only)."""
    tr = synthetic("constant", duration=2.0, dt=1e-3, fx=200.0, drive_torque=10.0, omega0=30.0)
    a = (10.0 - 0.29 * 200.0) / 0.9
    np.testing.assert_allclose(tr.omega[:, 0], 30.0 + a * tr.t, rtol=1e-12, atol=1e-11)
    np.testing.assert_allclose(
        tr.phi[:, 0], 30.0 * tr.t + 0.5 * a * tr.t**2, rtol=1e-12, atol=1e-12
    )
    bal = synthetic("sine", duration=1.0, fx=300.0, fx_offset=-100.0, mu_torque=2.0)
    np.testing.assert_allclose(bal.omega, 50.0, rtol=1e-13)  # balanced torques hold omega
    assert np.all(bal.brake_torque >= 0) and np.all(bal.drive_torque >= 0)
    step = synthetic("step", duration=1.0, fx=400.0, fx_offset=0.0, t_step=0.25)
    assert step.fx[249, 0] == 0.0 and step.fx[250, 0] == 400.0
    cal = synthetic(lambda t: 10.0 * t, duration=1.0)
    np.testing.assert_allclose(cal.fx[:, 3], 10.0 * cal.t)
    with pytest.raises(InputError, match="unknown fx_profile 'ramp'"):
        synthetic("ramp")


def test_import_is_light():
    code = "import sys, smo; print('pandas' in sys.modules, 'scipy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_mismatch_dataclass_and_result_options(traj):
    mm = smo.Mismatch(radius=1.03, inertia=[0.9, 0.9, 1.0, 1.0])
    g = smo.SOSMOGains(alpha=20.0, beta=300.0, tau=0.05)
    res = smo.observe(traj, g, mismatch=mm)
    assert res.options["mismatch"] is mm and dataclasses.is_dataclass(res.options["metrics"])
    assert res.observer == "sosmo" and res.n_settings == 1


def test_benchmark_smoke():
    """bench_observe's functions at tiny size: the table prints, the naive loop runs."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "benchmarks" / "bench_observe.py"
    spec = importlib.util.spec_from_file_location("bench_observe", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    rows = bench.run((1, 3), n=601, n_naive=101, repeat=1, mem=True, first=False)
    text = bench.report(rows, 601)
    assert "fosmo" in text and "sosmo" in text and "peak memory" in text
    tr = bench.make_traj(301)
    naive = bench.naive_setting(tr, bench.make_gains("sosmo", 2, tr), 1)
    assert naive.shape == (301, 4) and np.isfinite(naive[:-1]).all()


def test_benchmark_against_another_checkout(monkeypatch):
    """--against: this checkout's smo against a copy of itself in one process (NumPy only
    here, tiny): one row per case and backend, the ratio printed."""
    import importlib.util
    from pathlib import Path

    root = Path(__file__).parents[1]
    spec = importlib.util.spec_from_file_location(
        "bench_observe", root / "benchmarks" / "bench_observe.py"
    )
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    monkeypatch.setattr(bench, "numba_threads", lambda: 0)
    text = bench.against(str(root), 2, 601, 1, ["fosmo", "kalman"])
    rows = text.splitlines()[2:]
    assert [r.split()[:2] for r in rows] == [["fosmo", "numpy"], ["kalman", "numpy"]]
    assert all(float(r.split()[-1]) > 0 for r in rows)


@pytest.mark.slow
def test_benchmark_first_calls_compile_then_load():
    """The cold-compile / cache-load rows (fresh processes, ~10 s): one figure per case."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "benchmarks" / "bench_observe.py"
    spec = importlib.util.spec_from_file_location("bench_observe", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = bench.first_calls()
    assert set(out) == {"compile", "load"}
    assert out["compile"].keys() == out["load"].keys() == {"import", *bench.CASES}
    assert all(v > 0 for d in out.values() for v in d.values())
