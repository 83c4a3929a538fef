"""Settings of an uncertainty analysis: the two profiles, their checks, the stated assumptions.

None of the budgets come from the literature; each is a choice sized for this 2-core machine
(``quick``: a quick run analysed within two minutes; ``default``: ``make uncertainty-leg``,
five default calibrations included, within twenty minutes). The one physical input, the
uncertainty of the 50%-risk targets, is each configuration's failure-moment scatter: what
its study declares (``[failure_scatter.NAME]``, numbers with their source or the
corridor's failure points), else for the leg and thigh the assumption stated in
:data:`RISK_TARGET_SOURCE`; any other segment without a declaration is refused.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass, fields, replace
from typing import TYPE_CHECKING, Any

from pedopt.errors import UserError

if TYPE_CHECKING:
    from pedopt.study import FailureScatter, Study

SCATTER_MODES = ("edges", "sampled", "none")
RISK_SPREADS = ("sd", "se")
SOBOL_METHODS = ("auto", "simulator", "surrogate")

FAILURE_MOMENT_SCATTER: dict[str, tuple[float, float, int]] = {
    "leg": (69.0, 291.0, 8),
    "thigh": (103.0, 382.0, 8),
}
"""Segment -> (SD, mean, n) of the dynamic LM failure bending moment in Nm, Kerrigan,
Bhalla, Madeley, Funk, Bose, Crandall 2003, SAE 2003-01-0895 (literature-facts.md)."""

KERRIGAN_SCATTER_SOURCE = "Kerrigan et al. 2003, SAE 2003-01-0895 (literature-facts.md)"
"""The source of :data:`FAILURE_MOMENT_SCATTER`, as a declared scatter names its own."""

RISK_TARGET_SOURCE = (
    "assumption: neither the corridor sidecars nor the risk curves state an uncertainty of "
    "the 50%-risk moment (the Kerrigan et al. 2004 / Ivarsson et al. 2005 curves are not "
    "available), so each configuration's 50%-risk target is taken as normal around its "
    "risk curve's median with the coefficient of variation of the failure moments of "
    "Kerrigan et al. 2003 (leg SD 69 of 291 Nm, thigh 103 of 382 Nm, n = 8 each): "
    "'sd' uses that SD itself (the paper's own targets, e.g. 344 Nm for the leg mid span, "
    "differ from the assumed 291 Nm by the order of one SD), 'se' the standard error "
    "SD / sqrt(8) of a mean of 8 specimens"
)

CORRIDOR_SCATTER_SOURCE = (
    "the corridor band is read as the average +- 1 SD (the reconstructed corridors' band "
    "is exactly that; published corridors of this kind plot mean +- SD). 'edges' fits the "
    "upper and the lower edge, i.e. a specimen population shifted by +-1 SD at every "
    "deflection at once (full correlation along the curve); 'sampled' fits curves average "
    "+ z(x) x half-width, z a zero-mean unit-variance Gaussian process with squared-"
    "exponential correlation exp(-(dx / l)^2 / 2) in the abscissa normalised by the "
    "corridor's range (l = corridor_correlation; assumption), independent between "
    "configurations"
)


@dataclass(frozen=True)
class UncertaintySettings:
    """Everything an uncertainty analysis depends on (written to ``config.json``)."""

    profile: str
    seed: int
    delta_f1: float = 0.005
    walk_chains: int = 64
    walk_steps: int = 100
    walk_step: float = 0.02
    seeds: int = 5
    corridor_scatter: str = "edges"
    corridor_samples: int = 4
    corridor_correlation: float = 0.25
    risk_spread: str = "sd"
    risk_points: int = 9
    sobol_method: str = "auto"
    sobol_n_base: int = 128
    sobol_bootstrap: int = 300
    sobol_confidence: float = 0.95
    sobol_budget: int = 60_000
    neighbourhood: float = 0.1
    surrogate_n_train: int = 384
    surrogate_n_base: int = 1024
    combined_max_designs: int = 256
    st_threshold: float = 0.05
    spread_threshold: float = 0.25
    block_rows: int = 4096

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


PROFILES: dict[str, dict[str, Any]] = {
    # seconds per stage on a quick run: small Sobol samples, three seeds, two corridor fits
    "quick": {
        "walk_chains": 16,
        "walk_steps": 30,
        "seeds": 3,
        "risk_points": 5,
        "sobol_n_base": 32,
        "sobol_bootstrap": 100,
        "sobol_budget": 10_000,
        "surrogate_n_train": 96,
        "surrogate_n_base": 256,
        "combined_max_designs": 128,
        "block_rows": 1024,
    },
    # 64 walks of 100 steps in the near-optimal set (6400 designs), five calibrations (the
    # run itself and four more seeds), the two band edges, and simulator Sobol indices with
    # 128 base rows (leg: 3968 designs x 3 configurations x (fit + injury) = 23,808
    # simulations per region, inside the 60,000 budget). The six calibrations take most of
    # the time (about 80 s each unloaded); 256 base rows would add about 2 minutes.
    "default": {},
}


def _is_int(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def check_settings(s: UncertaintySettings) -> UncertaintySettings:
    """Raise one clear error for the first bad value; return ``s``."""
    n = s.sobol_n_base
    rules = [
        (_is_int(s.seed) and s.seed >= 0, "seed", "an integer >= 0"),
        (_is_real(s.delta_f1) and s.delta_f1 >= 0, "delta_f1", "a number >= 0 (f1 units)"),
        (_is_int(s.walk_chains) and s.walk_chains >= 1, "walk_chains", "an integer >= 1"),
        (_is_int(s.walk_steps) and s.walk_steps >= 0, "walk_steps", "an integer >= 0"),
        (
            _is_real(s.walk_step) and 0 < s.walk_step <= 0.5,
            "walk_step",
            "in (0, 0.5] (unit-cube step)",
        ),
        (_is_int(s.seeds) and s.seeds >= 1, "seeds", "an integer >= 1 (the run counts)"),
        (s.corridor_scatter in SCATTER_MODES, "corridor_scatter", f"one of {SCATTER_MODES}"),
        (_is_int(s.corridor_samples) and s.corridor_samples >= 1, "corridor_samples", ">= 1"),
        (
            _is_real(s.corridor_correlation) and s.corridor_correlation > 0,
            "corridor_correlation",
            "a correlation length > 0 (fraction of the corridor's range)",
        ),
        (s.risk_spread in RISK_SPREADS, "risk_spread", f"one of {RISK_SPREADS}"),
        (_is_int(s.risk_points) and s.risk_points >= 3, "risk_points", "an integer >= 3"),
        (s.sobol_method in SOBOL_METHODS, "sobol_method", f"one of {SOBOL_METHODS}"),
        (_is_int(n) and n >= 4 and not n & (n - 1), "sobol_n_base", "a power of 2 >= 4"),
        (_is_int(s.sobol_bootstrap) and s.sobol_bootstrap >= 10, "sobol_bootstrap", ">= 10"),
        (
            _is_real(s.sobol_confidence) and 0 < s.sobol_confidence < 1,
            "sobol_confidence",
            "in (0, 1)",
        ),
        (_is_int(s.sobol_budget) and s.sobol_budget >= 0, "sobol_budget", "an integer >= 0"),
        (_is_real(s.neighbourhood) and 0 < s.neighbourhood <= 0.5, "neighbourhood", "in (0, 0.5]"),
        (_is_int(s.surrogate_n_train) and s.surrogate_n_train >= 16, "surrogate_n_train", ">= 16"),
        (
            _is_int(s.surrogate_n_base)
            and s.surrogate_n_base >= 4
            and not s.surrogate_n_base & (s.surrogate_n_base - 1),
            "surrogate_n_base",
            "a power of 2 >= 4",
        ),
        (
            _is_int(s.combined_max_designs) and s.combined_max_designs >= 1,
            "combined_max_designs",
            ">= 1",
        ),
        (_is_real(s.st_threshold) and 0 < s.st_threshold < 1, "st_threshold", "in (0, 1)"),
        (
            _is_real(s.spread_threshold) and 0 < s.spread_threshold <= 1,
            "spread_threshold",
            "in (0, 1]",
        ),
        (_is_int(s.block_rows) and s.block_rows >= 1, "block_rows", ">= 1"),
    ]
    for ok, name, expected in rules:
        if not ok:
            raise UserError(
                f"uncertainty setting {name} = {getattr(s, name)!r}; expected {expected}"
            )
    return s


def uncertainty_settings(profile: str, seed: int, **overrides: Any) -> UncertaintySettings:
    """The settings of ``profile`` ('quick' or 'default') with ``overrides`` (None ignored)."""
    if profile not in PROFILES:
        raise UserError(f"profile = {profile!r}; expected one of {', '.join(PROFILES)}")
    known = {f.name for f in fields(UncertaintySettings)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise UserError(f"unknown uncertainty setting(s) {', '.join(unknown)}")
    base = UncertaintySettings(profile=profile, seed=seed)
    values = PROFILES[profile] | {k: v for k, v in overrides.items() if v is not None}
    return check_settings(replace(base, **values))


def settings_from_dict(table: dict[str, Any]) -> UncertaintySettings:
    """Settings read back from ``config.json``."""
    known = {f.name for f in fields(UncertaintySettings)}
    return check_settings(UncertaintySettings(**{k: v for k, v in table.items() if k in known}))


def check_segment(segment: str) -> None:
    """Refuse, before any work, a segment whose risk-target spread nothing here states."""
    if segment not in FAILURE_MOMENT_SCATTER:
        raise UserError(
            f"segment {segment!r} has no stated failure-moment scatter (the risk-target "
            f"source); expected a calibration of {' or '.join(FAILURE_MOMENT_SCATTER)}"
        )


def risk_target_sd(segment: str, median_Nm: float, spread: str) -> float:
    """SD (Nm) of a 50%-risk target of ``median_Nm`` under the stated assumption."""
    check_segment(segment)
    sd, mean, n = FAILURE_MOMENT_SCATTER[segment]
    return scatter_sd(sd, mean, n, median_Nm, spread)


def scatter_sd(sd_Nm: float, mean_Nm: float, n: int, median_Nm: float, spread: str) -> float:
    """SD (Nm) of a 50%-risk target of ``median_Nm``: the failure moments' coefficient of
    variation times the median ('sd'), or that over sqrt(n) ('se', the mean of n)."""
    cv = sd_Nm / mean_Nm
    return median_Nm * cv / (math.sqrt(n) if spread == "se" else 1.0)


def failure_scatter(study: Study) -> dict[str, FailureScatter]:
    """Each fitted configuration's failure-moment scatter, or one line naming the study key.

    A configuration the study declares (``[failure_scatter.NAME]``) uses that; otherwise a
    leg or thigh configuration uses :data:`FAILURE_MOMENT_SCATTER` (the run's numbers are
    unchanged by this module); any other is refused before any work.
    """
    from pedopt.study import FailureScatter

    out: dict[str, FailureScatter] = {}
    missing = []
    for name in study.configurations:
        if name in study.failure_scatter:
            out[name] = study.failure_scatter[name]
        elif study.segment in FAILURE_MOMENT_SCATTER:
            sd, mean, n = FAILURE_MOMENT_SCATTER[study.segment]
            out[name] = FailureScatter(sd, mean, n, KERRIGAN_SCATTER_SOURCE)
        else:
            missing.append(name)
    if missing:
        raise UserError(
            f"{study.source_path}: no failure-moment scatter (the spread of the 50%-risk "
            f"target) for {', '.join(missing)}; expected [failure_scatter.{missing[0]}] with "
            'sd_Nm, mean_Nm, n and source, or from = "corridor", in the study file'
        )
    return out


def risk_target_source(scatter: dict[str, FailureScatter]) -> str:
    """The risk target's assumption in words: :data:`RISK_TARGET_SOURCE` when every
    configuration uses the Kerrigan et al. 2003 figures, else each declared scatter."""
    if all(s.source == KERRIGAN_SCATTER_SOURCE for s in scatter.values()):
        return RISK_TARGET_SOURCE
    listed = "; ".join(
        f"{name}: SD {s.sd_Nm:g} of {s.mean_Nm:g} Nm, n = {s.n} ({s.source})"
        for name, s in scatter.items()
    )
    return (
        "each configuration's 50%-risk target is taken as normal around its risk curve's "
        "median with the coefficient of variation of its failure moments as the study "
        f"declares them ({listed}): 'sd' uses that SD itself, 'se' the standard error "
        "SD / sqrt(n) of a mean of n specimens"
    )


__all__ = [
    "CORRIDOR_SCATTER_SOURCE",
    "check_segment",
    "failure_scatter",
    "FAILURE_MOMENT_SCATTER",
    "KERRIGAN_SCATTER_SOURCE",
    "PROFILES",
    "risk_target_source",
    "scatter_sd",
    "RISK_TARGET_SOURCE",
    "UncertaintySettings",
    "check_settings",
    "risk_target_sd",
    "settings_from_dict",
    "uncertainty_settings",
]
