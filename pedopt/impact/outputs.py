"""A strike's files: histories, events, targets (CSV), impact.png, frames.png (the command
adds report.html, from :mod:`pedopt.impact.report`).

Signs in every file are SAE J211 (+Y right = lateral for the struck right limb, +Z down);
the paper's "upward" acceleration is -Z and is reported as such with its magnitude. A
joint angle is phi_distal - phi_proximal, + turning the distal body's +Z toward -Y: the
knee's valgus is its negative (the leg turned laterally), the ankle's + is inversion.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from pedopt.impact import injuries
from pedopt.impact.model import JOINT_NAMES, KNEE, LEG_JOINTS
from pedopt.impact.strike import Strike, sensor_kinematics
from pedopt.io import atomic_savefig, atomic_write_csv

G = 9.81
FRAME_TIMES_MS = (0, 5, 10, 15, 20, 25, 35)  # the paper's Figure 8
RATE_WINDOW_S = 2e-3
RATE_SPAN_S = 10e-3
PAPER_TARGETS = {
    "distal leg injury time": (5.9, "ms", "paper, Results: leg injury at 5.9 ms"),
    "knee injury time": (14.4, "ms", "paper, Results: knee injury at 14.4 ms"),
    "initial valgus rate": (3.0, "deg/ms", "paper, Results: about 3 deg/ms, model and PMHS"),
    "thigh first upward (-Z) acceleration": (107.0, "g", "paper, Results: 107 g upward"),
    "thigh then downward (+Z) acceleration": (54.0, "g", "paper, Results: then 54 g down"),
    "leg first downward (+Z) acceleration": (82.0, "g", "paper, Results: 82 g downward"),
    "leg then upward (-Z) acceleration": (170.0, "g", "paper, Results: then 170 g upward"),
}


def histories_frame(st: Strike) -> pd.DataFrame:
    """One row per sample and design: angles, knee, moments, band forces, sensors."""
    h, m = st.histories, st.model
    sens = sensor_kinematics(st)
    rows: dict[str, np.ndarray] = {}
    n_s, n = st.time.size, m.n
    rows["design"] = np.tile(np.arange(n), n_s)
    rows["time_ms"] = np.repeat(np.round(st.time * 1e3, 6), n)
    for j, name in enumerate(JOINT_NAMES):
        rows[f"{name}_angle_deg"] = np.degrees(h["phi"][:, j]).ravel()
    rows["knee_valgus_deg"] = np.degrees(injuries.valgus(h["phi"][:, KNEE])).ravel()
    rows["knee_shear_mm"] = (h["shear"][:, KNEE] * 1e3).ravel()
    for j, name in enumerate(JOINT_NAMES):
        rows[f"{name}_moment_Nm"] = (h["m_el"][:, j] + h["m_d"][:, j]).ravel()
    for b, name in enumerate(m.band_names):
        rows[f"band_{name.replace(' ', '_')}_force_N"] = h["band"][:, b].ravel()
    for part in ("thigh", "leg"):
        for c, axis in enumerate("yz"):
            rows[f"{part}_v{axis}_m_s"] = sens[f"{part}_velocity"][:, c].ravel()
            rows[f"{part}_a{axis}_g_cfc{m.cfc:g}"] = (
                sens[f"{part}_acceleration"][:, c] / G
            ).ravel()
    return pd.DataFrame(rows)


def _peak_after(signal: np.ndarray, time: np.ndarray, after: float) -> tuple[float, float]:
    keep = time >= after
    if not keep.any():
        return float("nan"), float("nan")
    k = int(np.argmax(signal[keep]))
    return float(signal[keep][k]), float(time[keep][k])


def targets_frame(st: Strike) -> pd.DataFrame:
    """pedopt's values beside the paper's, per design (assumptions are not fitted to them)."""
    return pd.concat([_targets(st, i) for i in range(st.model.n)], ignore_index=True)


def _targets(st: Strike, design: int) -> pd.DataFrame:
    m, f, t = st.model, st.final, st.time
    sens = sensor_kinematics(st)
    valgus = injuries.valgus(st.histories["phi"][:, KNEE, design])
    step = max(int(round(RATE_WINDOW_S / np.mean(np.diff(t)))), 1)
    early = t <= RATE_SPAN_S
    rate = (valgus[step:] - valgus[:-step]) / (t[step:] - t[:-step])
    rate = rate[early[step:]]
    thigh_z = sens["thigh_acceleration"][:, 1, design] / G
    leg_z = sens["leg_acceleration"][:, 1, design] / G
    th_up, th_up_t = _peak_after(-thigh_z, t, 0.0)
    th_down, _ = _peak_after(thigh_z, t, th_up_t)
    leg_down, leg_down_t = _peak_after(leg_z, t, 0.0)
    leg_up, _ = _peak_after(-leg_z, t, leg_down_t)
    values = {
        "distal leg injury time": f.t_fracture[LEG_JOINTS[2], design] * 1e3,
        "knee injury time": f.t_fracture[KNEE, design] * 1e3,
        "initial valgus rate": np.degrees(np.max(rate)) * 1e-3 if rate.size else np.nan,
        "thigh first upward (-Z) acceleration": th_up,
        "thigh then downward (+Z) acceleration": th_down,
        "leg first downward (+Z) acceleration": leg_down,
        "leg then upward (-Z) acceleration": leg_up,
    }
    definitions = {
        "initial valgus rate": f"largest valgus rate over {RATE_WINDOW_S * 1e3:g} ms in the "
        f"first {RATE_SPAN_S * 1e3:g} ms",
        "thigh first upward (-Z) acceleration": "largest -Z peak (CFC) at the thigh sensor",
        "thigh then downward (+Z) acceleration": "largest +Z peak after it",
        "leg first downward (+Z) acceleration": "largest +Z peak (CFC) at the leg sensor",
        "leg then upward (-Z) acceleration": "largest -Z peak after it",
        "distal leg injury time": "fracture of the distal leg restraint (NaN: none)",
        "knee injury time": f"knee fracture ({m.knee_fracture_on} criteria; NaN: none)",
    }
    rows = []
    for name, (paper, unit, source) in PAPER_TARGETS.items():
        rows.append(
            {
                "design": design,
                "label": st.model.labels[design] if st.model.labels else str(design),
                "quantity": name,
                "pedopt": float(values[name]),
                "paper": paper,
                "unit": unit,
                "definition": definitions[name],
                "paper_source": source,
            }
        )
    return pd.DataFrame(rows)


def ankle_events(st: Strike) -> list[dict[str, Any]]:
    """An ankle injury where a risk function is given: the first time its risk reaches 50 %."""
    a = ankle_angle_deg(st)
    rows = []
    for direction, fn in st.model.ankle_risk.items():
        angle = a if direction == "inversion" else -a
        risk = fn.risk(angle)
        for d in range(st.model.n):
            hit = np.flatnonzero(risk[:, d] >= 0.5)
            if hit.size:
                i = int(hit[0])
                rows.append(
                    {
                        "design": d,
                        "label": st.model.labels[d] if d < len(st.model.labels) else str(d),
                        "time_ms": float(st.time[i] * 1e3),
                        "place": "ankle",
                        "criterion": f"{direction} risk 50 % ({fn.model}, {fn.source})",
                        "value": float(angle[i, d]),
                        "unit": "deg",
                    }
                )
    return rows


def ankle_angle_deg(st: Strike) -> np.ndarray:
    """(T, N) ankle angle phi_foot - phi_L4, deg: + inversion, - eversion (see ankle_peaks)."""
    return np.degrees(st.histories["phi"][:, -1])


def all_events(st: Strike) -> list[dict[str, Any]]:
    """The fractures and knee criteria of the strike, and ankle injuries where judged."""
    rows = injuries.events(st.model, st.final) + ankle_events(st)
    return sorted(rows, key=lambda r: (r["design"], r["time_ms"]))


def events_frame(st: Strike) -> pd.DataFrame:
    rows = all_events(st)
    for r in rows:
        r["time_ms"] = round(r["time_ms"], 6)
    cols = ["design", "label", "time_ms", "place", "criterion", "value", "unit"]
    return pd.DataFrame(rows, columns=cols)


def ankle_peaks(st: Strike) -> pd.DataFrame:
    """Peak ankle inversion/eversion angles (deg) per design, and their risk where the
    pedestrian file gives a risk function (else no risk column: none is judged).

    The ankle angle is phi_foot - phi_L4: positive turns the foot's sole toward -Y, the
    midline of the struck right limb, so + is inversion and - eversion.
    """
    a = ankle_angle_deg(st)
    frame = pd.DataFrame(
        {
            "design": np.arange(st.model.n),
            "peak_inversion_deg": np.maximum(a.max(0), 0.0),
            "peak_eversion_deg": np.maximum(-a.min(0), 0.0),
        }
    )
    for direction, fn in st.model.ankle_risk.items():
        frame[f"{direction}_risk"] = fn.risk(frame[f"peak_{direction}_deg"].to_numpy())
    return frame


def plot_impact(st: Strike, design: int = 0) -> Figure:
    """Knee valgus, thigh and leg Z accelerations, leg Y velocity; injuries marked."""
    sens = sensor_kinematics(st)
    t = st.time * 1e3
    fig = Figure(figsize=(10, 7), layout="constrained")
    axes = fig.subplots(2, 2, sharex=True)
    panels = [
        (np.degrees(injuries.valgus(st.histories["phi"][:, KNEE, design])), "knee valgus (deg)"),
        (sens["thigh_acceleration"][:, 1, design] / G, "thigh Z acceleration (g, +down)"),
        (sens["leg_acceleration"][:, 1, design] / G, "leg Z acceleration (g, +down)"),
        (sens["leg_velocity"][:, 0, design], "leg Y velocity (m/s, +right)"),
    ]
    marks = [
        (st.final.t_fracture[j, design] * 1e3, name)
        for j, name in enumerate(JOINT_NAMES)
        if np.isfinite(st.final.t_fracture[j, design])
    ]
    for ax, (y, label) in zip(axes.ravel(), panels, strict=True):
        ax.plot(t, y, color="C0")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        for i, (tm, name) in enumerate(sorted(marks)):
            ax.axvline(tm, color="C3", ls="--", lw=0.8)
            # each label a line lower than the last: injuries a few ms apart stay legible
            ax.annotate(
                f" {name} {tm:.1f} ms",
                (tm, 1.0),
                xycoords=("data", "axes fraction"),
                xytext=(0, -9 * i),
                textcoords="offset points",
                color="C3",
                fontsize=7,
                va="top",
            )
    for ax in axes[1]:
        ax.set_xlabel("time (ms)")
    fig.suptitle(
        f"pedopt impact, design {st.model.labels[design] if st.model.labels else design}: "
        f"planar frontal model (no contralateral leg, no torso); CFC {st.model.cfc:g}",
        fontsize=9,
    )
    return fig


def _draw_frame(ax: Any, st: Strike, k: int, design: int, xlim: tuple[float, float]) -> None:
    """The stick figure and the vehicle bands at sample k, seen from behind (+Y right)."""
    m = st.model
    q = st.histories["q"][k, :, :, design]
    c, s = np.cos(q[:, 2]), np.sin(q[:, 2])
    pts = [
        q[m.ja[j], :2]
        + np.array(
            [
                c[m.ja[j]] * m.ra[j, 0] - s[m.ja[j]] * m.ra[j, 1],
                s[m.ja[j]] * m.ra[j, 0] + c[m.ja[j]] * m.ra[j, 1],
            ]
        )
        for j in range(m.ja.size)
    ]
    pts = np.array([*pts, q[-1, :2]])  # hip ... ankle, then the foot's CG
    ax.plot(pts[:, 0] * 1e3, -pts[:, 1] * 1e3, "-o", color="C0", ms=3)
    for b in range(m.band_lo.size):
        y = (m.y_front0 + m.band_offset[b] - m.speed * st.time[k]) * 1e3
        ax.fill_betweenx(
            [m.band_lo[b] * 1e3, m.band_hi[b] * 1e3], y, y + 400, color="0.6", alpha=0.6
        )
    ax.axhline(0, color="k", lw=0.8)
    broken = [
        JOINT_NAMES[j] for j in range(m.ja.size) if st.final.t_fracture[j, design] <= st.time[k]
    ]
    ax.set_title(
        f"{st.time[k] * 1e3:.0f} ms" + ("\n" + ", ".join(broken) if broken else ""), fontsize=8
    )
    ax.set_xlim(*xlim)
    ax.set_ylim(-20, 1000)
    ax.set_aspect("equal")
    ax.set_xlabel("Y (mm)")


def _xlim(st: Strike, design: int) -> tuple[float, float]:
    y = st.histories["q"][:, :, 0, design] * 1e3
    return float(y.min() - 120.0), float(max(y.max() + 250.0, y.min() + 400.0))


def plot_frames(st: Strike, design: int = 0) -> Figure:
    """Posterior-view stick figure and vehicle profile at the paper's Figure 8 times."""
    times = [tm for tm in FRAME_TIMES_MS if tm * 1e-3 <= st.time[-1] + 1e-9]
    fig = Figure(figsize=(2.2 * len(times), 4.8), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(times), sharey=True))
    xlim = _xlim(st, design)
    for ax, tm in zip(axes, times, strict=True):
        _draw_frame(ax, st, int(np.argmin(np.abs(st.time - tm * 1e-3))), design, xlim)
    axes[0].set_ylabel("height above ground (mm)")
    fig.suptitle("posterior view (+Y right, the vehicle from the right); planar model", fontsize=9)
    return fig


def write_animation(st: Strike, path: Path, design: int = 0, every_ms: float = 0.5) -> Path:
    """An animated GIF of the posterior view, one frame per ``every_ms``."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    fig = Figure(figsize=(4, 5), layout="constrained")
    ax = fig.subplots()
    xlim = _xlim(st, design)
    samples = np.unique(np.searchsorted(st.time, np.arange(0, st.time[-1] + 1e-9, every_ms * 1e-3)))
    samples = samples[samples < st.time.size]

    def draw(k: int) -> list:
        ax.clear()
        _draw_frame(ax, st, int(k), design, xlim)
        return []

    anim = FuncAnimation(fig, draw, frames=samples, blit=False)
    tmp = path.with_suffix(".tmp.gif")
    anim.save(tmp, writer=PillowWriter(fps=20))
    tmp.replace(path)
    return path


def write_outputs(
    st: Strike, out: Path, *, plots: bool = True, animate: bool = False
) -> dict[str, Path]:
    """Write every file of a strike into ``out``; return them by name."""
    out.mkdir(parents=True, exist_ok=True)
    files = {
        "histories": atomic_write_csv(out / "histories.csv", histories_frame(st)),
        "events": atomic_write_csv(out / "events.csv", events_frame(st)),
        "targets": atomic_write_csv(out / "targets.csv", targets_frame(st)),
        "ankle": atomic_write_csv(out / "ankle.csv", ankle_peaks(st)),
    }
    if plots:
        files["impact"] = atomic_savefig(out / "impact.png", plot_impact(st))
        files["frames"] = atomic_savefig(out / "frames.png", plot_frames(st))
    if animate:
        files["animation"] = write_animation(st, out / "impact.gif")
    return files


def summary(st: Strike, design: int = 0) -> list[str]:
    """Lines for the terminal: injuries in order, the first knee criterion, the targets."""
    lines = []
    for r in all_events(st):
        if r["design"] == design:
            lines.append(
                f"  {r['time_ms']:6.2f} ms  {r['place']:<12} {r['criterion']} "
                f"({r['value']:.1f} {r['unit']})"
            )
    lines.append(f"  first knee criterion: {injuries.first_knee_criterion(st.final, design)}")
    ankle = np.degrees(st.histories["phi"][:, -1, design])
    lines.append(
        f"  ankle: peak inversion {max(ankle.max(), 0):.1f} deg, eversion "
        f"{max(-ankle.min(), 0):.1f} deg (no risk function given: no ankle injury)"
    )
    n = st.model.n
    if n > 1:
        for j, name in enumerate(JOINT_NAMES):
            t = st.final.t_fracture[j] * 1e3
            hit = np.isfinite(t)
            if hit.any():
                lines.append(
                    f"  {name} fractured in {hit.sum()} of {n} designs, at {np.nanmin(t):.2f} "
                    f"to {np.nanmax(t):.2f} ms"
                )
    return lines


__all__ = [
    "histories_frame",
    "plot_frames",
    "plot_impact",
    "summary",
    "targets_frame",
    "write_outputs",
]
