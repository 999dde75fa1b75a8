"""The study cache: its root, result folders and keys (models.cache, shortened to 16 hex)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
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
    from tuning.suite import load as load_suite

    s = spec_mod.load("pareto", quick=True)
    fields = dataclasses.asdict(s.body)
    fields.pop("observers")
    fields.pop("baseline_presets")
    fields.pop("schemes")
    fields.pop("workers")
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
