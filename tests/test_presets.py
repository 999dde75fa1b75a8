"""Presets: the packaged files hold the paper's tables, the format round-trips, bad
files are named with the key and what is expected."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import smo.presets as P
from models import InputError
from smo import registry
from smo.gains import FOSMOGains, SOSMOGains

U_CAR = -0.29 / 0.9  # the project car's wheel, U = -r/J

PAPER = {  # Tables 1-2 of the paper
    "paper-fosmo-60": ("fosmo", {"lambda1": 1.2, "lambda2": 75.0}),
    "paper-fosmo-80": ("fosmo", {"lambda1": 1.2, "lambda2": 150.0}),
    "paper-sosmo-60": ("sosmo", {"alpha": 1.5, "beta": 150.0}),
    "paper-sosmo-80": ("sosmo", {"alpha": 10.0, "beta": 150.0}),
}

GOOD = """
name = "mine"
observer = "fosmo"
description = "test"
[gains]
lambda1 = 1.2
lambda2 = [75.0, 75.0, 60.0, 60.0]
zeta = 0.9
"""


def test_registry_holds_the_paper_tables():
    assert set(PAPER) | {"levant"} <= set(P.names())
    for name, (observer, values) in PAPER.items():
        p = P.load(name)
        assert (p.name, p.observer) == (name, observer)
        for k, v in values.items():
            assert p.params[k] == v
        assert "Table" in p.source and p.description
        assert p.notes  # each preset says what it uses for lambda3 / tau and why
    for name in P.names():  # every packaged file loads and resolves for the project car
        p = P.load(name)
        if registry.is_direct(p.observer):  # the closed forms have no gains
            assert not p.params and name == "quasi-static"
            continue
        assert p.gains_for(U=U_CAR).n_settings == 1


def test_zeta_preset_resolves_lambda3_by_damping_rule():
    p = P.load("paper-fosmo-60")
    assert p.needs_U and p.params["zeta"] == 1.0
    g = p.gains_for(U=U_CAR)
    # lambda3 = lambda1 (lambda2/lambda1)^2 / (4 zeta^2 U) = 1.2 * 62.5^2 / (4 * -0.3222)
    assert g.lambda3[0, 0] == pytest.approx(1.2 * 62.5**2 / (4 * U_CAR), rel=1e-12)
    assert g.lambda3[0, 0] == pytest.approx(-3636.85, abs=0.01)
    with pytest.raises(InputError, match="depends on U"):
        p.gains
    with pytest.raises(InputError, match="must be finite and < 0"):
        p.gains_for(U=0.3)


def test_gains_for_uses_the_trajectory_wheels():
    from models import Trajectory

    n = 10
    z = np.zeros((n, 4))
    tr = Trajectory(
        t=np.arange(n) * 1e-3,
        phi=z,
        omega=z,
        fx=z,
        fz=z + 3000,
        drive_torque=z,
        brake_torque=z,
        radius=[0.3, 0.3, 0.25, 0.25],
        inertia=1.0,
        vx=np.zeros(n),
    )
    g = P.load("paper-fosmo-80").gains_for(tr)
    expect = 1.2 * 125.0**2 / (4 * -np.array([0.3, 0.3, 0.25, 0.25]))
    np.testing.assert_allclose(g.broadcast()["lambda3"][0], expect, rtol=1e-12)


def test_sosmo_and_levant_presets():
    g = P.load("paper-sosmo-80").gains
    assert isinstance(g, SOSMOGains)
    assert (g.alpha[0, 0], g.beta[0, 0]) == (10.0, 150.0) and 0.02 <= g.tau[0, 0] <= 0.05
    lev = P.load("levant")
    assert lev.rule == "levant" and not lev.needs_U
    L = lev.params["L"]
    g = lev.gains
    assert g.alpha[0, 0] == pytest.approx(1.5 * math.sqrt(L), rel=1e-15)
    assert g.beta[0, 0] == pytest.approx(1.1 * L, rel=1e-15)


def test_roundtrip_with_per_wheel_values_and_notes(tmp_path):
    g = FOSMOGains(lambda1=[1.0, 1.1, 1.2, 1.3], lambda2=80.0, lambda3=-2500.0)
    notes = {
        "study": "chicane-60 / run 3",
        "trial": 17,
        "objectives": {"chattering_N": 4.25, "t_conv_s": 0.61},
        "pareto": [1.5, 2.0],
        "text": 'quote " backslash \\ tab \t newline \n unicode λ3 ζ del \x7f',
    }
    p = P.Preset.from_gains("tuned-17", g, description="d", source="tuning", notes=notes)
    path = P.save(p, tmp_path / "sub" / "tuned-17.toml")
    back = P.load(path)
    assert back.params == {"lambda1": (1.0, 1.1, 1.2, 1.3), "lambda2": 80.0, "lambda3": -2500.0}
    assert back.notes == {**notes, "pareto": [1.5, 2.0]}
    assert (back.name, back.observer, back.source, back.path) == (
        "tuned-17",
        "fosmo",
        "tuning",
        path,
    )
    for f, arr in back.gains.broadcast().items():
        np.testing.assert_array_equal(arr, g.broadcast()[f])
    assert sorted(x.name for x in path.parent.iterdir()) == ["tuned-17.toml"]  # no temp left


def test_save_refuses_unwritable_notes_and_leaves_nothing(tmp_path):
    p = P.Preset.from_gains("x", SOSMOGains(1.5, 150.0, 0.03), notes={"obj": object()})
    with pytest.raises(InputError, match="'obj'"):
        P.save(p, tmp_path / "x.toml")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(InputError, match="one gain setting, got 2"):
        P.Preset.from_gains("x", SOSMOGains([[1.0], [2.0]], 150.0, 0.03))


finite = st.floats(min_value=1e-6, max_value=1e6, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(
    alpha=st.one_of(finite, st.lists(finite, min_size=4, max_size=4)),
    beta=finite,
    tau=finite,
    text=st.text(max_size=30),
    key=st.text(min_size=1, max_size=10),
)
def test_roundtrip_property(alpha, beta, tau, text, key):
    p = P.Preset(
        name="prop",
        observer="sosmo",
        params={"alpha": alpha, "beta": beta, "tau": tau},
        description=text,
        notes={key: text, "sub": {key: [beta, tau]}},
    )
    back = P.loads(P.dumps(p))
    assert back.params == p.params and back.description == text
    assert back.notes == {key: text, "sub": {key: [beta, tau]}}


def test_a_carriage_return_round_trips():
    """Found by the property above: a multi-line TOML string reads CR LF back as LF, so a
    text with a CR is written with escapes instead."""
    p = P.Preset(
        name="cr", observer="sosmo", params={"alpha": 1.0, "beta": 2.0, "tau": 0.1},
        description="two\r\nlines", notes={"n": "a\rb\nc"},
    )  # fmt: skip
    back = P.loads(P.dumps(p))
    assert back.description == "two\r\nlines" and back.notes == {"n": "a\rb\nc"}
    q = dataclasses.replace(p, description="two\nlines", notes={})
    assert '"""' in P.dumps(q) and P.loads(P.dumps(q)).description == "two\nlines"


def test_unknown_name_lists_valid_names():
    with pytest.raises(InputError, match=r"unknown preset 'nope'; valid: .*paper-fosmo-60"):
        P.load("nope")
    with pytest.raises(InputError, match="does not exist"):
        P.load("missing/file.toml")


@pytest.mark.parametrize(
    "edit, match",
    [
        (('observer = "fosmo"', 'observer = "ekf"'), r"'observer' must be one of fosmo, sosmo,"),
        (("lambda1 = 1.2\n", ""), r"\[gains\] is missing lambda1"),
        (("lambda1 = 1.2", "lambda1 = -1.2"), r"\[gains\]\.lambda1 must be a finite number > 0"),
        (("[75.0, 75.0, 60.0, 60.0]", "[75.0, 60.0]"), r"lambda2 has 2 values; expected 1 or 4"),
        (("zeta = 0.9", "zeta = 0.9\nlambda3 = -10.0"), "exactly one of lambda3"),
        (("zeta = 0.9", "lambda3 = 10.0"), r"lambda3 must be a finite number < 0"),
        (("zeta = 0.9", "zeta = 0.9\nalpha = 1.0"), r"unknown \[gains\] key 'alpha' for fosmo"),
        (("lambda1 = 1.2", 'lambda1 = "big"'), r"lambda1 must be a finite number"),
        (('name = "mine"', 'name = "mine"\ntrial = 3'), r"unknown key 'trial'.*\[notes\]"),
        (('name = "mine"\n', ""), "missing required key 'name'"),
        (('name = "mine"', 'name = "mine\\n"'), r"'name' must be 1 to 128 letters, digits"),
        (('name = "mine"', 'name = "../mine"'), r"'name' must be 1 to 128 letters, digits"),
        (('name = "mine"', f'name = "{"m" * 129}"'), r"'name' must be 1 to 128 letters, digits"),
        (("lambda1 = 1.2", "lambda1 = = 1.2"), "not valid TOML"),
        (("lambda1 = 1.2", "lambda1 = " + "[" * 5000 + "]" * 5000), "nested more than 32"),
        (("lambda1 = 1.2", "lambda1 = " + "7" * 5000), "an integer of more than 4300 digits"),
        (('observer = "fosmo"', 'observer = "fosmo"\nrule = "levant"'), "rule 'levant' is not"),
        (('observer = "fosmo"', 'observer = "fosmo"\nscheme = "rk4"'), "'scheme' must be one of"),
    ],
)
def test_malformed_file_names_file_key_and_expectation(tmp_path, edit, match):
    path = tmp_path / "bad.toml"
    path.write_text(GOOD.replace(*edit))
    with pytest.raises(InputError, match=match) as info:
        P.load(path)
    assert "bad.toml" in str(info.value) and "\n" not in str(info.value)
    path.write_text(GOOD)
    assert P.load(path).params["lambda2"] == (75.0, 75.0, 60.0, 60.0)


def test_fosmo_preset_start_is_what_makes_it_converge():
    """The documented reason for init = "finite-difference": (13) lambda1 > |x2_tilde(0)|.

    From the preset's start the observer converges to the known force; from the paper's
    x2_hat(0) = 0 (|x2_tilde(0)| = 57.5 rad/s >> lambda1 = 1.2) it diverges.
    """
    import smo
    from models.synthetic import synthetic

    tr = synthetic("constant", duration=3.0, omega0=57.5, fx=150.0)
    p = P.load("paper-fosmo-60")
    assert p.init == "finite-difference"
    good = smo.observe(tr, p.gains_for(tr), init=p.init).metrics
    assert good.converged.all() and (good.rmse_force < 10.0).all()
    bad = smo.observe(tr, p.gains_for(tr), init="paper").metrics
    assert bad.diverged.all()


def test_fosmo_preset_start_needs_a_fine_encoder():
    """The preset notes' limit: the finite-difference start meets (13) only if one count
    per sample is below lambda1; an ABS ring (48 counts, q/dt = 131 rad/s) is not."""
    import smo
    from models.encoder import encoder
    from models.synthetic import synthetic

    tr = synthetic("constant", duration=3.0, omega0=57.5, fx=150.0)
    p = P.load("paper-fosmo-60")
    fine = smo.observe(tr, p.gains_for(tr), init=p.init, encoder=encoder("enc-2048")).metrics
    assert fine.converged.all() and not fine.diverged.any()
    coarse = smo.observe(tr, p.gains_for(tr), init=p.init, encoder=encoder("abs-48")).metrics
    assert coarse.diverged.all()


#: a preset file as the hand-written TOML writer before tomli-w exported it (tuning's
#: knee preset of the quick pareto study): exported files keep loading
OLD_EXPORT = """name = "pareto-sosmo-knee"
observer = "sosmo"
description = "SOSMO gains tuned by smo-tune (knee point of the Pareto front of study pareto-sosmo)"
source = "smo-tune tune"

[gains]
alpha = 27.630799986965464
beta = 117.53226376570254
tau = 0.2593358780547786

[notes]
study = "pareto-sosmo"
pick = "knee"
t_conv_max_s = 1.1460000000000001
trial = 40
"""


def test_files_of_the_old_writer_still_load_and_resave_the_same(tmp_path):
    old = tmp_path / "old.toml"
    old.write_text(OLD_EXPORT)
    p = P.load(old)
    assert p.params == {
        "alpha": 27.630799986965464,
        "beta": 117.53226376570254,
        "tau": 0.2593358780547786,
    }
    assert p.notes["t_conv_max_s"] == 1.1460000000000001 and p.notes["trial"] == 40
    back = P.load(P.save(p, tmp_path / "new.toml"))
    assert (back.params, back.notes, back.init, back.description) == (
        p.params,
        p.notes,
        p.init,
        p.description,
    )


@pytest.mark.parametrize("name", P.names())
def test_packaged_presets_round_trip_through_save(tmp_path, name):
    p = P.load(name)
    back = P.load(P.save(p, tmp_path / f"{name}.toml"))
    assert (back.name, back.observer, back.rule, back.init) == (p.name, p.observer, p.rule, p.init)
    assert back.params == p.params and back.notes == p.notes
    assert (back.description, back.source) == (p.description, p.source)
    if registry.is_direct(p.observer):  # no gains to resolve
        return
    for f, arr in back.gains_for(U=U_CAR).broadcast().items():
        np.testing.assert_array_equal(arr, p.gains_for(U=U_CAR).broadcast()[f])


def test_notes_with_numpy_values_are_written_as_plain_toml(tmp_path):
    g = SOSMOGains(alpha=2.0, beta=150.0, tau=0.03)
    notes = {"n": np.int64(3), "x": np.float64(0.5), "ok": np.bool_(True), "v": np.arange(2.0)}
    back = P.load(P.save(P.Preset.from_gains("np", g, notes=notes), tmp_path / "np.toml"))
    assert back.notes == {"n": 3, "x": 0.5, "ok": True, "v": [0.0, 1.0]}
    with pytest.raises(InputError, match=r"preset notes: 'deep\.obj' has a value of type object"):
        P.dumps(P.Preset.from_gains("np", g, notes={"deep": {"obj": object()}}))


def test_gain_errors_name_the_wheel_and_the_unit():
    with pytest.raises(InputError, match=r"\[gains\]\.alpha\[RL\] must be a finite number > 0"):
        P.Preset("x", "sosmo", {"alpha": [1.0, 1.0, -1.0, 1.0], "beta": 1.0, "tau": 0.1})
    with pytest.raises(InputError, match=r"\[gains\]\.tau must be a finite number > 0 s, got 0"):
        P.Preset("x", "sosmo", {"alpha": 1.0, "beta": 1.0, "tau": 0})
    with pytest.raises(InputError, match=r"'init' must be one of paper, .*; got 'warm'"):
        P.Preset("x", "sosmo", {"alpha": 1.0, "beta": 1.0, "tau": 0.1}, init="warm")


def test_implicit_presets_are_the_paper_gains_under_the_implicit_scheme():
    """paper-*-implicit: the paper preset's gains, start and observer, scheme "implicit";
    every other packaged preset but the tuned implicit one is "euler" (the default, not
    written to the file)."""
    for name in PAPER:
        base, impl = P.load(name), P.load(f"{name}-implicit")
        assert (base.scheme, impl.scheme) == ("euler", "implicit")
        assert (impl.observer, impl.params, impl.init) == (base.observer, base.params, base.init)
        assert impl.notes and "scheme" in impl.notes
        assert 'scheme = "implicit"' in P.dumps(impl) and "scheme" not in P.dumps(base)
    schemes = {n: P.load(n).scheme for n in P.names()}
    tuned = {"adaptive-sosmo-enc2048-implicit"}  # tuned under the implicit scheme
    want = {f"{n}-implicit" for n in PAPER} | tuned
    assert {n for n, s in schemes.items() if s == "implicit"} == want


def test_scheme_roundtrips_and_is_checked(tmp_path):
    p = P.Preset.from_gains("tuned-i", SOSMOGains(10.0, 150.0, 1e-4), scheme="implicit")
    back = P.load(P.save(p, tmp_path / "tuned-i.toml"))
    assert back.scheme == "implicit" and back.params == p.params
    assert P.loads(GOOD).scheme == "euler"
    with pytest.raises(InputError, match=r"preset 'x': 'scheme' must be one of euler, implicit"):
        P.Preset.from_gains("x", SOSMOGains(10.0, 150.0, 0.05), scheme="trapezoid")


# -- the figures quoted in the preset notes, recomputed ---------------------------------
def _note(name: str) -> str:
    return " ".join(" ".join(str(v).split()) for v in P.load(name).notes.values())


def _sci(x: float, fmt: str) -> str:
    """``f"{x:{fmt}}"`` as the notes write exponents: 4.0e-3, -1.31e5 (no padding, no +)."""
    text = f"{x:{fmt}}"
    mant, _, exp = text.partition("e")
    return f"{mant}e{int(exp)}" if exp else text


def test_levant_L_follows_its_rule_on_the_current_chicanes(simulated):
    """levant's L = 1.5 x the larger max|Phi| of chicane-60 / chicane-80, rounded up to the
    next 10 rad/s^2 (its note), and the figures derived from L."""
    from smo.conditions import bounds

    phi = max(float(bounds(simulated(s)).phi_max.max()) for s in ("chicane-60", "chicane-80"))
    L = P.load("levant").params["L"]
    assert L == 10 * math.ceil(1.5 * phi / 10), (phi, L)
    note = _note("levant")
    assert f"alpha = {1.5 * math.sqrt(L):.1f}, beta = {1.1 * L:.0f}" in note
    assert f"beta J / r = {1.1 * L * 0.9 / 0.29:.0f} N" in note


def test_fosmo_notes_quote_the_damping_rule_and_the_start(simulated):
    U = -0.29 / 0.9
    for name, speed, scen in (
        ("paper-fosmo-60", 60, "chicane-60"),
        ("paper-fosmo-80", 80, "chicane-80"),
    ):
        p = P.load(name)
        l1, l2 = p.params["lambda1"], p.params["lambda2"]
        l3 = l1 * (l2 / l1) ** 2 / (4 * p.params["zeta"] ** 2 * U)
        wn = math.sqrt(U * l3 / l1)
        note = _note(name)
        assert f"lambda3 = {l3:.0f} N/s ({abs(l3) * 1e-3:.{2 if speed == 60 else 3}g} N" in note
        assert f"natural frequency of {wn:.3g} rad/s" in note or f"frequency is {wn:.2g}" in note
        assert f"({wn / (2 * math.pi):.0f} Hz)" in note
        # omega(0) = v / r of the current trajectory: the |x2_tilde(0)| of the paper start
        w0 = float(simulated(scen).omega[0].max())
        assert f"{w0:.1f} rad/s at {speed} km/h" in note
    assert f"U lambda1 = {U * 1.2:.2f} N/s" in _note("paper-fosmo-60")
    q = 2 * math.pi / np.array([96, 48]) / 1e-3
    assert f"q/dt = {q[0]:.0f}-{q[1]:.0f} rad/s" in _note("paper-fosmo-60")


def test_sosmo_notes_quote_the_force_beta_covers_and_the_filter():
    for name in ("paper-sosmo-60", "paper-sosmo-80"):
        p = P.load(name)
        assert f"beta J / r = {p.params['beta'] * 0.9 / 0.29:.0f} N" in _note(name)
    tau = P.load("paper-sosmo-60").params["tau"]
    note = _note("paper-sosmo-60")
    assert f"corner at {1 / (2 * math.pi * tau):.2g} Hz" in note
    assert (
        f"{math.degrees(math.atan(2 * math.pi * 0.5 * tau)):.0f} degrees of lag at 0.5 Hz" in note
    )


@pytest.mark.parametrize("name", ["kalman-enc2048", "kalman-abs48", "kalman-ideal"])
def test_kalman_notes_quote_the_steady_state_design(name):
    """The predictor gain, poles and force std of the notes: the DARE solved again here
    (smo.kalman.steady_state) for the project car at dt = 1 ms."""
    from smo.kalman import steady_state

    p = P.load(name)
    q, r, U, dt = p.params["q"], p.params["r"], -0.29 / 0.9, 1e-3
    K, Pm = steady_state(np.array(q), np.array(r), np.array(0.0), np.array(U), dt)
    F = np.array([[1.0, dt, 0.0], [0.0, 1.0, dt * U], [0.0, 0.0, 1.0]])
    L = F @ K
    z = np.linalg.eigvals(F - np.outer(L, [1.0, 0.0, 0.0]))
    mag = np.sort(np.abs(z))
    note = _note(name)
    rho = q * dt**5 * U**2 / r
    if name != "kalman-ideal":
        assert f"rho = q dt^5 U^2 / r = {_sci(rho, '.1e')}" in note
        assert f"L = [{L[0]:.3f}, {L[1]:.0f} 1/s, {_sci(L[2], '.2e')} N/rad]" in note
        assert f"poles {mag[0]:.3f} and {mag[2]:.3f} exp(+-{abs(np.angle(z)).max():.3f} j)" in note
        assert f"slowest time constant {-dt / math.log(mag[2]) * 1e3:.1f} ms" in note
        assert f"sqrt(P33) = {math.sqrt(Pm[2, 2]):.0f} N" in note
    else:
        assert f"q dt^5 U^2 / r = {_sci(rho, '.1e')} >> 1" in note
        assert f"L = [{L[0]:.3f}, {L[1]:.0f} 1/s, {_sci(L[2], '.2e')} N/rad]" in note
        assert f"|z| = {mag[0]:.3f} and {mag[2]:.3f}" in note
        tc = sorted(-dt / np.log(mag[[0, 2]]) * 1e3)
        assert f"(time constants {tc[0]:.2f}-{tc[1]:.2f} ms" in note


def test_kalman_abs48_r_is_the_rings_measured_steady_state_variance(simulated):
    """The r of kalman-abs48 is within 5 % of the abs-48 sensor's steady-state error
    variance (models.encoder.steady_variance) on the six training scenarios, encoder
    seeds 0-3, and its notes quote the figure; the ideal ring's, far below it, too."""
    from models.encoder import encoder, steady_variance

    trajs = [
        simulated(sc)
        for sc in ("chicane-60", "chicane-80", "brake", "accelerate", "mu-step", "drive-cycle")
    ]
    var = steady_variance(encoder("abs-48"), trajs)
    p = P.load("kalman-abs48")
    assert p.sensor == "abs-48" and p.params["r"] == pytest.approx(var, rel=0.05)
    note = _note("kalman-abs48")
    assert f"{var:.2g} rad^2 ({1e3 * math.sqrt(var):.3g} mrad RMS)" in note
    assert f"(abs-48-ideal) errs by {steady_variance(encoder('abs-48-ideal'), trajs):.2g}" in note
    assert "within 5 % of it" in note
    assert (2 * math.pi / 48) ** 2 / 12 > 200 * p.params["r"]  # edge timing, not counting


def test_a_preset_records_its_sensor_class_and_says_when_run_on_another(tmp_path):
    p = P.load("kalman-enc2048")
    assert p.sensor == "enc-2048" and p.sensor_note("enc-2048") is None
    assert p.sensor_note("abs-48") == (
        "preset kalman-enc2048 was tuned for sensor enc-2048; running it on abs-48"
    )
    assert P.load("paper-fosmo-60").sensor is None  # the paper does not say
    assert P.load("paper-fosmo-60").sensor_note("abs-48") is None
    back = P.loads(P.dumps(p))
    assert back.sensor == "enc-2048"
    with pytest.raises(InputError, match=r"'sensor' must be one of .*enc-2048.*; got 'laser'"):
        P.loads(P.dumps(p).replace('sensor = "enc-2048"', 'sensor = "laser"'))


def test_a_preset_run_in_another_form_says_so_in_one_line(tmp_path):
    """The form a preset is for round-trips through its file; running it in the other
    form gives one line (observe's warning); a closed-form estimate has no form and no
    regime, so neither note."""
    g = P.load("paper-sosmo-60").gains_for(U=np.full(4, -0.3))
    ff = P.Preset.from_gains("ff", g, form="feedforward")
    back = P.load(P.save(ff, tmp_path / "ff.toml"))
    assert back.form == "feedforward" and back.form_note(None) is None
    assert back.form_note("feedforward") is None
    assert (
        back.form_note("plain")
        == "preset ff is for the feedforward form; running it in the plain form"
    )
    qs = P.load("quasi-static")
    assert qs.form_note("feedforward") is None and qs.regime_note("slip") is None
    with pytest.raises(InputError, match="'form' must be one of plain, feedforward, got 'ff'"):
        P.Preset.from_gains("x", g, form="ff")
