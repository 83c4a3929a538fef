"""``pedopt simulate``: bending tests of one or more designs, with histories and a plot."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from pedopt.cli import add_study_arguments, study_target
from pedopt.cli.common import announce_compile
from pedopt.errors import UserError


def register(parser: argparse.ArgumentParser) -> None:
    add_study_arguments(parser)
    parser.add_argument(
        "--location",
        choices=["proximal_third", "mid_span", "distal_third"],
        help="ram location of a shipped configuration (SEGMENT_LOCATION)",
    )
    parser.add_argument(
        "--configuration", metavar="NAME", help="a configuration of the study, by name"
    )
    parser.add_argument(
        "--params",
        help="CSV (one design per row, named variable columns) or a "
        "selected.json; default: the paper's Table 4 design",
    )
    parser.add_argument(
        "--dt", type=float, default=1e-5, help="time step in s, at most 1e-4 (default 1e-5)"
    )
    parser.add_argument("--speed", type=float, help="ram speed in m/s (default: the corridor's)")
    parser.add_argument(
        "--output-interval",
        type=float,
        metavar="SECONDS",
        help="history sample interval in s: a whole number of --dt steps, fine enough for "
        "--cfc (default: 1e-4 s, or finer so that the corridor gets 200 samples)",
    )
    parser.add_argument(
        "--out",
        help="write the histories to this CSV, the filtered channel f1 compares beside the "
        "raw ones",
    )
    parser.add_argument("--plot", help="write a moment-deflection plot over the corridor (PNG)")
    parser.add_argument(
        "--cfc",
        type=float,
        help="SAE J211 class of the filtered channel written to --out and drawn on the plot: "
        "60, 180, 600 or 1000 (0: raw only; default: the study's moment_filter_cfc, the one "
        "f1 compares, 180 in the shipped settings)",
    )
    parser.add_argument("--corridors", help="corridor folder (default: the shipped corridors/)")
    parser.set_defaults(func=run)


# the histories' default sampling, pedopt.sim.types.DEFAULT_OUTPUT_INTERVAL_S (not imported
# here, so that --help needs only argparse)
HISTORY_INTERVAL_S = 1e-4
MAX_STEPS = 10_000_000  # ~20 s of the compiled engine per design, and its histories in memory


def _check_number(value: float | None, option: str, ok: bool, expected: str) -> None:
    if value is not None and not ok:
        raise UserError(f"{option} {float(value):g}: expected {expected}")


def check_options(args: argparse.Namespace) -> None:
    """Refuse bad numeric options and unwritable outputs by their command-line names."""
    from pedopt.filters import check_cfc
    from pedopt.io import check_writable

    _check_number(
        args.dt,
        "--dt",
        math.isfinite(args.dt) and 0 < args.dt <= HISTORY_INTERVAL_S,
        f"a time step in (0, {HISTORY_INTERVAL_S:g}] s (at most the histories' sample interval)",
    )
    if args.speed is not None:
        _check_number(
            args.speed,
            "--speed",
            math.isfinite(args.speed) and args.speed > 0,
            "a positive ram speed in m/s",
        )
    interval = args.output_interval
    if interval is not None:
        _check_number(
            interval,
            "--output-interval",
            math.isfinite(interval) and interval >= args.dt,
            f"a sample interval in s, at least the time step --dt {args.dt:g} s",
        )
        steps = interval / args.dt
        _check_number(
            interval,
            "--output-interval",
            abs(steps - round(steps)) <= 1e-6 * steps,
            f"a whole number of --dt {args.dt:g} s steps",
        )
    if args.cfc is not None:
        check_cfc(args.cfc, "--cfc")
    for option in ("out", "plot"):
        if getattr(args, option):
            check_writable(getattr(args, option), option=f"--{option}")


def check_resolvable(cfc: float, interval: float) -> None:
    """Refuse an ``--output-interval`` too coarse for the CFC (J211's 4 x corner rule).

    Every J211 class resolves the default 1e-4 s and anything finer.
    """
    from pedopt.filters import cfc_coefficients

    if cfc == 0:
        return
    try:
        cfc_coefficients(cfc, interval)
    except ValueError:
        raise UserError(
            f"--output-interval {interval:g}: expected less than "
            f"{1.0 / (4.0 * 2.0775 * cfc):.3g} s, the coarsest sampling CFC {cfc:g} can "
            "filter (a finer interval or a lower --cfc)"
        ) from None


def check_steps(duration_s: float, dt: float, what: str) -> None:
    """Refuse a test so slow, or a step so small, that one design would never finish.

    ``what`` names the motion (``--speed 0.01 m/s``, ``the rig's 1.5 m/s``, ...).
    """
    steps = duration_s / dt
    if steps > MAX_STEPS:
        raise UserError(
            f"{what} with --dt {dt:g} s needs {steps:.3g} time steps; expected at most "
            f"{MAX_STEPS:.0e} (a faster --speed or a larger --dt)"
        )


def _duration(spec: Any, travel_m: float, speed: float | None) -> tuple[float, str]:
    """How long the impactor moves (an upper bound for a table), and the motion in words."""
    if speed is not None:
        return travel_m / speed, f"--speed {speed:g} m/s over {travel_m * 1e3:.0f} mm"
    if spec.motion_table is not None:
        return float(spec.motion_table[0][-1]), "the rig's displacement table"
    return travel_m / spec.speed_m_s, (
        f"the rig's {spec.speed_m_s:g} m/s over {travel_m * 1e3:.0f} mm"
    )


def study_filter_cfc(args: argparse.Namespace) -> float:
    """The CFC f1 filters with: ``moment_filter_cfc`` of the study's optimiser profile."""
    from pedopt.optimise.settings import load_settings
    from pedopt.study import study_optimiser

    settings_file, profile = study_optimiser(study_target(args))
    if settings_file is not None and not settings_file.is_file():
        # only the class is wanted here; a study folder copied without its settings still runs
        cfc = load_settings("default").objectives.moment_filter_cfc
        print(
            f"note: the study's optimiser settings {settings_file} do not exist; the filtered "
            f"channel uses the shipped default profile's CFC {cfc:g} (--cfc sets it)"
        )
        return cfc
    return load_settings(profile or "default", settings_file).objectives.moment_filter_cfc


def filtered_column(corridor: Any, cfc: float) -> str:
    """``moment_filtered_cfc180_Nm``, or ``force_filtered_cfc180_N`` for a force corridor."""
    unit = "Nm" if corridor.quantity == "moment" else "N"
    return f"{corridor.quantity}_filtered_cfc{cfc:g}_{unit}"


def histories(result: Any, corridor: Any, cfc: float) -> Any:
    """Every design's histories; beside the raw channel the corridor holds, the channel f1
    compares: filtered as the objective filters it (NaN for a design that did not run
    through, which f1 does not compare)."""
    import numpy as np
    import pandas as pd

    from pedopt.objectives import corridor_channel

    if cfc:
        filtered = corridor_channel(result, corridor, cfc)[1]
        through = np.all(np.isfinite(filtered), axis=1)
    if corridor.quantity == "moment":
        raw = "moment_Nm"
    else:
        raw = "support_force_N" if result.force_channel == "supports" else "ram_force_N"
    frames = []
    for i in range(result.n_designs):
        f = result.frame(i)
        f.insert(0, "design", i)
        if cfc:
            values = filtered[i, : len(f)] if through[i] else np.nan
            f.insert(f.columns.get_loc(raw) + 1, filtered_column(corridor, cfc), values)
        frames.append(f)
    return pd.concat(frames, ignore_index=True)


def read_params(path: Path, space: Any) -> Any:
    """Designs from a CSV of named variable columns or a ``selected.json``."""
    import pandas as pd

    if not path.is_file():
        raise UserError(f"--params {path}: no such file")
    if path.suffix == ".json":
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise UserError(
                f"--params {path}: not valid JSON ({exc.msg}, line {exc.lineno})"
            ) from None
        frame = pd.DataFrame([data.get("variables", data)])
    else:
        try:
            frame = pd.read_csv(path)
        except pd.errors.EmptyDataError:
            raise UserError(
                f"--params {path}: the file is empty; expected a header of variable names "
                "and one design per row"
            ) from None
        if frame.empty:
            raise UserError(
                f"--params {path}: the file has a header but no designs; expected one design "
                "per row under the header"
            )
    return space.from_frame(frame)


def run(args: argparse.Namespace) -> int:
    check_options(args)
    import numpy as np

    from pedopt.io import atomic_write_csv
    from pedopt.sim.simulate import MIN_CORRIDOR_SAMPLES, simulate
    from pedopt.study import load_study

    study = load_study(study_target(args), corridor_dir=args.corridors)
    if (args.location is None) == (args.configuration is None):
        raise UserError("give --location (shipped segments) or --configuration NAME")
    name = args.configuration or f"{study.segment}_{args.location}"
    if name not in study.rigs:
        raise UserError(
            f"no configuration {name!r} in this study (with the corridors of "
            f"{study.corridor_dir}); available: {', '.join(study.rigs)}"
        )
    space = study.space
    if args.params:
        X = read_params(Path(args.params), space)
        source = str(args.params)
    else:
        X = space.table4()
        source = "Table 4 design (completed by config defaults)"
    corridor = study.corridors[name]
    cfc = args.cfc if args.cfc is not None else study_filter_cfc(args)
    changes: dict[str, Any] = {"dt": args.dt}
    if args.speed is not None:
        changes["ram_speed"] = args.speed
    if args.output_interval is not None:
        check_resolvable(cfc, args.output_interval)
        changes["output_interval"] = args.output_interval
    options = study.sim_options(name, **changes)
    duration, motion = _duration(study.rigs[name].spec, options.travel, args.speed)
    check_steps(duration, args.dt, motion)
    announce_compile(options.engine)
    res = simulate(study.rigs[name], space.decode(X), options)
    out = Path(args.out) if args.out else None
    if out:
        atomic_write_csv(out, histories(res, corridor, cfc))
    statuses = res.status_names()
    for i in range(res.n_designs):
        peak = np.nanmax(res.moment[i])
        print(
            f"design {i}: {statuses[i]}, peak segment moment {peak:.1f} Nm, "
            f"{np.nanmax(res.deflection[i]) * 1e3:.1f} mm ram travel"
        )
    samples = study.corridor_duration(name, args.speed) / (res.time[1] - res.time[0])
    print(
        f"simulated {res.n_designs} design(s) of {name} ({source}) at dt = {args.dt:g} s, "
        f"sampled every {options.output_interval:.3g} s ({samples:.0f} samples over the "
        "corridor)" + (f"; histories in {out}" if out else "")
    )
    if samples < MIN_CORRIDOR_SAMPLES:
        print(
            f"note: fewer than {MIN_CORRIDOR_SAMPLES} samples over the corridor; a smaller "
            "--dt (and --output-interval) gives more"
        )
    if out and cfc:
        print(f"filtered channel: {filtered_column(corridor, cfc)} (SAE J211 CFC {cfc:g})")
    if args.plot:
        from pedopt import plotting

        fig = plotting.plot_moment_deflection(res, corridor, cfc=cfc, speed_m_s=args.speed)
        print(f"plot: {plotting.save(fig, args.plot)}")
        note = plotting.speed_note(corridor, args.speed)
        if note:
            print(f"note: the plot's {note}; the two are not like for like")
    return 0
