"""Magic Formula tire: pure curves against analytics, combined slip, relaxation, standstill.

Independent references: a fine grid for the peak, a central difference for the slope,
the continuous first-order exponential for the relaxation, static equilibrium and plain
semi-implicit Euler wheel models for the low-speed behaviour, and a scalar ``math`` loop
written from the module docstring (``tests/reference.py``) for the array law, which the
fast kernel must then reproduce bit for bit.
"""

import math

import numpy as np
import pytest
from reference import tire_step

from models.errors import InputError
from models.tire import (
    SURFACES,
    CombinedWeights,
    MagicFormula,
    TireParams,
    combined_forces,
    magic_formula,
    relax_slip,
    rolling_resistance_moment,
    slip_for_force,
    surface,
)
from models.tire_kernel import TireModel

P = TireParams()
CURVES = [
    P.longitudinal,
    P.lateral,
    MagicFormula(B=10.0, C=1.9, D=1.0, E=0.97),  # Pacejka's dry-tarmac set
    MagicFormula(B=8.0, C=1.3, D=0.9, E=-1.5),
    MagicFormula(B=15.0, C=1.5, D=1.1, E=0.5),
]


@pytest.mark.parametrize("mf", CURVES, ids=lambda m: f"B{m.B}C{m.C}E{m.E}")
@pytest.mark.parametrize("mu", [1.0, 0.3])
def test_peak_at_mu_d_fz_where_peak_slip_says(mf, mu):
    fz = 3200.0
    s = np.linspace(0.0, 1.0, 400_001)  # step 2.5e-6
    f = magic_formula(s, fz, mu, mf)
    i = int(np.argmax(f))
    np.testing.assert_allclose(f[i], mf.D * mu * fz, rtol=1e-9)
    assert abs(s[i] - mf.peak_slip()) <= 2 * (s[1] - s[0])
    # the peak's argument satisfies C * atan(...) = pi / 2
    x = mf.B * mf.peak_slip()
    np.testing.assert_allclose(mf.C * math.atan(x - mf.E * (x - math.atan(x))), math.pi / 2)


def test_no_peak_for_c_below_one():
    mf = MagicFormula(B=10.0, C=0.9, D=1.0, E=0.0)
    assert mf.peak_slip() == math.inf
    f = magic_formula(np.linspace(0, 5, 1001), 1000.0, 1.0, mf)
    assert np.all(np.diff(f) > 0)


@pytest.mark.parametrize("mf", CURVES, ids=lambda m: f"B{m.B}C{m.C}E{m.E}")
def test_odd_symmetry_and_slip_stiffness(mf):
    s = np.linspace(0.0, 1.0, 1001)
    fz, mu = 4000.0, 0.7
    np.testing.assert_allclose(
        magic_formula(-s, fz, mu, mf), -magic_formula(s, fz, mu, mf), rtol=0, atol=1e-9
    )
    h = 1e-6
    slope = (magic_formula(h, fz, mu, mf) - magic_formula(-h, fz, mu, mf)) / (2 * h)
    np.testing.assert_allclose(slope, mf.B * mf.C * mf.D * mu * fz, rtol=1e-6)


def test_zero_or_negative_load_gives_zero_force():
    s = np.linspace(-1, 1, 11)
    assert np.all(magic_formula(s, 0.0, 1.0, P.longitudinal) == 0)
    assert np.all(magic_formula(s, -50.0, 1.0, P.longitudinal) == 0)
    fx, fy = combined_forces(s, s, np.zeros(11), 1.0, P)
    assert np.all(fx == 0) and np.all(fy == 0)
    tm = TireModel(P)
    st = tm.initial_state((4,))
    fx, fy = tm.step(st, np.full(4, 60.0), 0.29, np.full(4, 15.0), np.ones(4), np.zeros(4), 1, 1e-3)
    assert np.all(fx == 0) and np.all(fy == 0)


def test_default_tire_is_a_plausible_passenger_tire():
    # Peak slip 8-12 %, 6-9 deg; normalised stiffness ~15-25 /unit slip, ~12-20 /rad.
    assert 0.08 <= P.longitudinal.peak_slip() <= 0.12
    assert 6.0 <= math.degrees(P.lateral.peak_slip()) <= 9.0
    assert 15 <= P.longitudinal.stiffness <= 25
    assert 12 <= P.lateral.stiffness <= 20


# -- combined slip -----------------------------------------------------------------------

KAPPA = np.linspace(-1.0, 1.0, 201)
ALPHA = np.linspace(-0.6, 0.6, 241)


@pytest.mark.parametrize("method, bound", [("ellipse", 1.0 + 1e-9), ("mf-weighting", 1.06)])
def test_combined_inside_friction_ellipse(method, bound):
    p = P.replace(combined=method)
    k, a = np.meshgrid(KAPPA, ALPHA)
    fz, mu = 3000.0, 0.8
    fx, fy = combined_forces(k, a, fz, mu, p)
    norm = np.hypot(fx / (p.longitudinal.D * mu * fz), fy / (p.lateral.D * mu * fz))
    assert norm.max() <= bound


@pytest.mark.parametrize("method", ["ellipse", "mf-weighting"])
def test_combined_reduces_to_pure_slip(method):
    p = P.replace(combined=method)
    fx, fy = combined_forces(KAPPA, 0.0, 3000.0, 1.0, p)
    np.testing.assert_allclose(fx, magic_formula(KAPPA, 3000.0, 1.0, p.longitudinal), atol=1e-9)
    assert np.all(fy == 0)
    fx, fy = combined_forces(0.0, ALPHA, 3000.0, 1.0, p)
    np.testing.assert_allclose(fy, magic_formula(ALPHA, 3000.0, 1.0, p.lateral), atol=1e-9)
    assert np.all(fx == 0)


@pytest.mark.parametrize("method", ["ellipse", "mf-weighting"])
def test_each_force_shrinks_as_the_other_slip_grows(method):
    p = P.replace(combined=method)
    a = np.linspace(0.0, 0.6, 301)
    for k in (0.02, 0.1, 0.3, -0.5):
        fx, fy = combined_forces(k, a, 3000.0, 1.0, p)
        assert np.all(np.diff(np.abs(fx)) <= 1e-9), k
        assert np.all(np.sign(fy[1:]) == 1)
    k = np.linspace(0.0, 1.0, 301)
    for a0 in (0.01, 0.05, 0.15, -0.3):
        fx, fy = combined_forces(k, a0, 3000.0, 1.0, p)
        assert np.all(np.diff(np.abs(fy)) <= 1e-9), a0


# -- relaxation ----------------------------------------------------------------------------


def test_relaxation_follows_first_order_exponential():
    vx, r, dt = 10.0, 0.3, 1e-4
    omega = 10.5 / r  # kappa_ss = 0.05
    vy = -0.4  # alpha_ss = 0.04
    k, a = np.zeros(1), np.zeros(1)
    n = 1000
    ks, als = np.empty(n), np.empty(n)
    for i in range(n):
        k, a = relax_slip(k, a, omega, r, vx, vy, dt, P)
        ks[i], als[i] = k[0], a[0]
    t = dt * np.arange(1, n + 1)
    for got, ss, sigma in ((ks, 0.05, P.relaxation_length_x), (als, 0.04, P.relaxation_length_y)):
        tau = sigma / vx
        np.testing.assert_allclose(got, ss * (1 - np.exp(-t / tau)), rtol=0, atol=0.01 * ss)
        t63 = t[np.searchsorted(got, ss * (1 - math.exp(-1)))]
        assert abs(t63 - tau) <= 0.02 * tau + dt


@pytest.mark.parametrize("shape", [(4,), (3, 4)])
def test_sign_conventions(shape):
    # driving (omega r > vx) pushes forward, braking backwards; the lateral force opposes vy
    tm = TireModel(P)
    st = tm.initial_state(shape)
    vx = np.broadcast_to([15.0, 15.0, 15.0, -10.0], shape)
    omega = np.broadcast_to([16.0, 14.0, 15.0, -10.0], shape) / 0.3
    vy = np.broadcast_to([0.5, -0.5, 0.0, 0.3], shape)
    for _ in range(500):
        fx, fy = tm.step(st, omega, 0.3, vx, vy, np.full(shape, 3000.0), 1.0, 1e-3)
    assert np.all(fx[..., 0] > 0) and np.all(fx[..., 1] < 0)
    assert np.all(fy[..., 0] < 0) and np.all(fy[..., 1] > 0) and np.all(fy[..., 3] < 0)
    np.testing.assert_allclose(fx[..., 2:], 0.0, atol=1e-9)  # free rolling, also in reverse
    with pytest.raises(
        InputError, match=r"TireModel\.step\.dt must be a finite number > 0 s, got 0\.0"
    ):
        tm.step(st, omega, 0.3, vx, vy, np.full(shape, 3000.0), 1.0, 0.0)


def test_relaxed_slip_reaches_steady_state_definitions():
    tm = TireModel(P)
    st = tm.initial_state((4,))
    vx = np.array([5.0, 15.0, 30.0, -8.0])
    omega = np.array([5.5, 14.0, 30.0, -8.4]) / 0.29
    vy = np.array([0.1, -0.3, 0.0, 0.2])
    for _ in range(3000):
        tm.step(st, omega, 0.29, vx, vy, np.full(4, 3000.0), np.ones(4), 1e-3)
    np.testing.assert_allclose(st.kappa, (omega * 0.29 - vx) / np.abs(vx), rtol=1e-9)
    np.testing.assert_allclose(st.alpha, -vy / np.abs(vx), rtol=1e-9, atol=1e-15)


def test_relaxation_is_stable_for_huge_steps():
    k, a = relax_slip(np.zeros(3), np.zeros(3), 100.0, 0.3, np.array([0, 1, 30.0]), 1.0, 10.0, P)
    assert np.all(np.isfinite(k)) and np.all(np.isfinite(a))
    np.testing.assert_allclose(k[2], (30.0 - 30.0) / 30.0 + 0.0, atol=1e-9)


# -- standstill --------------------------------------------------------------------------


def _held_wheel(p, omega0=0.0, torque=0.0, n=1000, dt=1e-3, fz=3000.0, J=0.9, r=0.29):
    """Wheel on a chassis held at rest, semi-implicit Euler as in MuJoCo."""
    tm = TireModel(p)
    st = tm.initial_state((1,))
    w, z = np.array([omega0]), np.zeros(1)
    fx = np.empty(n)
    for i in range(n):
        f, _ = tm.step(st, w, r, z, z, np.array([fz]), np.ones(1), dt)
        w = w + dt * (torque - r * f) / J
        fx[i] = f[0]
    return fx, w[0]


def _sign_changes(x, tol):
    x = x[np.abs(x) > tol]
    return int(np.sum(np.diff(np.sign(x)) != 0))


def test_wheel_at_rest_settles_without_oscillation():
    fx, w = _held_wheel(P, omega0=2.0)
    assert np.all(np.isfinite(fx))
    peak = np.abs(fx).max()
    assert abs(fx[-1]) < 1e-3 * peak and abs(w) < 1e-3
    assert _sign_changes(fx, 1e-3 * peak) <= 1
    # without the low-speed damping the same wheel rings (the test can tell)
    fx0, _ = _held_wheel(P.replace(low_speed_damping_x=0.0), omega0=2.0)
    assert _sign_changes(fx0, 1e-3 * peak) > 10


def test_wheel_at_rest_holds_a_static_torque():
    # torque below the friction limit: static equilibrium r fx = T, wheel stops
    fx, w = _held_wheel(P, torque=300.0, n=2000)
    np.testing.assert_allclose(fx[-1], 300.0 / 0.29, rtol=1e-6)
    assert abs(w) < 1e-6


def test_chassis_sliding_sideways_at_rest_settles():
    tm = TireModel(P)
    st = tm.initial_state((1,))
    m, dt = 300.0, 1e-3
    vy = np.array([0.2])
    fy = np.empty(3000)
    for i in range(fy.size):
        _, f = tm.step(st, np.zeros(1), 0.29, np.zeros(1), vy, np.array([3000.0]), 1.0, dt)
        vy = vy + dt * f / m
        fy[i] = f[0]
    assert np.all(np.isfinite(fy)) and abs(vy[0]) < 1e-6
    assert _sign_changes(fy, 1e-3 * np.abs(fy).max()) <= 1


def test_exact_standstill_gives_zero_force_and_no_nan():
    tm = TireModel(P)
    for shape in [(4,), (8, 4)]:
        st = tm.initial_state(shape)
        z = np.zeros(shape)
        for _ in range(10):
            fx, fy = tm.step(st, z, 0.29, z, z, z + 3000.0, z + 1.0, 1e-3)
        assert np.all(fx == 0) and np.all(fy == 0) and np.all(st.kappa == 0)


def test_car_quarter_starts_from_rest_and_conserves_momentum():
    # wheel + quarter-car mass driven from rest: m dv = fx dt exactly, no blow-up
    tm = TireModel(P)
    st = tm.initial_state((1,))
    m, J, r, dt = 300.0, 0.9, 0.29, 1e-3
    w, v, impulse = np.zeros(1), np.zeros(1), 0.0
    for _ in range(3000):
        f, _ = tm.step(st, w, r, v, np.zeros(1), np.array([3000.0]), 1.0, dt)
        w = w + dt * (400.0 - r * f) / J
        v = v + dt * f / m
        impulse += f[0] * dt
    np.testing.assert_allclose(m * v[0], impulse, rtol=1e-12)
    # 400 N m on ~310 kg equivalent: v ~ (400 / r) / (m + J / r^2) * 3 s
    np.testing.assert_allclose(v[0], 400.0 / r / (m + J / r**2) * 3.0, rtol=0.02)
    assert 0 < st.kappa[0] < P.longitudinal.peak_slip()


# -- one law, one kernel: scalar reference vs array law vs kernel ------------------------


def _random_inputs(rng, shape, vx_min=-np.inf):
    return (
        rng.normal(50.0, 8.0, shape),  # omega
        rng.uniform(0.28, 0.30, shape),  # radius
        np.maximum(rng.normal(3.0, 6.0, shape), vx_min),  # vx, many below v_low
        rng.normal(0.0, 0.5, shape),  # vy
        rng.uniform(-200.0, 5000.0, shape),  # fz
        rng.uniform(0.1, 1.0, shape),  # mu
    )


@pytest.mark.parametrize("method", ["ellipse", "mf-weighting"])
def test_law_matches_the_scalar_reference(method):
    """TireModel.step (relax_slip + tire_forces on arrays) against a per-wheel ``math``
    loop from the equations; other operation order, so rtol 1e-12 / atol 1e-9 N."""
    p = P.replace(combined=method)
    tm = TireModel(p)
    rng = np.random.default_rng(7)
    for shape in [(4,), (16, 4)]:
        st = tm.initial_state(shape)
        ref = [(0.0, 0.0)] * math.prod(shape)
        for _ in range(50):
            inp = _random_inputs(rng, shape)
            fx, fy = tm.step(st, *inp, 1e-3)
            flat = [x.ravel().tolist() for x in inp]
            out = [tire_step(*ref[i], *(x[i] for x in flat), 1e-3, p) for i in range(len(ref))]
            ref = [(k, a) for k, a, _, _ in out]
            for got, want in (
                (st.kappa, [o[0] for o in out]),
                (st.alpha, [o[1] for o in out]),
            ):
                np.testing.assert_allclose(got.ravel(), want, rtol=1e-12, atol=1e-15)
            np.testing.assert_allclose(fx.ravel(), [o[2] for o in out], rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(fy.ravel(), [o[3] for o in out], rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("vx_min", [-np.inf, 2.5])  # 2.5: no wheel below v_low
def test_elements_do_not_interact(vx_min):
    """A (5, 4) state steps like 20 separate (1,) states (no cross-talk; rtol 1e-12, as
    NumPy may round a vectorised loop differently from a one-element one)."""
    tm = TireModel(P)
    rng = np.random.default_rng(3)
    shape = (5, 4)
    seq = [_random_inputs(rng, shape, vx_min) for _ in range(30)]
    st = tm.initial_state(shape)
    out = [tm.step(st, *inp, 1e-3) for inp in seq]
    for i in range(shape[0]):
        for j in range(shape[1]):
            s1 = tm.initial_state((1,))
            for n, inp in enumerate(seq):
                fx, fy = tm.step(s1, *(float(x[i, j]) for x in inp), 1e-3)
                np.testing.assert_allclose(fx[0], out[n][0][i, j], rtol=1e-12, atol=1e-9)
                np.testing.assert_allclose(fy[0], out[n][1][i, j], rtol=1e-12, atol=1e-9)


def test_scalar_mu_and_radius_broadcast():
    tm = TireModel(P)
    st1, st2 = tm.initial_state((4,)), tm.initial_state((4,))
    om, vx, vy, fz = np.full(4, 40.0), np.linspace(0, 12, 4), np.full(4, 0.1), np.full(4, 3e3)
    f1 = tm.step(st1, om, 0.29, vx, vy, fz, 0.7, 1e-3)
    f2 = tm.step(st2, om, np.full(4, 0.29), vx, vy, fz, np.full(4, 0.7), 1e-3)
    np.testing.assert_array_equal(f1[0], f2[0])
    np.testing.assert_array_equal(f1[1], f2[1])


# -- surfaces, rolling resistance, validation -------------------------------------------------


def test_surfaces_order_peak_force():
    names = ["dry", "wet", "snow", "ice"]
    peaks = [
        np.max(magic_formula(np.linspace(0, 1, 2001), 3000.0, surface(n).mu, P.longitudinal))
        for n in names
    ]
    assert all(a > b for a, b in zip(peaks, peaks[1:]))
    np.testing.assert_allclose([surface(n).mu for n in names], [1.0, 0.7, 0.3, 0.1])
    assert set(names) <= set(SURFACES)


def test_unknown_surface_lists_names():
    with pytest.raises(InputError, match="unknown road surface 'mud'; valid: dry, wet, snow, ice"):
        surface("mud")


def test_rolling_resistance_opposes_rotation():
    m = rolling_resistance_moment(np.array([-50.0, -0.1, 0.0, 50.0]), 3000.0, P)
    full = P.rolling_resistance * 3000.0 * P.rolling_radius
    np.testing.assert_allclose(m, [-full, -full * 0.29, 0.0, full])
    np.testing.assert_allclose(rolling_resistance_moment(10.0, 3000.0, P, radius=0.3), 0.012 * 900)
    assert np.all(rolling_resistance_moment(10.0, -5.0, P) == 0)


@pytest.mark.parametrize(
    "make, message",
    [
        (
            lambda: MagicFormula(B=0.0, C=1.5, D=1.0, E=0.0),
            "MagicFormula.B must be a finite number > 0, got 0.0",
        ),
        (
            lambda: MagicFormula(B=10.0, C=2.5, D=1.0, E=0.0),
            "MagicFormula.C must be a finite number in (0, 2), got 2.5",
        ),
        (
            lambda: MagicFormula(B=10.0, C=1.5, D=-1.0, E=0.0),
            "MagicFormula.D must be a finite number > 0, got -1.0",
        ),
        (
            lambda: MagicFormula(B=10.0, C=1.5, D=1.0, E=1.5),
            "MagicFormula.E must be a finite number <= 1, got 1.5",
        ),
        (
            lambda: TireParams(relaxation_length_x=0.0),
            "TireParams.relaxation_length_x must be a finite number > 0 m, got 0.0",
        ),
        (
            lambda: TireParams(relaxation_length_y=float("nan")),
            "TireParams.relaxation_length_y must be a finite number > 0 m, got nan",
        ),
        (
            lambda: TireParams(v_low=-1.0),
            "TireParams.v_low must be a finite number > 0 m/s, got -1.0",
        ),
        (
            lambda: TireParams(low_speed_damping_x=-0.1),
            "TireParams.low_speed_damping_x must be a finite number >= 0 s/m, got -0.1",
        ),
        (
            lambda: TireParams(rolling_resistance=-0.01),
            "TireParams.rolling_resistance must be a finite number >= 0, got -0.01",
        ),
        (
            lambda: TireParams(combined="circle"),
            "TireParams.combined must be one of ellipse, mf-weighting; got 'circle'",
        ),
        (
            lambda: TireParams(lateral=MagicFormula(B=10.0, C=0.9, D=1.0, E=0.0)),
            "TireParams.lateral.C must be > 1",
        ),
        (
            lambda: CombinedWeights(rcx1=1.5),
            "CombinedWeights.rcx1 must be a finite number in (0, 1], got 1.5",
        ),
        (
            lambda: CombinedWeights(rby2=-2.0),
            "CombinedWeights.rby2 must be a finite number >= 0, got -2.0",
        ),
        (
            lambda: SURFACES["dry"].__class__("x", 0.0),
            "Surface('x').mu must be a finite number > 0, got 0.0",
        ),
    ],
)
def test_bad_parameters_name_the_field_and_value(make, message):
    with pytest.raises(InputError) as exc:
        make()
    assert str(exc.value).startswith(message)


@pytest.mark.parametrize("mf", [P.longitudinal, *CURVES[2:], MagicFormula(8.0, 0.9, 1.0, 0.3)])
def test_slip_for_force_inverts_the_magic_formula(mf):
    """magic_formula(slip_for_force(F)) = F below the peak (rtol 1e-9), on the rising
    branch (|kappa| <= kappa_peak), odd in F; asks above 0.9 of the peak are capped."""
    rng = np.random.default_rng(7)
    fz = rng.uniform(1500.0, 5000.0, 200)
    mu = rng.choice([1.0, 0.7, 0.3, 0.1], 200)
    top = 1.0 if mf.C > 1 else math.sin(0.5 * math.pi * mf.C)  # C <= 1: supremum, no peak
    f = rng.uniform(-0.89, 0.89, 200) * top * mf.D * mu * fz
    kappa = slip_for_force(f, fz, mu, mf)
    np.testing.assert_allclose(magic_formula(kappa, fz, mu, mf), f, rtol=1e-9, atol=1e-9)
    assert np.all(np.sign(kappa) == np.sign(f))
    assert np.all(np.abs(kappa) <= min(mf.peak_slip(), 1.0) + 1e-12)
    np.testing.assert_array_equal(slip_for_force(-f, fz, mu, mf), -kappa)
    capped = slip_for_force(np.array([2.0, -2.0]) * mf.D * fz[:2], fz[:2], 1.0, mf)
    np.testing.assert_allclose(
        magic_formula(capped, fz[:2], 1.0, mf), np.array([0.9, -0.9]) * top * mf.D * fz[:2]
    )
