"""smo.design: derived gain sets meet the conditions they were derived from (on the
closed-form trajectory of tests/test_conditions.py, with a mismatched observer too), and
Levant's rule."""

import numpy as np
import pytest
from test_conditions import _traj

from models import InputError
from smo.conditions import bounds, check_fosmo, check_sosmo, damping_ratio
from smo.design import derive_fosmo, derive_sosmo, levant


def test_derived_gains_satisfy_their_conditions():
    for b in (bounds(_traj()), bounds(_traj(), J=1.5, r=0.28)):
        s = derive_sosmo(b, margin=1.2, p=0.5, tau=0.02)
        assert check_sosmo(s, b, p=0.5).holds.all()
        np.testing.assert_allclose(s.beta[0], 1.2 * np.maximum(b.phi_plus, b.phi_max))
        f = derive_fosmo(b, margin=1.2, zeta=0.8)
        df = check_fosmo(f, b)
        assert df[df.condition != "lambda3-rule"].holds.all()
        np.testing.assert_allclose(
            damping_ratio(f.lambda1, f.lambda2, f.lambda3, b.U), 0.8, rtol=1e-12
        )
    bad_margin = r"derive_sosmo\.margin must be a finite number > 1, got 0\.9"
    with pytest.raises(InputError, match=bad_margin):
        derive_sosmo(bounds(_traj()), margin=0.9)


def test_levant_rule():
    g = levant(100.0, tau=0.02)
    got = (g.alpha[0, 0], g.beta[0, 0], g.tau[0, 0])
    np.testing.assert_allclose(got, (15.0, 110.0, 0.02), rtol=1e-15)
    with pytest.raises(InputError, match="L must be finite and > 0"):
        levant(-1.0)
