"""sosmo-adaptive and fosmo-adaptive through the interfaces (issue 21): presets, the
search space, the CLI."""

import numpy as np
import pandas as pd
import pytest

import smo
from models.errors import InputError
from models.synthetic import synthetic
from smo import presets as P
from smo.sosmo_adaptive import mu_rule
from tuning.search import paper_presets, preset_params, unrepresented
from tuning.space import SearchSpace

NAME = "adaptive-sosmo-enc2048"
TOML = """name = "ad"
observer = "sosmo-adaptive"
[gains]
alpha_min = 5.0
alpha_max = 200.0
rate = 3000.0
eps = 3.0
lam = 0.0
mu = 6e-3
tau = 0.02
"""


def test_packaged_preset_resolves_and_round_trips(tmp_path):
    p = P.load(NAME)
    want = ("sosmo-adaptive", "enc-2048", "ls-slope", "euler")
    assert (p.observer, p.sensor, p.init, p.scheme) == want
    g = p.gains_for()
    assert isinstance(g, smo.AdaptiveSOSMOGains) and g.n_settings == 1
    assert g.alpha_max is None  # the ceiling from physics, for the car it runs on
    full = smo.ceilings.with_ceiling(g, synthetic("constant", duration=0.7))
    beta_max = full.beta_max.max()
    assert full.mu.item() == pytest.approx(mu_rule(2 * np.pi / 2048, 1e-3, beta_max))
    back = P.load(P.save(P.Preset.from_gains("x", g, sensor="enc-2048"), tmp_path / "x.toml"))
    assert back.observer == "sosmo-adaptive" and back.gains_for().alpha_max is None
    for f, arr in back.gains_for().broadcast().items():
        np.testing.assert_array_equal(arr, g.broadcast()[f])


def test_preset_text_is_checked_naming_the_key():
    assert P.loads(TOML).gains_for().lam.item() == 0.0  # lam may be 0
    with pytest.raises(InputError, match=r"\[gains\]\.mu must be a finite number > 0"):
        P.loads(TOML.replace("mu = 6e-3", "mu = 0.0"))
    with pytest.raises(InputError, match=r"\[gains\] is missing rate"):
        P.loads(TOML.replace("rate = 3000.0\n", ""))
    with pytest.raises(InputError, match=r"preset text: \[gains\]: .*alpha_min must be <="):
        P.loads(TOML.replace("alpha_max = 200.0", "alpha_max = 2.0"))
    with pytest.raises(InputError, match="unknown \\[gains\\] key 'beta'"):
        P.loads(TOML.replace("lam = 0.0", "beta = 1.0"))


SPANS = {
    "sosmo-adaptive": ("alpha_min", "alpha_max"),
    "fosmo-adaptive": ("lambda1_min", "lambda1_max"),
}


@pytest.mark.parametrize("observer", list(SPANS))
def test_search_space_builds_valid_gains_at_every_corner(observer):
    """The ceiling is not searched: the space's gains leave it to physics, and every
    corner runs with a ceiling at or above its floor."""
    space = SearchSpace.default(observer)
    lo, hi = SPANS[observer]
    assert space.names[0] == lo and hi not in space.names
    corners = {p.name: [p.low, p.high] for p in space.params}
    grid = pd.DataFrame(
        np.array(np.meshgrid(*corners.values())).reshape(len(corners), -1).T, columns=list(corners)
    )
    tr = synthetic("constant", duration=0.7)
    g = space.to_gains(grid, tr)
    n = 2 ** len(corners)
    assert g.kind == observer and g.n_settings == n and getattr(g, hi) is None
    res = smo.observe(tr, g)  # every corner runs (a diverged lane is flagged, not an error)
    assert len(res.metrics) == 4 * n
    assert np.all(getattr(res.gains, hi) >= getattr(res.gains, lo))  # the ceiling used


@pytest.mark.parametrize(
    "observer, name", [("sosmo-adaptive", NAME), ("fosmo-adaptive", "adaptive-fosmo-enc2048")]
)
def test_the_packaged_preset_is_a_point_of_the_space_and_enqueued_first(observer, name):
    space = SearchSpace.default(observer)
    tr = synthetic("constant", duration=0.7)
    p = P.load(name)
    assert unrepresented(space, p, tr) == []
    assert SPANS[observer][1] not in p.params  # both leave the ceiling to physics
    assert set(preset_params(space, p, tr)) == set(space.names)
    assert paper_presets(observer, sensor="enc-2048") == [name]
    assert paper_presets(observer, sensor="abs-48") == []


def test_mu_range_covers_the_rule_on_every_sensor():
    """mu_rule at 1 kHz for the ideal angles (beta 10 .. 5000), enc-2048 and abs-48 falls
    inside the searched mu range."""
    mu = SearchSpace.default("sosmo-adaptive").param("mu")
    for q, beta in ((0.0, 10.0), (0.0, 5000.0), (2 * np.pi / 2048, 1e3), (2 * np.pi / 48, 1e3)):
        v = mu_rule(q, 1e-3, beta)
        assert mu.low <= v <= mu.high, (q, beta, v)


def test_cli_observe_and_sweep(tmp_path, capsys):
    from studies.cli import main

    tr = synthetic("step", duration=1.5, fx=1500.0, t_step=0.7)
    path = tmp_path / "t.npz"
    tr.save(path)
    out = tmp_path / "obs"
    args = ["observe", "--trajectory", str(path), "--preset", NAME, "--out", str(out)]
    assert main([*args, "--encoder", "enc-2048", "--no-plots"]) == 0
    m = pd.read_csv(out / "metrics.csv")
    assert set(m["preset"]) == {NAME} and not m["diverged"].any()
    sw = tmp_path / "sw"
    args = ["sweep", "--observer", "sosmo-adaptive", "--scenarios", str(path), "--random", "4"]
    assert main([*args, "--out", str(sw), "-q"]) == 0
    s = pd.read_csv(sw / "sweep.csv")
    assert len(s) == 4 and {"alpha_min", "mu"} <= set(s.columns)
    assert "alpha_span" not in s.columns
    args = ["sweep", "--observer", "fosmo-adaptive", "--scenarios", str(path), "--random", "3"]
    assert main([*args, "--out", str(tmp_path / "swf"), "-q"]) == 0
    assert len(pd.read_csv(tmp_path / "swf" / "sweep.csv")) == 3
    imp = ["sweep", "--observer", "sosmo-adaptive", "--scheme", "implicit", "--scenarios"]
    assert main([*imp, str(path), "--random", "4", "--out", str(tmp_path / "swi"), "-q"]) == 0
    si = pd.read_csv(tmp_path / "swi" / "sweep.csv")
    assert len(si) == 4 and si["tau"].between(1e-4, 0.5).all()  # the implicit tau range
    bad = ["sweep", "--observer", "fosmo-adaptive", "--scheme", "implicit", "--scenarios"]
    assert main([*bad, str(path), "--random", "4", "--out", str(sw), "-q"]) == 2
    assert "--scheme implicit does not apply to fosmo-adaptive" in capsys.readouterr().err
