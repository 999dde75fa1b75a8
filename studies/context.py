"""What a study part needs besides its spec: progress, loaded ground truth, the kernels'
background compile and the presets of the studies it was tuned from.

One :class:`Context` lives through one run of :func:`studies.runner.run`; every part of a
composite study shares it, so a trajectory simulated (or a study tuned) for one part is
reused by the next.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from typing import Any

from models.errors import InputError
from models.trajectory import Trajectory
from smo import warmup
from smo.presets import Preset

from .schema import Source

log = logging.getLogger("studies")


@dataclasses.dataclass
class Context:
    """What a study part needs besides its spec: progress switches and loaded data."""

    quiet: bool = False
    trajectories: dict[Any, Trajectory] = dataclasses.field(default_factory=dict)
    #: the background compile of the numba kernel, if one was started (:func:`run`)
    kernels: warmup.WarmUp | None = None
    #: knee presets of the pareto studies other parts were tuned from, by study digest
    #: (built first by :func:`studies.runner.run`, :func:`tuned_presets` reads them)
    tuned: dict[str, dict[str, Preset]] = dataclasses.field(default_factory=dict)

    def wait_for_kernels(self, timeout: float = 120.0) -> None:
        """Wait (at most ``timeout`` s, once) for the background compile of the numba
        kernel, so that tuning loads every core instead of compiling it. Call before the
        first tuning; a no-op without a warm-up; a failed or late one is only logged."""
        if self.kernels is not None:
            self.kernels.wait(timeout)

    def tuned_presets(self, digest: str, name: str) -> dict[str, Preset]:
        """The knee presets of the pareto study ``name`` (``digest``), built by the runner
        before this part; asking for one it did not build is a bug of the caller."""
        if digest not in self.tuned:
            raise InputError(f"study {name!r} was not built before the part tuned from it")
        return self.tuned[digest]

    def progress(self, iterable: Any = None, **kw: Any) -> Any:
        """A tqdm bar on stderr (disabled with ``-q``)."""
        from tqdm.auto import tqdm  # lazy: startup

        return tqdm(iterable, disable=self.quiet, leave=False, dynamic_ncols=True, **kw)

    def trajectory(self, src: Source) -> Trajectory:
        """The ground truth of a source (simulated and disk-cached, or read from file)."""
        key = (
            src.scenario,
            str(src.trajectory),
            src.dt,
            src.seed,
            src.t_end,
            json.dumps(src.overrides, sort_keys=True, default=str),  # lists: phases, path
        )
        if key in self.trajectories:
            return self.trajectories[key]
        if src.trajectory is not None:
            tr = Trajectory.load(src.trajectory)
        else:
            from models.rollout import simulate  # lazy: mujoco

            assert src.scenario is not None  # a Source has a scenario or a trajectory
            t0 = time.perf_counter()
            log.info(
                "simulating %s (dt %g s%s) ...",
                src.scenario,
                src.dt,
                "".join(f", {k}={v}" for k, v in src.overrides.items()),
            )
            tr = simulate(src.scenario, dt=src.dt, seed=src.seed, **src.overrides)
            log.info(
                "  %s: %.0f s of ground truth in %.1f s",
                src.scenario,
                tr.duration,
                time.perf_counter() - t0,
            )
        if src.t_end is not None:
            n = int((tr.t <= tr.t[0] + src.t_end).sum())
            if n < 2:
                raise InputError(
                    f"t_end = {src.t_end} s leaves fewer than 2 samples of {src.label}"
                )
            tr = tr.slice(0, n)
        self.trajectories[key] = tr
        return tr
