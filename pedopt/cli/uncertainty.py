"""``pedopt uncertainty``: how much the injury criteria of a calibration can move, and why."""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from typing import Any

from pedopt.cli.common import scheduler_argument, sigterm_as_ctrl_c
from pedopt.errors import RunInterrupted


def register(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Spread of a finished run's injury moments over the near-optimal set, other seeds, "
        "corridors drawn from the band and the 50%-risk target's uncertainty; Sobol' "
        "indices of the fit errors and injury moments; which variables the corridors "
        "identify. Writes RUN_DIR/uncertainty/ and adds a section to RUN_DIR/report.html. "
        "A population run (`pedopt optimise --per-specimen`) is analysed member by member "
        "(the corridor fit, then each specimen, each into its own uncertainty/ with the same "
        "options), then RUN_DIR/identifiability.csv and identifiability_summary.csv compare "
        "what each identifies."
    )
    p.add_argument(
        "run_dir",
        metavar="RUN_DIR",
        help="a finished `pedopt optimise` run folder, or a population run folder",
    )
    p.add_argument(
        "--profile",
        default=None,
        choices=["quick", "default"],
        help="analysis budget (default: default; quick: seconds on a quick run; a resumed "
        "analysis keeps its own)",
    )
    p.add_argument(
        "--seeds",
        type=int,
        default=None,
        metavar="K",
        help="calibrations of different seeds, the run included (default 5; quick 3)",
    )
    p.add_argument(
        "--delta-f1",
        type=float,
        default=None,
        help="near-optimal set: every design within this of the best f1 (default 0.005)",
    )
    p.add_argument(
        "--seed", type=int, default=None, help="seed of the analysis (default: the run's seed)"
    )
    p.add_argument(
        "--corridor-scatter",
        choices=["edges", "sampled", "none"],
        default=None,
        help="corridors drawn from the band: its two edges (default), sampled curves, none",
    )
    p.add_argument(
        "--corridor-samples",
        type=int,
        default=None,
        help="curves drawn with --corridor-scatter sampled (default 4)",
    )
    p.add_argument(
        "--risk-spread",
        choices=["sd", "se"],
        default=None,
        help="uncertainty of the 50%%-risk target: the failure-moment SD (default) or its "
        "standard error SD/sqrt(n); the study's [failure_scatter] when it declares one, else "
        "Kerrigan et al. 2003 for the leg and thigh (n = 8); an assumption either way",
    )
    p.add_argument(
        "--sobol-method",
        choices=["auto", "simulator", "surrogate"],
        default=None,
        help="Sobol' indices on the simulator or a Kriging surrogate (auto: by budget)",
    )
    p.add_argument(
        "--sobol-n-base", type=int, default=None, help="Saltelli base rows (a power of 2)"
    )
    p.add_argument(
        "--reuse",
        nargs="+",
        default=[],
        metavar="RUN_DIR",
        help="finished runs of the same problem with other seeds, counted among --seeds",
    )
    p.add_argument(
        "--truth",
        default=None,
        help="a known design (CSV row or JSON 'variables'): the identifiability table is "
        "checked against it (synthetic corridors)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted analysis (or re-render a finished one)",
    )
    p.add_argument("--jobs", type=int, default=1, help="local worker processes (joblib)")
    p.add_argument(
        "--scheduler",
        type=scheduler_argument,
        metavar="tcp://HOST:PORT | local:N",
        help="evaluate on a Dask cluster instead of --jobs; needs pip install 'pedopt[dask]'",
    )
    p.add_argument(
        "--corridors", default=None, help="corridor folder (default: the run's config.toml)"
    )
    p.set_defaults(func=run)


def _resume_command(args: argparse.Namespace) -> str:
    """The command that continues this analysis (its settings are stored with it)."""
    words = ["pedopt", "uncertainty", str(args.run_dir), "--resume"]
    if args.corridors is not None:
        words += ["--corridors", str(args.corridors)]
    if args.scheduler is not None:
        words += ["--scheduler", args.scheduler]
    elif args.jobs != 1:
        words += ["--jobs", str(args.jobs)]
    return shlex.join(words)


def _span(rows: Any, source: str, low: str, high: str) -> str:
    """``a-b`` of one source's row, ``-`` when the source has no designs (``none``)."""
    lo, hi = float(rows.loc[source, low]), float(rows.loc[source, high])
    return f"{lo:.0f}-{hi:.0f}" if math.isfinite(lo) and math.isfinite(hi) else "-"


def _settings(args: argparse.Namespace, run_: Any, folder: Any) -> Any:
    """The analysis settings of run ``run_`` into ``folder``: a resumed analysis keeps its
    own (options given again must agree, checked), a new one takes the profile's with the
    options given and the run's seed unless ``--seed``."""
    import dataclasses

    from pedopt.uncertainty import files
    from pedopt.uncertainty.pipeline import load_settings_of
    from pedopt.uncertainty.settings import check_settings, uncertainty_settings

    overrides = {
        "seeds": args.seeds,
        "delta_f1": args.delta_f1,
        "corridor_scatter": args.corridor_scatter,
        "corridor_samples": args.corridor_samples,
        "risk_spread": args.risk_spread,
        "sobol_method": args.sobol_method,
        "sobol_n_base": args.sobol_n_base,
    }
    if args.resume and (folder / files.CONFIG).is_file():
        settings = load_settings_of(folder)
        given = {k: v for k, v in overrides.items() if v is not None}
        if args.seed is not None:
            given["seed"] = args.seed
        if args.profile is not None:
            given["profile"] = args.profile
        return check_settings(dataclasses.replace(settings, **given))
    seed = run_.settings.seed if args.seed is None else args.seed
    return uncertainty_settings(args.profile or "default", seed, **overrides)


def run(args: argparse.Namespace) -> int:
    import time
    from pathlib import Path

    from pedopt.population.layout import is_population_dir
    from pedopt.report import write_report
    from pedopt.rundir import open_run
    from pedopt.uncertainty import files
    from pedopt.uncertainty.pipeline import Progress, run_uncertainty
    from pedopt.uncertainty.settings import failure_scatter
    from pedopt.uncertainty.spread import interval_text

    if is_population_dir(args.run_dir):
        return _run_population(args)
    run_ = open_run(args.run_dir, corridor_dir=args.corridors)
    failure_scatter(run_.study)  # a study that states no risk-target spread: one line, now
    settings = _settings(args, run_, Path(args.run_dir) / files.FOLDER)
    print(
        f"pedopt: uncertainty of {run_.dir} ({run_.segment}, {settings.profile} profile, "
        f"{settings.seeds} seeds, corridor scatter {settings.corridor_scatter})",
        file=sys.stderr,
    )
    t0 = time.perf_counter()
    command = _resume_command(args)
    try:
        with sigterm_as_ctrl_c():
            result = run_uncertainty(
                args.run_dir,
                settings,
                jobs=args.jobs,
                scheduler=args.scheduler,
                reuse=args.reuse,
                resume=args.resume,
                truth=args.truth,
                corridor_dir=args.corridors,
                progress=Progress(),
            )
    except (RunInterrupted, KeyboardInterrupt) as exc:
        inner = f"{exc}; " if isinstance(exc, RunInterrupted) else ""
        raise RunInterrupted(
            f"{inner}interrupted; the analysis's checkpoints are safe; resume with: {command}",
            command,
        ) from None
    # the pipeline returns its results; the report, the top floor, is rendered here
    write_report(args.run_dir, corridor_dir=args.corridors)
    spread = result.injury_spread
    print(f"{run_.segment} injury moments (restraint moment at 50% risk), selected design:")
    for name in run_.study.configurations:
        rows = spread[spread["configuration"] == name].set_index("source")
        comb = rows.loc["combined"]
        print(
            f"  {name:20s} {interval_text(comb['selected_Nm'], comb['q05_Nm'], comb['q95_Nm'])}"
            f"  [combined; near-optimal {_span(rows, 'near_optimal', 'q05_Nm', 'q95_Nm')}, "
            f"seeds {_span(rows, 'seeds', 'min_Nm', 'max_Nm')}, "
            f"corridors {_span(rows, 'corridor_scatter', 'min_Nm', 'max_Nm')}, "
            f"risk target {_span(rows, 'risk_target', 'q05_Nm', 'q95_Nm')}; "
            f"paper {comb['paper_Nm']:.0f}]"
        )
    ident = result.identifiability
    yes = ident["identified"] == "yes"
    names = ", ".join(ident.loc[yes, "variable"]) or "none"
    print(f"identified by the corridors ({int(yes.sum())}/{len(ident)}): {names}")
    for region, info in result.manifest["sobol"].items():
        q2 = f", min Q2 {info['min_q2']:.3f}" if info["min_q2"] is not None else ""
        print(
            f"Sobol {region}: {info['method']}, {info['n_designs_simulated']} designs "
            f"({info['n_simulations']} simulations){q2}, {info['wall_s']:.0f} s"
        )
    print(f"wrote {result.folder} in {time.perf_counter() - t0:.0f} s")
    return 0


def _run_population(args: argparse.Namespace) -> int:
    """Every member of a population run, then what the corridor fit and each specimen
    identify (pedopt.uncertainty.population)."""
    from pedopt.errors import UserError
    from pedopt.population.layout import read_population
    from pedopt.report import write_report
    from pedopt.uncertainty import population
    from pedopt.uncertainty.pipeline import Progress

    # each names one run's files; a population's members have their own
    for flag, given in (("--reuse", args.reuse), ("--truth", args.truth)):
        if given:
            raise UserError(
                f"{flag} names one run's files; {args.run_dir} is a population run: analyse "
                "a member (RUN/specimens/<id> or RUN/corridor) alone to use it"
            )
    if args.corridors is not None:
        raise UserError(
            f"--corridors: {args.run_dir} is a population run, each member reads the corridor "
            "its config.toml records"
        )
    members = read_population(args.run_dir).members
    print(
        f"pedopt: uncertainty of the population run {args.run_dir} ({len(members)} members, "
        "one analysis each)",
        file=sys.stderr,
    )
    command = _resume_command(args)
    try:
        with sigterm_as_ctrl_c():
            results = population.analyse_population(
                args.run_dir,
                lambda run_, folder: _settings(args, run_, folder),
                jobs=args.jobs,
                scheduler=args.scheduler,
                resume=args.resume,
                progress=Progress(),
                after_member=lambda run_dir: write_report(run_dir),
            )
    except (RunInterrupted, KeyboardInterrupt) as exc:
        inner = f"{exc}; " if isinstance(exc, RunInterrupted) else ""
        raise RunInterrupted(
            f"{inner}interrupted; finished members and the analysis's checkpoints are safe; "
            f"resume with: {command}",
            command,
        ) from None
    _, summary = population.write_identifiability(args.run_dir, results)
    counts = {s: sum(r.status == s for r in results) for s in ("analysed", "kept", "skipped")}
    print(
        f"identifiability per member ({counts['analysed']} analysed, {counts['kept']} kept, "
        f"{counts['skipped']} skipped); near-optimal spread as a fraction of each range:"
    )
    print(population.summary_text(summary))
    for r in results:
        if r.status == "skipped":
            print(f"skipped {r.label}: {r.note}")
    print(f"wrote {population.LONG} and {population.SUMMARY} in {args.run_dir}")
    return 0
