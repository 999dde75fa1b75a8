"""Study figures: built from frames as plain Figure objects, no pyplot state, no backend."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pandas as pd

from studies import plots


def _managed(fig) -> bool:
    return getattr(fig.canvas, "manager", None) is not None


def test_figures_are_plain_figures_outside_pyplot():
    t = np.linspace(0, 2, 201)
    states = {
        "a": pd.DataFrame(
            {"t": t, "vx": 16.7 + 0 * t, "steer": 0.01 * np.sin(t), "x": t, "y": 0 * t}
        ),
        "b": pd.DataFrame({"t": t, "vx": 22.2 + 0.1 * t}),  # no steering or path recorded
    }
    fig = plots.vehicle_states(states, title="x")
    a_steer, a_ax, a_v, a_xy = fig.axes
    assert len(a_steer.lines) == 1 and len(a_v.lines) == 2 and len(a_xy.lines) == 1
    # ax not recorded: the derivative of vx (0 and 0.1 m/s^2)
    np.testing.assert_allclose(a_ax.lines[1].get_ydata(), 0.1, rtol=1e-9)
    summ = pd.DataFrame(
        {"c": ["x", "x", "y", "y"], "p": ["a", "b", "a", "b"], "v": [1.0, 2, 3, np.nan]}
    )
    figs = [
        fig,
        plots.heatmap(
            np.array([1.0, 2.0]),
            np.array([10.0, 20.0]),
            np.array([[1.0, np.nan], [2.0, 3.0]]),
            xlabel="x",
            ylabel="y",
            zlabel="z",
            marks={"p": (1.5, 15.0)},
            log_z=True,
        ),
        plots.bars(summ, group="c", hue="p", value="v", ylabel="v [s]", missing=[("y", "b")]),
        plots.spreads(summ, group="c", hue="p", value="v", ylabel="v [s]"),
    ]
    for f in figs:
        assert not _managed(f)
    assert "matplotlib.pyplot" not in sys.modules or not any(_managed(f) for f in figs)


def test_wheels_from_frame_draws_truth_and_estimate():
    t = np.arange(100) * 1e-3
    cols = {"t": t}
    for j, w in enumerate(("FL", "FR", "RL", "RR")):
        cols[f"fx_{w}"] = np.full(100, 10.0 * j)
        cols[f"fx_hat_{w}"] = np.full(100, 10.0 * j + 1)
    fig = plots.wheels_from_frame(
        pd.DataFrame(cols), "fx", "est", ylabel="Fx [N]", title="x", zoom=None
    )
    ax = fig.axes[2]  # RL
    truth, est = ax.lines
    np.testing.assert_array_equal(truth.get_ydata(), 20.0)
    np.testing.assert_array_equal(est.get_ydata(), 21.0)
    assert [h.get_label() for h in fig.legends[0].legend_handles] == ["real", "est"]


def test_importing_the_plot_modules_forces_no_backend():
    code = (
        "import matplotlib, smo.plots, studies.plots, studies.report\n"
        "print(matplotlib.get_backend())"
    )
    env = {**os.environ, "MPLBACKEND": "svg"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
    )
    assert out.stdout.strip() == "svg"


def test_a_diverged_knee_stays_off_the_fronts_chart():
    """A knee whose test figure is tuning's BIG stand-in (diverged) is not drawn: one
    point at 1e6 N would squash every front into the bottom of a log axis."""
    import pandas as pd

    from studies import plots

    fr = pd.DataFrame({"t_settle": [0.2, 0.3], "chattering": [9.0, 2.0]})
    knees = {"test": {"kalman": (0.25, 5.0, True), "fosmo": (6.0, 1.0e6, False)}}
    fig = plots.fronts({"test": {"kalman": fr, "fosmo": fr.iloc[0:0]}}, knees=knees)
    ax = fig.axes[0]
    assert ax.get_ylim()[1] < 100.0
    stars = [ln for ln in ax.lines if ln.get_marker() == "*"]
    assert len(stars) == 2 and all(ln.get_ydata()[0] == 5.0 for ln in stars)  # kalman's


def test_the_fronts_legends_sit_below_the_panels_and_hide_no_point():
    """Each panel's legend is outside every axes (it covered front points near 1-2 s /
    15-30 N of the training panel), inside the figure, and the panels keep one height."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fr = pd.DataFrame({"t_settle": [0.2, 0.8, 1.5], "chattering": [20.0, 15.0, 9.0]})
    train = {est: fr for est in plots.ESTIMATOR_STYLE}  # every estimator: a long legend
    test = {"kalman": fr, "fosmo": fr.iloc[0:0]}
    notes = {"sosmo": "no feasible gain set"}
    fig = plots.fronts({"train": train, "test": test}, notes=notes, title="t")
    FigureCanvasAgg(fig).draw()
    r = fig.canvas.get_renderer()
    panels = [a for a in fig.axes if a.axison]
    legends = [a.get_legend() for a in fig.axes if not a.axison]  # the legend holders
    assert len(panels) == len(legends) == 2 and not [a for a in panels if a.get_legend()]
    boxes = [a.get_window_extent(r) for a in panels]
    for leg in legends:
        b = leg.get_window_extent(r)
        assert not any(b.overlaps(a) for a in boxes)
        assert fig.bbox.x0 <= b.x0 and b.x1 <= fig.bbox.x1 and fig.bbox.y0 <= b.y0
        assert b.y1 < min(a.y0 for a in boxes)  # below the panels
    assert boxes[0].y0 == boxes[1].y0 and boxes[0].height == boxes[1].height
    labels = [t.get_text() for t in legends[0].get_texts()]
    assert "SOSMO (no feasible gain set), 3 points" in labels
    assert len(labels) == len(plots.ESTIMATOR_STYLE)


def test_the_heatmap_legend_sits_below_the_map():
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    z = np.ones((3, 3))
    z[2, 0] = np.nan  # a hatched cell in the upper left corner, where the legend was
    fig = plots.heatmap(
        np.array([1.0, 2.0, 4.0]),
        np.array([10.0, 20.0, 40.0]),
        z,
        xlabel="x",
        ylabel="y",
        zlabel="z",
        marks={"paper-sosmo-60": (1.0, 40.0)},
    )
    FigureCanvasAgg(fig).draw()
    r = fig.canvas.get_renderer()
    ax = fig.axes[0]
    (leg,) = fig.legends
    assert ax.get_legend() is None
    assert [t.get_text() for t in leg.get_texts()] == ["paper-sosmo-60", "not converged / diverged"]
    b = leg.get_window_extent(r)
    assert b.y0 >= fig.bbox.y0 and b.y1 < ax.get_window_extent(r).y0
