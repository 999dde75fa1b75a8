"""A parsed TOML table with typed getters whose errors name the file, the key and what
is expected: ``paper.toml: [claims] nrmse_max must be a finite number > 0, got -1.0``.

:class:`Table` wraps one ``dict`` from :mod:`tomllib`; each getter marks its key as used,
and :meth:`Table.done` refuses any key no getter asked for (so a typo is an error, not a
silent default). Numbers are checked by :func:`models.validate.check_number`, the
project's one wording for a bad number.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from models.errors import InputError
from models.limits import SEED_END
from models.validate import check_number

__all__ = ["REQUIRED", "Table"]

#: default of a getter whose key must be present
REQUIRED: Any = object()


class Table:
    """One TOML table of a study file.

    Parameters
    ----------
    raw : dict
        The table as :mod:`tomllib` parsed it.
    fname : str
        The file's name, the first word of every error.
    section : str
        Dotted name of the table (``"claims"``, ``"cases[0]"``; ``""`` for the root).
    base : Path
        Folder that relative paths in the table are relative to.
    """

    def __init__(self, raw: Any, fname: str, section: str, base: Path) -> None:
        if not isinstance(raw, dict):
            raise InputError(f"{fname}: [{section}] must be a table, got {raw!r}")
        self.raw: dict[str, Any] = raw
        self.fname = fname
        self.section = section
        self.base = base
        self.used: set[str] = set()

    # errors ------------------------------------------------------------------------
    def where(self, key: str) -> str:
        """``"file: [section] key"``, how every error names a key."""
        return f"{self.fname}: [{self.section}] {key}" if self.section else f"{self.fname}: {key}"

    def error(self, key: str, expected: str, got: Any = REQUIRED) -> InputError:
        """``"file: [section] key must be EXPECTED, got VALUE"`` (or ``is missing``)."""
        if got is REQUIRED:
            return InputError(f"{self.where(key)} is missing; it must be {expected}")
        return InputError(f"{self.where(key)} must be {expected}, got {got!r}")

    def allow(self, *keys: str) -> None:
        """Accept ``keys`` without reading them."""
        self.used.update(keys)

    def done(self) -> None:
        """Refuse keys that no getter read."""
        unknown = sorted(set(self.raw) - self.used)
        if unknown:
            valid = ", ".join(sorted(self.used)) or "none"
            raise InputError(f"{self.where(unknown[0])}: unknown key; valid keys here: {valid}")

    # getters -----------------------------------------------------------------------
    def get(self, key: str, *, default: Any = REQUIRED, kind: type | tuple, what: str) -> Any:
        """The value of ``key`` if it is an instance of ``kind`` (``bool`` is no number)."""
        self.used.add(key)
        if key not in self.raw:
            if default is REQUIRED:
                raise self.error(key, what)
            return default
        v = self.raw[key]
        if not isinstance(v, kind) or (isinstance(v, bool) and kind in (int, float, (int, float))):
            raise self.error(key, what, v)
        return v

    def string(self, key: str, *, default: Any = REQUIRED, choices: tuple | None = None) -> Any:
        """A string, optionally one of ``choices``."""
        what = f"one of {', '.join(choices)}" if choices else "a string"
        v = self.get(key, default=default, kind=str, what=what)
        if v is not None and choices and v not in choices:
            raise self.error(key, what, v)
        return v

    def number(
        self,
        key: str,
        *,
        default: Any = REQUIRED,
        gt: float | None = None,
        ge: float | None = None,
        le: float | None = None,
    ) -> Any:
        """A finite number (an integer is accepted) within the bounds, as a float."""
        self.used.add(key)
        if key not in self.raw:
            if default is REQUIRED:
                raise self.error(key, "a number" + _bounds(gt, ge, le))
            return default
        return check_number(
            "",
            self.where(key),
            self.raw[key],
            lo=gt if gt is not None else ge,
            lo_open=gt is not None,
            hi=le,
        )

    def integer(
        self, key: str, *, default: Any = REQUIRED, ge: int | None = None, le: int | None = None
    ) -> Any:
        """An integer ``>= ge`` and ``<= le``."""
        what = "an integer" + _bounds(None, ge, le)
        v = self.get(key, default=default, kind=int, what=what)
        if v is not None and ((ge is not None and v < ge) or (le is not None and v > le)):
            raise self.error(key, what, v)
        return v

    def seed(self, key: str = "seed") -> int:
        """A random seed in ``[0, 2**32)`` (:func:`models.limits.check_seed`), default 0."""
        return self.integer(key, default=0, ge=0, le=SEED_END - 1)

    def boolean(self, key: str, *, default: Any = REQUIRED) -> Any:
        """``true`` or ``false``."""
        return self.get(key, default=default, kind=bool, what="true or false")

    def path(self, key: str, *, default: Any = REQUIRED) -> Path | None:
        """A file path, made relative to :attr:`base` unless absolute."""
        v = self.get(key, default=default, kind=str, what="a file path")
        if v is None:
            return None
        p = Path(v)
        return p if p.is_absolute() else self.base / p

    def npz(self, name: str) -> str:
        """A scenario name as is; a relative ``.npz`` path made relative to the file."""
        if name.endswith(".npz") and not Path(name).is_absolute():
            return str(self.base / name)
        return name

    def strings(
        self, key: str, *, default: Any = REQUIRED, choices: tuple | None = None
    ) -> list[str]:
        """A list of strings, optionally each one of ``choices``."""
        what = "a list of strings" + (f" from {', '.join(choices)}" if choices else "")
        v = self.get(key, default=default, kind=list, what=what)
        if not all(isinstance(s, str) for s in v) or (choices and not all(s in choices for s in v)):
            raise self.error(key, what, v)
        return list(v)

    def numbers(self, key: str, *, default: Any = REQUIRED, ge: float | None = None) -> list[float]:
        """A list of finite numbers, each ``>= ge``."""
        v = self.get(key, default=default, kind=list, what="a list of numbers")
        return [
            float(check_number("", f"{self.where(key)}[{i}]", x, lo=ge))  # type: ignore[arg-type]
            for i, x in enumerate(v)
        ]

    def integers(
        self, key: str, *, length: int, ge: int, le: int | None = None, prod: int | None = None
    ) -> list[int]:
        """A list of ``length`` integers, each ``>= ge`` and ``<= le``, their product at
        most ``prod``."""
        what = f"a list of {length} integers >= {ge}" + (f" and <= {le}" if le else "")
        what += f" whose product is at most {prod}" if prod else ""
        v = self.get(key, kind=list, what=what)
        if len(v) != length or not all(
            isinstance(x, int) and not isinstance(x, bool) and ge <= x <= (le or x) for x in v
        ):
            raise self.error(key, what, v)
        if prod is not None and math.prod(v) > prod:
            raise self.error(key, what, v)
        return list(v)

    def interval(self, key: str, *, positive: bool = True) -> tuple[float, float]:
        """``[low, high]`` with ``low < high`` (and ``0 < low`` if ``positive``)."""
        what = "[low, high] with " + ("0 < low < high" if positive else "low < high")
        v = self.get(key, kind=list, what=what)
        ok = len(v) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
        if not ok or not v[0] < v[1] or (positive and v[0] <= 0):
            raise self.error(key, what, v)
        return float(v[0]), float(v[1])

    # sub-tables --------------------------------------------------------------------
    def sub(self, key: str) -> Table:
        """The table under ``key`` (empty if absent), for its own getters."""
        self.used.add(key)
        return Table(self.raw.get(key, {}), self.fname, self._name(key), self.base)

    def table(self, key: str, *, default: Any = REQUIRED) -> Table:
        """The table ``[key]``; ``default`` (a dict) if absent and not required."""
        self.used.add(key)
        if key not in self.raw:
            if default is REQUIRED:
                raise InputError(f"{self.fname}: [{self._name(key)}] is missing (a table)")
            return Table(default, self.fname, self._name(key), self.base)
        if not isinstance(self.raw[key], dict):
            raise self.error(key, "a table", self.raw[key])
        return Table(self.raw[key], self.fname, self._name(key), self.base)

    def tables(self, key: str) -> list[Table]:
        """The array of tables ``[[key]]`` (empty if absent)."""
        self.used.add(key)
        v = self.raw.get(key, [])
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            raise self.error(key, f"an array of tables ([[{self._name(key)}]])", v)
        return [Table(x, self.fname, f"{self._name(key)}[{i}]", self.base) for i, x in enumerate(v)]

    def _name(self, key: str) -> str:
        return f"{self.section}.{key}" if self.section else key


def _bounds(gt: float | None, ge: float | None, le: float | None) -> str:
    def num(x: float) -> str:  # an integer bound in full (4294967295, not 4.29497e+09)
        return str(x) if isinstance(x, int) else f"{x:g}"

    parts = []
    if gt is not None:
        parts.append(f"> {num(gt)}")
    if ge is not None:
        parts.append(f">= {num(ge)}")
    if le is not None:
        parts.append(f"<= {num(le)}")
    return (" " + " and ".join(parts)) if parts else ""
