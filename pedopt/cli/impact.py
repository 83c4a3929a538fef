"""``pedopt impact``: the calibrated leg and thigh struck laterally by a vehicle front."""

from __future__ import annotations

import argparse
from pathlib import Path

from pedopt.cli.common import positive_float


def register(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Strike the calibrated limb (planar, frontal plane) with a vehicle front moving at a "
        "set speed; report injuries as they happen and compare with the paper's targets. "
        "Without runs, the paper's Table 4 design and injury values are struck."
    )
    p.add_argument("--leg", metavar="RUN_DIR", help="a finished leg calibration (default Table 4)")
    p.add_argument("--thigh", metavar="RUN_DIR", help="a finished thigh calibration")
    p.add_argument(
        "--design",
        default="selected",
        help="the leg run's design(s): 'selected' (default), 'all' (its Pareto front, one "
        "batch) or ids '3,7'",
    )
    p.add_argument("--thigh-design", default="selected", help="the thigh run's design")
    p.add_argument("--vehicle", help="vehicle file (default configs/vehicles/sedan.toml)")
    p.add_argument(
        "--sharp-lower-ridge",
        action="store_true",
        help="use the vehicle file's [[ridge]] band in place of the band it replaces",
    )
    p.add_argument("--pedestrian", help="pedestrian file (default configs/impact/pedestrian.toml)")
    p.add_argument("--speed", type=positive_float, help="m/s (default the vehicle file's, 11.1)")
    p.add_argument(
        "--duration", type=positive_float, default=35.0, help="ms (default 35, as the paper)"
    )
    p.add_argument("--out", default="impact", help="output folder (default ./impact)")
    p.add_argument("--no-plots", action="store_true", help="write the tables only")
    p.add_argument("--animate", action="store_true", help="also write impact.gif")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import time

    from pedopt.impact import outputs, pipeline
    from pedopt.impact.report import write_report
    from pedopt.io import check_writable

    check_writable(args.out, option="--out", folder=True)
    start = time.perf_counter()
    st = pipeline.strike_designs(
        leg_run=args.leg,
        thigh_run=args.thigh,
        design=args.design,
        thigh_design=args.thigh_design,
        vehicle=args.vehicle,
        sharp_lower_ridge=True if args.sharp_lower_ridge else None,
        pedestrian=args.pedestrian,
        speed=args.speed,
        duration=args.duration * 1e-3,
    )
    elapsed = time.perf_counter() - start
    files = pipeline.write(st, args.out, plots=not args.no_plots, animate=args.animate)
    files["report"] = write_report(st, Path(args.out))  # reports are the commands' to render
    print(
        f"struck {st.model.n} design(s) at {st.model.speed:g} m/s for {args.duration:g} ms "
        f"(dt {st.dt:g} s) in {elapsed:.1f} s; planar frontal model: no contralateral leg, "
        "no sagittal stance offset, no torso"
    )
    for line in outputs.summary(st):
        print(line)
    targets = outputs.targets_frame(st)
    targets = targets[targets["design"] == 0]
    print(f"targets of design {st.model.labels[0]} (pedopt | paper; not tuned):")
    for _, r in targets.iterrows():
        print(f"  {r['quantity']:<40} {r['pedopt']:8.2f} | {r['paper']:6.1f} {r['unit']}")
    for path in files.values():
        print(f"wrote {path}")
    return 0
