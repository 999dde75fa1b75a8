r"""Scenario suites: the trajectories a preset is tuned on, and those it is tested on.

A :class:`Suite` is a list of :class:`SuiteCase` -- scenarios x Monte Carlo variants
(docs/sensors.md, "Suites"). One case is everything one observer
run needs besides the gains: the ground truth (a registered scenario with overrides,
a tire, or an external ``.npz`` trajectory), the sensor (an encoder with its own seed),
the torque class (what the ECU knows of the drive and brake torques, :mod:`models.torque`,
seeded alike) and the observer's model of the wheel (radius and inertia as factors of
the plant's, ``smo.observe(..., mismatch=)``). Suites are data: TOML files, the defaults shipped
beside this module (``tuning/suites/train.toml``, ``test.toml``), loaded by name or path
with :func:`tuning.suite_file.load` (the file format and the variant draws are there).

Simulation (:meth:`Suite.trajectories`)
---------------------------------------
Cases with the same ground truth share one simulation. The rest are grouped by what a
``mujoco.batch`` run shares (scenario, tire, duration) and simulated with
:func:`models.simulate_batch`, cached on disk under ``$SMO_TUNE_CACHE/trajectories``
(:mod:`models.cache`): a batch member equals the serial run bit for bit.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from models.encoder import Encoder
from models.errors import InputError
from models.tire import TireParams
from models.torque import DEFAULT_TORQUE, TORQUES, TorqueModel, measured
from models.torque import torque as torque_class
from models.trajectory import Trajectory

if TYPE_CHECKING:
    import pandas as pd


#: the suites shipped in ``tuning/suites/``: tuning's default and its held-out test
DEFAULT_TRAIN = "train"
DEFAULT_TEST = "test"
#: the sensor classes with shipped suites (docs/sensors.md, "Sensor classes"):
#: ``{class: (training suite, test suite)}``; the default class is tuning's default
SENSOR_SUITES: dict[str, tuple[str, str]] = {
    "enc-2048": (DEFAULT_TRAIN, DEFAULT_TEST),
    "abs-48": ("train-abs-48", "test-abs-48"),
}
DEFAULT_SENSOR = "enc-2048"

#: simulation overrides a suite may set (``path`` and ``phases`` are not TOML-shaped)
SIM_KEYS: tuple[str, ...] = (
    "duration",
    "speed",
    "surfaces",
    "mu",
    "mass",
    "initial_height",
    "mu_noise",
    "mu_split",
    "slip_control",
    "surface",
    "radius",
    "drag_area",
    "air_density",
    "rolling_resistance",
    "rolling_resistance_on",
)
#: keys that need no simulation: the sensor and the observer's model
MEASURE_KEYS: tuple[str, ...] = ("encoder", "noise_std", "model_radius", "model_inertia")
KEYS: tuple[str, ...] = SIM_KEYS + ("speed_kmh", "tire_stiffness") + MEASURE_KEYS


@dataclasses.dataclass(frozen=True)
class SuiteCase:
    """One trajectory of a suite: ground truth, sensor and observer model.

    Attributes
    ----------
    label : str -- ``ENTRY#k``, unique in the suite.
    entry : str -- the entry's label.
    variant : int -- ``k``.
    scenario : str or None -- the registered scenario (None for a file).
    file : Path or None -- the external trajectory.
    overrides : dict -- :func:`models.simulate` overrides (``speed_kmh`` resolved).
    tire_stiffness : float -- factor on the Magic Formula ``B``.
    encoder_name : str
    encoder : models.encoder.Encoder -- seeded with :attr:`seed`.
    mismatch : dict -- ``{"radius": k_r, "inertia": k_J}`` for ``smo.observe``.
    seed : int -- the case's seed (encoder, torque class; road texture where
        ``mu_noise > 0``).
    road_seed : int -- the ``seed`` of the simulation.
    dt : float -- simulation step [s].
    torque_name : str -- the torque class (``models.torque.TORQUES``).
    torque : models.torque.TorqueModel -- seeded with :attr:`seed`
        (``smo.observe(torque=)``; :meth:`torques` gives the measured ``(Cm, T)``).
    """

    label: str
    entry: str
    variant: int
    scenario: str | None
    file: Path | None
    overrides: Mapping[str, Any]
    tire_stiffness: float
    encoder_name: str
    encoder: Encoder
    mismatch: Mapping[str, float]
    seed: int
    road_seed: int
    dt: float
    torque_name: str = DEFAULT_TORQUE
    torque: TorqueModel = TORQUES[DEFAULT_TORQUE]

    def torques(self, traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
        """The drive and brake torques ``(Cm, T)``, each ``(N, 4)`` [N m], that every
        estimator of this case is given (``models.torque.measured`` of its class);
        ``traj`` is the case's ground truth."""
        return measured(traj, self.torque)

    def with_torque(self, name: str) -> SuiteCase:
        """The case measured by torque class ``name``, seeded with :attr:`seed`."""
        model = dataclasses.replace(torque_class(name), seed=self.seed)
        return dataclasses.replace(self, torque_name=name, torque=model)

    def tire(self) -> TireParams:
        """The tire: ``TireParams()`` with ``B`` of both curves scaled by
        :attr:`tire_stiffness` (the peak force stays ``D mu fz``)."""

        base = TireParams()
        if self.tire_stiffness == 1.0:
            return base
        k = self.tire_stiffness
        return base.replace(
            longitudinal=dataclasses.replace(base.longitudinal, B=base.longitudinal.B * k),
            lateral=dataclasses.replace(base.lateral, B=base.lateral.B * k),
        )

    def truth_key(self) -> str:
        """What the ground truth is: the cache key of its simulation
        (:attr:`models.case.Case.key`, no simulation run) or ``npz:<sha256>`` of a file."""
        if self.file is not None:
            return f"npz:{_file_sha(self.file)}"
        from models.case import make_case  # lazy: mujoco

        return make_case(
            self.scenario,  # type: ignore[arg-type]  # not None without a file
            dt=self.dt,
            seed=self.road_seed,
            tire=self.tire(),
            overrides=dict(self.overrides),
        ).key

    def to_dict(self) -> dict[str, Any]:
        """JSON-able description (the suite's identity and its table)."""
        return {
            "label": self.label,
            "scenario": self.scenario,
            "file": f"npz:{_file_sha(self.file)}" if self.file is not None else None,
            "overrides": {k: _jsonable(v) for k, v in sorted(self.overrides.items())},
            "tire_stiffness": self.tire_stiffness,
            "encoder": self.encoder.to_meta(),
            "encoder_name": self.encoder_name,
            "mismatch": dict(self.mismatch),
            "road_seed": self.road_seed,
            "dt": self.dt,
            # the default class adds nothing, so the suites' digests stay as they were
            **({"torque": self.torque.to_meta()} if self.torque_name != DEFAULT_TORQUE else {}),
        }


@dataclasses.dataclass(frozen=True)
class Suite:
    """A named list of cases (module docstring); see :func:`load`.

    Attributes
    ----------
    name, description : str
    source : str -- ``"package:NAME"`` or the file's path.
    cases : tuple of SuiteCase
    sensor_class : str or None -- the one sensor class of every case (the file's
        ``sensor``); None for a suite that mixes sensors (see :attr:`sensor`).
    regime : str -- what a study on it trades (:mod:`tuning.regime`): ``"driving"`` or
        ``"slip"`` (ABS / traction control).
    """

    name: str
    description: str
    source: str
    cases: tuple[SuiteCase, ...]
    sensor_class: str | None = None
    regime: str = "driving"

    @property
    def sensor(self) -> str:
        """The suite's sensor class: the file's ``sensor``, else the one encoder all its
        cases share, else ``"mixed"``."""
        if self.sensor_class is not None:
            return self.sensor_class
        names = {c.encoder_name for c in self.cases}
        return names.pop() if len(names) == 1 else "mixed"

    def __len__(self) -> int:
        return len(self.cases)

    def __iter__(self) -> Iterator[SuiteCase]:
        return iter(self.cases)

    @property
    def labels(self) -> list[str]:
        """Case labels in order."""
        return [c.label for c in self.cases]

    def case(self, label: str) -> SuiteCase:
        """The case called ``label``."""
        for c in self.cases:
            if c.label == label:
                return c
        raise InputError(f"suite {self.name!r} has no case {label!r}; valid: {self.labels}")

    def digest(self) -> str:
        """sha256 (16 hex digits) of every case's :meth:`SuiteCase.to_dict`: two suites
        with the same digest run the same observers on the same data."""
        blob = json.dumps([c.to_dict() for c in self.cases], sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def identity(self) -> str:
        """How the suite enters a study's identity: ``suite:NAME:DIGEST``."""
        return f"suite:{self.name}:{self.digest()}"

    @property
    def torque(self) -> str:
        """The torque class of every case (``exact`` by default), else ``"mixed"``."""
        names = {c.torque_name for c in self.cases}
        return names.pop() if len(names) == 1 else "mixed"

    def with_torque(self, name: str) -> Suite:
        """The suite with every case measured by torque class ``name`` (each seeded with
        its case's seed); an unknown name raises ``InputError`` listing the classes."""
        torque_class(name)
        return dataclasses.replace(self, cases=tuple(c.with_torque(name) for c in self.cases))

    def torques(self) -> dict[str, TorqueModel]:
        """``{label: torque class}`` (``smo.observe(torque=)``)."""
        return {c.label: c.torque for c in self.cases}

    def encoders(self) -> dict[str, Encoder]:
        """``{label: encoder}``."""
        return {c.label: c.encoder for c in self.cases}

    def mismatches(self) -> dict[str, dict[str, float]]:
        """``{label: {"radius": k_r, "inertia": k_J}}``."""
        return {c.label: dict(c.mismatch) for c in self.cases}

    def trajectories(
        self, *, cache: bool = True, nthread: int = 0, progress: bool = False
    ) -> dict[str, Trajectory]:
        """Ground truth of every case, ``{label: Trajectory}`` in case order (module
        docstring, "Simulation"); cases with one ground truth share the object."""
        from models.rollout import simulate_batch  # lazy: mujoco

        keys, first, groups = self._batches()
        truth: dict[str, Trajectory] = {}
        for k, c in first.items():
            if c.file is not None:
                truth[k] = Trajectory.load(c.file)
        for (scenario, tire, dt, *_), members in groups.items():
            variants = [{**m.overrides, "seed": m.road_seed} for m in members]
            trajs = simulate_batch(
                scenario,
                variants,
                dt=dt,
                tire=tire,
                cache=cache,
                nthread=nthread,
                progress=progress,
            )
            for m, t in zip(members, trajs):
                truth[keys[m.label]] = t
        return {c.label: truth[keys[c.label]] for c in self.cases}

    def _batches(
        self,
    ) -> tuple[dict[str, str], dict[str, SuiteCase], dict[tuple, list[SuiteCase]]]:
        """``(ground-truth key per label, first case per key, simulated cases grouped by
        what a batch shares)``."""
        keys = {c.label: c.truth_key() for c in self.cases}
        first: dict[str, SuiteCase] = {}
        for c in self.cases:
            first.setdefault(keys[c.label], c)
        groups: dict[tuple, list[SuiteCase]] = {}
        for c in first.values():
            if c.file is None:
                ov = c.overrides
                g = (
                    c.scenario,
                    c.tire(),
                    c.dt,
                    ov.get("duration"),
                    ov.get("rolling_resistance_on"),
                )
                groups.setdefault(g, []).append(c)
        return keys, first, groups

    def uncached(self) -> int:
        """How many ground truths :meth:`trajectories` would still have to simulate
        (not a file and not in the disk cache)."""
        from models.rollout import batch_cases  # lazy: mujoco

        n = 0
        for (scenario, tire, dt, *_), members in self._batches()[2].items():
            variants = [{**m.overrides, "seed": m.road_seed} for m in members]
            cases = batch_cases(scenario, variants, dt=dt, tire=tire)
            n += sum(not Path(c.cache_path).is_file() for c in cases)
        return n

    def to_frame(self) -> pd.DataFrame:
        """One row per case: ``label, entry, variant, scenario, file``, the values of
        :data:`KEYS` that the case sets (NaN / empty where it does not), ``encoder``,
        ``torque`` (only for a class other than ``exact``), ``model_radius``,
        ``model_inertia``, ``seed``."""
        import pandas as pd  # lazy: startup

        rows = []
        for c in self.cases:
            row: dict[str, Any] = {
                "label": c.label,
                "entry": c.entry,
                "variant": c.variant,
                "scenario": c.scenario or "",
                "file": str(c.file) if c.file else "",
            }
            row.update({k: _jsonable(v) for k, v in c.overrides.items()})
            row["tire_stiffness"] = c.tire_stiffness
            row["encoder"] = c.encoder_name
            if self.torque != DEFAULT_TORQUE:  # the default's tables stay as they were
                row["torque"] = c.torque_name
            row["noise_std"] = c.encoder.noise_std
            row["model_radius"] = c.mismatch["radius"]
            row["model_inertia"] = c.mismatch["inertia"]
            row["seed"] = c.seed
            rows.append(row)
        return pd.DataFrame(rows)


def _jsonable(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_jsonable(x) for x in v]
    return v


def _file_sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]
