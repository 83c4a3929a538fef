"""``pedopt optimise``: a calibration run, then its injury moments and report."""

from __future__ import annotations

import argparse
import errno
import math
import os
import shlex
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pedopt.cli import add_study_arguments, study_target
from pedopt.cli.common import (
    announce_compile,
    positive_float,
    positive_int,
    scheduler_argument,
    shown,
    sigterm_as_ctrl_c,
)
from pedopt.errors import RunInterrupted, UserError

if TYPE_CHECKING:
    from pedopt.optimise.driver import Run, RunResult
    from pedopt.optimise.settings import OptimiseSettings

EXAMPLES = """\
examples:
  pedopt optimise leg --profile quick --seed 3 --out runs/leg-seed3
  pedopt optimise leg --resume runs/leg-seed3 --profile quick --seed 3
  pedopt optimise thigh --jobs 2 --progress always --progress-interval 30

A run stopped by Ctrl-C or SIGTERM (exit status 130) or by a full disk (exit status 2)
prints the exact --resume command that carries it on from its last checkpoint.
"""

DISK_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM)


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"{text}: expected a number of seconds >= 0")
    return value


def _positive_seconds(text: str) -> float:
    value = _seconds(text)
    if value == 0:
        raise argparse.ArgumentTypeError(f"{text}: expected a number of seconds > 0")
    return value


def _seed(text: str) -> int:
    from pedopt.optimise.settings import MAX_SEED

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"{text}: expected an integer in [0, {MAX_SEED}]")
    return value


def register(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = EXAMPLES
    add_study_arguments(parser)
    parser.add_argument(
        "--profile",
        default=None,
        help="optimiser profile (default: the study's, else 'default')",
    )
    parser.add_argument(
        "--config",
        help="optimiser settings file (default: the study's, else configs/optimise.toml)",
    )
    parser.add_argument(
        "--seed",
        type=_seed,
        help="random seed, instead of the profile's (recorded in config.toml and the "
        "manifest; a resume must give the same)",
    )
    parser.add_argument("--out", help="run directory (default runs/SEGMENT-TIMESTAMP)")
    parser.add_argument("--resume", metavar="RUN_DIR", help="continue an interrupted run")
    parser.add_argument(
        "--force",
        action="store_true",
        help="with --resume of a finished run: rewrite its outputs from the checkpoint "
        "(the search is not run again); with --resume of a run whose checkpoint is gone: "
        "start it again in place",
    )
    parser.add_argument(
        "--jobs", type=positive_int, default=1, help="local worker processes (joblib)"
    )
    parser.add_argument(
        "--scheduler",
        type=scheduler_argument,
        metavar="tcp://HOST:PORT | local:N",
        help="evaluate on a Dask cluster (its address) or on a LocalCluster of N worker "
        "processes started here, instead of --jobs; needs pip install 'pedopt[dask]'",
    )
    parser.add_argument(
        "--connect-timeout",
        type=_positive_seconds,
        default=10.0,
        metavar="S",
        help="give up on a tcp:// scheduler that does not answer within S seconds (default 10)",
    )
    parser.add_argument("--corridors", help="corridor folder (default: the shipped corridors/)")
    parser.add_argument(
        "--progress",
        choices=["auto", "always", "never"],
        default="auto",
        help="auto: a live line on a terminal, else a plain line every --progress-interval "
        "seconds; always: plain lines even on a terminal; never: silent (default auto)",
    )
    parser.add_argument(
        "--progress-interval",
        type=_seconds,
        default=10.0,
        metavar="S",
        help="seconds between plain progress lines (default 10; 0: after every batch "
        "and generation)",
    )
    parser.add_argument(
        "--no-report",
        action="store_true",
        help="skip the injury moments and the HTML report at the end",
    )
    population = parser.add_argument_group(
        "calibrating each specimen (README, 'Calibrating each specimen')"
    )
    population.add_argument(
        "--per-specimen",
        metavar="SPECIMENS_DIR",
        help="calibrate the model scaled to each specimen of this folder (the folder `corridors "
        "build` reads: curves and metadata.csv; DIR/<configuration>/ for a study of several) "
        "to its own curve, and the study to the population corridor; writes one run per "
        "specimen under RUN/specimens/ and population.csv",
    )
    population.add_argument(
        "--measurement-uncertainty",
        type=_fraction,
        metavar="F",
        help="with --per-specimen (required): each specimen's band is +- F x its curve's peak",
    )
    population.add_argument(
        "--scale-by",
        choices=["mass", "length"],
        default="mass",
        help="with --per-specimen: scale the model by the metadata's mass_kg or length_mm "
        "(default mass)",
    )
    reference = population.add_mutually_exclusive_group()
    reference.add_argument(
        "--reference-mass-kg",
        type=positive_float,
        metavar="KG",
        help="the reference subject's mass the model represents (default: the population "
        "corridor's [build.reference], else the model's total mass)",
    )
    reference.add_argument(
        "--reference-length-mm",
        type=positive_float,
        metavar="MM",
        help="the reference subject's length (default: the corridor's, else the model's)",
    )
    population.add_argument(
        "--scale-rig",
        action="store_true",
        help="with --per-specimen: scale each configuration's rig like the model (a "
        "metadata column 'rig' names a specimen's own rig file instead)",
    )
    population.add_argument(
        "--no-corridor-fit",
        action="store_true",
        help="with --per-specimen: skip the calibration to the population corridor",
    )
    parser.set_defaults(func=run)


def _fraction(text: str) -> float:
    try:
        value = float(text.rstrip("%")) / (100.0 if text.endswith("%") else 1.0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number (e.g. 0.05 or 5%)") from None
    if not (math.isfinite(value) and 0 < value < 1):
        raise argparse.ArgumentTypeError(f"{text}: expected a fraction in (0, 1), e.g. 0.05")
    return value


def resume_command(args: argparse.Namespace, run_dir: str | os.PathLike) -> str:
    """The command line that carries ``run_dir`` on with the same configuration."""
    target = ["--study", shown(args.study)] if args.study else [args.segment]
    words = ["pedopt", "optimise", *target, "--resume", shown(run_dir)]
    if args.profile is not None:
        words += ["--profile", args.profile]
    for option, value in (
        ("--config", args.config),
        ("--corridors", args.corridors),
        ("--seed", args.seed),
        ("--scheduler", args.scheduler),
    ):
        if value is not None:
            words += [option, shown(value) if option in ("--config", "--corridors") else value]
    if args.jobs != 1:
        words += ["--jobs", args.jobs]
    if args.no_report:
        words.append("--no-report")
    if args.per_specimen is not None:
        words += ["--per-specimen", shown(args.per_specimen)]
        words += ["--measurement-uncertainty", args.measurement_uncertainty]
        if args.scale_by != "mass":
            words += ["--scale-by", args.scale_by]
        for option, value in (
            ("--reference-mass-kg", args.reference_mass_kg),
            ("--reference-length-mm", args.reference_length_mm),
        ):
            if value is not None:
                words += [option, value]
        words += [
            flag
            for flag, on in (
                ("--scale-rig", args.scale_rig),
                ("--no-corridor-fit", args.no_corridor_fit),
            )
            if on
        ]
    return " ".join(shlex.quote(str(w)) for w in words)


def _settings(args: argparse.Namespace) -> OptimiseSettings:
    import dataclasses

    from pedopt.optimise.settings import check_settings, load_settings
    from pedopt.study import study_optimiser

    study_file, study_profile = study_optimiser(study_target(args))
    settings = load_settings(args.profile or study_profile or "default", args.config or study_file)
    if args.seed is not None:
        settings = dataclasses.replace(settings, seed=args.seed)
        check_settings(settings)
    return settings


def _finished(args: argparse.Namespace, run_dir: Path, stop_reason: str) -> int:
    from pedopt.rundir import REPORT

    print(
        f"pedopt: {shown(run_dir)} is complete (stopped: {stop_reason}); nothing was changed "
        "(--force rewrites its outputs from the checkpoint)",
        file=sys.stderr,
    )
    if not args.no_report and not (run_dir / REPORT).is_file():
        print(f"pedopt: its report is missing: pedopt report {shown(run_dir)}", file=sys.stderr)
    return 0


def run(args: argparse.Namespace) -> int:
    # SIGTERM is Ctrl-C from the first line: one arriving before the run's own handler is
    # installed (while the study loads, or right after the "resuming" line) must not end
    # the process without pedopt's message
    with sigterm_as_ctrl_c():
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    from pedopt.optimise.driver import Progress, execute, start_run

    if args.force and args.resume is None:
        raise UserError(
            "--force applies to --resume RUN_DIR (a finished run, or one whose checkpoint is "
            "gone); give --resume"
        )
    if args.out is not None and args.resume is not None:
        raise UserError(
            f"--out {args.out} with --resume {args.resume}: give one (a resumed run stays in "
            "its folder)"
        )
    settings = _settings(args)
    if args.per_specimen is not None:
        return _run_population(args, settings)
    population_only = [
        f
        for f, on in (
            ("--measurement-uncertainty", args.measurement_uncertainty is not None),
            ("--scale-rig", args.scale_rig),
            ("--no-corridor-fit", args.no_corridor_fit),
            ("--reference-mass-kg", args.reference_mass_kg is not None),
            ("--reference-length-mm", args.reference_length_mm is not None),
        )
        if on
    ]
    if population_only:
        raise UserError(f"{', '.join(population_only)} applies to --per-specimen DIR; give it")
    progress = Progress(args.progress, args.progress_interval)
    run_ = start_run(
        study_target(args),
        settings,
        out_dir=args.out,
        corridor_dir=args.corridors,
        resume=args.resume,
        jobs=args.jobs,
        scheduler=args.scheduler,
        connect_timeout=args.connect_timeout,
        progress=progress,
        force=args.force,
    )
    if run_.finished and not args.force:
        return _finished(args, run_.dir, run_.stop_reason)
    command = resume_command(args, run_.dir)
    print(
        f"pedopt: {run_.study.segment} calibration ({settings.profile} profile, seed "
        f"{settings.seed}) in {shown(run_.dir)}",
        file=sys.stderr,
    )
    print(f"pedopt: {run_.study.describe()}", file=sys.stderr)
    print(f"pedopt: f2 {run_.study.ratio_text(run_.settings.objectives)}", file=sys.stderr)
    try:
        if args.resume is not None:
            print(f"pedopt: {run_.resume_point()}", file=sys.stderr)
        announce_compile(settings.simulation.engine)
        result = execute(run_)
        _summary(run_, result)
        if not args.no_report:
            progress.note("injury moments of the selected design, then the report")
            _injury_and_report(run_.dir, args.corridors)
    except (RunInterrupted, KeyboardInterrupt) as exc:
        run_.evaluator.close()  # stopped before execute could: its workers go too
        if run_.finished:  # stopped in the final tables or the report: only the report is left
            report = f"pedopt report {shown(run_.dir)}" + (
                f" --corridors {args.corridors}" if args.corridors else ""
            )
            message = f"interrupted; the run is complete; its injury table and report: {report}"
            raise RunInterrupted(message) from None
        if isinstance(exc, KeyboardInterrupt):
            message = f"interrupted; the run's checkpoint is safe; resume with: {command}"
        else:
            message = f"{exc}; resume with: {command}"
        raise RunInterrupted(message, command) from None
    except OSError as exc:
        if exc.errno not in DISK_ERRNOS:
            raise
        where = f" writing in {shown(Path(exc.filename).parent)}" if exc.filename else ""
        raise UserError(
            f"{exc.strerror or exc}{where}; the last checkpoint is intact: free some space "
            f"(or make the folder writable), then resume with: {command}"
        ) from None
    print(f"results: {run_.dir}")
    return 0


def _run_population(args: argparse.Namespace, settings: OptimiseSettings) -> int:
    from pedopt.population.pipeline import PopulationOptions, run_population

    if args.measurement_uncertainty is None:
        raise UserError(
            "--per-specimen needs --measurement-uncertainty F: each specimen's curve is fitted "
            "within +- F x its peak (e.g. 0.05); state it, there is no default"
        )
    if args.force:
        raise UserError("--force does not apply to --per-specimen (each member resumes itself)")
    run_dir = Path(args.resume or args.out or _population_default(args))
    options = PopulationOptions(
        Path(args.per_specimen),
        args.measurement_uncertainty,
        basis=args.scale_by,
        reference=args.reference_mass_kg if args.scale_by == "mass" else args.reference_length_mm,
        scale_rig=args.scale_rig,
        corridor_fit=not args.no_corridor_fit,
    )
    wrong = args.reference_length_mm if args.scale_by == "mass" else args.reference_mass_kg
    if wrong is not None:
        raise UserError(
            f"--scale-by {args.scale_by} with a reference "
            f"{'length' if args.scale_by == 'mass' else 'mass'}; expected "
            f"--reference-{'mass-kg' if args.scale_by == 'mass' else 'length-mm'}"
        )
    command = resume_command(args, run_dir)
    interval = -1.0 if args.progress == "never" else args.progress_interval
    with sigterm_as_ctrl_c():
        try:
            announce_compile(settings.simulation.engine)
            result = run_population(
                study_target(args),
                settings,
                options,
                out_dir=run_dir,
                resume=args.resume is not None,
                corridor_dir=args.corridors,
                jobs=args.jobs,
                scheduler=args.scheduler,
                progress_interval_s=interval,
            )
        except (RunInterrupted, KeyboardInterrupt):
            message = f"interrupted; every finished specimen is kept; resume with: {command}"
            raise RunInterrupted(message, command) from None
    _population_summary(result)
    if not args.no_report:
        from pedopt.cli.report import write_population_outputs

        print(f"report: {write_population_outputs(result.dir)}")
    print(f"results: {result.dir}")
    return 0


def _population_default(args: argparse.Namespace) -> str:
    import time

    name = Path(args.study).stem if args.study else args.segment
    return os.path.join("runs", f"{name}-specimens-{time.strftime('%Y%m%d-%H%M%S')}")


def _population_summary(result: Any) -> None:
    table = result.table
    failed = [o for o in result.outcomes if o["status"] != "done"]
    for o in failed:
        print(f"  {o['id']}: failed: {o['reason']}")
    cols = [c for c in table.columns if c.endswith("_nrms")]
    for row in table.itertuples(index=False):
        r = row._asdict()
        fits = ", ".join(f"{c.removesuffix('_nrms')} {r[c] * 100:.2f} %" for c in cols)
        print(
            f"  {r['specimen']}: lambda {r['length_factor']:.4f}, f1 {r['f1']:.4f} ({fits}), "
            f"ISO {r['iso18571_grade'] or '-'}"
        )
    done = int((table["status"] == "done").sum()) if len(table) else 0
    print(f"{done} of {len(table)} specimens calibrated; population.csv in {result.dir}")


def _summary(run_: Run, result: RunResult) -> None:
    sel = result.selected
    f2 = "off" if run_.settings.objectives.f2 == "none" else f"{sel['f2']:.4f}"
    print(f"selected design (eval {sel['eval']}): f1 = {sel['f1']:.4f}, f2 = {f2}")
    for name, m in sel["per_configuration"].items():
        print(
            f"  {name}: normalised RMS {m['nrms'] * 100:.2f} %, inside band "
            f"{m['inside'] * 100:.1f} %"
        )
    print(
        f"{result.evaluations.shape[0]} designs evaluated; {len(result.pareto)} on the front; "
        f"stopped: {run_.stop_reason}"
    )


def _injury_and_report(run_dir: Path, corridors: str | None) -> None:
    from pedopt.cli.report import write_with_injury
    from pedopt.injury import format_table, injury_moments

    table = injury_moments(run_dir, "selected", corridor_dir=corridors)
    print(format_table(table))
    print(f"report: {write_with_injury(run_dir, corridor_dir=corridors)}")
