"""The report builder: ``report.md`` with the figures inline, the PNGs, every number as CSV.

A report folder looks like::

    OUT/
      report.md          the report a person reads (figures inline, tables, claims)
      study.json         manifest: study name, kind, spec hash, quick, files, run time
      figures/*.png      every figure shown in report.md
      data/*.csv         every number behind the figures and tables
      presets/*.toml     presets a study recommends (``smo.presets.load`` reads them)

The folder is built in a hidden staging folder beside ``OUT`` and swapped in only when the
whole study has succeeded (:mod:`studies.output`: the guard, the swap, the clean-up of
what a killed run left). Files get the usual ``0666 & ~umask``
(:func:`models.fileio.atomic_path`).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import logging
import math
import os
import re
import shutil
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from models.fileio import atomic_path, write_text

# the output guard, also importable from here (studies.runner, the tests)
from .output import MANIFEST, MARKER, check_output, read_manifest, staged_output  # noqa: F401

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

    from .schema import Spec

log = logging.getLogger("studies")


# ---------------------------------------------------------------------------------------
# Markdown helpers
# ---------------------------------------------------------------------------------------
def fmt(v: Any, digits: int = 3) -> str:
    """A number for a table: ``digits`` significant digits, ``—`` for missing/NaN."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "—"
        if math.isinf(v):
            return "∞" if v > 0 else "−∞"
        if v != 0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
            return f"{v:.{digits - 1}e}"
        return f"{v:.{digits}g}" if abs(v) < 10**digits else f"{v:.0f}"
    try:  # numpy scalars
        if isinstance(v, np.bool_):
            return "yes" if bool(v) else "no"
        if isinstance(v, np.integer):
            return str(int(v))
        if isinstance(v, np.floating):
            return fmt(float(v), digits)
    except ImportError:  # pragma: no cover
        pass
    return str(v)


_CSV_QUOTED = re.compile(r'[,"\r\n]')


def write_csv(df: pd.DataFrame, path: str | os.PathLike[str]) -> None:
    """``df.to_csv(path, index=False, float_format="%.10g")``, the same bytes.

    A frame of float64 columns only (the time series: 12 000 rows) is formatted a row at a
    time with one ``%`` (pandas formats each value through several Python calls, ~3x
    slower); NaN is an empty field, as pandas writes it. Any other frame goes to pandas.
    """
    names = list(df.columns)
    plain = all(isinstance(c, str) and c and not _CSV_QUOTED.search(c) for c in names)
    if not (names and plain and all(str(d) == "float64" for d in df.dtypes)):
        df.to_csv(path, index=False, float_format="%.10g")
        return
    row = ",".join(["%.10g"] * len(names))
    # the fields are numbers, so "nan" is a whole field: NaN, written empty
    body = "".join(row % tuple(r) + "\n" for r in df.to_numpy().tolist()).replace("nan", "")
    Path(path).write_text(",".join(names) + "\n" + body, encoding="utf-8")


def markdown_table(df: pd.DataFrame, columns: Sequence[str] | None = None, digits: int = 3) -> str:
    """A GitHub-Markdown table of ``df`` (selected ``columns``), numbers via :func:`fmt`."""
    cols = list(columns) if columns is not None else list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join(" --- " for _ in cols) + "|"]
    for row in df[cols].itertuples(index=False):
        lines.append("| " + " | ".join(fmt(v, digits).replace("|", "\\|") for v in row) + " |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------
# the report
# ---------------------------------------------------------------------------------------
class Report:
    """Accumulates a report in a (staging) folder: text, tables, figures, files.

    Every table is written as CSV under ``data/`` and every figure as PNG under
    ``figures/`` at once (atomically); :meth:`write` adds ``report.md`` and the manifest.
    :attr:`namespace` prefixes every file name (the runner sets it to ``PART-`` for the
    parts of a composite study that share a kind, so two pareto parts do not collide).
    """

    def __init__(self, folder: str | os.PathLike[str], spec: Spec) -> None:
        self.folder = Path(folder)
        self.spec = spec
        self.blocks: list[str] = []
        self.summary: list[str] = []
        self._leads = 0  # lead lines at the head of summary
        self.files: list[str] = []
        self.level = 1
        self.extra: dict[str, Any] = {}
        self.namespace = ""

    # structure -----------------------------------------------------------------------
    def heading(self, text: str) -> None:
        """A heading one level below the current section."""
        self.blocks.append("#" * min(self.level + 1, 6) + " " + text)

    @contextlib.contextmanager
    def section(self, title: str) -> Iterator[None]:
        """A nested section: headings inside are one level deeper."""
        self.heading(title)
        self.level += 1
        try:
            yield
        finally:
            self.level -= 1

    def text(self, md: str) -> None:
        """A Markdown paragraph (or list) as is."""
        self.blocks.append(md.strip("\n"))

    def add_summary(self, line: str, *, lead: bool = False) -> None:
        """A line for the summary at the top of the report; ``lead``: before every line
        that is not a lead line itself (the finding a reader must see first)."""
        if lead:
            self.summary.insert(self._leads, line)
            self._leads += 1
        else:
            self.summary.append(line)

    # files ---------------------------------------------------------------------------
    def _named(self, rel: str) -> str:
        """``rel`` with :attr:`namespace` before its file name."""
        head, _, name = rel.rpartition("/")
        return f"{head}/{self.namespace}{name}" if head else f"{self.namespace}{name}"

    def _register(self, rel: str) -> Path:
        if rel in self.files:
            raise ValueError(f"report file {rel!r} written twice")
        self.files.append(rel)
        path = self.folder / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        return path

    def csv(self, name: str, df: pd.DataFrame) -> str:
        """Write ``data/NAME.csv`` from ``df`` (:func:`write_csv`); returns its relative path."""
        rel = self._named(f"data/{name}.csv")
        with atomic_path(self._register(rel)) as tmp:
            write_csv(df, tmp)
        return rel

    def table(
        self,
        name: str,
        df: pd.DataFrame,
        *,
        caption: str,
        columns: Sequence[str] | None = None,
        md: pd.DataFrame | None = None,
        digits: int = 3,
    ) -> str:
        """CSV of all of ``df`` plus a Markdown table (``columns`` of ``md`` or ``df``)."""
        rel = self.csv(name, df)
        shown = md if md is not None else df
        self.blocks.append(
            f"{caption} ([{rel}]({rel}))\n\n" + markdown_table(shown, columns, digits)
        )
        return rel

    def figure(self, name: str, fig: Figure, *, caption: str, dpi: int = 110) -> str:
        """Save ``fig`` as ``figures/NAME.png`` and show it inline with its caption.

        A figure made through pyplot is closed afterwards; one built as a plain
        :class:`~matplotlib.figure.Figure` (as :mod:`studies.plots` does) is simply
        dropped.
        """
        rel = self._named(f"figures/{name}.png")
        with atomic_path(self._register(rel)) as tmp:
            # figures are laid out (constrained or fixed), so no bbox_inches="tight" (a second draw)
            fig.savefig(tmp, dpi=dpi)
        if getattr(fig.canvas, "manager", None) is not None:  # registered with pyplot
            import matplotlib.pyplot as plt  # lazy: matplotlib

            plt.close(fig)
        log.info("  wrote %s", rel)
        self.blocks.append(f"![{caption}]({rel})\n\n*{caption}*")
        return rel

    def image(self, rel: str, src: str | os.PathLike[str], *, caption: str) -> str:
        """Copy a PNG made elsewhere (e.g. ``tuning``'s Pareto plot) and show it inline."""
        rel = self.copy(self._named(rel), src)
        self.blocks.append(f"![{caption}]({rel})\n\n*{caption}*")
        return rel

    def copy(self, rel: str, src: str | os.PathLike[str]) -> str:
        """Copy a file (e.g. a recommended preset, named after its study) into the report
        folder, under ``rel`` as given."""
        with atomic_path(self._register(rel)) as tmp:
            shutil.copyfile(src, tmp)
        return rel

    def write_file(self, rel: str, text: str) -> str:
        """Write a text file into the report folder."""
        write_text(self._register(rel), text)
        return rel

    # finish --------------------------------------------------------------------------
    def markdown(self, runtime_s: float | None = None) -> str:
        """The whole ``report.md``."""
        s = self.spec
        head = [f"# {s.title}", ""]
        if s.description:
            head += [s.description.strip(), ""]
        run = f"Study `{s.name}` ({s.kind}"
        run += ", quick budget" if s.quick else ""
        run += f"), spec hash `{s.short_hash()}`"
        if s.path is not None:
            run += f", from `{s.path.name}`"
        if runtime_s is not None:
            run += f", built in {runtime_s:.0f} s"
        head += [run + ". Every number below is in a CSV under `data/`.", ""]
        if self.summary:
            lines = [
                f"  - {line[2:]}" if line.startswith("  ") else f"- {line}" for line in self.summary
            ]
            head += ["## Summary", "", *lines, ""]
        return "\n".join(head) + "\n" + "\n\n".join(self.blocks) + "\n"

    def write(self, runtime_s: float | None = None) -> Path:
        """Write ``report.md`` and ``study.json``; returns the report's path."""
        md = write_text(self.folder / "report.md", self.markdown(runtime_s))
        manifest = {
            "study": self.spec.name,
            "kind": self.spec.kind,
            "title": self.spec.title,
            "spec_hash": self.spec.digest,
            "quick": self.spec.quick,
            "source": str(self.spec.path) if self.spec.path else None,
            "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "runtime_s": runtime_s,
            "files": ["report.md", *self.files],
            **self.extra,
        }
        write_text(self.folder / MANIFEST, json.dumps(manifest, indent=2, default=str) + "\n")
        return md
