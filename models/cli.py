"""``smo-tune simulate``: ground-truth trajectories (registered into ``smo-tune``).

Examples::

    smo-tune simulate --list
    smo-tune simulate --ranges
    smo-tune simulate --scenario chicane-60 --out runs/c60.npz --plot runs/c60.png
    smo-tune simulate --scenario brake --set mass=1400 --set surface=wet --out b.npz
    smo-tune simulate --scenario chicane-60 --set rolling_resistance_on=body --out rr.npz
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any

from . import scenarios
from .arguments import out_path
from .errors import InputError, SimulationError
from .limits import RANGES, check_seed, parse_json

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add ``simulate`` to the ``smo-tune`` parser."""
    p = sub.add_parser(
        "simulate",
        parents=[common],
        help="simulate a driving scenario -> ground-truth trajectory (.npz, cached)",
        description=(
            "Simulate the MuJoCo car with Magic Formula tires through a scenario and write "
            "the ground-truth trajectory (wheel angles, speeds, forces, torques) as .npz. "
            "Results are cached under $SMO_TUNE_CACHE (default .cache/smo-tune)."
        ),
    )
    p.add_argument("--scenario", metavar="NAME", help="scenario name (see --list)")
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.add_argument(
        "--ranges",
        action="store_true",
        help="list every --set key (what it takes, an example) and the range of every "
        "number with the reason of its bounds, and exit",
    )
    p.add_argument(
        "--dt",
        type=float,
        default=1e-3,
        help="time step [s], in (0, 0.005] (default 0.001); duration/dt + 1 samples at "
        "most 1e7 (about 700 bytes each)",
    )
    p.add_argument("--seed", type=int, default=0, help="road-texture seed in [0, 2^32) (default 0)")
    p.add_argument("--out", type=out_path, metavar="PATH.npz", help="trajectory file to write")
    p.add_argument("--plot", metavar="PATH.png", help="also write a plot of the trajectory")
    p.add_argument(
        "--set",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help="override a scenario/car parameter (SI units), e.g. mass=1400 [kg], mu=0.7, "
        "speed=20 [m/s], surface=wet, duration=5 [s], rolling_resistance_on=body (rolling "
        "resistance on the chassis instead of the wheels' spin joints); VALUE "
        "is JSON or a word; every key, its range and the reason: --ranges (repeatable)",
    )
    p.add_argument("--no-cache", action="store_true", help="neither read nor write the cache")
    p.set_defaults(func=_simulate)


def _parse_set(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise InputError(f"--set expects KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = parse_json(value, f"--set {key.strip()}")
        except json.JSONDecodeError:
            out[key.strip()] = value  # a bare word, e.g. surface=wet
    return out


def ranges_text() -> str:
    """The ``--ranges`` listing: every override, then every other bounded number."""
    from .case import OVERRIDES, override_table  # lazy: mujoco

    lines = ["--set KEY=VALUE (models.simulate(**overrides)); VALUE is JSON or a word:"]
    for key, what, example, why in override_table():
        lines.append(f"  {key:<22} {what}   e.g. --set {key}={example}")
        if why:
            lines.append(f"  {'':<22}   {why}")
    lines.append("other inputs (--dt, the speed phases, paths and wheel encoders):")
    for key, r in RANGES.items():
        if key not in OVERRIDES:
            lines += [f"  {key:<22} {r.text()}", f"  {'':<22}   {r.why}"]
    return "\n".join(lines)


def _simulate(args: argparse.Namespace) -> int:

    if args.ranges:
        print(ranges_text())
        return 0
    if args.list:
        names = scenarios.list_scenarios()
        width = max(map(len, names))
        for name in names:
            print(f"{name:<{width}}  {scenarios.scenario(name).description}")
        return 0
    if not args.scenario:
        raise InputError(
            f"--scenario is required (or --list); valid: {', '.join(scenarios.list_scenarios())}"
        )
    if not args.out:
        raise InputError("--out PATH.npz is required")
    out = args.out
    if out.suffix != ".npz":
        raise InputError(f"--out must end in .npz, got {str(args.out)!r}")
    if args.plot and Path(args.plot).suffix.lower() != ".png":
        raise InputError(f"--plot must end in .png, got {args.plot!r}")
    check_seed("--seed", args.seed)
    overrides = _parse_set(args.set)

    from .rollout import simulate  # lazy: mujoco

    try:
        traj = simulate(
            args.scenario,
            dt=args.dt,
            seed=args.seed,
            cache=not args.no_cache,
            progress=not args.quiet,
            **overrides,
        )
    except SimulationError as exc:
        print(f"smo-tune simulate: simulation failed: {exc}", file=sys.stderr)
        return 1
    traj.save(out)
    msg = (
        f"{args.scenario}: {traj.n} samples over {traj.duration:g} s, "
        f"v {traj.vx.min() * 3.6:.1f}-{traj.vx.max() * 3.6:.1f} km/h -> {out}"
    )
    if args.plot:
        from .plots import plot_trajectory  # lazy: matplotlib

        plot_trajectory(traj, args.plot)
        msg += f", {args.plot}"
    if not args.quiet:
        print(msg)
    return 0
