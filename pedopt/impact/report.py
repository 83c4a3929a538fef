"""``report.html`` of a strike: provenance, targets beside the paper's, events, the pictures.

One self-contained page (the PNGs embedded), built with the calibration report's helpers.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from pedopt import __version__
from pedopt.impact import injuries, outputs
from pedopt.impact.strike import Strike
from pedopt.io import atomic_write_text
from pedopt.report import _CSS, _e, _f, _img_file, _table

LIMITATIONS = (
    "no contralateral leg: the half of the upper body it would carry, and its balance, are "
    "an assumption (the upper-body lump at the hip and the tilt about the ankle);",
    "no sagittal stance offset: the PMHS stood in mid-stance gait with the struck limb back, "
    "which a frontal (Y-Z) model cannot hold;",
    "no torso: a lump at the hip joint centre stands in for it, so the thigh can lever about "
    "the bonnet edge with nothing above to stop it (the leg's Y velocity can exceed the "
    "vehicle's);",
    "no out-of-plane motion: knee flexion, tibial torsion and foot rotation about Z are absent.",
)


def _provenance(st: Strike) -> str:
    p = st.provenance
    rows = [
        ["leg", _e(p.get("leg", "?"))],
        ["thigh", _e(p.get("thigh", "?"))],
        ["pedestrian file", _e(p.get("pedestrian", "?"))],
        ["vehicle file", _e(p.get("vehicle", "?"))],
        ["speed", f"{st.model.speed:g} m/s (displacement control)"],
        ["duration", f"{st.time[-1] * 1e3:g} ms, gravity from t = 0, standing start"],
        ["time step", f"{st.dt:g} s (semi-implicit Euler; the penalty pins' stiffness sets it)"],
        [
            "designs",
            f"{st.model.n} ({_e(', '.join(st.model.labels[:8]))}"
            + (", ..." if st.model.n > 8 else "")
            + ")",
        ],
    ]
    return _table(["input", "source"], rows, text_cols=2)


def _targets(st: Strike) -> str:
    frame = outputs.targets_frame(st)
    rows = []
    for name, group in frame.groupby("quantity", sort=False):
        first = group.iloc[0]
        values = group["pedopt"].to_numpy(float)
        # an injury time that never came is no injury, not a missing number
        none = first["unit"] == "ms" and not np.isfinite(first["pedopt"])
        spread = (
            f"{_f(np.nanmin(values), '.2f')} to {_f(np.nanmax(values), '.2f')}"
            if st.model.n > 1 and np.isfinite(values).any()
            else "&ndash;"
        )
        rows.append(
            [
                _e(name),
                "none" if none else _f(first["pedopt"], ".2f"),
                spread,
                _f(first["paper"], ".1f"),
                _e(first["unit"]),
                _e(first["definition"]),
                _e(first["paper_source"]),
            ]
        )
    header = ["quantity", f"pedopt ({st.model.labels[0]})", "all designs", "paper", "unit"]
    return _table([*header, "definition", "paper's source"], rows, text_cols=1)


def _events(st: Strike) -> str:
    rows = [r for r in outputs.all_events(st) if r["design"] == 0]
    if not rows:
        body = '<p class="note">No injury in this strike.</p>'
    else:
        body = _table(
            ["time ms", "place", "criterion", "value", "unit"],
            [
                [
                    _f(r["time_ms"], ".2f"),
                    _e(r["place"]),
                    _e(r["criterion"]),
                    _f(r["value"], ".3g"),
                    _e(r["unit"]),
                ]
                for r in rows
            ],
            text_cols=0,
        )
    first = injuries.first_knee_criterion(st.final, 0)
    where = f"<p>Design {_e(st.model.labels[0])}" + (
        f" (the first of {st.model.n}; events.csv holds every design's).</p>"
        if st.model.n > 1
        else ".</p>"
    )
    return where + body + f"<p>First knee criterion to be met: {_e(first)}.</p>"


def build_report(st: Strike, folder: Path) -> str:
    """The page of a strike whose files are in ``folder`` (its PNGs are embedded)."""
    title = f"pedopt impact: the calibrated limb struck at {st.model.speed:g} m/s"
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{_e(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{_e(title)}</h1>",
        f'<p class="note">Folder {_e(folder.resolve())}; report by pedopt {_e(__version__)} '
        f"on {_e(time.strftime('%Y-%m-%d %H:%M'))}.</p>",
        '<div class="warning"><strong>A planar model with assumed inputs.</strong> The leg '
        "and thigh are the calibrations (or the paper's Table 4); the hip, knee, ankle, foot, "
        "ground and vehicle are the pedestrian and vehicle files' values, each tagged there "
        "as from the paper (P), another source (O) or an assumption. Nothing was tuned to "
        "the paper's targets: the comparison below is as it comes out.</div>",
        "<h2>Inputs and provenance</h2>",
        _provenance(st),
        "<h2>The paper's targets</h2>",
        '<p class="note">Signs SAE J211 (+Y right, +Z down; "upward" is -Z). The paper\'s '
        "values are its 3-D MADYMO model's, with the vehicle's sharp lower ridge.</p>",
        _targets(st),
        "<h2>Injuries as they happened</h2>",
        _events(st),
        "<h2>Histories</h2>",
        _img_file(
            folder / "impact.png", "knee valgus, thigh and leg Z accelerations, leg Y velocity"
        ),
        "<h2>Frames (posterior view)</h2>",
        _img_file(folder / "frames.png", "stick figure and vehicle profile"),
        "<h2>What the planar model cannot do</h2>",
        "<ul>" + "".join(f"<li>{_e(x)}</li>" for x in LIMITATIONS) + "</ul>",
        "</body></html>",
    ]
    return "\n".join(parts)


def write_report(st: Strike, folder: Path) -> Path:
    """Write ``folder/report.html`` (after the strike's PNGs, which it embeds)."""
    return atomic_write_text(folder / "report.html", build_report(st, folder))


__all__ = ["LIMITATIONS", "build_report", "write_report"]
