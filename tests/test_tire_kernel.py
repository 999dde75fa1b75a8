"""The tire the simulation steps (``models.tire_kernel``): :class:`TireKernel` bit for bit
the array laws of ``models.tire`` (the reference), and its benchmark's smoke test."""

import numpy as np
import pytest
from test_tire import P, _random_inputs

from models.errors import InputError
from models.tire import relax_slip, tire_forces
from models.tire_kernel import TireModel


@pytest.mark.parametrize("method", ["ellipse", "mf-weighting"])
@pytest.mark.parametrize("vx_min", [-np.inf, 2.5])  # 2.5: no wheel below v_low
def test_kernel_is_bit_identical_to_the_array_functions(method, vx_min):
    # TireKernel (stacked, preallocated) must reproduce relax_slip + tire_forces exactly
    # (rtol 0): the simulation steps the kernel, the law is the reference
    p = P.replace(combined=method)
    tm = TireModel(p)
    rng = np.random.default_rng(11)
    for shape in [(4,), (1, 4), (3, 4), (64, 4)]:
        ker = tm.kernel(shape)
        k, a = np.zeros(shape), np.zeros(shape)
        out = np.empty((2, *shape))
        for n in range(40):
            omega, _, vx, vy, fz, mu = _random_inputs(rng, shape, vx_min)
            mu_arg = mu if n % 2 else 0.8  # per-wheel and scalar friction
            res = ker.step(omega, 0.29, vx, vy, fz, mu_arg, 1e-3, out=out)
            assert res is out
            k, a = relax_slip(k, a, omega, 0.29, vx, vy, 1e-3, p)
            fx_ref, fy_ref = tire_forces(k, a, omega, 0.29, vx, vy, fz, mu_arg, p)
            np.testing.assert_array_equal(ker.state.kappa, k)
            np.testing.assert_array_equal(ker.state.alpha, a)
            np.testing.assert_array_equal(out[0], fx_ref)
            np.testing.assert_array_equal(out[1], fy_ref)
    with pytest.raises(InputError, match=r"TireKernel\.step\.dt must be a finite number > 0 s"):
        tm.kernel((1, 4)).step(omega[:1], 0.29, vx[:1], vy[:1], fz[:1], 0.8, 0.0)


def test_benchmark_smoke():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_tire.py"
    spec = importlib.util.spec_from_file_location("bench_tire", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    res = mod.measure(2)
    assert set(res) >= {"TireKernel.step (1, 4)", "TireModel.step (64, 4)"}
    assert all(np.isfinite(v) and v > 0 for v in res.values())
