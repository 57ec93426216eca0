"""The ``snapshotrl`` command."""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import warnings
from collections.abc import Sequence

from . import __version__


def _positive(text: str) -> int:
    from .algos.cli_args import int_at_least

    return int_at_least(1)(text)


def _until(text: str) -> float:
    from .sweep import parse_until

    try:
        return parse_until(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error).removeprefix(f"--until {text!r}: ")) from None


def _parser() -> argparse.ArgumentParser:
    from .algos.config import ALGORITHMS

    parser = argparse.ArgumentParser(
        prog="snapshotrl",
        description="Students that learn faster by starting episodes from exact snapshots of "
        "a teacher's states (SnapshotRL / S3RL).",
    )
    parser.add_argument("--version", action="version", version=f"snapshotrl {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")

    demo = commands.add_parser(
        "demo",
        help="prove snapshots exact, then train TD3 baseline vs s3rl on the shipped teacher",
        description="Collect the shipped teacher's snapshots, save and reload them, replay the "
        "teacher from every snapshot and check it retraces the dataset bit for bit; then train "
        "a short TD3 baseline and s3rl pair side by side (about ten minutes on two cores), print "
        "a table and write learning_curves.png.",
    )
    demo.add_argument("--env", default="Hopper-v4", help="env id (default: %(default)s)")
    demo.add_argument("--teacher", default="builtin", help="teacher (default: %(default)s)")
    _add_trust_pickle(demo)
    demo.add_argument("--episodes", type=_positive, default=10, help="default: %(default)s")
    demo.add_argument(
        "--every", type=_positive, default=10, help="steps between snapshots (default: %(default)s)"
    )
    demo.add_argument("--seed", type=int, default=1, help="default: %(default)s")
    demo.add_argument(
        "--out",
        default="demo-out",
        help="directory for the dataset, runs and figure (default: %(default)s)",
    )
    demo.add_argument(
        "--total-timesteps", type=_positive, help="steps per training run (default: 50000)"
    )
    demo.add_argument(
        "--snapshots-only",
        action="store_true",
        help="only the snapshot check, with a scripted policy (no torch needed)",
    )

    inspect = commands.add_parser("inspect", help="print what a snapshot dataset file holds")
    inspect.add_argument("path", help="a dataset written by SnapshotDataset.save")

    other_sources = (
        "builtin:<td3|sac|ppo> (that shipped teacher), a model.pt, a .cleanrl_model, "
        "hf://<org>/<repo>, or an SB3 .zip"
    )
    teacher_source = (
        "builtin (the shipped teacher of the student's algorithm where the env has one, else "
        "the first shipped of TD3's, SAC's, PPO's), " + other_sources
    )
    collect = commands.add_parser("collect", help="collect a teacher's snapshot dataset")
    _add_trust_pickle(collect)
    collect.add_argument("--env", required=True, help="env id, e.g. Hopper-v4")
    collect.add_argument(
        "--teacher",
        required=True,
        help="builtin (the first shipped for the env of TD3's, SAC's, PPO's), " + other_sources,
    )
    collect.add_argument("--episodes", type=_positive, default=10, help="default: %(default)s")
    collect.add_argument("--every", type=_positive, default=10, help="default: %(default)s")
    collect.add_argument("--seed", type=int, default=0, help="default: %(default)s")
    collect.add_argument("--out", required=True, help="dataset file to write, e.g. ds.npz")

    train = commands.add_parser(
        "train",
        help="train a student (or a baseline) and write its curves",
        description="Train one run. Every run setting has a flag (its help below); the algorithm's "
        "hyper-parameters are set with --set KEY=VALUE (python -m snapshotrl.algos.td3 --help lists them).",
    )
    _add_run_arguments(train, method=True)
    train.add_argument(
        "--teacher", default="builtin", help=teacher_source + " (default: %(default)s)"
    )
    _add_trust_pickle(train)
    train.add_argument(
        "--snapshots", help="use this dataset instead of collecting one from --teacher"
    )
    train.add_argument(
        "--out",
        default="runs",
        help="runs go to OUT/<env>__<algo>__<method>__seed<seed>[__<tag>], as a sweep names them",
    )

    sweep = commands.add_parser(
        "sweep",
        help="run a grid of train runs on Ray (resumable)",
        description="Run every cell of a grid over env x algo x method x seed (x any setting) as one "
        "`snapshotrl train` run each, on Ray: local with all cores by default, or a cluster with "
        "--address. Finished runs are skipped, killed ones resume, a failing one is reported. "
        "Command-line values override the sweep file; several values make an axis.",
        epilog="example: snapshotrl sweep sweeps/reproduction.toml\n"
        "         snapshotrl sweep --env Hopper-v4 --method baseline s3rl --seed 1 2 3 --total-timesteps 300000",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sweep.add_argument(
        "spec", nargs="?", help="a sweep file (TOML); see snapshotrl/sweep.py or sweeps/"
    )
    sweep.add_argument("--out", help="runs go to OUT/<run name> (default: the file's out, or runs)")
    sweep.add_argument("--env", nargs="+", help="env ids")
    sweep.add_argument("--algo", nargs="+", choices=ALGORITHMS)
    sweep.add_argument("--method", nargs="+", help="methods (baseline, s3rl, jsrl, ...)")
    sweep.add_argument("--seed", nargs="+", type=int)
    sweep.add_argument("--total-timesteps", type=_positive)
    sweep.add_argument("--clusters", nargs="+", type=_positive, help="K values")
    sweep.add_argument("--truncate", nargs="+", type=_positive, help="T values")
    sweep.add_argument("--phase-steps", nargs="+", type=int, help="snapshot phase lengths")
    sweep.add_argument("--teacher", nargs="+", help="teacher specs (default: builtin)")
    sweep.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any other run setting; VALUE is JSON, a list makes an axis (e.g. learning_rate=[1e-3,3e-4])",
    )
    sweep.add_argument(
        "--address", help="an existing Ray cluster (auto, ray://host:10001); default: a local Ray"
    )
    sweep.add_argument(
        "--cpus", type=_positive, help="cores of the local Ray (default: all); one run per core"
    )
    sweep.add_argument(
        "--until",
        type=_until,
        metavar="WHEN",
        help="a time to be done by (+3h, +90m, HH:MM, or 2026-12-20 18:00), as a job with a "
        "wall-clock limit has: a run starts only when a core is free and its estimate (from the "
        "finished runs of its algorithm and env in out, +10%%) says it ends by then, or when "
        "there is nothing to estimate it from; the rest are left for a later sweep. A run still "
        "going at WHEN stops there with a checkpoint, and the next sweep resumes it",
    )
    _add_trust_pickle(sweep)
    sweep.add_argument(
        "--dry-run", action="store_true", help="list the runs and their state, run nothing"
    )

    report = commands.add_parser(
        "report",
        help="normalised scores, Mean/IQM with bootstrap CIs, sample-efficiency ratios, figures",
        description="Read every run under RUNS (config.json + evaluations.csv) and write OUT/report.md with its "
        "tables and PNG figures (docs/experiments.md and the report itself say how each number is made).",
    )
    report.add_argument(
        "runs", nargs="+", help="folders holding run directories, e.g. results/reproduction"
    )
    report.add_argument(
        "--out", default="report", help="folder of report.md and the figures (default: %(default)s)"
    )
    report.add_argument(
        "--baseline", default="baseline", help="the method the others are compared with"
    )
    report.add_argument(
        "--reps", type=_positive, default=2000, help="bootstrap resamples (default: %(default)s)"
    )
    report.add_argument(
        "--references",
        help="reference_scores.json to use (default: OUT/reference_scores.json, "
        "measured and written where missing)",
    )
    report.add_argument(
        "--no-paper", action="store_true", help="leave the paper's digitised curves out"
    )
    report.add_argument(
        "--x",
        choices=("student-steps", "all-steps"),
        default="student-steps",
        help="what the steps count: the student's (default), or all env steps, the teacher's "
        "too (JSRL's roll-ins, the snapshot methods' collection episodes)",
    )
    report.add_argument(
        "--env", nargs="+", metavar="ENV", help="only the runs on these env ids (default: all)"
    )
    report.add_argument(
        "--algo", nargs="+", choices=ALGORITHMS, help="only the runs of these algorithms"
    )

    teacher = commands.add_parser("teacher", help="train and save teachers")
    teacher_commands = teacher.add_subparsers(dest="teacher_command", metavar="COMMAND")
    teacher_train = teacher_commands.add_parser("train", help="train a teacher and write its card")
    _add_run_arguments(teacher_train, method=False)
    teacher_train.add_argument("--out", required=True, help="directory of the teacher's run")
    teacher_train.add_argument(
        "--init-from",
        help="TD3 and SAC: fine-tune this model of the same algorithm and env (fresh replay buffer "
        "unless --init-buffer)",
    )
    teacher_train.add_argument(
        "--init-buffer",
        help="TD3 and SAC: start the replay buffer with this sample of the earlier run's "
        "(NAME.buffer.npz, written by `teacher export --buffer N`)",
    )
    teacher_train.add_argument(
        "--best",
        action="store_true",
        help="make the teacher the run's best evaluation, not its last step",
    )
    teacher_commands.add_parser(
        "list",
        help="the teachers shipped with the package, their scores, and which one "
        "`--teacher builtin` gives each algorithm",
    )
    teacher_curves = teacher_commands.add_parser(
        "curves",
        help="draw the training curves of teacher runs, a part trained with --init-from placed "
        "where its model left off",
        description="Read every run under RUNS (config.json + evaluations.csv, at any depth) and "
        "draw one panel per algorithm and env: each run's evaluations against its steps in all "
        "(a run trained with --init-from starts at the steps on its model's card), its best "
        "marked, and the shipped teacher's card return.",
    )
    teacher_curves.add_argument(
        "runs", nargs="+", help="folders of teacher runs, e.g. results/teachers"
    )
    teacher_curves.add_argument("--out", required=True, help="PNG file to write")
    teacher_export = teacher_commands.add_parser(
        "export",
        help="turn a (possibly still running) run's latest checkpoint or best model into a teacher "
        "with a card",
    )
    teacher_export.add_argument(
        "run", help="the run's directory (it holds checkpoint.pt and best_model.pt)"
    )
    teacher_export.add_argument(
        "--best",
        action="store_true",
        help="the model of the run's best evaluation so far (best_model.pt, any algorithm) "
        "instead of the latest checkpoint (TD3 runs only)",
    )
    teacher_export.add_argument(
        "--step",
        type=int,
        help="the model of the run's evaluation at this step, kept by a run trained with "
        "--keep-models (any algorithm)",
    )
    teacher_export.add_argument(
        "--out", required=True, help="model file to write, e.g. hopper-td3.pt"
    )
    teacher_export.add_argument(
        "--episodes", type=_positive, default=10, help="evaluation episodes for the card"
    )
    teacher_export.add_argument(
        "--buffer",
        type=_positive,
        metavar="N",
        help="TD3 and SAC: also write N transitions (all, if it holds fewer) drawn from the "
        "run's replay buffer, its checkpoint's, beside OUT as NAME.buffer.npz: what a run going "
        "on from OUT starts with (--init-buffer; docs/experiments.md, 'Training a teacher in "
        "parts')",
    )
    return parser


def _add_trust_pickle(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--trust-pickle",
        action="store_true",
        help="let Stable-Baselines3 unpickle a teacher zip that cannot be read safely (it runs any code "
        "the file carries: only for files you made yourself)",
    )


def _add_run_arguments(parser: argparse.ArgumentParser, method: bool) -> None:
    """The flags of a run, one per RunConfig field (their defaults are RunConfig's), and --set
    for the algorithm's hyper-parameters; ``method``: S3RL's and JSRL's flags too."""
    from .algos.cli_args import add_config_arguments
    from .algos.config import ALGORITHMS, METHOD, RunConfig, names_of_kind

    parser.add_argument("--algo", default="td3", choices=ALGORITHMS, help="default: %(default)s")
    skip = {"env_id", "out", "init_from"} | (
        set() if method else names_of_kind(RunConfig, METHOD) | {"method"}
    )
    parser.add_argument(
        "--env", "--env-id", dest="env_id", required=True, help="env id, e.g. Hopper-v4"
    )
    # A student: s3rl unless told otherwise (RunConfig's own default is the baseline).
    student = {"method": "s3rl"} if method else {}
    add_config_arguments(parser, RunConfig, skip=sorted(skip), only_given=True, defaults=student)
    parser.add_argument(  # the flag of earlier versions, kept: the same as --set learning_starts=N
        "--learning-starts",
        type=int,
        dest="learning_starts_flag",
        metavar="N",
        help="= --set learning_starts=N",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any hyper-parameter of the algorithm (e.g. learning_starts=5000); VALUE is JSON",
    )
    parser.add_argument(
        "--resume", action="store_true", help="continue a killed or stopped run from its checkpoint"
    )
    parser.add_argument(
        "--until",
        type=_until,
        metavar="WHEN",
        help="a time to be done by (+3h, +90m, HH:MM, or 2026-12-20 18:00), as a job with a "
        "wall-clock limit has: at WHEN the run saves a checkpoint and stops (exit status 75), "
        "and --resume goes on from there as if it had never stopped. Ctrl-C and SIGTERM stop "
        "it the same way at any time (twice: at once)",
    )


def _run_settings(args: argparse.Namespace) -> dict:
    """The settings the command line gave (the config's defaults fill in the rest)."""
    import gymnasium as gym

    from .algos.cli_args import parse_assignments
    from .algos.config import RunConfig, check_settings, config_type

    gym.spec(args.env_id)  # an unknown env id fails here, in one line
    given = {
        f: getattr(args, f)
        for f in RunConfig.__dataclass_fields__
        if f != "out" and hasattr(args, f)
    }
    for flag in ("init_from", "init_buffer"):  # teacher train's flags of TD3 and SAC
        if getattr(args, flag, None):
            if flag not in config_type(args.algo).__dataclass_fields__:
                raise ValueError(f"--{flag.replace('_', '-')} is for TD3 and SAC, not {args.algo}")
            given[flag] = getattr(args, flag)
    extra = parse_assignments(args.set)
    if getattr(args, "learning_starts_flag", None) is not None:
        extra.setdefault("learning_starts", args.learning_starts_flag)
    twice = sorted(set(extra) & set(given))
    if twice:
        raise ValueError(f"{', '.join(twice)} given both as a flag and with --set: give it once")
    return check_settings(config_type(args.algo), args.algo, {**given, **extra})


def _collect(args: argparse.Namespace) -> None:
    import gymnasium as gym

    from .dataset import check_output_path, collect
    from .teachers import load_teacher

    gym.spec(args.env)
    check_output_path(args.out)  # before the collecting, which a bad path would waste
    teacher = load_teacher(args.teacher, env_id=args.env)
    env = gym.make(args.env)
    teacher.check_env(env)
    ds = collect(
        env,
        teacher.policy,
        episodes=args.episodes,
        every=args.every,
        value_fn=teacher.value,
        seed=args.seed,
        progress=True,
    )
    ds.metadata["collection"]["teacher"] = teacher.source  # a built-in one by its full name
    ds.save(args.out)
    returns = ds.episode_returns
    print(
        f"{args.out}: {len(ds)} snapshots from {len(returns)} episodes of {teacher.source} on {args.env} "
        f"(return {returns.mean():.1f} ± {returns.std():.1f})"
    )


def _train(args: argparse.Namespace) -> None:
    from .algos.run_files import stopping
    from .builtin import parse_builtin, resolve
    from .experiment import run
    from .wrappers import method_settings

    uses = method_settings(args.method) or {}
    if (uses.get("snapshots") or uses.get("jump_start")) and args.snapshots is None:
        if parse_builtin(args.teacher) == "":  # plain builtin: say so when it is not the algo's
            with contextlib.suppress(ValueError):  # none at all: the run says so
                used = resolve(args.teacher, args.env_id, args.algo)
                if used != f"builtin:{args.algo}":
                    print(
                        f"teacher: {used} (no {args.algo} teacher is shipped for {args.env_id}; "
                        f"snapshotrl teacher list)",
                        file=sys.stderr,
                    )
    from .sweep import default_horizon_as_default, defaults_of, ignored_settings, variant_tag

    settings = _run_settings(args)
    ignored = ignored_settings(args.algo, settings)
    if ignored:  # as a sweep does: the run is the one without them, in the same directory
        their = "their defaults" if len(ignored) > 1 else "its default"
        print(f"{args.method} does not use {', '.join(ignored)}: left at {their}", file=sys.stderr)
        settings.update({k: defaults_of(args.algo)[k] for k in ignored})
    settings = default_horizon_as_default(settings)
    with stopping(args.until):
        run_dir = run(
            args.algo,
            settings,
            teacher=args.teacher,
            snapshots=args.snapshots,
            out=args.out,
            resume=args.resume,
            # the sweep's name for the same run: a variant never lands in the default run's
            # directory, and a sweep finds what train ran
            tag=variant_tag(args.algo, settings, args.teacher, args.snapshots),
        )
    print(f"{run_dir}: done; evaluations in {run_dir / 'evaluations.csv'}")


def _sweep(args: argparse.Namespace) -> int:
    from .algos.cli_args import parse_assignments
    from .sweep import (
        WAITS,
        clock_text,
        conflicts,
        estimate_line,
        grid,
        load_sweep,
        local_cores,
        plan_line,
        plan_until,
        preflight,
        run_sweep,
        status,
    )

    spec = load_sweep(args.spec) if args.spec else {}
    overrides = {
        "env": args.env,
        "algo": args.algo,
        "method": args.method,
        "seed": args.seed,
        "total_timesteps": args.total_timesteps,
        "clusters": args.clusters,
        "truncate": args.truncate,
        "phase_steps": args.phase_steps,
        "teacher": args.teacher,
        "out": args.out,
    }
    given = {k: v for k, v in overrides.items() if v is not None} | parse_assignments(args.set)
    spec.update(given)
    for part in spec.get("grid", []) if isinstance(spec.get("grid"), list) else []:
        if isinstance(part, dict):  # the command line wins in [[grid]] tables too
            part.update({k: v for k, v in given.items() if k != "out"})
    if not args.spec and "env" not in spec and "env_id" not in spec:
        raise ValueError("give a sweep file or --env (see snapshotrl sweep --help)")
    out = spec.get("out", "runs")
    cells = grid(spec)
    if args.dry_run:  # exit status 1 if a run would be refused, as the sweep itself would end
        checked: dict = {}
        states, problems = {}, {}
        for cell in cells:
            states[cell.name] = state = status(cell, out)
            if state == "conflict":
                problems[cell.name] = (
                    f"its directory holds a run with other {', '.join(conflicts(cell, out))}"
                )
            elif state in ("new", "started") and (problem := preflight(cell, checked)):
                problems[cell.name] = problem
        startable = [c for c in cells if states[c.name] in ("new", "started")]
        startable = [c for c in startable if c.name not in problems]
        cores = local_cores(args.cpus)
        planned = []  # a cluster's cores are counted when it starts: planned here at ours
        if args.until is not None:
            planned = plan_until(startable, out, cores, args.until)
        plan = {cell.name: (start, why) for cell, start, why in planned}
        for cell in cells:
            line = f"{states[cell.name]:8} {cell.name}"
            if cell.name in problems:
                line += f"  (cannot start: {problems[cell.name]})"
            elif cell.name in plan:
                start, why = plan[cell.name]
                if start is not None:  # why: None, or what it says of a run with no estimate
                    line += f"  (starts about {clock_text(start)}" + (f"; {why})" if why else ")")
                elif why == WAITS:
                    line += f"  ({why})"
                else:
                    line += f"  (left for later: {why})"
            print(line)
        refused = len(problems)
        print(f"{len(cells)} runs in {out}" + (f", {refused} of them refused" if refused else ""))
        if estimate := estimate_line(startable, out, None if args.address else cores):
            print(estimate)
        if planned:
            print(
                plan_line(planned, args.until)
                + (f" (planned at {cores} at a time)" if args.address else "")
            )
        return 1 if refused else 0
    run = run_sweep(cells, out, address=args.address, cpus=args.cpus, until=args.until)
    return 0 if run.ok else 1


def _report(args: argparse.Namespace) -> None:
    from .report import write_report

    command = (
        "snapshotrl report "
        + " ".join(args.runs)
        + f" --out {args.out}"
        + "".join(
            f" {flag} {value}"
            for flag, value, default in (
                ("--baseline", args.baseline, "baseline"),
                ("--reps", args.reps, 2000),
                ("--references", args.references, None),
                ("--x", args.x, "student-steps"),
            )
            if value != default
        )
        + (" --no-paper" if args.no_paper else "")
        + "".join(
            f" {flag} {' '.join(v)}"
            for flag, v in (("--env", args.env), ("--algo", args.algo))
            if v
        )
    )
    path = write_report(
        args.runs,
        args.out,
        baseline=args.baseline,
        reps=args.reps,
        paper=not args.no_paper,
        references_path=args.references,
        command=command,
        x=args.x,
        envs=args.env,
        algos=args.algo,
    )
    print(f"{path}: written, with its figures in {path.parent}")


def _teacher_train(args: argparse.Namespace) -> None:
    from pathlib import Path

    import torch

    from .algos.run_files import stopping
    from .experiment import algorithm, check_can_start, make_config
    from .runs import RunDir
    from .teachers import export_checkpoint, load_teacher, write_card

    _, train = algorithm(args.algo)
    settings = {**_run_settings(args), "out": args.out}
    if settings.get("init_from") and not settings.get("init_buffer") and not args.resume:
        print(
            "note: going on from --init-from with an empty replay buffer; TD3 and SAC tend to "
            "fall away from the model in their first updates (give --init-buffer, written by "
            "`teacher export --buffer N`)"
        )
    config = make_config(args.algo, settings)
    if not args.resume:
        check_can_start(config, args.algo, Path(args.out))  # before its directory is touched
    with stopping(args.until):
        model = train(config, None, resume=args.resume)
    if args.best:
        model = export_checkpoint(args.out, Path(args.out) / "teacher.pt", best=True)
    saved = torch.load(model, weights_only=True)
    teacher = load_teacher(model, env_id=args.env_id)
    card = write_card(
        Path(model),
        teacher,
        steps=int(saved["steps"]),
        seed=config.seed,  # PPO: whole rollouts
        trained_from=saved.get("trained_from", ""),
        selected=saved.get("selected", ""),
        trained_as=RunDir(args.out).trained_as(),
        trained_with=RunDir(args.out).trained_with(),
    )
    print(
        f"{model}: {card['eval_return_mean']:.1f} ± {card['eval_return_std']:.1f} over "
        f"{card['eval_episodes']} deterministic episodes (card: {Path(model).with_suffix('.json')})"
    )


def _demo(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .demo import run_demo, run_training_demo

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.snapshots_only:
        return (
            0
            if run_demo(args.env, args.episodes, args.every, args.seed, out / "snapshots.npz")
            else 1
        )
    from .teachers import load_teacher

    teacher = load_teacher(args.teacher, env_id=args.env, algorithm="td3")  # its students are TD3
    card = teacher.card
    label = f"{teacher.algorithm.upper()} teacher {teacher.source}" + (
        f" (scores {card['eval_return_mean']:.0f} ± {card['eval_return_std']:.0f} after {card['steps']:,} steps)"
        if card
        else ""
    )
    exact = run_demo(
        args.env,
        args.episodes,
        args.every,
        args.seed,
        out / "snapshots.npz",
        policy=teacher.policy,
        value_fn=teacher.value,
        label=label,
    )
    if not exact:
        return 1
    run_training_demo(args.env, args.teacher, args.seed, out / "runs", args.total_timesteps)
    return 0


def _teacher_list() -> None:
    import json

    from .algos.config import ALGORITHMS
    from .builtin import builtin_source, shipped

    print("| env | teacher | steps | return (card) | `--teacher builtin` for |")
    print("|---|---|---|---|---|")
    for (env_id, algo), model in sorted(shipped().items()):
        card_path = model.with_suffix(".json")
        card = json.loads(card_path.read_text()) if card_path.exists() else {}
        score = f"{card['eval_return_mean']:.0f}" if "eval_return_mean" in card else "no score"
        if "eval_return_std" in card:
            score += f" ± {card['eval_return_std']:.0f}"
        if "eval_episodes" in card:
            score += f" ({card['eval_episodes']} episodes)"
        students = [a for a in ALGORITHMS if builtin_source(env_id, a) == f"builtin:{algo}"]
        steps = f"{card['steps']:,}" if "steps" in card else "?"
        print(f"| {env_id} | builtin:{algo} | {steps} | {score} | {', '.join(students)} |")


def _teacher_curves(args: argparse.Namespace) -> None:
    from .report.training import plot_training, training_curves

    curves = training_curves(args.runs)
    out = plot_training(curves, args.out)
    panels = sorted({f"{c.algo} {c.env_id}" for c in curves})
    unknown = [c.run.name for c in curves if c.start is None]
    many = lambda n, word: f"{n} {word}{'' if n == 1 else 's'}"  # noqa: E731
    print(
        f"wrote {out}: {many(len(curves), 'run')} in {many(len(panels), 'panel')} "
        f"({', '.join(panels)})"
    )
    if unknown:
        print(f"drawn from step 0, their --init-from model's card not found: {', '.join(unknown)}")


def _teacher_export(args: argparse.Namespace) -> None:
    import json

    import torch

    from .runs import RunDir
    from .teachers import export_buffer, export_checkpoint, load_teacher, write_card

    if args.buffer:  # first: a run without a buffer is refused before anything is written
        sample, count = export_buffer(args.run, args.out, args.buffer)
    try:
        model = export_checkpoint(args.run, args.out, best=args.best, step=args.step)
    except BaseException:
        if args.buffer:
            sample.unlink(missing_ok=True)
        raise
    if args.buffer:
        print(f"{sample}: {count:,} transitions of {args.run}'s replay buffer")
    saved = torch.load(model, weights_only=True)
    teacher = load_teacher(model, env_id=saved["env_id"])
    card = write_card(
        model,
        teacher,
        steps=int(saved["steps"]),
        seed=int(saved["seed"]),
        episodes=args.episodes,
        trained_from=saved.get("trained_from", ""),
        selected=saved.get("selected", ""),
        trained_as=RunDir(args.run).trained_as(),
        trained_with=RunDir(args.run).trained_with(),
    )
    print(f"{model}: {json.dumps(card)}")


def _inspect(path: str) -> None:
    import numpy as np

    from .dataset import SnapshotDataset

    ds = SnapshotDataset.load(path)
    meta, fp = ds.metadata, ds.fingerprint
    print(f"{path}: {ds!r}")
    print(f"  env: {fp.env_id} {ds.env_kwargs}  (time limit {fp.max_episode_steps})")
    print(
        f"  state: {fp.simulator} {fp.state_layout}, {fp.state_size} numbers + {fp.derived_size} "
        f"derived {list(fp.derived_fields)}"
    )
    print(f"  recorded with: {meta.get('versions')} on {fp.machine}")
    print(f"  collection: {meta.get('collection')}")
    returns = ds.episode_returns
    print(
        f"  episodes: {len(returns)}, return {returns.mean():.1f} ± {returns.std():.1f}, "
        f"length {ds.episode_lengths.min()}-{ds.episode_lengths.max()}"
    )
    if ds.values is not None:
        print(f"  values: {np.min(ds.values):.3g} .. {np.max(ds.values):.3g}")


def _stdout_reader_left() -> bool:
    """Whether stdout is a pipe whose reading end is closed (poll reports an error on it)."""
    import select

    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(event & (select.POLLERR | select.POLLHUP) for _, event in poller.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll() here, or stdout is not a file
        return True


def _how_to_go_on(args: argparse.Namespace) -> str:
    import shlex

    from .algos.config import config_type

    again = "the same command" + ("" if args.resume else " with --resume")
    keeps_buffer = "init_buffer" in config_type(getattr(args, "algo", "ppo")).__dataclass_fields__
    flags = (" --best" if getattr(args, "best", False) else "") + (
        " --buffer 50000" if keeps_buffer else ""
    )
    sample = ", and the sample of its replay buffer a next part starts with" if keeps_buffer else ""
    later = (
        f" (its teacher is written when the run is through; `snapshotrl teacher export "
        f"{shlex.quote(args.out)}{flags} --out teacher.pt` writes one from it now{sample})"
        if args.command == "teacher"
        else ""
    )
    return f"its checkpoint is written, and {again} goes on from there{later}"


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command is None or (args.command == "teacher" and args.teacher_command is None):
        parser = _parser()
        if args.command == "teacher":  # the sub-command's own help, as for `snapshotrl` alone
            parser.parse_args(["teacher", "--help"])
        parser.print_help()
        return 0
    from .checks import TRUST_PICKLE_VARIABLE
    from .errors import MissingDependencyError, RunStopped, SnapshotError

    if getattr(args, "trust_pickle", False):  # the environment reaches sweep workers too
        os.environ[TRUST_PICKLE_VARIABLE] = "1"

    warnings.filterwarnings("ignore", message=".*is out of date.*")  # -v4 ids are the paper's
    try:
        if args.command == "demo":
            return _demo(args)
        if args.command == "inspect":
            _inspect(args.path)
            return 0
        if args.command == "collect":
            _collect(args)
        elif args.command == "train":
            _train(args)
        elif args.command == "sweep":
            return _sweep(args)
        elif args.command == "report":
            _report(args)
        elif args.command == "teacher" and args.teacher_command == "train":
            _teacher_train(args)
        elif args.command == "teacher" and args.teacher_command == "list":
            _teacher_list()
        elif args.command == "teacher" and args.teacher_command == "curves":
            _teacher_curves(args)
        elif args.command == "teacher":
            _teacher_export(args)
        return 0
    except (
        SnapshotError,
        MissingDependencyError,
        FileNotFoundError,
        FileExistsError,
        ValueError,
    ) as error:
        print(f"snapshotrl: error: {error}", file=sys.stderr)
        return 2
    except RunStopped as stopped:  # on purpose, with a checkpoint: say how to go on
        print(f"snapshotrl: {stopped}; {_how_to_go_on(args)}", file=sys.stderr)
        return RunStopped.EXIT_STATUS
    except BrokenPipeError:  # `snapshotrl sweep --dry-run | head`: the reader left, which is fine
        if not _stdout_reader_left():  # another pipe broke: that is an error
            raise
        # Python would complain again when it flushes stdout at exit; point it at devnull.
        with contextlib.suppress(OSError, ValueError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # what a shell reports for a command killed by SIGPIPE
    except ModuleNotFoundError as error:  # a core-only install: say which extra brings it
        if error.name not in (
            "torch",
            "tqdm",
            "tensorboard",
            "matplotlib",
            "ray",
            "rliable",
            "scipy",
        ):
            raise
        extra = "experiments" if error.name in ("ray", "rliable", "scipy") else "train"
        print(
            f"snapshotrl: error: {args.command} needs {error.name}, which this install lacks: "
            f"pip install 'snapshotrl[{extra}]' (the README's Install section: a CPU build of torch "
            "first on a machine without a GPU)",
            file=sys.stderr,
        )
        return 2
    except OSError as error:  # a full disk, a read-only folder, a path that is a file: one line
        print(f"snapshotrl: error: {error}", file=sys.stderr)
        return 2
    except Exception as error:  # gymnasium's unknown-env errors and the like: one line, no trace
        if type(error).__module__.startswith("gymnasium"):
            print(f"snapshotrl: error: {error}", file=sys.stderr)
            return 2
        raise


if __name__ == "__main__":
    sys.exit(main())
