"""``import models`` is light (MuJoCo on first use only) and keeps every public name.

Each check runs in a fresh interpreter, so what an earlier test imported cannot hide a
heavy import or a missing name.
"""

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
    "first",
    ["import models", "import models.rollout", "from models.vehicle import VehicleRun"],
)
def test_models_simulate_is_the_rollout_function(first):
    """Whatever was imported first, ``models.simulate`` is a plain function (no module of
    that name exists) and the one in ``models.rollout``."""
    code = (
        f"{first}\n"
        "import importlib.util, inspect, sys, models\n"
        "from models import simulate, simulate_batch\n"
        "from models.rollout import simulate as sim2, simulate_batch as batch2\n"
        "print(inspect.isfunction(models.simulate), models.simulate is sim2, simulate is sim2,\n"
        "      simulate_batch is batch2, importlib.util.find_spec('models.simulate') is None,\n"
        "      'models.simulate' in sys.modules)"
    )
    assert _run(code) == ["True", "True", "True", "True", "True", "False"]


def test_the_package_module_is_an_ordinary_module():
    code = "import types, models\nprint(type(models) is types.ModuleType)"
    assert _run(code) == ["True"]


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


@pytest.mark.parametrize(
    "name, light",
    [
        ("tire", True),
        ("encoder", True),
        ("synthetic", True),
        ("road", True),
        ("cache", True),
        ("validate", True),
        ("rollout", False),
        ("vehicle", False),
        ("case", False),
        ("car", False),
    ],
)
def test_submodules_are_attributes_on_first_use(name, light):
    """``models.<sub>`` loads the submodule; only the MuJoCo side pulls in mujoco."""
    code = (
        "import sys, models\n"
        f"mod = models.{name}\n"
        f"print(mod.__name__, mod is sys.modules['models.{name}'], 'mujoco' in sys.modules)"
    )
    assert _run(code) == [f"models.{name}", "True", str(not light)]
