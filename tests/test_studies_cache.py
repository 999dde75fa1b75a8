"""The study cache: its root, result folders and keys (models.cache, shortened to 16 hex)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
from pathlib import Path

import pytest

from studies import cache, tuning_runs
from studies import spec as spec_mod


def test_root_and_folder_follow_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv("SMO_TUNE_CACHE", raising=False)
    assert cache.root() == Path(".cache/smo-tune")
    monkeypatch.setenv("SMO_TUNE_CACHE", str(tmp_path))
    assert cache.root() == tmp_path
    assert cache.folder("studies", "x-1") == tmp_path / "studies" / "x-1"


def test_key_is_sha256_of_sorted_json():
    parts = {"b": 1, "a": [1.5, "x"], "p": Path("/q")}
    text = '{"a": [1.5, "x"], "b": 1, "p": "/q"}'  # sorted keys, str() for non-JSON
    assert cache.key(parts) == hashlib.sha256(text.encode()).hexdigest()[:16]
    assert cache.key({"a": 1}) != cache.key({"a": 2})


@pytest.fixture
def package(tmp_path, monkeypatch):
    root = tmp_path / "pkg_for_hash"
    (root / "sub").mkdir(parents=True)
    (root / "__init__.py").write_text("x = 1\n")
    (root / "sub" / "data.toml").write_text("a = 1\n")
    (root / "notes.txt").write_text("not hashed\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield root
    sys.modules.pop("pkg_for_hash", None)


def test_code_hash_covers_sources_and_shipped_data_only(package):
    def reference() -> str:  # the rule, written out: folder name, sorted files, path + bytes
        h = hashlib.sha256(b"pkg_for_hash\0")
        for rel in ("__init__.py", "sub/data.toml"):
            h.update(rel.encode() + b"\0")
            h.update((package / rel).read_bytes())
        return h.hexdigest()[:16]

    first = cache.code_hash("pkg_for_hash")
    assert first == reference()
    (package / "notes.txt").write_text("changed\n")
    assert cache.code_hash("pkg_for_hash") == first
    (package / "sub" / "data.toml").write_text("a = 2\n")
    assert (
        cache.code_hash("pkg_for_hash") != first and cache.code_hash("pkg_for_hash") == reference()
    )


def test_pareto_key_keeps_the_value_of_the_old_formula():
    # the formula studies.pareto used before studies.cache, written out independently
    # (since the suites: the scheme list is left out, a suite enters by its content)
    from tuning.suite_file import load as load_suite

    s = spec_mod.load("pareto-enc-2048", quick=True)
    fields = dataclasses.asdict(s.body)
    fields.pop("observers")
    fields.pop("baseline_presets")
    fields.pop("schemes")
    fields.pop("workers")
    fields.pop("forms")  # since the forms: a list of the study's, like the schemes
    fields["suite"] = load_suite(s.body.suite).identity()
    fields["test_suite"] = load_suite(s.body.test_suite).identity()
    src = {
        "observer": "sosmo",
        "study": s.name,
        "fields": fields,
        "code": cache.code_hash("models", "smo", "tuning"),
    }
    old = hashlib.sha256(json.dumps(src, sort_keys=True, default=str).encode()).hexdigest()[:16]
    assert tuning_runs.cache_key(s, s.body, "sosmo") == old


# -- cached tuning results: validated, recomputed when damaged, one run at a time ------------
TINY = """[study]
name = "tiny"
kind = "pareto"
[tuning]
observers = ["fosmo"]
scenarios = ["a.npz"]
trials = 4
workers = 1
[baseline]
seeds = 2
"""


@pytest.fixture
def tiny(tmp_path, isolated_cache, monkeypatch):
    """A one-estimator pareto study whose tuning is faked (a valid result in 1 ms);
    yields ``(spec, folder, calls, tune_all)``."""
    import pandas as pd

    from studies.context import Context

    (tmp_path / "a.npz").write_bytes(b"")
    (tmp_path / "tiny.toml").write_text(TINY)
    s = spec_mod.load(tmp_path / "tiny.toml")
    calls = []

    def fake_tune(config, body, cases, folder, ctx):
        calls.append(folder)
        (folder / "presets").mkdir(parents=True, exist_ok=True)
        (folder / "presets" / "tiny-fosmo-knee.toml").write_text("x")
        rows = [{"number": i, "seed": k, "preset": ""} for k in range(2) for i in range(4)]
        pd.DataFrame(rows).to_csv(folder / "trials-frame.csv", index=False)
        done = {"presets": {"knee": "tiny-fosmo-knee.toml"}, "hypervolume": {}, "seconds": 0}
        (folder / "done.json").write_text(json.dumps(done))

    monkeypatch.setattr(tuning_runs, "_tune", fake_tune)

    def tune_all():
        return tuning_runs.tune_all(s, s.body, tuning_runs.Cases({}), Context(quiet=True))

    return s, tuning_runs.result_folder(s, s.body, "fosmo"), calls, tune_all


def _damage(folder, how):
    if how == "not-json":
        (folder / "done.json").write_text('{"presets": {')
    elif how == "climbing-preset":
        (folder.parent / "secret.toml").write_text("secret")
        done = {"presets": {"knee": "../../secret.toml"}, "hypervolume": {}, "seconds": 0}
        (folder / "done.json").write_text(json.dumps(done))
    elif how == "symlinked-done":  # a whole done.json, but somewhere else
        (folder / "done.json").rename(folder.parent / "elsewhere.json")
        (folder / "done.json").symlink_to(folder.parent / "elsewhere.json")
    elif how == "missing-key":
        (folder / "done.json").write_text("{}")
    elif how == "truncated-trials":
        lines = (folder / "trials-frame.csv").read_text().splitlines(keepends=True)
        (folder / "trials-frame.csv").write_text("".join(lines[:7]))  # 6 of 8 trials


@pytest.mark.parametrize(
    "how", ["not-json", "climbing-preset", "symlinked-done", "missing-key", "truncated-trials"]
)
def test_a_damaged_cached_result_is_recomputed_never_trusted(tiny, how, caplog):
    s, folder, calls, tune_all = tiny
    tune_all()
    (res,) = tune_all()
    assert len(calls) == 1 and res.cached  # a whole result is reused
    _damage(folder, how)
    with caplog.at_level("WARNING", logger="studies"):
        (res,) = tune_all()
    assert len(calls) == 2 and not res.cached
    warned = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(warned) == 1 and f"cached result in {folder} is damaged" in warned[0]
    assert res.presets["knee"] == folder / "presets" / "tiny-fosmo-knee.toml"
    assert len(res.trials) == 8


def test_two_runs_of_one_study_on_one_cache_take_turns(tiny, caplog):
    import fcntl
    import threading

    s, folder, calls, tune_all = tiny
    folder.mkdir(parents=True)
    fd = os.open(folder, os.O_RDONLY)  # another run, tuning into this folder
    fcntl.flock(fd, fcntl.LOCK_EX)
    got = []
    with caplog.at_level("INFO", logger="studies"):
        t = threading.Thread(target=lambda: got.extend(tune_all()))
        t.start()
        t.join(0.5)
        assert t.is_alive() and not calls  # it waits ...
        assert "another run is tuning" in caplog.text
        tuning_runs._tune(None, s.body, None, folder, None)  # ... while the other finishes
        calls.clear()
        os.close(fd)
        t.join(10)
    assert not t.is_alive() and not calls and got[0].cached  # then reuses its result
