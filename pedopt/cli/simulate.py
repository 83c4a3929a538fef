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
    parser.add_argument("--out", help="write the histories to this CSV")
    parser.add_argument("--plot", help="write a moment-deflection plot over the corridor (PNG)")
    parser.add_argument(
        "--cfc",
        type=float,
        default=180.0,
        help="also draw the SAE J211 CFC-filtered moment: 60, 180, 600 or 1000 (0: raw "
        "only; default 180)",
    )
    parser.add_argument("--corridors", help="corridor folder (default: the shipped corridors/)")
    parser.set_defaults(func=run)


HISTORY_INTERVAL_S = 1e-4  # SimOptions' default sampling of the histories
MAX_STEPS = 10_000_000  # ~20 s of the compiled engine per design, and its histories in memory


def _check_number(value: float | None, option: str, ok: bool, expected: str) -> None:
    if value is not None and not ok:
        raise UserError(f"{option} {float(value):g}: expected {expected}")


def check_options(args: argparse.Namespace) -> None:
    """Refuse bad numeric options and unwritable outputs by their command-line names."""
    from pedopt.filters import cfc_coefficients, check_cfc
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
    check_cfc(args.cfc, "--cfc")
    if args.cfc > 0:
        highest = 1.0 / (4.0 * 2.0775 * HISTORY_INTERVAL_S)
        try:
            cfc_coefficients(args.cfc, HISTORY_INTERVAL_S)
        except ValueError:
            raise UserError(
                f"--cfc {args.cfc:g}: expected a class below {highest:.0f}, which the "
                f"{HISTORY_INTERVAL_S:g} s sample interval of the histories can resolve "
                "(0: raw moment only)"
            ) from None
    for option in ("out", "plot"):
        if getattr(args, option):
            check_writable(getattr(args, option), option=f"--{option}")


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
    import pandas as pd

    from pedopt.io import atomic_write_csv
    from pedopt.sim.simulate import simulate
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
    changes: dict[str, Any] = {"dt": args.dt}
    if args.speed is not None:
        changes["ram_speed"] = args.speed
    options = study.sim_options(name, **changes)
    duration, motion = _duration(study.rigs[name].spec, options.travel, args.speed)
    check_steps(duration, args.dt, motion)
    announce_compile(options.engine)
    res = simulate(study.rigs[name], space.decode(X), options)
    out = Path(args.out) if args.out else None
    if out:
        frames = []
        for i in range(res.n_designs):
            f = res.frame(i)
            f.insert(0, "design", i)
            frames.append(f)
        atomic_write_csv(out, pd.concat(frames, ignore_index=True))
    statuses = res.status_names()
    for i in range(res.n_designs):
        peak = np.nanmax(res.moment[i])
        print(
            f"design {i}: {statuses[i]}, peak segment moment {peak:.1f} Nm, "
            f"{np.nanmax(res.deflection[i]) * 1e3:.1f} mm ram travel"
        )
    print(
        f"simulated {res.n_designs} design(s) of {name} ({source}) at dt = {args.dt:g} s"
        + (f"; histories in {out}" if out else "")
    )
    if args.plot:
        from pedopt import plotting

        corridor = study.corridors[name]
        fig = plotting.plot_moment_deflection(res, corridor, cfc=args.cfc, speed_m_s=args.speed)
        print(f"plot: {plotting.save(fig, args.plot)}")
        note = plotting.speed_note(corridor, args.speed)
        if note:
            print(f"note: the plot's {note}; the two are not like for like")
    return 0
