"""smo.gain_plot: the adapted gain's figure draws the recorded gain (the line data,
not a picture), its bounds, the fixed-gain need, and keeps its texts apart."""

import itertools

import numpy as np
import pytest
from test_smo_plots import _boxes  # the texts and panels of a drawn wheel figure

#: explicit ceilings (and the mu that went with the FOSMO one) for the packaged presets,
#: whose own ceilings come from physics: fixed numbers for the figure's levels
CEILINGS = {
    "adaptive-sosmo-enc2048": {"alpha_max": 200.0},
    "adaptive-fosmo-enc2048": {"lambda1_max": 10.0, "mu": 0.02},
}


def _adaptive_run(name):
    """A force step on every wheel (0 -> 2000 / 800 N at 0.5 s), the packaged adaptive
    preset ``name`` with an explicit ceiling (:data:`CEILINGS`): its gains and the
    recorded adapted gain ``(N, 4)``."""
    import smo
    import smo.presets as P
    from models.synthetic import synthetic

    tr = synthetic("step", duration=2.0, fx=np.array([2000.0, 2000.0, 800.0, 800.0]), t_step=0.5)
    gains = P.load(name).gains_for(tr).replace(**CEILINGS[name])
    res = smo.observe(tr, gains, record=[0], init="truth")
    return tr, gains, res.history["gain"][:, 0]


def _panel(fig, label):
    return next(a for a in fig.axes if a.get_label() == label)


def test_plot_gain_draws_the_recorded_gain_its_bounds_and_the_fixed_gain_need():
    from smo import conditions
    from smo.gain_plot import CEILING_SPAN, plot_gain
    from smo.plots import ColumnLine

    tr, gains, gain = _adaptive_run("adaptive-sosmo-enc2048")
    assert np.ptp(gain[:, 0]) > 50  # the gain moved: rose after the step
    phi = conditions.bounds(tr).phi_max  # r |Fx| / J: 644, 644, 258, 258 rad/s^2
    fig = plot_gain(tr.t, gain, gains, label="p", title="p on step", zoom=0.4, phi_max=phi)
    k = int(np.searchsorted(tr.t, 0.4, side="right"))
    # the need: the alpha whose beta = 2 eps alpha + lam + 4 eps^2 reaches max|Phi|
    need = (phi - 50.0 - 4 * 3.0**2) / (2 * 3.0)
    for j, w in enumerate(("FL", "FR", "RL", "RR")):
        run, zoom = _panel(fig, f"{w} run"), _panel(fig, f"{w} zoom")
        (line,) = [ln for ln in run.lines if isinstance(ln, ColumnLine)]
        np.testing.assert_array_equal(line.get_xdata(), tr.t)  # the full data, before a draw
        np.testing.assert_array_equal(line.get_ydata(), gain[:, j])
        (zl,) = [ln for ln in zoom.lines if isinstance(ln, ColumnLine)]
        np.testing.assert_array_equal(zl.get_ydata(), gain[:k, j])
        # the ceiling alpha_max = 200 on the front panels (the gain reaches 134 there),
        # left off the rear ones: 200 > CEILING_SPAN x 47, the highest drawn there
        levels = [5.0, 200.0] if j < 2 else [5.0]
        for ax in (run, zoom):
            dashed = sorted(ln.get_ydata()[0] for ln in ax.lines if ln.get_linestyle() == "--")
            assert dashed == levels  # alpha_min (, alpha_max)
            (dotted,) = [ln.get_ydata()[0] for ln in ax.lines if ln.get_linestyle() == ":"]
            assert dotted == pytest.approx(need[j])
            lo, hi = ax.get_ylim()
            assert lo < 5.0 and hi > max(levels)  # every level inside the panel, off its edge
        assert (200.0 > CEILING_SPAN * gain[:, j].max()) == (j >= 2)
    assert run.get_ylabel() == "α [rad$^{1/2}$/s]"
    labels = [h.get_label() for h in fig.legends[0].legend_handles]
    assert labels == [
        "p: adapted α",
        "bounds alpha_min = 5, alpha_max = 200 (above the RL, RR panels)",
        "fixed-gain need: least α with β(α) ≥ max|ω̇ − f̂| = 644, 644, 258, 258 rad/s² "
        "(condition (24), from the truth)",
    ]
    assert "|e| ≥ μ = 0.006136 rad" in fig.texts[0].get_text()


def test_plot_gain_of_the_adaptive_fosmo_and_what_it_refuses(tmp_path):
    from models import InputError
    from smo.gain_plot import plot_gain
    from smo.gains import SOSMOGains
    from smo.plots import ColumnLine

    tr, gains, gain = _adaptive_run("adaptive-fosmo-enc2048")
    fig = plot_gain(tr.t, gain, gains, label="f", title="f on step", zoom=None)
    run = _panel(fig, "RL run")
    (line,) = [ln for ln in run.lines if isinstance(ln, ColumnLine)]
    np.testing.assert_array_equal(line.get_ydata(), gain[:, 2])
    assert sorted(ln.get_ydata()[0] for ln in run.lines if ln.get_linestyle() == "--") == [1, 10]
    assert not [ln for ln in run.lines if ln.get_linestyle() == ":"]  # no need drawn
    assert run.get_ylabel() == "λ1 [rad/s]"
    assert "bounds lambda1_min = 1, lambda1_max = 10" in [
        h.get_label() for h in fig.legends[0].legend_handles
    ]
    with pytest.raises(InputError, match=r"gain must have shape \(N, 4\), got \(2001, 3\)"):
        plot_gain(tr.t, gain[:, :3], gains, label="f", title="x")
    with pytest.raises(InputError, match="sosmo-adaptive only"):
        plot_gain(tr.t, gain, gains, label="f", title="x", phi_max=np.ones(4))
    with pytest.raises(InputError, match="adaptive observer's gains, got SOSMOGains"):
        plot_gain(tr.t, gain, SOSMOGains(alpha=1.0, beta=2.0, tau=0.1), label="f", title="x")
    path = plot_gain(tr.t, gain, gains, label="f", title="x", path=tmp_path / "g.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["g.png"]  # written atomically


def test_the_gain_figure_keeps_every_text_inside_and_apart():
    """The gain figure's long legend row (the fixed-gain need names four values) fits."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from smo import conditions
    from smo.gain_plot import plot_gain

    tr, gains, gain = _adaptive_run("adaptive-sosmo-enc2048")
    phi = conditions.bounds(tr).phi_max * np.array([1.0, 1.1, 1.2, 1.3])  # four values
    fig = plot_gain(tr.t, gain, gains, label="adaptive-sosmo-enc2048", title="t", phi_max=phi)
    fig.set_dpi(110)
    FigureCanvasAgg(fig).draw()
    texts, panels = _boxes(fig)
    frame = fig.bbox
    for name, b in texts + panels:
        assert frame.x0 <= b.x0 and b.x1 <= frame.x1 and frame.y0 <= b.y0 and b.y1 <= frame.y1, name
    for (n1, b1), (n2, b2) in itertools.combinations(texts, 2):
        assert not b1.overlaps(b2), (n1, n2)
