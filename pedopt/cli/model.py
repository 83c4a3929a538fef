"""``pedopt model show``: the resolved segment model and its rigs."""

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
