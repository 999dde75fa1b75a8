"""A study run's context: ground truth read once per run and cut at ``t_end``."""

from __future__ import annotations

import numpy as np
import pytest

from models.errors import InputError
from models.synthetic import synthetic
from studies.context import Context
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
