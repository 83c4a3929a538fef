"""Write one self-contained HTML report of a calibration run (images embedded as base64).

``pedopt report RUN_DIR [--out FILE.html]``: configuration summary, corridor provenance
(with a prominent warning for reconstructed or synthetic corridors), Pareto front, fits,
convergence, the selected design's variables and characteristics (with their
stiffness-ratio flags), its injury moments beside the paper's, and timings. The report only
renders what the run directory holds: it never simulates (``pedopt report`` computes
missing injury moments first, and says so). ``pedopt validate`` and ``pedopt injury``
re-render an existing ``report.html`` once their outputs are written
(:func:`refresh_report`), so it does not go stale. A population run (``pedopt optimise
--per-specimen``) gets its own report (:func:`write_population_report`): the manifest,
the specimens' fits and back-scaled parameters, their statistics, the corridor fit against
them and, when written, the per-specimen identifiability.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import time
from collections.abc import Collection
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from pedopt import __version__, plotting
from pedopt.errors import UserError
from pedopt.injury import CRITERION, PAPER_SOURCE, read_injury
from pedopt.io import atomic_write_text
from pedopt.rundir import PARETO, REPORT, RunData, open_run
from pedopt.sim.simulate import AUTO_MAX_STEP_S, AUTO_TRAVEL_PER_STEP_M
from pedopt.sim.types import STATUS_NAMES
from pedopt.uncertainty import files as uncertainty_files
from pedopt.uncertainty.spread import interval_text
from pedopt.vocab import SEGMENTS

REPORT_NAME = REPORT
PARETO_INLINE_ROWS = 10
"""Front members shown before the collapsed full table."""
TIMING_NAMES = {
    "doe_s": "design of experiments (Kriging DOE)",
    "nsga2_s": "NSGA-II generations",
    "io_s": "checkpoints and output files",
    "this_session_s": "whole run (last session)",
}
"""Human names of the manifest's timing keys."""
_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 72em; color: #222; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; margin-top: 2em; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f2f2f2; } td.text, th.text { text-align: left; }
tr.selected td { background: #fff6d6; font-weight: bold; }
img { max-width: 100%; border: 1px solid #ddd; }
.warning { border: 3px solid #c00; background: #fde8e8; color: #600; padding: 0.8em 1.2em;
  font-size: 1.05em; margin: 1em 0; }
.warning strong { color: #c00; font-size: 1.15em; }
.note { color: #555; font-size: 0.9em; } .missing { color: #a00; font-style: italic; }
"""


def _step_text(dt: float | str) -> str:
    """A run's time step as its settings give it ("auto": it follows the impactor's speed)."""
    if dt == "auto":
        return (
            f"auto (at most {AUTO_TRAVEL_PER_STEP_M * 1e6:g} um of impactor travel and "
            f"{AUTO_MAX_STEP_S:g} s a step)"
        )
    return f"{dt:g} s"


def _e(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _f(value: Any, spec: str = ".4g") -> str:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return _e(value)
    return format(v, spec) if math.isfinite(v) else "&ndash;"


def _table(
    header: list[str], rows: list[list[Any]], *, text_cols: int = 1, marked: Collection[int] = ()
) -> str:
    """An HTML table; the first ``text_cols`` columns left-aligned, rows in ``marked`` bold."""
    head = "".join(
        f'<th class="text">{_e(h)}</th>' if i < text_cols else f"<th>{_e(h)}</th>"
        for i, h in enumerate(header)
    )
    body = []
    for j, row in enumerate(rows):
        cells = "".join(
            f'<td class="text">{c}</td>' if i < text_cols else f"<td>{c}</td>"
            for i, c in enumerate(row)
        )
        cls = ' class="selected"' if j in marked else ""
        body.append(f"<tr{cls}>{cells}</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _img_bytes(data: bytes, alt: str) -> str:
    encoded = base64.b64encode(data).decode("ascii")
    return f'<p><img alt="{_e(alt)}" src="data:image/png;base64,{encoded}"></p>'


def _img_file(path: Path, alt: str) -> str:
    if not path.is_file():
        return f'<p class="missing">{_e(path.name)} is not in the run directory.</p>'
    return _img_bytes(path.read_bytes(), alt)


def _warning(run: RunData) -> str:
    odd = [
        c for c in run.study.corridors.values() if c.provenance in ("reconstructed", "synthetic")
    ]
    if not odd:
        return ""
    kinds = sorted({c.provenance_label for c in odd})
    notes = "".join(f"<li><b>{_e(c.name)}</b>: {_e(c.notes)}</li>" for c in odd if c.notes)
    return (
        '<div class="warning" id="provenance-warning"><strong>Corridor provenance warning'
        f"</strong><p>{len(odd)} of {len(run.study.corridors)} corridors of this run are "
        f"{_e(' / '.join(kinds))}: {_e(', '.join(c.name for c in odd))}. Every fit, design "
        "and injury moment below is calibrated against them and is only as good as the "
        "assumptions they were built from"
        + ("; it is not a reproduction of the paper's results." if run.segment in SEGMENTS else ".")
        + "</p>"
        + (
            f"<details><summary>How they were made</summary><ul>{notes}</ul></details>"
            if notes
            else ""
        )
        + "</div>"
    )


def _summary(run: RunData) -> str:
    m, c, s = run.manifest, run.config, run.settings
    rows = [
        ["segment", _e(run.segment)],
        ["profile", _e(s.profile)],
        ["seed", _e(s.seed)],
        [
            "evaluations (DOE)",
            f"{_e(m.get('evaluations', '?'))} ({_e(m.get('doe_evaluations', '?'))})",
        ],
        ["generations", _e(m.get("generations", "?"))],
        ["stop reason", _e(m.get("stop_reason", "?"))],
        ["time step / output interval", f"{_step_text(s.dt_s)} / {s.output_interval_s:g} s"],
        ["selection", f"{_e(s.selection.rule)}, weights {_e(list(s.selection.weights))}"],
        ["f1", _e(s.objectives.f1)],
        ["f2 (dynamic/static ratio)", _e(run.study.ratio_text(s.objectives))],
        ["corridor folder", _e(c["corridor_dir"])],
        ["corridor digest", _e(c["corridor_digest"])],
        ["model config", _e(c.get("model_config", ""))],
        ["model digest", _e(c["model_digest"])],
        ["git revision", _e(m.get("git_revision", "unknown"))],
        ["pedopt (run / report)", f"{_e(m.get('pedopt', '?'))} / {_e(__version__)}"],
        ["platform", _e(m.get("platform", "?"))],
    ]
    return _table(["item", "value"], rows, text_cols=2)


def _corridors(run: RunData) -> str:
    rows = [
        [
            _e(c.name),
            _e(c.location),
            _e(c.provenance),
            _f(c.ram_speed_m_s),
            _f(c.failure_moment_Nm, ".1f"),
            _f(c.risk50_moment_Nm, ".1f"),
            _f(c.bottoming_out_mm, ".1f"),
            _f(c.max_deflection_mm, ".1f"),
            _e(f"{c.quantity} ({c.unit}) vs {c.abscissa} ({c.x_unit})"),
        ]
        for c in run.study.corridors.values()
    ]
    header = [
        "configuration",
        "location",
        "provenance",
        "ram speed (m/s)",
        "failure (Nm)",
        "50% risk (Nm)",
        "bottoming out (mm)",
        "last deflection (mm)",
        "corridor",
    ]
    return _table(header, rows, text_cols=3)


def _pareto(run: RunData) -> str:
    path = run.dir / PARETO
    if not path.is_file():
        return '<p class="missing">pareto.csv is not in the run directory.</p>'
    front = pd.read_csv(path).sort_values("f1")
    names = run.study.configurations
    chosen = run.selected_eval
    rows, marked = [], set()
    for j, (_, r) in enumerate(front.iterrows()):
        if int(r["eval"]) == chosen:
            marked.add(j)
        rows.append(
            [str(int(r["eval"])), _f(r["f1"]), _f(r["f2"])]
            + [_f(100 * r[f"{n}_nrms"], ".2f") for n in names]
            + [_f(r.get(f"{n}_iso18571", math.nan), ".3f") for n in names]
        )
    header = (
        ["eval", "f1 (-)", "f2 (-)"]
        + [f"{n} nRMS (%)" for n in names]
        + [f"{n} ISO 18571" for n in names]
    )
    top = list(range(min(PARETO_INLINE_ROWS, len(rows))))
    extra = sorted(j for j in marked if j not in top)
    # the selected design is always shown, after the best-fitting ones if it is not among them
    shown = top + extra
    inline = [rows[j] for j in shown]
    lead = f"the {len(top)} best-fitting are shown"
    if extra:
        lead += " and, below them, the selected design"
    single = (
        ' f2 is off (the study\'s [objectives] f2 = "none"): the search had f1 alone, f2 is 0 '
        "for every design, so the front is the best f1."
        if run.settings.objectives.f2 == "none"
        else ""
    )
    out = [
        f"<p>{len(rows)} designs on the front, sorted by f1; {lead}, the selected design "
        f"highlighted. f1 and f2 are dimensionless.{_e(single)}</p>",
        _table(header, inline, marked={k for k, j in enumerate(shown) if j in marked}),
    ]
    if len(rows) > len(top):
        out.append(
            f"<details><summary>All {len(rows)} front members</summary>"
            + _table(header, rows, marked=marked)
            + "</details>"
        )
    return "".join(out)


RATING_NOTE = (
    "ISO/TS 18571 (2014) rates the selected design's compared channel against each "
    "corridor average: overall = 0.4 corridor + 0.2 phase + 0.2 magnitude + 0.2 slope, "
    "each in [0, 1]. Corridor: point by point 1 inside the standard's inner band (+-5 % of "
    "the reference's peak around the reference), 0 outside its outer band (+-50 %), "
    "decaying in between, averaged (the standard's own band, not the experimental "
    "corridor); phase: the abscissa shift that maximises the cross-correlation (0 at a "
    "shift of 20 % of the range); magnitude: the relative error left after dynamic time "
    "warping; slope: the relative error of the derivatives. Grades: excellent > 0.94, good "
    "> 0.80, fair > 0.58, else poor. The standard is written for time histories; a "
    "deflection corridor is rated with deflection as the abscissa on a uniform grid, a "
    "deviation. Blank scores: not rated (the design did not reach the corridor's end) or "
    "the rating package is missing."
)


def _score(value: Any) -> str:
    """A rating score, '-' when not rated (None or NaN in selected.json)."""
    return _f(math.nan if value is None else value, ".3f")


def _rating_cells(m: dict[str, Any]) -> list[str]:
    keys = ("iso18571", "iso18571_corridor", "iso18571_phase", "iso18571_magnitude")
    cells = [_score(m.get(k)) for k in (*keys, "iso18571_slope")]
    return cells + [_e(m.get("iso18571_grade") or "")]


def _fit_metrics(sel: dict[str, Any]) -> str:
    rows = [
        [
            _e(n),
            _f(100 * m["nrms"], ".2f"),
            _f(m["rms_Nm"], ".1f"),
            _f(100 * m["inside"], ".1f"),
            _f(m["ratio_error"], ".3f"),
            _e(f"{m['status']} ({STATUS_NAMES.get(int(m['status']), 'unknown')})"),
            *_rating_cells(m),
        ]
        for n, m in sel["per_configuration"].items()
    ]
    header = [
        "configuration",
        "normalised RMS (%)",
        "RMS (corridor unit)",
        "inside band (%)",
        "|ratio - target|",
        "simulation status",
        "ISO 18571",
        "corridor",
        "phase",
        "magnitude",
        "slope",
        "grade",
    ]
    legend = ", ".join(f"{k} = {v}" for k, v in STATUS_NAMES.items())
    info = sel.get("rating", {})
    mean = sel.get("iso18571_mean")
    rating_line = (
        f'<p class="note">Mean ISO/TS 18571 rating over the configurations: {_score(mean)} '
        f"({_e(sel.get('iso18571_grade') or 'not rated')}); {_e(info.get('note', ''))}"
        f" ({_e(info.get('n_points', '?'))} points). {_e(RATING_NOTE)}</p>"
        if info
        else '<p class="missing">This run predates ISO/TS 18571 ratings in selected.json.</p>'
    )
    return (
        _table(header, rows)
        + rating_line
        + (
            f'<p class="note">Simulation status codes: {_e(legend)} (ok: ran to the corridor\'s '
            "end; diverged: flagged by the divergence checks and penalised; stopped: reached a "
            "stop moment).</p>"
        )
    )


def _design_tables(run: RunData, sel: dict[str, Any]) -> str:
    space = run.study.space
    lower = dict(zip(space.names, space.lower, strict=True))
    upper = dict(zip(space.names, space.upper, strict=True))
    var_rows = [
        [_e(n), _f(sel["variables"][n], ".6g"), _e(space.units(n)), _f(lower[n]), _f(upper[n])]
        for n in space.names
    ]
    out = [
        "<h3>Variables</h3>",
        _table(["variable", "value", "unit", "lower", "upper"], var_rows, text_cols=1),
    ]
    x = np.array([[sel["variables"][n] for n in space.names]])
    tables = space.decode(x, check_bounds=False).tables(0, space.restraints)
    out.append("<h3>Characteristics</h3>")
    out.append(
        '<p class="note">Restraint loading functions pass through the origin and are odd '
        "(M(-phi) = -M(phi)); the last point is fixed; damping is linear in the bending "
        "simulations.</p>"
    )
    for r in space.restraints:
        t = tables[f"{r}_restraint"]
        rows = [
            [_f(a, ".5g"), _f(m, ".5g")]
            for a, m in zip(t["angle_rad"], t["moment_Nm"], strict=True)
        ]
        out.append(
            f"<h4>{_e(r)} restraint (damping {_f(t['damping_Nms'], '.4g')} Nms)</h4>"
            + _table(["angle (rad)", "moment (Nm)"], rows, text_cols=0)
        )
    skin = tables.get("skin")
    if skin is None:
        pads = {r.spec.name: r.spec.pad for r in run.study.rigs.values() if r.spec.pad}
        out.append(
            "<h4>contact</h4><p>The model has no skin: the impactor's pad characteristic "
            f"of the rig file is used ({_e(', '.join(pads))}).</p>"
        )
        return "".join(out) + _flags(sel, tables)
    rows = [
        [_f(p, ".5g"), _f(s, ".5g")]
        for p, s in zip(skin["penetration_m"], skin["stress_Pa"], strict=True)
    ]
    damping = f" (contact damping {_f(skin['damping_Pa_s_m'], '.4g')} Pa s/m)"
    out.append(
        f"<h4>skin contact{damping}</h4>"
        + _table(["penetration (m)", "stress (Pa)"], rows, text_cols=0)
    )
    return "".join(out) + _flags(sel, tables)


def _flags(sel: dict[str, Any], tables: dict[str, Any]) -> str:
    """The stiffness-ratio flags of ``selected.json`` (worked out here for older runs)."""
    from pedopt.optimise.select import STIFFNESS_RATIO_LIMIT, stiffness_flags

    if "flags" in sel:
        flags, limit = sel["flags"], sel.get("stiffness_ratio_limit")
        where = "as listed in selected.json"
    else:
        flags, limit = stiffness_flags(tables), STIFFNESS_RATIO_LIMIT
        where = "worked out by the report: this run's selected.json predates the flags"
    rule = (
        f"Neighbouring segments of a characteristic whose stiffnesses (slopes) differ by more "
        f"than a factor {_f(limit, 'g')} are flagged, {_e(where)}; the segment into the fixed "
        "last point is not checked. A flagged design is inside the bounds, but a plateau "
        "followed by a jump is physically odd."
    )
    if not flags:
        return f'<h3>Stiffness flags</h3><p class="note">None. {rule}</p>'
    items = "".join(f"<li>{_e(f['message'])}</li>" for f in flags)
    return (
        f'<h3>Stiffness flags</h3><div class="warning" id="stiffness-flags"><strong>'
        f'{len(flags)} flag(s)</strong><ul>{items}</ul></div><p class="note">{rule}</p>'
    )


def _has_paper(values: pd.Series) -> bool:
    """The paper's values exist only for its own configurations (leg and thigh)."""
    return bool(np.isfinite(pd.to_numeric(values, errors="coerce")).any())


def _injury_rows_html(rows: pd.DataFrame) -> str:
    paper_cols = _has_paper(rows["paper_injury_moment_Nm"])
    body = []
    for _, r in rows.iterrows():
        ours, paper = float(r["injury_moment_Nm"]), float(r["paper_injury_moment_Nm"])
        ratio = ours / paper if math.isfinite(ours) and math.isfinite(paper) else math.nan
        body.append(
            [
                _e(r["configuration"]),
                _e(r["restraint"]),
                _f(r["risk50_segment_moment_Nm"], ".1f"),
                _f(ours, ".1f"),
                _f(r["elastic_moment_Nm"], ".1f"),
                _f(r["damping_moment_Nm"], ".1f"),
                _f(r["time_ms"], ".2f"),
                _f(r["deflection_mm"], ".1f"),
                _e(r["status"]),
            ]
            + ([_f(paper, ".0f"), _f(ratio, ".2f")] if paper_cols else [])
        )
    header = [
        "configuration",
        "restraint",
        "50% risk segment moment (Nm)",
        "restraint moment (Nm)",
        "elastic (Nm)",
        "damping (Nm)",
        "time (ms)",
        "deflection (mm)",
        "status",
    ] + (["paper (Nm)", "pedopt / paper"] if paper_cols else [])
    return _table(header, body, text_cols=2)


def _injury(run: RunData) -> str:
    chosen = run.selected_eval
    rows = read_injury(run, chosen)
    if rows is None:
        return (
            '<p class="missing">injury.csv holds no injury moments of the selected design; '
            f"run <code>pedopt injury {_e(run.dir)}</code> (pedopt report does this "
            "for you).</p>"
        )
    note = "from the run's injury.csv"
    order = {c.name: i for i, c in enumerate(plotting.anatomical(run.study.corridors.values()))}
    rows = rows.sort_values("configuration", key=lambda s: s.map(order)).reset_index(drop=True)
    curves = ", ".join(sorted(set(rows["risk_curve"])))
    paper = _has_paper(rows["paper_injury_moment_Nm"])
    paper_note = f"Paper: {PAPER_SOURCE}. " if paper else ""
    out = [
        f"<p>Criterion: {_e(CRITERION)}. Ram travel up to {_f(rows['travel_mm'].max(), '.1f')} "
        f"mm. Risk curves: {_e(curves)}. Values {_e(note)}.</p>",
        _injury_rows_html(rows),
        _img_bytes(
            plotting.png_bytes(
                plotting.plot_injury(
                    rows, banner=plotting.provenance_banner(run.study.corridors.values())
                )
            ),
            "injury moments against the paper" if paper else "injury moments",
        ),
        f'<p class="note">{_e(paper_note)}A row whose status is not "reached" never '
        "reached the 50%-risk segment moment within the ram travel; its moments are left "
        "empty, not zero.</p>",
    ]
    other = pd.read_csv(run.dir / "injury.csv")
    other = other[other["eval"] != chosen]
    if len(other):
        out.append(f"<h3>Other designs in injury.csv ({other['eval'].nunique()})</h3>")
        table_rows = [
            [
                str(int(r["eval"])),
                _e(r["configuration"]),
                _f(r["injury_moment_Nm"], ".1f"),
                _e(r["status"]),
            ]
            for _, r in other.iterrows()
        ]
        out.append(
            _table(
                ["eval", "configuration", "restraint moment (Nm)", "status"],
                table_rows,
                text_cols=2,
            )
        )
    return "".join(out)


def _span(row: pd.Series) -> str:
    q = f"{_f(row['q05_Nm'], '.0f')}&ndash;{_f(row['q95_Nm'], '.0f')}"
    return f"{q} ({_f(row['min_Nm'], '.0f')}&ndash;{_f(row['max_Nm'], '.0f')})"


def _uncertainty(run: RunData) -> str:
    """The uncertainty section: ``RUN_DIR/uncertainty/`` as ``pedopt uncertainty`` left it."""
    folder = run.dir / uncertainty_files.FOLDER
    needed = [
        folder / n
        for n in (
            uncertainty_files.INJURY_SPREAD,
            uncertainty_files.IDENTIFIABILITY,
            uncertainty_files.SOBOL,
            uncertainty_files.MANIFEST,
        )
    ]
    if not all(p.is_file() for p in needed):
        return (
            '<p class="missing">No uncertainty analysis in this run directory; run '
            f"<code>pedopt uncertainty {_e(run.dir)}</code>.</p>"
        )
    spread = pd.read_csv(needed[0])
    ident = pd.read_csv(needed[1])
    sobol = pd.read_csv(needed[2])
    manifest = json.loads(needed[3].read_text())
    order = [c.name for c in plotting.anatomical(run.study.corridors.values())]
    sources = list(dict.fromkeys(spread["source"]))
    rows = []
    for name in [n for n in order if n in set(spread["configuration"])]:
        part = spread[spread["configuration"] == name].set_index("source")
        comb = part.loc["combined"]
        rows.append(
            [
                _e(name),
                _e(comb["restraint"]),
                _e(interval_text(comb["selected_Nm"], comb["q05_Nm"], comb["q95_Nm"])),
            ]
            + [_span(part.loc[src]) for src in sources]
            + [_f(comb["paper_Nm"], ".0f")]
        )
    header = (
        ["configuration", "restraint", "selected (combined 5-95 %)"]
        + [f"{s.replace('_', ' ')} 5-95 % (range)" for s in sources]
        + ["paper (Nm)"]
    )
    described = "".join(
        f"<li><b>{_e(src.replace('_', ' '))}</b>: "
        f"{_e(spread.loc[spread['source'] == src, 'description'].iloc[0])}</li>"
        for src in sources
    )
    sobol_rows = [
        [
            _e(region),
            _e(info["method"]),
            _e(info["n_base"]),
            _e(info["n_designs_simulated"]),
            _e(info["n_simulations"]),
            _f(info["min_q2"], ".3f") if info["min_q2"] is not None else "&ndash;",
            _f(info["wall_s"], ".1f"),
        ]
        for region, info in manifest.get("sobol", {}).items()
    ]
    ident_rows = [
        [
            _e(r["variable"]),
            _e(r["identified"]),
            _f(r["st_local_max"], ".3f"),
            _e(r["st_local_configuration"]),
            _f(r["st_global_max"], ".3f"),
            _f(r["near_spread"], ".2f"),
            _f(r["seeds_spread"], ".2f"),
            _f(r["selected_error"], ".2f"),
            _e(r["reason"]),
        ]
        for _, r in ident.iterrows()
    ]
    n_identified = int((ident["identified"] == "yes").sum())
    known_truth = bool(ident["truth"].notna().any())
    regions = ", ".join(dict.fromkeys(sobol["region"]))
    out = [
        f"<p>Profile {_e(manifest.get('profile'))}, analysis seed {_e(manifest.get('seed'))}; "
        f"the combined interval includes {_e(', '.join(manifest.get('combined_sources', [])))}"
        ". Moments in Nm: 5&ndash;95 % quantiles, the range in brackets.</p>",
        _table(header, rows, text_cols=3),
        f"<ul>{described}</ul>",
        f'<p class="note">Risk target: {_e(manifest.get("risk_target_assumption", ""))}. '
        f"Corridor scatter: {_e(manifest.get('corridor_scatter_assumption', ''))}.</p>",
        _img_file(folder / uncertainty_files.PLOT_INTERVALS, "injury-moment intervals"),
        _img_file(folder / uncertainty_files.PLOT_VS_F1, "injury moment against f1"),
        "<h3>Sobol' indices</h3>",
        f"<p>Regions: {_e(regions)}. First-order (S1) and total (ST) indices of f1, each "
        "configuration's NRMS and each injury moment; intervals are bootstrap percentiles "
        "(sobol.csv).</p>",
        _table(
            [
                "region",
                "method",
                "base rows",
                "designs simulated",
                "simulations",
                "min Q2 (surrogate)",
                "wall time (s)",
            ],
            sobol_rows,
            text_cols=2,
        ),
        _img_file(folder / uncertainty_files.PLOT_SOBOL, "Sobol indices"),
        "<h3>Identifiability</h3>",
        f"<p>{n_identified} of {len(ident)} variables identified (large total index of a "
        "configuration's NRMS near the optimum and a narrow spread across the near-optimal "
        "set; spreads as fractions of each variable's range)"
        + ("; checked against the known truth (selected error)." if known_truth else ".")
        + "</p>",
        _table(
            [
                "variable",
                "identified",
                "ST near optimum",
                "configuration",
                "ST over bounds",
                "near-optimal spread",
                "seeds spread",
                "|selected - truth|",
                "why",
            ],
            ident_rows,
            text_cols=2,
        ),
        _img_file(folder / uncertainty_files.PLOT_SPREAD, "parameter spread"),
    ]
    return "".join(out)


def _validation(run: RunData) -> str:
    from pedopt.validate import VALIDATION_CSV, VALIDATION_PNG

    path = run.dir / VALIDATION_CSV
    target = run.study.ratio_text(run.settings.objectives)
    if not path.is_file():
        return (
            '<p class="missing">Not validated yet: <code>pedopt validate '
            f"{_e(run.dir)}</code> bends the selected design at test speed and at 0.01 m/s "
            f"and compares the ratio with the {_e(target)}.</p>"
        )
    frame = pd.read_csv(path)
    chosen = frame[frame["selected"]] if frame["selected"].any() else frame.head(0)
    rows = [
        [
            _e(r.configuration),
            _f(r.peak_dynamic_Nm, ".0f"),
            _f(r.peak_quasi_static_Nm, ".0f"),
            _f(r.peak_ratio, ".2f"),
            _f(r.stiffness_dynamic_Nm_per_mm, ".1f"),
            _f(r.stiffness_quasi_static_Nm_per_mm, ".1f"),
            _f(r.stiffness_ratio, ".2f"),
            _f(r.target_ratio, ".2f"),
        ]
        for r in chosen.itertuples()
    ]
    header = [
        "configuration",
        "peak at test speed (Nm)",
        "peak quasi-static (Nm)",
        "peak ratio",
        "stiffness at test speed (Nm/mm)",
        "stiffness quasi-static (Nm/mm)",
        "stiffness ratio",
        "target",
    ]
    others = frame["eval"].nunique() - (1 if len(chosen) else 0)
    return "".join(
        [
            f"<p>The selected design bent at the test speed and at "
            f"{_f(frame['quasi_static_speed_m_s'].iloc[0], 'g')} m/s; the stiffness is the "
            f"slope over the first half of the bone phase. Ratio: {_e(target)}.</p>",
            _table(header, rows),
            f'<p class="note">{others} other design(s) are in validation.csv.</p>'
            if others
            else "",
            _img_file(run.dir / VALIDATION_PNG, "dynamic against quasi-static response"),
        ]
    )


def _timings(run: RunData, seconds: float) -> str:
    rows = [
        [_e(TIMING_NAMES.get(k, k.removesuffix("_s").replace("_", " "))), _f(v, ".2f")]
        for k, v in run.manifest.get("timings_s", {}).items()
    ]
    rows.append(["rendering this report", _f(seconds, ".2f")])
    return _table(["stage", "seconds"], rows)


def build_report(run: RunData) -> str:
    """The report of ``run`` as one HTML document (no external resources, no simulation)."""
    sel = run.require_selected()
    t0 = time.perf_counter()
    title = f"pedopt calibration report: {run.segment} ({run.dir.name})"
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{_e(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{_e(title)}</h1>",
        f'<p class="note">Run directory {_e(run.dir.resolve())}; report by pedopt '
        f"{_e(__version__)} on {_e(time.strftime('%Y-%m-%d %H:%M'))}.</p>",
        _warning(run),
        "<h2>Configuration</h2>",
        _summary(run),
        "<h2>Corridors</h2>",
        _corridors(run),
        "<h2>Fits of the selected design</h2>",
        f"<p>Selected design: eval {_e(sel['eval'])} by rule {_e(sel['rule'])} "
        f"(f1 = {_f(sel['f1'])}, "
        + ("f2 off" if run.settings.objectives.f2 == "none" else f"f2 = {_f(sel['f2'])}")
        + ").</p>",
        _img_file(run.dir / "fits.png", "fits over the corridor bands"),
        _fit_metrics(sel),
        "<h2>Pareto front</h2>",
        _img_file(run.dir / "pareto.png", "Pareto front"),
        _pareto(run),
        "<h2>Convergence</h2>",
        _img_file(run.dir / "convergence.png", "convergence"),
        "<h2>Selected design</h2>",
        _design_tables(run, sel),
        "<h2>Injury moments</h2>",
        _injury(run),
        "<h2>Dynamic and quasi-static response</h2>",
        _validation(run),
        "<h2>Uncertainty of the injury criteria</h2>",
        _uncertainty(run),
        "<h2>Timings</h2>",
    ]
    parts += [_timings(run, time.perf_counter() - t0), "</body></html>"]
    return "\n".join(p for p in parts if p)


def write_report(
    run: RunData | str | os.PathLike,
    out: str | os.PathLike | None = None,
    *,
    corridor_dir: str | os.PathLike | None = None,
    study_file: str | os.PathLike | None = None,
) -> Path:
    """Write the report of a run (an open one, or a run directory; default
    ``RUN_DIR/report.html``); return its path."""
    if not isinstance(run, RunData):
        run = open_run(run, corridor_dir=corridor_dir, study_file=study_file)
    path = Path(out) if out is not None else run.dir / REPORT_NAME
    if path.suffix.lower() not in (".html", ".htm"):
        raise UserError(f"report output {path}; expected a file name ending in .html")
    return atomic_write_text(path, build_report(run))


def refresh_report(
    run_dir: str | os.PathLike,
    *,
    corridor_dir: str | os.PathLike | None = None,
    study_file: str | os.PathLike | None = None,
) -> str | None:
    """Re-render ``RUN_DIR/report.html`` after a command changed the run, if there is one.

    Returns the one line to print (``None`` when the run has no report). Called once the
    command's own outputs are written, so a report that cannot be rendered does not undo
    them: the line then says the report is out of date, and why.
    """
    path = Path(run_dir) / REPORT_NAME
    if not path.is_file():
        return None
    try:
        write_report(run_dir, corridor_dir=corridor_dir, study_file=study_file)
    except Exception as exc:  # the command succeeded; only the report is left behind
        return (
            f"pedopt: {path} is now out of date ({type(exc).__name__}: {exc}); "
            f"run `pedopt report {run_dir}`"
        )
    return f"refreshed {path}"


# --------------------------------------------------------------------------- population

POPULATION_CONFIDENCE = 0.95
"""Confidence of the interval of the population mean the corridor fit's injury moment is
compared with (a conventional choice, not from the paper)."""
MANIFEST_LABELS = {
    "study": "study",
    "segment": "segment",
    "specimen_dir": "specimen folder",
    "corridor_dir": "population corridor folder",
    "basis": "scaling basis",
    "scale_rig": "rig scaled too",
    "profile": "optimiser profile",
    "seed": "seed",
    "excluded": "specimens excluded",
    "notes": "notes",
    "pedopt": "pedopt (run)",
    "numerics": "numerics version",
}
"""Names of the population manifest's keys in the summary; the reference, the measurement
uncertainty and the timings get rows of their own, other keys are shown as they are."""
OWN_ROWS = {
    "kind",
    "specimens",
    "corridor_run",
    "configurations",
    "reference",
    "reference_unit",
    "reference_source",
    "measurement_uncertainty",
    "timings_s",
}
IDENTIFIABILITY_SUMMARY = "identifiability_summary.csv"


def _plain(value: Any) -> str:
    """A manifest value as text: a table's items as ``key = value``, a list comma-joined."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, dict):
        return ", ".join(f"{k} = {_plain(v)}" for k, v in value.items())
    if isinstance(value, list | tuple):
        return ", ".join(_plain(v) for v in value)
    return str(value)


def _yes(value: Any) -> str:
    """'yes', 'no' or '' for a boolean cell however the CSV spelt it."""
    text = str(value).strip().lower()
    if text in ("true", "yes", "1", "1.0"):
        return "yes"
    if text in ("false", "no", "0", "0.0"):
        return "no"
    return ""


def _text(value: Any) -> str:
    """A text cell of a CSV row: '' for an empty one (pandas reads it as NaN)."""
    return "" if value is None or (isinstance(value, float) and math.isnan(value)) else _e(value)


def _link(target: Path, out: Path, text: str) -> str:
    """A link from the report at ``out`` to ``target`` when it exists, else plain text."""
    if not target.is_file():
        return _e(text)
    href = Path(os.path.relpath(target, out.parent)).as_posix()
    return f'<a href="{_e(href)}">{_e(text)}</a>'


def _population_summary(pop: Any, tables: Any) -> str:
    m = pop.manifest
    rows = [[_e(MANIFEST_LABELS[k]), _e(_plain(m[k]))] for k in MANIFEST_LABELS if k in m]
    rows += [
        [_e(k.replace("_", " ")), _e(_plain(v))]
        for k, v in m.items()
        if k not in OWN_ROWS and k not in MANIFEST_LABELS
    ]
    if "reference" in m:
        source = f" ({m['reference_source']})" if m.get("reference_source") else ""
        unit = f" {m['reference_unit']}" if m.get("reference_unit") else ""
        rows.append(["reference subject", _e(f"{_plain(m['reference'])}{unit}{source}")])
    if "measurement_uncertainty" in m:
        rows.append(
            [
                "measurement uncertainty",
                _e(f"+- {_plain(m['measurement_uncertainty'])} x each curve's peak (its band)"),
            ]
        )
    session = m.get("timings_s", {}).get("this_session_s")
    if session is not None:
        rows.append(["calibrations, last session (s)", _f(session, ".1f")])
    statuses: dict[str, int] = {}
    for s in pop.specimens:
        statuses[s.status] = statuses.get(s.status, 0) + 1
    counts = ", ".join(f"{n} {k}" for k, n in sorted(statuses.items()))
    rows.insert(0, ["specimens", f"{len(pop.specimens)} ({_e(counts or 'none')})"])
    corridor = pop.corridor.status if pop.corridor else "none (not calibrated)"
    rows.insert(1, ["corridor fit", _e(corridor)])
    rows.append(["configurations", _e(", ".join(tables.configurations))])
    return _table(["item", "value"], rows, text_cols=2)


def _population_warning(runs: dict[str, Any]) -> str:
    odd: dict[str, dict[str, None]] = {}  # the members of each kind, in the population's order
    for member, run in runs.items():
        if isinstance(run, str):
            continue
        for c in run.study.corridors.values():
            if c.provenance in ("reconstructed", "synthetic"):
                odd.setdefault(c.provenance_label, {})[member] = None
    if not odd:
        return ""
    parts = "; ".join(f"{kind}: {', '.join(who)}" for kind, who in sorted(odd.items()))
    return (
        '<div class="warning" id="provenance-warning"><strong>Corridor provenance warning'
        f"</strong><p>The curves these calibrations were fitted to are not measured ({_e(parts)})"
        ". Every parameter, statistic and injury moment below is only as good as the "
        "assumptions they were made from; none is a result about real specimens.</p></div>"
    )


def _population_table(pop: Any, tables: Any, out: Path) -> str:
    configs = tables.configurations
    frame = tables.specimen_rows().set_index("specimen")
    rows = []
    for member in pop.specimens:
        r = frame.loc[member.id] if member.id in frame.index else pd.Series(dtype=object)
        status = str(r.get("status", member.status))
        cells = [
            _link(member.run / REPORT_NAME, out, member.id),
            _e(status),
            _text(r.get("basis")),
            _f(r.get("subject", math.nan)),
            _f(r.get("reference", math.nan)),
            _f(r.get("length_factor", math.nan), ".4f"),
            _f(r.get("mass_factor", math.nan), ".4f"),
            _f(r.get("f1", math.nan)),
        ]
        cells += [_f(100 * float(r.get(f"{c}_nrms", math.nan)), ".2f") for c in configs]
        cells += [_score(r.get("iso18571_mean")), _text(r.get("iso18571_grade"))]
        cells += [_f(r.get(f"{c}_injury_Nm", math.nan), ".1f") for c in configs]
        rows.append(cells)
    header = (
        ["specimen", "status", "basis", "subject", "reference", "length factor", "mass factor"]
        + ["f1 (-)"]
        + [f"{c} NRMS (%)" for c in configs]
        + ["ISO 18571 (mean)", "grade"]
        + [f"{c} injury moment (Nm, the specimen's own)" for c in configs]
    )
    return _table(header, rows, text_cols=3)


def _not_shown(runs: dict[str, Any]) -> str:
    missing = [(m, why) for m, why in runs.items() if isinstance(why, str)]
    if not missing:
        return ""
    items = "".join(f"<li><b>{_e(m)}</b>: {_e(why)}</li>" for m, why in missing)
    return (
        f'<p class="missing">{len(missing)} member(s) have no calibration to show; they are '
        f"left out of the statistics and drawn empty in the figure:</p><ul>{items}</ul>"
    )


def _population_stats(tables: Any) -> str:
    stats = tables.variable_rows()
    rows = [
        [
            _e(v),
            _e(r.get("unit", "")),
            _f(r["n"], ".0f"),
            _f(r["mean_ref"]),
            _f(r["sd_ref"]),
            _f(100 * float(r["cv"]), ".1f"),
            _f(r["min_ref"]),
            _f(r["max_ref"]),
            _f(r["corridor_ref"]),
            _e(_yes(r["corridor_inside"])),
            _f(r["corridor_z"], ".2f"),
        ]
        for v, r in stats.iterrows()
    ]
    header = [
        "variable",
        "unit",
        "n",
        "mean",
        "SD",
        "CV (%)",
        "min",
        "max",
        "corridor fit",
        "inside range",
        "z (SDs)",
    ]
    return (
        '<p class="note">Every value scaled back to the reference subject (V / length factor '
        "** k, k the exponent of the variable's unit). SD with ddof 1; CV = SD / |mean|; "
        "inside range: the corridor fit's value lies within the specimens' min&ndash;max; "
        "z: its distance from the mean in SDs.</p>" + _table(header, rows, text_cols=2)
    )


def _corridor_against_population(pop: Any, tables: Any, runs: dict[str, Any], out: Path) -> str:
    from scipy.stats import t as student

    from pedopt.population.layout import CORRIDOR_RUN

    if pop.corridor is None:
        return '<p class="missing">The population has no corridor fit to compare.</p>'
    stats = tables.variable_rows()
    inside = [v for v, r in stats.iterrows() if _yes(r["corridor_inside"]) == "yes"]
    outside = [v for v in stats.index if v not in inside]
    out_text = f" Outside: {_e(', '.join(outside))}." if outside else ""
    own = pop.corridor.run / REPORT_NAME
    fit = runs.get(CORRIDOR_RUN)
    fit_text = (
        f"f1 = {_f(fit.require_selected()['f1'])}"
        if not isinstance(fit, str | None)
        else _e(fit or pop.corridor.status)
    )
    parts = [
        f"<p>The same study calibrated to the population's corridor ({fit_text}"
        + (f"; {_link(own, out, 'its report')}" if own.is_file() else "")
        + f"). <b>{len(inside)} of {len(stats)}</b> corridor-fit parameters lie inside the "
        f"per-specimen spread (min&ndash;max, reference units).{out_text}</p>"
    ]
    injury = tables.injury_rows()
    rows = []
    for c, r in injury.iterrows():
        n, mean, sd, value = (float(r[k]) for k in ("n", "mean_ref", "sd_ref", "corridor_ref"))
        half = math.nan
        if n >= 2 and math.isfinite(sd):
            half = float(student.ppf(0.5 + POPULATION_CONFIDENCE / 2, n - 1)) * sd / math.sqrt(n)
        verdict = ""
        if math.isfinite(half) and math.isfinite(value):
            verdict = "yes" if abs(value - mean) <= half else "no"
        rows.append(
            [
                _e(c),
                _f(value, ".1f"),
                _f(mean, ".1f"),
                _f(sd, ".1f"),
                _f(n, ".0f"),
                f"{_f(mean - half, '.1f')}&ndash;{_f(mean + half, '.1f')}",
                _f(r["corridor_z"], ".2f"),
                _e(verdict or "not decidable"),
            ]
        )
    if not rows:
        parts.append('<p class="missing">No injury moments (no failure data in the study).</p>')
        return "".join(parts)
    level = f"{POPULATION_CONFIDENCE:.0%}"
    header = [
        "configuration",
        "corridor fit (Nm)",
        "population mean (Nm, reference subject)",
        "SD (Nm)",
        "n",
        f"{level} interval of the mean (Nm)",
        "z (SDs)",
        "corridor fit is the mean's",
    ]
    parts.append(
        "<p>Is the corridor fit's injury moment the population mean's? Yes when it lies in "
        f"the {level} interval of the specimens' mean, their moments scaled back to the "
        "reference subject (M / length factor ** 3; Student's t, n - 1 degrees of "
        "freedom).</p>" + _table(header, rows, text_cols=1)
    )
    return "".join(parts)


def _identifiability_summary(pop: Any) -> str:
    path = pop.dir / IDENTIFIABILITY_SUMMARY
    if not path.is_file():
        return ""
    frame = pd.read_csv(path)
    columns = [
        ("variable", "variable", None),
        ("unit", "unit", None),
        ("corridor_identified", "identified by the corridor", None),
        ("corridor_near_spread", "corridor near-optimal spread", ".2f"),
        ("specimens_identified", "specimens identifying it", ".0f"),
        ("specimens", "specimens analysed", ".0f"),
        ("specimen_near_spread_median", "median specimen spread", ".2f"),
        ("specimens_tighter", "specimens tighter than the corridor", ".0f"),
    ]
    missing = [c for c, _, _ in columns if c not in frame.columns]
    if missing:
        raise UserError(
            f"{path}: no column {missing[0]!r}; expected {', '.join(c for c, _, _ in columns)}"
        )
    rows = [
        [_e(r[c]) if spec is None else _f(r[c], spec) for c, _, spec in columns]
        for _, r in frame.iterrows()
    ]
    return (
        "<h2>Identifiability per specimen</h2>"
        "<p>The identifiability analysis of the corridor fit beside each specimen's (spreads "
        "as fractions of each variable's range; from identifiability_summary.csv).</p>"
        + _table([h for _, h, _ in columns], rows, text_cols=3)
    )


def build_population_report(population_dir: str | os.PathLike, out: Path | None = None) -> str:
    """The report of a population run as one HTML document (no simulation); ``out``, where
    it will be written, makes the links to the members' reports relative to it."""
    from pedopt.population.layout import FIGURE, read_population
    from pedopt.population.plots import open_members, read_tables

    pop = read_population(population_dir)
    out = out if out is not None else pop.dir / REPORT_NAME
    tables = read_tables(pop)
    runs = open_members(pop)
    title = f"pedopt population report: {pop.dir.name}"
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{_e(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{_e(title)}</h1>",
        f'<p class="note">Population run {_e(pop.dir.resolve())}; report by pedopt '
        f"{_e(__version__)} on {_e(time.strftime('%Y-%m-%d %H:%M'))}.</p>",
        _population_warning(runs),
        "<h2>Summary</h2>",
        _population_summary(pop, tables),
        "<h2>Population</h2>",
        _population_table(pop, tables, out),
        _not_shown(runs),
        "<h2>Parameter statistics</h2>",
        _population_stats(tables),
        "<h2>Parameters and fits</h2>",
        _img_file(pop.dir / FIGURE, "parameter spread and the fits of every specimen"),
        "<h2>Corridor against population</h2>",
        _corridor_against_population(pop, tables, runs, out),
        _identifiability_summary(pop),
        "</body></html>",
    ]
    return "\n".join(p for p in parts if p)


def write_population_report(
    population_dir: str | os.PathLike, out: str | os.PathLike | None = None
) -> Path:
    """Write the report of a population run (default ``RUN/report.html``); return its path."""
    path = Path(out) if out is not None else Path(population_dir) / REPORT_NAME
    if path.suffix.lower() not in (".html", ".htm"):
        raise UserError(f"report output {path}; expected a file name ending in .html")
    return atomic_write_text(path, build_population_report(population_dir, path))


__all__ = [
    "build_population_report",
    "build_report",
    "refresh_report",
    "write_population_report",
    "write_report",
]
