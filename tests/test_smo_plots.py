"""smo.plots: the pixel-column reduction of dense lines and the fixed layout of
``plot_wheels`` (every text inside the figure, none over another or over a panel)."""

import io
import itertools

import matplotlib
import numpy as np
import pytest

from smo.plots import ColumnLine, column_extrema, plot_wheels


def _columns_slow(px, y, lo, hi):
    """Per pixel column (outside ``[lo, hi]``: one column each side) the min and max of
    the finite samples, by a plain loop."""
    out = {}
    for p, v in zip(px, y, strict=True):
        c = min(max(np.floor(p), np.floor(lo) - 1), np.floor(hi) + 1)
        if np.isfinite(v):
            a, b = out.get(c, (np.inf, -np.inf))
            out[c] = (min(a, v), max(b, v))
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_column_extrema_keeps_each_columns_envelope_and_the_ends(seed):
    rng = np.random.default_rng(seed)
    n = 20000
    px = np.sort(rng.uniform(-20.0, 420.0, n))  # some samples left and right of the axes
    y = np.cumsum(rng.normal(size=n)) + 5 * np.sign(np.sin(np.arange(n)))  # chattering
    y[rng.choice(n, 40, replace=False)] = np.nan  # gaps
    y[12000:13600] = np.nan  # a diverged stretch
    keep = column_extrema(px, y, 0.0, 400.0)
    assert keep[0] == 0 and keep[-1] == n - 1
    assert np.all(np.diff(keep) > 0)
    assert keep.size < n / 4  # ~45 samples per column: reduced
    assert _columns_slow(px[keep], y[keep], 0.0, 400.0) == _columns_slow(px, y, 0.0, 400.0)
    # every gap stays a gap: between two kept finite samples of different finite runs
    # lies a kept NaN
    run = np.cumsum(np.isnan(y))
    fin = keep[np.isfinite(y[keep])]
    for a, b in itertools.pairwise(fin):
        if run[a] != run[b]:
            assert np.isnan(y[keep[(keep > a) & (keep < b)]]).any()


def test_column_extrema_of_a_short_or_sparse_line_keeps_everything():
    assert column_extrema(np.arange(3.0), np.ones(3), 0, 10).tolist() == [0, 1, 2]
    px = np.arange(50.0) * 3  # one sample per 3 pixels
    assert column_extrema(px, np.sin(px), 0, 150).tolist() == list(range(50))


def test_a_column_line_draws_the_reduced_samples_and_keeps_the_full_data():
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4, 3), dpi=100)
    ax = fig.add_axes((0.1, 0.1, 0.8, 0.8))
    t = np.linspace(0.0, 1.0, 20001)
    y = np.sin(2 * np.pi * t) + 0.1 * np.sign(np.sin(2e4 * t))
    line = ColumnLine(t, y)
    ax.add_line(line)
    ax.autoscale_view()
    assert ax.get_ylim()[0] < -1.05 and ax.get_ylim()[1] > 1.05  # limits from all data
    fig.savefig(io.BytesIO(), format="png", dpi=100)
    drawn = line.get_xdata()
    assert drawn.size <= 4 * (320 + 3) and drawn[0] == t[0] and drawn[-1] == t[-1]
    assert line.get_ydata().max() == y.max() and line.get_ydata().min() == y.min()


def _boxes(fig):
    """Window extents of the figure's texts and panels after a draw: (name, bbox) pairs."""
    r = fig.canvas.get_renderer()
    texts, panels = [], []
    for t in fig.texts:
        texts.append((f"figure text {t.get_text()!r}", t.get_window_extent(r)))
    for leg in fig.legends:
        texts.append(("legend", leg.get_window_extent(r)))
    for ax in fig.axes:
        panels.append((f"panel {ax.get_label()}", ax.get_window_extent(r)))
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            for tick in axis.get_major_ticks():
                if lo - 1e-9 <= tick.get_loc() <= hi + 1e-9 and tick.label1.get_text():
                    texts.append((f"{ax.get_label()} tick {tick.label1.get_text()}", tick.label1))
            texts.append((f"{ax.get_label()} {axis.axis_name}label", axis.label))
            if axis.offsetText.get_text():
                texts.append((f"{ax.get_label()} offset", axis.offsetText))
        if ax.get_title():
            texts.append((f"{ax.get_label()} title", ax.title))
    texts = [(n, b if hasattr(b, "x0") else b.get_window_extent(r)) for n, b in texts]
    return texts, panels


@pytest.mark.parametrize(
    ("font", "zoom", "n_est", "scale"),
    [(10, 2.0, 1, 1.0), (13, 2.0, 1, 200.0), (13, None, 1, 1.0), (10, 2.0, 4, 1e-4)],
)
def test_plot_wheels_layout_keeps_every_text_inside_and_apart(font, zoom, n_est, scale):
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    t = np.arange(12001) * 1e-3
    truth = scale * (np.sin(t)[:, None] + np.arange(4))
    if scale < 1:
        truth += 57.4  # tiny swings around a large value: an offset text on the y axis
    est = {
        f"estimate {i}": truth + scale * 0.1 * np.sign(np.sin(500 * t))[:, None]
        for i in range(n_est)
    }
    with matplotlib.rc_context({"font.size": font}):
        fig = plot_wheels(t, truth, est, ylabel="Fx [N]", title="a title", zoom=zoom, smooth=10.0)
    fig.set_dpi(110)
    FigureCanvasAgg(fig).draw()
    texts, panels = _boxes(fig)
    frame = fig.bbox
    for name, b in texts + panels:
        assert frame.x0 <= b.x0 and b.x1 <= frame.x1 and frame.y0 <= b.y0 and b.y1 <= frame.y1, name
    for (n1, b1), (n2, b2) in itertools.combinations(texts, 2):
        assert not b1.overlaps(b2), (n1, n2)
    for (n1, b1), (n2, b2) in itertools.product(texts, panels):
        if n2.split()[1] not in n1:  # a panel's own tick labels touch it
            assert not b1.overlaps(b2), (n1, n2)


def test_a_level_widens_the_run_panel_beyond_the_samples_after_the_zoom():
    from models import InputError
    from smo.plots import Level

    t = np.arange(3001) * 1e-3
    y = np.ones((3001, 4))
    fig = plot_wheels(
        t, None, {"g": y}, ylabel="g", title="x", levels=[Level("cap", np.full(4, 9.0), {})]
    )
    lo, hi = next(a for a in fig.axes if a.get_label() == "FL run").get_ylim()
    assert lo < 1.0 and hi > 9.0
    # a NaN: not drawn on that wheel (nor in its y range); the legend entry stays
    fig = plot_wheels(
        t, None, {"g": y}, ylabel="g", title="x", levels=[Level("cap", [9.0, np.nan, 9, 9], {})]
    )
    fr = next(a for a in fig.axes if a.get_label() == "FR run")
    assert len(fr.lines) == 1 and fr.get_ylim()[1] < 9.0
    assert [h.get_label() for h in fig.legends[0].legend_handles] == ["g", "cap"]
    for bad in ([1.0], [1.0, 2.0, np.inf, 3.0]):
        with pytest.raises(InputError, match="level 'cap' must be 4 finite or NaN values"):
            plot_wheels(t, None, {"g": y}, ylabel="g", title="x", levels=[Level("cap", bad, {})])


def test_legend_columns_fit_the_width():
    """The most columns whose legend, drawn, fits the width; one when none does."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    from smo.plots import legend_columns

    assert legend_columns(["a", "b", "c", "d"], 1000.0) == 4
    assert legend_columns(["a", "b", "c", "d"], 1000.0, most=3) == 3
    labels = ["x" * 60, "y" * 60, "z"]  # about 350 pt each at 10 pt

    def drawn_width(ncol):
        fig = Figure(figsize=(20, 2), dpi=72)
        leg = fig.legend([Line2D([], []) for _ in labels], labels, ncol=ncol, fontsize=10)
        FigureCanvasAgg(fig).draw()
        return leg.get_window_extent().width

    for width, want in ((1000.0, 3), (800.0, 2), (300.0, 1)):
        ncol = legend_columns(labels, width, size=10)
        assert ncol == want
        if ncol > 1:
            assert drawn_width(ncol) <= width  # the legend drawn fits
        if ncol < len(labels):
            assert drawn_width(ncol + 1) > 0.95 * width  # one more column would not


def test_a_reference_estimate_is_drawn_dashed_unsmoothed_after_the_estimates():
    """The torque-only estimate on a force plot: one dashed line per panel with its own
    data (no low-passed twin), after the estimates in the legend, their colours kept."""
    from matplotlib.colors import to_hex

    t = np.arange(3001) * 1e-3
    est, ref = np.ones((3001, 4)), np.tile(np.arange(3001.0)[:, None], (1, 4))
    fig = plot_wheels(
        t, 2 * est, {"g": est}, ylabel="F", title="x", smooth=10.0, references={"qs": ref}
    )
    labels = [h.get_label() for h in fig.legends[0].legend_handles]
    assert labels == ["real", "g", "g, 10 Hz low-pass", "qs"]
    run = next(a for a in fig.axes if a.get_label() == "RL run")
    (dashed,) = [ln for ln in run.lines if ln.get_linestyle() == "--"]
    np.testing.assert_array_equal(dashed.get_ydata(), ref[:, 2])
    plain = plot_wheels(t, 2 * est, {"g": est}, ylabel="F", title="x", smooth=10.0)
    colour = [to_hex(ln.get_color()) for ln in run.lines if ln.get_label() == "g"]
    base = next(a for a in plain.axes if a.get_label() == "RL run")
    assert colour == [to_hex(ln.get_color()) for ln in base.lines if ln.get_label() == "g"]
