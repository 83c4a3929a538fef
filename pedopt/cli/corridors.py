"""``pedopt corridors check|show|import|plot``: corridor files from the command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from pedopt.cli.common import positive_float
from pedopt.errors import UserError
from pedopt.vocab import CONFIGURATIONS, LOCATIONS, PROVENANCES


def register(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="corridors_command", metavar="ACTION", required=True)
    dir_help = "corridor folder (default: $PEDOPT_CORRIDORS or the repository's corridors/)"

    q = sub.add_parser("check", help="validate every corridor file in a folder")
    q.add_argument("--dir", default=None, help=dir_help)
    q.set_defaults(func=_check)

    q = sub.add_parser("show", help="table of corridors with their key numbers and provenance")
    q.add_argument(
        "name",
        nargs="?",
        default=None,
        help="one configuration, the paper's or a study's own (default: all in the folder)",
    )
    q.add_argument("--dir", default=None, help=dir_help)
    q.set_defaults(func=_show)

    q = sub.add_parser(
        "import", help="import digitised average/upper/lower curves (e.g. WebPlotDigitizer)"
    )
    q.add_argument("--average", help="x,y file of the corridor average")
    q.add_argument("--upper", help="x,y file of the upper bound")
    q.add_argument("--lower", help="x,y file of the lower bound")
    q.add_argument(
        "--curves",
        metavar="FILE",
        help="instead of the three: one file of named curves side by side "
        "(WebPlotDigitizer 'Export all': a row of dataset names, then X,Y,X,Y...)",
    )
    q.add_argument(
        "--datasets",
        default="average,upper,lower",
        metavar="AVERAGE,UPPER,LOWER",
        help="with --curves: the names of the average, upper and lower datasets "
        "(case-insensitive; default average,upper,lower)",
    )
    q.add_argument(
        "--configuration",
        required=True,
        metavar="NAME",
        help=f"one of the paper's ({', '.join(CONFIGURATIONS)}) or a study's own name",
    )
    _own_configuration_arguments(q)
    q.add_argument(
        "--study",
        metavar="STUDY.toml",
        help="take segment, location and ram position (and, unless given, the ram speed) "
        "from this study's configuration NAME and its rig",
    )
    _output_arguments(q)
    _kind_arguments(q)
    _dialect_arguments(q)
    q.add_argument(
        "--grid-step",
        "--grid-step-mm",
        dest="grid_step",
        type=float,
        default=0.5,
        help="grid step of the corridor, in its x unit (mm or ms; default 0.5)",
    )
    q.add_argument(
        "--order-tolerance",
        type=float,
        default=0.02,
        help="largest crossing of a bound over the average that is repaired (set to the "
        "average, and reported), as a fraction of the average's peak (default 0.02: "
        "covers digitising noise of 0.2-0.4 %% of full scale per curve; 0 repairs nothing)",
    )
    _sidecar_arguments(q)
    q.add_argument("--provenance", choices=list(PROVENANCES), default="digitized")
    _trust_units_argument(q)
    q.set_defaults(func=_import, ram_speed_m_s=None)

    q = sub.add_parser(
        "build", help="build a corridor from specimen curves (point-wise or arc-length)"
    )
    q.add_argument(
        "--specimens",
        required=True,
        metavar="DIR",
        help="folder with one curve file per specimen and metadata.csv",
    )
    q.add_argument(
        "--metadata",
        default=None,
        help="specimen table (columns specimen, mass_kg, length_mm, sex, age, exclude; "
        "default DIR/metadata.csv)",
    )
    q.add_argument(
        "--configuration",
        required=True,
        metavar="NAME",
        help=f"one of the paper's ({', '.join(CONFIGURATIONS)}) or a study's own name",
    )
    _own_configuration_arguments(q)
    q.add_argument(
        "--synthetic",
        action="store_true",
        help="the specimen curves are generated, not measured (provenance synthetic)",
    )
    q.add_argument("--method", choices=["pointwise", "arclength"], default="pointwise")
    q.add_argument("--k", type=float, default=1.0, help="corridor half-width in SDs (default 1)")
    q.add_argument(
        "--n-points", type=int, default=200, help="points of the corridor / arc-length resampling"
    )
    ref = q.add_mutually_exclusive_group(required=True)
    ref.add_argument(
        "--reference-mass-kg",
        type=float,
        help="scale to a reference subject of this body mass (lambda = (m_ref/m)^(1/3))",
    )
    ref.add_argument(
        "--reference-length-mm",
        type=float,
        help="scale to a reference subject of this length (lambda = L_ref/L, metadata length_mm)",
    )
    ref.add_argument("--no-scaling", action="store_true", help="use the curves unscaled")
    q.add_argument(
        "--reference-description",
        default="",
        help="what the reference subject is and where its mass or length comes from, "
        "e.g. '50th percentile male, mass from <source>' (written to the sidecar)",
    )
    q.add_argument(
        "--extent",
        choices=["shared", "all"],
        default="shared",
        help="pointwise: grid up to the earliest curve end (shared) or each curve's own end",
    )
    q.add_argument(
        "--min-curves",
        type=int,
        default=2,
        help="pointwise --extent all: fewest curves a point needs (default 2)",
    )
    q.add_argument(
        "--registration", action="store_true", help="arclength: register the curves (warp s)"
    )
    q.add_argument(
        "--min-width",
        type=float,
        default=0.0,
        help="arclength: minimum corridor width as a fraction of the mean range (default 0)",
    )
    q.add_argument(
        "--columns",
        default=None,
        metavar="X,Y",
        help="pick two columns by header name from wider specimen files",
    )
    q.add_argument(
        "--time-column",
        default=None,
        metavar="NAME",
        help="with --columns DISPLACEMENT,Y and --abscissa deflection: the time column (ms, "
        "after --time-scale); writes build/NAME/motion_table.csv, the mean "
        "displacement-time for a rig's [motion] table_ms_mm",
    )
    q.add_argument(
        "--time-scale",
        type=positive_float,
        default=1.0,
        help="multiply the time column by this into ms (default 1)",
    )
    _preparation_arguments(q)
    q.add_argument(
        "--group-by",
        default=None,
        metavar="COLUMN",
        help="one corridor per value of this metadata column (e.g. direction, speed, sex), "
        "named CONFIGURATION_VALUE (value in lower case, other characters as _)",
    )
    _output_arguments(q)
    _kind_arguments(q)
    _dialect_arguments(q)
    _sidecar_arguments(q)
    _trust_units_argument(q)
    q.set_defaults(func=_build)

    q = sub.add_parser("plot", help="plot all corridors to a PNG")
    q.add_argument("--dir", default=None, help=dir_help)
    q.add_argument("--out", default=str(Path("runs") / "corridors.png"), help="output image")
    q.set_defaults(func=_plot)


DEFAULT_OUT_DIR = "my_corridors"
DEFAULT_RAM_SPEED_M_S = 1.5  # pedopt.corridors.units.DEFAULT_RAM_SPEED_M_S (no import: fast help)


def _own_configuration_arguments(q: argparse.ArgumentParser) -> None:
    q.add_argument("--segment", help="the specimen's segment (a study's own configuration)")
    q.add_argument(
        "--location", help="where it is loaded, e.g. mid_span or four_point (own configuration)"
    )
    q.add_argument(
        "--ram-position",
        type=float,
        help="loading centre as a fraction of the span from the proximal support "
        "(own configuration)",
    )


def _trust_units_argument(q: argparse.ArgumentParser) -> None:
    q.add_argument(
        "--trust-units",
        action="store_true",
        help="do not refuse curves whose units look implausible: warn, say so in the "
        "sidecar's notes and mark it trust_units = true (so check and show load it)",
    )


def _preparation_arguments(q: argparse.ArgumentParser) -> None:
    q.add_argument(
        "--contact-threshold",
        type=positive_float,
        default=None,
        metavar="N",
        help="align each curve at first contact: the signal (less its baseline) rises past "
        "N (y unit after --y-scale) for the last time before its peak; contact is the last "
        "sample before that at or below the baseline; x is shifted to 0 there and earlier "
        "samples dropped (docs/bring-your-own-data.md)",
    )
    q.add_argument(
        "--contact-baseline",
        choices=["pre", "first", "none"],
        default="pre",
        help="with --contact-threshold: the offset removed from y: pre = median of the "
        "samples before contact (default), first = the first sample, none = 0",
    )
    q.add_argument(
        "--flip-y",
        default=None,
        metavar="IDS|all",
        help="multiply y by -1 for these specimens (comma-separated ids) or all, before "
        "anything else; curves still negative are refused",
    )
    q.add_argument(
        "--cut-at-failure",
        default=None,
        metavar="peak|drop:K",
        help="cut each curve at its failure point and keep it: peak = the largest y; "
        "drop:K = the last peak before y first falls below it by K %% of the curve's peak",
    )
    q.add_argument(
        "--moment-arm-mm",
        type=positive_float,
        default=None,
        help="force corridors with --cut-at-failure: failure moment M = F x A / 1000 (Nm)",
    )
    q.add_argument(
        "--rig",
        default=None,
        metavar="RIG.toml",
        help="force corridors with --cut-at-failure: the moment arm from this rig's span and "
        "loading (three-point a b / L; four-point a / 2 when centred)",
    )


def _output_arguments(q: argparse.ArgumentParser) -> None:
    q.add_argument(
        "--out-dir",
        default=DEFAULT_OUT_DIR,
        help=f"folder to write the corridor to (default ./{DEFAULT_OUT_DIR}; never the "
        "shipped corridors/)",
    )


def _kind_arguments(q: argparse.ArgumentParser) -> None:
    q.add_argument(
        "--quantity",
        choices=["moment", "force"],
        default="moment",
        help="what y is: segment moment (Nm) or ram/impactor force (N)",
    )
    q.add_argument(
        "--abscissa",
        choices=["deflection", "time"],
        default="deflection",
        help="what x is: deflection (mm) or time since contact (ms)",
    )
    q.add_argument(
        "--x-scale", type=positive_float, default=1.0, help="multiply x by this into mm or ms"
    )
    q.add_argument(
        "--y-scale", type=positive_float, default=1.0, help="multiply y by this into Nm or N"
    )


def _dialect_arguments(q: argparse.ArgumentParser) -> None:
    q.add_argument(
        "--decimal", choices=[".", ","], default=None, help="decimal mark (default: detected)"
    )
    q.add_argument(
        "--separator",
        choices=["comma", "semicolon", "tab", "space"],
        default=None,
        help="field separator (default: detected)",
    )


def _sidecar_arguments(q: argparse.ArgumentParser) -> None:
    q.add_argument("--citation", default=None, help="where the data come from")
    q.add_argument(
        "--risk50",
        type=positive_float,
        default=None,
        help="50%%-risk fracture moment, Nm (default: failure)",
    )
    q.add_argument(
        "--bottoming-out-mm",
        type=float,
        default=None,
        help="flesh bottoming-out deflection, mm (default: estimated from the average)",
    )
    q.add_argument(
        "--failure-moment",
        type=positive_float,
        default=None,
        help="failure (peak) segment moment, Nm (default for moment corridors: from the data)",
    )
    q.add_argument(
        "--ram-speed-m-s",
        type=positive_float,
        default=DEFAULT_RAM_SPEED_M_S,
        help="the test's ram/impactor speed, m/s; a time curve's duration x speed must be a "
        "plausible travel, 1-200 mm (default 1.5, the Ivarsson tests'; import --study: the "
        "rig's)",
    )
    q.add_argument("--notes", default="")


_SEPARATORS = {"comma": ",", "semicolon": ";", "tab": "\t", "space": " "}


def _citation(args: argparse.Namespace, what: str) -> str:
    if args.citation:
        return str(args.citation)
    print("pedopt: warning: no --citation given; the sidecar says so", file=sys.stderr)
    return f"citation not given: {what}"


def _dir_arg(args: argparse.Namespace) -> Path:
    from pedopt.corridors import default_corridor_dir

    return Path(args.dir) if args.dir else default_corridor_dir()


def _check(args: argparse.Namespace) -> int:
    from pedopt.corridors import check_corridors, provenance_warnings

    corridors = check_corridors(_dir_arg(args))
    for c in corridors:
        trusted = "  units not checked (trust_units = true)" if c.trust_units else ""
        print(f"OK  {c.source_path}  {c.name}  provenance={c.provenance}{trusted}")
    for line in provenance_warnings(corridors):
        print(line)
    return 0


def _show(args: argparse.Namespace) -> int:
    from pedopt.corridors import check_corridors, load_corridor, provenance_warnings

    directory = _dir_arg(args)
    if args.name:
        path = directory / f"{args.name}.csv"
        if not path.is_file():
            held = sorted(p.stem for p in directory.glob("*.csv")) if directory.is_dir() else []
            raise UserError(
                f"no corridor '{args.name}' in {directory}; it holds "
                + (", ".join(held) if held else "no corridor files")
            )
        corridors = [load_corridor(path)]
    else:
        corridors = check_corridors(directory)
    warnings = provenance_warnings(corridors)
    if warnings:
        bar = "!" * 78
        print(bar)
        for line in warnings:
            print(line)
        print(bar)
    head = (
        "name",
        "segment",
        "location",
        "rows",
        "max_defl_mm",
        "peak_mean",
        "failure_Nm",
        "risk50_Nm",
        "bottoming_mm",
        "provenance",
        "kind",
    )
    rows = [
        (
            c.name,
            c.segment,
            c.location,
            str(c.n_rows),
            f"{c.max_deflection_mm:.2f}",
            f"{c.peak_mean_Nm:.1f}",
            f"{c.failure_moment_Nm:.1f}",
            f"{c.risk50_moment_Nm:.1f}",
            f"{c.bottoming_out_mm:.2f}",
            c.provenance,
            f"{c.quantity}({c.unit})/{c.abscissa}({c.x_unit})",
        )
        for c in corridors
    ]
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    print("  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)).rstrip())
    for r in rows:
        print("  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)).rstrip())
    return 0


def _replaced(out_dir: Path, name: str) -> str:
    from pedopt.corridors import CorridorError, load_corridor

    existing = out_dir / f"{name}.csv"
    if not existing.is_file():
        return ""
    try:
        return load_corridor(existing).provenance
    except CorridorError:
        return "invalid"


def _report_written(c: object, replaced: str, out_dir: Path) -> None:
    from pedopt.corridors import Corridor

    assert isinstance(c, Corridor)
    csv_path = Path(str(c.source_path))
    print(f"wrote {csv_path} and {csv_path.with_suffix('.toml')}")
    if replaced:
        print(f"replaced the existing {replaced} corridor {c.name}")
    print(
        f"{c.name}: {c.kind}, {c.n_rows} rows from {c.x[0]:g} to {c.max_x:g} {c.x_unit}, "
        f"peak mean {c.peak_mean:.1f} {c.unit}, failure {c.failure_moment_Nm:.1f} Nm, "
        f"risk50 {c.risk50_moment_Nm:.1f} Nm, bottoming out {c.bottoming_out_mm:g} mm, "
        f"provenance {c.provenance}"
    )
    print(
        f"next: pedopt corridors check --dir {out_dir}; pedopt optimise "
        f"{c.segment if c.name in CONFIGURATIONS else '--study STUDY'} --corridors {out_dir}"
    )


def _curve_files(args: argparse.Namespace) -> tuple[list[str], list[str] | None]:
    """The average, upper and lower files, and the dataset names when they share one file."""
    three = [args.average, args.upper, args.lower]
    if args.curves is not None:
        if any(f is not None for f in three):
            raise UserError("give --curves FILE or --average/--upper/--lower, not both")
        names = [n.strip() for n in args.datasets.split(",")]
        if len(names) != 3 or not all(names):
            raise UserError(
                f"--datasets {args.datasets}: expected three names, AVERAGE,UPPER,LOWER"
            )
        return [args.curves] * 3, names
    missing = [o for o, f in zip(("--average", "--upper", "--lower"), three, strict=True) if not f]
    if missing:
        raise UserError(
            f"missing {', '.join(missing)}; expected the three curve files, or --curves FILE "
            "with all three curves side by side"
        )
    return three, None


def _warn_untrusted(notes: str) -> None:
    """Print each unit refusal that --trust-units overrode (they end the notes) as a warning."""
    from pedopt.corridors.format import TRUST_UNITS_NOTE

    for part in notes.split(TRUST_UNITS_NOTE + ": ")[1:]:
        text = part.strip().removesuffix(".")
        print(f"pedopt: warning: {TRUST_UNITS_NOTE}: {text}", file=sys.stderr)


def _study_geometry(study_file: str, name: str) -> dict[str, Any]:
    """Segment, location, ram position and ram speed of a study's configuration ``name``.

    The segment is the study model's; the position the configuration's ``position`` or else
    its rig's ``[loading] position``; the location the configuration's, else the rig's
    named position, ``four_point`` for a four-point rig, or the paper's location at that
    fraction of the span, else the rig's loading kind; the speed the rig's ``[motion]
    speed_m_s`` (None for a motion table).
    """
    from pedopt.config import load_toml
    from pedopt.model.segment import load_segment
    from pedopt.sim.rig import load_rig_spec
    from pedopt.study import study_path

    path = study_path(study_file)
    raw = load_toml(path)
    found = raw.get("configurations")
    items = [i for i in found if isinstance(i, dict)] if isinstance(found, list) else []
    names = [str(i.get("name")) for i in items]
    if name not in names:
        raise UserError(
            f"{path}: no configuration '{name}'; the study has "
            + (", ".join(names) if names else "no [[configurations]]")
        )
    item = items[names.index(name)]

    def resolve(value: Any, where: str) -> Path:
        if not isinstance(value, str) or not value.strip():
            raise UserError(f"{path}: {where} {value!r}; expected a file path")
        return path.parent / value if not Path(value).is_absolute() else Path(value)

    if "model" not in raw:
        raise UserError(f'{path}: no model; expected model = "MODEL.toml"')
    model_file = resolve(raw["model"], "model")
    segment = load_segment(model_file.stem, model_file).segment
    rig_value = item.get("rig", raw.get("rig"))
    if rig_value is None:
        raise UserError(f"{path}: configuration '{name}' has no rig (nor the study)")
    spec = load_rig_spec(resolve(rig_value, "rig"))
    location = str(item.get("location", ""))
    position = item.get("position", spec.position)
    if isinstance(position, bool) or not isinstance(position, int | float | str):
        raise UserError(f"{path}: configuration '{name}' position {position!r}; expected a number")
    if position == "corridor":
        position = location
    if isinstance(position, str):
        if position not in LOCATIONS:
            raise UserError(
                f"{path}: configuration '{name}' loads at {position!r}; expected a fraction "
                f"of the span or one of {', '.join(LOCATIONS)}"
            )
        location = location or position
        position = LOCATIONS[position]
    if not location:
        near = [k for k, v in LOCATIONS.items() if abs(v - float(position)) <= 1e-3]
        location = "four_point" if spec.loading == "four_point" else (near or [spec.loading])[0]
    return {
        "segment": segment,
        "location": location,
        "ram_position": float(position),
        "speed": spec.speed_m_s,
    }


def _import_geometry(args: argparse.Namespace) -> dict[str, Any]:
    """segment, location, ram_position and ram_speed_m_s of an import (options over study)."""
    given = {"segment": args.segment, "location": args.location, "ram_position": args.ram_position}
    speed = args.ram_speed_m_s
    if args.study:
        found = _study_geometry(args.study, args.configuration)
        given = {k: found[k] if v is None else v for k, v in given.items()}
        if speed is None:
            speed = found["speed"]
    given["ram_speed_m_s"] = DEFAULT_RAM_SPEED_M_S if speed is None else speed
    return given


def _import(args: argparse.Namespace) -> int:
    from pedopt.corridors import import_digitized, refuse_shipped_dir
    from pedopt.io import check_writable

    files, datasets = _curve_files(args)
    geometry = _import_geometry(args)
    out_dir = refuse_shipped_dir(args.out_dir)
    check_writable(out_dir, option="--out-dir", folder=True)
    replaced = _replaced(out_dir, args.configuration)
    sources = (
        f"{Path(args.curves).name} (datasets {', '.join(datasets)})"
        if datasets
        else ", ".join(Path(f).name for f in files)
    )
    citation = _citation(args, f"digitised by the user from {sources}")
    result = import_digitized(
        *files,
        datasets=datasets,
        configuration=args.configuration,
        out_dir=out_dir,
        quantity=args.quantity,
        abscissa=args.abscissa,
        x_scale=args.x_scale,
        y_scale=args.y_scale,
        decimal=args.decimal,
        separator=_SEPARATORS.get(args.separator) if args.separator else None,
        order_tolerance=args.order_tolerance,
        grid_step=args.grid_step,
        provenance=args.provenance,
        citation=citation,
        failure_moment_Nm=args.failure_moment,
        risk50_moment_Nm=args.risk50,
        bottoming_out_mm=args.bottoming_out_mm,
        notes=args.notes,
        trust_units=args.trust_units,
        **geometry,
    )
    _warn_untrusted(result.corridor.notes)
    for i, (label, dialect) in enumerate(result.dialects.items()):
        dataset = f" (dataset {datasets[i]!r})" if datasets else ""
        print(f"read {label}: {files[i]}{dataset} ({dialect.describe()})")
    print(result.repairs.summary())
    for r in result.repairs.repairs:
        print(
            f"  repaired {r.side} at {r.x:g} {result.corridor.x_unit}: {r.before:.6g} -> "
            f"{r.after:.6g} {result.corridor.unit}"
        )
    _report_written(result.corridor, replaced, out_dir)
    return 0


def _build(args: argparse.Namespace) -> int:  # noqa: C901 - one print a line
    from pedopt import plotting
    from pedopt.corridors import Method, Reference, build_corridor, refuse_shipped_dir
    from pedopt.corridors.build import Preparation, group_values
    from pedopt.corridors.prepare import parse_flip, sanitise
    from pedopt.io import check_writable

    out_dir = refuse_shipped_dir(args.out_dir)
    check_writable(out_dir, option="--out-dir", folder=True)
    if args.no_scaling:
        reference = Reference("none", None, args.reference_description)
    elif args.reference_mass_kg is not None:
        reference = Reference("mass", args.reference_mass_kg, args.reference_description)
    else:
        reference = Reference("length", args.reference_length_mm, args.reference_description)
    columns = None
    if args.columns:
        parts = [p.strip() for p in args.columns.split(",")]
        if len(parts) != 2 or not all(parts):
            raise UserError(f"--columns {args.columns!r}; expected two names, e.g. time_ms,force_N")
        columns = (parts[0], parts[1])
    method = Method(
        args.method,
        k=args.k,
        n_points=args.n_points,
        extent=args.extent,
        min_curves=args.min_curves,
        registration=args.registration,
        min_width=args.min_width,
    )
    preparation = Preparation(
        contact_threshold=args.contact_threshold,
        contact_baseline=args.contact_baseline,
        flip_y=parse_flip(args.flip_y),
        cut_at_failure=args.cut_at_failure,
        moment_arm_mm=args.moment_arm_mm,
        rig=args.rig,
    )
    groups: list[tuple[str, str] | None] = [None]
    if args.group_by:
        column = args.group_by.strip().lower()
        groups = [(column, v) for v in group_values(args.specimens, column, args.metadata)]
        print(
            f"--group-by {column}: {len(groups)} group(s): "
            + ", ".join(f"{args.configuration}_{sanitise(v)} ({v})" for _, v in groups)
        )
    citation = _citation(args, f"specimen curves in {args.specimens}")
    for group in groups:
        name = args.configuration if group is None else f"{args.configuration}_{sanitise(group[1])}"
        replaced = _replaced(out_dir, name)
        built = build_corridor(
            args.specimens,
            configuration=args.configuration,
            segment=args.segment,
            location=args.location,
            ram_position=args.ram_position,
            provenance="synthetic" if args.synthetic else "built",
            out_dir=out_dir,
            reference=reference,
            citation=citation,
            method=method,
            quantity=args.quantity,
            abscissa=args.abscissa,
            metadata=args.metadata,
            x_scale=args.x_scale,
            y_scale=args.y_scale,
            decimal=args.decimal,
            separator=_SEPARATORS.get(args.separator) if args.separator else None,
            columns=columns,
            time_column=args.time_column,
            time_scale=args.time_scale,
            ram_speed_m_s=args.ram_speed_m_s,
            failure_moment_Nm=args.failure_moment,
            risk50_moment_Nm=args.risk50,
            bottoming_out_mm=args.bottoming_out_mm,
            notes=args.notes,
            preparation=preparation,
            group=group,
            trust_units=args.trust_units,
        )
        for note in built.notes:
            _warn_untrusted(note)
        _report_build(built, reference.basis, group)
        fig = plotting.plot_specimens(
            built.scaled,
            built.corridor,
            arc=built.result,
            prepared=built.prepared,
            failure=built.failure,
            curve_ends=built.curve_ends,
        )
        plot = plotting.save(fig, built.data_dir / "specimens.png")
        for path in [*built.files, plot]:
            print(f"wrote {path}")
        if built.motion_table is not None:
            print(
                f"motion: in the rig file, [motion] table_ms_mm = "
                f'"{built.motion_table.resolve()}" (or that file\'s path relative to the rig '
                "file)"
            )
        _report_written(built.corridor, replaced, out_dir)
    return 0


def _report_build(built: object, basis: str, group: tuple[str, str] | None) -> None:
    from pedopt.corridors import Built

    assert isinstance(built, Built)
    c = built.corridor
    excluded = [s.id for s in built.specimens if s.excluded]
    print(
        (f"{c.name} ({group[0]} = {group[1]}): " if group else "")
        + f"{len(built.used)} specimen(s) used"
        + (f", {len(excluded)} excluded ({', '.join(excluded)})" if excluded else "")
        + f"; scaled by {basis}"
    )
    for sid, (lam, fx, fy) in built.factors.items():
        rec = built.prepared[sid]
        line = f"  {sid}: lambda {lam:.4f}, x x {fx:.4f}, y x {fy:.4f}"
        if rec.flipped:
            line += "; y flipped"
        if rec.contact is not None:
            k = rec.contact
            line += (
                f"; contact at x {k.x_shift:.4g} {c.x_unit} (shifted to 0, "
                f"{k.onset_index} pre-contact sample(s) dropped), baseline offset "
                f"{k.baseline:.4g} {c.unit} removed"
            )
            if k.time_shift is not None:
                line += f", time {k.time_shift:.4g} ms"
        print(line)
    for p in built.failure.get("points", []):
        t = f", {p['time_ms']:.4g} ms" if "time_ms" in p else ""
        print(
            f"  {p['specimen']}: failure at {p['x']:.4g} {c.x_unit}, {p['y']:.4g} {c.unit}{t} "
            f"(scaled): {p['moment_Nm']:.4g} Nm"
        )
    for line in built.extent_lines:
        print(line)
    for line in built.notes:
        print(line)


def _plot(args: argparse.Namespace) -> int:
    from pedopt import plotting
    from pedopt.corridors import load_corridors, provenance_warnings

    corridors = load_corridors(_dir_arg(args))
    out = plotting.save(plotting.plot_corridors(corridors), args.out)
    print(f"wrote {out}")
    for line in provenance_warnings(list(corridors.values())):
        print(line)
    return 0
