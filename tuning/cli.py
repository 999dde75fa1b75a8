"""``smo-tune tune`` and ``smo-tune sweep`` (registered into ``smo-tune`` by ``studies.cli``).

Plain argparse in Optuna's ``cli.py`` pattern: :func:`register` adds the subcommands, one
handler each. Bad flags are refused with one :class:`~models.errors.InputError` line
(``models.validate`` wording) before any work starts.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import smo
from models.arguments import check_count, check_folder, out_path
from models.errors import InputError
from models.limits import check_seed
from models.torque import DEFAULT_TORQUE, TORQUES
from models.trajectory import Trajectory
from models.validate import check_choice, check_number
from smo import registry
from smo.registry import FORMS, SCHEMES, forms_help, schemes_of

from .aggregate import BIG, DEFAULT_AGGREGATE, QUANTILES, check_aggregate
from .counts import (
    MAX_RANDOM,
    MAX_SEEDS,
    MAX_SWEEP_BATCH,
    MAX_TRIALS,
    MAX_TUNE_BATCH,
    replicate_seeds,
)
from .objective import default_init, load_scenarios, parse_scenarios, scenario_names_valid
from .samplers import SAMPLERS, fresh_seed, make_sampler
from .space import (
    OBSERVERS,
    OPTIONAL_PARAMS,
    SPLITS,
    SearchSpace,
)
from .space_check import check_space
from .space_spec import grid_gains, parse_ranges
from .suite import DEFAULT_SENSOR, DEFAULT_TEST, DEFAULT_TRAIN, SENSOR_SUITES, Suite
from .suite_file import load as load_suite
from .suite_file import names as suite_names
from .sweep import grid_settings, random_settings, run_sweep

TUNE_EPILOG = """\
samplers:
  nsga2   NSGA-II, population = --batch (one batch is one generation); the default
  tpe     multi-objective TPE with the constant liar; its cost per trial grows with the
          study: it slows down badly past a few hundred trials (use nsga2 for more)
  gp      Gaussian-process sampler (needs torch); slow per trial, for small budgets
  random  independent log-uniform sampling

storage:
  default DIR/journal.log (Optuna journal file: crash-safe, several workers on one
  machine may share it); ':memory:' keeps nothing; an RDB URL (sqlite:///x.db,
  postgresql://...) lets workers on many machines share one study. The same --storage
  and --study-name continue a study; --trials is the study's total, so rerunning after a
  crash resumes and a larger --trials extends it. Watch it live with
  `optuna-dashboard DIR/journal.log` (pip install optuna-dashboard). A path must be a
  regular file holding an Optuna journal, or new; anything else (another file, a folder,
  a FIFO, a device) is refused untouched. A URL is shown and recorded with its password
  masked (user:***@host). PostgreSQL: a server that does not complete a connection in
  10 s is given up (one error line), each statement is limited to 60 s
  ($SMO_TUNE_STATEMENT_TIMEOUT), the first statement that fails ends the run (one line
  naming the storage, exit 1; rerun to resume), and Ctrl-C or SIGTERM end a run at once,
  even while connecting or waiting on a locked table.

objectives (metrics v3, smo.metrics): t_settle = max over wheels and scenarios of
max(t_conv, t_recover_max), the start-up and the recovery after every force event;
chattering = max over wheels and scenarios of the RMS of the force error above 10 Hz.
constraints: nrmse_force (max) <= --nrmse-limit % of the force scale (default 20, the
measured smo.NRMSE_LIMIT: the zero estimator scores 135-147 %), no divergence, every
lane settled (converged and every event recovered; --allow-unconverged drops this one).
A journal of an older smo-tune (metrics v1 objectives) is refused: use a new
--study-name or --storage.

initial state (--init): every trial, the paper presets and the baseline sweep start
from the same one, for every observer: default ls-slope (the least-squares slope of
the angle over 20 ms; it also works on quantised encoders, where the two-sample
difference is off by one count per sample). A paper preset evaluated under another init
than its own is labelled "NAME (init X)"; --init paper is the paper's x2_hat(0) = 0.
Exported presets record the init.

scheme (--scheme): the discretisation of every trial, euler (default) or implicit
(set-valued sign at e_{k+1}; fosmo, sosmo and sosmo-adaptive). It is part of the study's identity (a
study is never continued under another scheme) and of the exported presets; an
implicit study enqueues paper-*-implicit (the paper's gains under that scheme) and
searches sosmo tau down to 1e-4 s (tau -> 0 is the unfiltered implicit estimate).

kalman (--observer kalman): the steady-state Kalman baseline, searching the force
random-walk intensity q [N^2/s] in [1e1, 1e10] and the angle variance r [rad^2] in
[1e-12, 1e-2] (log-uniform; see tuning.space for the physics of the bounds), optionally
q_omega [rad^2/s^3] with --ranges q_omega; kalman-enc2048 and kalman-ideal are
evaluated first. With q_omega = 0 the filter depends on q/r only.

sosmo-adaptive (--observer sosmo-adaptive): the adaptive-gain super-twisting observer
(smo.sosmo_adaptive; Shtessel, Taleb & Plestan 2012), searching alpha_min, rate, eps,
lam, mu and tau (tuning.space states the ranges' reasons; the ceiling alpha_max comes
from physics for each case's car, smo.ceilings); under --scheme euler or implicit
(smo.sosmo_adaptive_implicit); adaptive-sosmo-enc2048 is evaluated first on enc-2048.
fosmo-adaptive likewise (Plestan et al. 2010; lambda1_min, r21, zeta, rate, mu, the
ceiling lambda1_max from physics; adaptive-fosmo-enc2048 first; Euler only).

suites: without --scenarios the study runs on the training suite of the sensor class
--sensor (enc-2048, the default: train, 24 cases, the paper chicanes, 0.65 g braking,
0.38 g acceleration, a mu step and a drive cycle x 4 variants of mass, friction, tire
stiffness and observer r/J model; abs-48: train-abs-48, the same cases read by the
48-tooth ABS ring) and every front point and exported preset is scored on the class's
held-out test suite (test / test-abs-48: 21 cases); the exported presets record the
class. --suite / --test-suite name a shipped suite or a TOML file
(tuning/suite_file.py), and --test-suite none skips the scoring. The slip-control regime
(ABS stops, a traction-controlled launch: where the wheel's inertia matters) has its own:
--suite train-slip --test-suite test-slip (train-slip-abs-48 / test-slip-abs-48 for the
ring). --aggregate max
(default: the worst wheel of the worst case) or q90/q75/median (a quantile over the
cases) is part of the study.

baselines: the search and a same-budget random sweep each run with --seeds seeds (default
3); hypervolume.json gives the mean and spread; the search "beats" the sweep only when its
mean lies above the sweep's spread. Without --seed a fresh seed is drawn (os.urandom).

outputs in DIR: trials.csv, pareto.csv (training figures), baseline.csv (the first
same-budget random sweep), hypervolume.json, pareto.png, generalisation.csv and .png
(train against test for every front point), presets/<study>-{fastest,smoothest,knee}.toml
with a [validated] table (usable as `smo-tune observe --preset PATH`); a preset whose test
figures break a constraint is flagged "does not generalise".
"""

SWEEP_EPILOG = """\
grid items: NAME=VALUE (fixed) or NAME=LOW:HIGH:log|lin:COUNT, every gain of the space;
  fosmo: lambda1 [rad/s], lambda2 [rad/s^2], zeta [-] (lambda3 from the damping rule)
  sosmo: alpha [rad^0.5/s], beta [rad/s^2], tau [s]
  kalman: q [N^2/s], r [rad^2], optionally q_omega [rad^2/s^3] (else 0)
  with --split front-rear: NAME_front / NAME_rear, or NAME for both axles.
examples: --grid alpha=0.5:50:log:64,beta=50:2000:log:64,tau=0.03
          --observer kalman --grid q=1e3:1e9:log:25,r=7.84e-7
at most 100000 settings; the CSV appears only once the sweep is complete.
"""


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--observer",
        required=True,
        metavar="|".join(OBSERVERS),
        help="observer whose gains are searched, with the schemes it has (smo.registry): "
        f"{registry.kinds_help()}; kalman is the Kalman baseline",
    )
    p.add_argument(
        "--scheme",
        default="euler",
        metavar="|".join(SCHEMES),
        help="discretisation of every setting (default euler; implicit: set-valued sign at "
        "e_{k+1}; the observers that have it: --observer); part of a study's identity",
    )
    p.add_argument(
        "--form",
        default="plain",
        metavar="|".join(FORMS),
        help=f"the observer's form in every setting: {forms_help()}; default plain; part of "
        "a study's identity and of the exported presets",
    )
    p.add_argument(
        "--ranges",
        default=None,
        metavar="SPEC",
        help="override default ranges: NAME=LOW:HIGH[:log|lin],...; an optional gain "
        "(kalman: q_omega) named here is searched too, bare NAME for its default range",
    )
    p.add_argument(
        "--scenarios",
        default=None,
        metavar="A,B",
        help="comma-separated scenario names or .npz trajectory files, measured ideally "
        "and observed with the exact wheel model (default: the training suite)",
    )
    p.add_argument(
        "--sensor",
        default=None,
        metavar="|".join(SENSOR_SUITES),
        help=f"sensor class whose suites to run on (default {DEFAULT_SENSOR}: "
        + ", ".join(f"{k} -> {a} / {b}" for k, (a, b) in SENSOR_SUITES.items())
        + "); a --suite of another class is refused",
    )
    p.add_argument(
        "--torque",
        default=None,
        metavar="|".join(TORQUES),
        help="torque class of every case: what the observers know of the drive and brake "
        "torques, drawn per case from its seed (models.torque; default: the suite's own, "
        f"{DEFAULT_TORQUE} for the shipped ones)",
    )
    p.add_argument(
        "--suite",
        default=None,
        metavar="NAME|FILE",
        help=f"scenario suite to run on: a shipped one ({', '.join(suite_names())}) or a "
        f"suite TOML file (default: the --sensor class's, {DEFAULT_TRAIN}, when "
        "--scenarios is not given)",
    )
    p.add_argument(
        "--aggregate",
        default=DEFAULT_AGGREGATE,
        metavar="|".join(QUANTILES),
        help="aggregate over wheels, scenarios and variants: max (default, the worst case) "
        "or a quantile over the cases of the worst wheel",
    )
    p.add_argument(
        "--split",
        default="shared",
        metavar="shared|front-rear",
        help="one gain set for all wheels (shared, default) or one per axle",
    )
    p.add_argument(
        "--nrmse-limit",
        type=float,
        default=smo.NRMSE_LIMIT,
        metavar="PCT",
        help="constraint: force NRMSE (max over wheels and scenarios, %% of the force "
        f"scale) at most PCT (default {smo.NRMSE_LIMIT:g}, smo.NRMSE_LIMIT)",
    )
    p.add_argument(
        "--allow-unconverged",
        action="store_true",
        help="drop the constraint that every wheel settles (converges and recovers after "
        "every force event) in every scenario",
    )
    p.add_argument(
        "--init",
        default=None,
        metavar="ls-slope|paper|finite-difference|truth",
        help="observer initial state for every setting, paper presets included, every "
        f"observer (default {smo.DEFAULT_COMPARISON_INIT})",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="random seed in [0, 2^32) (default: a fresh one from os.urandom, printed and "
        "recorded, so workers started together search different points)",
    )
    p.add_argument("--out", required=True, type=out_path, metavar="DIR", help="output folder")


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add ``tune`` and ``sweep`` to the ``smo-tune`` parser."""
    p = sub.add_parser(
        "tune",
        parents=[common],
        help="search observer gains with Optuna (Pareto front)",
        description=(
            "Multi-objective Optuna search over an observer's gains: minimise the settling "
            "time t_settle and the chattering (both the max over wheels and scenarios), "
            "subject to force NRMSE <= --nrmse-limit, no divergence and every wheel "
            "settling. Trials are asked and evaluated in "
            "batches (one batched observer run per scenario); the paper presets (for "
            "kalman the kalman-* presets; under --scheme implicit paper-*-implicit) are "
            "evaluated first."
        ),
        epilog=TUNE_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_common(p)
    p.add_argument(
        "--trials",
        required=True,
        type=int,
        metavar="N",
        help=f"the study's total number of completed trials, at most {MAX_TRIALS} (a rerun "
        "resumes / extends)",
    )
    p.add_argument(
        "--batch",
        type=int,
        default=100,
        metavar="K",
        help=f"trials asked and evaluated together, = the NSGA-II population, at most "
        f"{MAX_TUNE_BATCH} (default 100; "
        "use 20-50 for studies of a few hundred trials)",
    )
    p.add_argument(
        "--sampler",
        default="nsga2",
        metavar="nsga2|tpe|gp|random",
        help="Optuna sampler (default nsga2; tpe slows badly past a few hundred trials, see below)",
    )
    p.add_argument(
        "--storage",
        default=None,
        metavar="URL_OR_PATH",
        help="journal file path, ':memory:' or RDB URL (default DIR/journal.log); a "
        "PostgreSQL server gets 10 s to connect and 60 s per statement (see below)",
    )
    p.add_argument(
        "--study-name",
        default=None,
        metavar="S",
        help="study name (default OBSERVER-SCENARIOS[-front-rear][-implicit])",
    )
    p.add_argument(
        "--no-baseline",
        action="store_true",
        help="skip the baselines (no replicate searches, no random sweeps, no hypervolume)",
    )
    p.add_argument(
        "--seeds",
        type=int,
        default=3,
        metavar="N",
        help=f"seeds of the search and of the same-budget random sweep, at most {MAX_SEEDS} "
        "(default 3: the "
        "search is said to beat the sweep only when its mean hypervolume lies outside the "
        "sweep's spread)",
    )
    p.add_argument(
        "--test-suite",
        default=None,
        metavar="NAME|FILE|none",
        help=f"score every front point and exported preset on this suite (default: the "
        f"--sensor class's, {DEFAULT_TEST}; none: skip)",
    )
    p.set_defaults(func=cmd_tune)

    s = sub.add_parser(
        "sweep",
        parents=[common],
        help="evaluate a grid or random set of gains (CSV)",
        description=(
            "Evaluate a dense grid (--grid) or a random set (--random N) of up to 100000 "
            "gain settings in batches, without Optuna, streamed to DIR/sweep.csv: heatmap "
            "data and the baseline a search must beat."
        ),
        epilog=SWEEP_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_common(s)
    g = s.add_mutually_exclusive_group(required=True)
    g.add_argument("--grid", metavar="SPEC", help="grid specification (see below)")
    g.add_argument(
        "--random",
        type=int,
        metavar="N",
        help=f"N log-uniform random settings in the ranges (default or --ranges), at most "
        f"{MAX_RANDOM}",
    )
    s.add_argument(
        "--batch",
        type=int,
        default=1024,
        metavar="K",
        help=f"settings per observer call, at most {MAX_SWEEP_BATCH} (default 1024; bounds memory)",
    )
    s.set_defaults(func=cmd_sweep)


def _check_common(args: argparse.Namespace, max_batch: int) -> str:
    """Check the flags ``tune`` and ``sweep`` share (``--batch`` up to ``max_batch``);
    returns the ``--init`` to use (default ``smo.DEFAULT_COMPARISON_INIT``)."""
    check_choice("", "--observer", args.observer, OBSERVERS)
    check_choice("", "--scheme", args.scheme, SCHEMES)
    valid = schemes_of(args.observer)
    if args.scheme not in valid:
        raise InputError(
            f"--scheme {args.scheme} does not apply to {args.observer}; valid: {', '.join(valid)}"
        )
    check_choice("", "--form", args.form, FORMS)
    check_choice("", "--split", args.split, SPLITS)
    check_number("", "--nrmse-limit", args.nrmse_limit, lo=0, lo_open=True, unit="%")
    check_count("--batch", args.batch, max_batch)
    check_folder(args.out)
    check_aggregate(args.aggregate)
    if args.seed is not None:
        check_seed("--seed", args.seed)
    if args.scenarios is not None and args.suite is not None:
        raise InputError("give --scenarios or --suite, not both")
    if args.sensor is not None:
        check_choice("", "--sensor", args.sensor, tuple(SENSOR_SUITES))
        if args.scenarios is not None:
            raise InputError("--sensor picks suites; give --sensor or --scenarios, not both")
    if args.torque is not None:
        check_choice("", "--torque", args.torque, tuple(TORQUES))
        if args.scenarios is not None:
            raise InputError(
                "--torque measures a suite's cases (each seeded); give --suite or leave "
                "--scenarios out"
            )
    if args.init is None:
        return default_init(args.observer)
    return check_choice("", "--init", args.init, tuple(smo.INITS))


def _space(args: argparse.Namespace, grid: str | None = None) -> SearchSpace:
    """The search space of ``--observer``, ``--split``, ``--scheme`` and ``--ranges``, with
    the optional gains a ``--grid`` sets (kalman ``q_omega``)."""
    spec = args.ranges
    if grid is not None:
        optional = {p.name for p in OPTIONAL_PARAMS.get(args.observer, ())}
        extra = [n for n in grid_gains(grid) if n in optional]
        spec = ",".join(x for x in (args.ranges, *extra) if x) or None
    return parse_ranges(args.observer, spec, args.split, scheme=args.scheme, form=args.form)


def _trajectories(args: argparse.Namespace) -> dict[str, Trajectory]:
    names = parse_scenarios(args.scenarios)
    valid = scenario_names_valid()
    for n in names:
        if n.endswith(".npz"):
            if not Path(n).is_file():
                raise InputError(f"--scenarios: trajectory file {n!r} does not exist")
        elif valid and n not in valid:
            raise InputError(
                f"unknown scenario {n!r}; valid: {', '.join(valid)} or a .npz trajectory file"
            )
    return load_scenarios(names)


def _cases(args: argparse.Namespace) -> tuple[Suite | None, dict[str, Trajectory]]:
    """``(suite or None, {case: Trajectory})``: ``--scenarios``, else ``--suite`` (default
    the training suite), simulated in batches and cached."""
    if args.scenarios is not None:
        return None, _trajectories(args)
    suite = _suite(args, 0)
    assert suite is not None
    return suite, suite.trajectories(progress=not args.quiet)


def _suite(args: argparse.Namespace, which: int) -> Suite | None:
    """The training (``which = 0``) or test suite (1): ``--suite`` / ``--test-suite``,
    else the ``--sensor`` class's; a suite of another class than ``--sensor`` is refused
    (None: ``--test-suite none``)."""
    given = args.suite if which == 0 else getattr(args, "test_suite", None)
    if given is not None and str(given).lower() == "none" and which == 1:
        return None
    sensor = args.sensor or DEFAULT_SENSOR
    suite = load_suite(given or SENSOR_SUITES[sensor][which])
    flag = "--suite" if which == 0 else "--test-suite"
    if args.sensor is not None and suite.sensor != args.sensor:
        raise InputError(
            f"{flag} {given}: its sensor class is {suite.sensor}, not --sensor "
            f"{args.sensor}; give a suite of that class or leave --sensor out"
        )
    return suite if args.torque is None else suite.with_torque(args.torque)


def _seed(args: argparse.Namespace) -> int:
    return int(args.seed) if args.seed is not None else fresh_seed()


def cmd_tune(args: argparse.Namespace) -> int:
    """Handler of ``smo-tune tune``."""
    init = _check_common(args, MAX_TUNE_BATCH)
    check_choice("", "--sampler", args.sampler, SAMPLERS)
    check_count("--trials", args.trials, MAX_TRIALS)
    if args.seed is not None and not args.no_baseline:  # replicates: seed .. seed + seeds - 1
        replicate_seeds(args.seed, args.seeds)
    else:
        check_count("--seeds", args.seeds, MAX_SEEDS)
    test = _suite(args, 1)
    # the modules that import optuna load here, not at start-up, so that `smo-tune
    # --help` and the other subcommands do not pay for it
    from .baselines import describe  # lazy: startup (optuna)
    from .study import StudyConfig  # lazy: startup (optuna)
    from .tune import tune  # lazy: startup (optuna)

    seed = _seed(args)
    make_sampler(args.sampler, seed=seed, population=args.batch)  # gp without torch
    space = _space(args)
    suite, trajs = _cases(args)
    config = StudyConfig(
        observer=args.observer,
        scenarios=tuple(trajs),
        split=args.split,
        space=space,
        scheme=args.scheme,
        form=args.form,
        sampler=args.sampler,
        seed=seed,
        nrmse_limit=args.nrmse_limit,
        batch=args.batch,
        study_name=args.study_name,
        storage=args.storage,
        require_convergence=not args.allow_unconverged,
        init=init,
        suite=suite,
        aggregate=args.aggregate,
    )
    out = tune(
        config,
        args.trials,
        args.out,
        trajectories=trajs,
        baseline=not args.no_baseline,
        seeds=args.seeds,
        test_suite=test,
        progress=not args.quiet,
    )
    res = out.result
    on = f"suite {suite.name} ({len(suite)} cases)" if suite is not None else "scenarios"
    msg = [
        f"study {config.study_name!r} in {res.storage}: {len(res.trials())} completed "
        f"trials on {on} ({len(res.told)} this run, {res.seconds:.1f} s, seed {seed}, init "
        f"{config.init}, scheme {config.scheme}, form {config.form}, aggregate "
        f"{config.aggregate}); front of every "
        f"search seed {len(out.front)}"
    ]
    if out.hypervolume:
        msg.append(describe(out.hypervolume))
    if not len(out.front):
        msg.append(f"no feasible trial, nothing exported; {out.closest}")
    v = out.validation
    for kind, path in out.presets.items():
        line = f"preset {kind}: {path}"
        if v is not None:
            row = v.test.iloc[v.picks[kind]]
            nr = float(row["nrmse_force_max"])
            nr_s = f"{nr:.1f} %" if nr < BIG else "undefined (a lane diverged)"
            line += (
                f" -- test suite {v.presets[kind].validated['test_suite']}: worst t_settle "
                f"{row['t_settle_max']:.3f} s, worst nrmse_force {nr_s}: {v.verdicts[kind]}"
            )
        msg.append(line)
    if v is not None:
        msg.append(f"train vs test for every front point: {out.files['generalisation_plot']}")
    msg.append(f"outputs in {args.out}")
    if not args.quiet:
        print("\n".join(msg), file=sys.stderr)
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """Handler of ``smo-tune sweep``."""
    init = _check_common(args, MAX_SWEEP_BATCH)
    if args.random is not None:
        check_count("--random", args.random, MAX_RANDOM)
    space = _space(args, args.grid)
    seed = _seed(args)
    settings = (
        grid_settings(space, args.grid)
        if args.grid is not None
        else random_settings(space, args.random, seed)
    )
    suite, trajs = _cases(args)
    # every setting must run on every case (a Kalman q/r the gain cannot be solved for, a
    # gain that overflows, a case the metrics cannot score): refused before any run
    mismatches = suite.mismatches() if suite is not None else None
    columns = {n: settings[n].to_numpy(float) for n in space.names}
    check_space(space, trajs, args.scheme, mismatches, settings=columns)
    path = Path(args.out) / "sweep.csv"
    res = run_sweep(
        space,
        settings,
        trajs,
        out_csv=path,
        nrmse_limit=args.nrmse_limit,
        batch=args.batch,
        progress=not args.quiet,
        require_convergence=not args.allow_unconverged,
        init=init,
        scheme=args.scheme,
        form=args.form,
        encoders=suite.encoders() if suite is not None else None,
        mismatches=suite.mismatches() if suite is not None else None,
        torques=suite.torques() if suite is not None else None,
        aggregate=args.aggregate,
    )
    if not args.quiet:
        n_feas = int(res.frame["feasible"].sum())
        print(
            f"{len(res.frame)} settings ({n_feas} feasible, init {init}, scheme {args.scheme}, "
            f"form {args.form}"
            f"{'' if args.grid is not None else f', seed {seed}'}, on "
            f"{'suite ' + suite.name if suite is not None else 'scenarios'}) in "
            f"{res.seconds:.1f} s -> {path}",
            file=sys.stderr,
        )
    return 0
