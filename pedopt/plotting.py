"""Every figure pedopt draws, on matplotlib's object-oriented ``Figure`` API.

No pyplot and no ``matplotlib.use()``: figures are built, saved atomically or
rendered to PNG bytes, and dropped, so importing this module changes no global
matplotlib state and works without a display. Callers pass plain data (tables,
corridors, simulation results); nothing here simulates or reads a run.
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FixedLocator, FuncFormatter, MaxNLocator, NullFormatter

from pedopt.corridors.format import RECONSTRUCTED_PLOT_LABEL, Corridor
from pedopt.corridors.units import axis_label
from pedopt.io import atomic_savefig
from pedopt.objectives import corridor_channel
from pedopt.sim.types import SimulationResult
from pedopt.vocab import anatomical_key

SYNTHETIC_PLOT_LABEL = "SYNTHETIC \u2014 generated data, not experimental corridors"


# --------------------------------------------------------------------------- helpers


def save(fig: Figure, path: str | os.PathLike) -> Path:
    """Write ``fig`` to ``path`` atomically (format from the suffix)."""
    return atomic_savefig(path, fig)


def png_bytes(fig: Figure, dpi: int = 110) -> bytes:
    """The figure as PNG bytes (for embedding in the HTML report)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def provenance_banner(corridors: Iterable[Corridor]) -> str:
    """The warning every figure made from non-experimental corridors carries ('' if none)."""
    kinds = {c.provenance for c in corridors}
    if "reconstructed" in kinds:
        return RECONSTRUCTED_PLOT_LABEL
    if "synthetic" in kinds:
        return SYNTHETIC_PLOT_LABEL
    return ""


def _banner(fig: Figure, text: str) -> None:
    if text:
        fig.text(0.5, 0.995, text, ha="center", va="top", color="red", fontsize=10, weight="bold")


def anatomical(corridors: Iterable[Corridor]) -> list[Corridor]:
    """Corridors ordered proximal, mid, distal within each segment."""
    return sorted(corridors, key=lambda c: (c.segment, anatomical_key(c.location), c.name))


def _tick_text(value: float, _pos: Any = None) -> str:
    return f"{value:.3g}"


LOG_TICK_SUBS = ((1.0,), (1.0, 2.0, 5.0), (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0))
"""Tick mantissas tried on a log axis, sparsest first (the usual 1-2-5 progression)."""
MAX_LOG_TICKS = 7
"""At most this many labelled ticks on a log axis (more crowd a 4-inch panel)."""


def log_ticks(lo: float, hi: float, *, at_least: int = 2) -> list[float]:
    """Tick values of a log axis over ``[lo, hi]``: the sparsest mantissa progression that
    puts ``at_least`` ticks inside, every other decade when even decades crowd, and, for a
    span narrower than neighbouring 1..9 mantissas, evenly spaced values rounded to the
    fewest significant digits that keep them apart."""
    if not (lo > 0 and hi > lo and math.isfinite(hi)):
        return [lo] if lo > 0 and math.isfinite(lo) else []
    decades = range(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1)
    for subs in LOG_TICK_SUBS:
        ticks = [m * 10.0**e for e in decades for m in subs if lo <= m * 10.0**e <= hi]
        if len(ticks) >= at_least:
            step = math.ceil(len(ticks) / MAX_LOG_TICKS)
            return ticks[::step]
    for digits in range(2, 8):
        ticks = sorted({float(f"{v:.{digits}g}") for v in np.geomspace(lo, hi, at_least + 2)[1:-1]})
        ticks = [t for t in ticks if lo <= t <= hi]
        if len(ticks) >= at_least:
            return ticks
    return [lo, hi]


def label_log_axis(axis: Any, lo: float, hi: float, *, at_least: int = 2) -> None:
    """Labelled ticks from :func:`log_ticks` on a log ``axis`` (minor ticks unlabelled)."""
    axis.set_major_locator(FixedLocator(log_ticks(lo, hi, at_least=at_least)))
    axis.set_major_formatter(FuncFormatter(_tick_text))
    axis.set_minor_formatter(NullFormatter())


# --------------------------------------------------------------------------- corridors


def draw_corridor(
    ax: Any, corridor: Corridor, *, color: str = "tab:gray", provenance: bool = True
) -> Any:
    """Draw ``corridor`` on an axis: band, average, bottoming-out marker, labels.

    Axis units are the corridor's (deflection in mm or time in ms; moment in Nm or force
    in N), so overlays must use the same. The provenance is in the title, and
    reconstructed/synthetic corridors also get a red label inside the axis; with
    ``provenance=False`` neither (for figures that say it once, in their banner).
    Returns ``ax``.
    """
    d = corridor.x
    ax.fill_between(
        d, corridor.lower, corridor.upper, color=color, alpha=0.3, label="corridor band"
    )
    ax.plot(d, corridor.mean, color="black", lw=1.5, label="corridor average")
    b = corridor.bottoming_out_mm
    # on a time axis the bottoming-out deflection is reached at b / ram speed (mm / (m/s) = ms)
    xb = b if corridor.abscissa == "deflection" else b / corridor.ram_speed_m_s
    ax.axvline(xb, color="tab:blue", ls=":", lw=1)
    ax.plot(
        [xb],
        [float(corridor.mean_at(xb))],
        marker="o",
        color="tab:blue",
        ls="none",
        label=f"bottoming out ({b:g} mm)",
    )
    ax.set_xlabel(axis_label(corridor.abscissa))
    ax.set_ylabel(axis_label(corridor.quantity))
    ax.set_title(
        f"{corridor.name} [{corridor.provenance}]" if provenance else corridor.name, fontsize=9
    )
    if provenance and corridor.provenance in ("reconstructed", "synthetic"):
        ax.text(
            0.02,
            0.98,
            corridor.plot_label.replace(" \u2014 ", " \u2014\n", 1),
            transform=ax.transAxes,
            color="red",
            fontsize=7,
            fontweight="bold",
            va="top",
            ha="left",
        )
    ax.set_xlim(left=0)
    ax.grid(True, alpha=0.3)
    return ax


def plot_corridors(corridors: Mapping[str, Corridor]) -> Figure:
    """All corridors, one row per segment, panels proximal to distal, plus a provenance box."""
    ordered = anatomical(corridors.values())
    segments = sorted({c.segment for c in ordered})
    rows = [[c for c in ordered if c.segment == s] for s in segments] or [[]]
    n_cols = max(3, max(len(r) for r in rows))
    fig = Figure(figsize=(4.7 * n_cols, 4.2 * len(rows) + 1.2))
    axes = np.atleast_2d(fig.subplots(len(rows), n_cols, squeeze=False))
    for r, row in enumerate(rows):
        for k in range(n_cols):
            if k < len(row):
                draw_corridor(axes[r][k], row[k])
            else:
                axes[r][k].set_axis_off()
    info = axes[-1][-1] if len(rows[-1]) < n_cols else fig.add_axes((0.0, 0.0, 0.01, 0.01))
    info.set_axis_off()
    counts: dict[str, int] = {}
    for c in ordered:
        counts[c.provenance] = counts.get(c.provenance, 0) + 1
    summary = ", ".join(f"{v} {k}" for k, v in sorted(counts.items())) or "none"
    lines = [f"Provenance: {summary}"] + [f"{c.name}: {c.provenance_label}" for c in ordered]
    info.text(0.0, 1.0, "\n".join(lines), va="top", ha="left", fontsize=8, wrap=True)
    fig.suptitle(f"Response corridors (provenance: {summary})", fontsize=11, y=0.965)
    if ordered:
        # one legend for the figure: every panel draws the same three elements
        handles, labels = axes[0][0].get_legend_handles_labels()
        labels = [
            "bottoming out (dotted line)" if lb.startswith("bottoming") else lb for lb in labels
        ]
        fig.legend(
            handles, labels, loc="upper right", fontsize=8, ncols=3, bbox_to_anchor=(0.99, 0.94)
        )
    _banner(fig, provenance_banner(ordered))
    fig.subplots_adjust(top=0.86 if len(rows) > 1 else 0.8, hspace=0.35, wspace=0.25)
    return fig


# --------------------------------------------------------------------------- simulations


def speed_note(corridor: Corridor, speed_m_s: float | None) -> str:
    """'' when ``speed_m_s`` is the corridor's test speed (or not given), else what differs."""
    if speed_m_s is None or math.isclose(speed_m_s, corridor.ram_speed_m_s, rel_tol=1e-9):
        return ""
    return (
        f"corridor at {corridor.ram_speed_m_s:g} m/s (test speed), simulated at {speed_m_s:g} m/s"
    )


def plot_moment_deflection(
    result: SimulationResult,
    corridor: Corridor,
    *,
    cfc: float = 0.0,
    max_lines: int = 20,
    speed_m_s: float | None = None,
) -> Figure:
    """Each design's channel over the corridor band: the segment moment (or ram force)
    against deflection (or time), whichever the corridor holds.

    With ``cfc > 0`` each design's CFC-filtered channel (what the objectives compare) is
    drawn solid and the raw one thin beneath it. ``speed_m_s``, the simulated ram speed,
    is named in the title when it is not the corridor's test speed.
    """
    fig = Figure(figsize=(7.6, 4.8))
    ax = fig.add_subplot()
    draw_corridor(ax, corridor)
    note = speed_note(corridor, speed_m_s)
    if note:
        ax.set_title(f"{ax.get_title()}\n{note}", fontsize=9)
    status = result.status_names()
    x_si, raw = corridor_channel(result, corridor, 0.0)
    filtered = corridor_channel(result, corridor, cfc)[1] if cfc else raw
    label_each = result.n_designs <= 8
    for i in range(min(result.n_designs, max_lines)):
        d = np.where(np.isfinite(result.deflection[i]), x_si * 1e3, np.nan)
        ok = np.isfinite(d)
        colour = f"C{(i + 1) % 10}"
        if cfc:
            ax.plot(d[ok], raw[i][ok], lw=0.7, alpha=0.5, color=colour)
        ax.plot(
            d[ok],
            filtered[i][ok],
            lw=1.6,
            color=colour,
            label=f"design {i} ({status[i]})" if label_each else None,
        )
    if cfc:
        ax.plot([], [], lw=0.7, alpha=0.5, color="0.4", label="raw (thin)")
        ax.plot([], [], lw=1.6, color="0.4", label=f"CFC {cfc:g} (solid)")
    ax.set_xlim(0, max(corridor.max_x * 1.08, 1.0))
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    _banner(fig, provenance_banner([corridor]))
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    return fig


# --------------------------------------------------------------------------- runs


ZOOM_LOG_SPAN = 10.0
"""A zoomed axis whose values span less than this factor is drawn linear (a log axis
over less than a decade has few labelled ticks), a wider one logarithmic."""


def zoom_axis(ax: Any, which: str, values: np.ndarray) -> None:
    """Fit ``ax``'s x or y axis to ``values`` with labelled ticks inside them: linear with
    a 6 % margin when they span less than :data:`ZOOM_LOG_SPAN` (or reach 0), else log."""
    lo, hi = float(np.min(values)), float(np.max(values))
    axis, set_scale, set_lim = (
        (ax.xaxis, ax.set_xscale, ax.set_xlim)
        if which == "x"
        else (ax.yaxis, ax.set_yscale, ax.set_ylim)
    )
    if lo <= 0 or hi < ZOOM_LOG_SPAN * lo:
        set_scale("linear")
        pad = 0.06 * (hi - lo) if hi > lo else 0.05 * abs(hi) or 1.0
        set_lim(lo - pad, hi + pad)
        axis.set_major_locator(MaxNLocator(nbins=5))
        axis.set_major_formatter(FuncFormatter(_tick_text))
        return
    set_scale("log")
    set_lim(lo / 1.15, hi * 1.15)
    label_log_axis(axis, lo / 1.15, hi * 1.15)


def plot_pareto(
    evaluations: pd.DataFrame,
    front: pd.DataFrame,
    chosen: int,
    *,
    n_doe: int,
    penalty: float,
    rule: str,
    title: str,
    banner: str = "",
    f1_label: str = "f1: mean normalised RMS moment error (dimensionless)",
    f2_off: bool = False,
) -> Figure:
    """Every evaluated design and the front in (f1, f2), on log axes, beside the front
    alone.

    The left panel holds every design; the right one zooms on the front, with labelled
    ticks inside its range (a front narrower than a decade otherwise gets none). f2 is
    never negative but can be exactly 0 (every counted restraint at the target ratio);
    those designs sit on the axis floor and a note says so. With ``f2_off`` (a
    single-objective search, f2 0 throughout) f1 is drawn against the evaluation number.
    """
    if f2_off:
        return _plot_single_objective(
            evaluations, n_doe=n_doe, penalty=penalty, title=title, banner=banner, label=f1_label
        )
    fig = Figure(figsize=(12.4, 5.0))
    ax_all, ax_front = fig.subplots(1, 2)
    ok = evaluations[(evaluations.f1 < penalty) & (evaluations.f2 < penalty)]
    positive = ok.f2[ok.f2 > 0]
    floor = 0.5 * float(positive.min()) if len(positive) else 1e-3

    def f2(values: pd.Series) -> np.ndarray:
        return np.where(values.to_numpy(float) > 0, values.to_numpy(float), floor)

    is_doe = ok["eval"] < n_doe
    fs = front.sort_values("f1")
    n_zero = int((ok.f2 <= 0).sum())
    for ax in (ax_all, ax_front):
        if ax is ax_all:
            ax.scatter(ok.f1[is_doe], f2(ok.f2[is_doe]), s=8, c="0.7", label="DOE designs")
            ax.scatter(
                ok.f1[~is_doe], f2(ok.f2[~is_doe]), s=8, c="tab:blue", alpha=0.35, label="NSGA-II"
            )
        ax.plot(fs.f1, f2(fs.f2), "o-", c="tab:red", ms=4, label="Pareto front")
        ax.plot(
            [front.f1.iloc[chosen]],
            f2(front.f2.iloc[[chosen]]),
            "*",
            c="k",
            ms=14,
            label=f"selected ({rule})",
        )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(f1_label, fontsize=9)
        ax.grid(alpha=0.3, which="both")
    ax_all.set_ylim(bottom=floor * 0.8)
    if n_zero:
        for ax in (ax_all, ax_front):
            ax.axhline(floor, color="0.5", lw=0.6, ls="--")
        ax_all.text(
            0.99,
            floor,
            f" f2 = 0 ({n_zero} designs), drawn at the axis floor",
            transform=ax_all.get_yaxis_transform(),
            ha="right",
            va="bottom",
            fontsize=7,
            color="0.3",
        )
    # the zoom: the front's own range with ticks labelled inside it
    zoom_axis(ax_front, "x", fs.f1.to_numpy(float))
    zoom_axis(ax_front, "y", f2(fs.f2))
    for axis, lim in ((ax_all.xaxis, ax_all.get_xlim()), (ax_all.yaxis, ax_all.get_ylim())):
        label_log_axis(axis, *lim, at_least=3)  # a wide panel: room for 1-2-5
    ax_all.set_xlim(ax_all.get_xlim())
    ax_all.set_ylim(ax_all.get_ylim())
    ax_all.set_ylabel("f2: mean |dynamic/static ratio - target| (dimensionless)", fontsize=9)
    ax_all.set_title("every evaluated design", fontsize=9)
    ax_front.set_ylabel("f2 (dimensionless)", fontsize=9)
    ax_front.set_title(f"the front alone ({len(front)} designs)", fontsize=9)
    ax_all.legend(fontsize=8, loc="upper right")
    fig.suptitle(f"{title}: Pareto front", fontsize=10, y=0.93)
    _banner(fig, banner)
    fig.tight_layout(rect=(0, 0, 1, 0.92))
    return fig


def _fit_title(name: str, metrics: Mapping[str, Any] | None) -> str:
    if not metrics:
        return name
    iso = metrics.get("iso18571")
    grade = metrics.get("iso18571_grade") or ""
    rated = (
        f"ISO 18571 {iso:.2f} ({grade})"
        if iso is not None and math.isfinite(float(iso))
        else "ISO 18571 not rated"
    )
    return (
        f"{name}\nNRMS {100 * metrics['nrms']:.1f} %, in band {100 * metrics['inside']:.0f} %, "
        f"{rated}"
    )


def plot_fits(
    corridors: Sequence[Corridor],
    sims: Mapping[str, SimulationResult],
    *,
    cfc: float,
    metrics: Mapping[str, Mapping[str, Any]] | None = None,
    design: int | None = None,
) -> Figure:
    """The selected design over each corridor band, panels proximal to distal.

    ``metrics`` (``selected.json``'s ``per_configuration``) puts each panel's NRMS,
    in-band share and ISO/TS 18571 rating in its title; ``design`` (the eval id) goes in
    the figure's title and legend. The provenance is said once, in the banner (and in the
    panel titles only when the corridors' provenances differ).
    """
    ordered = anatomical(corridors)
    mixed = len({c.provenance for c in ordered}) > 1
    fig = Figure(figsize=(4.6 * len(ordered) + 2.4, 4.8))
    axes = fig.subplots(1, len(ordered), squeeze=False)[0]
    who = f"selected design (eval {design})" if design is not None else "selected design"
    for ax, corridor in zip(axes, ordered, strict=True):
        draw_corridor(ax, corridor, provenance=mixed)
        name = f"{corridor.name} [{corridor.provenance}]" if mixed else corridor.name
        ax.set_title(_fit_title(name, (metrics or {}).get(corridor.name)), fontsize=9)
        res = sims[corridor.name]
        x_si, raw = corridor_channel(res, corridor, 0.0)
        d = np.where(np.isfinite(res.deflection[0]), x_si * 1e3, np.nan)
        keep = np.isfinite(d) & (d <= corridor.max_x + 1e-9)
        if cfc:
            ax.plot(d[keep], raw[0][keep], c="tab:red", lw=0.8, alpha=0.45, label="raw")
        measured = corridor_channel(res, corridor, cfc)[1][0]
        ax.plot(
            d[keep],
            measured[keep],
            c="tab:red",
            lw=2,
            label=f"{who}{f', CFC {cfc:g}' if cfc else ''}",
        )
    handles, labels = axes[-1].get_legend_handles_labels()
    axes[-1].legend(
        handles, labels, fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0
    )
    fig.suptitle(f"Fits of the {who}", fontsize=10, y=0.93)
    _banner(fig, provenance_banner(ordered))
    fig.tight_layout(rect=(0, 0, 1, 0.91))
    return fig


def plot_specimens(  # noqa: C901 - one layer of the figure per block
    scaled: Mapping[str, tuple[np.ndarray, np.ndarray]],
    corridor: Corridor,
    *,
    arc: Any = None,
    prepared: Mapping[str, Any] | None = None,
    failure: Mapping[str, Any] | None = None,
    curve_ends: np.ndarray | None = None,
) -> Figure:
    """Every scaled specimen curve with the built corridor's average and band.

    ``arc``, an arc-length result (:class:`pedopt.corridors.arclength.ArcLengthResult`),
    adds its 2-D characteristic average and ellipse envelope; other results are ignored.
    ``prepared`` (:class:`pedopt.corridors.build.Prepared` per specimen) draws every
    curve in full, the parts the corridor does not use (before contact, after failure,
    outside the point-wise grid) in grey, and names each curve's contact shift;
    ``failure`` (the sidecar's ``[build.failure]``) adds the failure points with their
    1-SD covariance ellipse; ``curve_ends`` marks where curves end inside an
    ``--extent all`` corridor. The x axis is never cropped to the corridor.
    """
    from matplotlib.patches import Ellipse

    fig = Figure(figsize=(8.4, 5.2))
    ax = fig.add_subplot()
    draw_corridor(ax, corridor, color="tab:orange")
    xu, yu = corridor.x_unit, corridor.unit
    grey_label = "not used (before contact, after failure, outside the corridor)"
    for i, (sid, (x, y)) in enumerate(scaled.items()):
        rec = prepared.get(sid) if prepared else None
        label = f"{sid} (scaled)"
        if rec is not None:
            ax.plot(rec.full.x, rec.full.y, lw=0.8, color="0.72", label=grey_label, zorder=1)
            grey_label = "_nolegend_"
            if rec.used_range is not None:
                lo, hi = rec.used_range
                inside = (x >= lo) & (x <= hi)
                x, y = x[inside], y[inside]
            if rec.contact is not None:
                c = rec.contact  # the shift and offset in the raw curve's units
                label += f", contact at {c.x_shift:.3g} {xu}, offset {c.baseline:.3g} {yu} (raw)"
            if rec.flipped:
                label += ", flipped"
        ax.plot(x, y, lw=0.9, alpha=0.75, color=f"C{i % 10}", label=label)
    if arc is not None and hasattr(arc, "left"):
        ax.plot(arc.mean_x, arc.mean_y, "k--", lw=1.2, label="2-D average (arc length)")
        for side, pts in (("left", arc.left), ("right", arc.right)):
            if len(pts):
                ax.plot(
                    pts[:, 0],
                    pts[:, 1],
                    color="tab:brown",
                    lw=1.0,
                    ls="-.",
                    label=f"envelope ({side})",
                )
    if curve_ends is not None and len(curve_ends):
        ax.plot(
            curve_ends,
            [float(corridor.mean_at(v)) for v in curve_ends],
            "v",
            color="tab:red",
            ms=6,
            ls="none",
            label="a curve ends here (--extent all: the mean steps)",
        )
    if failure and failure.get("points"):
        fx = np.array([p["x"] for p in failure["points"]], dtype=float)
        fy = np.array([p["y"] for p in failure["points"]], dtype=float)
        ax.plot(fx, fy, "X", color="tab:red", ms=7, ls="none", label="failure points")
        if fx.size >= 2:
            # covariance ellipse of (x, y): semi-axes 1 SD along its principal directions
            vals, vecs = np.linalg.eigh(np.cov(fx, fy, ddof=1))
            vals = np.clip(vals, 0.0, None)
            angle = float(np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1])))
            ax.add_patch(
                Ellipse(
                    (float(fx.mean()), float(fy.mean())),
                    2.0 * float(np.sqrt(vals[1])),
                    2.0 * float(np.sqrt(vals[0])),
                    angle=angle,
                    fill=False,
                    color="tab:red",
                    ls="--",
                    label="failure 1-SD ellipse",
                )
            )
    ax.autoscale(enable=True)
    method = corridor.build.get("method", "")
    ax.set_title(f"{corridor.name}: {len(scaled)} specimens, {method} corridor", fontsize=10)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    fig.tight_layout()
    return fig


def plot_convergence(history: pd.DataFrame, *, title: str, banner: str = "") -> Figure:
    """Best f1, best f2 and hypervolume against evaluations."""
    fig = Figure(figsize=(13, 4.0))
    axes = fig.subplots(1, 3)
    for ax, col, label in zip(
        axes,
        ["best_f1", "best_f2", "hypervolume"],
        ["best f1 (dimensionless)", "best f2 (dimensionless)", "hypervolume"],
        strict=True,
    ):
        ax.plot(history.evaluations, history[col], "o-", ms=3)
        ax.set_xlabel("evaluations (DOE included)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        # few ticks, whole evaluations: six-digit counts overlapped at the default density
        ax.xaxis.set_major_locator(MaxNLocator(nbins=5, integer=True))
        ax.yaxis.set_major_locator(MaxNLocator(nbins=6))
    axes[0].set_yscale("log")
    label_log_axis(axes[0].yaxis, *axes[0].get_ylim())
    fig.suptitle(title, y=0.93)
    _banner(fig, banner)
    fig.tight_layout(rect=(0, 0, 1, 0.92))
    return fig


def _plot_single_objective(
    evaluations: pd.DataFrame, *, n_doe: int, penalty: float, title: str, banner: str, label: str
) -> Figure:
    """f1 of every evaluated design against its evaluation number, and the best so far."""
    fig = Figure(figsize=(8.4, 5.0))
    ax = fig.add_subplot()
    ok = evaluations[evaluations.f1 < penalty]
    is_doe = ok["eval"] < n_doe
    ax.scatter(ok["eval"][is_doe], ok.f1[is_doe], s=8, c="0.7", label="DOE designs")
    ax.scatter(ok["eval"][~is_doe], ok.f1[~is_doe], s=8, c="tab:blue", alpha=0.35, label="NSGA-II")
    best = evaluations.f1.where(evaluations.f1 < penalty).cummin()
    ax.plot(evaluations["eval"], best, c="tab:red", lw=1.5, label="best so far")
    ax.set_yscale("log")
    ax.set_xlabel("evaluation", fontsize=9)
    ax.set_ylabel(label, fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="upper right")
    fig.suptitle(
        f'{title}: single-objective search (f2 = "none": no Pareto front, the best f1)',
        fontsize=10,
        y=0.95,
    )
    _banner(fig, banner)
    fig.tight_layout(rect=(0, 0, 1, 0.92))
    return fig


def plot_injury(rows: pd.DataFrame, *, banner: str = "") -> Figure:
    """Restraint moments at 50 % risk (elastic and damping parts) beside the paper's."""
    fig = Figure(figsize=(1.9 * len(rows) + 3.5, 4.2))
    ax = fig.add_subplot()
    x = np.arange(len(rows))
    elastic = rows["elastic_moment_Nm"].to_numpy(float)
    damping = rows["damping_moment_Nm"].to_numpy(float)
    paper = rows["paper_injury_moment_Nm"].to_numpy(float)
    ax.bar(x - 0.2, np.nan_to_num(elastic), 0.4, color="tab:blue", label="pedopt: elastic")
    ax.bar(
        x - 0.2,
        np.nan_to_num(damping),
        0.4,
        bottom=np.nan_to_num(elastic),
        color="tab:cyan",
        label="pedopt: damping",
    )
    if np.isfinite(paper).any():  # the paper's values exist for its own configurations only
        ax.bar(x + 0.2, paper, 0.4, color="0.55", label="paper (Kerrigan et al.)")
    for i, status in enumerate(rows["status"]):
        if status != "reached":
            ax.text(x[i] - 0.2, 5, status.replace("_", " "), rotation=90, ha="center", va="bottom")
    labels = [f"{c}\n({r})" for c, r in zip(rows["configuration"], rows["restraint"], strict=True)]
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_ylabel("restraint moment at 50% risk (Nm)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    ax.grid(axis="y", alpha=0.3)
    _banner(fig, banner)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    return fig


# --------------------------------------------------------------------------- uncertainty


def _panel_order(names: Sequence[str], order: Sequence[str]) -> list[str]:
    return [n for n in order if n in names] + [n for n in names if n not in order]


def plot_injury_intervals(
    spread: pd.DataFrame, order: Sequence[str], *, banner: str = ""
) -> Figure:
    """Injury moment intervals per source and configuration beside the selected and paper values.

    ``spread`` has the columns of ``injury_spread.csv``: per source a thin line over the
    range, a bar over 5-95 % and a dot at the median.
    """
    configs = _panel_order(list(dict.fromkeys(spread["configuration"])), order)
    sources = list(dict.fromkeys(spread["source"]))
    fig = Figure(figsize=(3.3 * len(configs) + 1.0, 4.8))
    axes = fig.subplots(1, len(configs), squeeze=False)[0]
    for ax, name in zip(axes, configs, strict=True):
        rows = spread[spread["configuration"] == name].set_index("source")
        x = np.arange(len(sources))
        for i, source in enumerate(sources):
            r = rows.loc[source]
            colour = "tab:red" if source == "combined" else "tab:blue"
            ax.plot([i, i], [r["min_Nm"], r["max_Nm"]], color=colour, lw=1)
            ax.plot([i, i], [r["q05_Nm"], r["q95_Nm"]], color=colour, lw=7, alpha=0.55)
            ax.plot([i], [r["q50_Nm"]], "o", color="k", ms=4)
        first = rows.iloc[0]
        ax.axhline(first["selected_Nm"], color="tab:green", lw=1.2, label="selected design")
        if np.isfinite(first["paper_Nm"]):
            ax.axhline(
                first["paper_Nm"], color="0.4", ls="--", lw=1.2, label="paper (Kerrigan et al.)"
            )
        ax.set_xticks(x, [s.replace("_", " ") for s in sources], rotation=45, ha="right")
        ax.set_title(f"{name} ({first['restraint']})", fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("restraint moment at 50% risk (Nm)")
    # the key to the bars and markers goes beside the last panel, with that panel's lines
    handles, labels = axes[-1].get_legend_handles_labels()
    key = [
        (Line2D([], [], color="tab:blue", lw=7, alpha=0.55), "bar: 5-95 % of one source"),
        (Line2D([], [], color="tab:blue", lw=1), "thin line: its range (min-max)"),
        (Line2D([], [], ls="none", marker="o", color="k", ms=4), "dot: its median"),
        (Line2D([], [], color="tab:red", lw=7, alpha=0.55), "red: every source combined"),
    ]
    axes[-1].legend(
        [*handles, *(h for h, _ in key)],
        [*labels, *(t for _, t in key)],
        fontsize=7,
        loc="upper left",
        bbox_to_anchor=(1.02, 1.0),
        borderaxespad=0,
    )
    _banner(fig, banner)
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    return fig


def plot_injury_vs_f1(
    near: pd.DataFrame,
    order: Sequence[str],
    *,
    delta_f1: float,
    walked: pd.DataFrame | None = None,
    banner: str = "",
) -> Figure:
    """Injury moment against f1 of the near-optimal set and the Pareto front, per configuration.

    ``near`` has the columns of ``near_optimal.csv`` (``f1``, ``on_pareto``,
    ``near_optimal``, ``selected`` and ``<configuration>_injury_Nm``); ``walked``, those
    of ``near_optimal_walk.csv`` (``f1`` and the injury columns), is drawn beneath.
    """
    names = [c.removesuffix("_injury_Nm") for c in near.columns if c.endswith("_injury_Nm")]
    configs = _panel_order(names, order)
    fig = Figure(figsize=(3.6 * len(configs) + 1.8, 4.0))
    axes = fig.subplots(1, len(configs), squeeze=False)[0]
    best = float(near["f1"].min())
    groups = [
        (near["near_optimal"] & ~near["on_pareto"], "tab:blue", "o", 10, "near-optimal"),
        (near["on_pareto"], "tab:orange", "s", 16, "Pareto front"),
        (near["selected"], "k", "*", 120, "selected"),
    ]
    for ax, name in zip(axes, configs, strict=True):
        y = near[f"{name}_injury_Nm"]
        if walked is not None and len(walked):
            ax.scatter(
                walked["f1"],
                walked[f"{name}_injury_Nm"],
                s=4,
                c="0.6",
                alpha=0.4,
                label="near-optimal walk",
            )
        for mask, colour, marker, size, label in groups:
            ax.scatter(
                near["f1"][mask], y[mask], s=size, c=colour, marker=marker, alpha=0.7, label=label
            )
        ax.axvline(best + delta_f1, color="0.4", ls=":", lw=1, label=f"best f1 + {delta_f1:g}")
        ax.set_xscale("log")
        ax.set_xlabel("f1 (dimensionless)")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("restraint moment at 50% risk (Nm)")
    axes[-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0)
    _banner(fig, banner)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    return fig


SOBOL_LABELS = {"ST": "bar: ST, total index", "S1": "bar: S1, first-order index"}


def plot_sobol(sobol: pd.DataFrame, names: Sequence[str], *, banner: str = "") -> Figure:
    """Total (orange) and first-order (blue) Sobol' indices with their intervals.

    One row per output, one column per region; ``sobol`` has the columns of ``sobol.csv``.
    The legend says what the bars and whiskers are (the whiskers' confidence level from
    its ``confidence`` column).
    """
    outputs = list(dict.fromkeys(sobol["output"]))
    regions = list(dict.fromkeys(sobol["region"]))
    fig = Figure(figsize=(0.26 * len(names) * len(regions) + 2.0, 1.9 * len(outputs) + 1.6))
    axes = fig.subplots(len(outputs), len(regions), squeeze=False, sharex=True)
    x = np.arange(len(names))
    for c, region in enumerate(regions):
        for r, output in enumerate(outputs):
            ax = axes[r][c]
            rows = sobol[(sobol["region"] == region) & (sobol["output"] == output)]
            rows = rows.set_index("parameter").reindex(list(names))
            for key, offset, colour in (("ST", -0.2, "tab:orange"), ("S1", 0.2, "tab:blue")):
                v = rows[key].to_numpy(float)
                low = np.clip(v - rows[f"{key}_low"].to_numpy(float), 0, None)
                high = np.clip(rows[f"{key}_high"].to_numpy(float) - v, 0, None)
                ax.bar(
                    x + offset,
                    np.nan_to_num(v),
                    0.4,
                    color=colour,
                    yerr=np.nan_to_num(np.vstack([low, high])),
                    error_kw={"lw": 0.6, "capsize": 1},
                    label=SOBOL_LABELS[key],
                )
            first = rows.dropna(subset=["method"]).iloc[0] if rows["method"].notna().any() else None
            detail = ""
            if first is not None:
                detail = f" [{first['method']}, n_base {int(first['n_base'])}"
                if np.isfinite(first["q2"]):
                    detail += f", Q2 {first['q2']:.2f}"
                detail += "]"
            ax.set_title(f"{output}, {region}{detail}", fontsize=8)
            ax.set_ylim(-0.05, 1.05)
            ax.grid(axis="y", alpha=0.3)
            if c == 0:
                ax.set_ylabel("index")
    for ax in axes[-1]:
        ax.set_xticks(x, list(names), rotation=90, fontsize=7)
    handles, labels = axes[0][-1].get_legend_handles_labels()
    level = sobol["confidence"].dropna() if "confidence" in sobol else pd.Series(dtype=float)
    whisker = (
        f"{float(level.iloc[0]):.0%} bootstrap interval" if len(level) else "bootstrap interval"
    )
    handles.append(Line2D([], [], color="k", lw=0.6, marker="_", ms=6))
    labels.append(f"whisker: {whisker}")
    axes[0][-1].legend(handles, labels, fontsize=7, loc="upper right")
    _banner(fig, banner)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig


def plot_parameter_spread(
    names: Sequence[str],
    groups: Mapping[str, np.ndarray],
    selected: np.ndarray,
    *,
    truth: np.ndarray | None = None,
    banner: str = "",
) -> Figure:
    """Each variable on its range normalised to [0, 1]: the designs of each group, the
    selected design and, when known, the truth.

    ``groups`` maps a label to designs (n, n_var) already normalised; the first group is
    drawn as a 5-95 % bar plus its points, the others as markers.
    """
    fig = Figure(figsize=(0.32 * len(names) + 3.5, 4.6))
    ax = fig.add_subplot()
    x = np.arange(len(names))
    markers = ["o", "D", "^", "v"]
    for k, (label, U) in enumerate(groups.items()):
        U = np.asarray(U, dtype=float).reshape(-1, len(names))
        if not len(U):
            continue
        if k == 0:
            lo, hi = np.percentile(U, [5, 95], axis=0)
            jitter = np.random.default_rng(0).uniform(-0.2, 0.2, U.shape)
            ax.scatter((x + jitter).ravel(), U.ravel(), s=2, c="tab:blue", alpha=0.15, lw=0)
            ax.bar(
                x,
                hi - lo,
                0.6,
                bottom=lo,
                facecolor="none",
                edgecolor="navy",
                lw=1.2,
                zorder=3,
                label=f"{label}: dots, each design; box, 5-95 %",
            )
        else:
            offset = -0.25 + 0.5 * (k - 1) / max(len(groups) - 2, 1)
            ax.scatter(
                np.tile(x + offset, len(U)),
                U.ravel(),
                s=18,
                marker=markers[k % len(markers)],
                facecolors="none",
                edgecolors=f"C{k + 1}",
                label=label,
            )
    ax.scatter(x, selected, s=80, marker="*", c="k", label="selected design", zorder=5)
    if truth is not None:
        ax.scatter(x, truth, s=60, marker="x", c="tab:red", label="truth", zorder=6)
    ax.set_xticks(x, list(names), rotation=90, fontsize=7)
    ax.set_ylim(-0.03, 1.03)
    ax.set_ylabel("normalised value\n(0 = lower bound, 1 = upper bound)")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    _banner(fig, banner)
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    return fig


def plot_validation(
    frame: pd.DataFrame,
    curves: Mapping[str, Mapping[str, tuple[np.ndarray, np.ndarray]]],
    corridors: Sequence[Corridor],
    *,
    banner: str = "",
    target_label: str = "target",
) -> Figure:
    """Dynamic against quasi-static: the selected design's curves, and the ratios of every
    design in ``frame`` (the title says whether that is the selected design alone);
    ``target_label`` names the target ratio's source (the study's, or Schreiber et al.'s)."""
    ordered = [c for c in anatomical(corridors) if c.name in curves]
    fig = Figure(figsize=(4.3 * len(ordered) + 4.8, 4.3))
    axes = fig.subplots(1, len(ordered) + 1, squeeze=False)[0]
    for ax, corridor in zip(axes, ordered, strict=False):
        for label, (d, m) in curves[corridor.name].items():
            keep = np.isfinite(d) & np.isfinite(m) & (d <= corridor.max_deflection_m + 1e-12)
            ax.plot(d[keep] * 1e3, m[keep], lw=1.8, label=label)
        ax.set_title(corridor.name, fontsize=9)
        ax.set_xlabel("Deflection (mm)")
        ax.set_ylabel("Segment moment (Nm)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    ax = axes[-1]
    names = [c.name for c in ordered]
    x = np.arange(len(names))
    for offset, column, label in (
        (-0.18, "peak_ratio", "peak moment"),
        (0.18, "stiffness_ratio", "bending stiffness"),
    ):
        for i, name in enumerate(names):
            values = frame.loc[frame["configuration"] == name, column].to_numpy(float)
            values = values[np.isfinite(values)]
            if values.size:
                ax.scatter(
                    np.full(values.size, i + offset),
                    values,
                    s=10,
                    alpha=0.5,
                    color="C0" if column == "peak_ratio" else "C1",
                    label=label if i == 0 else None,
                )
    if len(frame):
        target = float(frame["target_ratio"].iloc[0])
        ax.axhline(target, color="k", ls="--", lw=1, label=f"{target_label} {target:g}")
    ax.axhline(1.0, color="0.6", lw=0.8)
    ax.set_xticks(x, names, rotation=20, fontsize=8)
    ax.set_ylabel("dynamic / quasi-static")
    evals = list(dict.fromkeys(int(e) for e in frame["eval"]))
    if len(evals) == 1:
        who = "the selected design" if bool(frame["selected"].all()) else f"design {evals[0]}"
    else:
        who = f"{len(evals)} designs validated"
    ax.set_title(f"ratios ({who})", fontsize=9)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    ax.grid(axis="y", alpha=0.3)
    _banner(fig, banner)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    return fig


# --------------------------------------------------------------------------- population


@dataclass(frozen=True)
class FitPanel:
    """One small multiple of :func:`plot_population`: a member's corridor (its band) and
    the selected design's simulated channel; ``result`` None (no run) draws ``note``."""

    title: str
    corridor: Corridor | None
    result: SimulationResult | None = None
    cfc: float = 0.0
    note: str = ""


POPULATION_PANEL_COLUMNS = 4
"""Small multiples per row of the population figure (a layout choice: four 4-inch panels
fit a report page)."""


def _draw_population_fit(ax: Any, panel: FitPanel) -> None:
    if panel.corridor is not None:
        draw_corridor(ax, panel.corridor, provenance=False)
    if panel.result is not None and panel.corridor is not None:
        res, corridor = panel.result, panel.corridor
        x_si, channel = corridor_channel(res, corridor, panel.cfc)
        d = np.where(np.isfinite(res.deflection[0]), x_si * 1e3, np.nan)
        keep = np.isfinite(d) & (d <= corridor.max_x + 1e-9)
        cfc = f", CFC {panel.cfc:g}" if panel.cfc else ""
        ax.plot(d[keep], channel[0][keep], c="tab:red", lw=1.8, label=f"selected design{cfc}")
    else:
        if panel.corridor is None:
            ax.set_axis_off()
        ax.text(
            0.5,
            0.5,
            panel.note or "no run",
            transform=ax.transAxes,
            ha="center",
            va="center",
            color="tab:red",
            fontsize=9,
            wrap=True,
        )
    ax.set_title(panel.title, fontsize=9)


def plot_population(
    names: Sequence[str],
    lower: np.ndarray,
    upper: np.ndarray,
    specimens: Mapping[str, np.ndarray],
    *,
    mean: np.ndarray,
    sd: np.ndarray,
    corridor: np.ndarray | None = None,
    units: Sequence[str] | None = None,
    panels: Sequence[FitPanel] = (),
    banner: str = "",
) -> Figure:
    """A population of calibrations: each variable's spread across specimens, then the fits.

    Top: every variable in the unit interval of its bounds ``[lower, upper]`` (the
    reference subject's), one dot per specimen (``specimens`` maps an id to its
    back-scaled values), the population's mean +- SD as a bar and the corridor fit's value
    as a red diamond. Below: ``panels``, one small multiple per member and configuration.
    """
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    span = upper - lower
    n_cols = max(1, min(POPULATION_PANEL_COLUMNS, len(panels)))
    n_rows = math.ceil(len(panels) / n_cols)
    fig = Figure(
        figsize=(max(0.42 * len(names) + 5.0, 4.2 * n_cols + 1.0), 5.4 + 3.6 * n_rows),
    )
    grid = fig.add_gridspec(1 + n_rows, n_cols, height_ratios=[1.6] + [1.0] * n_rows)
    ax = fig.add_subplot(grid[0, :])
    x = np.arange(len(names))
    shown = [(np.asarray(v, float) - lower) / span for v in specimens.values()]
    label_each = len(specimens) <= 10
    for k, (sid, u) in enumerate(zip(specimens, shown, strict=True)):
        # each specimen keeps one offset across variables, so its dots can be followed
        offset = -0.25 + 0.5 * k / max(len(specimens) - 1, 1)
        ax.scatter(
            x + offset,
            u,
            s=16,
            color=f"C{k % 10}",
            alpha=0.8,
            label=sid if label_each else ("specimens" if k == 0 else None),
            zorder=3,
        )
    um, us = (np.asarray(mean, float) - lower) / span, np.asarray(sd, float) / span
    ax.errorbar(
        x,
        um,
        yerr=us,
        fmt="_",
        color="k",
        ms=14,
        capsize=4,
        lw=1.4,
        label="population mean \u00b1 SD",
        zorder=4,
    )
    values = [*shown, um - np.nan_to_num(us), um + np.nan_to_num(us)]  # the bars fit too
    if corridor is not None:
        uc = (np.asarray(corridor, float) - lower) / span
        values.append(uc)
        ax.scatter(
            x,
            uc,
            s=60,
            marker="D",
            facecolors="none",
            edgecolors="tab:red",
            lw=1.6,
            label="corridor fit",
            zorder=5,
        )
    finite = np.concatenate([v[np.isfinite(v)] for v in values] + [np.array([0.0, 1.0])])
    ax.set_ylim(min(-0.05, float(finite.min()) - 0.05), max(1.05, float(finite.max()) + 0.05))
    for bound in (0.0, 1.0):
        ax.axhline(bound, color="0.5", lw=0.8, ls="--")
    labels = [f"{n} ({u})" for n, u in zip(names, units, strict=True)] if units else list(names)
    ax.set_xticks(x, labels, rotation=90, fontsize=8)
    ax.set_xlim(-0.6, len(names) - 0.4)
    ax.set_ylabel("(value - lower) / (upper - lower)\nreference subject's bounds", fontsize=9)
    ax.set_title(
        f"Selected designs of {len(specimens)} specimens, scaled back to the reference subject",
        fontsize=10,
    )
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.005, 1.0), borderaxespad=0)
    keyed = False
    for i, panel in enumerate(panels):
        sub = fig.add_subplot(grid[1 + i // n_cols, i % n_cols])
        _draw_population_fit(sub, panel)
        if not keyed and panel.result is not None:  # every panel draws the same elements
            sub.legend(fontsize=7, loc="upper left")
            keyed = True
    _banner(fig, banner)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    return fig
