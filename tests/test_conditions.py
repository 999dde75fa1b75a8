"""Convergence conditions (paper eqs. 13, 19-20, 24-28) against hand-computed bounds.

The trajectory is built so every bound has a closed form: per wheel the force is
``fx = A (1 + 0.5 sin 2 pi t)`` on [0, 1] s (max ``1.5 |A|`` at t = 0.25 s), the net torque
is ``Cm - T = r fx`` and the wheel accelerates at 10 rad/s^2 from 50 rad/s, so the
unmodelled term is ``mu = f + U fx - omega_dot = -10`` rad/s^2 exactly.
"""

import math

import numpy as np
import pytest

from models import InputError, Trajectory
from smo.conditions import (
    alpha_min,
    beta_margin,
    bounds,
    check_13_along_run,
    check_fosmo,
    check_sosmo,
    damping_ratio,
    start_speed,
)
from smo.gains import FOSMOGains, SOSMOGains

R, J = 0.3, 1.2  # U = -0.25
A = np.array([400.0, 300.0, 100.0, -50.0])


def _traj():
    t = np.arange(1001) * 1e-3
    fx = A * (1 + 0.5 * np.sin(2 * np.pi * t))[:, None]
    omega = np.broadcast_to(50.0 + 10.0 * t[:, None], (t.size, 4))
    phi = 50.0 * t[:, None] + 5.0 * t[:, None] ** 2 + np.zeros(4)
    brake = np.full((t.size, 4), 20.0)
    return Trajectory(
        t=t,
        phi=phi,
        omega=omega,
        fx=fx,
        fz=np.full((t.size, 4), 3000.0),
        drive_torque=R * fx + brake,
        brake_torque=brake,
        radius=R,
        inertia=J,
        vx=np.full(t.size, 15.0),
    )


def _row(df, cond, wheel, setting=0):
    sel = df[(df.condition == cond) & (df.wheel == wheel) & (df.setting == setting)]
    assert len(sel) == 1
    return sel.iloc[0]


def test_bounds_match_hand_values():
    b = bounds(_traj())
    x3 = 1.5 * np.abs(A)
    np.testing.assert_allclose(b.x3_max, x3, rtol=1e-12)
    np.testing.assert_allclose(b.f_max, R * x3 / J, rtol=1e-12)  # |f_hat| = r |fx| / J
    np.testing.assert_allclose(b.U, -0.25, rtol=1e-15)
    np.testing.assert_allclose(b.phi_plus, R * x3 / J + 0.25 * x3, rtol=1e-12)  # eq. 26
    np.testing.assert_allclose(b.mu_max, 10.0, rtol=1e-9)
    np.testing.assert_allclose(b.N_max, 10.0, rtol=1e-9)  # matched model: N = mu
    # Phi = -U fx + mu = 0.25 fx - 10: FL fx in [200, 600] -> 140; RR fx in [-75, -25] -> 28.75
    np.testing.assert_allclose(b.phi_max, [140.0, 102.5, 27.5, 28.75], rtol=1e-9)
    np.testing.assert_allclose(b.x2_tilde_max, 50.0)  # paper start x2_hat(0) = 0
    np.testing.assert_allclose(b.X_max, 60.0, rtol=1e-12)
    assert list(b.to_frame().index) == ["FL", "FR", "RL", "RR"]
    np.testing.assert_allclose(bounds(_traj(), x2_hat0=48.0).x2_tilde_max, 2.0)
    # (phi1 - phi0) / dt = 50 + 5 dt: the finite-difference start is dt * 5 rad/s off
    fd = bounds(_traj(), x2_hat0="finite-difference").x2_tilde_max
    np.testing.assert_allclose(fd, 5e-3, rtol=1e-6)
    assert np.all(bounds(_traj(), x2_hat0="truth").x2_tilde_max == 0.0)
    with pytest.raises(InputError, match="unknown init 'warm'; valid: paper"):
        bounds(_traj(), x2_hat0="warm")


def test_bounds_with_mismatched_observer():
    # observer's J_hat = 1.5: U_hat = -0.2, f_hat - f = r fx (1/1.5 - 1/1.2) = -0.05 fx
    b = bounds(_traj(), J=1.5)
    np.testing.assert_allclose(b.U, -0.2)
    np.testing.assert_allclose(b.f_max[0], 0.3 * 600 / 1.5, rtol=1e-12)
    np.testing.assert_allclose(b.phi_plus[0], 120.0 + 0.2 * 600, rtol=1e-12)
    # N_max = max|-0.05 fx - 10| + |U_hat - U| * 2 x3_max = 40 + 0.05 * 1200 = 100 (FL)
    np.testing.assert_allclose(b.N_max[0], 100.0, rtol=1e-9)
    with pytest.raises(InputError, match="J must be finite and > 0"):
        bounds(_traj(), J=[1.0, 1.0, -1.0, 1.0])
    with pytest.raises(InputError, match=r"r must be a scalar or have shape \(4,\)"):
        bounds(_traj(), r=[0.3, 0.3])


def test_check_fosmo_paper_gains_fail_13_honestly():
    b = bounds(_traj())
    g = FOSMOGains.from_damping(1.2, 75.0, 1.0, b.U)
    df = check_fosmo(g, b)
    assert set(df.condition) == {"13", "19-20", "lambda3-rule", "force-loop"}
    assert len(df) == 16
    r13 = _row(df, "13", "FL")
    assert (r13.lhs, r13.rhs, r13.holds) == (1.2, 50.0, False)
    r19 = _row(df, "19-20", "RR")
    assert r19.rhs == pytest.approx(10.0 * 60.0 * 1.2, rel=1e-9) and not r19.holds
    rule = _row(df, "lambda3-rule", "FL")
    assert rule.rhs == pytest.approx(-0.25 * 1.2, rel=1e-12) and not rule.holds
    assert rule.lhs == pytest.approx(1.2 * (75 / 1.2) ** 2 / (4 * -0.25), rel=1e-12)
    assert df[df.condition == "force-loop"].holds.all()
    # the paper's own rule lambda3 = U lambda1 satisfies its row, and the loop is Hurwitz
    df2 = check_fosmo(FOSMOGains(1.2, 75.0, -0.3), b)
    assert df2[df2.condition == "lambda3-rule"].holds.all()
    # a positive lambda3 (wrong sign for U < 0) makes the averaged loop unstable
    df3 = check_fosmo(FOSMOGains(1.2, 75.0, 0.3), b)
    assert not df3[df3.condition == "force-loop"].holds.any()


def test_check_fosmo_batches_settings():
    b = bounds(_traj())
    g = FOSMOGains(lambda1=[[1.2], [60.0]], lambda2=[[75.0], [1e5]], lambda3=-100.0)
    df = check_fosmo(g, b)
    assert sorted(df.setting.unique()) == [0, 1]
    assert not _row(df, "13", "FL", 0).holds and _row(df, "13", "FL", 1).holds
    assert _row(df, "19-20", "FL", 1).holds  # 1e5 > 10 * 60 * 60


def test_damping_ratio_inverts_damping_rule():
    for zeta in (0.3, 0.7, 1.0, 2.5):
        g = FOSMOGains.from_damping(1.2, 150.0, zeta, -0.29 / 0.9)
        assert damping_ratio(g.lambda1, g.lambda2, g.lambda3, -0.29 / 0.9) == pytest.approx(
            zeta, rel=1e-12
        )
    assert np.isnan(damping_ratio(1.2, 75.0, 5.0, -0.3))  # wrong sign: not Hurwitz


def test_check_sosmo_hand_values():
    b = bounds(_traj())
    df = check_sosmo(SOSMOGains(1.5, 150.0, 0.03), b, p=0.5)
    fl = {c: _row(df, c, "FL") for c in ("24", "27", "28", "28-phi")}
    assert fl["24"].holds and fl["24"].rhs == pytest.approx(140.0)  # 150 > 140
    assert not fl["27"].holds and fl["27"].rhs == pytest.approx(300.0)  # 150 < Phi+ = 300
    assert fl["28"].rhs == math.inf and not fl["28"].holds  # beta = f_max = 150: undefined
    # RR: f_max = 0.3 * 75 / 1.2 = 18.75; (28) with p = 0.5: sqrt(2/131.25) * 168.75 * 3
    rr = _row(df, "28", "RR")
    assert rr.rhs == pytest.approx(math.sqrt(2 / 131.25) * 168.75 * 3, rel=1e-12)
    assert not rr.holds
    assert _row(check_sosmo(SOSMOGains(63.0, 150.0, 0.03), b), "28", "RR").holds
    assert alpha_min(150.0, 18.75, p=0.2) == pytest.approx(
        math.sqrt(2 / 131.25) * 168.75 * 1.2 / 0.8, rel=1e-12
    )
    bad_p = r"alpha_min\.p must be a finite number in \(0, 1\), got 1\.0"
    with pytest.raises(InputError, match=bad_p):
        check_sosmo(SOSMOGains(1.5, 150.0, 0.03), b, p=1.0)


def test_start_speeds_are_the_observers():
    """phi = 50 t + 5 t^2: the least-squares slope over [0, w] is exactly the speed at the
    window's centre, 50 + 10 w / 2 (a quadratic's secant slope over a symmetric window),
    and observe starts from the same number."""
    import smo

    tr = _traj()
    np.testing.assert_allclose(start_speed(tr, "ls-slope"), 50.0 + 10.0 * 0.01, rtol=1e-9)
    np.testing.assert_allclose(start_speed(tr, "finite-difference"), 50.0 + 5e-3, rtol=1e-9)
    assert np.all(start_speed(tr, "paper") == 0) and np.all(start_speed(tr, "truth") == 50.0)
    np.testing.assert_allclose(bounds(tr, x2_hat0="ls-slope").x2_tilde_max, 0.1, rtol=1e-6)
    res = smo.observe(tr, FOSMOGains(5.0, 100.0, -1e3), init="ls-slope", record=[0])
    np.testing.assert_allclose(res.history["omega_hat"][0, 0], start_speed(tr, "ls-slope"))
    with pytest.raises(InputError, match="unknown init 'warm'"):
        start_speed(tr, "warm")


def test_13_along_the_run_counts_samples_and_violations():
    tr = _traj()
    w = tr.omega.copy()
    # FL: off by 2 rad/s on samples 100..199 and again at 700; FR: always within 1;
    # RL: NaN from sample 500 on (a diverged lane); RR: exact
    w[100:200, 0] += 2.0
    w[700, 0] -= 3.0
    w[:, 1] += 0.5
    w[500:, 2] = np.nan
    df = check_13_along_run(1.0, w, tr).set_index("wheel")
    assert df.loc["FL", "share_held"] == pytest.approx(1 - 101 / 1001, abs=1e-12)
    assert df.loc["FL", "t_first_violation"] == pytest.approx(0.1)
    assert df.loc["FL", "t_last_violation"] == pytest.approx(0.7)
    assert df.loc["FL", "rhs"] == pytest.approx(3.0) and not df.loc["FL", "holds"]
    assert df.loc["FR", "holds"] and np.isnan(df.loc["FR", "t_first_violation"])
    assert df.loc["RL", "share_held"] == pytest.approx(500 / 1001)
    assert df.loc["RL", "rhs"] == np.inf and df.loc["RL", "t_last_violation"] == 1.0
    assert df.loc["RR", "share_held"] == 1.0 and (df["condition"] == "13-run").all()
    with pytest.raises(InputError, match=r"omega_hat must have shape \(1001, 4\)"):
        check_13_along_run(1.0, w[:10], tr)


def test_beta_margin_against_hand_bounds():
    """phi_max = [140, 102.5, 27.5, 28.75] rad/s^2 (test_bounds_match_hand_values), U = -0.25:
    beta = 120 covers FR, RL, RR but not FL, and follows forces up to 120 / 0.25 = 480 N."""
    b = bounds(_traj())
    df = beta_margin(SOSMOGains(alpha=10.0, beta=[[120.0], [200.0]], tau=0.05), b)
    assert len(df) == 8
    one = df[df["setting"] == 0].set_index("wheel")
    assert one["holds"].tolist() == [False, True, True, True]
    np.testing.assert_allclose(one["beta_over_phi"], 120.0 / np.array([140, 102.5, 27.5, 28.75]))
    np.testing.assert_allclose(one["fx_covered_N"], 480.0)
    np.testing.assert_allclose(one["fx_max_N"], 1.5 * np.abs(A))
    assert df[df["setting"] == 1]["holds"].all()
    # the same verdict as condition "24" of check_sosmo
    c = check_sosmo(SOSMOGains(alpha=10.0, beta=[[120.0], [200.0]], tau=0.05), b)
    c24 = c[c["condition"] == "24"].sort_values(["setting", "wheel"])
    assert c24["holds"].tolist() == df.sort_values(["setting", "wheel"])["holds"].tolist()


def test_beta_table_is_condition_24_of_every_sosmo_preset():
    from models.synthetic import synthetic
    from smo import conditions as cond
    from smo import presets

    traj = synthetic("sine", duration=2.0, fx=250.0, fx_offset=80.0, freq=0.5, omega0=57.0)
    ps = {n: presets.load(n) for n in ("paper-sosmo-60", "levant", "paper-fosmo-60")}
    t = cond.beta_table(ps, {"a": traj})
    assert t["preset"].tolist() == ["paper-sosmo-60", "levant"]  # FOSMO has no (24)
    b = cond.bounds(traj)
    # synthetic truth, no unmodelled torque: max|Phi| = r max|Fx| / J exactly
    np.testing.assert_allclose(t["phi_max"], 0.29 * np.max(np.abs(traj.fx)) / 0.9, rtol=1e-6)
    np.testing.assert_allclose(t["fx_covered_N"].iloc[0], 150.0 * 0.9 / 0.29, rtol=1e-12)
    beta = presets.load("levant").gains_for(traj).broadcast(1)["beta"][0]
    assert t["holds"].tolist() == [bool(150.0 > b.phi_max.max()), bool((beta > b.phi_max).all())]


def test_feedforward_bounds_are_on_the_residual():
    """In the feedforward form the model's input is 0 and the state holds the residual:
    here omega_dot = 10 rad/s^2 exactly, so Phi+ = max|Phi| = 10, x3_max = 10 / |U| = 40 N,
    f_max = N_max = 0, against the plain form's 140 rad/s^2 on FL."""
    tr = _traj()
    b = bounds(tr, form="feedforward")
    np.testing.assert_allclose(b.phi_max, 10.0, rtol=1e-9)
    np.testing.assert_allclose(b.phi_plus, 10.0, rtol=1e-9)
    np.testing.assert_allclose(b.x3_max, 40.0, rtol=1e-9)
    assert np.all(b.f_max == 0) and np.all(b.N_max == 0)
    plain = bounds(tr)
    assert np.all(b.phi_max < plain.phi_max)
    # the conditions of a gain set then read against the residual: beta = 50 covers it
    chk = check_sosmo(SOSMOGains(alpha=20.0, beta=50.0, tau=0.02), b)
    assert _row(chk, "24", "FL").holds and not _row(check_sosmo(
        SOSMOGains(alpha=20.0, beta=50.0, tau=0.02), plain), "24", "FL").holds  # fmt: skip
    with pytest.raises(InputError, match="unknown form 'x'; valid: plain, feedforward"):
        bounds(tr, form="x")


def test_worst_bounds_over_cases():
    from smo.conditions import worst

    a, b = bounds(_traj()), bounds(_traj(), x2_hat0=48.0)
    w = worst([b, a])
    np.testing.assert_array_equal(w.x2_tilde_max, np.maximum(a.x2_tilde_max, b.x2_tilde_max))
    np.testing.assert_array_equal(w.phi_max, a.phi_max)
    with pytest.raises(InputError, match="at least one"):
        worst([])
