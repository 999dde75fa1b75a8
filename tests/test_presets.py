"""Presets: the packaged files hold the paper's tables, the format round-trips, bad
files are named with the key and what is expected."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import smo.presets as P
from models import InputError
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
        g = P.load(name).gains_for(U=U_CAR)
        assert g.n_settings == 1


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


def test_unknown_name_lists_valid_names():
    with pytest.raises(InputError, match=r"unknown preset 'nope'; valid: .*paper-fosmo-60"):
        P.load("nope")
    with pytest.raises(InputError, match="does not exist"):
        P.load("missing/file.toml")


@pytest.mark.parametrize(
    "edit, match",
    [
        (('observer = "fosmo"', 'observer = "kalman"'), r"'observer' must be one of fosmo, sosmo"),
        (("lambda1 = 1.2\n", ""), r"\[gains\] is missing lambda1"),
        (("lambda1 = 1.2", "lambda1 = -1.2"), r"\[gains\]\.lambda1 must be a finite number > 0"),
        (("[75.0, 75.0, 60.0, 60.0]", "[75.0, 60.0]"), r"lambda2 has 2 values; expected 1 or 4"),
        (("zeta = 0.9", "zeta = 0.9\nlambda3 = -10.0"), "exactly one of lambda3"),
        (("zeta = 0.9", "lambda3 = 10.0"), r"lambda3 must be a finite number < 0"),
        (("zeta = 0.9", "zeta = 0.9\nalpha = 1.0"), r"unknown \[gains\] key 'alpha' for fosmo"),
        (("lambda1 = 1.2", 'lambda1 = "big"'), r"lambda1 must be a finite number"),
        (('name = "mine"', 'name = "mine"\ntrial = 3'), r"unknown key 'trial'.*\[notes\]"),
        (('name = "mine"\n', ""), "missing required key 'name'"),
        (("lambda1 = 1.2", "lambda1 = = 1.2"), "not valid TOML"),
        (('observer = "fosmo"', 'observer = "fosmo"\nrule = "levant"'), "rule 'levant' is not"),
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
