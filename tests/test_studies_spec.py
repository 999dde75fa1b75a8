"""Study files: the shipped ones parse; bad ones name the file, the key and the expectation."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from models.errors import InputError
from studies import spec

PAPER = """
[study]
name = "mini"
kind = "paper"

[[cases]]
label = "60 km/h"
scenario = "chicane-60"
fosmo = "paper-fosmo-60"
sosmo = "paper-sosmo-60"

[claims]
nrmse_max = 10.0

[quick]
simulation = { t_end = 3.0 }
"""


def write(tmp_path: Path, text: str, name: str = "mini.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_shipped_studies_parse_full_and_quick():
    assert {"main", "paper", "pareto", "robustness"} <= set(spec.names())
    for name in spec.names():
        for quick in (False, True):
            s = spec.load(name, quick=quick)
            assert s.name == name and s.kind in spec.KINDS
            assert re.fullmatch(r"[0-9a-f]{64}", s.digest)


def test_main_is_default_and_composes_paper_and_a_short_pareto_per_regime():
    main = spec.load(None)
    assert main.name == "main" and main.kind == "composite"
    parts = {p.name: p for p in main.body.parts}
    assert list(parts) == ["paper", "pareto-enc-2048", "pareto-slip-enc-2048"]
    for name, suite in (
        ("pareto-enc-2048", "main-train"),
        ("pareto-slip-enc-2048", "main-train-slip"),
    ):
        full = spec.load(name)
        assert parts[name].body.trials < full.body.trials  # "a short pareto"
        assert parts[name].body.suite == suite  # the default sensor class, each regime
    # the full pareto study tunes every sensor class in both regimes, each on its suites
    classes = {p.name: (p.body.suite, p.body.test_suite) for p in spec.load("pareto").body.parts}
    assert classes == {
        "pareto-enc-2048": ("train", "test"),
        "pareto-abs-48": ("train-abs-48", "test-abs-48"),
        "pareto-slip-enc-2048": ("train-slip", "test-slip"),
        "pareto-slip-abs-48": ("train-slip-abs-48", "test-slip-abs-48"),
    }
    # the paper study's cases are the paper's two speeds with Tables 1-2 presets
    cases = parts["paper"].body.cases
    assert [c.source.scenario for c in cases] == ["chicane-60", "chicane-80"]
    assert [c.fosmo for c in cases] == ["paper-fosmo-60", "paper-fosmo-80"]


def test_unknown_study_lists_known_ones():
    with pytest.raises(InputError) as e:
        spec.load("no-such-study")
    msg = str(e.value)
    assert "'no-such-study'" in msg
    for name in spec.names():
        assert name in msg


def test_quick_merges_overrides_and_changes_the_hash(tmp_path):
    p = write(tmp_path, PAPER)
    full, quick = spec.load(p), spec.load(p, quick=True)
    assert full.body.cases[0].source.t_end is None
    assert quick.body.cases[0].source.t_end == 3.0
    assert full.digest != quick.digest
    # relative trajectory paths resolve against the study file's folder
    p2 = write(tmp_path, PAPER.replace('scenario = "chicane-60"', 'trajectory = "x.npz"'), "b.toml")
    (tmp_path / "x.npz").write_bytes(b"")  # checked to exist at load; read when run
    assert spec.load(p2).body.cases[0].source.trajectory == tmp_path / "x.npz"
    # same content, same hash; one number changed, another hash
    assert spec.load(p).digest == full.digest
    p3 = write(tmp_path, PAPER.replace("nrmse_max = 10.0", "nrmse_max = 11.0"), "c.toml")
    assert spec.load(p3).digest != full.digest


@pytest.mark.parametrize(
    ("old", "new", "key", "expected"),
    [
        (
            "nrmse_max = 10.0",
            'nrmse_max = "ten"',
            "[claims] nrmse_max",
            "must be a finite number > 0, got 'ten'",
        ),
        (
            "nrmse_max = 10.0",
            "nrmse_max = -1.0",
            "[claims] nrmse_max",
            "must be a finite number > 0, got -1.0",
        ),
        ("nrmse_max = 10.0", "nrmse_maxx = 1.0", "[claims] nrmse_maxx", "unknown key"),
        ('kind = "paper"', 'kind = "papr"', "[study] kind", "one of paper, pareto"),
        ('name = "mini"\n', "", "[study] name", "is missing; it must be a string"),
        ('fosmo = "paper-fosmo-60"', "fosmo = 3", "[cases[0]] fosmo", "must be a string, got 3"),
        (
            'scenario = "chicane-60"',
            'scenario = "chicane-60"\ntrajectory = "a.npz"',
            "[cases[0]] scenario",
            "exactly one of 'scenario' or 'trajectory'",
        ),
        (
            "[claims]",
            "[claims]\nchattering_window = true",
            "[claims] chattering_window",
            "must be a finite number > 0, got True",
        ),
    ],
)
def test_malformed_file_names_file_key_and_expectation(tmp_path, old, new, key, expected):
    assert old in PAPER
    p = write(tmp_path, PAPER.replace(old, new, 1), "broken.toml")
    with pytest.raises(InputError) as e:
        spec.load(p)
    msg = str(e.value)
    assert msg.startswith("broken.toml: ")
    assert key in msg and expected in msg
    assert "\n" not in msg


def test_not_toml_and_missing_file(tmp_path):
    p = write(tmp_path, "[study\nname = 1", "bad.toml")
    with pytest.raises(InputError, match=r"bad\.toml: not valid TOML"):
        spec.load(p)
    with pytest.raises(InputError, match="does not exist"):
        spec.load(tmp_path / "missing.toml")


def test_pareto_and_robustness_validation(tmp_path):
    text = spec.resolve("pareto-enc-2048").read_text().replace("trials = 2000", "trials = 0")
    with pytest.raises(
        InputError, match=r"pareto\.toml: \[tuning\] trials must be an integer >= 1, got 0"
    ):
        spec.load(write(tmp_path, text, "pareto.toml"))
    text = spec.resolve("robustness").read_text().replace("n = [24, 24]", "n = [24]")
    with pytest.raises(
        InputError,
        match=r"\[heatmaps\[0\]\] n must be a list of 2 integers >= 2 whose product is at most "
        r"10000, got \[24\]",
    ):
        spec.load(write(tmp_path, text, "robustness.toml"))
    text = (
        spec.resolve("robustness")
        .read_text()
        .replace("x_range = [0.3, 100.0]", "x_range = [100.0, 0.3]", 1)
    )
    with pytest.raises(
        InputError, match=r"x_range must be \[low, high\] with 0 < low < high, got \[100\.0, 0\.3\]"
    ):
        spec.load(write(tmp_path, text, "robustness.toml"))


def test_composite_with_unknown_part(tmp_path):
    p = write(tmp_path, '[study]\nname = "c"\nkind = "composite"\n[[parts]]\nstudy = "nope"\n')
    with pytest.raises(InputError) as e:
        spec.load(p)
    assert "mini.toml: [parts[0]] study" in str(e.value) and "known: " in str(e.value)
    # a part beside the composite file is found, and its overrides apply
    write(tmp_path, PAPER, "mine.toml")
    p = write(
        tmp_path,
        '[study]\nname = "c"\nkind = "composite"\n[[parts]]\nstudy = "mine"\n'
        "overrides = { claims = { nrmse_max = 3.0 } }\n",
        "c.toml",
    )
    c = spec.load(p)
    assert c.body.parts[0].name == "mini" and c.body.parts[0].body.claims.nrmse_max == 3.0


def test_robustness_mismatch_labels_distinct_and_noise_checked_per_value(tmp_path):
    text = spec.resolve("robustness").read_text()
    dup = text.replace('{ label = "r -3 %", radius = 0.97 }', '{ label = "r +3 %", radius = 0.97 }')
    with pytest.raises(
        InputError,
        match=r"robustness\.toml: \[conditions\.mismatch\[1\]\] label must be distinct from the "
        r"other mismatch labels, got 'r \+3 %'",
    ):
        spec.load(write(tmp_path, dup, "robustness.toml"))
    neg = text.replace("angle_noise = [1e-4, 1e-3]", "angle_noise = [1e-4, -1e-3]")
    with pytest.raises(
        InputError,
        match=r"\[conditions\] angle_noise\[1\] must be a finite number >= 0, got -0\.001",
    ):
        spec.load(write(tmp_path, neg, "robustness.toml"))
    bad = text.replace("radius = 0.97", "radius = 0.0")
    with pytest.raises(InputError, match=r"mismatch\[1\]\] radius must be a finite number > 0"):
        spec.load(write(tmp_path, bad, "robustness.toml"))


def _composite(part: str) -> str:
    return f'[study]\nname = "c"\nkind = "composite"\n[[parts]]\nstudy = "{part}"\n'


def test_a_composite_that_includes_itself_is_one_line_naming_the_cycle(tmp_path):
    a = write(tmp_path, _composite("a"), "a.toml")
    with pytest.raises(InputError) as e:
        spec.load(a)
    msg = str(e.value)
    assert msg.startswith("a.toml: [parts[0]] study must be a study that does not include")
    assert "(a cycle: a.toml -> a.toml)" in msg and "\n" not in msg
    # through another file, by name and by path
    write(tmp_path, _composite("c.toml"), "b.toml")
    write(tmp_path, _composite(str(tmp_path / "b.toml")), "c.toml")
    with pytest.raises(InputError, match=r"a cycle: b\.toml -> c\.toml -> b\.toml\)"):
        spec.load(tmp_path / "b.toml")
    with pytest.raises(InputError, match=r"a cycle: c\.toml -> b\.toml -> c\.toml\)"):
        spec.load(tmp_path / "c.toml")


@pytest.mark.parametrize("name", ["../escape", "/tmp/abs", "", "a\nb", "a/b", ".hidden", "x" * 65])
def test_a_study_name_is_one_safe_path_component(tmp_path, name):
    text = PAPER.replace('name = "mini"', f"name = {name!r}".replace("'", '"'), 1)
    with pytest.raises(InputError) as e:
        spec.load(write(tmp_path, text))
    msg = str(e.value)
    assert (
        msg.startswith("mini.toml: [study] name must be 1 to 64 letters, digits")
        and "\n" not in msg
    )


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        ('label = "60 km/h"', 'label = "60\\nkm/h"', "[cases[0]] label must be a label of 1 to 64"),
        ('label = "60 km/h"', 'label = " "', "[cases[0]] label must be a label of 1 to 64"),
        ('fosmo = "paper-fosmo-60"', 'fosmo = "nope"', "[cases[0]] fosmo: unknown preset 'nope'"),
        ('scenario = "chicane-60"', 'scenario = "nope"', "[cases[0]] scenario: unknown scenario"),
        ('scenario = "chicane-60"', 'trajectory = "gone.npz"', "trajectory must be an existing"),
    ],
)
def test_case_labels_presets_and_sources_are_checked_at_load(tmp_path, old, new, expected):
    with pytest.raises(InputError) as e:
        spec.load(write(tmp_path, PAPER.replace(old, new, 1)))
    assert expected in str(e.value) and "\n" not in str(e.value)


def test_two_cases_with_one_label_are_refused_at_load(tmp_path):
    case = PAPER[PAPER.index("[[cases]]") : PAPER.index("[claims]")]
    text = PAPER.replace(case, case + case.replace("chicane-60", "chicane-80"))
    with pytest.raises(InputError, match=r"\[cases\[1\]\] label must be distinct from the other"):
        spec.load(write(tmp_path, text))


@pytest.mark.parametrize("key", ["observers", "schemes"])
def test_a_pareto_study_without_observers_or_schemes_is_refused(tmp_path, key):
    text = '[study]\nname = "p"\nkind = "pareto"\n[tuning]\ntrials = 4\n' + f"{key} = []\n"
    with pytest.raises(InputError, match=rf"\[tuning\] {key} must be a non-empty list from"):
        spec.load(write(tmp_path, text))


@pytest.mark.parametrize(
    "study, old, new, words",
    [
        (
            "robustness",
            "n = [24, 24]",
            "n = [100000, 100000]",
            r"\[heatmaps\[0\]\] n must be a list of 2 integers >= 2 whose product is at most "
            r"10000, got \[100000, 100000\]",
        ),
        (
            "robustness",
            "n = 32",
            "n = 1000000000000",
            r"\[montecarlo\] n must be an integer >= 2 and <= 1000, got 1000000000000",
        ),
        (
            "robustness",
            "n = 32\nseed = 0",
            "n = 32\nseed = 4294967296",
            r"\[montecarlo\] seed must be an integer >= 0 and <= 4294967295, got 4294967296",
        ),
        (
            "pareto-enc-2048",
            'sampler = "nsga2"\nseed = 0',
            'sampler = "nsga2"\nseed = 1099511627776',
            r"\[tuning\] seed must be an integer >= 0 and <= 4294967295, got 1099511627776",
        ),
        (
            "paper",
            "seed = 0",
            "seed = -1",
            r"\[simulation\] seed must be an integer >= 0 and <= 4294967295, got -1",
        ),
        ("paper", "[simulation]", "x = " + "[" * 5000 + "]" * 5000 + "\n[simulation]", "nested"),
        ("paper", "[simulation]", "x = " + "9" * 5000 + "\n[simulation]", "4300 digits"),
    ],
)
def test_sizes_seeds_and_nesting_are_bounded_at_parse_time(tmp_path, study, old, new, words):
    text = spec.resolve(study).read_text()
    assert old in text
    p = write(tmp_path, text.replace(old, new, 1), f"{study}.toml")
    with pytest.raises(InputError) as e:
        spec.load(p)
    msg = str(e.value)
    assert msg.startswith(f"{study}.toml: ") and re.search(words, msg) and "\n" not in msg, msg


def test_composite_with_the_same_part_twice_is_refused_before_any_work(tmp_path):
    """main 8d1039e tuned both, then raised ``ValueError: report file ... written twice``."""
    body = '[study]\nname = "c"\nkind = "composite"\n' + '[[parts]]\nstudy = "paper"\n' * 2
    with pytest.raises(InputError, match=r"\[parts\[1\]\] study must be a study not listed"):
        spec.load(write(tmp_path, body))
