"""Injuries as they happen: restraint fractures, the knee's separate and coupled criteria.

A leg or thigh restraint fractures when the magnitude of its moment (elastic plus damping)
reaches its injury criterion (``pedopt injury`` of the calibration, or the paper's
values). The knee: a valgus/varus angle theta_c or a latero-medial shear delta_c, each on
its own (the paper), and the coupled line theta/theta_line + delta/delta_line = 1 (the
form of Bose et al. 2008; intercepts from the pedestrian file). The pedestrian file's
``knee.fracture_on`` says which of the two fractures the knee; both are reported. A
fractured joint becomes a free joint held only by the residual soft-tissue restraint.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pedopt.impact.model import JOINT_NAMES, KNEE

KNEE_CRITERIA = ("knee angle theta_c", "knee shear delta_c", "knee coupled line")


def valgus(phi_knee: np.ndarray) -> np.ndarray:
    """Valgus angle (rad, + valgus): the leg turned laterally (+Y) relative to the thigh."""
    return -phi_knee


def restraint_fractures(moment: np.ndarray, criterion: np.ndarray) -> np.ndarray:
    """Where |moment| reaches its criterion (a NaN criterion never fires)."""
    with np.errstate(invalid="ignore"):
        return np.abs(moment) >= criterion


def knee_criteria(
    theta: np.ndarray,
    delta: np.ndarray,
    theta_c: float,
    delta_c: float,
    line_theta: float,
    line_delta: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(angle alone, shear alone, coupled line) reached, for valgus or varus, either shear."""
    a, d = np.abs(theta), np.abs(delta)
    return a >= theta_c, d >= delta_c, a / line_theta + d / line_delta >= 1.0


def update(
    m: Any,
    f: Any,
    broken: np.ndarray,
    t_frac: np.ndarray,
    x_frac: np.ndarray,
    t_knee: np.ndarray,
    x_knee: np.ndarray,
    t: float,
) -> tuple[np.ndarray, ...]:
    """Fractures and first knee crossings at time t from the forces f of that instant."""
    moment = f.m_el + f.m_d
    hit = restraint_fractures(moment, m.injury_Nm) & ~broken
    theta, delta = valgus(f.phi[KNEE]), f.shear[KNEE]
    crossed = np.empty((3,) + theta.shape, bool)  # (filled in place: np.stack costs more)
    crossed[0], crossed[1], crossed[2] = knee_criteria(
        theta, delta, m.theta_c, m.delta_c, m.line_theta, m.line_delta
    )
    intact = ~broken[KNEE]
    first = crossed & np.isnan(t_knee) & intact
    knee = crossed[0] | crossed[1] if m.knee_fracture_on == "separate" else crossed[2]
    hit[KNEE] = knee & intact
    if not (hit.any() or first.any()):  # the usual step: nothing new (saves the updates)
        return broken, t_frac, x_frac, t_knee, x_knee
    a, d = np.abs(theta), np.abs(delta)
    values = np.stack([a, d, a / m.line_theta + d / m.line_delta])
    t_knee = np.where(first, t, t_knee)
    x_knee = np.where(first, values, x_knee)
    value = np.abs(moment)
    value[KNEE] = 0.0  # the knee's values are those of its criteria (x_knee)
    t_frac = np.where(hit, t, t_frac)
    x_frac = np.where(hit, value, x_frac)
    return broken | hit, t_frac, x_frac, t_knee, x_knee


def events(m: Any, s: Any) -> list[dict[str, Any]]:
    """Every injury of every design: time (ms), design, place, criterion, value and unit."""
    out = []
    for i in range(m.n):
        label = m.labels[i] if i < len(m.labels) else str(i)
        for j, name in enumerate(JOINT_NAMES):
            if np.isnan(s.t_fracture[j, i]):
                continue
            if j == KNEE:
                criterion = f"knee fracture ({m.knee_fracture_on} criteria)"
                value, unit = _knee_value(m, s, i)
            else:
                criterion = f"restraint moment >= {m.injury_Nm[j, i]:.1f} Nm"
                value, unit = s.x_fracture[j, i], "Nm"
            out.append(_row(i, label, s.t_fracture[j, i], name, criterion, value, unit))
        for k, crit in enumerate(KNEE_CRITERIA):
            if np.isnan(s.t_knee[k, i]):
                continue
            value, unit = _knee_unit(k, s.x_knee[k, i])
            out.append(_row(i, label, s.t_knee[k, i], "knee", crit, value, unit))
    out.sort(key=lambda r: (r["design"], r["time_ms"]))
    return out


def _knee_value(m: Any, s: Any, i: int) -> tuple[float, str]:
    k = 2 if m.knee_fracture_on == "coupled" else int(np.nanargmin(s.t_knee[:2, i]))
    return _knee_unit(k, s.x_knee[k, i])


def _knee_unit(k: int, x: float) -> tuple[float, str]:
    """A knee criterion's value in its reporting unit: deg, mm, or the line's sum."""
    if k == 0:
        return float(np.degrees(x)), "deg"
    if k == 1:
        return float(x * 1e3), "mm"
    return float(x), "theta/theta_line + delta/delta_line"


def _row(i: int, label: str, t: float, place: str, crit: str, value: float, unit: str) -> dict:
    return {
        "design": i,
        "label": label,
        "time_ms": float(t) * 1e3,
        "place": place,
        "criterion": crit,
        "value": float(value),
        "unit": unit,
    }


def first_knee_criterion(s: Any, i: int) -> str:
    """Which knee criterion fired first for design i ('none' if none)."""
    t = s.t_knee[:, i]
    if np.all(np.isnan(t)):
        return "none"
    return KNEE_CRITERIA[int(np.nanargmin(t))]
