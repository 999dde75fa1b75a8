"""tuning.regime: what each regime's fronts trade, and the presets' list of regimes."""

from __future__ import annotations

import pytest

from models.errors import InputError
from smo import presets
from tuning.regime import REGIMES, regime


def test_the_presets_know_every_regime_and_the_slip_one_needs_no_settling():
    assert presets.REGIMES == tuple(REGIMES)
    assert regime(None).objectives == ("t_settle", "chattering")
    slip = regime("slip")
    assert slip.objectives == ("nrmse_force", "fast_rms") and not slip.require_convergence
    assert slip.label(1) == "fast_rms [N]" and slip.picks[0] == "accurate"
    with pytest.raises(InputError, match="regime must be one of driving, slip; got 'abs'"):
        regime("abs")


def test_a_preset_records_its_regime_and_says_when_run_in_another(tmp_path):
    p = presets.load("kalman-enc2048")
    assert p.regime == "driving" and p.regime_note("driving") is None
    import dataclasses

    slip = dataclasses.replace(p, name="k-slip", regime="slip")
    back = presets.load(presets.save(slip, tmp_path / "k.toml"))
    assert back.regime == "slip"
    assert back.regime_note("driving") == (
        "preset k-slip was tuned for the slip regime; running it on driving"
    )
    with pytest.raises(InputError, match="'regime' must be one of driving, slip"):
        dataclasses.replace(p, regime="wet")
