"""The study runner: kinds dispatched from one table, the studies a part was tuned from
built first (once), and the package's light import."""

from __future__ import annotations

import subprocess
import sys

import pytest

from models.errors import InputError
from smo import presets
from studies import robustness, runner
from studies import spec as spec_mod
from studies.context import Context


def test_importing_the_study_cli_stays_light():
    code = (
        "import sys, studies.cli, studies.plots, smo.plots\n"
        "print(sorted(m for m in ('pandas', 'matplotlib.pyplot', 'optuna', 'mujoco', 'tqdm')"
        " if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def _robustness_tuned_from(tmp_path, pareto_text: str) -> str:
    (tmp_path / "p.toml").write_text(pareto_text)
    rob = (spec_mod.resolve("robustness")).read_text()
    return rob.replace('tuned_from = "pareto-enc-2048"', f'tuned_from = "{tmp_path / "p.toml"}"')


def test_a_tuned_from_study_is_loaded_with_its_part_and_its_digest_counts(tmp_path):
    pareto = spec_mod.resolve("pareto-enc-2048").read_text()
    (tmp_path / "r.toml").write_text(_robustness_tuned_from(tmp_path, pareto))
    r = spec_mod.load(tmp_path / "r.toml", quick=True)
    dep = r.body.tuned_from
    assert dep.kind == "pareto" and dep.quick  # loaded now, with the part's --quick
    # another tuned_from content is another robustness study
    (tmp_path / "r2.toml").write_text(
        _robustness_tuned_from(tmp_path, pareto.replace("nrmse_max = 20.0", "nrmse_max = 25.0"))
    )
    r2 = spec_mod.load(tmp_path / "r2.toml", quick=True)
    assert r2.body.tuned_from.digest != dep.digest and r2.digest != r.digest
    # a tuned_from that is not a pareto study is refused at load, in one line
    (tmp_path / "r3.toml").write_text(
        spec_mod.resolve("robustness")
        .read_text()
        .replace('tuned_from = "pareto-enc-2048"', 'tuned_from = "paper"')
    )
    with pytest.raises(InputError, match=r"\[presets\] tuned_from must be a pareto study, got"):
        spec_mod.load(tmp_path / "r3.toml")


def test_the_runner_builds_each_tuned_from_study_once_before_the_parts(monkeypatch):
    built = []

    def knee_presets(spec, body, ctx):
        built.append(spec.name)
        return {"tuned-knee": presets.load("paper-fosmo-60")}

    monkeypatch.setattr(runner.tuning_runs, "knee_presets", knee_presets)
    r = spec_mod.load("robustness", quick=True)
    ctx = Context(quiet=True)
    runner.build_dependencies((r, r), ctx)  # two parts tuned from one study
    runner.build_dependencies((r,), ctx)  # and again: nothing to do
    assert built == ["pareto-enc-2048"] and runner.dependencies((r, r)) == [r.body.tuned_from]
    got = robustness.load_presets(r.body, ctx)
    assert set(got) == {*r.body.presets, "tuned-knee"}
    with pytest.raises(
        InputError, match="'pareto-enc-2048' was not built before the part tuned from it"
    ):
        robustness.load_presets(r.body, Context(quiet=True))


def test_every_kind_has_a_compute_and_a_writer():
    assert set(runner.KINDS) == {"paper", "pareto", "robustness"}
    assert set(runner.KINDS) | {"composite"} == set(spec_mod.KINDS)
