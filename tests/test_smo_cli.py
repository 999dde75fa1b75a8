"""``smo-tune presets`` and ``smo-tune observe`` through the installed entry point (and,
for tests of many commands, :func:`clibatch.run_many`: the same ``main`` in one child)."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from clibatch import run_many

import smo.presets as P
from models.synthetic import synthetic
from smo.gains import SOSMOGains
from smo.runs import run_presets

EXE = Path(sys.executable).with_name("smo-tune")
FX = np.array([200.0, 200.0, -80.0, -80.0])  # known constant force per wheel [N]


def _run(*args, env=None, check_rc=None):
    proc = subprocess.run(
        [str(EXE), *map(str, args)], capture_output=True, text=True, timeout=120, env=env
    )
    if check_rc is not None:
        assert proc.returncode == check_rc, proc.stderr
    return proc


def _runs(*argvs, env=None, check_rc=None):
    """Several commands in one child (:func:`clibatch.run_many`), as ``_run`` each."""
    procs = run_many([{"argv": a} for a in argvs], env=env)
    for proc in procs:
        if check_rc is not None:
            assert proc.returncode == check_rc, proc.stderr
    return procs


@pytest.fixture
def env(tmp_path, monkeypatch):
    monkeypatch.setenv("SMO_TUNE_CACHE", str(tmp_path / "cache"))
    return {**os.environ, "SMO_TUNE_CACHE": str(tmp_path / "cache")}


@pytest.fixture
def traj_path(tmp_path):
    # r = 0.3 m, J = 1.2 kg m^2 (U = -0.25), a constant force, 1 s at 1 kHz
    tr = synthetic("constant", duration=1.0, omega0=50.0, fx=FX, radius=0.3, inertia=1.2)
    return tr.save(tmp_path / "syn.npz")


@pytest.fixture
def good_preset(tmp_path):
    # super-twisting gains with beta = 3 max|Phi| (|Phi| = 0.25 * 200 = 50 rad/s^2)
    p = P.Preset.from_gains(
        "good-sosmo", SOSMOGains(alpha=30.0, beta=150.0, tau=0.05), init="finite-difference"
    )
    return P.save(p, tmp_path / "good-sosmo.toml")


def test_presets_list_and_show(env, traj_path, tmp_path):
    out = _run("presets", "list", env=env, check_rc=0).stdout
    for name in P.names():
        assert name in out
    assert "Paper Table 1, 60 km/h" in out and "lambda2=75" in out
    paper_start = P.Preset(**{**P.load("paper-fosmo-60").__dict__, "init": "paper"})
    path = P.save(paper_start, tmp_path / "paper-start.toml")
    show, traj_show, paper_show = _runs(
        ["presets", "show", "paper-fosmo-60"],
        ["presets", "show", "paper-fosmo-60", "--trajectory", traj_path],
        ["presets", "show", path, "--trajectory", traj_path],
        env=env,
        check_rc=0,
    )
    show = show.stdout
    assert 'name = "paper-fosmo-60"' in show
    # project car: lambda3 = 1.2 * 62.5^2 / (4 * -0.29/0.9) = -3636.85
    assert "-3636.85" in show
    show = traj_show
    # this trajectory's wheels: U = -0.25 -> lambda3 = 1.2 * 62.5^2 / (4 * -0.25) = -4687.5
    assert "-4687.5" in show.stdout
    # (13) from the preset's own start (encoder finite difference): |x2_tilde(0)| ~ 0
    line = next(ln for ln in show.stdout.splitlines() if ln.startswith("# 13 ") and " FL " in ln)
    assert line.split()[-1] == "yes"
    # ... and from the paper's x2_hat(0) = 0: lambda1 = 1.2 against |omega(0)| = 50
    show = paper_show
    line = next(ln for ln in show.stdout.splitlines() if ln.startswith("# 13 ") and " FL " in ln)
    assert line.split()[-3:] == ["1.2", "50", "NO"]
    # ... and along the run: from x2_hat(0) = 0 it fails at t = 0
    assert "condition (13) lambda1 > |x2_tilde(t)| along a run from init 'paper'" in show.stdout
    fl = next(ln for ln in show.stdout.splitlines() if ln.startswith("#   FL: held on"))
    assert "fails first at 0 s" in fl


def test_presets_show_condition_24_of_a_sosmo_preset(env, traj_path, good_preset):
    """|Phi| = r |Fx| / J = 0.25 * 200 = 50 rad/s^2 on the front wheels; beta = 150 holds
    on every wheel and follows forces up to beta / |U| = 600 N."""
    show, levant = _runs(
        ["presets", "show", good_preset, "--trajectory", traj_path],
        ["presets", "show", "levant", "--trajectory", traj_path],
        env=env,
        check_rc=0,
    )
    lines = show.stdout.splitlines()
    c24 = next(ln for ln in lines if ln.startswith("# condition (24)"))
    assert "beta = 150 rad/s^2 vs max|Phi| = 50 rad/s^2 (FL), holds on 4/4 wheels" in c24
    assert any("beta/|U| = 600 N; this run's max|Fx| = 200 N" in ln for ln in lines)
    # levant's rule is a SOSMO preset too
    assert "# condition (24) beta > max|Phi| on this trajectory: beta = 99 " in levant.stdout


def test_presets_show_the_conditions_in_the_presets_form(env, traj_path, tmp_path):
    """A feedforward preset's conditions are on the residual: on this run omega is
    constant, so max|Phi| = max|omega_dot| = 0 (plain: 50 rad/s^2). A tuned preset's
    notes (the training suite's bounds, tuning.bounds) are checked with Levant's rule:
    L = 120 gives alpha = 1.5 sqrt(120) = 16.43, beta = 132; the feedforward L = 40 gives
    9.487 and 44."""
    g = SOSMOGains(alpha=30.0, beta=150.0, tau=0.05)
    ff = P.save(
        P.Preset.from_gains("ff", g, init="finite-difference", form="feedforward"),
        tmp_path / "ff.toml",
    )
    notes = {"suite_phi_max_rad_s2": 120.0, "suite_omega_dot_max_rad_s2": 40.0}
    tuned = P.save(P.Preset.from_gains("tuned", g, notes=notes), tmp_path / "tuned.toml")
    show_ff, show_tuned = _runs(
        ["presets", "show", ff, "--trajectory", traj_path],
        ["presets", "show", tuned],
        env=env,
        check_rc=0,
    )
    out = show_ff.stdout
    assert "form 'feedforward'" in out and "on this trajectory on the residual F - F_qs" in out
    assert "vs max|Phi| = 0 rad/s^2" in out
    lines = show_tuned.stdout.splitlines()
    assert (
        "# against the training suite (plain form): max |Phi| = r|Fx|/J = 120 rad/s^2"
        in "\n".join(lines)
    )
    assert "#   (24) beta 150 > 120: holds" in lines
    lev = next(ln for ln in lines if "Levant's rule" in ln)
    assert "alpha = 16.43, beta = 132" in lev and "alpha = 9.487, beta = 44" in lev


def test_observe_writes_metrics_and_plots(env, traj_path, good_preset, tmp_path):
    out = tmp_path / "out"
    qs_out = tmp_path / "qs"
    argv = ["observe", "--trajectory", traj_path, "--out", out]
    proc, qs_proc = _runs(  # and the torque-only estimate (below), in one child
        [*argv, "--preset", good_preset, "--preset", "paper-fosmo-60", "-v"],
        ["observe", "--trajectory", traj_path, "--out", qs_out, "--preset", "quasi-static"],
        env=env,
    )
    assert proc.returncode == 0, proc.stderr
    assert "backend numba) x 1 preset(s)" in proc.stderr  # -v says which backend ran
    df = pd.read_csv(out / "metrics.csv")
    assert len(df) == 8 and list(df.preset.unique()) == ["good-sosmo", "paper-fosmo-60"]
    cols = {"wheel", "init", "t_conv", "chattering", "rmse_force", "nrmse_force", "diverged"}
    assert cols <= set(df.columns)
    # beta = 3 max|Phi| and a finite-difference start: every wheel converges to the
    # known constant force, and so does FOSMO from its preset's start
    for name in ("good-sosmo", "paper-fosmo-60"):
        d = df[df.preset == name]
        assert d.converged.all() and not d.diverged.any(), d
        assert (d.rmse_force < 0.1 * np.abs(FX).max()).all()
    for name in ("good-sosmo", "paper-fosmo-60"):
        for kind in ("omega", "fx"):
            png = out / f"{name}-{kind}.png"
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    assert "good-sosmo" in proc.stdout and "rmse_force" in proc.stdout
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temp files left
    # the torque-only estimate runs as a preset too: the torques over r, every wheel
    assert qs_proc.returncode == 0, qs_proc.stderr
    df = pd.read_csv(qs_out / "metrics.csv")
    assert list(df.preset.unique()) == ["quasi-static"] and df.rmse_omega.isna().all()
    assert (qs_out / "quasi-static-fx.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not (qs_out / "quasi-static-omega.png").exists()  # it estimates no speed


def test_observe_plots_the_adapted_gain_of_an_adaptive_preset(
    env, traj_path, good_preset, tmp_path
):
    """An adaptive preset (either observer) also gets DIR/<preset>-gain.png, a fixed one
    does not; run_presets hands the plot smo.observe's recorded gain."""
    import smo
    from models import Trajectory
    from models.encoder import encoder

    out = tmp_path / "out"
    adaptive = ["adaptive-sosmo-enc2048", "adaptive-fosmo-enc2048"]
    argv = ["observe", "--trajectory", traj_path, "--out", out, "--encoder", "enc-2048"]
    for name in (*adaptive, good_preset):
        argv += ["--preset", name]
    helped, proc = _runs(["observe", "--help"], [*argv, "--zoom", "0.3"], env=env)
    assert helped.returncode == 0, helped.stderr
    assert "<preset>-gain.png" in " ".join(helped.stdout.split())
    assert proc.returncode == 0, proc.stderr
    for name in adaptive:
        png = out / f"{name}-gain.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
        assert f"wrote {png}" in proc.stderr
    assert not (out / "good-sosmo-gain.png").exists()
    assert (out / "good-sosmo-fx.png").exists()
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temp files left
    tr = Trajectory.load(traj_path)
    _, hist = run_presets(tr, [*adaptive, good_preset], encoder=encoder("enc-2048"), record=True)
    assert "gain" not in hist["good-sosmo"]
    for name in adaptive:
        p = P.load(name)
        res = smo.observe(tr, p.gains_for(tr), encoder=encoder("enc-2048"), init=p.init, record=[0])
        np.testing.assert_array_equal(hist[name]["gain"], res.history["gain"][:, 0])


def test_presets_run_under_their_own_scheme(traj_path):
    """run_presets groups by scheme: each preset's numbers are smo.observe's under its
    scheme, and the frame says which."""
    import smo
    from models import Trajectory

    tr = Trajectory.load(traj_path)
    names = ["paper-sosmo-80", "paper-sosmo-80-implicit", "paper-fosmo-60-implicit"]
    metrics, hist = run_presets(tr, names, record=True)
    assert metrics.groupby("preset", sort=False)["scheme"].first().tolist() == [
        "euler",
        "implicit",
        "implicit",
    ]
    for name in names:
        p = P.load(name)
        res = smo.observe(tr, p.gains_for(tr), init=p.init, scheme=p.scheme, record=[0])
        np.testing.assert_array_equal(hist[name]["fx_hat"], res.history["fx_hat"][:, 0])
    assert not np.array_equal(
        hist["paper-sosmo-80"]["fx_hat"], hist["paper-sosmo-80-implicit"]["fx_hat"]
    )
    out, show = _runs(
        ["presets", "list"], ["presets", "show", "paper-fosmo-80-implicit"], check_rc=0
    )
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("paper-sosmo-60-implicit "))
    assert " implicit " in line
    assert "scheme 'implicit'" in show.stdout


def test_observe_scheme_overrides_every_preset(env, traj_path, tmp_path):
    """``observe --scheme implicit``: every preset runs under the implicit scheme, the
    numbers are ``smo.observe(..., scheme="implicit")``'s; without the flag each preset
    keeps its own (paper-sosmo-80 euler, its -implicit twin implicit)."""
    import smo
    from models import Trajectory

    tr = Trajectory.load(traj_path)
    names = ["paper-sosmo-80", "paper-fosmo-60", "paper-sosmo-80-implicit"]
    argv = ["observe", "--trajectory", traj_path, "--no-plots", "-q"]
    for n in names:
        argv += ["--preset", n]
    _runs(
        [*argv, "--scheme", "implicit", "--out", tmp_path / "imp"],
        [*argv, "--out", tmp_path / "own"],
        env=env,
        check_rc=0,
    )
    imp = pd.read_csv(tmp_path / "imp" / "metrics.csv")
    own = pd.read_csv(tmp_path / "own" / "metrics.csv")
    assert (imp["scheme"] == "implicit").all()
    assert own.groupby("preset", sort=False)["scheme"].first().tolist() == [
        "euler",
        "euler",
        "implicit",
    ]
    cols = ["t_conv", "t_settle", "chattering", "rmse_force", "nrmse_force", "rmse_omega"]
    for name in names:
        p = P.load(name)
        want = smo.observe(tr, p.gains_for(tr), init=p.init, scheme="implicit").metrics
        got = imp[imp["preset"] == name]
        np.testing.assert_allclose(got[cols].to_numpy(float), want[cols].to_numpy(float),
                                   rtol=1e-12, atol=0)  # fmt: skip
        assert got["wheel"].tolist() == want["wheel"].tolist()
    # the two spellings of one preset under one scheme are the same numbers
    a = imp[imp["preset"] == "paper-sosmo-80"][cols].to_numpy(float)
    b = own[own["preset"] == "paper-sosmo-80-implicit"][cols].to_numpy(float)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, own[own["preset"] == "paper-sosmo-80"][cols].to_numpy(float))


BAD_OBSERVE = [
    (["--trajectory", "{tmp}/missing.npz"], "trajectory file '.*missing.npz' does not exist"),
    (["--trajectory", "{tmp}/bad.npz"], "bad.npz' is not a trajectory .npz file"),
    (["--preset", "nope"], "unknown preset 'nope'; valid: .*levant, paper-fosmo-60"),
    (["--encoder", "laser"], "unknown encoder 'laser'; valid: ideal"),
    (["--encoder", ""], "unknown encoder ''; valid: ideal, abs-48, abs-48-ideal, abs-48-count"),
    (
        ["--preset", "{tmp}/kx.toml"],
        r"KalmanGains setting 0, wheel FL \(q=1e\+308, r=1e-12, q_omega=0, dt=0.001\): .*"
        r"q/r must be in \[\S+, \S+\]\); lower q or raise r$",
    ),
    (["--bogus"], r"unrecognized arguments: --bogus \(see smo-tune observe --help\)$"),
    (["--out", "{tmp}/afile"], "--out '.*afile' is a file; give an output folder"),
    (["--out", "/proc/smo-out"], "--out '/proc/smo-out' is not a writable directory"),
    (
        ["--init", "warm"],
        "--init must be one of paper, finite-difference, ls-slope, truth; got 'warm'",
    ),
    (["--preset", "paper-sosmo-60"], "preset 'paper-sosmo-60' given twice"),
    (["--zoom", "-1"], "--zoom must be a finite number >= 0 s, got -1.0"),
    (["--scheme", "rk4"], "--scheme must be one of euler, implicit; got 'rk4'"),
    (
        ["--scheme", "implicit", "--preset", "kalman-ideal"],
        "--scheme implicit does not apply to preset 'kalman-ideal' \\(kalman: euler only\\)",
    ),
]


@pytest.fixture(scope="module")
def bad_observe_runs(tmp_path_factory):
    """Every case of ``BAD_OBSERVE`` in one child (:func:`clibatch.run_many`), each with
    its own ``--out`` and cache folder; ``{tmp}`` is a folder of shared inputs."""
    tmp = tmp_path_factory.mktemp("bad-observe")
    traj_path = synthetic(
        "constant", duration=1.0, omega0=50.0, fx=FX, radius=0.3, inertia=1.2
    ).save(tmp / "syn.npz")
    (tmp / "bad.npz").write_text("not a zip")
    (tmp / "afile").write_text("x")
    (tmp / "kx.toml").write_text(
        'name = "kx"\nobserver = "kalman"\n[gains]\nq = 1e308\nr = 1e-12\n'
    )
    jobs, outs = [], []
    for i, (args, _) in enumerate(BAD_OBSERVE):
        case = tmp / f"case-{i}"
        case.mkdir()
        base = {
            "--trajectory": str(traj_path),
            "--preset": "paper-sosmo-60",
            "--out": str(case / "o"),
        }
        argv = ["observe"]
        extra = [a.format(tmp=tmp) for a in args]
        for k, v in base.items():
            if k not in extra or k == "--preset":
                argv += [k, v]
        argv += extra
        jobs.append({"argv": argv, "env": {"SMO_TUNE_CACHE": str(case / "cache")}})
        outs.append(case / "o")
    return list(zip(run_many(jobs), outs, strict=True))


@pytest.mark.parametrize("args, message", BAD_OBSERVE)
def test_observe_bad_input_exits_2_with_one_line(bad_observe_runs, args, message):
    import re

    proc, out = bad_observe_runs[BAD_OBSERVE.index((args, message))]
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("smo-tune observe: error: ")
    assert re.search(message, lines[0]), lines[0]
    assert not out.exists()  # nothing created on bad input


def test_presets_show_bad_input(env, tmp_path):
    bad = tmp_path / "x.toml"
    bad.write_text('name = "x"\nobserver = "sosmo"\n[gains]\nalpha = 1.0\nbeta = 2.0\n')
    proc, bad_proc = _runs(["presets", "show", "nope"], ["presets", "show", bad], env=env)
    assert proc.returncode == 2 and "unknown preset 'nope'" in proc.stderr
    proc = bad_proc
    assert proc.returncode == 2
    assert "x.toml" in proc.stderr and "missing tau" in proc.stderr


def test_plot_wheels_checks_shapes_and_tolerates_diverged_lanes(tmp_path):
    import matplotlib.pyplot as plt

    from models import InputError
    from smo.plots import plot_wheels

    t = np.arange(500) * 1e-3
    truth = np.sin(2 * np.pi * t)[:, None] + np.zeros(4)
    est = truth + 0.1
    est[300:, 2] = np.nan  # a lane frozen as diverged
    with pytest.raises(InputError, match=r"'bad' must have shape \(500, 4\)"):
        plot_wheels(t, truth, {"bad": est[:, :3]}, ylabel="Fx [N]", title="x")
    fig = plot_wheels(t, truth, {"a": est}, ylabel="Fx [N]", title="x", zoom=None, smooth=10.0)
    labels = [h.get_label() for h in fig.legends[0].legend_handles]
    assert labels == ["real", "a", "a, 10 Hz low-pass"]
    plt.close(fig)
    path = plot_wheels(
        t, truth, {"a": est}, ylabel="Fx [N]", title="x", zoom=0.2, path=tmp_path / "p.png"
    )
    assert path.read_bytes()[:4] == b"\x89PNG"
