"""``pedopt model show``: the resolved segment model and its rigs; ``model scale``: a model
(and its rig) scaled to a subject by equal-stress equal-velocity similitude."""

from __future__ import annotations

import argparse
import json
from typing import Any

from pedopt.cli import add_study_arguments, study_target


def register(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="model_command", metavar="ACTION", required=True)
    show = sub.add_parser("show", help="print the resolved model and bending rigs")
    add_study_arguments(show)
    show.add_argument("--json", action="store_true", help="complete model in SI units as JSON")
    show.add_argument("--corridors", help="corridor folder (default: the shipped corridors/)")
    show.set_defaults(func=run)
    scale = sub.add_parser(
        "scale",
        help="write a model file (and a rig file) scaled to a subject by mass or length",
        description="Scale a model file to a subject by equal-stress equal-velocity "
        "similitude: lengths x lambda_L, masses x lambda_L^3, inertias x lambda_L^5, "
        "restraint moments x lambda_L^3, rotational damping x lambda_L^4; angles and "
        "stresses kept (docs/rigs-and-studies.md, 'Scaling a model to a subject').",
    )
    scale.add_argument("model_file", metavar="MODEL.toml", help="the reference model file")
    size = scale.add_mutually_exclusive_group(required=True)
    size.add_argument(
        "--mass-kg", type=float, help="the subject's mass (kg): lambda_L = (M / reference)^(1/3)"
    )
    size.add_argument(
        "--length-mm", type=float, help="the subject's length (mm): lambda_L = L / reference"
    )
    ref = scale.add_mutually_exclusive_group()
    ref.add_argument(
        "--reference-mass-kg",
        type=float,
        help="the reference subject's mass (default: the model's total section mass)",
    )
    ref.add_argument(
        "--reference-length-mm",
        type=float,
        help="the reference subject's length (default: the model's landmark-to-landmark length)",
    )
    scale.add_argument("--subject-id", help="the subject's id, recorded in [scaled_from]")
    scale.add_argument("--out", required=True, metavar="SCALED.toml", help="the scaled model file")
    scale.add_argument("--rig", metavar="RIG.toml", help="a rig file to scale the same way")
    scale.add_argument("--rig-out", metavar="SCALED_RIG.toml", help="the scaled rig file")
    scale.set_defaults(func=run_scale)


def run(args: argparse.Namespace) -> int:
    from pedopt.study import load_study

    study = load_study(study_target(args), corridor_dir=args.corridors)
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
        f"{study.segment}: {len(data['bodies'])} bodies, total {data['total_mass_kg']:.3f} kg, "
        f"{space.n_var} decision variables, {data['bending_plane']} bending"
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
        s = rig.spec
        speed = f"{s.speed_m_s:g} m/s" if s.speed_m_s else "displacement table"
        print(
            f"  {name}: rig {s.name} ({s.support_kind}, {s.loading.replace('_', '-')}), span "
            f"{rig.span * 1e3:.1f} mm, load at {rig.ram_position:.3f} of span, "
            f"{len(rig.facet_body)} facets under the impactor, {speed}"
        )
    print("  (use --json for the complete resolved model and rigs in SI units)")
    return 0


def run_scale(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pedopt.errors import UserError
    from pedopt.model.scaling import check_loads, scale_model, subject_scale
    from pedopt.model.segment import load_segment
    from pedopt.sim.rig import load_rig_spec
    from pedopt.sim.rig_scaling import scale_rig, scaled_rig_text

    if (args.rig is None) != (args.rig_out is None):
        given, missing = ("--rig", "--rig-out") if args.rig else ("--rig-out", "--rig")
        raise UserError(f"{given} needs {missing} (where to write the scaled rig)")
    for kind, path in (("model", args.model_file), ("rig", args.rig)):
        if path is not None and not Path(path).is_file():
            raise UserError(f"{path}: no such {kind} file")
    for option, out, source in (
        ("--out", args.out, args.model_file),
        ("--rig-out", args.rig_out, args.rig),
    ):
        if out is not None and Path(out).resolve() == Path(source).resolve():
            raise UserError(f"{option} {out} is the source file itself; expected a new file")
    subject: dict[str, Any] = {}
    if args.subject_id is not None:
        subject["id"] = args.subject_id
    if args.mass_kg is not None:
        subject["mass_kg"] = args.mass_kg
    else:
        subject["length_mm"] = args.length_mm
    sizes = {
        "mass_kg": args.mass_kg,
        "length_mm": args.length_mm,
        "reference_mass_kg": args.reference_mass_kg,
        "reference_length_mm": args.reference_length_mm,
    }
    if args.rig is not None:  # check the scaled rig before anything is written
        scale = subject_scale(load_segment(Path(args.model_file)), **sizes)
        text, side = scaled_rig_text(args.rig, scale)
        check_loads(text, Path(args.rig_out), load_rig_spec, scale, side)
    scale = scale_model(
        args.model_file,
        args.out,
        **sizes,
        subject=subject,
    )
    print(
        f"lambda_L {scale.length:.6g}, lambda_m {scale.mass:.6g} (subject {scale.basis} "
        f"{scale.subject:g} {scale.unit} against {scale.reference:.6g} {scale.unit}, "
        f"{scale.reference_source})"
    )
    print(f"wrote {args.out}")
    if args.rig is not None:
        print(f"wrote {scale_rig(args.rig, args.rig_out, scale)}")
    return 0
