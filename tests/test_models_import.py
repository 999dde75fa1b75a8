"""``import models`` is light (MuJoCo on first use only) and keeps every public name."""

from __future__ import annotations

import subprocess
import sys

import pytest


def _run(code: str) -> list[str]:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return out.stdout.split()


def test_import_models_and_smo_does_not_import_mujoco():
    assert _run("import sys, models, smo; print('mujoco' in sys.modules)") == ["False"]


def test_cli_start_does_not_import_mujoco():
    code = (
        "import sys, contextlib, io\n"
        "from studies.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    rc = main(['presets', 'list'])\n"
        "print(rc, 'mujoco' in sys.modules)"
    )
    assert _run(code) == ["0", "False"]


@pytest.mark.parametrize(
    "first", ["import models", "import models.simulate", "from models.simulate import _Run"]
)
def test_models_simulate_is_the_function(first):
    code = (
        f"{first}\n"
        "import sys, types, models\n"
        "from models import simulate\n"
        "import models.simulate as alias\n"
        "mod = sys.modules['models.simulate']\n"
        "print(isinstance(mod, types.ModuleType), models.simulate is mod.simulate,\n"
        "      simulate is mod.simulate, alias is mod.simulate, 'mujoco' in sys.modules)"
    )
    assert _run(code) == ["True", "True", "True", "True", "True"]


def test_every_public_name_is_importable():
    import models

    for name in models.__all__:
        exec(f"from models import {name}", {})
        assert name in dir(models)
    assert models.WHEELS == ("FL", "FR", "RL", "RR")
    assert callable(models.simulate) and callable(models.simulate_batch)
    assert "chicane-60" in models.list_scenarios()
    assert models.scenarios.scenario is models.scenario
    with pytest.raises(AttributeError, match="has no attribute 'nope'"):
        models.nope  # noqa: B018


def test_submodules_are_attributes_on_first_use():
    code = (
        "import sys, models\n"
        "enc = models.encoder.encoder('abs-48')\n"
        "print(type(models.tire.TireModel()).__name__, type(enc).__name__,\n"
        "      models.synthetic.__name__, 'mujoco' in sys.modules)"
    )
    assert _run(code) == ["TireModel", "Encoder", "models.synthetic", "False"]
