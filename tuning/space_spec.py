"""The search-space flags as text: ``--ranges`` (:func:`parse_ranges`) and ``--grid``
(:func:`parse_grid`, at most :data:`MAX_SWEEP` settings, refused before any array is
made), parsed into :class:`~tuning.space.SearchSpace` objects and settings frames."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from models.errors import InputError
from models.validate import check_number

from .space import OPTIONAL_PARAMS, SearchSpace

if TYPE_CHECKING:
    import pandas as pd


def parse_ranges(
    observer: str,
    spec: str | None,
    split: str = "shared",
    *,
    scheme: str = "euler",
    form: str = "plain",
) -> SearchSpace:
    """A space from ``"alpha=0.5:50,beta=50:2000"``: override some default ranges.

    Items not mentioned keep :func:`default_params` (of ``scheme`` and ``form``);
    ``name=low:high[:log|lin]`` (log unless ``lin``). An optional gain
    (:data:`OPTIONAL_PARAMS`, e.g. kalman ``q_omega``) named here is searched too: bare
    ``name`` for its default range.
    """
    space = SearchSpace.default(observer, split, scheme=scheme, form=form)
    if not spec:
        return space
    params = {p.name: p for p in space.params}
    extra = {p.name: p for p in OPTIONAL_PARAMS.get(observer, ())}
    for item in _split_items(spec, "--ranges"):
        name, eq, rng = item.partition("=")
        name = name.strip()
        if name in extra and name not in params:
            params[name] = extra[name]
        if name not in params:
            valid = ", ".join([*params, *(n for n in extra if n not in params)])
            raise InputError(f"--ranges: unknown gain {name!r} for {observer}; valid: {valid}")
        if not eq and name in extra:
            continue  # an optional gain at its default range
        fields = rng.split(":")
        if len(fields) not in (2, 3) or (len(fields) == 3 and fields[2] not in ("log", "lin")):
            raise InputError(f"--ranges: {item!r} must be NAME=LOW:HIGH[:log|lin]")
        low, high = (_float(f, "--ranges", item) for f in fields[:2])
        log = len(fields) == 2 or fields[2] == "log"
        params[name] = dataclasses.replace(params[name], low=low, high=high, log=log)
    return SearchSpace(observer, tuple(params.values()), split)


def grid_gains(spec: str) -> list[str]:
    """The gain names a ``--grid`` spec mentions (``alpha_front`` -> ``alpha``), in order:
    so that a sweep can add the optional gains its grid sets (``q_omega=...``)."""
    names = [item.partition("=")[0].strip() for item in _split_items(spec, "--grid")]
    base = [n.rsplit("_", 1)[0] if n.endswith(("_front", "_rear")) else n for n in names]
    return list(dict.fromkeys(base))


def _split_items(spec: str, what: str) -> list[str]:
    items = [s.strip() for s in spec.split(",") if s.strip()]
    if not items:
        raise InputError(f"{what}: empty specification")
    return items


def _float(text: str, what: str, item: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise InputError(f"{what}: {text!r} in {item!r} is not a number") from None


def parse_grid(space: SearchSpace, spec: str) -> pd.DataFrame:
    """A dense grid of settings from a spec such as
    ``alpha=0.5:50:log:64,beta=50:2000:log:64,tau=0.03``.

    Each item is ``NAME=VALUE`` (fixed) or ``NAME=LOW:HIGH:log|lin:COUNT``. ``NAME`` is a
    parameter name of ``space`` (``alpha_front``) or, with the front-rear split, a gain
    name (``alpha``) that sets both axles. Every parameter must be given.

    Returns
    -------
    DataFrame, shape ``(prod(COUNT), P)`` -- the Cartesian product, first name slowest.
    """
    import pandas as pd  # lazy: startup

    axes: dict[str, np.ndarray] = {}
    size = 1  # settings so far, checked before the next axis is made
    for item in _split_items(spec, "--grid"):
        name, eq, rng = item.partition("=")
        name = name.strip()
        if not eq:
            raise InputError(f"--grid: {item!r} must be NAME=VALUE or NAME=LOW:HIGH:log|lin:COUNT")
        targets = (
            [name]
            if name in space.names
            else [n for n in space.names if space.param(n).name == name]
            if name in {p.name for p in space.params}
            else []
        )
        if not targets:
            raise InputError(
                f"--grid: unknown gain {name!r} for {space.observer}/{space.split}; "
                f"valid: {', '.join(space.names)}"
            )
        fields = rng.split(":")
        if len(fields) == 1:
            values = np.array([_float(fields[0], "--grid", item)])
        elif len(fields) == 4 and fields[2] in ("log", "lin"):
            low, high = (_float(f, "--grid", item) for f in fields[:2])
            count = _count(fields[3], item)
            if fields[2] == "log":
                if low <= 0 or high <= 0:
                    raise InputError(f"--grid: log range in {item!r} needs LOW, HIGH > 0")
                values = np.geomspace(low, high, count)
            else:
                values = np.linspace(low, high, count)
        else:
            raise InputError(f"--grid: {item!r} must be NAME=VALUE or NAME=LOW:HIGH:log|lin:COUNT")
        size *= values.size ** len(targets)  # a gain of both axes is two axes
        if size > MAX_SWEEP:
            raise InputError(
                f"--grid: {size} settings up to {item!r} exceed the limit of {MAX_SWEEP} "
                "(the product of the COUNTs)"
            )
        for v in values[~(np.isfinite(values) & (values > 0))][:1]:
            check_number("", f"--grid {name}", float(v), lo=0, lo_open=True)
        for t in targets:
            if t in axes:
                raise InputError(f"--grid: {t} given twice")
            axes[t] = values
    missing = [n for n in space.names if n not in axes]
    if missing:
        raise InputError(
            f"--grid: missing {', '.join(missing)}; every gain of "
            f"{space.observer}/{space.split} needs a value: {', '.join(space.names)}"
        )
    mesh = np.meshgrid(*(axes[n] for n in space.names), indexing="ij")
    return pd.DataFrame({n: m.reshape(-1) for n, m in zip(space.names, mesh)})


#: Largest sweep (grid size or ``--random N``).
MAX_SWEEP = 100_000


def _count(text: str, item: str) -> int:
    """A grid COUNT in ``[1, MAX_SWEEP]``, checked before any array is made."""
    ok = text.strip().isdigit() and len(text.strip()) <= 12
    count = int(text) if ok else 0
    if not 1 <= count <= MAX_SWEEP:
        raise InputError(
            f"--grid: COUNT in {item!r} must be an integer in [1, {MAX_SWEEP}] (a sweep holds "
            f"at most {MAX_SWEEP} settings), got {text[:20]!r}"
        )
    return count
