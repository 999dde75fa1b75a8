"""Subcommands of this part (registered into ``smo-tune`` by ``tuning.cli``).

``smo-tune presets list`` / ``presets show NAME``: the registry of gain presets.
``smo-tune observe --trajectory T.npz --preset NAME [--preset ...] [--scheme S] --out DIR``:
run presets on a trajectory (each under its own scheme, or all under ``--scheme``), print
their metrics, write ``metrics.csv`` and the paper-style plots (and an adaptive
observer's gain, ``<preset>-gain.png``). matplotlib is imported only when plotting.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from models.arguments import check_folder, out_path
from models.encoder import encoder as get_encoder
from models.errors import InputError
from models.fileio import write_text
from models.torque import DEFAULT_TORQUE, TORQUES
from models.torque import measured as measured_torques
from models.torque import torque as get_torque
from models.trajectory import WHEELS, Trajectory
from models.validate import check_choice, check_number

from . import ceilings, conditions, design, kalman, presets, quasi_static, registry
from .gain_check import check_gains
from .gains import (
    AdaptiveSOSMOGains,
    FOSMOGains,
    KalmanGains,
    SOSMOGains,
)
from .metric_options import MetricOptions, check_run
from .observe import INITS, observe
from .runs import load_presets, preset_scheme, run_presets

log = logging.getLogger("smo-tune")

#: columns of the printed metrics table (all of ``Result.metrics`` goes to the CSV)
TABLE_COLUMNS = (
    "preset",
    "wheel",
    "t_settle",
    "t_conv",
    "t_recover_max",
    "chattering",
    "rmse_force",
    "nrmse_force",
    "rmse_omega",
    "settled",
    "diverged",
)


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add ``presets`` and ``observe`` to the ``smo-tune`` parser."""
    _register_presets(sub, common)
    _register_observe(sub, common)


def _register_presets(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser(
        "presets",
        help="list or show observer gain presets",
        description=(
            "Observer gain presets: the paper's Tables 1-2, Levant's rule, and any preset "
            "file written by tuning (same TOML format)."
        ),
    )
    psub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    pl = psub.add_parser(
        "list",
        parents=[common],
        help="table of the packaged presets",
        description="Name, observer, gains and source of every packaged preset.",
    )
    pl.set_defaults(func=cmd_presets_list)
    ps = psub.add_parser(
        "show",
        parents=[common],
        help="print a preset's TOML and its resolved gains",
        description=(
            "Print a preset file and the per-wheel gains it resolves to. lambda3 of a "
            "zeta-preset depends on the wheels' U = -r/J: give --trajectory for a car's "
            "wheels (default: the project car, r = 0.29 m, J = 0.9 kg m^2); with "
            "--trajectory the paper's convergence conditions are checked too (in the "
            "preset's form: on the residual F - F_qs for a feedforward preset). A tuned "
            "preset also gets them against its training suite's largest perturbation."
        ),
    )
    ps.add_argument("preset", metavar="NAME_OR_PATH", help="a packaged name or a .toml path")
    ps.add_argument("--trajectory", metavar="PATH.npz", help="resolve and check on this car")
    ps.set_defaults(func=cmd_presets_show)


def _register_observe(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    o = sub.add_parser(
        "observe",
        parents=[common],
        help="run observer presets on a trajectory: metrics table, CSV and plots",
        description=(
            "Run one or more presets on a trajectory, each under its own scheme or all under "
            "--scheme (presets of one observer, initial state and scheme share one batched "
            "run), print per-wheel "
            "metrics, write DIR/metrics.csv "
            "and, per preset, DIR/<preset>-omega.png and DIR/<preset>-fx.png (real vs "
            "estimated, as the paper's Figs. 6-13); an adaptive preset (sosmo-adaptive, "
            "fosmo-adaptive) also DIR/<preset>-gain.png, its adapted gain per wheel within "
            "its bounds."
        ),
    )
    o.add_argument("--trajectory", required=True, metavar="PATH.npz", help="ground truth")
    o.add_argument(
        "--preset",
        required=True,
        action="append",
        metavar="NAME_OR_PATH",
        help="preset name or .toml file (repeat for several)",
    )
    o.add_argument(
        "--encoder",
        metavar="NAME",
        help="wheel encoder model applied to the angles (models.encoder.ENCODERS, e.g. "
        "abs-48, abs-48-ideal, enc-2048); default: the true angle",
    )
    o.add_argument(
        "--torque",
        metavar="CLASS",
        default=DEFAULT_TORQUE,
        help="torque class: what the observers know of the drive and brake torques "
        f"(models.torque.TORQUES: {', '.join(TORQUES)}; default {DEFAULT_TORQUE}, the "
        "true torques; a class's errors are drawn with seed 0)",
    )
    o.add_argument(
        "--init",
        metavar="NAME",
        help="initial state for every preset (smo.INITS: paper, finite-difference, "
        "ls-slope, truth; ls-slope is the start for comparing observers); default: each "
        "preset's own",
    )
    o.add_argument(
        "--scheme",
        metavar="|".join(registry.SCHEMES),
        help=f"discretisation for every preset (smo.registry; {registry.kinds_help()}); "
        "default: each preset's own (paper-*-implicit are implicit)",
    )
    o.add_argument(
        "--form",
        metavar="|".join(registry.FORMS),
        help=f"the observers' form for every preset ({registry.forms_help()}); default: each "
        'preset\'s own (plain unless it says form = "feedforward")',
    )
    o.add_argument(
        "--zoom",
        type=float,
        default=2.0,
        metavar="S",
        help="length of the zoom panel on the start [s] (0: none; default 2)",
    )
    o.add_argument("--no-plots", action="store_true", help="metrics only")
    o.add_argument("--out", required=True, type=out_path, metavar="DIR", help="output folder")
    o.set_defaults(func=cmd_observe)


# -- presets ---------------------------------------------------------------------------
def cmd_presets_list(args: argparse.Namespace) -> int:
    """``smo-tune presets list``."""
    rows = []
    for name in presets.names():
        p = presets.load(name)
        rule = f" (rule {p.rule})" if p.rule else ""
        rows.append((p.name, p.observer + rule, p.summary(), p.init, p.scheme, p.form, p.source))
    _print_table(("name", "observer", "gains", "init", "scheme", "form", "source"), rows)
    return 0


def cmd_presets_show(args: argparse.Namespace) -> int:
    """``smo-tune presets show NAME_OR_PATH [--trajectory T]``."""
    text, _path, _label = presets.read_text(args.preset)
    preset = presets.load(args.preset)
    traj = Trajectory.load(args.trajectory) if args.trajectory else None
    print(text.rstrip("\n"))
    if registry.is_direct(preset.observer):  # a closed form: nothing to resolve
        print(f"\n# {registry.DIRECT[preset.observer].label}: no gains to resolve")
        return 0
    if traj is not None:
        U = -traj.radius / traj.inertia
        where = f"the wheels of {args.trajectory}"
    else:
        car = presets.REFERENCE_CAR
        U = np.full(4, -car["radius"] / car["inertia"])
        where = f"the project car (r = {car['radius']} m, J = {car['inertia']} kg m^2)"
    gains = preset.gains_for(U=U)
    ceiling_note = None
    name = ceilings.CEILING_FIELDS.get(gains.kind)
    if name is not None and getattr(gains, name) is None:  # from physics (smo.ceilings)
        if traj is not None:
            bound = ceilings.perturbation_bound(traj)
        else:
            bound = ceilings.plain_bound(None, -U, 1.0)  # the shipped car; r/J = -U
        gains = gains.replace(**{name: ceilings.ceiling(gains, bound)})
        ceiling_note = (
            f"# {name} from physics (smo.ceilings, plain form): perturbation bound "
            f"mu_max Fz_max r/J = {', '.join(f'{v:.4g}' for v in bound)} rad/s^2 "
            f"(FL, FR, RL, RR) x margin {ceilings.MARGIN:g}"
        )
    print()
    print(
        f"# resolved gains, {preset.observer.upper()}, init {preset.init!r}, "
        f"scheme {preset.scheme!r}, form {preset.form!r}, for {where}:"
    )
    if ceiling_note:
        print(ceiling_note)
    full = gains.broadcast()
    rows = [(f, *(f"{v:.6g}" for v in arr[0])) for f, arr in full.items()]
    if isinstance(gains, FOSMOGains):
        zeta = conditions.damping_ratio(full["lambda1"], full["lambda2"], full["lambda3"], U)[0]
        rows.append(("zeta (force loop)", *(f"{v:.4g}" for v in zeta)))
        rows.append(("paper rule U*lambda1", *(f"{v:.4g}" for v in U * full["lambda1"][0])))
    if isinstance(gains, KalmanGains):
        dt = traj.dt if traj is not None else 1e-3
        p = kalman.prescale(gains, U, dt, 1)
        for i, lab in enumerate(("l1 [-]", "l2 [1/s]", "l3 [N/rad]")):
            rows.append((f"{lab} (dt {dt:g} s)", *(f"{v:.4g}" for v in p.L[i, :, 0])))
    _print_table(("gain", *WHEELS), rows, prefix="# ")
    for line in _suite_condition_lines(preset, gains):
        print(f"# {line}")
    if traj is not None and isinstance(gains, AdaptiveSOSMOGains):
        b = conditions.bounds(traj, x2_hat0=preset.init, form=preset.form)
        print()
        lo, hi = gains.beta_at(gains.alpha_min), gains.beta_at(gains.alpha_max)
        print(
            f"# the adapted beta spans {float(np.min(lo)):.4g} .. {float(np.max(hi)):.4g} "
            "rad/s^2; this run's max|Phi| = "
            f"{float(np.max(b.phi_max)):.4g} rad/s^2 (condition (24) at alpha_max: "
            f"{'holds' if np.all(hi > b.phi_max) else 'fails'})"
        )
    if traj is not None and isinstance(gains, FOSMOGains | SOSMOGains):  # the paper's (13)-(28)
        b = conditions.bounds(traj, x2_hat0=preset.init, form=preset.form)
        if isinstance(gains, FOSMOGains):
            check = conditions.check_fosmo(gains, b)
        else:
            check = conditions.check_sosmo(gains, b)
        print()
        on = " on the residual F - F_qs" if preset.form == "feedforward" else ""
        print(f"# convergence conditions (smo.conditions) on this trajectory{on}:")
        crow = [
            (
                r.condition,
                r.wheel,
                r.text,
                f"{r.lhs:.4g}",
                f"{r.rhs:.4g}",
                "yes" if r.holds else "NO",
            )
            for r in check.itertuples()
        ]
        _print_table(("eq.", "wheel", "condition", "lhs", "rhs", "holds"), crow, prefix="# ")
        print()
        for line in _condition_lines(preset, gains, b, traj):
            print(f"# {line}")
    return 0


def _condition_lines(
    preset: presets.Preset, gains: Any, b: conditions.Bounds, traj: Trajectory
) -> list[str]:
    """SOSMO: condition (24) on this trajectory, with the force beta covers; FOSMO:
    condition (13) along a run of the preset from its own start (``smo.observe``)."""
    if isinstance(gains, FOSMOGains):
        res = observe(
            traj, gains, init=preset.init, scheme=preset.scheme, form=preset.form, record=[0]
        )
        l1 = gains.broadcast(1)["lambda1"][0]
        run = conditions.check_13_along_run(l1, res.history["omega_hat"][:, 0], traj)
        out = [f"condition (13) lambda1 > |x2_tilde(t)| along a run from init {preset.init!r}:"]
        for r in run.itertuples():
            when = (
                f"; fails first at {r.t_first_violation:.4g} s, last at {r.t_last_violation:.4g} s"
                if r.t_first_violation == r.t_first_violation  # not NaN
                else ""
            )
            out.append(
                f"  {r.wheel}: held on {100 * r.share_held:.4g} % of samples, max|x2_tilde| "
                f"{r.rhs:.4g} rad/s vs lambda1 {r.lhs:.4g}{when}"
            )
        return out
    m = conditions.beta_margin(gains, b)
    k = int(m["phi_max"].to_numpy().argmax())
    return [
        f"condition (24) beta > max|Phi| on this trajectory: beta = {m['beta'].iloc[k]:.4g} "
        f"rad/s^2 vs max|Phi| = {m['phi_max'].iloc[k]:.4g} rad/s^2 ({m['wheel'].iloc[k]}), "
        f"holds on {int(m['holds'].sum())}/4 wheels",
        f"  beta covers |Fx| <= beta/|U| = {m['fx_covered_N'].min():.4g} N; this run's "
        f"max|Fx| = {m['fx_max_N'].max():.4g} N",
    ]


def _suite_condition_lines(preset: presets.Preset, gains: Any) -> list[str]:
    """The gains against the training suite's largest perturbation ``L`` (a tuned
    preset's notes): SOSMO's (24) ``beta > L`` and (28) with ``Phi+ = L``, Levant's rule
    for ``L`` (``alpha = 1.5 sqrt(L)``, ``beta = 1.1 L``); FOSMO's ``lambda2 > L`` (the
    velocity injection dominates the perturbation); the adaptive SOSMO's ``beta`` span.
    In the feedforward form ``L`` is ``max|omega_dot|``, the residual's."""
    notes = preset.notes
    if conditions.NOTE_PHI not in notes:
        return []
    L, wdot = float(notes[conditions.NOTE_PHI]), float(notes.get(conditions.NOTE_OMEGA_DOT, np.nan))
    what = "|omega_dot| (residual)" if preset.form == "feedforward" else "|Phi| = r|Fx|/J"
    out = [
        f"against the training suite ({preset.form} form): max {what} = {L:.4g} rad/s^2"
        + (f"; max|omega_dot| = {wdot:.4g} rad/s^2" if preset.form == "plain" else "")
    ]

    def verdict(ok: Any) -> str:
        return "holds" if bool(np.all(ok)) else "fails"

    if isinstance(gains, SOSMOGains):
        full = gains.broadcast(1)
        a, b = full["alpha"][0], full["beta"][0]
        a28 = conditions.alpha_min(b, L)
        out.append(f"  (24) beta {float(b.min()):.4g} > {L:.4g}: {verdict(b > L)}")
        out.append(
            f"  (28) alpha {float(a.min()):.4g} > {float(a28.max()):.4g}: {verdict(a > a28)}"
        )
    elif isinstance(gains, AdaptiveSOSMOGains):
        hi = gains.beta_at(gains.alpha_max)
        out.append(
            f"  (24) at alpha_max: beta {float(np.min(hi)):.4g} > {L:.4g}: {verdict(hi > L)}"
        )
    elif isinstance(gains, FOSMOGains):
        l2 = gains.broadcast(1)["lambda2"][0]
        out.append(f"  lambda2 {float(l2.min()):.4g} > {L:.4g}: {verdict(l2 > L)}")
    lev = design.levant(L)
    line = f"  Levant's rule for L = {L:.4g}: alpha = {lev.alpha.item():.4g}, beta = "
    line += f"{lev.beta.item():.4g}"
    if preset.form == "plain" and np.isfinite(wdot) and wdot > 0:
        ff = design.levant(wdot)
        line += (
            f"; in the feedforward form (L = max|omega_dot|): alpha = {ff.alpha.item():.4g}, "
            f"beta = {ff.beta.item():.4g}"
        )
    out.append(line)
    return out


# -- observe ---------------------------------------------------------------------------
def _check_out_dir(out: Path) -> Path:
    path = check_folder(out)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".write-test-"):
            pass
    except OSError as exc:
        raise InputError(
            f"--out {str(out)!r} is not a writable directory ({exc.strerror})"
        ) from None
    return path


def cmd_observe(args: argparse.Namespace) -> int:
    """``smo-tune observe``."""
    # every input is checked before the output folder is created or anything runs
    enc = get_encoder(args.encoder) if args.encoder is not None else None  # "" is no name
    torque = get_torque(args.torque)
    if args.init is not None:
        check_choice("", "--init", args.init, tuple(INITS))
    check_number("", "--zoom", args.zoom, lo=0.0, unit="s")
    loaded = load_presets(args.preset)
    if args.form is not None:
        check_choice("", "--form", args.form, registry.FORMS)
    for preset in loaded:  # refused before anything is created
        preset_scheme(preset, args.scheme)
    traj = Trajectory.load(args.trajectory)
    dt = check_run(traj.t, MetricOptions())  # a run the metrics cannot score
    U = -traj.radius / traj.inertia
    for preset in loaded:  # gains that overflow, a Kalman q/r with no gain: refused here
        if registry.is_direct(preset.observer):  # a closed-form estimate: no gains
            continue
        check_gains(preset.gains_for(traj), preset_scheme(preset, args.scheme), dt, U)
    made = [d for d in (Path(args.out), *Path(args.out).parents) if not d.exists()]
    out = _check_out_dir(args.out)
    for preset in loaded:  # a preset tuned for another sensor class runs, and says so
        note = preset.sensor_note(args.encoder or "ideal")
        if note is not None:
            log.warning("%s", note)
        note = preset.torque_note(args.torque)
        if note is not None:
            log.warning("%s", note)
        note = preset.form_note(args.form)
        if note is not None:
            log.warning("%s", note)
        # the trajectory's regime: slip control active somewhere (its meta says where)
        note = preset.regime_note("slip" if traj.meta.get("slip_control") else "driving")
        if note is not None:
            log.warning("%s", note)
    try:
        metrics, hist = run_presets(
            traj,
            loaded,
            encoder=enc,
            torque=torque,
            init=args.init,
            scheme=args.scheme,
            form=args.form,
            record=True,
        )
    except InputError:  # e.g. Kalman gains with no steady state: leave no folder behind
        for d in made:
            with contextlib.suppress(OSError):
                d.rmdir()  # only when empty
        raise
    metrics = metrics.drop(columns=["setting"])

    table = metrics[list(TABLE_COLUMNS)]
    print(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    written = [write_text(out / "metrics.csv", metrics.to_csv(index=False))]
    if not args.no_plots:
        from .plots import plot_result  # lazy: matplotlib

        scen = traj.meta.get("scenario")
        scen = scen.get("name") if isinstance(scen, dict) else scen
        scen = scen if isinstance(scen, str) and scen else Path(args.trajectory).stem
        sensor = f", encoder {args.encoder}" if args.encoder else ""
        sensor += f", scheme {args.scheme}" if args.scheme else ""
        sensor += f", form {args.form}" if args.form else ""
        sensor += f", torque {args.torque}" if args.torque != DEFAULT_TORQUE else ""
        by_name = {p.name: p for p in loaded}
        qs_hat = quasi_static.quasi_static(traj, torques=measured_torques(traj, torque))
        qs = {f"{quasi_static.LABEL} (Cm − T)/r": qs_hat}
        for name, h in hist.items():
            written += plot_result(
                traj.t,
                traj.omega,
                traj.fx,
                {} if np.isnan(h["omega_hat"]).all() else {name: h["omega_hat"]},
                {name: h["fx_hat"]},
                title=f"{name} on {scen}{sensor}",
                out_dir=out,
                stem=name,
                zoom=args.zoom or None,
                fx_reference=qs,
            )
            if "gain" in h:  # an adaptive observer: its adapted gain, per wheel
                written.append(
                    _plot_gain(
                        traj,
                        by_name[name],
                        h["gain"],
                        title=f"{name} on {scen}{sensor}",
                        path=out / f"{name}-gain.png",
                        zoom=args.zoom or None,
                    )
                )
    for p in written:
        log.info("wrote %s", p)
    return 0


def _plot_gain(
    traj: Trajectory,
    preset: presets.Preset,
    gain: np.ndarray,
    *,
    title: str,
    path: Path,
    zoom: float | None,
) -> Path:
    """``<preset>-gain.png`` (:func:`smo.gain_plot.plot_gain`): the adapted gain and its
    bounds; for SOSMO also the alpha whose beta reaches this run's max|Phi| (condition
    (24) on the truth: ``observe`` runs the plant's own r and J, a matched model)."""
    from .gain_plot import plot_gain  # lazy: matplotlib

    gains = ceilings.with_ceiling(preset.gains_for(traj), traj)  # the ceiling the run used
    phi = conditions.bounds(traj).phi_max if isinstance(gains, AdaptiveSOSMOGains) else None
    fig = plot_gain(
        traj.t, gain, gains, label=preset.name, title=title, path=path, zoom=zoom, phi_max=phi
    )
    assert isinstance(fig, Path)
    return fig


# -- helpers ---------------------------------------------------------------------------
def _print_table(header: tuple[str, ...], rows: list[tuple[Any, ...]], prefix: str = "") -> None:
    cells = [tuple(str(c) for c in header)] + [tuple(str(c) for c in r) for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    out = sys.stdout
    for k, r in enumerate(cells):
        line = "  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip()
        out.write(prefix + line + "\n")
        if k == 0:
            out.write(prefix + "  ".join("-" * w for w in widths) + "\n")
