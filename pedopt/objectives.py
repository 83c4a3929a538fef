"""The two calibration objectives, computed from simulated histories and corridors.

Each corridor holds a quantity against an abscissa (moment or ram force against deflection
or time, :mod:`pedopt.corridors.units`); :func:`measured_channel` is the one place a
simulation result becomes the like channel, so every metric here compares like with like.

f1, corridor error (``f1 = "nrms"``, the default): the simulated channel, interpolated on
the corridor's own x grid, is compared with the corridor average as an RMS normalised by
the corridor's peak average; f1 is the mean over the segment's configurations. With
``f1 = "iso18571"`` it is instead 1 - the ISO/TS 18571 rating of the channel against the
corridor average (:mod:`pedopt.rating`), averaged over configurations, so the calibration
minimises what the field reports. The fraction of grid points inside the lower-upper band
is reported per configuration either way.

f2, dynamic/static ratio (``f2 = "ratio"``, the default; the shipped leg and thigh
target is Schreiber et al.'s whole-leg 1.69: dynamic strength and stiffness 1.69 x static;
a study states its own, :mod:`pedopt.study`): at the sample of peak segment moment within
the corridor's range, every restraint whose elastic torque is at least
``ratio_min_share`` of the largest elastic torque there contributes
``|(elastic + damping) / elastic - target_ratio|``; f2 is the mean of those
terms over restraints and configurations. With ``f2 = "none"`` the search has one
objective: f2 is 0 for every design (the column stays, constant, so the DOE, NSGA-II and
every table keep their shape; a constant objective leaves NSGA-II ranking on f1 alone),
the ratio is still reported per configuration, and it no longer fails a design.

The compared channel (and the moment f2 reads) is first passed through an SAE J211 CFC
filter (``moment_filter_cfc``; 0 disables it), as test data are before corridors are
built from them: the corridors average filtered signals of several specimens,
so the ringing a single rigid-ram impact excites is not part of them.

A design that diverges, or never reaches the corridor's end, scores the large
finite ``penalty`` on both objectives instead of NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from pedopt import rating
from pedopt.corridors import Corridor
from pedopt.errors import UserError
from pedopt.filters import cfc_filter, check_cfc
from pedopt.sim.types import OK, SimulationResult

METRICS: tuple[str, ...] = ("nrms", "rms_Nm", "inside", "ratio_error", "status")
"""Per-configuration metrics of every evaluation (``rms_Nm`` is in the corridor's unit:
Nm, or N for a force corridor)."""
F1_CHOICES: tuple[str, ...] = ("nrms", "iso18571")
F2_CHOICES: tuple[str, ...] = ("ratio", "none")
RATING_METRIC = "iso18571"
SCHREIBER_RATIO = 1.69
SCHREIBER_SOURCE = (
    "Schreiber, Crandall, Hurwitz, Nusholtz 1998, Int J Crashworthiness 3(3):295-308: "
    "dynamic whole-leg breaking strength 69 % above quasi-static (literature-facts.md); "
    "applying it to stiffness is an assumption"
)
"""The shipped leg and thigh target of f2 and where it comes from (literature-facts.md)."""


@dataclass(frozen=True)
class ObjectiveSettings:
    """Constants of the objectives (all configurable in ``configs/optimise.toml``)."""

    target_ratio: float = 1.69
    ratio_min_share: float = 0.1
    penalty: float = 10.0
    moment_filter_cfc: float = 0.0
    f1: str = "nrms"
    rating_points: int = rating.DEFAULT_N_POINTS
    f2: str = "ratio"

    def __post_init__(self) -> None:
        if self.f1 not in F1_CHOICES:
            raise UserError(f"f1 = {self.f1!r}; expected one of {', '.join(F1_CHOICES)}")
        if self.f2 not in F2_CHOICES:
            raise UserError(f"f2 = {self.f2!r}; expected one of {', '.join(F2_CHOICES)}")
        n = self.rating_points
        if (
            isinstance(n, bool)
            or not isinstance(n, int)
            or not rating.MIN_N_POINTS <= n <= rating.MAX_N_POINTS
        ):
            raise UserError(
                f"rating_points = {n!r}; expected an integer in "
                f"{rating.MIN_N_POINTS}..{rating.MAX_N_POINTS}"
            )
        check_cfc(self.moment_filter_cfc, "moment_filter_cfc")
        if not self.target_ratio > 0:
            raise UserError(f"target_ratio = {self.target_ratio!r}; expected > 0")
        if not 0 < self.ratio_min_share <= 1:
            raise UserError(f"ratio_min_share = {self.ratio_min_share!r}; expected in (0, 1]")
        if not self.penalty > 0:
            raise UserError(f"penalty = {self.penalty!r}; expected > 0")


def metric_names(settings: ObjectiveSettings) -> tuple[str, ...]:
    """The per-configuration metrics an evaluation records under ``settings``."""
    return METRICS + ((RATING_METRIC,) if settings.f1 == "iso18571" else ())


def resample(deflection_m: np.ndarray, moment: np.ndarray, grid_m: np.ndarray) -> np.ndarray:
    """Values (N, S) sampled at a shared abscissa (S,) interpolated onto ``grid_m``.

    NaN where a design's history does not cover a grid point.
    """
    d = np.asarray(deflection_m, dtype=float)
    idx = np.clip(np.searchsorted(d, grid_m, side="right") - 1, 0, len(d) - 2)
    span = d[idx + 1] - d[idx]
    w = np.where(span > 0, (grid_m - d[idx]) / np.where(span > 0, span, 1.0), 0.0)
    out = moment[:, idx] * (1.0 - w) + moment[:, idx + 1] * w
    covered = (grid_m >= d[0]) & (grid_m <= d[-1])
    # C order, so a design's row sums in the same order whatever the batch size
    return np.ascontiguousarray(np.where(covered[None, :], out, np.nan))


def corridor_fit(x_si: np.ndarray, values: np.ndarray, corridor: Corridor) -> dict[str, np.ndarray]:
    """RMS error (corridor unit), normalised RMS and in-band fraction of N curves.

    ``x_si`` (S,) is the shared abscissa in m or s, ``values`` (N, S) in Nm or N.
    """
    sim = resample(x_si, values, corridor.x_si)
    err = sim - corridor.mean[None, :]
    rms = np.sqrt(np.mean(err * err, axis=1))
    inside = np.mean((sim >= corridor.lower) & (sim <= corridor.upper), axis=1)
    return {"rms_Nm": rms, "nrms": rms / corridor.peak_mean, "inside": inside}


def _filtered(values: np.ndarray, time: np.ndarray, cfc: float) -> np.ndarray:
    """CFC-filtered over each design's finite history (``cfc`` 0: unchanged)."""
    if cfc == 0 or values.shape[1] < 16:
        return values
    dt = float(time[1] - time[0])
    finite = np.all(np.isfinite(values), axis=1)
    out = np.array(values, dtype=float)
    if finite.any():
        out[finite] = cfc_filter(values[finite], dt, cfc, axis=1)
    return out


def measured_channel(
    result: SimulationResult,
    quantity: str = "moment",
    abscissa: str = "deflection",
    cfc: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The simulated channel a corridor of this kind is compared with, as measured.

    Returns (x (S,), values (N, S)): x is the ram travel since first contact in m (shared
    by the designs: the ram moves at the prescribed speed) or the time since first contact
    in s (the simulator starts the ram at contact); values are the segment moment (Nm) or
    the force the rig measures (N: the impactor's, or the summed support reactions, as its
    rig file says), CFC-filtered over each design's finite history.
    """
    if quantity == "moment":
        values = result.moment
    elif quantity == "force":
        values = result.measured_force
    else:
        raise UserError(f"quantity {quantity!r}; expected 'moment' or 'force'")
    if abscissa == "deflection":
        x = np.nanmax(np.where(np.isfinite(result.deflection), result.deflection, -np.inf), 0)
    elif abscissa == "time":
        x = np.asarray(result.time, dtype=float)
    else:
        raise UserError(f"abscissa {abscissa!r}; expected 'deflection' or 'time'")
    return x, _filtered(values, result.time, cfc)


def measured_moment(result: SimulationResult, cfc: float) -> np.ndarray:
    """Segment moment as measured: CFC-filtered over each design's finite history."""
    return measured_channel(result, "moment", "deflection", cfc)[1]


def corridor_channel(
    result: SimulationResult, corridor: Corridor, cfc: float
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`measured_channel` of the corridor's quantity and abscissa."""
    return measured_channel(result, corridor.quantity, corridor.abscissa, cfc)


def ratio_error(
    result: SimulationResult,
    corridor: Corridor,
    settings: ObjectiveSettings,
    moment: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Dynamic/static torque ratio at peak segment moment, and its deviation from target."""
    n = result.n_designs
    within = result.deflection <= corridor.max_deflection_m + 1e-12
    moment = result.moment if moment is None else moment
    moment = np.where(within & np.isfinite(moment), moment, -np.inf)
    peak = np.argmax(moment, axis=1)
    rows = np.arange(n)
    el = result.elastic[rows, peak]
    total = el + result.damping[rows, peak]
    mag = np.abs(el)
    counted = (mag >= settings.ratio_min_share * mag.max(axis=1, keepdims=True)) & (mag > 1e-9)
    safe = np.where(counted, el, 1.0)
    ratio = np.where(counted, total / safe, np.nan)
    dev = np.where(counted, np.abs(ratio - settings.target_ratio), 0.0)
    n_counted = counted.sum(axis=1)
    error = np.where(n_counted > 0, dev.sum(axis=1) / np.maximum(n_counted, 1), np.nan)
    return {"ratio_error": error, "ratio": ratio, "peak_index": peak}


def rate_designs(
    result: SimulationResult, corridor: Corridor, settings: ObjectiveSettings
) -> pd.DataFrame:
    """ISO/TS 18571 rating (overall, 4 sub-scores, grade) of every design's channel.

    Rated against the corridor average over its whole range, on ``rating_points``
    uniform points of the corridor's abscissa (time for a time corridor, as the standard
    intends; deflection for a deflection corridor, a stated deviation). A design that did
    not run to the end (status not OK) or never covers the range is not rated (NaN, grade
    ''); so is everything when ``objective-rating-metrics`` is missing (said once).
    """
    x, values = corridor_channel(result, corridor, settings.moment_filter_cfc)
    values = np.where(result.status[:, None] == OK, values, np.nan)
    # samples after every design ended have no shared abscissa: keep the increasing prefix
    n = int(np.argmin(np.isfinite(x))) if not np.all(np.isfinite(x)) else x.size
    if n < rating.MIN_POINTS:
        frame = pd.DataFrame([rating.NOT_RATED.as_row()] * result.n_designs)
        return frame[list(rating.COLUMNS)]
    return rating.rate_many(
        corridor.x_si, corridor.mean, x[:n], values[:, :n], n_points=settings.rating_points
    )


def configuration_metrics(
    result: SimulationResult, corridor: Corridor, settings: ObjectiveSettings
) -> dict[str, np.ndarray]:
    """All per-design metrics of one configuration, penalties applied."""
    moment = measured_moment(result, settings.moment_filter_cfc)
    if corridor.quantity == "moment" and corridor.abscissa == "deflection":
        x = np.nanmax(np.where(np.isfinite(result.deflection), result.deflection, -np.inf), 0)
        values = moment
    else:
        x, values = corridor_channel(result, corridor, settings.moment_filter_cfc)
    fit = corridor_fit(x, np.where(result.status[:, None] == OK, values, np.nan), corridor)
    ratio = ratio_error(result, corridor, settings, moment)
    failed = (result.status != OK) | ~np.isfinite(fit["nrms"])
    if settings.f2 == "ratio":  # with f2 off an undefined ratio is reported, not penalised
        failed |= ~np.isfinite(ratio["ratio_error"])
    out = {
        "nrms": np.where(failed, settings.penalty, fit["nrms"]),
        "rms_Nm": np.where(failed, np.nan, fit["rms_Nm"]),
        "inside": np.where(failed, 0.0, fit["inside"]),
        "ratio_error": np.where(
            failed, settings.penalty if settings.f2 == "ratio" else np.nan, ratio["ratio_error"]
        ),
        "status": result.status.astype(int),
        "failed": failed,
    }
    if settings.f1 == "iso18571":
        overall = rate_designs(result, corridor, settings)["iso18571"].to_numpy(dtype=float)
        out[RATING_METRIC] = np.where(failed, np.nan, overall)
    return out


def combine(
    per_config: dict[str, dict[str, np.ndarray]], settings: ObjectiveSettings | None = None
) -> np.ndarray:
    """Objectives (N, 2): f1 (mean normalised RMS, or mean 1 - ISO rating) and mean ratio error.

    With ``settings.f1 == "iso18571"`` a configuration whose rating is NaN (failed or not
    rated) contributes ``settings.penalty``. With ``settings.f2 == "none"`` f2 is 0.
    """
    if settings is not None and settings.f1 == "iso18571":
        terms = [
            np.where(np.isfinite(m[RATING_METRIC]), 1.0 - m[RATING_METRIC], settings.penalty)
            for m in per_config.values()
        ]
    else:
        terms = [m["nrms"] for m in per_config.values()]
    f1 = np.mean(terms, axis=0)
    if settings is not None and settings.f2 == "none":
        f2 = np.zeros_like(f1)
    else:
        f2 = np.mean([m["ratio_error"] for m in per_config.values()], axis=0)
    return np.column_stack([f1, f2])
