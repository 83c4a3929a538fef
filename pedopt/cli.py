"""The ``pedopt`` command line: one entry point, one subcommand per job."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pedopt import __version__


class UserError(Exception):
    """A problem with the user's input: printed as one clear line, exit status 2."""


# ------------------------------------------------------------------ model show
def _cmd_model_show(args: argparse.Namespace) -> int:
    from pedopt.study import load_study

    study = load_study(args.segment, corridor_dir=args.corridors)
    data: dict[str, Any] = study.model.to_dict()
    space = study.space
    default = space.table4()
    chars = space.decode(default)
    data["restraint_defaults"] = {
        "source": "Table 4, completed by the documented defaults of the config",
        **chars.tables(0, space.restraints),
    }
    data["variables"] = [
        {
            "name": n,
            "lower": float(lo),
            "upper": float(hi),
            "unit": space.units(n),
            "table4": float(v),
        }
        for n, lo, hi, v in zip(space.names, space.lower, space.upper, default[0], strict=True)
    ]
    data["rigs"] = {name: rig.to_dict() for name, rig in study.rigs.items()}
    if args.json:
        print(json.dumps(data, indent=2))
        return 0
    print(
        f"{args.segment}: {len(data['bodies'])} bodies, total {data['total_mass_kg']:.3f} kg "
        f"(Table 1), {space.n_var} decision variables"
    )
    for b in data["bodies"]:
        cg = ", ".join(f"{v * 1e3:.1f}" for v in b["cg_m"])
        print(
            f"  {b['name']}: {b['mass_kg']:.3f} kg, Ixx {b['inertia_kgm2']['Ixx']:.3e} kg m^2, "
            f"CG ({cg}) mm"
        )
    for j in data["joints"]:
        pos = ", ".join(f"{v * 1e3:.2f}" for v in j["position_m"])
        print(
            f"  joint {j['name']}: ({pos}) mm, rotation about X "
            f"{j['rotation_x_rad'] * 57.29578:.2f} deg"
        )
    for name, rig in study.rigs.items():
        print(
            f"  rig {name}: span {rig.span * 1e3:.1f} mm, ram at {rig.ram_position:.3f} of span, "
            f"{len(rig.facet_body)} facets under the ram, {rig.ram_speed} m/s"
        )
    print("  (use --json for the complete resolved model and rigs in SI units)")
    return 0


# ------------------------------------------------------------------ simulate
def _cmd_simulate(args: argparse.Namespace) -> int:
    import numpy as np
    import pandas as pd

    from pedopt.io import atomic_write_csv
    from pedopt.study import load_study

    study = load_study(args.segment, corridor_dir=args.corridors)
    name = f"{args.segment}_{args.location}"
    if name not in study.rigs:
        raise UserError(
            f"no {args.segment} configuration at {args.location!r}; available: "
            + ", ".join(c.split("_", 1)[1] for c in study.rigs)
        )
    space = study.space
    if args.params:
        path = Path(args.params)
        if path.suffix == ".json":
            data = json.loads(path.read_text())
            frame = pd.DataFrame([data.get("variables", data)])
        else:
            frame = pd.read_csv(path)
        X = space.from_frame(frame)
        source = str(path)
    else:
        X = space.table4()
        source = "Table 4 design (completed by config defaults)"
    changes: dict[str, Any] = {"dt": args.dt}
    if args.speed is not None:
        changes["ram_speed"] = args.speed
    options = study.sim_options(name, **changes)
    from pedopt.sim.simulate import simulate

    res = simulate(study.rigs[name], space.decode(X), options)
    frames = []
    for i in range(res.n_designs):
        f = res.frame(i)
        f.insert(0, "design", i)
        frames.append(f)
    table = pd.concat(frames, ignore_index=True)
    out = Path(args.out) if args.out else None
    if out:
        atomic_write_csv(out, table)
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
        from pedopt.plots import plot_moment_deflection

        plot_moment_deflection(res, study.corridors[name], args.plot, cfc=args.cfc)
        print(f"plot: {args.plot}")
    return 0


# ------------------------------------------------------------------ optimise
def _cmd_optimise(args: argparse.Namespace) -> int:
    from pedopt.optimise.driver import execute, start_run
    from pedopt.optimise.settings import load_settings

    settings = load_settings(args.profile, args.config)
    run = start_run(
        args.segment,
        settings,
        out_dir=args.out,
        corridor_dir=args.corridors,
        resume=args.resume,
        jobs=args.jobs,
        scheduler=args.scheduler,
    )
    print(
        f"pedopt: {args.segment} calibration ({settings.profile} profile) in {run.dir}",
        file=sys.stderr,
    )
    result = execute(run)
    sel = result.selected
    print(f"selected design (eval {sel['eval']}): f1 = {sel['f1']:.4f}, f2 = {sel['f2']:.4f}")
    for name, m in sel["per_configuration"].items():
        print(
            f"  {name}: normalised RMS {m['nrms'] * 100:.2f} %, inside band "
            f"{m['inside'] * 100:.1f} %"
        )
    print(
        f"{result.evaluations.shape[0]} designs evaluated; {len(result.pareto)} on the front; "
        f"stopped: {run.stop_reason}"
    )
    if not args.no_report:
        from pedopt.injury import format_table, injury_moments
        from pedopt.report import write_report

        table = injury_moments(run.dir, "selected", corridor_dir=args.corridors)
        print(format_table(table))
        print(f"report: {write_report(run.dir, corridor_dir=args.corridors)}")
    print(f"results: {run.dir}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Assemble the parser; each job's module registers its own subcommand."""
    from pedopt import bench, corridors, export, injury, report

    parser = argparse.ArgumentParser(
        prog="pedopt",
        description="Calibrate multi-body pedestrian leg and thigh models against "
        "dynamic three-point-bending corridors (after Kerrigan et al.).",
    )
    parser.add_argument("--version", action="version", version=f"pedopt {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    model = sub.add_parser("model", help="inspect the segment models")
    model_sub = model.add_subparsers(dest="model_command", metavar="ACTION", required=True)
    show = model_sub.add_parser("show", help="print the resolved model and bending rigs")
    show.add_argument("segment", choices=["leg", "thigh"])
    show.add_argument("--json", action="store_true", help="complete model in SI units as JSON")
    show.add_argument("--corridors", help="corridor folder (default: the shipped corridors/)")
    show.set_defaults(func=_cmd_model_show)

    corridors.register_cli(sub)

    sim = sub.add_parser("simulate", help="simulate bending tests of one or more designs")
    sim.add_argument("segment", choices=["leg", "thigh"])
    sim.add_argument(
        "--location", required=True, choices=["proximal_third", "mid_span", "distal_third"]
    )
    sim.add_argument(
        "--params",
        help="CSV (one design per row, named variable columns) or a "
        "selected.json; default: the paper's Table 4 design",
    )
    sim.add_argument("--dt", type=float, default=1e-5, help="time step in s (default 1e-5)")
    sim.add_argument("--speed", type=float, help="ram speed in m/s (default: the corridor's)")
    sim.add_argument("--out", help="write the histories to this CSV")
    sim.add_argument("--plot", help="write a moment-deflection plot over the corridor (PNG)")
    sim.add_argument(
        "--cfc",
        type=float,
        default=180.0,
        help="also draw the SAE J211 CFC-filtered moment (0: raw only; default 180)",
    )
    sim.add_argument("--corridors", help="corridor folder (default: the shipped corridors/)")
    sim.set_defaults(func=_cmd_simulate)

    from pedopt.parallel import scheduler_argument

    opt = sub.add_parser("optimise", help="calibrate a segment (Kriging DOE + NSGA-II)")
    opt.add_argument("segment", choices=["leg", "thigh"])
    opt.add_argument("--profile", default="default", help="profile of configs/optimise.toml")
    opt.add_argument("--config", help="optimiser settings file (default configs/optimise.toml)")
    opt.add_argument("--out", help="run directory (default runs/SEGMENT-TIMESTAMP)")
    opt.add_argument("--resume", metavar="RUN_DIR", help="continue an interrupted run")
    opt.add_argument("--jobs", type=int, default=1, help="local worker processes (joblib)")
    opt.add_argument(
        "--scheduler",
        type=scheduler_argument,
        metavar="tcp://HOST:PORT | local:N",
        help="evaluate on a Dask cluster (its address) or on a LocalCluster of N worker "
        "processes started here, instead of --jobs; needs pip install 'pedopt[dask]'",
    )
    opt.add_argument("--corridors", help="corridor folder (default: the shipped corridors/)")
    opt.add_argument(
        "--no-report",
        action="store_true",
        help="skip the injury moments and the HTML report at the end",
    )
    opt.set_defaults(func=_cmd_optimise)

    injury.register_cli(sub)
    export.register_cli(sub)
    report.register_cli(sub)
    bench.register_cli(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (UserError, ValueError, FileNotFoundError, FileExistsError) as exc:
        print(f"pedopt: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
