"""The trajectory plot: a PNG written atomically, without pyplot or a forced backend."""

import subprocess
import sys

import pytest

from models.errors import InputError
from models.plots import plot_trajectory
from models.synthetic import synthetic


def test_writes_a_png_atomically(tmp_path, simulated):
    tr = simulated("brake", duration=0.5)
    out = plot_trajectory(tr, tmp_path / "sub" / "b.png")
    assert out == tmp_path / "sub" / "b.png"
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000
    assert [p.name for p in out.parent.iterdir()] == ["b.png"]  # no temporary file left


def test_a_trajectory_without_the_optional_fields_still_plots(tmp_path, recwarn):
    out = plot_trajectory(synthetic(duration=0.2), tmp_path / "s.png", title="synthetic")
    assert out.stat().st_size > 10_000
    assert not [w for w in recwarn if "legend" in str(w.message)]  # no empty legends


def test_bad_suffix_is_refused_and_nothing_written(tmp_path):
    with pytest.raises(InputError, match=r"plot file must end in \.png, got '.*x\.jpg'"):
        plot_trajectory(synthetic(duration=0.2), tmp_path / "x.jpg")
    assert list(tmp_path.iterdir()) == []


def test_the_users_backend_and_pyplot_are_left_alone(tmp_path):
    """Importing and plotting neither loads pyplot nor switches the chosen backend."""
    code = (
        "import sys, matplotlib\n"
        "matplotlib.use('svg')\n"
        "from models.plots import plot_trajectory\n"
        "from models.synthetic import synthetic\n"
        f"plot_trajectory(synthetic(duration=0.2), {str(tmp_path / 'p.png')!r})\n"
        "print(matplotlib.get_backend(), 'matplotlib.pyplot' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["svg", "False"]
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"
