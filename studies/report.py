"""The report builder: ``report.md`` with the figures inline, the PNGs, every number as CSV.

A report folder looks like::

    OUT/
      report.md          the report a person reads (figures inline, tables, claims)
      study.json         manifest: study name, kind, spec hash, quick, files, run time
      figures/*.png      every figure shown in report.md
      data/*.csv         every number behind the figures and tables
      presets/*.toml     presets a study recommends (``smo.presets.load`` reads them)

The folder is built in a hidden staging folder beside ``OUT`` and swapped in only when the
whole study has succeeded, so a reader never sees a half-written report and a failed run
leaves the previous one intact. :func:`check_output` refuses a folder that holds another
study's report (or anything that is not a report) instead of mixing files into it; the
same study's folder is refreshed as a whole (no stale figure survives a rerun).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import logging
import math
import os
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from models.errors import InputError
from models.fileio import atomic_path, write_text

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

    from .schema import Spec

MANIFEST = "study.json"
log = logging.getLogger("studies")


# ---------------------------------------------------------------------------------------
# the output guard
# ---------------------------------------------------------------------------------------
def read_manifest(out: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The ``study.json`` of a report folder, ``None`` if there is none."""
    p = Path(out) / MANIFEST
    if not p.is_file():
        return None
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"output folder {str(out)!r}: unreadable {MANIFEST}: {exc}") from None
    if not isinstance(data, dict) or "study" not in data:
        raise InputError(f"output folder {str(out)!r}: {MANIFEST} names no study")
    return data


def check_output(out: str | os.PathLike[str], spec: Spec) -> str:
    """Refuse an output folder that is not free for ``spec``'s report.

    Returns ``"new"`` (missing or empty folder) or ``"refresh"`` (holds a report of the
    same study, which will be replaced as a whole).

    Raises
    ------
    InputError
        ``out`` is a file, holds another study's report, or holds files but no report.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {str(out)!r} is a file; give a folder for the report")
    if not out.exists() or not any(out.iterdir()):
        return "new"
    manifest = read_manifest(out)
    if manifest is None:
        raise InputError(
            f"output folder {str(out)!r} is not empty and holds no smo-tune report "
            f"(no {MANIFEST}); give a new or empty folder"
        )
    if manifest["study"] != spec.name:
        raise InputError(
            f"output folder {str(out)!r} holds the report of study {manifest['study']!r}, "
            f"not {spec.name!r}; give another --out or delete that folder"
        )
    return "refresh"


@contextlib.contextmanager
def staged_output(out: str | os.PathLike[str], spec: Spec) -> Iterator[Path]:
    """Yield a staging folder; on success it replaces ``out`` as a whole.

    The guard (:func:`check_output`) runs first, before any work. On an exception the
    staging folder is removed and ``out`` is untouched.
    """
    out = Path(out)
    check_output(out, spec)
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.staging-", dir=out.parent))
    try:
        yield stage
        check_output(out, spec)  # nobody put another study there meanwhile
        old = None
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
            os.replace(out, old / "report")
        os.replace(stage, out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise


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
        import numpy as np

        if isinstance(v, np.bool_):
            return "yes" if bool(v) else "no"
        if isinstance(v, np.integer):
            return str(int(v))
        if isinstance(v, np.floating):
            return fmt(float(v), digits)
    except ImportError:  # pragma: no cover
        pass
    return str(v)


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
    """

    def __init__(self, folder: str | os.PathLike[str], spec: Spec) -> None:
        self.folder = Path(folder)
        self.spec = spec
        self.blocks: list[str] = []
        self.summary: list[str] = []
        self.files: list[str] = []
        self.level = 1
        self.extra: dict[str, Any] = {}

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

    def add_summary(self, line: str) -> None:
        """A line for the summary at the top of the report."""
        self.summary.append(line)

    # files ---------------------------------------------------------------------------
    def _register(self, rel: str) -> Path:
        if rel in self.files:
            raise ValueError(f"report file {rel!r} written twice")
        self.files.append(rel)
        path = self.folder / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        return path

    def csv(self, name: str, df: pd.DataFrame) -> str:
        """Write ``data/NAME.csv`` from ``df``; returns its relative path."""
        rel = f"data/{name}.csv"
        with atomic_path(self._register(rel)) as tmp:
            df.to_csv(tmp, index=False, float_format="%.10g")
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
        rel = f"figures/{name}.png"
        with atomic_path(self._register(rel)) as tmp:
            # figures use constrained layout, so no bbox_inches="tight" (a second draw)
            fig.savefig(tmp, dpi=dpi)
        if getattr(fig.canvas, "manager", None) is not None:  # registered with pyplot
            import matplotlib.pyplot as plt

            plt.close(fig)
        log.info("  wrote %s", rel)
        self.blocks.append(f"![{caption}]({rel})\n\n*{caption}*")
        return rel

    def image(self, rel: str, src: str | os.PathLike[str], *, caption: str) -> str:
        """Copy a PNG made elsewhere (e.g. ``tuning``'s Pareto plot) and show it inline."""
        self.copy(rel, src)
        self.blocks.append(f"![{caption}]({rel})\n\n*{caption}*")
        return rel

    def copy(self, rel: str, src: str | os.PathLike[str]) -> str:
        """Copy a file (e.g. a recommended preset) into the report folder."""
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
