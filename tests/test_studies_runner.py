"""The study runner's context (ground truth, cached per run) and the package's light import."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from models.errors import InputError
from models.synthetic import synthetic
from studies.runner import Context
from studies.schema import Source


def test_trajectory_from_file_is_read_once_and_cut_at_t_end(tmp_path):
    path = synthetic("constant", duration=1.0).save(tmp_path / "a.npz")
    ctx = Context(quiet=True)
    full = ctx.trajectory(Source(trajectory=path))
    assert ctx.trajectory(Source(trajectory=path)) is full  # same source, same object
    cut = ctx.trajectory(Source(trajectory=path, t_end=0.25))
    assert cut.n == int(np.sum(full.t <= full.t[0] + 0.25)) == 251
    np.testing.assert_array_equal(cut.fx, full.fx[:251])
    with pytest.raises(InputError, match="t_end = 0.0001 s leaves fewer than 2 samples of a"):
        ctx.trajectory(Source(trajectory=path, t_end=1e-4))


def test_importing_the_study_cli_stays_light():
    code = (
        "import sys, studies.cli, studies.plots, smo.plots\n"
        "print(sorted(m for m in ('pandas', 'matplotlib.pyplot', 'optuna', 'mujoco', 'tqdm')"
        " if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
