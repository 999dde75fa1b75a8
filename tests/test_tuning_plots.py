"""tuning.plots: the legends of the Pareto and generalisation figures hide no point, and
a study's long title stays inside the figure."""

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg

from tuning.plots import GAP_PANELS, generalisation_figure, pareto_figure


def _inside(fig, bbox):
    f = fig.bbox
    return f.x0 <= bbox.x0 and bbox.x1 <= f.x1 and f.y0 <= bbox.y0 and bbox.y1 <= f.y1


def test_the_generalisation_legend_is_one_row_below_the_panels():
    rng = np.random.default_rng(0)
    gap = pd.DataFrame({f"{m}_{w}": rng.uniform(1, 80, 6) for m, _ in GAP_PANELS for w in "ab"})
    gap = gap.rename(columns=lambda c: c.replace("_a", "_train").replace("_b", "_test"))
    gap["feasible_test"] = [True, False] * 3
    fig = generalisation_figure(gap, picks={"knee": 1}, nrmse_limit=20.0, title="x " * 60)
    FigureCanvasAgg(fig).draw()
    r = fig.canvas.get_renderer()
    assert not [a for a in fig.axes if a.get_legend() is not None]
    (leg,) = fig.legends
    labels = [t.get_text() for t in leg.get_texts()]
    assert labels == [
        "generalises (3)",
        "breaks a constraint on test (3)",
        "test = train",
        "test = 1.5 x train",
        "limit 20 %",
    ]  # each once, from every panel
    b = leg.get_window_extent(r)
    assert _inside(fig, b) and b.y1 < min(a.get_window_extent(r).y0 for a in fig.axes)


def test_a_long_pareto_title_is_wrapped_inside_the_figure():
    trials = pd.DataFrame(
        {
            "t_settle": [0.2, 0.5, 1.0, 3.0],
            "chattering": [20.0, 8.0, 3.0, 30.0],
            "feasible": [True, True, True, False],
        }
    )
    title = (
        "pareto-enc-2048-fosmo-implicit: 300 trials x 3 seeds, nsga2, suite main-train, "
        "aggregate max, NRMSE <= 20 %, init ls-slope, scheme implicit"
    )
    fig = pareto_figure(trials, title=title)
    FigureCanvasAgg(fig).draw()
    text = fig.get_suptitle()
    assert "\n" in text and " ".join(text.split()) == title
    assert _inside(fig, fig._suptitle.get_window_extent(fig.canvas.get_renderer()))


def test_a_slip_front_is_drawn_on_its_feasible_range_with_the_torque_only_cross():
    """Slip regime: the axes are nrmse_force and fast_rms; a broken trial at 2000 %
    does not stretch the x axis past the feasible points, and the torque-only estimate is
    a labelled cross on it."""
    from tuning.regime import REGIMES

    trials = pd.DataFrame(
        {
            "nrmse_force": [20.0, 30.0, 40.0, 2000.0],
            "fast_rms": [700.0, 620.0, 560.0, 900.0],
            "feasible": [True, True, True, False],
            "preset": ["", "", "", ""],
        }
    )
    ref = pd.DataFrame([{"nrmse_force": 35.0, "fast_rms": 650.0}])
    fig = pareto_figure(trials, regime=REGIMES["slip"], reference=ref)
    ax = fig.axes[0]
    assert ax.get_xlim()[1] < 60.0 and "nrmse_force" in ax.get_xlabel()
    assert "fast part" in ax.get_ylabel()
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(lab.startswith("torque-only estimate") and "35" in lab for lab in labels)
    assert not any("never settled" in lab for lab in labels)
