"""The documented range of every physical and numerical input of a simulation, and why.

:data:`RANGES` holds one :class:`Range` per input of :func:`models.simulate` (its ``dt``,
the scenario, path, speed-phase and car fields a ``--set`` override reaches) and of
:class:`models.encoder.Encoder`. The dataclasses check their fields against it in
``__post_init__``, so a value outside is one ``InputError`` line before anything runs,
whichever way it came in (a ``--set``, a study file, a Python call), and the line names
the field, the range and the value. ``smo-tune simulate --ranges`` prints the table with
the reason of each bound; the bounds are what the model or the physics supports:

* the car is ``models/car.xml`` (a ~1200 kg passenger car, springs for that mass, tire
  geometry radius 0.2905 m) on a 185/70R14 tire whose Magic Formula set represents ~3 kN
  of load (``models.tire.TireParams``);
* the simulation stops a run whose wheel is off the ground for more than 0.2 s.

Memory: a run holds ``N = round(duration / dt) + 1`` samples, about
:data:`BYTES_PER_SAMPLE` bytes each (the logs of :class:`models.vehicle.VehicleRun`, the
trajectory and its file; measured with ``tracemalloc``). :func:`check_samples` refuses
more than :data:`MAX_SAMPLES` samples per call (a batch: summed over its variants),
naming the estimate, instead of letting the kernel kill the process.

Files and values a user hands in are bounded before they take memory or stack:

* a trajectory ``.npz`` (:meth:`models.Trajectory.load`): each member's ``.npy`` header
  (shape, dtype) is read from the zip before anything is inflated (:func:`check_npz`):
  at most :data:`MAX_SAMPLES` samples and :data:`MAX_ARRAY_BYTES` per array, so a small
  file cannot inflate to gigabytes;
* JSON and TOML text (``--set`` values, study, suite and preset files, a trajectory's
  ``meta``; :func:`parse_json`, :func:`parse_toml`): nested at most :data:`MAX_DEPTH`
  levels, integers 64-bit (TOML's own range), instead of a ``RecursionError`` or
  Python's int-string limit deep inside;
* random seeds (:func:`check_seed`): ``[0, 2**32)``, what NumPy's legacy generators and
  so the Optuna samplers take, for every command alike.
"""

from __future__ import annotations

import json
import math
import sys
import tomllib
import zipfile
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import InputError
from .validate import check_number, show

#: Samples one call may hold (a batch: all its variants together): 10 000 s at 1 kHz.
MAX_SAMPLES = 10_000_000
#: Peak memory of :func:`models.simulate` per sample and run (690 B measured, incl. save).
BYTES_PER_SAMPLE = 700
#: Largest array of a trajectory file [bytes, as float64]: an (N, 4) array of MAX_SAMPLES.
MAX_ARRAY_BYTES = 8 * 4 * MAX_SAMPLES
#: Largest ``meta`` of a trajectory file [bytes] (a simulated run's is a few kB).
MAX_META_BYTES = 1_000_000
#: Deepest nesting of arrays and tables in JSON or TOML input (the inputs need <= 4).
MAX_DEPTH = 32
#: Integers in JSON and TOML input: 64-bit, TOML's own range.
INT_BITS = 64
#: Random seeds: ``[0, SEED_END)``, NumPy's legacy seed range (the Optuna samplers).
SEED_END = 2**32
#: Largest time step [s] (the tire relaxation and the contact need at least 200 Hz).
DT_MAX = 5e-3


@dataclass(frozen=True)
class Range:
    """A closed or open interval for one number, with its unit and the reason of it."""

    lo: float | None
    hi: float | None
    unit: str = ""
    why: str = ""
    lo_open: bool = False
    hi_open: bool = False
    allow_none: bool = False

    def check(self, owner: str, name: str, value: object) -> float | None:
        """:func:`models.validate.check_number` with these bounds."""
        return check_number(
            owner,
            name,
            value,
            lo=self.lo,
            hi=self.hi,
            lo_open=self.lo_open,
            hi_open=self.hi_open,
            unit=self.unit,
            allow_none=self.allow_none,
        )

    def text(self) -> str:
        """``[500, 3000] kg``, ``> 0 s``, ``[0.05, 1.5] or None (JSON null)``."""
        if self.lo is not None and self.hi is not None:
            s = (
                f"{'(' if self.lo_open else '['}{_num(self.lo)}, {_num(self.hi)}"
                f"{')' if self.hi_open else ']'}"
            )
        elif self.lo is not None:
            s = f"{'>' if self.lo_open else '>='} {_num(self.lo)}"
        elif self.hi is not None:
            s = f"{'<' if self.hi_open else '<='} {_num(self.hi)}"
        else:
            s = "finite"
        s += f" {self.unit}" if self.unit else ""
        return s + (" or None (JSON null)" if self.allow_none else "")


_G = 9.81
#: Highest speed [m/s] of a run, its target profile included (252 km/h).
SPEED_MAX = 70.0

RANGES: dict[str, Range] = {
    # simulate
    "dt": Range(
        0.0,
        DT_MAX,
        "s",
        "the contact (solref 0.01 s) and the tire relaxation need >= 200 Hz; smaller "
        f"steps are bounded by the {MAX_SAMPLES:.0e}-sample cap only",
        lo_open=True,
    ),
    # scenario
    "duration": Range(
        0.0,
        None,
        "s",
        f"with dt at most {MAX_SAMPLES:.0e} samples (duration / dt + 1, about "
        f"{BYTES_PER_SAMPLE} bytes each)",
        lo_open=True,
    ),
    "speed": Range(
        0.0,
        SPEED_MAX,
        "m/s",
        "standstill to 252 km/h, the target profile included: the 185/70R14 tire is "
        "rated to 240 km/h at most (V), its Magic Formula set is not meant beyond",
    ),
    "mass": Range(
        500.0,
        3000.0,
        "kg",
        "the chassis absorbs the change at fixed springs and tires (car.xml, ~1200 kg; "
        "tire set at ~3 kN): a light city car to a large SUV, 0.4-2.5 x the tire's load",
    ),
    "mu": Range(
        0.05,
        1.5,
        "",
        "peak road friction: wet ice (0.05) to racing slicks on dry asphalt (1.5; road "
        "tires peak at 1.0-1.2); none: the surfaces",
        allow_none=True,
    ),
    "mu_noise": Range(
        0.0,
        0.5,
        "",
        "relative std of the friction texture; from 0.5 on > 3 % of its cells fall to the "
        "0.05 floor: holes, not a texture",
        hi_open=True,
    ),
    "mu_split": Range(
        0.05,
        1.0,
        "",
        "the right half's friction over the left's on a split-mu road (ice beside dry "
        "asphalt is 0.1); 1: one friction across the road; the mirror case is symmetric",
    ),
    "initial_height": Range(
        0.0,
        0.15,
        "m",
        "a drop from h is sqrt(2 h / g) in the air; a wheel off the ground > 0.2 s (h = "
        "0.196 m) stops the run",
    ),
    "phases.t_start": Range(0.0, None, "s", "from the start of the run"),
    "phases.accel": Range(
        -2.0 * _G,
        2.0 * _G,
        "m/s^2",
        "+-2 g: no road tire transmits more than ~1.5 g; more only saturates the driver",
    ),
    "phases.v_stop": Range(
        0.0, SPEED_MAX, "m/s", "as speed; none: the ramp runs on", allow_none=True
    ),
    "surfaces.x_start": Range(0.0, None, "m", "along the road; the first reaches back to -inf"),
    # paths
    "Chicane.start": Range(0.0, None, "m", "along the road"),
    "Chicane.transition": Range(
        5.0,
        1000.0,
        "m",
        "a lane change shorter than two wheelbases is a step the pure-pursuit steering "
        "cannot follow",
    ),
    "Chicane.hold": Range(0.0, None, "m", "along the road"),
    "Chicane.offset": Range(-20.0, 20.0, "m", "five lane widths either side"),
    "Turn.start": Range(0.0, None, "m", "along the road"),
    "Turn.radius": Range(
        5.0,
        1e4,
        "m",
        "the steering range (+-0.6 rad) on the 2.5 m wheelbase turns no tighter than 3.7 m",
    ),
    "Turn.angle": Range(
        0.0, 1.2, "rad", "the arc's heading change (69 deg: the path is y(x))", lo_open=True
    ),
    # car
    "radius": Range(
        0.2,
        0.4,
        "m",
        "effective rolling radius; the tire geometry touching the road is 0.2905 m: 13-20 "
        "in passenger wheels, +-30 %",
    ),
    "drag_area": Range(
        0.0, 2.0, "m^2", "c_d A: passenger cars 0.5-1.0, vans and large SUVs up to ~1.5"
    ),
    "air_density": Range(
        0.5,
        1.5,
        "kg/m^3",
        "1.225 at sea level and 15 degC; 0.74 at 5000 m altitude, 1.45 at -30 degC",
    ),
    "rolling_resistance": Range(
        0.0,
        0.05,
        "",
        "f_rr: car tires on asphalt 0.007-0.015, ~0.03 on gravel (Gillespie ch. 4); none: "
        "the tire's",
        allow_none=True,
    ),
    # encoder
    "Encoder.counts_per_rev": Range(
        1.0,
        float(2**24),
        "",
        "an integer; the finest optical encoders count 2^20-2^23 per turn; none: no quantisation",
        allow_none=True,
    ),
    "Encoder.noise_std": Range(
        0.0, math.pi, "rad", "beyond half a turn a reading carries no angle"
    ),
    "Encoder.rate": Range(
        0.0,
        1e6,
        "Hz",
        "and at most the trajectory's sample rate 1/dt; none: every sample",
        lo_open=True,
        allow_none=True,
    ),
    "Encoder.timer_rate": Range(
        1e3,
        1e9,
        "Hz",
        "ABS units capture edges with 0.25-10 MHz timers; none: edges counted at the sample",
        allow_none=True,
    ),
    "Encoder.pitch_error": Range(
        0.0, 0.02, "", "of the pitch; tone rings are toleranced at about 1 % (3 sigma)"
    ),
    "Encoder.runout": Range(
        0.0, 0.02, "rad", "e / R; 20 mrad is a ring 1 mm off centre on a 50 mm radius"
    ),
}


def check(owner: str, field: str, value: object, key: str | None = None) -> float | None:
    """Check ``value`` of ``owner.field`` against ``RANGES[key or field]``."""
    return RANGES[key or field].check(owner, field, value)


def samples(duration: float, dt: float) -> int:
    """``N = round(duration / dt) + 1`` samples of a run."""
    return int(round(duration / dt)) + 1


def check_samples(duration: float, dt: float, runs: int = 1) -> int:
    """Refuse a call that would hold more than :data:`MAX_SAMPLES` samples.

    Returns ``N`` of one run.

    Raises
    ------
    InputError
        ``duration 1e+06 s at dt 0.001 s is 1e+09 samples (about 700 GB of memory); at
        most 1e+07 (7 GB): shorten duration or raise dt``.
    """
    n = samples(duration, dt)
    total = n * runs
    if total > MAX_SAMPLES:
        what = f"{runs} runs of " if runs > 1 else ""
        raise InputError(
            f"{what}duration {duration:g} s at dt {dt:g} s is {total:.3g} samples (about "
            f"{_bytes(total * BYTES_PER_SAMPLE)} of memory); at most {MAX_SAMPLES:.0e} "
            f"({_bytes(MAX_SAMPLES * BYTES_PER_SAMPLE)}): shorten duration or raise dt"
        )
    return n


def check_seed(name: str, value: object) -> int:
    """Return ``value`` if it is an integer seed in ``[0, 2**32)``, else one line.

    Raises
    ------
    InputError
        ``--seed must be an integer in [0, 4294967295], got -1``.
    """
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
    if not ok or not 0 <= value < SEED_END:  # type: ignore[operator]
        raise InputError(f"{name} must be an integer in [0, {SEED_END - 1}], got {show(value)}")
    return int(value)  # type: ignore[arg-type, call-overload]


def parse_json(text: str, where: str) -> Any:
    """``json.loads(text)`` within :data:`MAX_DEPTH` levels and 64-bit integers.

    Raises
    ------
    json.JSONDecodeError
        ``text`` is not JSON (callers may take it as a bare word).
    InputError
        Nested too deep or an integer too large: ``--set phases: arrays and tables
        nested more than 32 levels deep; at most 32``.
    """
    try:
        data = json.loads(text)
    except json.JSONDecodeError:
        raise
    except (RecursionError, ValueError) as exc:  # ValueError: Python's int-string limit
        raise _parse_error(where, exc) from None
    check_nesting(data, where)
    return data


def parse_toml(text: str, where: str) -> dict[str, Any]:
    """``tomllib.loads(text)`` within :data:`MAX_DEPTH` levels and 64-bit integers.

    Raises
    ------
    InputError
        Not TOML (``WHERE: not valid TOML: ...``), nested too deep or an integer too large.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{where}: not valid TOML: {exc}") from None
    except (RecursionError, ValueError) as exc:
        raise _parse_error(where, exc) from None
    check_nesting(data, where, top=-1)  # the document's own table is no nesting
    return data


def _parse_error(where: str, exc: BaseException) -> InputError:
    if isinstance(exc, RecursionError):
        return InputError(_TOO_DEEP.format(where=where, n=MAX_DEPTH))
    return InputError(  # Python's int-string conversion limit
        f"{where}: an integer of more than {sys.get_int_max_str_digits()} digits; integers "
        f"are {INT_BITS}-bit [-2^63, 2^63); write a large number as a float (1e30)"
    )


_TOO_DEEP = "{where}: arrays and tables nested more than {n} levels deep; at most {n}"


def check_nesting(data: Any, where: str, top: int = 0) -> None:
    """Refuse ``data`` (parsed JSON or TOML) nested deeper than :data:`MAX_DEPTH` levels
    (``top``: the level of ``data`` itself, minus one) or holding an integer outside the
    64-bit range; walked without recursion."""
    lim = 2 ** (INT_BITS - 1)
    todo = [(data, top)]
    while todo:
        v, depth = todo.pop()
        if isinstance(v, (dict, list)):
            if depth >= MAX_DEPTH:
                raise InputError(_TOO_DEEP.format(where=where, n=MAX_DEPTH))
            todo.extend((x, depth + 1) for x in (v.values() if isinstance(v, dict) else v))
        elif isinstance(v, int) and not isinstance(v, bool) and not -lim <= v < lim:
            raise InputError(
                f"{where}: {show(v)} is outside the {INT_BITS}-bit integer range [-2^63, 2^63); "
                "write a large number as a float (1e30)"
            )


def check_npz(path: str, where: str) -> None:
    """Refuse a ``.npz`` whose arrays would inflate beyond the limits, from the ``.npy``
    headers of its zip members (nothing is inflated).

    Each array holds at most :data:`MAX_SAMPLES` rows and :data:`MAX_ARRAY_BYTES` bytes as
    float64; ``meta`` at most :data:`MAX_META_BYTES`. A member that is not an ``.npy``
    array is left to ``numpy.load`` (the caller's "not a trajectory file" line).

    Raises
    ------
    InputError
        ``'big.npz': array 't' of shape (200000000,) and dtype float64 takes 1.6 GB
        loaded; a trajectory file holds at most 1e+07 samples (320 MB per array, ...)``.
    """
    fmt = np.lib.format
    readers = {(1, 0): fmt.read_array_header_1_0, (2, 0): fmt.read_array_header_2_0}
    try:
        zf = zipfile.ZipFile(path)
    except (OSError, zipfile.BadZipFile):
        return  # not a zip: numpy.load reports it
    with zf:
        for info in zf.infolist():
            name = info.filename.removesuffix(".npy")
            try:
                with zf.open(info) as fh:
                    read = readers.get(fmt.read_magic(fh))
                    if read is None:
                        continue
                    shape, _, dtype = read(fh)
            except Exception:  # a broken member: numpy.load reports it
                continue
            # numbers are loaded as float64: 8 bytes each whatever the file's dtype
            nbytes = math.prod(shape) * (dtype.itemsize if name == "meta" else 8)
            limit = MAX_META_BYTES if name == "meta" else MAX_ARRAY_BYTES
            if nbytes > limit or (shape and shape[0] > MAX_SAMPLES):
                raise InputError(
                    f"{where}: array {name!r} of shape {shape} and dtype {dtype} takes "
                    f"{_bytes(nbytes)} loaded; a trajectory file holds at most "
                    f"{MAX_SAMPLES:.0e} samples ({_bytes(MAX_ARRAY_BYTES)} per array, "
                    f"{_bytes(MAX_META_BYTES)} of meta)"
                )


def _num(x: float) -> str:
    """``16777216`` for an integer below 1e9, else ``%g``."""
    return str(int(x)) if x == int(x) and abs(x) < 1e9 else f"{x:g}"


def _bytes(b: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if b < 1000 or unit == "PB":
            return f"{b:.3g} {unit}"
        b /= 1000
    raise AssertionError  # pragma: no cover


def table() -> list[tuple[str, str, str]]:
    """``(name, range, reason)`` of every entry of :data:`RANGES`, in order."""
    return [(k, r.text(), r.why) for k, r in RANGES.items()]
