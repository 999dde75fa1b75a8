"""The typed TOML table: every error names the file, the key, what is expected and the value."""

from __future__ import annotations

from pathlib import Path

import pytest

from models.errors import InputError
from studies.toml_table import Table


def table(**raw):
    return Table(raw, "s.toml", "sec", Path("/base"))


@pytest.mark.parametrize(
    ("raw", "call", "message"),
    [
        (
            {"x": -1.0},
            lambda t: t.number("x", gt=0),
            "s.toml: [sec] x must be a finite number > 0, got -1.0",
        ),
        (
            {"x": 0.5},
            lambda t: t.number("x", gt=0, le=0.01),
            "x must be a finite number in (0, 0.01], got 0.5",
        ),
        ({"x": "ten"}, lambda t: t.number("x"), "x must be a finite number, got 'ten'"),
        ({"x": True}, lambda t: t.number("x"), "x must be a finite number, got True"),
        ({"x": float("nan")}, lambda t: t.number("x"), "x must be a finite number, got nan"),
        ({"n": 0}, lambda t: t.integer("n", ge=1), "[sec] n must be an integer >= 1, got 0"),
        ({"n": 2.0}, lambda t: t.integer("n"), "[sec] n must be an integer, got 2.0"),
        ({}, lambda t: t.string("s"), "s.toml: [sec] s is missing; it must be a string"),
        ({"s": "c"}, lambda t: t.string("s", choices=("a", "b")), "s must be one of a, b, got 'c'"),
        (
            {"v": [1, -2]},
            lambda t: t.numbers("v", ge=0),
            "[sec] v[1] must be a finite number >= 0, got -2",
        ),
        (
            {"v": ["a"]},
            lambda t: t.strings("v", choices=("b",)),
            "v must be a list of strings from b, got ['a']",
        ),
        (
            {"r": [2, 1]},
            lambda t: t.interval("r"),
            "r must be [low, high] with 0 < low < high, got [2, 1]",
        ),
        (
            {"n": [3]},
            lambda t: t.integers("n", length=2, ge=2),
            "n must be a list of 2 integers >= 2, got [3]",
        ),
        ({"b": 1}, lambda t: t.boolean("b"), "[sec] b must be true or false, got 1"),
        ({"t": 3}, lambda t: t.table("t"), "[sec] t must be a table, got 3"),
        ({}, lambda t: t.table("t"), "s.toml: [sec.t] is missing (a table)"),
    ],
)
def test_errors_name_file_key_expectation_and_value(raw, call, message):
    with pytest.raises(InputError) as e:
        call(table(**raw))
    assert message in str(e.value) and "\n" not in str(e.value)


def test_getters_return_typed_values_and_defaults():
    t = table(x=2, n=3, v=[1, 2.5], r=[-1, 1], p="a/b.npz", q="/abs.npz", s="ok")
    assert t.number("x", gt=0) == 2.0 and isinstance(t.number("x"), float)
    assert t.number("missing", default=None) is None
    assert t.integer("n", ge=1) == 3 and t.numbers("v") == [1.0, 2.5]
    assert t.interval("r", positive=False) == (-1.0, 1.0)
    assert t.path("p") == Path("/base/a/b.npz") and t.path("q") == Path("/abs.npz")
    assert t.npz("x.npz") == "/base/x.npz" and t.npz("chicane-60") == "chicane-60"
    assert t.string("s") == "ok"


def test_done_refuses_keys_no_getter_read():
    t = table(a=1, typo=2)
    t.integer("a")
    with pytest.raises(InputError, match=r"s.toml: \[sec\] typo: unknown key; valid keys here: a"):
        t.done()
    t.allow("typo")
    t.done()


def test_sub_tables_carry_their_dotted_names():
    t = Table({"cases": [{"label": 3}], "claims": {"x": -1}}, "f.toml", "", Path("."))
    (case,) = t.tables("cases")
    with pytest.raises(InputError, match=r"f.toml: \[cases\[0\]\] label must be a string, got 3"):
        case.string("label")
    with pytest.raises(InputError, match=r"f.toml: \[claims\] x must be a finite number > 0"):
        t.table("claims").number("x", gt=0)
    h = Table({"fixed": {"tau": 0}}, "f.toml", "heatmaps[0]", Path("."))
    with pytest.raises(
        InputError, match=r"f.toml: \[heatmaps\[0\]\.fixed\] tau must be .* > 0, got 0"
    ):
        h.sub("fixed").number("tau", gt=0)
